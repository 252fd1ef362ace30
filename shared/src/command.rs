//! The two commands that cross process boundaries: what the autopilot sends the actuators and what
//! the outer loop (MPC) asks of the autopilot.

use serde::{Deserialize, Serialize};

/// Control-surface deflections and throttle, as the autopilot commands them and the plant applies
/// them. Sign conventions of Beard & McLain's Aerosonde coefficients: positive elevator pitches
/// nose down (C_m_delta_e < 0), positive aileron rolls right wing down (C_ell_delta_a > 0),
/// positive rudder yaws nose left (C_n_delta_r < 0).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ActuatorCommand {
    /// Elevator deflection (rad).
    pub elevator_rad: f64,
    /// Aileron deflection (rad).
    pub aileron_rad: f64,
    /// Rudder deflection (rad).
    pub rudder_rad: f64,
    /// Throttle, 0 (off) to 1 (full).
    pub throttle: f64,
}

impl ActuatorCommand {
    /// True when every field is a finite number.
    pub fn is_finite(&self) -> bool {
        self.elevator_rad.is_finite()
            && self.aileron_rad.is_finite()
            && self.rudder_rad.is_finite()
            && self.throttle.is_finite()
    }
}

/// What the outer loop asks of the autopilot: hold an airspeed, a course and an altitude.
///
/// `climb_rate_mps` (positive up) and `roll_feedforward_rad` are optional feed-forward terms a
/// planner that knows its own future (the MPC) can add so that the autopilot does not wait for an
/// error to build up; `None` means no feed-forward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GuidanceCommand {
    /// Commanded airspeed (m/s).
    pub airspeed_mps: f64,
    /// Commanded course over ground, clockwise from north (rad).
    pub course_rad: f64,
    /// Commanded altitude above the NED origin (m, positive up).
    pub altitude_m: f64,
    /// Feed-forward climb rate (m/s, positive up).
    pub climb_rate_mps: Option<f64>,
    /// Feed-forward bank angle (rad, positive right wing down).
    pub roll_feedforward_rad: Option<f64>,
}

impl GuidanceCommand {
    /// A command with no feed-forward terms.
    pub fn hold(airspeed_mps: f64, course_rad: f64, altitude_m: f64) -> Self {
        Self {
            airspeed_mps,
            course_rad,
            altitude_m,
            climb_rate_mps: None,
            roll_feedforward_rad: None,
        }
    }

    /// True when every present field is a finite number.
    pub fn is_finite(&self) -> bool {
        self.airspeed_mps.is_finite()
            && self.course_rad.is_finite()
            && self.altitude_m.is_finite()
            && self.climb_rate_mps.is_none_or(f64::is_finite)
            && self.roll_feedforward_rad.is_none_or(f64::is_finite)
    }
}
