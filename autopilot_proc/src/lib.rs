//! The autopilot process of one aircraft, or of several: the autopilot node ([`autopilot::AutopilotNode`]) behind
//! the transport, answering each state with an actuator command, run by the process executor
//! (`runtime::executor`). [`process_loop::AutopilotProcess`] is all this crate adds: the node's
//! ports and how it takes its inputs. The autopilot itself never sees a port or a clock.

pub mod process_loop;
