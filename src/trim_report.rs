//! The printed and JSON forms of a trim, for `formation trim`.

use aircraft_model::Trim;
use serde::Serialize;

/// One trim, flat, with units in the key names.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrimReport {
    /// Airspeed (m/s).
    pub airspeed_mps: f64,
    /// Flight-path angle (rad).
    pub gamma_rad: f64,
    /// Turn radius (m), positive right; `null` when straight.
    pub turn_radius_m: Option<f64>,
    /// Heading rate of the turn (rad/s).
    pub turn_rate_rps: f64,
    /// Angle of attack (rad).
    pub alpha_rad: f64,
    /// Sideslip (rad).
    pub beta_rad: f64,
    /// Roll (rad).
    pub phi_rad: f64,
    /// Pitch (rad).
    pub theta_rad: f64,
    /// Body velocity u (m/s).
    pub u_mps: f64,
    /// Body velocity v (m/s).
    pub v_mps: f64,
    /// Body velocity w (m/s).
    pub w_mps: f64,
    /// Roll rate (rad/s).
    pub p_rps: f64,
    /// Pitch rate (rad/s).
    pub q_rps: f64,
    /// Yaw rate (rad/s).
    pub r_rps: f64,
    /// Elevator (rad).
    pub delta_e_rad: f64,
    /// Aileron (rad).
    pub delta_a_rad: f64,
    /// Rudder (rad).
    pub delta_r_rad: f64,
    /// Throttle (0..1).
    pub delta_t: f64,
    /// Norm of the derivatives trim makes zero.
    pub residual: f64,
    /// Newton iterations.
    pub iterations: usize,
}

impl From<&Trim> for TrimReport {
    fn from(t: &Trim) -> Self {
        let v = t.state.velocity_body_mps;
        let w = t.state.omega_body_rps;
        Self {
            airspeed_mps: t.request.airspeed_mps,
            gamma_rad: t.request.flight_path_rad,
            turn_radius_m: t.request.turn_radius_m,
            turn_rate_rps: t.request.turn_rate_rps(),
            alpha_rad: t.alpha_rad,
            beta_rad: t.beta_rad,
            phi_rad: t.euler.roll_rad,
            theta_rad: t.euler.pitch_rad,
            u_mps: v.x,
            v_mps: v.y,
            w_mps: v.z,
            p_rps: w.x,
            q_rps: w.y,
            r_rps: w.z,
            delta_e_rad: t.command.elevator_rad,
            delta_a_rad: t.command.aileron_rad,
            delta_r_rad: t.command.rudder_rad,
            delta_t: t.command.throttle,
            residual: t.residual,
            iterations: t.iterations,
        }
    }
}

impl TrimReport {
    /// A table for a terminal.
    pub fn to_text(&self) -> String {
        let deg = f64::to_degrees;
        let turn = match self.turn_radius_m {
            Some(r) => format!(
                "turn radius {r} m ({})",
                if r > 0.0 { "right" } else { "left" }
            ),
            None => "straight".to_string(),
        };
        let rows = [
            ("airspeed", format!("{:.3} m/s", self.airspeed_mps)),
            ("flight path", format!("{:.3} deg", deg(self.gamma_rad))),
            ("path", turn),
            ("turn rate", format!("{:.5} rad/s", self.turn_rate_rps)),
            (
                "alpha",
                format!("{:.4} deg ({:.6} rad)", deg(self.alpha_rad), self.alpha_rad),
            ),
            ("beta", format!("{:.4} deg", deg(self.beta_rad))),
            (
                "roll phi",
                format!("{:.4} deg ({:.6} rad)", deg(self.phi_rad), self.phi_rad),
            ),
            (
                "pitch theta",
                format!("{:.4} deg ({:.6} rad)", deg(self.theta_rad), self.theta_rad),
            ),
            (
                "u, v, w",
                format!(
                    "{:.4}, {:.4}, {:.4} m/s",
                    self.u_mps, self.v_mps, self.w_mps
                ),
            ),
            (
                "p, q, r",
                format!(
                    "{:.5}, {:.5}, {:.5} rad/s",
                    self.p_rps, self.q_rps, self.r_rps
                ),
            ),
            (
                "elevator",
                format!(
                    "{:.4} deg ({:.6} rad)",
                    deg(self.delta_e_rad),
                    self.delta_e_rad
                ),
            ),
            (
                "aileron",
                format!(
                    "{:.4} deg ({:.6} rad)",
                    deg(self.delta_a_rad),
                    self.delta_a_rad
                ),
            ),
            (
                "rudder",
                format!(
                    "{:.4} deg ({:.6} rad)",
                    deg(self.delta_r_rad),
                    self.delta_r_rad
                ),
            ),
            ("throttle", format!("{:.5}", self.delta_t)),
            (
                "residual",
                format!(
                    "{:.3e} ({} Newton iterations)",
                    self.residual, self.iterations
                ),
            ),
        ];
        rows.iter().map(|(k, v)| format!("{k:<12} {v}\n")).collect()
    }
}
