//! The one clock every process of a run stamps with: CLOCK_MONOTONIC, as a
//! [`MonoTime`](shared::time::MonoTime), so stamps compare across the processes of a host, and an
//! absolute sleep on it (releases without drift). Nothing outside this module reads a clock.

use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};
use shared::time::MonoTime;

/// CLOCK_MONOTONIC now.
pub fn now() -> MonoTime {
    // CLOCK_MONOTONIC always exists on Linux, and clock_gettime cannot fail for it.
    let ts = clock_gettime(ClockId::CLOCK_MONOTONIC).unwrap_or(TimeSpec::new(0, 0));
    MonoTime::from_nanos(ts.tv_sec() as u64 * 1_000_000_000 + ts.tv_nsec() as u64)
}

/// CLOCK_MONOTONIC now, in seconds: the stopwatch handed to a library that times its work
/// without reading a clock itself (`mpc::FormationMpc::set_stopwatch`).
pub fn now_s() -> f64 {
    now().nanos() as f64 * 1e-9
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline` (an absolute release: no drift). An
/// interruption by a signal returns early, which the caller's loop handles.
pub fn sleep_until(deadline: MonoTime) {
    let ns = deadline.nanos();
    let deadline = TimeSpec::new(
        (ns / 1_000_000_000) as libc::time_t,
        (ns % 1_000_000_000) as libc::c_long,
    );
    let _ = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &deadline,
    );
}
