//! The process runtime of the formation stack: what every process does the same way around its
//! pure node. It owns the process executor ([`executor`]: the one loop of every process, generic
//! over the node, the clock and the transport), the transport boundary ([`transport`]) and its
//! iceoryx2 implementation ([`ipc`]: one QoS for every service, every received sample checked),
//! the monotonic clock ([`clock`]) and polling on it ([`poll`]), the handshake with the launcher,
//! the command line and real-time setup ([`process`]), printing that a closed stdout does not
//! break ([`stdout`]), and the counting global allocator with its small-block pool
//! ([`alloc_count`]).
//!
//! The laws (plant, autopilot, MPC) never link this crate; the `*_proc` crates put them behind it.

pub mod alloc_count;
pub mod clock;
pub mod executor;
pub mod ipc;
pub mod poll;
pub mod process;
pub mod stdout;
pub mod transport;
