//! Percentile summaries of measured durations, through hdrhistogram.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Percentiles of a set of durations (us).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Number of samples.
    pub count: u64,
    /// Median (us).
    pub p50: f64,
    /// 90th percentile (us).
    pub p90: f64,
    /// 99th percentile (us).
    pub p99: f64,
    /// 99.9th percentile (us).
    pub p999: f64,
    /// Largest (us).
    pub max: f64,
}

/// A histogram of nanoseconds from 1 ns to 100 s at 3 significant digits.
pub fn histogram_ns() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("static histogram bounds are valid")
}

/// The percentiles of `h` (recorded in ns), in us.
pub fn percentiles(h: &Histogram<u64>) -> Percentiles {
    let us = |ns: u64| ns as f64 / 1000.0;
    Percentiles {
        count: h.len(),
        p50: us(h.value_at_quantile(0.5)),
        p90: us(h.value_at_quantile(0.9)),
        p99: us(h.value_at_quantile(0.99)),
        p999: us(h.value_at_quantile(0.999)),
        max: us(h.max()),
    }
}

/// The percentiles of `samples_ns`, in us.
pub fn summarize(samples_ns: &[u64]) -> Percentiles {
    let mut h = histogram_ns();
    for &ns in samples_ns {
        h.saturating_record(ns.max(1));
    }
    percentiles(&h)
}
