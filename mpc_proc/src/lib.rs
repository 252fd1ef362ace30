//! The outer loop of the formation stack: model predictive control for trajectory tracking,
//! formation keeping and collision and obstacle avoidance, after Celik & Kilinc (eq. 4: terminal
//! weight P, stage weights Q and R, prediction, control and constraint horizons Np, Nu, Nc,
//! bounds on inputs and outputs).
//!
//! `mpc_proc` plans; its controller never reads a clock, a file or a socket (time comes in with
//! the states). The one IO module, [`process_loop`], is the MPC process's loop around it.

pub mod config;
pub mod controller;
pub mod guidance;
pub mod problem;
pub mod process_loop;
pub mod published;
pub mod sparse;

pub use config::{ConfigError, MpcConfig};
pub use controller::{
    AltitudeLoopModel, FormationMpc, MpcError, MpcOutput, SolveFailure, SolveRecord,
};
pub use guidance::{TimedPlan, command_from_plan};
pub use problem::{
    AgentInput, AgentPlan, FormationQp, LINEAR_SOLVERS, LinearSolver, ObstacleInput, ProblemError,
    ProblemInput, ProblemShape, QpData, Solution, Tracking, clarabel_method, solver_settings,
};
