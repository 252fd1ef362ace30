//! The rules of the schedule, written once for every executor (the in-process run and the
//! process loops): when a periodic loop is released, when an MPC command takes effect, how long
//! an actuator command may come after its state, and when an input is stale enough for a
//! fail-safe. Pure arithmetic on ticks and nanoseconds: this module never reads a clock.
//!
//! The ticks are the autopilot's: tick k is simulated time k T_ap (5 ms by default); the sim
//! publishes every state of tick k, each autopilot answers it, and the plant flies the period
//! under that answer. The MPC runs at every tick that is a multiple of T_mpc / T_ap.

use crate::scenario::Scenario;
use crate::time::{MonoTime, SimTime};

/// In realtime an autopilot's command must reach the sim within 1/this of the period after the
/// state's publication (1 ms at 200 Hz) to be applied over that period: the autopilot's deadline.
pub const ACTUATOR_WINDOW_DIVISOR: u64 = 5;

/// In realtime an aircraft whose newest command answered a state older than this many periods
/// (20 ms at 200 Hz: its autopilot missed four windows in a row) flies its trim controls until a
/// fresh command comes: the sim's fail-safe.
pub const ACTUATOR_STALE_PERIODS: u64 = 4;

/// Guidance older than this many MPC periods (counted from the state it was planned from) is
/// stale: the autopilot then holds wings level at its altitude and airspeed (its fail-safe),
/// within two MPC periods of the MPC's last command whenever in its cycle the MPC stopped.
pub const GUIDANCE_STALE_PERIODS: u64 = 2;

/// Ticks the clock master (the sim) may run ahead of the launcher's recording in lockstep, so
/// the recording loses nothing (well inside a subscriber's queue).
pub const RECORD_WINDOW: u64 = 128;

/// A run's ticks on simulated time: how many there are, their times, which of them run the
/// MPC, and at which the command of an MPC cycle takes effect. Every executor (the in-process
/// run, the autopilot and MPC processes) asks these questions here and nowhere else.
///
/// ```
/// use shared::schedule::Timeline;
/// let scenario = shared::shipped::load("triangle").unwrap();
/// let timeline = Timeline::new(&scenario, 1.0);
/// assert_eq!(timeline.ticks(), 200); // 5 ms ticks
/// assert!(timeline.mpc_runs_at(20) && !timeline.mpc_runs_at(21)); // a 100 ms MPC
/// // The MPC cycle of tick 20 is planned then and in force from tick 21.
/// assert_eq!(timeline.guidance_due_at(21), Some(20));
/// assert_eq!(timeline.guidance_due_at(22), None);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeline {
    period_s: f64,
    mpc_period_s: f64,
    mpc_every: u64,
    compute_delay_s: f64,
    ticks: u64,
}

impl Timeline {
    /// The timeline of `scenario` flown for `duration_s` of simulated time.
    pub fn new(scenario: &Scenario, duration_s: f64) -> Self {
        let period_s = scenario.rates.autopilot_period_s;
        Self {
            period_s,
            mpc_period_s: scenario.rates.mpc_period_s,
            mpc_every: scenario.rates.autopilot_periods_per_mpc_period(),
            compute_delay_s: scenario.mpc.compute_delay_s,
            ticks: (duration_s / period_s).round() as u64,
        }
    }

    /// The number of ticks in the run.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// The autopilot period T_ap (s): one tick.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The MPC period (s).
    pub fn mpc_period_s(&self) -> f64 {
        self.mpc_period_s
    }

    /// The autopilot period (ns): one tick on either clock.
    pub fn period_ns(&self) -> u64 {
        SimTime::from_secs(self.period_s).nanos()
    }

    /// The MPC period (ns).
    pub fn mpc_period_ns(&self) -> u64 {
        SimTime::from_secs(self.mpc_period_s).nanos()
    }

    /// Ticks per MPC period.
    pub fn ticks_per_mpc_cycle(&self) -> u64 {
        self.mpc_every
    }

    /// Simulated time of tick `k` (s): k T_ap, the one formula every node is given.
    pub fn time_s(&self, k: u64) -> f64 {
        k as f64 * self.period_s
    }

    /// Tick `k` as the simulated time the stamps carry.
    pub fn sim_time(&self, k: u64) -> SimTime {
        SimTime::from_secs(self.time_s(k))
    }

    /// Whether the MPC runs at tick `k`.
    pub fn mpc_runs_at(&self, k: u64) -> bool {
        k.is_multiple_of(self.mpc_every)
    }

    /// The tick of MPC cycle `c`.
    pub fn mpc_tick(&self, c: u64) -> u64 {
        c * self.mpc_every
    }

    /// The number of MPC cycles in the run.
    pub fn mpc_cycles(&self) -> u64 {
        self.ticks.div_ceil(self.mpc_every)
    }

