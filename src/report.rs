//! The run report: one JSON object with the scenario, the metrics, the MPC's accounting and
//! compute times, and a digest of the trajectories; and the summary printed at the end of a run.

use crate::metrics::Metrics;
use crate::recording::Recording;
use hdrhistogram::Histogram;
use serde::Serialize;
use shared::formation::Architecture;
use shared::samples::{IPC_KINDS, IpcCounts, LoopKind, LoopStatsSample, PercentilesNs};
use shared::scenario::Scenario;

/// p50, p99 and max of a distribution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl Percentiles {
    fn of_histogram(h: &Histogram<u64>, scale: f64) -> Self {
        Self {
            p50: h.value_at_quantile(0.5) as f64 * scale,
            p99: h.value_at_quantile(0.99) as f64 * scale,
            max: h.max() as f64 * scale,
        }
    }
}

/// The MPC's side of the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MpcReport {
    /// MPC cycles run.
    pub cycles: usize,
    /// QP solves attempted (one per cycle centralized, one per aircraft per cycle decentralized).
    pub solves: usize,
    /// Solves that failed and fell back to the previous plan.
    pub failures: usize,
    /// Solves in which a slack carried a violation (a separation or obstacle constraint gave).
    pub slack_used: usize,
    /// The largest such slack (m): how far a plan had to cut into d_min or an obstacle's margin.
    pub slack_max_m: f64,
    /// Median interior-point iterations.
    pub iterations_p50: u64,
    /// Most interior-point iterations.
    pub iterations_max: u64,
    /// Time of one QP solve as the solver measures it: clarabel's own timers, or for riccati the
    /// monotonic clock the process hands the controller (ms).
    pub solve_ms: Percentiles,
    /// Wall time of a whole MPC cycle: assembling and solving every QP of the cycle (ms).
    pub cycle_ms: Percentiles,
    /// The MPC period (ms).
    pub period_ms: f64,
    /// p99 cycle time over the period: above 1, the MPC would not keep up in real time.
    pub realtime_ratio: f64,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Scenario name.
    pub scenario: String,
    /// How time advanced: "inprocess" (simulated time, one process).
    pub clock: String,
    /// Number of aircraft.
    pub vehicles: usize,
    /// leader_follower or virtual_structure.
    pub architecture: String,
    /// centralized or decentralized.
    pub mode: String,
    /// The scenario's minimum separation (m).
    pub d_min_m: f64,
    /// The flight figures (collisions, separation, clearance, formation and tracking errors),
    /// flattened into the report's top level.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// The MPC's accounting.
    pub mpc: MpcReport,
    /// Wall time of one aircraft's autopilot period (autopilot step and physics), in us, in an
    /// in-process run; null for the process stack, whose loops report their own times.
    pub vehicle_period_us: Option<Percentiles>,
    /// SHA-256 of every vehicle's recorded state sequence (hex), for determinism checks.
    pub trajectory_digest: String,
    /// Process stack only: every loop's deadline accounting, by kind, one entry per process.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loops: Option<LoopsReport>,
    /// Process stack only: end-to-end latencies (us).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_us: Option<LatencyReport>,
    /// Process stack only: samples published, received, dropped as invalid and lost, per kind,
    /// summed over every process (the launcher's recording included).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ipc: Option<std::collections::BTreeMap<String, IpcCounts>>,
    /// Process stack only: the newest [`crate::faults::FAULTS_KEPT`] faults (injected, or a death
    /// or hang the launcher noticed): what, when, detection, time in fail-safe, recovery.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub faults: Option<Vec<crate::faults::FaultRecord>>,
    /// Process stack only: every fault, tallied by kind of target and fault: how many, how many
    /// recovered, the span of each measured time.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault_tallies: Option<Vec<crate::faults::FaultTally>>,
    /// `formation soak` only: the invariants and what was measured for them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub soak: Option<crate::soak::SoakReport>,
    /// Decentralized: the neighbours each aircraft's QP held, one entry per aircraft.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub neighbours: Option<Vec<NeighboursReport>>,
    /// With a link model: what each directed link did with the plans sent over it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub links: Option<Vec<LinkReport>>,
    /// With `[sensors]`: the navigation estimate's error against the truth, per quantity, and
    /// when an aircraft's estimate was untrustworthy.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimation: Option<crate::estimation::EstimationReport>,
    /// Over several hosts: what each host's bridge carried over zenoh, and the link cuts made.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hosts: Option<HostsReport>,
    /// With `--log`: what the log holds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log: Option<LogReport>,
    /// Process stack only: every process incarnation's resident memory and descriptors after
    /// its warm-up, the launcher's last (its warm-up in simulated seconds recorded).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resources: Option<Vec<crate::soak::ResourceReport>>,
    /// Made again from a log cut off (SIGKILL, a crash, a full disk): where the cut is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_cut: Option<String>,
}

