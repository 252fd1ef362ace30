//! Faults of a process-stack run, as pure logic on times the launcher measures: the restart
//! policy (how soon a dead process comes back, and when the launcher gives up on it), the seeded
//! fault plan of `formation soak --faults` (which process to kill or hang, or over hosts which
//! aircraft host's link to cut and for how long, and when), and the record of each fault that
//! goes into the report's `faults` section. This module never reads a clock, sends a signal or
//! touches a link; `src/stack/fault_book.rs` does.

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
        // Only the window's restarts count, and only they are kept: the history of a process
        // restarted for days stays a few entries long.
        history.restarts_s.retain(|&t| now_s - t < self.window_s);
        let recent = history.restarts_s.len();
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

    /// The decision for a process that a fault plan killed or stopped (`formation soak
    /// --faults`): back after the first back-off, and neither counted towards a crash loop nor
    /// doubling the back-off. A plan that hits one process often is the test's doing, not the
    /// process's; a death of its own after the restart is counted as always.
    pub fn on_injected_death(&self) -> RestartDecision {
        RestartDecision::After(self.backoff_initial_s)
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

/// What `--faults` may hit: a kind of process, or over hosts an aircraft host's link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Target {
    /// The sim_proc: its restart resumes every aircraft from its last checkpoint.
    Sim,
    /// Any autopilot_proc.
    Autopilot,
    /// Any mpc_proc.
    Mpc,
    /// Over `--hosts per-aircraft`: an aircraft host's link, taken down for a drawn
    /// [`LINK_DOWN_S`] and brought back (the processes behind it keep running).
    Link,
}

impl Target {
    /// The loop kind of the processes it names (`None` for a link).
    pub fn kind(self) -> Option<LoopKind> {
        match self {
            Self::Sim => Some(LoopKind::Sim),
            Self::Autopilot => Some(LoopKind::Autopilot),
            Self::Mpc => Some(LoopKind::Mpc),
            Self::Link => None,
        }
    }
}

/// How long a link fault keeps a host's link down (s): drawn uniformly from this range, long
/// enough for every process behind it to enter its fail-safe (two MPC periods, 0.2 s), short
/// enough for the formation to re-form within [`RECOVERY_LIMIT_S`] of the fault.
pub const LINK_DOWN_S: std::ops::Range<f64> = 0.5..3.0;

/// `--faults`: what to inject, how often, from which seed.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    /// Seed of the plan: the same seed picks the same processes, kinds and gaps.
    pub seed: u64,
    /// What may be hit: kinds of process, or over hosts links.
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
    /// The link faults' down times, a stream of their own: a plan of process faults is the
    /// same with or without it.
    link_rng: Pcg64,
}

impl FaultPlanner {
    /// A planner for `spec`.
    pub fn new(spec: FaultSpec) -> Self {
        let rng = Pcg64::seed_from_u64(spec.seed);
        let link_rng = Pcg64::seed_from_u64(spec.seed ^ 0x6c69_6e6b_646f_776e);
        Self {
            spec,
            rng,
            link_rng,
        }
    }

    /// How long the next link fault keeps its link down (s), in [`LINK_DOWN_S`].
    pub fn link_down_s(&mut self) -> f64 {
        self.link_rng.random_range(LINK_DOWN_S)
    }

    /// The spec.
    pub fn spec(&self) -> &FaultSpec {
        &self.spec
    }

    /// The fault after the one that ended at `after_s` (or the first, with `None`), hitting one
    /// of `candidates` targets; `None` without candidates or kinds.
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
    /// The process hit, or for a link cut `link <host>`.
    pub process: String,
    /// When (s of run time).
    pub at_s: f64,
    /// How it was noticed.
    pub detection: Option<Detection>,
    /// From the fault to its detection (s).
    pub detected_after_s: Option<f64>,
    /// From the fault to the restarted process reporting ready, or for a link cut to every
    /// process behind the link heard again after it came back (s).
    pub rejoined_after_s: Option<f64>,
    /// Every process that entered its fail-safe because of it.
    pub failsafe: Vec<FailSafeSpell>,
    /// From the fault to the formation re-formed with the process back (s).
    pub recovered_after_s: Option<f64>,
}

/// Fault records a run keeps in full: the newest this many. Older ones live on in the run's
/// [`FaultTally`]s (and in its log, if it has one), so a soak of days holds the same memory as
/// one of minutes.
pub const FAULTS_KEPT: usize = 100;

/// The smallest and the largest of a measured time (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Span {
    /// Smallest (s).
    pub min: f64,
    /// Largest (s).
    pub max: f64,
}

