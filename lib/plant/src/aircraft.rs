//! The plant: one aircraft's rigid body, its forces and the wind it flies through, advanced by RK4
//! at a fixed physics step.

use crate::wind::WindModel;
use aircraft_model::air_data::{WindSample, vehicle_state};
use aircraft_model::forces::{ForcesMoments, forces_moments};
use aircraft_model::rigid_body::{MassProperties, derivatives, rk4_step};
use aircraft_model::state::RigidBodyState;
use shared::aircraft::ControlLimits;
use shared::{ActuatorCommand, AircraftParams, ParamsError, VehicleState};
use thiserror::Error;

/// Default physics step (s): 1 kHz (`docs/ARCHITECTURE.md`, "Data flow and rates").
pub const DEFAULT_PHYSICS_STEP_S: f64 = 0.001;

/// Why a plant could not be built or stepped.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlantError {
    /// The aircraft parameters are not physical.
    #[error(transparent)]
    Params(#[from] ParamsError),
    /// The physics step is not a positive finite number.
    #[error("physics step must be a finite number > 0 s, got {0}")]
    BadStep(f64),
    /// The initial state holds NaN or infinity, or a zero quaternion.
    #[error("initial state is not finite or its attitude quaternion is zero")]
    BadInitialState,
    /// An actuator command holds NaN or infinity; the previous command stays in force.
    #[error("actuator command is not finite: {0:?}")]
    NonFiniteCommand(ActuatorCommand),
    /// The gust filters were discretised for another step than the plant's.
    #[error("wind model steps every {wind_step_s} s but the plant every {physics_step_s} s")]
    WindStepMismatch {
        /// The wind model's step (s).
        wind_step_s: f64,
        /// The plant's physics step (s).
        physics_step_s: f64,
    },
    /// A step produced a non-finite state; the plant keeps the last finite one.
    #[error("the state diverged (not finite) at t = {time_s} s; last finite state kept")]
    Diverged {
        /// Simulated time of the failed step (s).
        time_s: f64,
    },
}

/// Clamps each surface to its deflection limit and the throttle to [0, 1].
pub fn saturate(cmd: &ActuatorCommand, limits: &ControlLimits) -> ActuatorCommand {
    ActuatorCommand {
        elevator_rad: cmd
            .elevator_rad
            .clamp(-limits.elevator_max_rad, limits.elevator_max_rad),
        aileron_rad: cmd
            .aileron_rad
            .clamp(-limits.aileron_max_rad, limits.aileron_max_rad),
        rudder_rad: cmd
            .rudder_rad
            .clamp(-limits.rudder_max_rad, limits.rudder_max_rad),
        throttle: cmd.throttle.clamp(0.0, 1.0),
    }
}

/// One simulated aircraft.
#[derive(Debug, Clone)]
pub struct Aircraft {
    params: AircraftParams,
    mass: MassProperties,
    state: RigidBodyState,
    command: ActuatorCommand,
    wind: WindModel,
    wind_now: WindSample,
    step_s: f64,
    steps: u64,
}

impl Aircraft {
    /// A plant starting at `initial` with controls `command`, stepped every `step_s` seconds.
    pub fn new(
        params: AircraftParams,
        initial: RigidBodyState,
        command: ActuatorCommand,
        wind: WindModel,
        step_s: f64,
    ) -> Result<Self, PlantError> {
        params.validate()?;
        if !step_s.is_finite() || step_s <= 0.0 {
            return Err(PlantError::BadStep(step_s));
        }
        if !initial.is_finite() || initial.attitude.norm() == 0.0 {
            return Err(PlantError::BadInitialState);
        }
        if !command.is_finite() {
            return Err(PlantError::NonFiniteCommand(command));
        }
        if wind.step_s() != step_s {
            return Err(PlantError::WindStepMismatch {
                wind_step_s: wind.step_s(),
                physics_step_s: step_s,
            });
        }
        let mut state = initial;
        state.attitude = state.attitude.normalize();
        let wind_now = wind.sample();
        Ok(Self {
            mass: MassProperties::of(&params),
            command: saturate(&command, &params.limits),
            params,
            state,
            wind,
            wind_now,
            step_s,
            steps: 0,
        })
    }

    /// Sets the controls applied from the next step on, saturated to the actuator limits. A
    /// non-finite command is refused and the previous one stays.
    pub fn set_command(&mut self, cmd: &ActuatorCommand) -> Result<(), PlantError> {
        if !cmd.is_finite() {
            return Err(PlantError::NonFiniteCommand(*cmd));
        }
        self.command = saturate(cmd, &self.params.limits);
        Ok(())
    }

