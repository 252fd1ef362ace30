//! The inner loop of the formation stack: a PID autopilot by successive loop closure that turns
//! guidance commands (airspeed, course, altitude, optional climb-rate and roll feed-forward) into
//! elevator, aileron, rudder and throttle.
//!
//! Gains are not pasted constants: [`design`] derives them from the aircraft model's trim and
//! transfer functions (`sim_proc::linear`) and the design parameters in [`DesignParams`]. The
//! control code is pure (no IO, no clock, no IPC) and [`Autopilot::step`] allocates nothing; the
//! one IO module, [`process_loop`], is the autopilot process's loop around it.

pub mod autopilot;
pub mod design;
pub mod pid;
pub mod process_loop;

pub use autopilot::{Autopilot, AutopilotError, InnerTargets, wrap_angle};
pub use design::{DesignError, DesignParams, Gains, design};
