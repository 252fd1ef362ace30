//! The formation MPC process: the MPC node ([`mpc::FormationMpc`]) behind the transport, for the
//! whole formation (centralized) or for one aircraft (decentralized, one process per aircraft),
//! run by the process executor (`runtime::executor`). [`process_loop::MpcProcess`] is all this
//! crate adds: the node's ports and how it takes its inputs. The MPC itself never sees a port or
//! a clock, and this process links neither the plant nor the autopilot: the autopilot's altitude
//! loop comes in as data on its command line.

pub mod process_loop;