    /// Advances one physics step: RK4 with the wind and controls held over the step. A step
    /// that would leave a non-finite state is refused: the state and the clock stay where they
    /// were.
    pub fn step(&mut self) -> Result<(), PlantError> {
        let (params, mass, wind, cmd) = (&self.params, &self.mass, &self.wind_now, &self.command);
        let next = rk4_step(&self.state, self.step_s, |x| {
            derivatives(mass, x, &forces_moments(params, x, wind, cmd).total)
        });
        if !next.is_finite() {
            return Err(PlantError::Diverged {
                time_s: self.time_s() + self.step_s,
            });
        }
        self.state = next;
        self.steps += 1;
        self.wind_now = self.wind.step();
        Ok(())
    }

    /// One control period: applies `command` (if one came; a refused one leaves the previous
    /// in force) and takes `physics_steps` steps under it. Returns whether a command was applied.
    /// The in-process loop and the sim process both advance the plant by this.
    pub fn fly_period(
        &mut self,
        command: Option<&ActuatorCommand>,
        physics_steps: u64,
    ) -> Result<bool, PlantError> {
        let applied = command.is_some_and(|c| self.set_command(c).is_ok());
        for _ in 0..physics_steps {
            self.step()?;
        }
        Ok(applied)
    }

    /// Simulated time (s): steps taken times the step, so it never drifts.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.step_s
    }

    /// The physics step (s).
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// The rigid-body state.
    pub fn state(&self) -> &RigidBodyState {
        &self.state
    }

    /// The controls in force (after saturation).
    pub fn command(&self) -> &ActuatorCommand {
        &self.command
    }

    /// The aircraft's parameters.
    pub fn params(&self) -> &AircraftParams {
        &self.params
    }

    /// The wind of the current step.
    pub fn wind(&self) -> &WindSample {
        &self.wind_now
    }

    /// Forces and moments at the current state.
    pub fn forces_moments(&self) -> ForcesMoments {
        forces_moments(&self.params, &self.state, &self.wind_now, &self.command)
    }

    /// The controllers' view of the current state.
    pub fn vehicle_state(&self) -> VehicleState {
        vehicle_state(self.time_s(), &self.state, &self.wind_now)
    }

    /// Everything the next step depends on besides the parameters: state, controls, clock and
    /// wind. [`Aircraft::restore`] on a plant built the same way continues exactly from it.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            state: self.state,
            command: self.command,
            steps: self.steps,
            gust: self.wind.gust().dynamic_state(),
        }
    }

    /// Puts the plant where `checkpoint` says. Refused (and nothing changed) if its state or
    /// controls are not finite or its attitude is zero.
    pub fn restore(&mut self, checkpoint: &Checkpoint) -> Result<(), PlantError> {
        let c = checkpoint;
        if !c.state.is_finite() || c.state.attitude.norm() == 0.0 {
            return Err(PlantError::BadInitialState);
        }
        if !c.command.is_finite() {
            return Err(PlantError::NonFiniteCommand(c.command));
        }
        let gust_finite = c.gust.filters.as_flattened().iter().all(|v| v.is_finite())
            && c.gust.gust_body_mps.iter().all(|v| v.is_finite());
        if !gust_finite {
            return Err(PlantError::BadInitialState);
        }
        self.state = c.state;
        self.state.attitude = self.state.attitude.normalize();
        self.command = saturate(&c.command, &self.params.limits);
        self.steps = c.steps;
        self.wind.gust_mut().restore(&c.gust);
        self.wind_now = self.wind.sample();
        Ok(())
    }
}

