//! The contract between the inner and the outer loop about altitude: how the autopilot's closed
//! altitude loop answers a command, as the MPC's guidance model needs it. The autopilot's gain
//! design computes it (`autopilot::altitude_loop_model`); the MPC is handed it as data, so the
//! MPC links neither the autopilot nor the aircraft model.

/// How the autopilot's closed altitude loop answers an altitude command: the vertical channel of
/// the MPC's guidance model, a second-order response held to a band around the current altitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AltitudeLoopModel {
    /// Natural frequency (rad/s).
    pub natural_frequency_rps: f64,
    /// Damping ratio.
    pub damping: f64,
    /// Half-width of the autopilot's altitude band (m).
    pub band_m: f64,
}

impl AltitudeLoopModel {
    /// Whether every number is finite and positive, as the guidance model needs them.
    pub fn is_valid(&self) -> bool {
        [self.natural_frequency_rps, self.damping, self.band_m]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
    }
}
