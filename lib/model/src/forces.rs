//! The total wrench on the aircraft: gravity, aerodynamics and the propeller, with the parts kept
//! for inspection.

use crate::aero::aero_wrench;
use crate::air_data::{AirData, WindSample};
use crate::propulsion::{PropellerOutput, thrust_and_torque};
use crate::rigid_body::Wrench;
use crate::state::RigidBodyState;
use nalgebra::Vector3;
use shared::{ActuatorCommand, AircraftParams};

/// Every force and moment acting on the aircraft at one state, and the air data they came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcesMoments {
    /// Sum of all contributions, body axes.
    pub total: Wrench,
    /// Weight resolved in body axes (N).
    pub gravity_body_n: Vector3<f64>,
    /// Aerodynamic part.
    pub aero: Wrench,
    /// Propeller thrust, torque and speed.
    pub propeller: PropellerOutput,
    /// Air data at this state.
    pub air: AirData,
}

/// Weight m g resolved in body axes from the attitude quaternion (Beard & McLain eq. 4.18 in
/// quaternion form).
pub fn gravity_body(params: &AircraftParams, state: &RigidBodyState) -> Vector3<f64> {
    let down_ned = Vector3::new(0.0, 0.0, params.mass_kg * params.gravity_mps2);
    state.unit_attitude().inverse() * down_ned
}

/// Forces and moments on the aircraft in `state`, flying through `wind` with controls `cmd`.
pub fn forces_moments(
    params: &AircraftParams,
    state: &RigidBodyState,
    wind: &WindSample,
    cmd: &ActuatorCommand,
) -> ForcesMoments {
    let air = AirData::of(state, wind);
    let gravity_body_n = gravity_body(params, state);
    let aero = aero_wrench(params, &air, &state.omega_body_rps, cmd);
    let propeller = thrust_and_torque(
        &params.propulsion,
        params.air_density_kgm3,
        air.airspeed_mps,
        cmd.throttle,
    );
    let prop_wrench = Wrench {
        force_body_n: Vector3::new(propeller.thrust_n, 0.0, 0.0),
        moment_body_nm: Vector3::new(-propeller.torque_nm, 0.0, 0.0),
    };
    let gravity = Wrench {
        force_body_n: gravity_body_n,
        moment_body_nm: Vector3::zeros(),
    };
    ForcesMoments {
        total: aero + prop_wrench + gravity,
        gravity_body_n,
        aero,
        propeller,
        air,
    }
}