/// The run's log, as written.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LogReport {
    /// The file.
    pub path: String,
    /// Messages written.
    pub messages: u64,
    /// Bytes of the file.
    pub bytes: u64,
    /// Samples dropped because the log's queue was full (realtime runs never wait for it).
    pub dropped: u64,
    /// Why the log ended before the run did (a full disk, say); null if it is whole.
    pub ended_early: Option<String>,
}

/// A run over several hosts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HostsReport {
    /// How cross-host latencies are measured: on one machine every host's stamps are on one
    /// CLOCK_MONOTONIC; across machines each has its own, and the bridges measure round trips.
    pub clock: String,
    /// One per host: its bridge's samples and bytes over zenoh, both ways, and what it dropped.
    pub bridges: Vec<BridgeReport>,
    /// The link cuts: aircraft, seconds after the start it went down and came back.
    pub cuts: Vec<CutReport>,
}

/// One host's bridge.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BridgeReport {
    /// The host.
    pub host: String,
    /// What the bridge said it carried; null if it died without saying.
    pub traffic: Option<bridge::bridge::BridgeStats>,
}

/// One link cut.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CutReport {
    /// The aircraft whose host was cut off.
    pub aircraft: u32,
    /// When its link went down (s after the start).
    pub down_s: f64,
    /// When it came back (s after the start); null if it did not.
    pub up_s: Option<f64>,
}

/// The neighbours one aircraft's QP held (decentralized).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NeighboursReport {
    /// The aircraft.
    pub aircraft: usize,
    /// Fewest in one cycle.
    pub min: usize,
    /// Mean over the cycles.
    pub mean: f64,
    /// Most in one cycle.
    pub max: usize,
    /// Each change: from `time_s` on, these aircraft (the first entry is the first cycle's).
    pub changes: Vec<NeighbourChange>,
}

/// From a time on, the aircraft a QP held.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NeighbourChange {
    /// The cycle's time (s).
    pub time_s: f64,
    /// The aircraft held, ascending.
    pub neighbours: Vec<usize>,
}

/// One directed link of the link model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkReport {
    /// The sender.
    pub from: usize,
    /// The receiver.
    pub to: usize,
    /// Plans sent, delivered, dropped by the model (by cause), superseded, lost.
    #[serde(flatten)]
    pub count: links::LinkCount,
    /// The age of the sender's plan each time the receiver's QP held it (ms): one MPC period
    /// over a perfect link.
    pub age_ms: Option<Percentiles>,
    /// Spells of at least `DOWN_SPELL_MIN` (3) plans dropped in a row (s): [from, to].
    pub down_s: Vec<(f64, f64)>,
}

/// A distribution in us: min, p50, p90, p99, p99.9, max.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Distribution {
    /// Smallest.
    pub min: f64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

impl Distribution {
    fn of(p: &PercentilesNs) -> Self {
        let us = |v: u64| v as f64 / 1e3;
        Self {
            min: us(p.min),
            p50: us(p.p50),
            p90: us(p.p90),
            p99: us(p.p99),
            p999: us(p.p999),
            max: us(p.max),
        }
    }
}