    /// The tick of the MPC cycle whose command takes effect at tick `k`, if one does: the
    /// latest cycle at or before `k`, when `k` is its [`Self::effective_tick`]. Only the latest
    /// cycle's command can take effect (a newer cycle replaces a command still pending).
    pub fn guidance_due_at(&self, k: u64) -> Option<u64> {
        let m = k - k % self.mpc_every;
        (self.effective_tick(m) == k).then_some(m)
    }

    /// The tick at which the command of the MPC cycle run at tick `mpc_tick` takes effect:
    /// the first tick whose time reaches the cycle's time plus the scenario's compute delay
    /// (to 1e-9 s).
    ///
    /// ```
    /// use shared::schedule::Timeline;
    /// let scenario = shared::shipped::load("triangle").unwrap();
    /// // 5 ms ticks, a 5 ms compute delay: the cycle of tick 20 is in force from tick 21.
    /// assert_eq!(Timeline::new(&scenario, 1.0).effective_tick(20), 21);
    /// ```
    pub fn effective_tick(&self, mpc_tick: u64) -> u64 {
        let effective_s = mpc_tick as f64 * self.period_s + self.compute_delay_s;
        let mut k = mpc_tick;
        while effective_s > k as f64 * self.period_s + 1e-9 {
            k += 1;
        }
        k
    }
}

/// The release schedule of a periodic loop: t_0 + k T.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// First release, on the loop's clock.
    pub start: MonoTime,
    /// Period (ns).
    pub period_ns: u64,
}

impl Schedule {
    /// Release time of cycle `k`.
    pub fn release(&self, k: u64) -> MonoTime {
        self.start.plus(k * self.period_ns)
    }

    /// The first release after `now` strictly later than cycle `k`'s: the next cycle to run once
    /// cycle `k` finished at `now`, and how many releases in between were skipped.
    pub fn next_after(&self, k: u64, now: MonoTime) -> (u64, u64) {
        let next = k + 1;
        let release = self.release(next);
        if now <= release {
            return (next, 0);
        }
        // The first release at or after `now` is `behind` periods after release `next`.
        let behind = now.since(release).div_ceil(self.period_ns);
        (next + behind, behind)
    }

    /// The first cycle whose release is at or after `now`: where a loop joining a run already
    /// under way starts.
    pub fn first_at_or_after(&self, now: MonoTime) -> u64 {
        now.since(self.start).div_ceil(self.period_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_latest_cycle_takes_effect_and_never_one_whose_delay_reaches_the_next() {
        let mut scenario = crate::shipped::load("triangle").unwrap();
        // 5 ms ticks, MPC every 20; a 5 ms delay puts cycle m in force at m + 1 only.
        let t = Timeline::new(&scenario, 1.0);
        let due: Vec<(u64, u64)> = (0..t.ticks())
            .filter_map(|k| t.guidance_due_at(k).map(|m| (k, m)))
            .collect();
        assert_eq!(due.len() as u64, t.mpc_cycles());
        assert!(due.iter().all(|&(k, m)| k == m + 1 && t.mpc_runs_at(m)));
        // A delay that rounds up to the next cycle's tick: the next cycle replaces it first,
        // so no command is ever due (the in-process run and the autopilot agree on this).
        scenario.mpc.compute_delay_s = 0.099;
        let t = Timeline::new(&scenario, 1.0);
        assert_eq!(t.effective_tick(20), 40);
        assert!((0..t.ticks()).all(|k| t.guidance_due_at(k).is_none()));
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn an_overrun_skips_to_the_next_release_ahead_and_counts_what_it_skipped() {
        let s = Schedule {
            start: MonoTime::from_nanos(1_000 * MS),
            period_ns: 5 * MS,
        };
        // Finished within its period: the next cycle, nothing skipped.
        assert_eq!(
            s.next_after(0, MonoTime::from_nanos(s.release(1).nanos() - 1)),
            (1, 0)
        );
        assert_eq!(s.next_after(0, s.release(1)), (1, 0));
        // Finished just after release 1: release 1 is gone, run cycle 2.
        assert_eq!(s.next_after(0, s.release(1).plus(1)), (2, 1));
        // Finished 12 ms late (past releases 1, 2 and 3): run cycle 4.
        assert_eq!(s.next_after(0, s.release(0).plus(17 * MS)), (4, 3));
        // Exactly on release 3: that release still runs.
        assert_eq!(s.next_after(0, s.release(3)), (3, 2));
        // A loop joining at 12 ms starts at the release of 15 ms; exactly on one, at that one.
        assert_eq!(s.first_at_or_after(s.release(0).plus(12 * MS)), 3);
        assert_eq!(s.first_at_or_after(s.release(2)), 2);
    }
}
