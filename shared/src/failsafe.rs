//! Staleness of an input and the fail-safe it triggers (`docs/ARCHITECTURE.md`, "Fail-safes"),
//! as pure arithmetic on times the loop measures itself: this module never reads a clock.
//!
//! A consumer notes when each fresh input was produced; at every cycle it asks whether the
//! newest one is older than its staleness bound. Past the bound it is in its fail-safe (the
//! autopilot holds wings level at its altitude and airspeed, the sim holds an aircraft's trim,
//! the MPC does not plan) until a fresh input comes. Entries and cycles in the fail-safe are
//! counted. Before the first input, the watch's own start stands in for it, so a loop that has
//! just started (or restarted) gets one bound's grace before it falls back.

use crate::time::MonoTime;

/// What a cycle should do with its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Freshness {
    /// The newest input is within the bound: use it.
    Fresh,
    /// The input is stale: run the fail-safe. `entered` is true on the cycle that entered it.
    Stale {
        /// This cycle entered the fail-safe.
        entered: bool,
    },
}

/// The staleness watch over one input stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StalenessWatch {
    bound_ns: u64,
    newest: MonoTime,
    since: Option<MonoTime>,
    last_spell: Option<(MonoTime, Option<MonoTime>)>,
    entries: u64,
    cycles: u64,
}

impl StalenessWatch {
    /// A watch that calls its input stale once the newest is older than `bound_ns`, started at
    /// `start` (the grace before the first input).
    pub fn new(bound_ns: u64, start: MonoTime) -> Self {
        Self {
            bound_ns,
            newest: start,
            since: None,
            last_spell: None,
            entries: 0,
            cycles: 0,
        }
    }

    /// A fresh input, produced at `produced` (an older one than the newest changes nothing).
    pub fn fresh(&mut self, produced: MonoTime) {
        self.newest = self.newest.max(produced);
    }

    /// The cycle at `now`: whether its input is fresh, counting the fail-safe's entries and
    /// cycles. Leaving the fail-safe needs an input produced within the bound.
    pub fn assess(&mut self, now: MonoTime) -> Freshness {
        if now.since(self.newest) <= self.bound_ns {
            if self.since.take().is_some()
                && let Some((_, left)) = self.last_spell.as_mut()
            {
                *left = Some(now);
            }
            return Freshness::Fresh;
        }
        self.cycles += 1;
        let entered = self.since.is_none();
        if entered {
            self.entries += 1;
            self.since = Some(now);
            self.last_spell = Some((now, None));
        }
        Freshness::Stale { entered }
    }

    /// The bound (ns).
    pub fn bound_ns(&self) -> u64 {
        self.bound_ns
    }

    /// When the fail-safe in force began, if one is.
    pub fn since(&self) -> Option<MonoTime> {
        self.since
    }

    /// The latest fail-safe spell: when it began and, once it is over, when it ended.
    pub fn last_spell(&self) -> Option<(MonoTime, Option<MonoTime>)> {
        self.last_spell
    }

    /// Times the fail-safe was entered.
    pub fn entries(&self) -> u64 {
        self.entries
    }

    /// Cycles run in the fail-safe.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(ns: u64) -> MonoTime {
        MonoTime::from_nanos(ns)
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn a_producer_that_dies_is_caught_within_its_bound_and_counted_once() {
        // The autopilot's case: guidance every 100 ms, computed from a state published at the
        // MPC's release; the bound is two MPC periods; the autopilot looks every 5 ms.
        let (period, bound, tick) = (100 * MS, 200 * MS, 5 * MS);
        for death_ms in [101u64, 150, 199, 207] {
            let death = death_ms * MS;
            let mut watch = StalenessWatch::new(bound, at(0));
            let mut entered_at = None;
            let mut now = 0;
            while now < 2_000 * MS {
                // Each cycle's guidance (source time r) arrives 10 ms after its release.
                let r = now / period * period;
                if r + 10 * MS <= now && r + 10 * MS < death {
                    watch.fresh(at(r));
                }
                if let Freshness::Stale { entered: true } = watch.assess(at(now)) {
                    entered_at.get_or_insert(now);
                }
                now += tick;
            }
            let delay = entered_at.unwrap() - death;
            // Within two MPC periods of the death, whenever in the cycle it came.
            assert!(delay <= 2 * period, "death at {death_ms} ms: {delay} ns");
            assert_eq!(watch.entries(), 1);
            assert_eq!(watch.since(), entered_at.map(at));
        }
    }

    #[test]
    fn fresh_input_ends_the_fail_safe_and_a_later_outage_counts_again() {
        let mut watch = StalenessWatch::new(20 * MS, at(0));
        assert_eq!(watch.assess(at(10 * MS)), Freshness::Fresh); // grace after the start
        assert_eq!(
            watch.assess(at(25 * MS)),
            Freshness::Stale { entered: true }
        );
        assert_eq!(
            watch.assess(at(30 * MS)),
            Freshness::Stale { entered: false }
        );
        // An input produced long ago does not end it; a fresh one does.
        watch.fresh(at(MS));
        assert_eq!(
            watch.assess(at(35 * MS)),
            Freshness::Stale { entered: false }
        );
        watch.fresh(at(34 * MS));
        assert_eq!(watch.assess(at(35 * MS)), Freshness::Fresh);
        assert_eq!(watch.since(), None);
        assert_eq!(watch.last_spell(), Some((at(25 * MS), Some(at(35 * MS)))));
        assert_eq!(
            watch.assess(at(60 * MS)),
            Freshness::Stale { entered: true }
        );
        assert_eq!(watch.last_spell(), Some((at(60 * MS), None)));
        assert_eq!((watch.entries(), watch.cycles()), (2, 4));
    }
}
