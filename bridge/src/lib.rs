//! Hosts: the stack over several hosts. Within a host samples stay on iceoryx2; between hosts
//! each host's [`bridge`] carries them over zenoh, checked on receipt as any subscriber checks
//! them.

pub mod bridge;
pub mod deploy;
pub mod netns;
pub mod process;
