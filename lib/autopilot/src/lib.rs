//! The inner loop of the formation stack: a PID autopilot by successive loop closure that turns
//! guidance commands (airspeed, course, altitude, optional climb-rate and roll feed-forward) into
//! elevator, aileron, rudder and throttle.
//!
//! Gains are not pasted constants: [`design()`] derives them from the aircraft model's trim and
//! transfer functions (`aircraft_model`) and the design parameters in [`DesignParams`]; the
//! altitude loop they give is what the MPC's guidance model is handed
//! ([`altitude_loop_model`]). Pure: no IO, no clock, no IPC; [`Autopilot::step`] allocates
//! nothing. The autopilot process (`autopilot_proc`) runs it behind the process runtime.

pub mod autopilot;
pub mod design;
pub mod pid;

pub use autopilot::{Autopilot, AutopilotError, InnerTargets, wrap_angle};
pub use design::{DesignError, DesignParams, Gains, altitude_loop_model, design};
