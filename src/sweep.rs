//! The link sweep: one scenario flown decentralized in process over a grid of link models,
//! latency by loss, and for each point what the formation did (collisions, the smallest
//! separation, the formation error). `formation sweep` prints it as a table and draws it; the
//! tests hold every point to its bars.

use crate::formation_run::{self, RunError};
use crate::metrics::Metrics;
use links::{Burst, LinkError, LinkParams, LinkTable};
use serde::Serialize;
use shared::scenario::{MpcMode, Scenario};

/// A bad-state spell of the burst columns lasts this many plans on average (0.4 s at 10 Hz).
pub const BURST_MEAN_SPELL: f64 = 4.0;

/// How a link loses plans: independently, or in Gilbert-Elliott bursts with the same long-run
/// share (each bad spell [`BURST_MEAN_SPELL`] plans on average, every plan of it lost).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Loss {
    /// Each plan lost with this probability.
    Independent(f64),
    /// This long-run share lost, in bursts.
    Bursts(f64),
}

impl Loss {
    /// The share of plans lost in the long run.
    pub fn share(&self) -> f64 {
        match *self {
            Loss::Independent(p) | Loss::Bursts(p) => p,
        }
    }

    /// The column's heading: `10 %`, or `30 % bursts`.
    pub fn label(&self) -> String {
        match *self {
            Loss::Independent(p) => format!("{} %", p * 100.0),
            Loss::Bursts(p) => format!("{} % bursts", p * 100.0),
        }
    }

    /// A link of this loss at `latency_s` plus `jitter_s`.
    pub fn params(&self, latency_s: f64, jitter_s: f64) -> Result<LinkParams, LinkError> {
        match *self {
            Loss::Independent(p) => LinkParams::new(latency_s, jitter_s, p, None, None),
            Loss::Bursts(p) => {
                // The chain is bad a share p of the time, losing everything then: p_gb / (p_gb +
                // p_bg) = p with p_bg = 1 / spell.
                let p_bg = 1.0 / BURST_MEAN_SPELL;
                let p_gb = if p >= 1.0 { 1.0 } else { p * p_bg / (1.0 - p) };
                let burst = Burst::new(p_gb.min(1.0), p_bg, 0.0, 1.0)?;
                LinkParams::new(latency_s, jitter_s, 0.0, Some(burst), None)
            }
        }
    }
}

/// One point of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepPoint {
    /// The links' latency (s).
    pub latency_s: f64,
    /// Their loss.
    pub loss: Loss,
    /// Collisions (pairs closer than the collision distance, counted once per encounter).
    pub collisions: usize,
    /// The smallest distance between two aircraft (m).
    pub min_separation_m: f64,
    /// The formation error, rms over the wingmen and the run (m).
    pub formation_error_rms_m: f64,
    /// QP solves that failed.
    pub failed_solves: usize,
    /// The share of plans the model dropped, over every link.
    pub dropped_share: f64,
}

/// `base`, decentralized, over links of `latency_s` plus `jitter_s` and `loss`, seeded.
pub fn over_links(
    base: &Scenario,
    latency_s: f64,
    jitter_s: f64,
    loss: Loss,
    seed: u64,
) -> Result<Scenario, LinkError> {
    let mut s = base.clone();
    s.mpc.mode = MpcMode::Decentralized;
    s.links = Some(LinkTable {
        seed,
        default: loss.params(latency_s, jitter_s)?,
        overrides: Vec::new(),
    });
    Ok(s)
}

/// Flies one point: `base` over the links of `latency_s`, `jitter_s` and `loss`.
pub fn fly_point(
    base: &Scenario,
    latency_s: f64,
    jitter_s: f64,
    loss: Loss,
    seed: u64,
) -> Result<(SweepPoint, Metrics), SweepError> {
    let scenario = over_links(base, latency_s, jitter_s, loss, seed)?;
    let recording = formation_run::run(&scenario, scenario.duration_s)?;
    let m = recording.metrics();
    let (mut sent, mut dropped) = (0u64, 0u64);
    for l in recording.exchange.iter().flat_map(|x| &x.links) {
        sent += l.count.sent;
        dropped += l.count.dropped();
    }
    let failed_solves = recording.mpc.failures;
    Ok((
        SweepPoint {
            latency_s,
            loss,
            collisions: m.collisions,
            min_separation_m: m.min_separation_m,
            formation_error_rms_m: m.formation_error_rms_m,
            failed_solves,
            dropped_share: if sent == 0 {
                0.0
            } else {
                dropped as f64 / sent as f64
            },
        },
        m,
    ))
}

/// Why a sweep could not be flown.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A link of the grid is not a valid link.
    #[error("a link of the sweep: {0}")]
    Link(#[from] LinkError),
    /// A run failed.
    #[error("a run of the sweep: {0}")]
    Run(#[from] RunError),
}

/// Flies every point of `latencies_s` by `losses`, on up to `threads` threads, calling
/// `on_point` as each ends (in no fixed order); returns the points latency-major.
pub fn sweep(
    base: &Scenario,
    latencies_s: &[f64],
    losses: &[Loss],
    jitter_s: f64,
    seed: u64,
    threads: usize,
    on_point: impl Fn(&SweepPoint) + Sync,
) -> Result<Vec<SweepPoint>, SweepError> {
    let grid: Vec<(f64, Loss)> = latencies_s
        .iter()
        .flat_map(|&l| losses.iter().map(move |&p| (l, p)))
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<Result<SweepPoint, SweepError>>>> =
        grid.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, grid.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(latency_s, loss)) = grid.get(k) else {
                        break;
                    };
                    let r = fly_point(base, latency_s, jitter_s, loss, seed).map(|(p, _)| p);
                    if let Ok(p) = &r {
                        on_point(p);
                    }
                    if let Ok(mut slot) = results[k].lock() {
                        *slot = Some(r);
                    }
                }
            });
        }
    });
    results
        .into_iter()
        .map(|m| {
            m.into_inner()
                .ok()
                .flatten()
                .expect("every point of the grid was flown")
        })
        .collect()
}

/// The sweep as three markdown tables (collisions, smallest separation, formation rms), a row
/// per latency and a column per loss.
pub fn markdown(points: &[SweepPoint]) -> String {
    let mut latencies: Vec<f64> = Vec::new();
    let mut losses: Vec<Loss> = Vec::new();
    for p in points {
        if !latencies.contains(&p.latency_s) {
            latencies.push(p.latency_s);
        }
        if !losses.contains(&p.loss) {
            losses.push(p.loss);
        }
    }
    let cell = |l: f64, loss: Loss| points.iter().find(|p| p.latency_s == l && p.loss == loss);
    let mut out = String::new();
    let header: Vec<String> = losses.iter().map(Loss::label).collect();
    out.push_str(&format!(
        "| latency | {} |\n|---|{}\n",
        header.join(" | "),
        "---|".repeat(losses.len())
    ));
    for &l in &latencies {
        let cells: Vec<String> = losses
            .iter()
            .map(|&loss| {
                cell(l, loss).map_or("-".to_string(), |p| {
                    format!(
                        "{} / {:.1} m / {:.2} m",
                        p.collisions, p.min_separation_m, p.formation_error_rms_m
                    )
                })
            })
            .collect();
        out.push_str(&format!(
            "| {} ms | {} |\n",
            (l * 1e3).round(),
            cells.join(" | ")
        ));
    }
    out
}
