//! The one clock every process of a run stamps with: CLOCK_MONOTONIC in nanoseconds, so stamps
//! compare across processes, and an absolute sleep on it (releases without drift).

use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// CLOCK_MONOTONIC now (ns): the clock every process stamps with, so stamps compare across
/// processes.
pub fn monotonic_ns() -> u64 {
    // CLOCK_MONOTONIC always exists on Linux, and clock_gettime cannot fail for it.
    let ts = clock_gettime(ClockId::CLOCK_MONOTONIC).unwrap_or(TimeSpec::new(0, 0));
    ts.tv_sec() as u64 * 1_000_000_000 + ts.tv_nsec() as u64
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (an absolute release: no drift). An
/// interruption by a signal returns early, which the caller's loop handles.
pub fn sleep_until_ns(deadline_ns: u64) {
    let deadline = TimeSpec::new(
        (deadline_ns / 1_000_000_000) as libc::time_t,
        (deadline_ns % 1_000_000_000) as libc::c_long,
    );
    let _ = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &deadline,
    );
}
