//! Aircraft parameters: mass, inertia, geometry, aerodynamic coefficients and the motor/propeller
//! model, in one typed struct.
//!
//! The values of [`AircraftParams::aerosonde`] are the Aerosonde UAV of Beard & McLain, "Small
//! Unmanned Aircraft" (2012), as published in their `mavsim` code
//! (`parameters/aerosonde_parameters.py`). The struct derives `Deserialize`, so a scenario can
//! give another aircraft as a TOML table; [`AircraftParams::validate`] checks it once, after which
//! the physics trusts it. An [`Airframe`] is one vehicle's pair of them: the model its
//! controllers are designed from, and the plant that flies, off from it by a [`Mismatch`].

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Everything the plant needs to know about one aircraft. SI units throughout; angles in radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AircraftParams {
    /// Mass (kg).
    pub mass_kg: f64,
    /// Moment of inertia about body x (kg m^2).
    pub jx_kgm2: f64,
    /// Moment of inertia about body y (kg m^2).
    pub jy_kgm2: f64,
    /// Moment of inertia about body z (kg m^2).
    pub jz_kgm2: f64,
    /// Product of inertia J_xz (kg m^2).
    pub jxz_kgm2: f64,
    /// Wing planform area (m^2).
    pub wing_area_m2: f64,
    /// Wing span (m).
    pub span_m: f64,
    /// Mean aerodynamic chord (m).
    pub chord_m: f64,
    /// Air density (kg/m^3), taken constant over the flight.
    pub air_density_kgm3: f64,
    /// Oswald efficiency factor.
    pub oswald_efficiency: f64,
    /// Gravitational acceleration (m/s^2).
    pub gravity_mps2: f64,
    /// Longitudinal aerodynamic coefficients.
    pub longitudinal: LongitudinalCoefficients,
    /// Lateral-directional aerodynamic coefficients.
    pub lateral: LateralCoefficients,
    /// Motor and propeller.
    pub propulsion: PropulsionParams,
    /// Control-surface deflection limits.
    pub limits: ControlLimits,
}

/// Longitudinal coefficients (lift, drag, pitching moment). Rate derivatives are per unit of the
/// non-dimensional rate `q c / (2 Va)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LongitudinalCoefficients {
    /// Lift coefficient at zero angle of attack.
    pub c_l_0: f64,
    /// Drag coefficient at zero angle of attack (linear drag model; the plant uses the induced-drag
    /// polar instead, see `sim_proc::aero`, and keeps this for reference).
    pub c_d_0: f64,
    /// Pitching-moment coefficient at zero angle of attack.
    pub c_m_0: f64,
    /// Lift-curve slope (1/rad).
    pub c_l_alpha: f64,
    /// Drag slope of the linear drag model (1/rad); see `c_d_0`.
    pub c_d_alpha: f64,
    /// Pitching-moment slope (1/rad).
    pub c_m_alpha: f64,
    /// Lift due to pitch rate.
    pub c_l_q: f64,
    /// Drag due to pitch rate.
    pub c_d_q: f64,
    /// Pitch damping.
    pub c_m_q: f64,
    /// Lift due to elevator (1/rad).
    pub c_l_delta_e: f64,
    /// Drag due to elevator (1/rad).
    pub c_d_delta_e: f64,
    /// Pitching moment due to elevator (1/rad).
    pub c_m_delta_e: f64,
    /// Sharpness of the stall blend sigma(alpha).
    pub stall_blend_rate: f64,
    /// Angle of attack at which the lift blends to the flat-plate model (rad).
    pub stall_alpha_rad: f64,
    /// Parasitic drag coefficient.
    pub c_d_p: f64,
}

/// Lateral-directional coefficients (side force, rolling and yawing moment). Rate derivatives are
/// per unit of the non-dimensional rates `p b / (2 Va)` and `r b / (2 Va)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LateralCoefficients {
    /// Side force at zero sideslip.
    pub c_y_0: f64,
    /// Rolling moment at zero sideslip.
    pub c_ell_0: f64,
    /// Yawing moment at zero sideslip.
    pub c_n_0: f64,
    /// Side force due to sideslip (1/rad).
    pub c_y_beta: f64,
    /// Rolling moment due to sideslip, dihedral effect (1/rad).
    pub c_ell_beta: f64,
    /// Yawing moment due to sideslip, weathercock stability (1/rad).
    pub c_n_beta: f64,
    /// Side force due to roll rate.
    pub c_y_p: f64,
    /// Roll damping.
    pub c_ell_p: f64,
    /// Yawing moment due to roll rate.
    pub c_n_p: f64,
    /// Side force due to yaw rate.
    pub c_y_r: f64,
    /// Rolling moment due to yaw rate.
    pub c_ell_r: f64,
    /// Yaw damping.
    pub c_n_r: f64,
    /// Side force due to aileron (1/rad).
    pub c_y_delta_a: f64,
    /// Rolling moment due to aileron (1/rad).
    pub c_ell_delta_a: f64,
    /// Yawing moment due to aileron, adverse yaw (1/rad).
    pub c_n_delta_a: f64,
    /// Side force due to rudder (1/rad).
    pub c_y_delta_r: f64,
    /// Rolling moment due to rudder (1/rad).
    pub c_ell_delta_r: f64,
    /// Yawing moment due to rudder (1/rad).
    pub c_n_delta_r: f64,
}

