//! The formation MPC process: [`mpc::FormationMpc`] behind the process runtime (`runtime`), for
//! the whole formation (centralized) or for one aircraft (decentralized, one process per
//! aircraft). The MPC itself never sees IPC or a clock, and this process links neither the plant
//! nor the autopilot: the autopilot's altitude loop comes in as data on its command line.

pub mod process_loop;