impl Span {
    /// The span with `v` in it too.
    fn with(span: Option<Span>, v: Option<f64>) -> Option<Span> {
        match (span, v) {
            (Some(s), Some(v)) => Some(Span {
                min: s.min.min(v),
                max: s.max.max(v),
            }),
            (None, Some(v)) => Some(Span { min: v, max: v }),
            (s, None) => s,
        }
    }
}

/// The fail-safe spells of one kind of process after faults of one tally.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailSafeTally {
    /// The kind of process (`autopilot_proc`, `sim_proc`, `mpc_proc`).
    pub process: String,
    /// Spells.
    pub spells: u64,
    /// The latest entry, from its fault (s).
    pub entered_max_s: f64,
    /// The longest spell (s).
    pub duration_max_s: f64,
}

/// Every fault of one kind on one kind of target, folded: how many, how many recovered, and
/// the span of each measured time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultTally {
    /// The kind of target: `sim_proc`, `autopilot_proc`, `mpc_proc` or `link`.
    pub target: String,
    /// What happened, without its particulars: `injected kill`, `injected hang`, `injected link
    /// cut`, `died`, `hung`.
    pub what: String,
    /// Faults.
    pub faults: u64,
    /// Those recovered within [`RECOVERY_LIMIT_S`].
    pub recovered: u64,
    /// From the fault to its detection (s).
    pub detected_s: Option<Span>,
    /// From the fault to the target back (s).
    pub rejoined_s: Option<Span>,
    /// From the fault to the formation re-formed (s).
    pub recovered_s: Option<Span>,
    /// The fail-safe spells they caused, by kind of process.
    pub failsafe: Vec<FailSafeTally>,
}

impl FaultRecord {
    /// The kind of target it hit: the first word of its process (`autopilot_proc 1 #3` is an
    /// `autopilot_proc`).
    pub fn target_kind(&self) -> &str {
        self.process.split_whitespace().next().unwrap_or("")
    }

    /// What happened, without its particulars (`injected link cut (1.250 s down)` is an
    /// `injected link cut`).
    pub fn what_kind(&self) -> &str {
        self.what.split(" (").next().unwrap_or("")
    }

    /// Recovered within [`RECOVERY_LIMIT_S`].
    pub fn recovered(&self) -> bool {
        self.recovered_after_s
            .is_some_and(|t| t <= RECOVERY_LIMIT_S)
    }
}

/// Every fault of a run, in memory that does not grow with its length: the newest
/// [`FAULTS_KEPT`] records in full, and a tally of all of them by target and kind.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FaultLog {
    /// The newest records, oldest first (every one of a run with at most [`FAULTS_KEPT`]).
    pub records: Vec<FaultRecord>,
    /// Every fault, the kept ones included, by kind of target and what happened.
    pub tallies: Vec<FaultTally>,
}

impl FaultLog {
    /// The log of a run that kept every record (`records` tallied).
    pub fn from_records(records: Vec<FaultRecord>) -> Self {
        let mut tallies = Vec::new();
        for r in &records {
            tally(&mut tallies, r);
        }
        Self { records, tallies }
    }

    /// Faults in all.
    pub fn faults(&self) -> u64 {
        self.tallies.iter().map(|t| t.faults).sum()
    }

    /// Faults recovered within [`RECOVERY_LIMIT_S`].
    pub fn recovered(&self) -> u64 {
        self.tallies.iter().map(|t| t.recovered).sum()
    }

    /// Faults the plan injected.
    pub fn injected(&self) -> u64 {
        self.tallies
            .iter()
            .filter(|t| t.what.starts_with("injected"))
            .map(|t| t.faults)
            .sum()
    }
}

