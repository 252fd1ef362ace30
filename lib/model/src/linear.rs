//! Linear models at trim: the numerical Jacobians A = df/dx and B = df/du of the 12-state
//! Euler-angle model, their longitudinal and lateral blocks, and the transfer-function coefficients
//! of Beard & McLain section 5.4 on which the autopilot's gains are designed.

use crate::aero::drag_coefficient;
use crate::air_data::WindSample;
use crate::forces::forces_moments;
use crate::propulsion::thrust_and_torque;
use crate::rigid_body::{MassProperties, derivatives};
use crate::state::{EulerAngles, RigidBodyState};
use crate::trim::{Trim, euler_rates};
use nalgebra::{SMatrix, SVector, Vector3};
use serde::Serialize;
use shared::{ActuatorCommand, AircraftParams};

/// Number of states of the Euler-angle model: north, east, down, u, v, w, phi, theta, psi, p, q, r.
pub const STATES: usize = 12;
/// Number of inputs: elevator, aileron, rudder, throttle.
pub const INPUTS: usize = 4;

/// Index of each state in [`LinearModel::a`].
#[allow(missing_docs)]
pub mod x {
    pub const NORTH: usize = 0;
    pub const EAST: usize = 1;
    pub const DOWN: usize = 2;
    pub const U: usize = 3;
    pub const V: usize = 4;
    pub const W: usize = 5;
    pub const PHI: usize = 6;
    pub const THETA: usize = 7;
    pub const PSI: usize = 8;
    pub const P: usize = 9;
    pub const Q: usize = 10;
    pub const R: usize = 11;
}

/// Index of each input in [`LinearModel::b`].
#[allow(missing_docs)]
pub mod u {
    pub const ELEVATOR: usize = 0;
    pub const AILERON: usize = 1;
    pub const RUDDER: usize = 2;
    pub const THROTTLE: usize = 3;
}

type StateVector = SVector<f64, STATES>;
type InputVector = SVector<f64, INPUTS>;

/// x_dot = A (x - x*) + B (u - u*) about a trim.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearModel {
    /// df/dx at trim.
    pub a: SMatrix<f64, STATES, STATES>,
    /// df/du at trim.
    pub b: SMatrix<f64, STATES, INPUTS>,
    /// The trim state in Euler-angle form.
    pub x_trim: StateVector,
    /// The trim input.
    pub u_trim: InputVector,
}

fn euler_model(
    params: &AircraftParams,
    mp: &MassProperties,
    xe: &StateVector,
    ue: &InputVector,
) -> StateVector {
    let euler = EulerAngles {
        roll_rad: xe[x::PHI],
        pitch_rad: xe[x::THETA],
        yaw_rad: xe[x::PSI],
    };
    let state = RigidBodyState {
        position_ned_m: Vector3::new(xe[x::NORTH], xe[x::EAST], xe[x::DOWN]),
        velocity_body_mps: Vector3::new(xe[x::U], xe[x::V], xe[x::W]),
        attitude: euler.to_quaternion(),
        omega_body_rps: Vector3::new(xe[x::P], xe[x::Q], xe[x::R]),
    };
    let cmd = ActuatorCommand {
        elevator_rad: ue[u::ELEVATOR],
        aileron_rad: ue[u::AILERON],
        rudder_rad: ue[u::RUDDER],
        throttle: ue[u::THROTTLE],
    };
    let fm = forces_moments(params, &state, &WindSample::default(), &cmd);
    let d = derivatives(mp, &state, &fm.total);
    let rates = euler_rates(&euler, &state.omega_body_rps);
    let mut out = StateVector::zeros();
    out.fixed_rows_mut::<3>(x::NORTH)
        .copy_from(&d.position_ned_mps);
    out.fixed_rows_mut::<3>(x::U)
        .copy_from(&d.velocity_body_mps2);
    out.fixed_rows_mut::<3>(x::PHI).copy_from(&rates);
    out.fixed_rows_mut::<3>(x::P).copy_from(&d.omega_body_rps2);
    out
}

/// Central-difference step for the Jacobians (rad, m/s, rad/s, throttle fraction).
const JACOBIAN_STEP: f64 = 1e-6;