/// Electric motor and propeller (Beard & McLain, supplement to chapter 4: the motor speed follows
/// from the balance of motor and propeller torque, a quadratic in the propeller speed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PropulsionParams {
    /// Propeller diameter (m).
    pub prop_diameter_m: f64,
    /// Motor back-EMF constant (V s/rad).
    pub kv_vs_per_rad: f64,
    /// Motor torque constant (N m/A).
    pub kq_nm_per_a: f64,
    /// Motor winding resistance (ohm).
    pub motor_resistance_ohm: f64,
    /// No-load current (A).
    pub no_load_current_a: f64,
    /// Battery voltage at full throttle (V).
    pub max_voltage_v: f64,
    /// Propeller torque coefficient polynomial in the advance ratio J: [C_Q0, C_Q1, C_Q2].
    pub c_q: [f64; 3],
    /// Propeller thrust coefficient polynomial in the advance ratio J: [C_T0, C_T1, C_T2].
    pub c_t: [f64; 3],
}

/// Deflection and throttle limits of the actuators.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlLimits {
    /// Maximum elevator deflection magnitude (rad).
    pub elevator_max_rad: f64,
    /// Maximum aileron deflection magnitude (rad).
    pub aileron_max_rad: f64,
    /// Maximum rudder deflection magnitude (rad).
    pub rudder_max_rad: f64,
}

/// A parameter set that cannot describe a real aircraft.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamsError {
    /// A parameter is NaN or infinite.
    #[error("aircraft parameter `{0}` is not a finite number")]
    NotFinite(&'static str),
    /// A parameter that must be positive is zero or negative.
    #[error("aircraft parameter `{name}` must be positive, got {value}")]
    NotPositive {
        /// The field's name.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// The inertia tensor is not positive definite (Jx Jz <= Jxz^2).
    #[error("inertia tensor is not positive definite: Jx*Jz = {jx_jz} <= Jxz^2 = {jxz_sq}")]
    InertiaNotPositiveDefinite {
        /// Jx * Jz.
        jx_jz: f64,
        /// Jxz squared.
        jxz_sq: f64,
    },
}

/// How a plant differs from the model its autopilot and MPC are designed from: factors on the
/// model's values, 1 where the model is right. The controllers never see it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mismatch {
    /// Mass, and the three inertias and J_xz with it: the same airframe, everything in it
    /// heavier (or lighter) in proportion.
    pub mass: f64,
    /// Propeller thrust at a given propeller speed and advance ratio (the thrust coefficients
    /// C_T); the torque, so the motor's speed, is as modelled.
    pub thrust: f64,
}

impl Mismatch {
    /// The plant is the model.
    pub const NONE: Mismatch = Mismatch {
        mass: 1.0,
        thrust: 1.0,
    };

    /// Whether the plant is the model.
    pub fn is_none(&self) -> bool {
        *self == Self::NONE
    }

    /// The plant that `model` is off by this much from.
    pub fn apply(&self, model: &AircraftParams) -> AircraftParams {
        let mut plant = model.clone();
        plant.mass_kg *= self.mass;
        plant.jx_kgm2 *= self.mass;
        plant.jy_kgm2 *= self.mass;
        plant.jz_kgm2 *= self.mass;
        plant.jxz_kgm2 *= self.mass;
        for c in &mut plant.propulsion.c_t {
            *c *= self.thrust;
        }
        plant
    }
}

/// One vehicle's airframe: the model its autopilot's gains and the MPC's checks are derived
/// from, and the plant that flies (the model, unless a mismatch is set).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Airframe {
    /// What the vehicle's controllers know of it.
    pub model: AircraftParams,
    /// How the plant differs from the model.
    pub mismatch: Mismatch,
    /// What the plant flies: `mismatch` applied to `model`.
    pub plant: AircraftParams,
}

impl Airframe {
    /// `model`, flown off by `mismatch`.
    pub fn new(model: AircraftParams, mismatch: Mismatch) -> Self {
        let plant = mismatch.apply(&model);
        Self {
            model,
            mismatch,
            plant,
        }
    }
}