/// One process loop's deadline accounting (`docs/ARCHITECTURE.md`, "Deadlines").
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopReport {
    /// The process, as the loop table names it.
    pub process: String,
    /// Aircraft index, or 0 for a loop of all.
    pub instance: u32,
    /// Period (ms).
    pub period_ms: f64,
    /// Relative deadline (ms).
    pub deadline_ms: f64,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that ended past their deadline.
    pub deadline_misses: u64,
    /// Releases skipped after overruns.
    pub skipped_releases: u64,
    /// Release jitter (us).
    pub jitter_us: Distribution,
    /// Execution time (us).
    pub execution_us: Distribution,
    /// Age of the newest input when used (us).
    pub input_age_us: Distribution,
    /// The cycle with the longest execution: index, simulated time (s), execution (us).
    pub worst_cycle: (u64, f64, f64),
    /// p99 execution time over the period.
    pub realtime_ratio: f64,
    /// Calls into the system heap in the steady-state loop (after its first 20 cycles); null
    /// if not counted.
    pub steady_state_allocations: Option<u64>,
    /// Small blocks the steady-state loop took from the process's fixed pool instead (iceoryx2
    /// 0.10 takes one per sample sent); null if not counted.
    pub steady_state_pool_blocks: Option<u64>,
    /// The most pool blocks in use at once.
    pub pool_high_water_blocks: u64,
    /// Inputs too late for their cycle, which ran on the previous one (the sim: actuator
    /// commands after their window, the previous command held).
    pub late_inputs: u64,
    /// Times the loop entered its fail-safe (an input gone stale).
    pub failsafe_entries: u64,
    /// Cycles it ran in its fail-safe.
    pub failsafe_cycles: u64,
    /// How late its timed wake-ups came after the time they asked for (us; realtime).
    pub wake_us: Distribution,
    /// How long a cycle that polled spent polling, for its release or its inputs (us).
    pub poll_us: Distribution,
    /// All its polling over the time its cycles spanned: the share of a core it spent polling.
    pub poll_core_share: f64,
    /// How long a cycle took to publish its outputs (us; part of its execution time).
    pub publish_us: Distribution,
}

/// The loops of a stack run, by kind.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopsReport {
    /// The sim.
    pub sim: Vec<LoopReport>,
    /// The autopilots.
    pub autopilot: Vec<LoopReport>,
    /// The MPC(s).
    pub mpc: Vec<LoopReport>,
}

/// p50, p99, p99.9 and max in us.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyPercentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

/// End-to-end latencies of a stack run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyReport {
    /// State published -> actuator command received by the sim (all aircraft).
    pub state_to_actuator: LatencyPercentiles,
    /// State published -> the guidance computed from it received by the autopilot (the worst
    /// autopilot's figure at each percentile).
    pub state_to_guidance: LatencyPercentiles,
}

/// A loop's polling over the time its cycles spanned (cycles times period).
pub fn poll_core_share(s: &LoopStatsSample) -> f64 {
    let spanned_ns = s.cycles as f64 * s.period_ns as f64;
    if spanned_ns > 0.0 {
        s.polling_ns as f64 / spanned_ns
    } else {
        0.0
    }
}

fn latency(p: &PercentilesNs) -> LatencyPercentiles {
    let d = Distribution::of(p);
    LatencyPercentiles {
        p50: d.p50,
        p99: d.p99,
        p999: d.p999,
        max: d.max,
    }
}

/// Adds a stack run's faults: listed in a soak's report even when there were none, in another
/// run's only if there were any.
pub fn add_faults(report: &mut Report, faults: &crate::faults::FaultLog, soak: bool) {
    if soak || !faults.records.is_empty() {
        report.faults = Some(faults.records.clone());
        report.fault_tallies = Some(faults.tallies.clone());
    }
}

