//! `formation top`: what a running stack's loops say of themselves, from their heartbeats
//! (`LoopStatsSample`, 10 Hz and at exit), as a table of processes and one of the samples they
//! publish. This is the model, pure: it is handed heartbeats and the time, and makes rows and
//! the plain snapshot `--once` prints. `top_screen` subscribes and draws.
//!
//! Rates come from the publishers' own counts (each heartbeat carries its process's published
//! samples per kind), over the last second of heartbeats: top subscribes to no data stream, so
//! attaching costs the loops nothing but one more subscriber of their heartbeats.

use shared::samples::{IPC_KINDS, LoopKind, LoopStatsSample};
use shared::{MonoTime, SimTime};
use std::collections::VecDeque;

/// Heartbeats of one process kept for its rates: a second's worth at 10 Hz, and one more.
const RATE_WINDOW: usize = 11;

/// What a heartbeat says of a loop's fail-safe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FailSafe {
    /// Never entered.
    Never,
    /// Not in it now; entered this many times.
    Left {
        /// Times entered.
        entries: u64,
    },
    /// In it now, since this long before the heartbeat (s).
    In {
        /// Times entered.
        entries: u64,
        /// How long before the heartbeat it began (s).
        for_s: f64,
    },
}

impl std::fmt::Display for FailSafe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FailSafe::Never => write!(f, "-"),
            FailSafe::Left { entries } => write!(f, "off ({entries}x)"),
            FailSafe::In { entries, for_s } => write!(f, "IN {for_s:.1}s ({entries}x)"),
        }
    }
}

/// One process as the table shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessRow {
    /// Its name, as the launcher's deadline table has it (`sim_proc`, `autopilot_proc 1`, ...),
    /// with `#k` for the k-th incarnation top has seen.
    pub name: String,
    /// Its heartbeat's sequence number (in its incarnation).
    pub heartbeat: u64,
    /// The simulated time the heartbeat was sent at (s).
    pub sim_time_s: f64,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles past their deadline.
    pub misses: u64,
    /// Releases skipped.
    pub skipped: u64,
    /// Inputs too late for their cycle.
    pub late: u64,
    /// Execution time p50, p99, max (us).
    pub exec_us: (f64, f64, f64),
    /// End-to-end latency it measures, p50 and p99 (us); `None` for a loop that measures none.
    pub latency_us: Option<(f64, f64)>,
    /// Its fail-safe.
    pub failsafe: FailSafe,
    /// Seconds since its heartbeat was published.
    pub age_s: f64,
    /// It has sent its last heartbeat (it exited).
    pub exited: bool,
}

/// One kind of sample a process publishes, with its rate.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceRow {
    /// The kind (`vehicle_state`, `actuator_command`, `guidance_command`, `predicted_path`).
    pub kind: &'static str,
    /// The publishing process.
    pub publisher: String,
    /// Samples published in all.
    pub published: u64,
    /// Samples lost on receipt by this process of this kind (gaps in sequence).
    pub lost: u64,
    /// Per second of wall time, over the last second of heartbeats.
    pub per_wall_s: Option<f64>,
    /// Per second of simulated time, over the same heartbeats.
    pub per_sim_s: Option<f64>,
}

/// One heartbeat's part in the rates.
#[derive(Debug, Clone, Copy)]
struct RatePoint {
    published: MonoTime,
    sim_time: SimTime,
    counts: [u64; 4],
}

#[derive(Debug, Clone)]
struct Process {
    kind: LoopKind,
    instance: u32,
    /// Incarnations seen (a new epoch is a restarted process).
    incarnations: u32,
    latest: LoopStatsSample,
    window: VecDeque<RatePoint>,
}

/// The model: every process's latest heartbeat and the last second of them.
#[derive(Debug, Clone, Default)]
pub struct Top {
    processes: Vec<Process>,
    /// Instances seen of each kind, for the names.
    per_kind: [u32; 3],
}

