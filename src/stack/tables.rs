//! The tables a stack run prints after its summary: every loop's deadline accounting with the
//! end-to-end latencies and the sample accounting, and the faults.

use super::StackStats;
use crate::faults::{FaultLog, Span};

/// The deadline table of a stack run: one row per process loop, then the end-to-end latencies
/// and the sample accounting.
pub fn loops_table(stats: &StackStats, report: &crate::report::Report) -> String {
    let us = |ns: u64| ns as f64 / 1e3;
    let mut out = String::from(
        "loop                        period   cycles  misses skipped    late  exec p50/p99/max (us)        jitter p99 (us) fail-safe  wake p50/p99 (us)  poll p50/p99 (us) poll %core  publish p50/p99 (us)\n",
    );
    for (name, s) in &stats.loops {
        out.push_str(&format!(
            "{:<26} {:>5.0} ms {:>8} {:>7} {:>7} {:>7}  {:>8.1} {:>8.1} {:>9.1}  {:>10.1} {:>9}  {:>8.1} {:>8.1}  {:>8.1} {:>8.1} {:>9.2}  {:>9.1} {:>9.1}\n",
            name,
            s.period_ns as f64 / 1e6,
            s.cycles,
            s.deadline_misses,
            s.skipped_releases,
            s.late_inputs,
            us(s.execution.p50),
            us(s.execution.p99),
            us(s.execution.max),
            us(s.jitter.p99),
            s.failsafe_entries,
            us(s.wake.p50),
            us(s.wake.p99),
            us(s.poll.p50),
            us(s.poll.p99),
            100.0 * crate::report::poll_core_share(s),
            us(s.publish.p50),
            us(s.publish.p99),
        ));
    }
    if let Some(l) = &report.latency_us {
        for (name, p) in [
            ("state -> actuator", &l.state_to_actuator),
            ("state -> guidance", &l.state_to_guidance),
        ] {
            out.push_str(&format!(
                "latency {name:<18} p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us\n",
                p.p50, p.p99, p.p999, p.max
            ));
        }
    }
    if let Some(ipc) = &report.ipc {
        for (kind, c) in ipc {
            out.push_str(&format!(
                "ipc {kind:<22} published {}, received {}, invalid {}, lost {}\n",
                c.published, c.received, c.dropped_invalid, c.lost
            ));
        }
    }
    out
}

/// The faults of a stack run, one line each (empty without faults).
pub fn faults_table(log: &FaultLog) -> String {
    if log.records.is_empty() {
        return String::new();
    }
    let span = |v: Option<Span>| {
        v.map_or_else(|| "-".to_string(), |s| format!("{:.3}-{:.3}", s.min, s.max))
    };
    let mut out = String::from(
        "faults of each kind             faults recovered  detected (s)    back (s)        re-formed (s)\n",
    );
    for t in &log.tallies {
        out.push_str(&format!(
            "{:<32} {:>6} {:>9}  {:<15} {:<15} {}\n",
            format!("{} {}", t.target, t.what),
            t.faults,
            t.recovered,
            span(t.detected_s),
            span(t.rejoined_s),
            span(t.recovered_s),
        ));
    }
    let all = log.faults();
    if all > log.records.len() as u64 {
        out.push_str(&format!(
            "the newest {} of {all} faults:\n",
            log.records.len()
        ));
    }
    let secs = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |s| format!("{s:.3}"));
    out.push_str(
        "fault                    process                 at (s) detected rejoined recovered  fail-safe: process entered/for (s)\n",
    );
    for f in &log.records {
        let spells: Vec<String> = f
            .failsafe
            .iter()
            .map(|s| format!("{} {:.3}/{:.2}", s.process, s.entered_after_s, s.duration_s))
            .collect();
        out.push_str(&format!(
            "{:<24} {:<22} {:>7.1} {:>8} {:>8} {:>9}  {}\n",
            f.what,
            f.process,
            f.at_s,
            secs(f.detected_after_s),
            secs(f.rejoined_after_s),
            secs(f.recovered_after_s),
            if spells.is_empty() {
                "none".to_string()
            } else {
                spells.join(", ")
            }
        ));
    }
    out
}

/// Over several hosts: one row per host's bridge (what crossed zenoh, what it refused, what
/// was lost on the way) and its round trips to each peer.
pub fn hosts_table(hosts: &[super::HostTraffic]) -> String {
    if hosts.is_empty() {
        return String::new();
    }
    let mut out = String::from(
        "host         sent (samples/kB)   received (samples/kB)  invalid    lost  round trips to peers min/mean/max (us)\n",
    );
    for h in hosts {
        let Some(s) = &h.stats else {
            out.push_str(&format!("{:<12} (its bridge said nothing)\n", h.host));
            continue;
        };
        let peers: Vec<String> = s
            .peers
            .iter()
            .map(|p| {
                format!(
                    "{} {:.0}/{:.0}/{:.0}",
                    p.host, p.rtt_min_us, p.rtt_mean_us, p.rtt_max_us
                )
            })
            .collect();
        out.push_str(&format!(
            "{:<12} {:>9} {:>9.0}   {:>11} {:>9.0}  {:>7} {:>7}  {}\n",
            h.host,
            s.sent.samples,
            s.sent.bytes as f64 / 1e3,
            s.received.samples,
            s.received.bytes as f64 / 1e3,
            s.dropped_invalid,
            s.lost,
            peers.join(", ")
        ));
    }
    out
}
