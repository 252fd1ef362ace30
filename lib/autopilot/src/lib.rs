//! The inner loop of the formation stack: a PID autopilot by successive loop closure that turns
//! guidance commands (airspeed, course, altitude, optional climb-rate and roll feed-forward) into
//! elevator, aileron, rudder and throttle.
//!
//! Gains are not pasted constants: [`design()`] derives them from the aircraft model's trim and
//! transfer functions (`aircraft_model`) and the design parameters in [`DesignParams`]; the
//! altitude loop they give is what the MPC's guidance model is handed
//! ([`altitude_loop_model`]). [`AutopilotNode`] is the autopilot as the executors run it: the law
//! plus the rules of which guidance it flies (started by its first state, new guidance replacing
//! the old, a wings-level hold when guidance goes stale). Pure: no IO, no clock, no IPC;
//! [`Autopilot::step`] allocates nothing. The autopilot process (`autopilot_proc`) and the
//! in-process run step the same node.

pub mod autopilot;
pub mod design;
pub mod node;
pub mod pid;

pub use autopilot::{Autopilot, AutopilotError, InnerTargets, wrap_angle};
pub use design::{DesignError, DesignParams, Gains, altitude_loop_model, design};
pub use node::{AutopilotNode, GuidanceInput};
