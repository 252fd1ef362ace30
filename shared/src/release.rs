//! The release policy of a realtime loop whose input, or release, is due at a known time: sleep
//! until a little before it, then poll. A timed sleep on these machines wakes tens of
//! microseconds late on average and up to a millisecond in its tail; polling sees a sample
//! within a shared-memory hop (under a microsecond). [`WakeLead`] learns from the loop's own
//! wake-ups how early it must ask to be woken so that it is polling when the time comes, within
//! bounds that cap the core the polling costs. Pure arithmetic on times the loop measures
//! itself: this module never reads a clock.

use crate::time::MonoTime;

/// The bounds of a [`WakeLead`] and its safety margin (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LeadBounds {
    /// The lead it starts at and never goes below.
    pub min_ns: u64,
    /// The most it may lead: caps the polling a wake-up spike can cost.
    pub max_ns: u64,
    /// Added to the latest lateness when the lead grows to cover it.
    pub margin_ns: u64,
}

impl LeadBounds {
    /// The stack's bounds for a loop of period `period_ns`: start at 50 us, lead by at most a
    /// tenth of the period (500 us at 200 Hz), keep 20 us of margin.
    pub const fn for_period(period_ns: u64) -> Self {
        let max_ns = period_ns / 10;
        let min_ns = if max_ns < 50_000 { max_ns } else { 50_000 };
        Self {
            min_ns,
            max_ns,
            margin_ns: 20_000,
        }
    }
}

/// Of the lead's excess over the newest lateness plus margin, the share it sheds per wake-up
/// (1/64: after a spike it halves in about 44 wake-ups, a fifth of a second at 200 Hz).
const DECAY_SHIFT: u32 = 6;

/// How early a loop asks to be woken before the time it must be polling by, learnt from how
/// late its timed wake-ups come: it grows at once to cover the latest lateness (plus a margin)
/// and sheds the excess slowly, so it tracks the tail of the recent wake-ups, not their mean.
///
/// ```
/// use shared::release::{LeadBounds, WakeLead};
/// use shared::time::MonoTime;
/// let mut lead = WakeLead::new(LeadBounds::for_period(5_000_000));
/// assert_eq!(lead.lead_ns(), 50_000);
/// let due = MonoTime::from_nanos(1_000_000_000);
/// let asked = lead.wake_at(due);
/// assert_eq!(asked, MonoTime::from_nanos(999_950_000));
/// // The sleep overshot by 120 us: the next wake-up is asked 140 us early.
/// lead.woke(asked, asked.plus(120_000));
/// assert_eq!(lead.lead_ns(), 140_000);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WakeLead {
    bounds: LeadBounds,
    lead_ns: u64,
}

impl WakeLead {
    /// A lead within `bounds`, starting at their minimum.
    pub fn new(bounds: LeadBounds) -> Self {
        let bounds = LeadBounds {
            max_ns: bounds.max_ns.max(bounds.min_ns),
            ..bounds
        };
        Self {
            bounds,
            lead_ns: bounds.min_ns,
        }
    }

    /// The lead now (ns).
    pub fn lead_ns(&self) -> u64 {
        self.lead_ns
    }

    /// When to ask to be woken to be polling by `due`.
    pub fn wake_at(&self, due: MonoTime) -> MonoTime {
        MonoTime::from_nanos(due.nanos().saturating_sub(self.lead_ns))
    }

    /// A timed wake-up asked for at `asked` came at `woke`: the lead follows its lateness.
    pub fn woke(&mut self, asked: MonoTime, woke: MonoTime) {
        let target = woke
            .since(asked)
            .saturating_add(self.bounds.margin_ns)
            .clamp(self.bounds.min_ns, self.bounds.max_ns);
        if target >= self.lead_ns {
            self.lead_ns = target;
        } else {
            let shed = ((self.lead_ns - target) >> DECAY_SHIFT).max(1);
            self.lead_ns -= shed;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(ns: u64) -> MonoTime {
        MonoTime::from_nanos(ns)
    }

    #[test]
    fn bounds_scale_with_the_period_and_stay_ordered() {
        let b = LeadBounds::for_period(5_000_000);
        assert_eq!((b.min_ns, b.max_ns, b.margin_ns), (50_000, 500_000, 20_000));
        // A short period: the lead can never exceed a tenth of it.
        let b = LeadBounds::for_period(200_000);
        assert_eq!((b.min_ns, b.max_ns), (20_000, 20_000));
    }

    #[test]
    fn grows_at_once_to_a_late_wake_and_caps_at_the_maximum() {
        let mut lead = WakeLead::new(LeadBounds::for_period(5_000_000));
        lead.woke(t(1_000), t(1_000 + 200_000));
        assert_eq!(lead.lead_ns(), 220_000);
        // A spike past the cap: the lead stops at a tenth of the period.
        lead.woke(t(1_000), t(1_000 + 3_000_000));
        assert_eq!(lead.lead_ns(), 500_000);
    }

    #[test]
    fn sheds_its_excess_slowly_down_to_the_minimum() {
        let mut lead = WakeLead::new(LeadBounds::for_period(5_000_000));
        lead.woke(t(0), t(400_000));
        assert_eq!(lead.lead_ns(), 420_000);
        // Punctual wake-ups: one sheds 1/64 of the excess over min.
        lead.woke(t(0), t(0));
        assert_eq!(lead.lead_ns(), 420_000 - (370_000 >> 6));
        // 44 of them halve the excess (within one rounding step per wake-up).
        let mut lead = WakeLead::new(LeadBounds::for_period(5_000_000));
        lead.woke(t(0), t(400_000));
        for _ in 0..44 {
            lead.woke(t(0), t(0));
        }
        let excess = lead.lead_ns() - 50_000;
        assert!((183_000..=186_000).contains(&excess), "excess {excess}");
        for _ in 0..2_000 {
            lead.woke(t(0), t(0));
        }
        assert_eq!(lead.lead_ns(), 50_000);
    }

    #[test]
    fn a_wake_before_its_time_counts_as_punctual() {
        let mut lead = WakeLead::new(LeadBounds::for_period(5_000_000));
        lead.woke(t(1_000_000), t(900_000));
        assert_eq!(lead.lead_ns(), 50_000);
        assert_eq!(lead.wake_at(t(10_000)), t(0));
    }
}
