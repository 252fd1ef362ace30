//! Faults of a process-stack run, as pure logic on times the launcher measures: the restart
//! policy (how soon a dead process comes back, and when the launcher gives up on it), the seeded
//! fault plan of `formation soak --faults` (which process to kill or hang, and when), and the
//! record of each fault that goes into the report's `faults` section. This module never reads a
//! clock or sends a signal; `stack.rs` does.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use shared::samples::LoopKind;

/// How the launcher restarts a process that died (`docs/ARCHITECTURE.md`, "Fail-safes"): after a
/// back-off that doubles while the process keeps dying young, and never more than `max_restarts`
/// times within `window_s`, after which the run fails (a crash loop is not flying).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartPolicy {
    /// The first back-off (s).
    pub backoff_initial_s: f64,
    /// The longest back-off (s).
    pub backoff_max_s: f64,
    /// A process that ran at least this long (s) before dying starts again from the first back-off.
    pub healthy_after_s: f64,
    /// Restarts allowed within `window_s`.
    pub max_restarts: usize,
    /// The window (s).
    pub window_s: f64,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self {
            backoff_initial_s: 0.1,
            backoff_max_s: 5.0,
            healthy_after_s: 10.0,
            max_restarts: 5,
            window_s: 60.0,
        }
    }
}

/// One process's restart history.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RestartHistory {
    /// When each restart happened (s of run time).
    restarts_s: Vec<f64>,
    /// The back-off of the next restart (s); 0 before the first death.
    backoff_s: f64,
}

/// What the launcher does with a process that died.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RestartDecision {
    /// Start it again this many seconds from now.
    After(f64),
    /// Too many restarts within the window: give up.
    GiveUp {
        /// Restarts within the window.
        restarts: usize,
    },
}

impl RestartPolicy {
    /// The decision for a process that died at `now_s` after living `lived_s`, and the history
    /// updated with the restart it schedules.
    pub fn on_death(
        &self,
        history: &mut RestartHistory,
        now_s: f64,
        lived_s: f64,
    ) -> RestartDecision {
        let recent = history
            .restarts_s
            .iter()
            .filter(|&&t| now_s - t < self.window_s)
            .count();
        if recent >= self.max_restarts {
            return RestartDecision::GiveUp { restarts: recent };
        }
        history.backoff_s = if lived_s >= self.healthy_after_s || history.backoff_s == 0.0 {
            self.backoff_initial_s
        } else {
            (history.backoff_s * 2.0).min(self.backoff_max_s)
        };
        history.restarts_s.push(now_s + history.backoff_s);
        RestartDecision::After(history.backoff_s)
    }
}

/// What a fault does to its process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// SIGKILL: the process dies at once.
    Kill,
    /// SIGSTOP: the process stops cycling without dying, until its heartbeat is missed.
    Hang,
}

/// The processes `--faults` may hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Target {
    /// Any autopilot_proc.
    Autopilot,
    /// Any mpc_proc.
    Mpc,
}

impl Target {
    /// The loop kind it names.
    pub fn kind(self) -> LoopKind {
        match self {
            Self::Autopilot => LoopKind::Autopilot,
            Self::Mpc => LoopKind::Mpc,
        }
    }
}

/// `--faults`: what to inject, how often, from which seed.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    /// Seed of the plan: the same seed picks the same processes, kinds and gaps.
    pub seed: u64,
    /// The kinds of process that may be hit.
    pub targets: Vec<Target>,
    /// The faults that may be injected.
    pub kinds: Vec<FaultKind>,
    /// No fault before this run time (s): the formation has formed.
    pub first_after_s: f64,
    /// Mean gap between the end of one fault (recovered, or given up on) and the next (s); each
    /// gap is drawn uniformly from half to one and a half times it.
    pub mean_gap_s: f64,
}

/// The next fault of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedFault {
    /// When (s of run time).
    pub at_s: f64,
    /// Index into the candidates it was drawn from.
    pub candidate: usize,
    /// What.
    pub kind: FaultKind,
}

/// The seeded source of faults.
#[derive(Debug, Clone)]
pub struct FaultPlanner {
    spec: FaultSpec,
    rng: Pcg64,
}

impl FaultPlanner {
    /// A planner for `spec`.
    pub fn new(spec: FaultSpec) -> Self {
        let rng = Pcg64::seed_from_u64(spec.seed);
        Self { spec, rng }
    }

    /// The spec.
    pub fn spec(&self) -> &FaultSpec {
        &self.spec
    }

    /// The fault after the one that ended at `after_s` (or the first, with `None`), hitting one
    /// of `candidates` processes; `None` without candidates or kinds.
    pub fn next(&mut self, after_s: Option<f64>, candidates: usize) -> Option<PlannedFault> {
        if candidates == 0 || self.spec.kinds.is_empty() {
            return None;
        }
        let gap = self.spec.mean_gap_s * self.rng.random_range(0.5..1.5);
        let at_s = match after_s {
            None => self.spec.first_after_s + gap * 0.5,
            Some(t) => (t + gap).max(self.spec.first_after_s),
        };
        let candidate = self.rng.random_range(0..candidates);
        let kind = self.spec.kinds[self.rng.random_range(0..self.spec.kinds.len())];
        Some(PlannedFault {
            at_s,
            candidate,
            kind,
        })
    }
}

