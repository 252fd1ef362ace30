//! The launcher of the formation stack, as a library: the in-process closed loop, step-response
//! metrics and the flight demo that `formation` (the binary) runs.
//!
//! This crate composes the physics (`sim_proc`) and the inner loop (`autopilot_proc`); it owns no
//! physics or control law of its own. The multi-process stack and the MPC of later issues are
//! launched from here too.

pub mod closed_loop;
pub mod demo;
pub mod formation_run;
pub mod metrics;
pub mod report;
pub mod scenario_files;
pub mod step_response;
pub mod trim_report;
