//! Air data and ground track: airspeed, angle of attack, sideslip, course, flight-path angle and
//! ground speed. Computed here and nowhere else.

use crate::state::RigidBodyState;
use nalgebra::Vector3;
use shared::VehicleState;

/// Wind acting on the aircraft at one instant: the steady part in NED and the gust in body axes
/// (the Dryden model is defined in body axes).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WindSample {
    /// Steady wind, NED (m/s): the direction the air moves towards.
    pub steady_ned_mps: Vector3<f64>,
    /// Gust, body axes (m/s).
    pub gust_body_mps: Vector3<f64>,
}

/// Airspeed and aerodynamic angles of the body relative to the air mass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirData {
    /// Velocity relative to the air, body axes: u_r, v_r, w_r (m/s).
    pub velocity_air_body_mps: Vector3<f64>,
    /// Airspeed Va = |v_air| (m/s).
    pub airspeed_mps: f64,
    /// Angle of attack atan2(w_r, u_r) (rad).
    pub alpha_rad: f64,
    /// Sideslip asin(v_r / Va) (rad); 0 at zero airspeed.
    pub beta_rad: f64,
}

impl AirData {
    /// Air data of a body moving with `state` through `wind`.
    pub fn of(state: &RigidBodyState, wind: &WindSample) -> Self {
        let wind_body = state.unit_attitude().inverse() * wind.steady_ned_mps + wind.gust_body_mps;
        Self::from_air_velocity(state.velocity_body_mps - wind_body)
    }

    /// Air data from the body-axis velocity relative to the air.
    pub fn from_air_velocity(velocity_air_body_mps: Vector3<f64>) -> Self {
        let v = velocity_air_body_mps;
        let airspeed_mps = v.norm();
        let alpha_rad = v.z.atan2(v.x);
        let beta_rad = if airspeed_mps > 0.0 {
            (v.y / airspeed_mps).clamp(-1.0, 1.0).asin()
        } else {
            0.0
        };
        Self {
            velocity_air_body_mps,
            airspeed_mps,
            alpha_rad,
            beta_rad,
        }
    }
}

/// Motion over the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTrack {
    /// Course chi = atan2(east rate, north rate) (rad).
    pub course_rad: f64,
    /// Flight-path angle gamma, positive climbing (rad).
    pub flight_path_rad: f64,
    /// Ground speed |v_ned| (m/s).
    pub ground_speed_mps: f64,
}

impl GroundTrack {
    /// Ground track of an inertial NED velocity.
    pub fn from_velocity_ned(v: &Vector3<f64>) -> Self {
        Self {
            course_rad: v.y.atan2(v.x),
            flight_path_rad: (-v.z).atan2(v.x.hypot(v.y)),
            ground_speed_mps: v.norm(),
        }
    }
}

/// The controllers' view of one aircraft at `time_s`.
pub fn vehicle_state(time_s: f64, state: &RigidBodyState, wind: &WindSample) -> VehicleState {
    let air = AirData::of(state, wind);
    let velocity_ned_mps = state.velocity_ned_mps();
    let track = GroundTrack::from_velocity_ned(&velocity_ned_mps);
    let euler = state.euler();
    VehicleState {
        time_s,
        position_ned_m: state.position_ned_m,
        velocity_ned_mps,
        roll_rad: euler.roll_rad,
        pitch_rad: euler.pitch_rad,
        yaw_rad: euler.yaw_rad,
        omega_body_rps: state.omega_body_rps,
        airspeed_mps: air.airspeed_mps,
        alpha_rad: air.alpha_rad,
        beta_rad: air.beta_rad,
        course_rad: track.course_rad,
        flight_path_rad: track.flight_path_rad,
        ground_speed_mps: track.ground_speed_mps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::EulerAngles;

    #[test]
    fn headwind_adds_airspeed_and_crosswind_gives_sideslip() {
        let mut x = RigidBodyState::at_rest();
        x.velocity_body_mps = Vector3::new(25.0, 0.0, 0.0);
        let head = WindSample {
            steady_ned_mps: Vector3::new(-5.0, 0.0, 0.0),
            gust_body_mps: Vector3::zeros(),
        };
        assert!((AirData::of(&x, &head).airspeed_mps - 30.0).abs() < 1e-12);
        let cross = WindSample {
            steady_ned_mps: Vector3::new(0.0, -5.0, 0.0),
            gust_body_mps: Vector3::zeros(),
        };
        let air = AirData::of(&x, &cross);
        assert!((air.beta_rad - (5.0 / 650f64.sqrt()).asin()).abs() < 1e-12);
    }

    #[test]
    fn course_and_flight_path_of_a_climbing_eastbound_aircraft() {
        let mut x = RigidBodyState::at_rest();
        x.attitude = EulerAngles {
            roll_rad: 0.0,
            pitch_rad: 0.1,
            yaw_rad: std::f64::consts::FRAC_PI_2,
        }
        .to_quaternion();
        x.velocity_body_mps = Vector3::new(25.0, 0.0, 0.0);
        let s = vehicle_state(0.0, &x, &WindSample::default());
        assert!((s.course_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((s.flight_path_rad - 0.1).abs() < 1e-12);
        assert!((s.ground_speed_mps - 25.0).abs() < 1e-12);
        assert!((s.alpha_rad).abs() < 1e-12);
    }
}
