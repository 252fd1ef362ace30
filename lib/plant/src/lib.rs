//! The plant of the formation stack: each aircraft's model ([`aircraft_model`]) advanced by RK4 at
//! a fixed physics step through steady wind and Dryden gusts ([`wind`]), and the scenario's
//! aircraft built at their start conditions ([`fleet`]).
//!
//! [`Fleet`] is the plant node the executors run: every aircraft, flown one autopilot period at
//! a time under the controls it is given. Pure: no IO, no clock, no IPC; time is the number of
//! physics steps taken. The sim process (`sim_proc`) and the in-process run fly the same
//! [`Fleet`].

pub mod aircraft;
pub mod fleet;
pub mod wind;

pub use aircraft::{Aircraft, DEFAULT_PHYSICS_STEP_S, PlantError};
pub use fleet::{Controls, Fleet, FleetError, start_plant};
pub use wind::{DrydenGust, DrydenParams, WindModel};
