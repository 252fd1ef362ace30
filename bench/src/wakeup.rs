//! The machine's own floor for a woken loop, measured in the same sitting as the stack: what
//! `cyclictest -m -p 80 -t N -a -i 5000` measures (one thread per CPU, pinned to it, at
//! SCHED_FIFO 80 where allowed, memory locked, the CPUs held out of deep idle, each sleeping to
//! an absolute release every 5 ms and timing how late it woke). The stack's late commands and
//! wake-ups are read against it: a loop cannot wake more promptly than the machine lets a thread
//! wake.

use crate::stats::{Percentiles, histogram_ns, percentiles};
use nix::sys::mman::{MlockAllFlags, mlockall, munlockall};
use runtime::clock::{now, sleep_until};
use runtime::process::{Policy, hold_cpus_awake, pinnable_cpus, set_scheduler};
use serde::Serialize;

/// The stack's priority for its 200 Hz loops and its period: the probe's.
pub const PRIORITY: i32 = 80;
/// 5 ms, the autopilot period.
pub const INTERVAL_NS: u64 = 5_000_000;
/// A wake-up this late (1 ms, the actuator window) would make a command late.
pub const LATE_NS: u64 = 1_000_000;

/// One run of the probe.
#[derive(Debug, Clone, Serialize)]
pub struct WakeupProbe {
    /// When in the sitting it ran ("before the stack runs", "after").
    pub when: String,
    /// Threads (one per CPU).
    pub threads: usize,
    /// Wake-ups per thread.
    pub loops: u64,
    /// Whether every thread was pinned to its CPU and ran at SCHED_FIFO [`PRIORITY`] (false:
    /// refused, ordinary threads).
    pub fifo: bool,
    /// Whether the CPUs were held out of deep idle (/dev/cpu_dma_latency at 0).
    pub cpus_awake: bool,
    /// Mean lateness over every wake-up (us).
    pub mean_us: f64,
    /// Lateness percentiles over every wake-up (us).
    pub late_us: Percentiles,
    /// Wake-ups 1 ms or more late.
    pub over_1ms: u64,
}

/// Runs the probe: `loops` wake-ups on each CPU.
pub fn probe(when: &str, loops: u64) -> WakeupProbe {
    let cpus = pinnable_cpus().max(1);
    let awake = hold_cpus_awake().ok();
    let locked = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).is_ok();
    // Every thread's first release is the same, a little ahead, as cyclictest's are.
    let first = now().plus(20 * INTERVAL_NS);
    let threads: Vec<_> = (0..cpus)
        .map(|cpu| {
            std::thread::spawn(move || {
                let pinned = core_affinity::set_for_current(core_affinity::CoreId { id: cpu });
                let fifo = set_scheduler(Policy::Fifo(PRIORITY)).is_ok();
                let _ = nix::sys::prctl::set_timerslack(1);
                let mut late = Vec::with_capacity(loops as usize);
                for k in 0..loops {
                    let release = first.plus(k * INTERVAL_NS);
                    sleep_until(release);
                    late.push(now().since(release));
                }
                (pinned && fifo, late)
            })
        })
        .collect();
    let mut h = histogram_ns();
    let (mut fifo, mut sum, mut over) = (true, 0u128, 0);
    for t in threads {
        let (ok, late) = t.join().unwrap_or((false, Vec::new()));
        fifo &= ok;
        for ns in late {
            h.saturating_record(ns.max(1));
            sum += u128::from(ns);
            over += u64::from(ns >= LATE_NS);
        }
    }
    if locked {
        let _ = munlockall();
    }
    let count = h.len().max(1);
    WakeupProbe {
        when: when.to_string(),
        threads: cpus,
        loops,
        fifo,
        cpus_awake: awake.is_some(),
        mean_us: sum as f64 / count as f64 / 1e3,
        late_us: percentiles(&h),
        over_1ms: over,
    }
}
