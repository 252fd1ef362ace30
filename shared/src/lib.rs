//! The vocabulary every part of the formation stack speaks, and the rules they share: the
//! aircraft's parameters and each vehicle's airframe (the model its controllers know, the
//! plant that flies), the actuator and guidance commands, the vehicle state; scenarios,
//! routes and formation slots; the fixed-layout samples and the streams that carry them; the
//! rules of the schedule, the staleness watch behind every fail-safe, and deadline accounting.
//!
//! `shared` owns data, its validation and the arithmetic of time: it computes no physics or
//! control, reads no clock and opens no port. The one module that touches the file system is
//! [`shipped`], which reads a scenario file (the shipped ones are built in). The process
//! runtime (`runtime`) carries the samples between processes.

pub mod aircraft;
pub mod altitude_loop;
pub mod command;
pub mod failsafe;
pub mod formation;
pub mod limits;
pub mod loop_stats;
pub mod release;
pub mod route;
pub mod samples;
pub mod scenario;
pub mod schedule;
pub mod sensors;
pub mod shipped;
pub mod time;
pub mod topic;
pub mod vehicle;

pub use aircraft::{AircraftParams, Airframe, Mismatch, ParamsError};
pub use altitude_loop::AltitudeLoopModel;
pub use command::{ActuatorCommand, GuidanceCommand};
pub use formation::{Architecture, FormationShape};
pub use route::{Route, RoutePoint, Waypoint};
pub use scenario::{Scenario, ScenarioError};
pub use time::{MonoTime, SimTime};
pub use vehicle::VehicleState;
