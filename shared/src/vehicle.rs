//! The state of one aircraft as the controllers read it, together with the air data derived from
//! it: the true state, or with `[sensors]` the navigation estimate (the `nav` crate).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// One aircraft's state at one instant, in the form the autopilot and the MPC read it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// Simulated time this state refers to (s).
    pub time_s: f64,
    /// Position north, east, down from the scenario origin (m).
    pub position_ned_m: Vector3<f64>,
    /// Inertial velocity in NED (m/s).
    pub velocity_ned_mps: Vector3<f64>,
    /// Roll angle phi (rad).
    pub roll_rad: f64,
    /// Pitch angle theta (rad).
    pub pitch_rad: f64,
    /// Yaw (heading) angle psi (rad).
    pub yaw_rad: f64,
    /// Body angular rates p, q, r (rad/s).
    pub omega_body_rps: Vector3<f64>,
    /// Airspeed Va (m/s).
    pub airspeed_mps: f64,
    /// Angle of attack (rad).
    pub alpha_rad: f64,
    /// Sideslip angle (rad).
    pub beta_rad: f64,
    /// Course over ground chi, clockwise from north (rad).
    pub course_rad: f64,
    /// Flight-path angle gamma, positive climbing (rad).
    pub flight_path_rad: f64,
    /// Ground speed (m/s).
    pub ground_speed_mps: f64,
}

impl VehicleState {
    /// Straight and level flight at `time_s`: at `position_ned_m`, on course `course_rad` at
    /// `speed_mps` in still air, wings and nose level, no rates (an example's or a test's state).
    ///
    /// ```
    /// let s = shared::VehicleState::straight_and_level(0.0, nalgebra::Vector3::new(0.0, 0.0, -100.0), 0.0, 25.0);
    /// assert_eq!(s.altitude_m(), 100.0);
    /// assert_eq!(s.velocity_ned_mps.x, 25.0);
    /// ```
    pub fn straight_and_level(
        time_s: f64,
        position_ned_m: Vector3<f64>,
        course_rad: f64,
        speed_mps: f64,
    ) -> Self {
        let (sin, cos) = course_rad.sin_cos();
        Self {
            time_s,
            position_ned_m,
            velocity_ned_mps: Vector3::new(cos * speed_mps, sin * speed_mps, 0.0),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: course_rad,
            omega_body_rps: Vector3::zeros(),
            airspeed_mps: speed_mps,
            alpha_rad: 0.0,
            beta_rad: 0.0,
            course_rad,
            flight_path_rad: 0.0,
            ground_speed_mps: speed_mps,
        }
    }

    /// Altitude above the origin (m, positive up).
    pub fn altitude_m(&self) -> f64 {
        -self.position_ned_m.z
    }

    /// True when every field is a finite number.
    pub fn is_finite(&self) -> bool {
        self.time_s.is_finite()
            && self.position_ned_m.iter().all(|v| v.is_finite())
            && self.velocity_ned_mps.iter().all(|v| v.is_finite())
            && self.omega_body_rps.iter().all(|v| v.is_finite())
            && [
                self.roll_rad,
                self.pitch_rad,
                self.yaw_rad,
                self.airspeed_mps,
                self.alpha_rad,
                self.beta_rad,
                self.course_rad,
                self.flight_path_rad,
                self.ground_speed_mps,
            ]
            .iter()
            .all(|v| v.is_finite())
    }
}
