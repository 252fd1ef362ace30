//! The inner loop: successive loop closure from guidance commands (airspeed, course, altitude) to
//! elevator, aileron, rudder and throttle (Beard & McLain, "Small Unmanned Aircraft" (2012),
//! chapter 6).
//!
//! ```text
//! course chi_c --PI--> bank phi_c (+ roll feed-forward, +-30 deg) --PD, rate p--> aileron (+-45 deg)
//! yaw rate r --washout--> yaw damper ------------------------------------------> rudder
//! altitude h_c (held to h +- band) --PI--> pitch theta_c (+ climb feed-forward, +-30 deg)
//!                                                 --PD, rate q--> elevator (+-45 deg)
//! airspeed Va_c --PI--> throttle [0, 1]
//! ```
//!
//! The design trim's controls, roll and pitch are feed-forward offsets, so the integrators carry only
//! the departure from the design point and a start at trim is free of transients.

use crate::design::{DesignError, DesignParams, Gains, design};
use crate::pid::{Pid, Washout};
use shared::{ActuatorCommand, AircraftParams, GuidanceCommand, VehicleState};
use std::f64::consts::PI;
use thiserror::Error;

/// Why an autopilot could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AutopilotError {
    /// The gain design failed.
    #[error(transparent)]
    Design(#[from] DesignError),
    /// The control step is not a positive finite number.
    #[error("autopilot step must be a finite number > 0 s, got {0}")]
    BadStep(f64),
    /// A state or command given to a step held NaN or infinity, or a non-positive airspeed; the
    /// step was refused and no loop state changed.
    #[error("autopilot input is not finite (or airspeed not positive); step refused")]
    BadInput,
}

/// The inner-loop set-points of one step, for telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InnerTargets {
    /// Bank command (rad).
    pub roll_cmd_rad: f64,
    /// Pitch command (rad).
    pub pitch_cmd_rad: f64,
    /// Altitude command after the band (m).
    pub altitude_cmd_m: f64,
}

/// The autopilot of one aircraft.
#[derive(Debug, Clone)]
pub struct Autopilot {
    gains: Gains,
    design: DesignParams,
    trim_command: ActuatorCommand,
    trim_pitch_rad: f64,
    trim_roll_rad: f64,
    rudder_limit_rad: f64,
    gravity_mps2: f64,
    roll: Pid,
    course: Pid,
    yaw_washout: Washout,
    pitch: Pid,
    altitude: Pid,
    airspeed: Pid,
    targets: InnerTargets,
}

