//! The rules of the schedule, written once for every executor (the in-process run and the
//! process loops): when a periodic loop is released, when an MPC command takes effect, how long
//! an actuator command may come after its state, and when an input is stale enough for a
//! fail-safe. Pure arithmetic on ticks and nanoseconds: this module never reads a clock.
//!
//! The ticks are the autopilot's: tick k is simulated time k T_ap (5 ms by default); the sim
//! publishes every state of tick k, each autopilot answers it, and the plant flies the period
//! under that answer. The MPC runs at every tick that is a multiple of T_mpc / T_ap.

use crate::scenario::Scenario;

/// In realtime an autopilot's command must reach the sim within 1/this of the period after the
/// state's release (1 ms at 200 Hz) to be applied over that period: the autopilot's deadline.
pub const ACTUATOR_WINDOW_DIVISOR: u64 = 5;

/// In realtime an aircraft whose newest command answered a state older than this many periods
/// (20 ms at 200 Hz: its autopilot missed four windows in a row) flies its trim controls until a
/// fresh command comes: the sim's fail-safe.
pub const ACTUATOR_STALE_PERIODS: u64 = 4;

/// Guidance older than this many MPC periods (counted from the state it was planned from) is
/// stale: the autopilot then holds wings level at its altitude and airspeed (its fail-safe),
/// within two MPC periods of the MPC's last command whenever in its cycle the MPC stopped.
pub const GUIDANCE_STALE_PERIODS: u64 = 2;

/// The tick at which the command of the MPC cycle run at tick `mpc_tick` takes effect: the first
/// tick whose time reaches the cycle's time plus the scenario's compute delay. The in-process
/// run and the autopilot process both apply guidance by this rule, which keeps them
/// bit-identical.
///
/// ```
/// use shared::schedule::effective_tick;
/// let scenario = shared::shipped::load("triangle").unwrap();
/// // 5 ms ticks, a 5 ms compute delay: the cycle of tick 20 is in force from tick 21.
/// assert_eq!(effective_tick(&scenario, 20), 21);
/// ```
pub fn effective_tick(scenario: &Scenario, mpc_tick: u64) -> u64 {
    let effective_s =
        mpc_tick as f64 * scenario.rates.autopilot_period_s + scenario.mpc.compute_delay_s;
    scenario.rates.first_tick_reaching(effective_s, mpc_tick)
}

/// The release schedule of a periodic loop: t_0 + k T.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// First release (ns, on the loop's clock).
    pub start_ns: u64,
    /// Period (ns).
    pub period_ns: u64,
}

impl Schedule {
    /// Release time of cycle `k`.
    pub fn release_ns(&self, k: u64) -> u64 {
        self.start_ns + k * self.period_ns
    }

    /// The first release after `now_ns` strictly later than cycle `k`'s: the next cycle to run
    /// once cycle `k` finished at `now_ns`, and how many releases in between were skipped.
    pub fn next_after(&self, k: u64, now_ns: u64) -> (u64, u64) {
        let next = k + 1;
        let release = self.release_ns(next);
        if now_ns <= release {
            return (next, 0);
        }
        // The first release at or after `now_ns` is `behind` periods after release `next`.
        let behind = (now_ns - release).div_ceil(self.period_ns);
        (next + behind, behind)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn an_overrun_skips_to_the_next_release_ahead_and_counts_what_it_skipped() {
        let s = Schedule {
            start_ns: 1_000 * MS,
            period_ns: 5 * MS,
        };
        // Finished within its period: the next cycle, nothing skipped.
        assert_eq!(s.next_after(0, s.release_ns(1) - 1), (1, 0));
        assert_eq!(s.next_after(0, s.release_ns(1)), (1, 0));
        // Finished just after release 1: release 1 is gone, run cycle 2.
        assert_eq!(s.next_after(0, s.release_ns(1) + 1), (2, 1));
        // Finished 12 ms late (past releases 1, 2 and 3): run cycle 4.
        assert_eq!(s.next_after(0, s.release_ns(0) + 17 * MS), (4, 3));
        // Exactly on release 3: that release still runs.
        assert_eq!(s.next_after(0, s.release_ns(3)), (3, 2));
    }
}