impl AircraftParams {
    /// The Aerosonde UAV (Beard & McLain, "Small Unmanned Aircraft" (2012), and their `mavsim`
    /// code's `aerosonde_parameters.py`).
    pub fn aerosonde() -> Self {
        let ncells = 12.0;
        // KV given in the source as (1/145 RPM/V) converted to V s/rad; KQ equals KV in SI units.
        let kv = (1.0 / 145.0) * 60.0 / (2.0 * std::f64::consts::PI);
        Self {
            mass_kg: 11.0,
            jx_kgm2: 0.8244,
            jy_kgm2: 1.135,
            jz_kgm2: 1.759,
            jxz_kgm2: 0.1204,
            wing_area_m2: 0.55,
            span_m: 2.8956,
            chord_m: 0.18994,
            air_density_kgm3: 1.2682,
            oswald_efficiency: 0.9,
            gravity_mps2: 9.81,
            longitudinal: LongitudinalCoefficients {
                c_l_0: 0.23,
                c_d_0: 0.043,
                c_m_0: 0.0135,
                c_l_alpha: 5.61,
                c_d_alpha: 0.03,
                c_m_alpha: -2.74,
                c_l_q: 7.95,
                c_d_q: 0.0,
                c_m_q: -38.21,
                c_l_delta_e: 0.13,
                c_d_delta_e: 0.0135,
                c_m_delta_e: -0.99,
                stall_blend_rate: 50.0,
                stall_alpha_rad: 0.47,
                c_d_p: 0.0,
            },
            lateral: LateralCoefficients {
                c_y_0: 0.0,
                c_ell_0: 0.0,
                c_n_0: 0.0,
                c_y_beta: -0.98,
                c_ell_beta: -0.13,
                c_n_beta: 0.073,
                c_y_p: 0.0,
                c_ell_p: -0.51,
                c_n_p: 0.069,
                c_y_r: 0.0,
                c_ell_r: 0.25,
                c_n_r: -0.095,
                c_y_delta_a: 0.075,
                c_ell_delta_a: 0.17,
                c_n_delta_a: -0.011,
                c_y_delta_r: 0.19,
                c_ell_delta_r: 0.0024,
                c_n_delta_r: -0.069,
            },
            propulsion: PropulsionParams {
                prop_diameter_m: 20.0 * 0.0254,
                kv_vs_per_rad: kv,
                kq_nm_per_a: kv,
                motor_resistance_ohm: 0.042,
                no_load_current_a: 1.5,
                max_voltage_v: 3.7 * ncells,
                c_q: [0.005230, 0.004970, -0.01664],
                c_t: [0.09357, -0.06044, -0.1079],
            },
            // Beard & McLain chapter 6: elevator and aileron limited to +-45 deg; the rudder the same.
            limits: ControlLimits {
                elevator_max_rad: 45f64.to_radians(),
                aileron_max_rad: 45f64.to_radians(),
                rudder_max_rad: 45f64.to_radians(),
            },
        }
    }

    /// Wing aspect ratio b^2 / S.
    pub fn aspect_ratio(&self) -> f64 {
        self.span_m * self.span_m / self.wing_area_m2
    }

