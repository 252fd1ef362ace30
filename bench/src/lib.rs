//! Latency and throughput benchmarks of the formation stack (IPC hops, loop latency, MPC solve
//! time, plant cost).
//!
//! Not built yet: issue 5 fills this crate. It holds no benchmark until then.