/// Wraps an angle to [-pi, pi).
pub fn wrap_angle(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

impl Autopilot {
    /// Designs the gains for `params` with `design` and builds the loops for a step of `step_s`.
    pub fn new(
        params: &AircraftParams,
        design_params: &DesignParams,
        step_s: f64,
    ) -> Result<Self, AutopilotError> {
        if !step_s.is_finite() || step_s <= 0.0 {
            return Err(AutopilotError::BadStep(step_s));
        }
        let (gains, trim) = design(params, design_params)?;
        let g = &gains;
        let lim = &params.limits;
        let d = design_params;
        Ok(Self {
            roll: Pid::new(
                g.roll_kp,
                0.0,
                g.roll_kd,
                -lim.aileron_max_rad,
                lim.aileron_max_rad,
                step_s,
            ),
            course: Pid::new(
                g.course_kp,
                g.course_ki,
                0.0,
                -d.bank_limit_rad,
                d.bank_limit_rad,
                step_s,
            ),
            yaw_washout: Washout::new(d.yaw_washout_rps, step_s),
            pitch: Pid::new(
                g.pitch_kp,
                0.0,
                g.pitch_kd,
                -lim.elevator_max_rad,
                lim.elevator_max_rad,
                step_s,
            ),
            altitude: Pid::new(
                g.altitude_kp,
                g.altitude_ki,
                0.0,
                -d.pitch_limit_rad,
                d.pitch_limit_rad,
                step_s,
            ),
            airspeed: Pid::new(g.airspeed_kp, g.airspeed_ki, 0.0, 0.0, 1.0, step_s),
            gains,
            design: *design_params,
            trim_command: trim.command,
            trim_pitch_rad: trim.euler.pitch_rad,
            trim_roll_rad: trim.euler.roll_rad,
            rudder_limit_rad: lim.rudder_max_rad,
            gravity_mps2: params.gravity_mps2,
            targets: InnerTargets::default(),
        })
    }

    /// The designed gains.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The design parameters.
    pub fn design(&self) -> &DesignParams {
        &self.design
    }

    /// The inner set-points of the last step.
    pub fn targets(&self) -> &InnerTargets {
        &self.targets
    }

    /// Clears every integrator and filter; the yaw damper starts from the current yaw rate.
    pub fn reset(&mut self, state: &VehicleState) {
        self.roll.reset();
        self.course.reset();
        self.pitch.reset();
        self.altitude.reset();
        self.airspeed.reset();
        self.yaw_washout.reset(state.omega_body_rps.z);
    }

    /// One control step. Allocation-free; pure given its inputs and the loops' own state.
    ///
    /// A non-finite state or command (or a non-positive airspeed) is refused with
    /// [`AutopilotError::BadInput`] before any integrator or filter moves, so one bad sample
    /// cannot poison the loops.
    pub fn step(
        &mut self,
        cmd: &GuidanceCommand,
        state: &VehicleState,
    ) -> Result<ActuatorCommand, AutopilotError> {
        if !cmd.is_finite() || !state.is_finite() || state.airspeed_mps <= 0.0 {
            return Err(AutopilotError::BadInput);
        }
        let (p, q, r) = (
            state.omega_body_rps.x,
            state.omega_body_rps.y,
            state.omega_body_rps.z,
        );

        // Lateral: course -> bank -> aileron; yaw damper on the rudder.
        let course_error = wrap_angle(cmd.course_rad - state.course_rad);
        let roll_cmd = self.course.update(
            course_error,
            0.0,
            self.trim_roll_rad + cmd.roll_feedforward_rad.unwrap_or(0.0),
        );
        let aileron = self
            .roll
            .update(roll_cmd - state.roll_rad, p, self.trim_command.aileron_rad);
        let rudder = (self.trim_command.rudder_rad
            - self.gains.yaw_damper_kr * self.yaw_washout.update(r))
        .clamp(-self.rudder_limit_rad, self.rudder_limit_rad);

        // Longitudinal: altitude (held to a band) -> pitch -> elevator; airspeed -> throttle.
        let h = state.altitude_m();
        let band = self.gains.altitude_band_m;
        let altitude_cmd = cmd.altitude_m.clamp(h - band, h + band);
        let va = state.airspeed_mps;
        // A steady climb at the trim's angle of attack pitches up by the flight-path angle
        // gamma = asin(h_dot / Va) and needs no more elevator than level flight, so gamma itself
        // is the pitch feed-forward; the weight's component along the path, m g sin(gamma), is
        // the extra thrust, g sin(gamma) / a_V2 of throttle.
        let climb_gamma = cmd
            .climb_rate_mps
            .map_or(0.0, |c| (c / va).clamp(-1.0, 1.0).asin());
        // While the command is clipped to the band the aircraft is climbing or descending toward
        // it, not holding it: the integrator does not wind up over a long climb. It may still
        // unwind (integrate an error of the opposite sign to its value): an integral built up in
        // other conditions (say, holding altitude slow, nose high) and then frozen could otherwise
        // outweigh the band's proportional term and hold the aircraft outside the band for good.
        let altitude_error = altitude_cmd - h;
        let inside_band = altitude_cmd == cmd.altitude_m;
        let unwinding = altitude_error * self.altitude.integrator() < 0.0;
        let pitch_cmd = self.altitude.update_with(
            altitude_error,
            0.0,
            self.trim_pitch_rad + climb_gamma,
            inside_band || unwinding,
        );
        let throttle_ff = self.trim_command.throttle
            + self.gravity_mps2 * climb_gamma.sin() / self.gains.transfer_functions.a_v2;
        let elevator = self.pitch.update(
            pitch_cmd - state.pitch_rad,
            q,
            self.trim_command.elevator_rad,
        );
        let throttle =
            self.airspeed
                .update(cmd.airspeed_mps - state.airspeed_mps, 0.0, throttle_ff);

        self.targets = InnerTargets {
            roll_cmd_rad: roll_cmd,
            pitch_cmd_rad: pitch_cmd,
            altitude_cmd_m: altitude_cmd,
        };
        Ok(ActuatorCommand {
            elevator_rad: elevator,
            aileron_rad: aileron,
            rudder_rad: rudder,
            throttle,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Level at 100 m, 25 m/s, heading north.
    fn level_state() -> VehicleState {
        use nalgebra::Vector3;
        VehicleState {
            time_s: 0.0,
            position_ned_m: Vector3::new(0.0, 0.0, -100.0),
            velocity_ned_mps: Vector3::new(25.0, 0.0, 0.0),
            roll_rad: 0.0,
            pitch_rad: 0.05,
            yaw_rad: 0.0,
            omega_body_rps: Vector3::zeros(),
            airspeed_mps: 25.0,
            alpha_rad: 0.05,
            beta_rad: 0.0,
            course_rad: 0.0,
            flight_path_rad: 0.0,
            ground_speed_mps: 25.0,
        }
    }

    #[test]
    fn a_bad_sample_is_refused_and_leaves_the_loops_untouched() {
        let params = AircraftParams::aerosonde();
        let mut ap = Autopilot::new(&params, &DesignParams::default(), 0.005).unwrap();
        let state = level_state();
        let cmd = GuidanceCommand::hold(27.0, 0.3, 105.0);
        let mut twin = ap.clone();
        let bad_state = VehicleState {
            airspeed_mps: f64::NAN,
            ..state
        };
        assert_eq!(ap.step(&cmd, &bad_state), Err(AutopilotError::BadInput));
        let bad_cmd = GuidanceCommand {
            course_rad: f64::INFINITY,
            ..cmd
        };
        assert_eq!(ap.step(&bad_cmd, &state), Err(AutopilotError::BadInput));
        // Afterwards it answers exactly as an autopilot that never saw the bad samples.
        for _ in 0..100 {
            assert_eq!(ap.step(&cmd, &state), twin.step(&cmd, &state));
        }
        assert!(ap.step(&cmd, &state).unwrap().is_finite());
    }

    #[test]
    fn outside_the_band_the_altitude_integrator_unwinds_but_does_not_wind_up() {
        let params = AircraftParams::aerosonde();
        let mut ap = Autopilot::new(&params, &DesignParams::default(), 0.005).unwrap();
        let band = ap.gains().altitude_band_m;
        let state = level_state();
        // Held inside the band above the aircraft for 20 s, the integral builds up nose-up.
        let hold_above = GuidanceCommand::hold(25.0, 0.0, 100.0 + 0.5 * band);
        for _ in 0..4000 {
            ap.step(&hold_above, &state).unwrap();
        }
        let wound = ap.altitude.integrator();
        assert!(wound > 5.0, "integral {wound}");
        // Far above (clipped to the band): the integral must not grow further.
        for _ in 0..400 {
            ap.step(&GuidanceCommand::hold(25.0, 0.0, 150.0), &state)
                .unwrap();
        }
        assert_eq!(ap.altitude.integrator(), wound);
        // Far below: it unwinds at the band's rate. Over 400 steps of 5 ms the trapezoid gives
        // 399 full steps of -band (the first averages the error of +band before it).
        for _ in 0..400 {
            ap.step(&GuidanceCommand::hold(25.0, 0.0, 50.0), &state)
                .unwrap();
        }
        let unwound = ap.altitude.integrator();
        assert!(
            (wound - unwound - 399.0 * 0.005 * band).abs() < 1e-9,
            "{wound} -> {unwound}"
        );
    }

    #[test]
    fn wrap_angle_takes_the_short_way_round() {
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(0.1) - 0.1).abs() < 1e-12);
    }
}
