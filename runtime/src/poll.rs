//! Polling: how a realtime loop waits for what is due within microseconds. A timed sleep wakes
//! tens of microseconds late on average, and up to a millisecond in its tail; a look at a
//! shared-memory queue costs well under a microsecond. So a loop sleeps until a learnt lead
//! before its release or its input ([`shared::release::WakeLead`]) and polls from there, here.
//! It spins in user space, without a `sched_yield` between looks: a yield hands the CPU to any
//! other ready thread for as long as the scheduler likes, and made the path no faster here.
//! Between looks it warms the node (`ProcessNode::warm`): on these virtual machines memory
//! left untouched for a few milliseconds comes back cold.
//!
//! Every nanosecond spent here is counted ([`polling_ns`]), for the loop statistics' share of
//! a core.

use crate::clock::now;
use crate::process::{LauncherLink, ProcessError};
use crate::transport::Receive;
use shared::time::MonoTime;
use shared::topic::Sample;
use std::sync::atomic::{AtomicU64, Ordering};

/// Looks between two looks at the launcher's stop (each is itself a poll of a queue).
const LOOKS_PER_STOP_CHECK: u32 = 64;

static POLLING_NS: AtomicU64 = AtomicU64::new(0);

/// All the time this process has spent polling so far (ns).
pub fn polling_ns() -> u64 {
    POLLING_NS.load(Ordering::Relaxed)
}

fn count_since(began: MonoTime) {
    POLLING_NS.fetch_add(now().since(began), Ordering::Relaxed);
}

/// Spins until CLOCK_MONOTONIC reaches `until` (a release met to the microsecond after a timed
/// sleep woke before it), calling `warm` between looks.
pub fn spin_until(until: MonoTime, mut warm: impl FnMut()) {
    let began = now();
    while now() < until {
        warm();
        std::hint::spin_loop();
    }
    count_since(began);
}

/// Calls `look` until it says its input is there or `deadline` passes (a look that finds
/// nothing warms what the input's cycle will touch); a stop from the launcher ends it with
/// [`ProcessError::Stopped`].
pub fn poll_until_ready(
    link: &mut LauncherLink,
    deadline: MonoTime,
    mut look: impl FnMut() -> Result<bool, ProcessError>,
) -> Result<(), ProcessError> {
    let began = now();
    let outcome = (|| {
        let mut looks = 0u32;
        while !look()? && now() < deadline {
            looks = looks.wrapping_add(1);
            if looks.is_multiple_of(LOOKS_PER_STOP_CHECK) && link.stop_requested()? {
                return Err(ProcessError::Stopped);
            }
            std::hint::spin_loop();
        }
        Ok(())
    })();
    count_since(began);
    outcome
}

/// Polls `inbox` until it yields a sample `wanted` accepts (taking and dropping the samples
/// before it), or until `deadline` (then `None`); a stop from the launcher ends it with
/// [`ProcessError::Stopped`].
pub fn poll_until<T: Sample>(
    inbox: &mut impl Receive<T>,
    link: &mut LauncherLink,
    deadline: MonoTime,
    mut wanted: impl FnMut(&T) -> bool,
) -> Result<Option<T>, ProcessError> {
    let began = now();
    let outcome = (|| {
        let mut looks = 0u32;
        loop {
            if let Some(s) = inbox.take_wanted(&mut wanted)? {
                return Ok(Some(s));
            }
            if now() >= deadline {
                return Ok(None);
            }
            looks = looks.wrapping_add(1);
            if looks.is_multiple_of(LOOKS_PER_STOP_CHECK) && link.stop_requested()? {
                return Err(ProcessError::Stopped);
            }
            std::hint::spin_loop();
        }
    })();
    count_since(began);
    outcome
}
