//! The launcher of the formation stack, as a library: the in-process run, the multi-process
//! stack's launcher, the metrics and report, the run's log and live view, step-response metrics
//! and the flight demo that `formation` (the binary) runs.
//!
//! This crate composes the plant, the autopilot and the MPC (the `lib/` crates) and the process
//! crates (`sim_proc`, `autopilot_proc`, `mpc_proc`); it owns no physics or control law of its
//! own.

pub mod closed_loop;
pub mod demo;
pub mod estimation;
pub mod exchange_record;
pub mod faults;
pub mod formation_run;
pub mod inspect;
pub mod live;
pub mod log_codec;
pub mod map_layout;
pub mod metrics;
pub mod plots;
pub mod progress;
pub mod recorder;
pub mod recording;
pub mod report;
pub mod runlog;
pub mod scenario_files;
pub mod signals;
pub mod soak;
pub mod stack;
pub mod step_response;
pub mod sweep;
pub mod top;
pub mod top_screen;
pub mod trim_report;
