//! The outer loop of the formation stack: model predictive control for trajectory tracking,
//! formation keeping and collision and obstacle avoidance, after Celik & Kilinc (eq. 4: terminal
//! weight P, stage weights Q and R, prediction, control and constraint horizons Np, Nu, Nc,
//! bounds on inputs and outputs).
//!
//! Pure: the controller never reads a clock, a file or a socket (time comes in with the states),
//! and it links neither the plant nor the autopilot. The autopilot's closed altitude loop, which
//! its guidance model needs, is handed to it as data ([`AltitudeLoopModel`]). The MPC process
//! (`mpc_proc`) runs it behind the process runtime.

pub mod config;
pub mod controller;
pub mod exchange;
pub mod guidance;
pub mod problem;
pub mod published;
pub mod sparse;

pub use config::{ConfigError, MpcConfig};
pub use controller::{
    AltitudeLoopModel, FormationMpc, MpcError, MpcOutput, NeighbourUse, SolveFailure, SolveRecord,
    staleness_margin_m,
};
pub use guidance::{TimedPlan, command_from_plan};
pub use problem::{
    AgentInput, AgentPlan, FormationQp, LINEAR_SOLVERS, LinearSolver, NeighbourInput,
    ObstacleInput, ProblemError, ProblemInput, ProblemShape, QpData, Solution, SolverFault,
    Tracking, clarabel_method, solver_settings,
};
