//! The two clocks of a run, as types. [`SimTime`] is simulated time, what the plant has flown
//! since the run began; [`MonoTime`] is CLOCK_MONOTONIC on the host, what releases, deadlines
//! and latencies are measured on. Both are nanoseconds in a `u64` on the wire
//! (`#[repr(transparent)]`), neither turns into the other, and each has one conversion rule.
//!
//! ```
//! use shared::time::{MonoTime, SimTime};
//! // Seconds to simulated time: rounded to the nearest nanosecond.
//! assert_eq!(SimTime::from_secs(0.005).nanos(), 5_000_000);
//! assert_eq!(SimTime::from_nanos(2_500_000_000).secs(), 2.5);
//! // Monotonic times: how long from one to the other, never negative.
//! let (a, b) = (MonoTime::from_nanos(1_000), MonoTime::from_nanos(4_000));
//! assert_eq!(b.since(a), 3_000);
//! assert_eq!(a.since(b), 0);
//! ```

use serde::{Deserialize, Serialize};

/// A point on simulated time (ns since the run's start).
#[repr(transparent)]
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
#[serde(transparent)]
pub struct SimTime(u64);

impl SimTime {
    /// The run's start.
    pub const ZERO: Self = Self(0);

    /// `ns` nanoseconds after the start.
    pub const fn from_nanos(ns: u64) -> Self {
        Self(ns)
    }

    /// Nanoseconds since the start.
    pub const fn nanos(self) -> u64 {
        self.0
    }

    /// The one rule from seconds: rounded to the nearest nanosecond; a negative (or NaN) time
    /// is the start.
    pub fn from_secs(secs: f64) -> Self {
        Self((secs * 1e9).round().max(0.0) as u64)
    }

    /// Seconds since the start.
    pub fn secs(self) -> f64 {
        self.0 as f64 * 1e-9
    }
}

/// A point on CLOCK_MONOTONIC (ns), which every process of a host reads alike, so two stamps of
/// one host compare. Only the process runtime reads the clock; everything else is given times.
#[repr(transparent)]
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
#[serde(transparent)]
pub struct MonoTime(u64);

impl MonoTime {
    /// The clock's zero (a time no process publishes at: "never").
    pub const ZERO: Self = Self(0);

    /// `ns` on the clock.
    pub const fn from_nanos(ns: u64) -> Self {
        Self(ns)
    }

    /// Nanoseconds on the clock.
    pub const fn nanos(self) -> u64 {
        self.0
    }

    /// Nanoseconds from `earlier` to this time; 0 when `earlier` is not earlier.
    pub const fn since(self, earlier: MonoTime) -> u64 {
        self.0.saturating_sub(earlier.0)
    }

    /// Seconds from `earlier` to this time; 0 when `earlier` is not earlier.
    pub fn secs_since(self, earlier: MonoTime) -> f64 {
        self.since(earlier) as f64 * 1e-9
    }

    /// The time `ns` later.
    pub const fn plus(self, ns: u64) -> MonoTime {
        Self(self.0 + ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_time_rounds_to_whole_nanoseconds() {
        assert_eq!(SimTime::from_secs(0.005).nanos(), 5_000_000);
        assert_eq!(SimTime::from_secs(240.0).nanos(), 240_000_000_000);
        assert_eq!(SimTime::from_secs(-1.0), SimTime::ZERO);
        assert_eq!(SimTime::from_secs(f64::NAN), SimTime::ZERO);
    }
}