/// Adds record `r` to the tallies (a new tally for a new kind of target or of fault).
pub fn tally(tallies: &mut Vec<FaultTally>, r: &FaultRecord) {
    let (target, what) = (r.target_kind(), r.what_kind());
    let i = match tallies
        .iter()
        .position(|t| t.target == target && t.what == what)
    {
        Some(i) => i,
        None => {
            tallies.push(FaultTally {
                target: target.to_string(),
                what: what.to_string(),
                faults: 0,
                recovered: 0,
                detected_s: None,
                rejoined_s: None,
                recovered_s: None,
                failsafe: Vec::new(),
            });
            tallies.len() - 1
        }
    };
    let t = &mut tallies[i];
    t.faults += 1;
    t.recovered += u64::from(r.recovered());
    t.detected_s = Span::with(t.detected_s, r.detected_after_s);
    t.rejoined_s = Span::with(t.rejoined_s, r.rejoined_after_s);
    t.recovered_s = Span::with(t.recovered_s, r.recovered_after_s);
    for spell in &r.failsafe {
        let kind = spell.process.split_whitespace().next().unwrap_or("");
        match t.failsafe.iter_mut().find(|f| f.process == kind) {
            Some(f) => {
                f.spells += 1;
                f.entered_max_s = f.entered_max_s.max(spell.entered_after_s);
                f.duration_max_s = f.duration_max_s.max(spell.duration_s);
            }
            None => t.failsafe.push(FailSafeTally {
                process: kind.to_string(),
                spells: 1,
                entered_max_s: spell.entered_after_s,
                duration_max_s: spell.duration_s,
            }),
        }
    }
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
    fn injected_deaths_are_no_crash_loop_and_a_long_history_stays_short() {
        let p = RestartPolicy::default();
        let mut h = RestartHistory::default();
        // A plan that kills one process every 2 s: always the first back-off, never a give-up.
        for _ in 0..100 {
            assert_eq!(p.on_injected_death(), RestartDecision::After(0.1));
        }
        // Its own deaths still count as before, the injected ones in between not at all.
        for k in 0..5 {
            assert!(matches!(
                p.on_death(&mut h, 100.0 + k as f64, 1.0),
                RestartDecision::After(_)
            ));
        }
        assert_eq!(
            p.on_death(&mut h, 106.0, 1.0),
            RestartDecision::GiveUp { restarts: 5 }
        );
        // A day of deaths one a minute apart keeps only the window's restarts.
        let mut day = RestartHistory::default();
        for k in 0..1440 {
            p.on_death(&mut day, 61.0 * k as f64, 61.0);
        }
        assert_eq!(day.restarts_s.len(), 1);
    }

    #[test]
    fn tallies_fold_every_fault_by_target_and_kind_with_the_span_of_each_time() {
        let record =
            |what: &str, process: &str, detected: f64, recovered: Option<f64>| FaultRecord {
                what: what.into(),
                process: process.into(),
                at_s: 30.0,
                detection: Some(Detection::Exit),
                detected_after_s: Some(detected),
                rejoined_after_s: Some(detected + 0.1),
                failsafe: vec![FailSafeSpell {
                    process: "autopilot_proc 2 #4".into(),
                    entered_after_s: detected + 0.05,
                    duration_s: 0.2,
                }],
                recovered_after_s: recovered,
            };
        let log = FaultLog::from_records(vec![
            record("injected kill (SIGKILL)", "mpc_proc", 0.002, Some(0.3)),
            record("injected kill (SIGKILL)", "mpc_proc #2", 0.006, Some(0.2)),
            record("injected hang (SIGSTOP)", "autopilot_proc 1 #7", 1.0, None),
            record(
                "injected link cut (1.250 s down)",
                "link h2",
                0.25,
                Some(16.0),
            ),
        ]);
        assert_eq!((log.faults(), log.injected(), log.recovered()), (4, 4, 2));
        let kinds: Vec<(&str, &str, u64)> = log
            .tallies
            .iter()
            .map(|t| (t.target.as_str(), t.what.as_str(), t.faults))
            .collect();
        assert_eq!(
            kinds,
            [
                ("mpc_proc", "injected kill", 2),
                ("autopilot_proc", "injected hang", 1),
                ("link", "injected link cut", 1)
            ]
        );
        let kill = &log.tallies[0];
        assert_eq!(
            kill.detected_s,
            Some(Span {
                min: 0.002,
                max: 0.006
            })
        );
        assert_eq!(kill.recovered_s, Some(Span { min: 0.2, max: 0.3 }));
        assert_eq!(kill.failsafe.len(), 1);
        assert_eq!(kill.failsafe[0].process, "autopilot_proc");
        assert_eq!(kill.failsafe[0].spells, 2);
        assert!((kill.failsafe[0].entered_max_s - 0.056).abs() < 1e-12);
        // 16 s is past the recovery limit: not recovered.
        assert_eq!(log.tallies[2].recovered, 0);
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

    #[test]
    fn link_down_times_are_in_range_and_leave_the_process_plan_as_it_was() {
        let spec = FaultSpec {
            targets: vec![Target::Link],
            ..other_spec()
        };
        let (mut a, mut b) = (FaultPlanner::new(spec.clone()), FaultPlanner::new(spec));
        let mut downs = Vec::new();
        for k in 0..40 {
            // `a` draws a down time before each fault, `b` never: the same plan.
            downs.push(a.link_down_s());
            assert_eq!(a.next(Some(k as f64), 3), b.next(Some(k as f64), 3));
        }
        assert!(downs.iter().all(|d| LINK_DOWN_S.contains(d)), "{downs:?}");
        let spread = downs.iter().cloned().fold(f64::INFINITY, f64::min)
            ..downs.iter().cloned().fold(0.0, f64::max);
        assert!(spread.start < 1.0 && spread.end > 2.5, "{spread:?}");
        assert_eq!(Target::Link.kind(), None);
        assert_eq!(Target::Sim.kind(), Some(LoopKind::Sim));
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
