//! Benchmarks of the formation stack, measured and reported, never asserted: IPC hops against a
//! Unix socket, a pipe and a cache-line floor; the running stack's end-to-end latency; MPC solve
//! time and scaling on recorded QPs; plant and autopilot cost; lockstep speed; the machine's own wake-up floor. The `bench` binary
//! runs them all and writes JSON and a Markdown table.

pub mod ipc;
#[cfg(feature = "osqp")]
pub mod osqp_solve;
pub mod plant;
pub mod qp;
pub mod stack_runs;
pub mod stats;
pub mod suite;
pub mod wakeup;
