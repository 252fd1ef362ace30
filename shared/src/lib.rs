//! Types that more than one part of the formation stack speaks: the aircraft's parameters, the
//! actuator and guidance commands, and the vehicle state the plant reports.
//!
//! `shared` owns data and its validation: it never computes physics or control. Two modules do
//! IO: [`ipc`], the single place where a process opens the run's iceoryx2 services (the sample
//! types it carries are in [`samples`]), [`shipped`], which reads a scenario file, and [`process`], what every process of the stack
//! does the same way (command line, handshake with the launcher, the monotonic clock).

pub mod aircraft;
pub mod alloc_count;
pub mod command;
pub mod failsafe;
pub mod formation;
pub mod ipc;
pub mod loop_stats;
pub mod process;
pub mod route;
pub mod samples;
pub mod scenario;
pub mod shipped;
pub mod vehicle;

pub use aircraft::{AircraftParams, ParamsError};
pub use command::{ActuatorCommand, GuidanceCommand};
pub use formation::{Architecture, FormationShape};
pub use route::{Route, RoutePoint, Waypoint};
pub use scenario::{Scenario, ScenarioError};
pub use vehicle::VehicleState;
