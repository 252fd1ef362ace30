//! The MPC's own configuration: horizons, weights, envelope limits and constraint settings,
//! validated once when built. The launcher fills it from a scenario's `[mpc]` table.

use thiserror::Error;

/// Everything the QP needs to know that does not change from cycle to cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcConfig {
    /// Prediction step (s).
    pub step_s: f64,
    /// Prediction horizon Np (steps).
    pub horizon: usize,
    /// Control horizon Nu (steps): inputs are free for the first Nu steps and held after.
    pub control_horizon: usize,
    /// Constraint horizon Nc (steps): separation and obstacle constraints on steps 1..=Nc.
    pub constraint_horizon: usize,
    /// Stage weight on position error (1/m^2).
    pub weight_position: f64,
    /// Stage weight on velocity error (s^2/m^2).
    pub weight_velocity: f64,
    /// Weight on acceleration (s^4/m^2), the input.
    pub weight_acceleration: f64,
    /// Terminal weight on position error.
    pub weight_terminal_position: f64,
    /// Terminal weight on velocity error.
    pub weight_terminal_velocity: f64,
    /// Multiplies the vertical components of the position and velocity weights.
    pub vertical_weight_scale: f64,
    /// Lowest airspeed a plan may ask for (m/s).
    pub airspeed_min_mps: f64,
    /// Highest airspeed a plan may ask for (m/s).
    pub airspeed_max_mps: f64,
    /// Largest horizontal acceleration across the track (m/s^2): g tan(bank limit).
    pub lateral_accel_max_mps2: f64,
    /// Largest acceleration along the track (m/s^2).
    pub along_accel_max_mps2: f64,
    /// Largest vertical acceleration (m/s^2).
    pub vertical_accel_max_mps2: f64,
    /// Natural frequency of the autopilot's closed altitude loop (rad/s): the vertical channel of
    /// the guidance model is that loop, h'' = w^2 (h_c - h) - 2 zeta w h'.
    pub altitude_loop_natural_frequency_rps: f64,
    /// Damping ratio of the autopilot's closed altitude loop.
    pub altitude_loop_damping: f64,
    /// Half-width of the autopilot's altitude band (m): a plan never commands an altitude farther
    /// than this from where it predicts the aircraft, so the loop stays in its linear range.
    pub altitude_band_m: f64,
    /// Largest climb or descent rate (m/s).
    pub climb_rate_max_mps: f64,
    /// Lowest altitude (m).
    pub altitude_min_m: f64,
    /// Highest altitude (m).
    pub altitude_max_m: f64,
    /// Minimum separation between two aircraft (m).
    pub separation_min_m: f64,
    /// Margin kept from an obstacle's surface (m).
    pub obstacle_margin_m: f64,
    /// Exact L1 penalty per metre of constraint violation carried by a slack.
    pub slack_penalty: f64,
    /// Pairs (and obstacles) farther apart than this in the previous plan at a step have their
    /// constraint at that step relaxed: they cannot meet within one replanning (m).
    pub activation_distance_m: f64,
    /// Clarabel's KKT solver.
    pub linear_solver: shared::scenario::LinearSolver,
    /// The QP's solver: clarabel, or the stage-structured Riccati interior point.
    pub qp_solver: shared::scenario::QpSolver,
}

/// A configuration the MPC cannot run with.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    /// A horizon is zero, or Nu or Nc exceeds Np.
    #[error("horizons must satisfy 1 <= Nu <= Np and 1 <= Nc <= Np; got Np {np}, Nu {nu}, Nc {nc}")]
    Horizons {
        /// Np.
        np: usize,
        /// Nu.
        nu: usize,
        /// Nc.
        nc: usize,
    },
    /// A number that must be positive and finite is not.
    #[error("MPC setting `{0}` must be a finite number > 0")]
    NotPositive(&'static str),
    /// The airspeed band or the altitude band is empty.
    #[error("MPC band `{0}` is empty (minimum not below maximum)")]
    EmptyBand(&'static str),
}

impl MpcConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let (np, nu, nc) = (self.horizon, self.control_horizon, self.constraint_horizon);
        if np == 0 || nu == 0 || nc == 0 || nu > np || nc > np {
            return Err(ConfigError::Horizons { np, nu, nc });
        }
        let positive = [
            ("step_s", self.step_s),
            ("weight_position", self.weight_position),
            ("weight_velocity", self.weight_velocity),
            ("weight_acceleration", self.weight_acceleration),
            ("weight_terminal_position", self.weight_terminal_position),
            ("weight_terminal_velocity", self.weight_terminal_velocity),
            ("vertical_weight_scale", self.vertical_weight_scale),
            ("airspeed_min_mps", self.airspeed_min_mps),
            ("lateral_accel_max_mps2", self.lateral_accel_max_mps2),
            ("along_accel_max_mps2", self.along_accel_max_mps2),
            ("vertical_accel_max_mps2", self.vertical_accel_max_mps2),
            (
                "altitude_loop_natural_frequency_rps",
                self.altitude_loop_natural_frequency_rps,
            ),
            ("altitude_loop_damping", self.altitude_loop_damping),
            ("altitude_band_m", self.altitude_band_m),
            ("climb_rate_max_mps", self.climb_rate_max_mps),
            ("separation_min_m", self.separation_min_m),
            ("slack_penalty", self.slack_penalty),
            ("activation_distance_m", self.activation_distance_m),
        ];
        for (name, v) in positive {
            if !v.is_finite() || v <= 0.0 {
                return Err(ConfigError::NotPositive(name));
            }
        }
        if !self.obstacle_margin_m.is_finite() || self.obstacle_margin_m < 0.0 {
            return Err(ConfigError::NotPositive("obstacle_margin_m"));
        }
        if !self.airspeed_max_mps.is_finite() || self.airspeed_min_mps >= self.airspeed_max_mps {
            return Err(ConfigError::EmptyBand("airspeed"));
        }
        if !self.altitude_min_m.is_finite()
            || !self.altitude_max_m.is_finite()
            || self.altitude_min_m >= self.altitude_max_m
        {
            return Err(ConfigError::EmptyBand("altitude"));
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) fn test_config() -> MpcConfig {
    MpcConfig {
        step_s: 0.5,
        horizon: 20,
        control_horizon: 10,
        constraint_horizon: 20,
        weight_position: 1.0,
        weight_velocity: 0.5,
        weight_acceleration: 2.0,
        weight_terminal_position: 5.0,
        weight_terminal_velocity: 2.5,
        vertical_weight_scale: 1.0,
        airspeed_min_mps: 18.0,
        airspeed_max_mps: 35.0,
        lateral_accel_max_mps2: 9.81 * 30f64.to_radians().tan() * 0.9,
        along_accel_max_mps2: 2.0,
        vertical_accel_max_mps2: 2.0,
        altitude_loop_natural_frequency_rps: 0.75,
        altitude_loop_damping: 1.0,
        altitude_band_m: 1.3,
        climb_rate_max_mps: 5.0,
        altitude_min_m: 20.0,
        altitude_max_m: 1000.0,
        separation_min_m: 10.0,
        obstacle_margin_m: 10.0,
        slack_penalty: 1e4,
        activation_distance_m: 80.0,
        linear_solver: shared::scenario::LinearSolver::Qdldl,
        qp_solver: shared::scenario::QpSolver::Clarabel,
    }
}