impl LinearModel {
    /// Linearises `params` about `trim` by central differences.
    pub fn at(params: &AircraftParams, trim: &Trim) -> Self {
        let mp = MassProperties::of(params);
        let e = trim.euler;
        let s = &trim.state;
        let x_trim = StateVector::from_column_slice(&[
            s.position_ned_m.x,
            s.position_ned_m.y,
            s.position_ned_m.z,
            s.velocity_body_mps.x,
            s.velocity_body_mps.y,
            s.velocity_body_mps.z,
            e.roll_rad,
            e.pitch_rad,
            e.yaw_rad,
            s.omega_body_rps.x,
            s.omega_body_rps.y,
            s.omega_body_rps.z,
        ]);
        let c = &trim.command;
        let u_trim = InputVector::new(c.elevator_rad, c.aileron_rad, c.rudder_rad, c.throttle);
        let h = JACOBIAN_STEP;
        let mut a = SMatrix::<f64, STATES, STATES>::zeros();
        for j in 0..STATES {
            let (mut xp, mut xm) = (x_trim, x_trim);
            xp[j] += h;
            xm[j] -= h;
            let col = (euler_model(params, &mp, &xp, &u_trim)
                - euler_model(params, &mp, &xm, &u_trim))
                / (2.0 * h);
            a.set_column(j, &col);
        }
        let mut b = SMatrix::<f64, STATES, INPUTS>::zeros();
        for j in 0..INPUTS {
            let (mut up, mut um) = (u_trim, u_trim);
            up[j] += h;
            um[j] -= h;
            let col = (euler_model(params, &mp, &x_trim, &up)
                - euler_model(params, &mp, &x_trim, &um))
                / (2.0 * h);
            b.set_column(j, &col);
        }
        Self {
            a,
            b,
            x_trim,
            u_trim,
        }
    }

    /// Longitudinal block: states (u, w, q, theta, h) with h = -down, inputs (elevator, throttle).
    pub fn longitudinal(&self) -> (SMatrix<f64, 5, 5>, SMatrix<f64, 5, 2>) {
        // Altitude is -down: its row and column change sign, its diagonal does not.
        let idx = [x::U, x::W, x::Q, x::THETA, x::DOWN];
        let sign = [1.0, 1.0, 1.0, 1.0, -1.0];
        let inputs = [u::ELEVATOR, u::THROTTLE];
        self.block(&idx, &sign, &inputs)
    }

    /// Lateral block: states (v, p, r, phi, psi), inputs (aileron, rudder).
    pub fn lateral(&self) -> (SMatrix<f64, 5, 5>, SMatrix<f64, 5, 2>) {
        let idx = [x::V, x::P, x::R, x::PHI, x::PSI];
        self.block(&idx, &[1.0; 5], &[u::AILERON, u::RUDDER])
    }

    fn block(
        &self,
        idx: &[usize; 5],
        sign: &[f64; 5],
        inputs: &[usize; 2],
    ) -> (SMatrix<f64, 5, 5>, SMatrix<f64, 5, 2>) {
        let a = SMatrix::<f64, 5, 5>::from_fn(|i, j| sign[i] * sign[j] * self.a[(idx[i], idx[j])]);
        let b = SMatrix::<f64, 5, 2>::from_fn(|i, j| sign[i] * self.b[(idx[i], inputs[j])]);
        (a, b)
    }
}

/// Coefficients of the transfer functions of Beard & McLain section 5.4 at a trim:
///
/// ```text
/// phi(s)   = a_phi2 / (s (s + a_phi1)) * (delta_a + d_phi2)
/// beta(s)  = a_beta2 / (s + a_beta1) * delta_r
/// theta(s) = a_theta3 / (s^2 + a_theta1 s + a_theta2) * delta_e
/// Va(s)    = 1 / (s + a_V1) * (a_V2 delta_t - a_V3 theta)
/// ```
///
/// One departure from the book: its a_V1 uses the linear drag model C_D0 + C_D_alpha alpha; here
/// it uses the drag polar the plant flies with (`aero::drag_coefficient`), so that the design model
/// and the plant agree.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TransferFunctions {
    /// Roll damping term (1/s).
    pub a_phi1: f64,
    /// Roll control effectiveness (1/s^2 per rad of aileron).
    pub a_phi2: f64,
    /// Sideslip damping (1/s).
    pub a_beta1: f64,
    /// Sideslip per rudder (1/s).
    pub a_beta2: f64,
    /// Pitch damping (1/s).
    pub a_theta1: f64,
    /// Pitch stiffness (1/s^2).
    pub a_theta2: f64,
    /// Pitch control effectiveness (1/s^2 per rad of elevator).
    pub a_theta3: f64,
    /// Airspeed damping (1/s).
    pub a_v1: f64,
    /// Airspeed per throttle (m/s^2).
    pub a_v2: f64,
    /// Airspeed per pitch (gravity term, m/s^2 per rad).
    pub a_v3: f64,
    /// The trim airspeed these hold at (m/s).
    pub airspeed_mps: f64,
}