    /// Checks that every number is finite, that the physical sizes are positive and that the
    /// inertia tensor is positive definite.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let positive = [
            ("mass_kg", self.mass_kg),
            ("jx_kgm2", self.jx_kgm2),
            ("jy_kgm2", self.jy_kgm2),
            ("jz_kgm2", self.jz_kgm2),
            ("wing_area_m2", self.wing_area_m2),
            ("span_m", self.span_m),
            ("chord_m", self.chord_m),
            ("air_density_kgm3", self.air_density_kgm3),
            ("oswald_efficiency", self.oswald_efficiency),
            ("gravity_mps2", self.gravity_mps2),
            (
                "propulsion.prop_diameter_m",
                self.propulsion.prop_diameter_m,
            ),
            ("propulsion.kv_vs_per_rad", self.propulsion.kv_vs_per_rad),
            ("propulsion.kq_nm_per_a", self.propulsion.kq_nm_per_a),
            (
                "propulsion.motor_resistance_ohm",
                self.propulsion.motor_resistance_ohm,
            ),
            ("propulsion.max_voltage_v", self.propulsion.max_voltage_v),
            // The motor-speed quadratic divides by C_Q0; a propeller without it has no torque.
            ("propulsion.c_q[0]", self.propulsion.c_q[0]),
            ("limits.elevator_max_rad", self.limits.elevator_max_rad),
            ("limits.aileron_max_rad", self.limits.aileron_max_rad),
            ("limits.rudder_max_rad", self.limits.rudder_max_rad),
        ];
        for (name, value) in positive {
            if !value.is_finite() {
                return Err(ParamsError::NotFinite(name));
            }
            if value <= 0.0 {
                return Err(ParamsError::NotPositive { name, value });
            }
        }
        let lo = &self.longitudinal;
        let la = &self.lateral;
        let p = &self.propulsion;
        let finite = [
            ("jxz_kgm2", self.jxz_kgm2),
            ("longitudinal.c_l_0", lo.c_l_0),
            ("longitudinal.c_d_0", lo.c_d_0),
            ("longitudinal.c_m_0", lo.c_m_0),
            ("longitudinal.c_l_alpha", lo.c_l_alpha),
            ("longitudinal.c_d_alpha", lo.c_d_alpha),
            ("longitudinal.c_m_alpha", lo.c_m_alpha),
            ("longitudinal.c_l_q", lo.c_l_q),
            ("longitudinal.c_d_q", lo.c_d_q),
            ("longitudinal.c_m_q", lo.c_m_q),
            ("longitudinal.c_l_delta_e", lo.c_l_delta_e),
            ("longitudinal.c_d_delta_e", lo.c_d_delta_e),
            ("longitudinal.c_m_delta_e", lo.c_m_delta_e),
            ("longitudinal.stall_blend_rate", lo.stall_blend_rate),
            ("longitudinal.stall_alpha_rad", lo.stall_alpha_rad),
            ("longitudinal.c_d_p", lo.c_d_p),
            ("lateral.c_y_0", la.c_y_0),
            ("lateral.c_ell_0", la.c_ell_0),
            ("lateral.c_n_0", la.c_n_0),
            ("lateral.c_y_beta", la.c_y_beta),
            ("lateral.c_ell_beta", la.c_ell_beta),
            ("lateral.c_n_beta", la.c_n_beta),
            ("lateral.c_y_p", la.c_y_p),
            ("lateral.c_ell_p", la.c_ell_p),
            ("lateral.c_n_p", la.c_n_p),
            ("lateral.c_y_r", la.c_y_r),
            ("lateral.c_ell_r", la.c_ell_r),
            ("lateral.c_n_r", la.c_n_r),
            ("lateral.c_y_delta_a", la.c_y_delta_a),
            ("lateral.c_ell_delta_a", la.c_ell_delta_a),
            ("lateral.c_n_delta_a", la.c_n_delta_a),
            ("lateral.c_y_delta_r", la.c_y_delta_r),
            ("lateral.c_ell_delta_r", la.c_ell_delta_r),
            ("lateral.c_n_delta_r", la.c_n_delta_r),
            ("propulsion.no_load_current_a", p.no_load_current_a),
            ("propulsion.c_q[1]", p.c_q[1]),
            ("propulsion.c_q[2]", p.c_q[2]),
            ("propulsion.c_t[0]", p.c_t[0]),
            ("propulsion.c_t[1]", p.c_t[1]),
            ("propulsion.c_t[2]", p.c_t[2]),
        ];
        if let Some((name, _)) = finite.iter().find(|(_, v)| !v.is_finite()) {
            return Err(ParamsError::NotFinite(name));
        }
        let jx_jz = self.jx_kgm2 * self.jz_kgm2;
        let jxz_sq = self.jxz_kgm2 * self.jxz_kgm2;
        if jx_jz <= jxz_sq {
            return Err(ParamsError::InertiaNotPositiveDefinite { jx_jz, jxz_sq });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aerosonde_is_valid() {
        assert_eq!(AircraftParams::aerosonde().validate(), Ok(()));
    }

    #[test]
    fn parameters_round_trip_through_toml_and_unknown_keys_are_refused() {
        let p = AircraftParams::aerosonde();
        let text = toml::to_string(&p).unwrap();
        let back: AircraftParams = toml::from_str(&text).unwrap();
        assert_eq!(back, p);
        let typo = text.replace("mass_kg", "mass_kgs");
        let err = toml::from_str::<AircraftParams>(&typo).unwrap_err();
        assert!(err.to_string().contains("mass_kgs"), "{err}");
    }

    #[test]
    fn nan_and_non_positive_parameters_are_rejected() {
        let mut p = AircraftParams::aerosonde();
        p.mass_kg = 0.0;
        assert!(matches!(
            p.validate(),
            Err(ParamsError::NotPositive {
                name: "mass_kg",
                ..
            })
        ));
        let mut p = AircraftParams::aerosonde();
        p.lateral.c_n_r = f64::NAN;
        assert_eq!(p.validate(), Err(ParamsError::NotFinite("lateral.c_n_r")));
        let mut p = AircraftParams::aerosonde();
        p.jxz_kgm2 = 2.0;
        assert!(matches!(
            p.validate(),
            Err(ParamsError::InertiaNotPositiveDefinite { .. })
        ));
    }
}
