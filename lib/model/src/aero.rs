//! Aerodynamic forces and moments (Beard & McLain chapter 4): blended lift, the induced-drag polar,
//! pitch moment, and the lateral-directional side force, rolling and yawing moments.

use crate::air_data::AirData;
use crate::rigid_body::Wrench;
use nalgebra::Vector3;
use shared::{ActuatorCommand, AircraftParams};
use std::f64::consts::PI;

/// Blending function sigma(alpha) of Beard & McLain eq. 4.10: 0 in the linear range, 1 past stall.
///
/// Written as 1 - s1 s2 with two logistic functions, which is the book's
/// (1 + e^{-M(a-a0)} + e^{M(a+a0)}) / ((1 + e^{-M(a-a0)})(1 + e^{M(a+a0)})) rearranged so that it
/// cannot overflow to inf/inf at large angles.
pub fn stall_blend(params: &AircraftParams, alpha_rad: f64) -> f64 {
    let m = params.longitudinal.stall_blend_rate;
    let a0 = params.longitudinal.stall_alpha_rad;
    let s1 = 1.0 / (1.0 + (m * (alpha_rad - a0)).exp());
    let s2 = 1.0 / (1.0 + (-m * (alpha_rad + a0)).exp());
    1.0 - s1 * s2
}

/// Lift coefficient C_L(alpha): the linear model blended into a flat plate past stall (eq. 4.9).
pub fn lift_coefficient(params: &AircraftParams, alpha_rad: f64) -> f64 {
    let lo = &params.longitudinal;
    let sigma = stall_blend(params, alpha_rad);
    let flat_plate = 2.0 * alpha_rad.signum() * alpha_rad.sin().powi(2) * alpha_rad.cos();
    (1.0 - sigma) * (lo.c_l_0 + lo.c_l_alpha * alpha_rad) + sigma * flat_plate
}

/// Drag coefficient C_D(alpha) = C_D_p + (C_L_0 + C_L_alpha alpha)^2 / (pi e AR) (eq. 4.11).
pub fn drag_coefficient(params: &AircraftParams, alpha_rad: f64) -> f64 {
    let lo = &params.longitudinal;
    let cl_linear = lo.c_l_0 + lo.c_l_alpha * alpha_rad;
    lo.c_d_p + cl_linear * cl_linear / (PI * params.oswald_efficiency * params.aspect_ratio())
}

/// Aerodynamic wrench in body axes (no gravity, no propeller).
pub fn aero_wrench(
    params: &AircraftParams,
    air: &AirData,
    omega_body_rps: &Vector3<f64>,
    cmd: &ActuatorCommand,
) -> Wrench {
    let lo = &params.longitudinal;
    let la = &params.lateral;
    let (b, c) = (params.span_m, params.chord_m);
    let va = air.airspeed_mps;
    let (alpha, beta) = (air.alpha_rad, air.beta_rad);
    let (p, q, r) = (omega_body_rps.x, omega_body_rps.y, omega_body_rps.z);
    let q_bar_s = 0.5 * params.air_density_kgm3 * va * va * params.wing_area_m2;
    // Non-dimensional rates; at zero airspeed the dynamic pressure is zero and so are they.
    let (p_hat, r_hat, q_hat) = if va > 0.0 {
        (b * p / (2.0 * va), b * r / (2.0 * va), c * q / (2.0 * va))
    } else {
        (0.0, 0.0, 0.0)
    };
    let (de, da, dr) = (cmd.elevator_rad, cmd.aileron_rad, cmd.rudder_rad);

    let lift = q_bar_s * (lift_coefficient(params, alpha) + lo.c_l_q * q_hat + lo.c_l_delta_e * de);
    let drag = q_bar_s * (drag_coefficient(params, alpha) + lo.c_d_q * q_hat + lo.c_d_delta_e * de);
    let (sa, ca) = alpha.sin_cos();
    let fx = -ca * drag + sa * lift;
    let fz = -sa * drag - ca * lift;
    let fy = q_bar_s
        * (la.c_y_0
            + la.c_y_beta * beta
            + la.c_y_p * p_hat
            + la.c_y_r * r_hat
            + la.c_y_delta_a * da
            + la.c_y_delta_r * dr);
    let roll = q_bar_s
        * b
        * (la.c_ell_0
            + la.c_ell_beta * beta
            + la.c_ell_p * p_hat
            + la.c_ell_r * r_hat
            + la.c_ell_delta_a * da
            + la.c_ell_delta_r * dr);
    let pitch =
        q_bar_s * c * (lo.c_m_0 + lo.c_m_alpha * alpha + lo.c_m_q * q_hat + lo.c_m_delta_e * de);
    let yaw = q_bar_s
        * b
        * (la.c_n_0
            + la.c_n_beta * beta
            + la.c_n_p * p_hat
            + la.c_n_r * r_hat
            + la.c_n_delta_a * da
            + la.c_n_delta_r * dr);
    Wrench {
        force_body_n: Vector3::new(fx, fy, fz),
        moment_body_nm: Vector3::new(roll, pitch, yaw),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blend_is_zero_in_the_linear_range_and_one_past_stall() {
        let p = AircraftParams::aerosonde();
        assert!(stall_blend(&p, 0.0) < 1e-9);
        assert!(stall_blend(&p, 1.0) > 1.0 - 1e-9);
        assert!(stall_blend(&p, -1.0) > 1.0 - 1e-9);
        // No overflow far outside the envelope.
        assert!(lift_coefficient(&p, 40.0).is_finite());
        assert!(lift_coefficient(&p, -40.0).is_finite());
    }
}
