//! One aircraft's autopilot process: [`autopilot::Autopilot`] behind the process runtime
//! (`runtime`), answering each state with an actuator command over iceoryx2. The autopilot
//! itself never sees IPC or a clock.

pub mod process_loop;