/// Adds a stack run's loops, latencies and sample accounting to its report. `launcher_ipc` is
/// the launcher's own receiving, per sample kind.
pub fn add_stack(
    report: &mut Report,
    loops: &[(String, LoopStatsSample)],
    launcher_ipc: [IpcCounts; 4],
) {
    let mut by_kind = LoopsReport {
        sim: vec![],
        autopilot: vec![],
        mpc: vec![],
    };
    let mut ipc: Vec<IpcCounts> = vec![IpcCounts::default(); IPC_KINDS.len()];
    for (total, c) in ipc.iter_mut().zip(&launcher_ipc) {
        *total = total.plus(c);
    }
    let mut to_actuator = PercentilesNs::default();
    let mut to_guidance = PercentilesNs::default();
    for (name, s) in loops {
        let entry = LoopReport {
            process: name.clone(),
            instance: s.instance,
            period_ms: s.period_ns as f64 / 1e6,
            deadline_ms: s.deadline_ns as f64 / 1e6,
            cycles: s.cycles,
            deadline_misses: s.deadline_misses,
            skipped_releases: s.skipped_releases,
            jitter_us: Distribution::of(&s.jitter),
            execution_us: Distribution::of(&s.execution),
            input_age_us: Distribution::of(&s.input_age),
            worst_cycle: (
                s.worst_cycle,
                s.worst_cycle_sim_time.secs(),
                s.worst_cycle_ns as f64 / 1e3,
            ),
            realtime_ratio: if s.period_ns > 0 {
                s.execution.p99 as f64 / s.period_ns as f64
            } else {
                0.0
            },
            steady_state_allocations: (s.steady_state_allocations != u64::MAX)
                .then_some(s.steady_state_allocations),
            steady_state_pool_blocks: (s.steady_state_pool_blocks != u64::MAX)
                .then_some(s.steady_state_pool_blocks),
            pool_high_water_blocks: s.pool_high_water_blocks,
            late_inputs: s.late_inputs,
            failsafe_entries: s.failsafe_entries,
            failsafe_cycles: s.failsafe_cycles,
            wake_us: Distribution::of(&s.wake),
            poll_us: Distribution::of(&s.poll),
            publish_us: Distribution::of(&s.publish),
            poll_core_share: poll_core_share(s),
        };
        for (total, c) in ipc.iter_mut().zip(&s.ipc) {
            *total = total.plus(c);
        }
        match LoopKind::from_code(s.kind) {
            Ok(LoopKind::Sim) => {
                to_actuator = s.latency;
                by_kind.sim.push(entry);
            }
            Ok(LoopKind::Autopilot) => {
                let l = &s.latency;
                to_guidance = PercentilesNs {
                    min: to_guidance.min.max(l.min),
                    p50: to_guidance.p50.max(l.p50),
                    p90: to_guidance.p90.max(l.p90),
                    p99: to_guidance.p99.max(l.p99),
                    p999: to_guidance.p999.max(l.p999),
                    max: to_guidance.max.max(l.max),
                };
                by_kind.autopilot.push(entry);
            }
            Ok(LoopKind::Mpc) => by_kind.mpc.push(entry),
            Err(_) => {}
        }
    }
    // The MPC's real-time ratio from its own loop: the worst instance's p99 execution / period.
    if let Some(worst) = by_kind
        .mpc
        .iter()
        .map(|m| m.realtime_ratio)
        .max_by(f64::total_cmp)
    {
        report.mpc.realtime_ratio = worst;
    }
    report.loops = Some(by_kind);
    report.latency_us = Some(LatencyReport {
        state_to_actuator: latency(&to_actuator),
        state_to_guidance: latency(&to_guidance),
    });
    report.ipc = Some(
        IPC_KINDS
            .iter()
            .zip(ipc)
            .map(|(k, c)| (k.to_string(), c))
            .collect(),
    );
}