/// A plant's dynamic state ([`Aircraft::checkpoint`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checkpoint {
    /// The rigid-body state.
    pub state: RigidBodyState,
    /// The controls in force.
    pub command: ActuatorCommand,
    /// Physics steps taken.
    pub steps: u64,
    /// The gust generator's state.
    pub gust: crate::wind::GustState,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Quaternion, Vector3};

    /// Case 1 of the forces-and-moments check in Beard & McLain's `mavsim` code: the reference
    /// point and the forces, moments and derivatives published with it.
    fn reference() -> (RigidBodyState, ActuatorCommand) {
        let state = RigidBodyState {
            position_ned_m: Vector3::new(0.0, 0.0, -100.0),
            velocity_body_mps: Vector3::new(25.0, 0.0, 0.0),
            attitude: Quaternion::new(1.0, 0.0, 0.0, 0.0),
            omega_body_rps: Vector3::zeros(),
        };
        let cmd = ActuatorCommand {
            elevator_rad: -0.2,
            aileron_rad: 0.0,
            rudder_rad: 0.005,
            throttle: 0.5,
        };
        (state, cmd)
    }

    fn assert_rel(name: &str, got: f64, want: f64) {
        let rel = (got - want).abs() / want.abs();
        assert!(
            rel <= 1e-9,
            "{name}: got {got:.17}, want {want:.17}, relative error {rel:e}"
        );
    }

    #[test]
    fn reference_point_thrust_forces_and_moments() {
        let params = AircraftParams::aerosonde();
        let (x, cmd) = reference();
        let fm = forces_moments(&params, &x, &WindSample::default(), &cmd);
        assert_rel("T_p", fm.propeller.thrust_n, -12.43072534597213);
        assert_rel("Q_p", fm.propeller.torque_nm, -0.49879620097737787);
        let f = fm.total.force_body_n;
        let m = fm.total.moment_body_nm;
        assert_rel("fx", f.x, -12.109717001006562);
        assert_rel("fy", f.y, 0.20707328125);
        assert_rel("fz", f.z, 63.44373750624077);
        assert_rel("Mx", m.x, 0.5063701133123779);
        assert_rel("My", m.y, 8.75643373378125);
        assert_rel("Mz", m.z, -0.21774997963125006);
    }

    #[test]
    fn reference_point_state_derivatives() {
        let params = AircraftParams::aerosonde();
        let (x, cmd) = reference();
        let fm = forces_moments(&params, &x, &WindSample::default(), &cmd);
        let d = derivatives(&MassProperties::of(&params), &x, &fm.total);
        assert_rel("north_dot", d.position_ned_mps.x, 25.0);
        assert_eq!(d.position_ned_mps.y, 0.0);
        assert_eq!(d.position_ned_mps.z, 0.0);
        assert_rel("u_dot", d.velocity_body_mps2.x, -1.1008833637278692);
        assert_rel("v_dot", d.velocity_body_mps2.y, 0.01882484375);
        assert_rel("w_dot", d.velocity_body_mps2.z, 5.767612500567343);
        assert_eq!(d.attitude_per_s, Quaternion::new(0.0, 0.0, 0.0, 0.0));
        assert_rel("p_dot", d.omega_body_rps2.x, 0.6021690003674433);
        assert_rel("q_dot", d.omega_body_rps2.y, 7.714919589234582);
        assert_rel("r_dot", d.omega_body_rps2.z, -0.08257466286924951);
    }

    #[test]
    fn commands_are_saturated_and_nan_is_refused() {
        let params = AircraftParams::aerosonde();
        let (x, cmd) = reference();
        let mut plant =
            Aircraft::new(params, x, cmd, WindModel::calm(0.001).unwrap(), 0.001).unwrap();
        plant
            .set_command(&ActuatorCommand {
                elevator_rad: 2.0,
                aileron_rad: -2.0,
                rudder_rad: 0.1,
                throttle: 1.5,
            })
            .unwrap();
        let c = *plant.command();
        assert_eq!(c.elevator_rad, 45f64.to_radians());
        assert_eq!(c.aileron_rad, -45f64.to_radians());
        assert_eq!(c.throttle, 1.0);
        let bad = ActuatorCommand {
            throttle: f64::NAN,
            ..c
        };
        assert!(plant.set_command(&bad).is_err());
        assert_eq!(*plant.command(), c);
    }

    #[test]
    fn a_diverging_step_is_refused_and_the_last_finite_state_kept() {
        let (mut x, cmd) = reference();
        x.velocity_body_mps = Vector3::new(1e200, 0.0, 0.0);
        let mut plant = Aircraft::new(
            AircraftParams::aerosonde(),
            x,
            cmd,
            WindModel::calm(0.001).unwrap(),
            0.001,
        )
        .unwrap();
        assert_eq!(plant.step(), Err(PlantError::Diverged { time_s: 0.001 }));
        assert_eq!(plant.state().velocity_body_mps.x, 1e200);
        assert_eq!(plant.time_s(), 0.0);
    }

    #[test]
    fn wind_discretised_for_another_step_is_refused() {
        let (x, cmd) = reference();
        let err = Aircraft::new(
            AircraftParams::aerosonde(),
            x,
            cmd,
            WindModel::calm(0.1).unwrap(),
            0.001,
        )
        .unwrap_err();
        assert!(matches!(err, PlantError::WindStepMismatch { .. }));
    }

    #[test]
    fn bad_step_is_rejected() {
        let (x, cmd) = reference();
        let err = Aircraft::new(
            AircraftParams::aerosonde(),
            x,
            cmd,
            WindModel::calm(0.001).unwrap(),
            0.0,
        )
        .unwrap_err();
        assert_eq!(err, PlantError::BadStep(0.0));
    }
}
