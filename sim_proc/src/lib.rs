//! The sim process of the formation stack: the plant node ([`plant::Fleet`], every aircraft)
//! behind the transport, publishing states and taking actuator commands, run by the process
//! executor (`runtime::executor`). [`process_loop::SimNode`] is all this crate adds: the node's
//! ports and how it takes its inputs. The plant itself never sees a port or a clock.

pub mod process_loop;