/// The report of a run.
pub fn build(scenario: &Scenario, recording: &Recording, metrics: &Metrics, clock: &str) -> Report {
    let m = &recording.mpc;
    let cycle_ms = Percentiles::of_histogram(&m.cycle_us, 1e-3);
    let period_ms = scenario.rates.mpc_period_s * 1e3;
    Report {
        scenario: scenario.name.clone(),
        clock: clock.to_string(),
        vehicles: scenario.vehicles.len(),
        architecture: match scenario.formation.architecture {
            Architecture::LeaderFollower => "leader_follower",
            Architecture::VirtualStructure => "virtual_structure",
        }
        .to_string(),
        mode: scenario.mpc.mode.to_string(),
        d_min_m: scenario.mpc.d_min_m,
        metrics: metrics.clone(),
        mpc: MpcReport {
            cycles: m.cycles,
            solves: m.solves,
            failures: m.failures,
            slack_used: m.slack_used,
            slack_max_m: m.slack_max_m,
            iterations_p50: m.iterations.value_at_quantile(0.5),
            iterations_max: m.iterations.max(),
            solve_ms: Percentiles::of_histogram(&m.solve_us, 1e-3),
            cycle_ms,
            period_ms,
            realtime_ratio: cycle_ms.p99 / period_ms,
        },
        vehicle_period_us: (!recording.vehicle_period_ns.is_empty())
            .then(|| Percentiles::of_histogram(&recording.vehicle_period_ns, 1e-3)),
        trajectory_digest: recording.trajectory_digest(),
        loops: None,
        latency_us: None,
        ipc: None,
        faults: None,
        fault_tallies: None,
        soak: None,
        hosts: None,
        log: None,
        resources: None,
        log_cut: None,
        neighbours: recording.exchange.as_ref().map(neighbours_report),
        estimation: recording.estimation.as_ref().map(|e| e.report()),
        links: recording
            .exchange
            .as_ref()
            .filter(|x| !x.links.is_empty())
            .map(|x| {
                x.links
                    .iter()
                    .map(|l| LinkReport {
                        from: l.from,
                        to: l.to,
                        count: l.count,
                        age_ms: (!l.age_us.is_empty())
                            .then(|| Percentiles::of_histogram(&l.age_us, 1e-3)),
                        down_s: l.down_s.clone(),
                    })
                    .collect()
            }),
    }
}

fn neighbours_report(x: &crate::exchange_record::ExchangeRecord) -> Vec<NeighboursReport> {
    x.neighbours
        .iter()
        .enumerate()
        .map(|(aircraft, t)| NeighboursReport {
            aircraft,
            min: t.min,
            mean: if t.cycles == 0 {
                0.0
            } else {
                t.sum as f64 / t.cycles as f64
            },
            max: t.max,
            changes: t
                .changes
                .iter()
                .map(|(time_s, n)| NeighbourChange {
                    time_s: *time_s,
                    neighbours: n.clone(),
                })
                .collect(),
        })
        .collect()
}

/// The summary printed at the end of a run.
pub fn summary(r: &Report) -> String {
    let f = &r.metrics;
    let clearance = f
        .min_obstacle_clearance_m
        .map_or_else(|| "no obstacles".to_string(), |c| format!("{c:.2} m"));
    let mut out = format!(
        "Scenario {} ({} aircraft, {}, {}), {:.0} s flown, clock {}\n\
         collisions           {}\n\
         min separation       {:.2} m (d_min {:.1} m)\n\
         min obstacle clear.  {}\n\
         formation error      rms {:.2} m, max {:.2} m (after 20 s); last 20 s rms {:.2} m\n\
         tracking error       rms {:.2} m\n",
        r.scenario,
        r.vehicles,
        r.architecture,
        r.mode,
        f.sim_time_s,
        r.clock,
        f.collisions,
        f.min_separation_m,
        r.d_min_m,
        clearance,
        f.formation_error_rms_m,
        f.formation_error_max_m,
        f.formation_error_final_rms_m,
        f.tracking_error_rms_m,
    );
    if f.unobserved_s > 0.0 {
        out.push_str(&format!(
            "unobserved           {:.2} s: no state recorded while the sim was down (its restart \
             flew the aircraft on from their checkpoints); no figure covers it\n",
            f.unobserved_s
        ));
    }
    let m = &r.mpc;
    out.push_str(&format!(
        "MPC                  {} cycles, {} solves, {} failed, {} used slack (max {:.2} m); iterations p50 {} max {}\n\
         QP solve             p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms\n\
         MPC cycle            p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms of a {:.0} ms period (p99/period {:.3})\n\
         trajectory digest    {}\n",
        m.cycles,
        m.solves,
        m.failures,
        m.slack_used,
        m.slack_max_m,
        m.iterations_p50,
        m.iterations_max,
        m.solve_ms.p50,
        m.solve_ms.p99,
        m.solve_ms.max,
        m.cycle_ms.p50,
        m.cycle_ms.p99,
        m.cycle_ms.max,
        m.period_ms,
        m.realtime_ratio,
        r.trajectory_digest,
    ));
    if let Some(v) = r.vehicle_period_us {
        out.push_str(&format!(
            "aircraft period      p50 {:.1} us, p99 {:.1} us, max {:.1} us (autopilot + physics)\n",
            v.p50, v.p99, v.max
        ));
    }
    out
}