impl Top {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes a heartbeat. One that does not name a known kind of loop is ignored (and a stale
    /// one of an incarnation already replaced).
    pub fn take(&mut self, s: &LoopStatsSample) {
        let Ok(kind) = LoopKind::from_code(s.kind) else {
            return;
        };
        let point = RatePoint {
            published: s.stamp.published,
            sim_time: s.stamp.sim_time,
            counts: s.ipc.map(|c| c.published),
        };
        let at = self
            .processes
            .iter()
            .position(|p| (p.kind, p.instance) == (kind, s.instance));
        match at {
            Some(i) => {
                let p = &mut self.processes[i];
                if s.stamp.epoch > p.latest.stamp.epoch {
                    p.incarnations += 1;
                    p.window.clear();
                } else if s.stamp.epoch < p.latest.stamp.epoch || s.stamp.seq < p.latest.stamp.seq {
                    return;
                }
                p.latest = *s;
                if p.window.len() == RATE_WINDOW {
                    p.window.pop_front();
                }
                p.window.push_back(point);
            }
            None => {
                self.per_kind[kind as usize] += 1;
                self.processes.push(Process {
                    kind,
                    instance: s.instance,
                    incarnations: 1,
                    latest: *s,
                    window: VecDeque::from([point]),
                });
                self.processes
                    .sort_by_key(|p| (p.kind as usize, p.instance));
            }
        }
    }

    /// Processes seen.
    pub fn len(&self) -> usize {
        self.processes.len()
    }

    /// None seen yet.
    pub fn is_empty(&self) -> bool {
        self.processes.is_empty()
    }

    /// Whether every process seen has sent its last heartbeat.
    pub fn all_exited(&self) -> bool {
        !self.processes.is_empty() && self.processes.iter().all(|p| p.latest.is_final == 1)
    }

    fn name(&self, p: &Process) -> String {
        // The launcher's names: one process of a kind has none of its instance.
        let base = format!("{}_proc", p.kind.name());
        let name = if p.kind == LoopKind::Sim || self.per_kind[p.kind as usize] == 1 {
            base
        } else {
            format!("{base} {}", p.instance)
        };
        if p.incarnations > 1 {
            format!("{name} #{}", p.incarnations)
        } else {
            name
        }
    }

    /// The process table at `now`.
    pub fn rows(&self, now: MonoTime) -> Vec<ProcessRow> {
        let us = |ns: u64| ns as f64 / 1e3;
        self.processes
            .iter()
            .map(|p| {
                let s = &p.latest;
                let failsafe = if s.failsafe_entries == 0 {
                    FailSafe::Never
                } else if s.failsafe_left < s.failsafe_entered {
                    FailSafe::In {
                        entries: s.failsafe_entries,
                        for_s: s.stamp.published.secs_since(s.failsafe_entered),
                    }
                } else {
                    FailSafe::Left {
                        entries: s.failsafe_entries,
                    }
                };
                ProcessRow {
                    name: self.name(p),
                    heartbeat: s.stamp.seq,
                    sim_time_s: s.stamp.sim_time.secs(),
                    cycles: s.cycles,
                    misses: s.deadline_misses,
                    skipped: s.skipped_releases,
                    late: s.late_inputs,
                    exec_us: (
                        us(s.execution.p50),
                        us(s.execution.p99),
                        us(s.execution.max),
                    ),
                    latency_us: (s.latency.max > 0).then(|| (us(s.latency.p50), us(s.latency.p99))),
                    failsafe,
                    age_s: now.secs_since(s.stamp.published),
                    exited: s.is_final == 1,
                }
            })
            .collect()
    }

    /// Every kind of sample each process publishes, with its rate.
    pub fn services(&self) -> Vec<ServiceRow> {
        let mut rows = Vec::new();
        for p in &self.processes {
            // The window's first and last heartbeats, and the wall and simulated time between.
            let ends = p.window.front().zip(p.window.back());
            let wall = ends.map_or(0.0, |(a, b)| b.published.secs_since(a.published));
            let sim = ends.map_or(0.0, |(a, b)| b.sim_time.secs() - a.sim_time.secs());
            for (k, kind) in IPC_KINDS.iter().enumerate() {
                let published = p.latest.ipc[k].published;
                if published == 0 {
                    continue;
                }
                let rate = |span: f64| -> Option<f64> {
                    let (a, b) = ends?;
                    (span > 0.0).then(|| b.counts[k].saturating_sub(a.counts[k]) as f64 / span)
                };
                rows.push(ServiceRow {
                    kind,
                    publisher: self.name(p),
                    published,
                    lost: p.latest.ipc[k].lost,
                    per_wall_s: rate(wall),
                    per_sim_s: rate(sim),
                });
            }
        }
        rows
    }

    /// The plain snapshot `--once` prints: the process table and the sample rates.
    pub fn text(&self, namespace: &str, now: MonoTime) -> String {
        let rows = self.rows(now);
        let sim_s = rows.iter().map(|r| r.sim_time_s).fold(0.0f64, f64::max);
        let mut out = format!(
            "run {namespace}: {} processes, simulated time {sim_s:.1} s\n\
             process              heartbeat    sim s     cycles  misses skipped    late  exec p50/p99/max (us)     latency p50/p99 (us)  fail-safe      age s\n",
            rows.len()
        );
        for r in &rows {
            let latency = r
                .latency_us
                .map_or_else(|| "-".to_string(), |(a, b)| format!("{a:.1} / {b:.1}"));
            out.push_str(&format!(
                "{:<20} {:>9} {:>8.2} {:>10} {:>7} {:>7} {:>7}  {:>7.1} {:>7.1} {:>8.1}  {:>20}  {:<13} {:>6.2}{}\n",
                r.name,
                r.heartbeat,
                r.sim_time_s,
                r.cycles,
                r.misses,
                r.skipped,
                r.late,
                r.exec_us.0,
                r.exec_us.1,
                r.exec_us.2,
                latency,
                r.failsafe.to_string(),
                r.age_s,
                if r.exited { "  exited" } else { "" },
            ));
        }
        out.push_str("samples              publisher             published      lost   per s (wall)   per s (sim)\n");
        for s in self.services() {
            let rate = |r: Option<f64>| r.map_or_else(|| "-".to_string(), |v| format!("{v:.1}"));
            out.push_str(&format!(
                "{:<20} {:<20} {:>10} {:>9} {:>14} {:>13}\n",
                s.kind,
                s.publisher,
                s.published,
                s.lost,
                rate(s.per_wall_s),
                rate(s.per_sim_s),
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::samples::Stamp;

    fn beat(kind: LoopKind, instance: u32, seq: u64, epoch: u64, states: u64) -> LoopStatsSample {
        let mut s = LoopStatsSample {
            stamp: Stamp {
                seq,
                sim_time: SimTime::from_nanos(seq * 100_000_000),
                published: MonoTime::from_nanos(epoch + seq * 50_000_000),
                epoch: MonoTime::from_nanos(epoch),
                ..Stamp::default()
            },
            kind: kind as u32,
            instance,
            cycles: seq * 20,
            ..LoopStatsSample::default()
        };
        s.ipc[0].published = states;
        s
    }

    #[test]
    fn rates_come_from_the_publishers_counts_over_the_last_second() {
        let mut top = Top::new();
        // The sim: 3 aircraft at 200 Hz of simulated time, flown at twice real time.
        for seq in 0..30 {
            top.take(&beat(LoopKind::Sim, 0, seq, 1_000, seq * 60));
        }
        let s = &top.services()[0];
        assert_eq!(
            (s.kind, s.publisher.as_str()),
            ("vehicle_state", "sim_proc")
        );
        assert_eq!(s.published, 29 * 60);
        // 10 heartbeats apart: 600 states over 1 s of simulated time and 0.5 s of wall time.
        assert!((s.per_sim_s.unwrap() - 600.0).abs() < 1e-9, "{s:?}");
        assert!((s.per_wall_s.unwrap() - 1200.0).abs() < 1e-9, "{s:?}");
    }

    #[test]
    fn processes_are_named_as_the_launcher_names_them_and_restarts_counted() {
        let mut top = Top::new();
        top.take(&beat(LoopKind::Mpc, 0, 1, 5, 0));
        for i in [2, 0, 1] {
            top.take(&beat(LoopKind::Autopilot, i, 1, 5, 0));
        }
        top.take(&beat(LoopKind::Sim, 0, 1, 5, 0));
        // A restarted autopilot 1: a later epoch, its sequence from 0 again.
        top.take(&beat(LoopKind::Autopilot, 1, 0, 9, 0));
        // A late heartbeat of the dead one changes nothing.
        top.take(&beat(LoopKind::Autopilot, 1, 7, 5, 0));
        let names: Vec<String> = top
            .rows(MonoTime::from_nanos(10))
            .into_iter()
            .map(|r| r.name)
            .collect();
        assert_eq!(
            names,
            [
                "sim_proc",
                "autopilot_proc 0",
                "autopilot_proc 1 #2",
                "autopilot_proc 2",
                "mpc_proc"
            ]
        );
        let text = top.text("ns", MonoTime::from_nanos(10));
        assert!(text.contains("5 processes"), "{text}");
    }

    #[test]
    fn a_fail_safe_in_force_says_since_when() {
        let mut top = Top::new();
        let mut s = beat(LoopKind::Autopilot, 0, 40, 0, 0);
        s.failsafe_entries = 2;
        s.failsafe_entered = MonoTime::from_nanos(1_500_000_000);
        s.failsafe_left = MonoTime::from_nanos(1_000_000_000);
        top.take(&s);
        let row = &top.rows(MonoTime::from_nanos(2_500_000_000))[0];
        assert_eq!(
            row.failsafe,
            FailSafe::In {
                entries: 2,
                for_s: 0.5
            }
        );
        assert!((row.age_s - 0.5).abs() < 1e-9);
        assert_eq!(row.failsafe.to_string(), "IN 0.5s (2x)");
    }
}