impl TransferFunctions {
    /// The coefficients at `trim`.
    pub fn at(params: &AircraftParams, trim: &Trim) -> Self {
        let mp = MassProperties::of(params);
        let [_, _, g3, g4, ..] = mp.gamma;
        let (lo, la) = (&params.longitudinal, &params.lateral);
        let va = trim.request.airspeed_mps;
        let rho = params.air_density_kgm3;
        let (s, b, c, m) = (
            params.wing_area_m2,
            params.span_m,
            params.chord_m,
            params.mass_kg,
        );
        let q_bar = 0.5 * rho * va * va;
        let c_p_p = g3 * la.c_ell_p + g4 * la.c_n_p;
        let c_p_delta_a = g3 * la.c_ell_delta_a + g4 * la.c_n_delta_a;
        let pitch_scale = rho * va * va * c * s / (2.0 * params.jy_kgm2);
        let thrust = |va: f64, throttle: f64| {
            thrust_and_torque(&params.propulsion, rho, va, throttle).thrust_n
        };
        let dt = trim.command.throttle;
        let h = 1e-4;
        let d_thrust_d_va = (thrust(va + h, dt) - thrust(va - h, dt)) / (2.0 * h);
        let d_thrust_d_dt = (thrust(va, dt + h) - thrust(va, dt - h)) / (2.0 * h);
        let alpha = trim.alpha_rad;
        let c_d = drag_coefficient(params, alpha) + lo.c_d_delta_e * trim.command.elevator_rad;
        Self {
            a_phi1: -q_bar * s * b * c_p_p * b / (2.0 * va),
            a_phi2: q_bar * s * b * c_p_delta_a,
            a_beta1: -rho * va * s / (2.0 * m) * la.c_y_beta,
            a_beta2: rho * va * s / (2.0 * m) * la.c_y_delta_r,
            a_theta1: -pitch_scale * lo.c_m_q * c / (2.0 * va),
            a_theta2: -pitch_scale * lo.c_m_alpha,
            a_theta3: pitch_scale * lo.c_m_delta_e,
            a_v1: rho * va * s / m * c_d - d_thrust_d_va / m,
            a_v2: d_thrust_d_dt / m,
            a_v3: params.gravity_mps2 * (trim.euler.pitch_rad - alpha).cos(),
            airspeed_mps: va,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trim::{TrimRequest, trim};

    fn close(name: &str, got: f64, want: f64, rel: f64) {
        assert!(
            (got - want).abs() <= rel * want.abs(),
            "{name}: {got} vs {want}"
        );
    }

    /// In straight level trim (p = q = r = 0) the analytic coefficients are exact partial
    /// derivatives of the full model, so the numerical Jacobian must reproduce them.
    #[test]
    fn jacobian_agrees_with_the_transfer_function_coefficients() {
        let p = AircraftParams::aerosonde();
        let t = trim(&p, &TrimRequest::level(25.0)).unwrap();
        let lin = LinearModel::at(&p, &t);
        let tf = TransferFunctions::at(&p, &t);
        close("dp_dot/dp", lin.a[(x::P, x::P)], -tf.a_phi1, 1e-6);
        close(
            "dp_dot/d_delta_a",
            lin.b[(x::P, u::AILERON)],
            tf.a_phi2,
            1e-6,
        );
        close("dq_dot/dq", lin.a[(x::Q, x::Q)], -tf.a_theta1, 1e-6);
        close(
            "dq_dot/d_delta_e",
            lin.b[(x::Q, u::ELEVATOR)],
            tf.a_theta3,
            1e-6,
        );
        close(
            "du_dot/d_delta_t",
            lin.b[(x::U, u::THROTTLE)],
            tf.a_v2,
            1e-6,
        );
        // Sideslip: beta_dot = v_dot / Va at beta = 0.
        let va = t.request.airspeed_mps;
        close("dv_dot/dv", lin.a[(x::V, x::V)], -tf.a_beta1, 1e-6);
        close(
            "dv_dot/d_delta_r / Va",
            lin.b[(x::V, u::RUDDER)] / va,
            tf.a_beta2,
            1e-6,
        );
        // Airspeed: V_dot = (u u_dot + w w_dot) / Va; along the velocity (alpha fixed), its
        // derivative with respect to Va is -a_V1, drag and thrust both, except that the book takes
        // the thrust along the velocity where the model has it along body x, cos(alpha) off.
        let (sa, ca) = t.alpha_rad.sin_cos();
        let dir = [(x::U, ca), (x::W, sa)];
        let dva_dot_dva: f64 = dir
            .iter()
            .map(|&(j, dj)| dj * (ca * lin.a[(x::U, j)] + sa * lin.a[(x::W, j)]))
            .sum();
        close("dVa_dot/dVa", dva_dot_dva, -tf.a_v1, 1.0 - ca + 1e-6);
        // Pitch stiffness: q_dot depends on alpha, and d alpha / dw = cos(alpha) / Va. The book's
        // coefficient leaves out that w also changes the dynamic pressure (through Va), a
        // sin(alpha)-sized effect: 1 % covers it at this trim.
        close(
            "dq_dot/dalpha",
            lin.a[(x::Q, x::W)] * va / ca,
            -tf.a_theta2,
            1e-2,
        );
        // Signs the autopilot design depends on.
        assert!(tf.a_phi1 > 0.0 && tf.a_phi2 > 0.0);
        assert!(tf.a_theta1 > 0.0 && tf.a_theta2 > 0.0 && tf.a_theta3 < 0.0);
        assert!(tf.a_v1 > 0.0 && tf.a_v2 > 0.0);
    }

    #[test]
    fn linear_model_is_the_tangent_of_the_nonlinear_one() {
        let p = AircraftParams::aerosonde();
        let t = trim(&p, &TrimRequest::level(25.0)).unwrap();
        let lin = LinearModel::at(&p, &t);
        let mp = MassProperties::of(&p);
        let f0 = euler_model(&p, &mp, &lin.x_trim, &lin.u_trim);
        let dx = StateVector::from_fn(|i, _| 1e-4 * ((i as f64) * 0.7).sin());
        let du = InputVector::new(1e-4, -2e-4, 1e-4, 3e-4);
        let f1 = euler_model(&p, &mp, &(lin.x_trim + dx), &(lin.u_trim + du));
        let predicted = f0 + lin.a * dx + lin.b * du;
        // Second-order remainder only: |f1 - predicted| is O(|dx|^2).
        assert!(
            (f1 - predicted).norm() < 1e-6,
            "{}",
            (f1 - predicted).norm()
        );
    }

    #[test]
    fn longitudinal_and_lateral_modes_of_the_aerosonde_are_stable_and_plausible() {
        let p = AircraftParams::aerosonde();
        let t = trim(&p, &TrimRequest::level(25.0)).unwrap();
        let lin = LinearModel::at(&p, &t);
        let (a_lon, _) = lin.longitudinal();
        let (a_lat, _) = lin.lateral();
        // Short period and phugoid are damped: every eigenvalue of the (u, w, q, theta) block is
        // in the left half plane (h is a pure integrator).
        let lon4 = a_lon.fixed_view::<4, 4>(0, 0).into_owned();
        for ev in lon4.complex_eigenvalues().iter() {
            assert!(ev.re < 0.0, "longitudinal eigenvalue {ev}");
        }
        // Lateral (v, p, r, phi): fast roll subsidence, a damped Dutch-roll pair, and the
        // Aerosonde's slowly divergent spiral mode (Beard & McLain find it too; the course loop
        // holds it).
        let lat4 = a_lat.fixed_view::<4, 4>(0, 0).into_owned();
        let evs = lat4.complex_eigenvalues();
        let real: Vec<f64> = evs
            .iter()
            .filter(|e| e.im.abs() < 1e-9)
            .map(|e| e.re)
            .collect();
        let complex: Vec<_> = evs.iter().filter(|e| e.im.abs() >= 1e-9).collect();
        assert_eq!(complex.len(), 2, "one Dutch-roll pair: {evs}");
        assert!(
            complex.iter().all(|e| e.re < 0.0),
            "Dutch roll damped: {evs}"
        );
        assert!(
            real.iter().any(|&re| re < -10.0),
            "fast roll subsidence: {evs}"
        );
        let spiral = real.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        assert!(
            spiral > 0.08 && spiral < 0.10,
            "slowly divergent spiral near +0.089/s: {evs}"
        );
    }
}
