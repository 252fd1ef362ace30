//! Types that more than one part of the formation stack speaks: the aircraft's parameters, the
//! actuator and guidance commands, and the vehicle state the plant reports.
//!
//! `shared` owns data and its validation only. It never computes physics or control, never reads a
//! clock, a file or a socket; the crates that do depend on it, never the other way round.

pub mod aircraft;
pub mod command;
pub mod formation;
pub mod route;
pub mod scenario;
pub mod vehicle;

pub use aircraft::{AircraftParams, ParamsError};
pub use command::{ActuatorCommand, GuidanceCommand};
pub use formation::{Architecture, FormationShape};
pub use route::{Route, RoutePoint, Waypoint};
pub use scenario::{Scenario, ScenarioError};
pub use vehicle::VehicleState;
