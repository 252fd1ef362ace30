//! The plant of the formation stack: a 6-DOF fixed-wing aircraft (Beard & McLain's Aerosonde
//! model) flying through steady wind and Dryden gusts, integrated with RK4; and the trim solver and
//! numerical linearisation that the autopilot's gain design uses.
//!
//! The model is pure: no IO, no clock, no IPC; time is the number of physics steps taken. The one
//! IO module is [`process_loop`], the sim process's loop that publishes states and reads actuator
//! commands over iceoryx2 around [`Aircraft`], without changing it.
//!
//! Where to look: lift and drag in [`aero`], thrust in [`propulsion`], airspeed, alpha, beta and
//! course in [`air_data`] (and only there), the equations of motion in [`rigid_body`], gusts in
//! [`wind`], trim in [`trim`], A/B matrices and transfer functions in [`linear`].

pub mod aero;
pub mod air_data;
pub mod aircraft;
pub mod fleet;
pub mod forces;
pub mod linear;
pub mod process_loop;

pub mod propulsion;
pub mod rigid_body;
pub mod state;
pub mod trim;
pub mod wind;

pub use air_data::{AirData, WindSample};
pub use aircraft::{Aircraft, DEFAULT_PHYSICS_STEP_S, PlantError};
pub use fleet::{FleetError, start_plant};
pub use state::{EulerAngles, RigidBodyState};
pub use trim::{Trim, TrimError, TrimRequest, trim};
pub use wind::{DrydenGust, DrydenParams, WindModel};
