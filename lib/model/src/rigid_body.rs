//! Rigid-body kinematics and dynamics (Beard & McLain eq. 3.14-3.17 with quaternion attitude,
//! eq. B.3) and the RK4 integrator that advances them.
//!
//! Forces and moments come from outside (the caller's wrench function), so the same code
//! integrates the full aircraft and the force-free verification cases.

use crate::state::{RigidBodyState, StateDerivative};
use nalgebra::{Quaternion, Vector3};
use shared::AircraftParams;

/// Mass and the inertia constants Gamma_1..Gamma_8 of Beard & McLain eq. 3.13, computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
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
    /// Gamma_1 .. Gamma_8 (index 0 is Gamma_1).
    pub gamma: [f64; 8],
}

impl MassProperties {
    /// From mass and inertia; the caller guarantees Jx Jz > Jxz^2 (see `AircraftParams::validate`).
    pub fn new(mass_kg: f64, jx: f64, jy: f64, jz: f64, jxz: f64) -> Self {
        let g = jx * jz - jxz * jxz;
        let gamma = [
            jxz * (jx - jy + jz) / g,
            (jz * (jz - jy) + jxz * jxz) / g,
            jz / g,
            jxz / g,
            (jz - jx) / jy,
            jxz / jy,
            ((jx - jy) * jx + jxz * jxz) / g,
            jx / g,
        ];
        Self {
            mass_kg,
            jx_kgm2: jx,
            jy_kgm2: jy,
            jz_kgm2: jz,
            jxz_kgm2: jxz,
            gamma,
        }
    }

    /// The mass properties of an aircraft.
    pub fn of(params: &AircraftParams) -> Self {
        Self::new(
            params.mass_kg,
            params.jx_kgm2,
            params.jy_kgm2,
            params.jz_kgm2,
            params.jxz_kgm2,
        )
    }

    /// Angular momentum J * omega in body axes (kg m^2/s).
    pub fn angular_momentum_body(&self, omega: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            self.jx_kgm2 * omega.x - self.jxz_kgm2 * omega.z,
            self.jy_kgm2 * omega.y,
            -self.jxz_kgm2 * omega.x + self.jz_kgm2 * omega.z,
        )
    }

    /// Rotational kinetic energy omega^T J omega / 2 (J).
    pub fn rotational_energy(&self, omega: &Vector3<f64>) -> f64 {
        0.5 * omega.dot(&self.angular_momentum_body(omega))
    }
}

/// Total force and moment on the body, both in body axes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wrench {
    /// Force fx, fy, fz (N).
    pub force_body_n: Vector3<f64>,
    /// Moment l, m, n about the centre of mass (N m).
    pub moment_body_nm: Vector3<f64>,
}

impl std::ops::Add for Wrench {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            force_body_n: self.force_body_n + o.force_body_n,
            moment_body_nm: self.moment_body_nm + o.moment_body_nm,
        }
    }
}

/// The state derivative of a rigid body under a wrench.
pub fn derivatives(mp: &MassProperties, x: &RigidBodyState, wrench: &Wrench) -> StateDerivative {
    let v = x.velocity_body_mps;
    let w = x.omega_body_rps;
    let (p, q, r) = (w.x, w.y, w.z);
    let f = wrench.force_body_n / mp.mass_kg;
    let (l, m, n) = (
        wrench.moment_body_nm.x,
        wrench.moment_body_nm.y,
        wrench.moment_body_nm.z,
    );
    let g = &mp.gamma;
    let position_ned_mps = x.unit_attitude() * v;
    let velocity_body_mps2 = Vector3::new(
        r * v.y - q * v.z + f.x,
        p * v.z - r * v.x + f.y,
        q * v.x - p * v.y + f.z,
    );
    // de/dt = e (x) (0, omega) / 2 (Beard & McLain eq. B.3 without the norm-keeping term: RK4 steps
    // renormalise instead).
    let attitude_per_s = x.attitude * Quaternion::new(0.0, p, q, r) * 0.5;
    let omega_body_rps2 = Vector3::new(
        g[0] * p * q - g[1] * q * r + g[2] * l + g[3] * n,
        g[4] * p * r - g[5] * (p * p - r * r) + m / mp.jy_kgm2,
        g[6] * p * q - g[0] * q * r + g[3] * l + g[7] * n,
    );
    StateDerivative {
        position_ned_mps,
        velocity_body_mps2,
        attitude_per_s,
        omega_body_rps2,
    }
}

/// One classical fourth-order Runge-Kutta step of length `h_s`, then renormalises the quaternion.
/// `f` gives the state derivative at any trial state.
pub fn rk4_step(
    x: &RigidBodyState,
    h_s: f64,
    mut f: impl FnMut(&RigidBodyState) -> StateDerivative,
) -> RigidBodyState {
    let k1 = f(x);
    let k2 = f(&x.advanced(&k1, 0.5 * h_s));
    let k3 = f(&x.advanced(&k2, 0.5 * h_s));
    let k4 = f(&x.advanced(&k3, h_s));
    let slope = (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (1.0 / 6.0);
    let mut next = x.advanced(&slope, h_s);
    next.attitude = next.attitude.normalize();
    next
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::AircraftParams;

    fn relative_error(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn torque_free_rotation_conserves_momentum_and_energy_over_60_s() {
        let mp = MassProperties::of(&AircraftParams::aerosonde());
        let mut x = RigidBodyState::at_rest();
        // A tumbling body: rates about all three axes, so that the Jxz coupling matters.
        x.omega_body_rps = Vector3::new(1.2, -0.7, 0.9);
        let h0_ned = x.unit_attitude() * mp.angular_momentum_body(&x.omega_body_rps);
        let e0 = mp.rotational_energy(&x.omega_body_rps);
        let dt = 0.001;
        for _ in 0..60_000 {
            x = rk4_step(&x, dt, |s| derivatives(&mp, s, &Wrench::default()));
        }
        let h_ned = x.unit_attitude() * mp.angular_momentum_body(&x.omega_body_rps);
        let e = mp.rotational_energy(&x.omega_body_rps);
        let momentum_error = (h_ned - h0_ned).norm() / h0_ned.norm();
        assert!(
            momentum_error < 1e-9,
            "angular momentum drift {momentum_error:e}"
        );
        assert!(
            relative_error(e, e0) < 1e-9,
            "energy drift {:e}",
            relative_error(e, e0)
        );
        assert!(x.position_ned_m.norm() == 0.0);
    }

    #[test]
    fn free_fall_matches_half_g_t_squared() {
        let params = AircraftParams::aerosonde();
        let mp = MassProperties::of(&params);
        let g = params.gravity_mps2;
        let mut x = RigidBodyState::at_rest();
        let dt = 0.001;
        let steps = 10_000;
        for _ in 0..steps {
            x = rk4_step(&x, dt, |s| {
                let gravity = Wrench {
                    force_body_n: crate::forces::gravity_body(&params, s),
                    moment_body_nm: Vector3::zeros(),
                };
                derivatives(&mp, s, &gravity)
            });
        }
        let t = dt * steps as f64;
        let expected_down = 0.5 * g * t * t;
        assert!(relative_error(x.position_ned_m.z, expected_down) < 1e-12);
        assert!(relative_error(x.velocity_body_mps.z, g * t) < 1e-12);
        assert_eq!(x.position_ned_m.x, 0.0);
        assert_eq!(x.position_ned_m.y, 0.0);
    }
}
