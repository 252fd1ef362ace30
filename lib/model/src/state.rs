//! The 13-element rigid-body state of Beard & McLain (position NED, body velocity, attitude
//! quaternion, body rates), its time derivative, and Euler-angle conversions.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::ops::{Add, Mul};

/// Rigid-body state: 13 numbers (north, east, down, u, v, w, e0, e1, e2, e3, p, q, r).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyState {
    /// Position north, east, down (m).
    pub position_ned_m: Vector3<f64>,
    /// Inertial velocity resolved in body axes: u, v, w (m/s).
    pub velocity_body_mps: Vector3<f64>,
    /// Attitude quaternion body -> NED, scalar first: e0 = `w`, (e1, e2, e3) = (`i`, `j`, `k`).
    /// Kept at unit norm by the integrator.
    pub attitude: Quaternion<f64>,
    /// Body angular rates p, q, r (rad/s).
    pub omega_body_rps: Vector3<f64>,
}

/// Time derivative of a [`RigidBodyState`], element for element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateDerivative {
    /// d(position NED)/dt (m/s).
    pub position_ned_mps: Vector3<f64>,
    /// d(u, v, w)/dt (m/s^2).
    pub velocity_body_mps2: Vector3<f64>,
    /// d(e0..e3)/dt (1/s).
    pub attitude_per_s: Quaternion<f64>,
    /// d(p, q, r)/dt (rad/s^2).
    pub omega_body_rps2: Vector3<f64>,
}

/// Roll, pitch and yaw (ZYX Euler angles, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerAngles {
    /// Roll phi (rad).
    pub roll_rad: f64,
    /// Pitch theta (rad).
    pub pitch_rad: f64,
    /// Yaw psi (rad).
    pub yaw_rad: f64,
}

impl EulerAngles {
    /// The unit quaternion body -> NED of these angles (Beard & McLain eq. B.4).
    pub fn to_quaternion(self) -> Quaternion<f64> {
        let (sp, cp) = (0.5 * self.roll_rad).sin_cos();
        let (st, ct) = (0.5 * self.pitch_rad).sin_cos();
        let (sy, cy) = (0.5 * self.yaw_rad).sin_cos();
        Quaternion::new(
            cy * ct * cp + sy * st * sp,
            cy * ct * sp - sy * st * cp,
            cy * st * cp + sy * ct * sp,
            sy * ct * cp - cy * st * sp,
        )
    }

    /// Euler angles of a (not necessarily unit) quaternion (Beard & McLain eq. B.1-B.3).
    pub fn from_quaternion(q: &Quaternion<f64>) -> Self {
        let q = q.normalize();
        let (e0, e1, e2, e3) = (q.w, q.i, q.j, q.k);
        Self {
            roll_rad: (2.0 * (e0 * e1 + e2 * e3)).atan2(e0 * e0 + e3 * e3 - e1 * e1 - e2 * e2),
            pitch_rad: (2.0 * (e0 * e2 - e1 * e3)).clamp(-1.0, 1.0).asin(),
            yaw_rad: (2.0 * (e0 * e3 + e1 * e2)).atan2(e0 * e0 + e1 * e1 - e2 * e2 - e3 * e3),
        }
    }
}

impl RigidBodyState {
    /// The state at rest at the origin, level, pointing north.
    pub fn at_rest() -> Self {
        Self {
            position_ned_m: Vector3::zeros(),
            velocity_body_mps: Vector3::zeros(),
            attitude: Quaternion::identity(),
            omega_body_rps: Vector3::zeros(),
        }
    }

    /// The attitude as a unit quaternion (normalising a copy).
    pub fn unit_attitude(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_quaternion(self.attitude)
    }

    /// Roll, pitch and yaw of the attitude.
    pub fn euler(&self) -> EulerAngles {
        EulerAngles::from_quaternion(&self.attitude)
    }

    /// Inertial velocity in NED (m/s).
    pub fn velocity_ned_mps(&self) -> Vector3<f64> {
        self.unit_attitude() * self.velocity_body_mps
    }

    /// The 13 numbers in Beard & McLain's order (north, east, down, u, v, w, e0..e3, p, q, r).
    pub fn to_array(&self) -> [f64; 13] {
        let (p, v, q, w) = (
            self.position_ned_m,
            self.velocity_body_mps,
            self.attitude,
            self.omega_body_rps,
        );
        [
            p.x, p.y, p.z, v.x, v.y, v.z, q.w, q.i, q.j, q.k, w.x, w.y, w.z,
        ]
    }

    /// True when all 13 numbers are finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }

    /// `self + h * d`, element for element (one Euler increment; RK4's building block).
    pub fn advanced(&self, d: &StateDerivative, h: f64) -> Self {
        Self {
            position_ned_m: self.position_ned_m + d.position_ned_mps * h,
            velocity_body_mps: self.velocity_body_mps + d.velocity_body_mps2 * h,
            attitude: self.attitude + d.attitude_per_s * h,
            omega_body_rps: self.omega_body_rps + d.omega_body_rps2 * h,
        }
    }
}

impl StateDerivative {
    /// The 13 derivatives in the order of [`RigidBodyState::to_array`].
    pub fn to_array(&self) -> [f64; 13] {
        let (p, v, q, w) = (
            self.position_ned_mps,
            self.velocity_body_mps2,
            self.attitude_per_s,
            self.omega_body_rps2,
        );
        [
            p.x, p.y, p.z, v.x, v.y, v.z, q.w, q.i, q.j, q.k, w.x, w.y, w.z,
        ]
    }
}

impl Add for StateDerivative {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            position_ned_mps: self.position_ned_mps + o.position_ned_mps,
            velocity_body_mps2: self.velocity_body_mps2 + o.velocity_body_mps2,
            attitude_per_s: self.attitude_per_s + o.attitude_per_s,
            omega_body_rps2: self.omega_body_rps2 + o.omega_body_rps2,
        }
    }
}

impl Mul<f64> for StateDerivative {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        Self {
            position_ned_mps: self.position_ned_mps * k,
            velocity_body_mps2: self.velocity_body_mps2 * k,
            attitude_per_s: self.attitude_per_s * k,
            omega_body_rps2: self.omega_body_rps2 * k,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_quaternion_round_trip() {
        let e = EulerAngles {
            roll_rad: 0.3,
            pitch_rad: -0.2,
            yaw_rad: 2.5,
        };
        let back = EulerAngles::from_quaternion(&e.to_quaternion());
        assert!((back.roll_rad - e.roll_rad).abs() < 1e-14);
        assert!((back.pitch_rad - e.pitch_rad).abs() < 1e-14);
        assert!((back.yaw_rad - e.yaw_rad).abs() < 1e-14);
    }

    #[test]
    fn quaternion_agrees_with_nalgebra_zyx_convention() {
        let e = EulerAngles {
            roll_rad: 0.3,
            pitch_rad: -0.2,
            yaw_rad: 2.5,
        };
        let ours = UnitQuaternion::from_quaternion(e.to_quaternion());
        let theirs = UnitQuaternion::from_euler_angles(e.roll_rad, e.pitch_rad, e.yaw_rad);
        assert!(ours.angle_to(&theirs) < 1e-14);
    }
}