/// A process's time in its fail-safe during one fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailSafeSpell {
    /// The process (its name in the deadline table).
    pub process: String,
    /// From the fault to the fail-safe (s).
    pub entered_after_s: f64,
    /// How long it stayed in it (s).
    pub duration_s: f64,
}

/// How a dead or hung process was noticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Detection {
    /// Its exit (the launcher reaps its children).
    Exit,
    /// Its LoopStats heartbeat stopped.
    Heartbeat,
}

/// One fault of a run, injected or not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    /// What happened: an injected kill or hang, or a death the launcher did not cause.
    pub what: String,
    /// The process hit.
    pub process: String,
    /// When (s of run time).
    pub at_s: f64,
    /// How it was noticed.
    pub detection: Option<Detection>,
    /// From the fault to its detection (s).
    pub detected_after_s: Option<f64>,
    /// From the fault to the restarted process reporting ready (s).
    pub rejoined_after_s: Option<f64>,
    /// Every process that entered its fail-safe because of it.
    pub failsafe: Vec<FailSafeSpell>,
    /// From the fault to the formation re-formed with the process back (s).
    pub recovered_after_s: Option<f64>,
}

/// Formation error under which every wingman must be again for the formation to count as
/// re-formed (m): the scenario bars' bound on the largest formation error (tests/scenario_bars.rs).
pub const REFORMED_ERROR_M: f64 = 10.0;

/// Seconds within which a formation must re-form after a fault.
pub const RECOVERY_LIMIT_S: f64 = 15.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_back_off_doubles_while_a_process_dies_young_and_the_launcher_gives_up_on_a_crash_loop() {
        let p = RestartPolicy::default();
        let mut h = RestartHistory::default();
        assert_eq!(p.on_death(&mut h, 100.0, 50.0), RestartDecision::After(0.1));
        assert_eq!(p.on_death(&mut h, 101.0, 0.9), RestartDecision::After(0.2));
        assert_eq!(p.on_death(&mut h, 102.0, 0.8), RestartDecision::After(0.4));
        // Healthy for a while: back to the first back-off.
        assert_eq!(p.on_death(&mut h, 130.0, 20.0), RestartDecision::After(0.1));
        assert_eq!(p.on_death(&mut h, 131.0, 1.0), RestartDecision::After(0.2));
        // Five restarts within 60 s: the sixth death is a crash loop.
        assert_eq!(
            p.on_death(&mut h, 132.0, 1.0),
            RestartDecision::GiveUp { restarts: 5 }
        );
        // Once the old restarts fall out of the window, restarts are allowed again.
        assert!(matches!(
            p.on_death(&mut h, 200.0, 1.0),
            RestartDecision::After(_)
        ));
    }

    #[test]
    fn a_seed_gives_the_same_plan_and_every_draw_is_in_range() {
        let spec = FaultSpec {
            seed: 7,
            targets: vec![Target::Autopilot, Target::Mpc],
            kinds: vec![FaultKind::Kill, FaultKind::Hang],
            first_after_s: 20.0,
            mean_gap_s: 10.0,
        };
        let plan = |spec: &FaultSpec| {
            let mut p = FaultPlanner::new(spec.clone());
            let mut out = Vec::new();
            let mut after = None;
            for _ in 0..50 {
                let f = p.next(after, 4).unwrap();
                after = Some(f.at_s + 3.0);
                out.push(f);
            }
            out
        };
        let a = plan(&spec);
        assert_eq!(a, plan(&spec));
        assert!(a[0].at_s >= 22.5 && a[0].at_s <= 27.5, "{}", a[0].at_s);
        for w in a.windows(2) {
            let gap = w[1].at_s - (w[0].at_s + 3.0);
            assert!((5.0..=15.0).contains(&gap), "{gap}");
        }
        assert!(a.iter().all(|f| f.candidate < 4));
        // Both kinds and every candidate come up in 50 draws.
        assert!(a.iter().any(|f| f.kind == FaultKind::Kill));
        assert!(a.iter().any(|f| f.kind == FaultKind::Hang));
        assert!((0..4).all(|c| a.iter().any(|f| f.candidate == c)));
        let other = plan(&FaultSpec { seed: 8, ..spec });
        assert_ne!(a, other);
        assert_eq!(
            FaultPlanner::new(FaultSpec {
                kinds: vec![],
                ..other_spec()
            })
            .next(None, 3),
            None
        );
    }

    fn other_spec() -> FaultSpec {
        FaultSpec {
            seed: 1,
            targets: vec![Target::Mpc],
            kinds: vec![FaultKind::Kill],
            first_after_s: 0.0,
            mean_gap_s: 1.0,
        }
    }
}
