//! The sim process of the formation stack: every aircraft's [`plant::Aircraft`] behind the process
//! runtime (`runtime`), publishing states and reading actuator commands over iceoryx2. The plant
//! itself never sees IPC or a clock.

pub mod process_loop;
