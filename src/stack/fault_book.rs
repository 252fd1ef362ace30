//! Supervision under a restart policy: injecting the planned faults (a process killed or hung,
//! or over hosts an aircraft host's link cut and brought back), taking a process whose
//! heartbeat stopped as hung, restarting the dead into the running flight, following each fault
//! to its recovery, and counting the samples lost inside and outside fault windows.

use super::StackError;
use super::procs::{Exited, Proc};
use crate::faults::{
    Detection, FAULTS_KEPT, FailSafeSpell, FaultKind, FaultLog, FaultPlanner, FaultRecord,
    FaultSpec, FaultTally, LINK_DOWN_S, PlannedFault, RECOVERY_LIMIT_S, REFORMED_ERROR_M,
    RestartDecision, RestartPolicy, Target,
};
use bridge::netns::{self, NetHost};
use nix::sys::signal::Signal;
use runtime::ipc::RunIpc;
use shared::samples::LoopKind;
use shared::scenario::Scenario;
use shared::{MonoTime, VehicleState};
use std::collections::VecDeque;

/// Seconds after a fault's recovery during which lost samples still count as the fault's
/// (a heartbeat carries its process's counts at most 0.1 s late).
const FAULT_WINDOW_TAIL_S: f64 = 1.0;

/// How recent the sim's heartbeat must be for its states to count as flowing (ns): three of
/// its heartbeat periods.
const SIM_FRESH_NS: u64 = (3.0 * runtime::process::HEARTBEAT_PERIOD_S * 1e9) as u64;

/// How long every process behind a cut link must have been silent for the cut to count as
/// detected (ns): two and a half of their heartbeat periods (0.1 s).
const LINK_SILENT_NS: u64 = 250_000_000;

/// The run's time line on CLOCK_MONOTONIC: its first release and its end.
#[derive(Debug, Clone, Copy)]
pub(super) struct RunClock {
    /// The first release.
    pub(super) t0: MonoTime,
    /// The end of the run.
    pub(super) end: MonoTime,
}

impl RunClock {
    /// Seconds of the run at `t`.
    pub(super) fn run_s(&self, t: MonoTime) -> f64 {
        t.secs_since(self.t0)
    }
}

/// Where the fault windows stand: samples lost inside one are the fault's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FaultWindow {
    /// No fault yet.
    NoneYet,
    /// A fault is in progress.
    Open,
    /// The last one closes (closed) at this time.
    ClosesAt(MonoTime),
}

impl FaultWindow {
    /// Whether `now` is inside a fault window.
    fn holds(self, now: MonoTime) -> bool {
        match self {
            Self::NoneYet => false,
            Self::Open => true,
            Self::ClosesAt(end) => now <= end,
        }
    }
}

/// What restarting a process takes: the policy, the run's IPC (to clean up after the dead),
/// the executable, and how long a silent heartbeat makes a process hung.
pub(super) struct Restarter<'a> {
    pub(super) policy: &'a RestartPolicy,
    pub(super) ipc: &'a RunIpc,
    pub(super) exe: &'a std::path::Path,
    pub(super) hang_ns: u64,
}

/// What a fault plan may hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Candidate {
    /// A process: its index in the run's processes.
    Process(usize),
    /// A link: its index in the book's links.
    Link(usize),
}

/// A link the book has taken down: when it is to come back, and when it did.
#[derive(Debug, Clone, Copy)]
struct Cut {
    link: usize,
    up_at: MonoTime,
    up: Option<MonoTime>,
}

/// The fault in progress: its record, what it hit, and when that was back.
#[derive(Debug, Clone, Copy)]
struct Active {
    record: usize,
    target: Candidate,
    /// When the process hit reported ready again, or every process behind the cut link was
    /// heard again after it came back.
    back_at: Option<MonoTime>,
    /// The incarnation an injected kill or hang hit (`None` for a death the launcher did not
    /// cause, and for a link cut): its death is the plan's, not a crash loop's.
    hit: Option<u32>,
}

/// The book's fault records: the newest [`FAULTS_KEPT`] with when each happened, older ones
/// tallied. A record is known by its number (the fault in progress keeps its own), and the
/// one in progress is never folded.
#[derive(Default)]
pub(super) struct Records {
    /// The number of the oldest record kept.
    base: usize,
    kept: VecDeque<(MonoTime, FaultRecord)>,
    /// The records folded so far.
    tallies: Vec<FaultTally>,
}

impl Records {
    /// Files `record` of a fault at `at`; its number.
    fn push(&mut self, at: MonoTime, record: FaultRecord) -> usize {
        self.kept.push_back((at, record));
        self.base + self.kept.len() - 1
    }

    /// When fault `n` happened.
    fn at(&self, n: usize) -> MonoTime {
        self.kept[n - self.base].0
    }

    /// Folds the oldest records beyond [`FAULTS_KEPT`] into the tallies, never `active`'s.
    fn fold(&mut self, active: Option<usize>) {
        while self.kept.len() > FAULTS_KEPT && active != Some(self.base) {
            if let Some((_, r)) = self.kept.pop_front() {
                crate::faults::tally(&mut self.tallies, &r);
            }
            self.base += 1;
        }
    }

    /// The newest kept record of process `name` not recovered yet.
    fn open_of(&self, name: &str) -> Option<usize> {
        self.kept
            .iter()
            .rposition(|(_, f)| f.process == name && f.recovered_after_s.is_none())
            .map(|i| self.base + i)
    }

    /// The run's fault log: the kept records, and every record tallied.
    pub(super) fn into_log(self) -> FaultLog {
        let mut tallies = self.tallies;
        let records: Vec<FaultRecord> = self.kept.into_iter().map(|(_, r)| r).collect();
        for r in &records {
            crate::faults::tally(&mut tallies, r);
        }
        FaultLog { records, tallies }
    }
}

impl std::ops::Index<usize> for Records {
    type Output = FaultRecord;
    fn index(&self, n: usize) -> &FaultRecord {
        &self.kept[n - self.base].1
    }
}

impl std::ops::IndexMut<usize> for Records {
    fn index_mut(&mut self, n: usize) -> &mut FaultRecord {
        &mut self.kept[n - self.base].1
    }
}

/// The launcher's running account of faults: the plan, the fault in progress, the records, and
/// the samples lost inside and outside fault windows.
pub(super) struct FaultBook {
    planner: Option<FaultPlanner>,
    next: Option<PlannedFault>,
    active: Option<Active>,
    pub(super) records: Records,
    /// The fault windows so far.
    window: FaultWindow,
    lost_seen: u64,
    pub(super) lost_inside: u64,
    pub(super) lost_outside: u64,
    pub(super) restarts: usize,
    /// What the plan may hit.
    candidates: Vec<Candidate>,
    /// The aircraft hosts whose links it may cut (their veths; the processes whose `remote`
    /// host one is go silent when it is cut).
    links: Vec<NetHost>,
    /// The link down now, if any.
    cut: Option<Cut>,
}

impl FaultBook {
    /// The book of a run whose faults (if any) follow `faults`, among `procs` (if the launcher
    /// can restart them: `restartable`) and `links`.
    pub(super) fn new(
        faults: Option<FaultSpec>,
        procs: &[Proc],
        restartable: bool,
        links: Vec<NetHost>,
    ) -> Self {
        let planner = faults.map(FaultPlanner::new);
        let mut candidates = Vec::new();
        if let Some(p) = &planner {
            let targets = &p.spec().targets;
            if restartable {
                candidates.extend(
                    (0..procs.len())
                        .filter(|&i| targets.iter().any(|t| t.kind() == Some(procs[i].kind)))
                        .map(Candidate::Process),
                );
            }
            if targets.contains(&Target::Link) {
                candidates.extend((0..links.len()).map(Candidate::Link));
            }
        }
        Self {
            planner,
            next: None,
            active: None,
            records: Records::default(),
            window: FaultWindow::NoneYet,
            lost_seen: 0,
            lost_inside: 0,
            lost_outside: 0,
            restarts: 0,
            candidates,
            links,
            cut: None,
        }
    }

    /// Whether the book follows faults: it has a plan with something to hit.
    pub(super) fn plans(&self) -> bool {
        self.planner.is_some() && !self.candidates.is_empty()
    }

    /// Plans the first fault, once the run has started.
    pub(super) fn start(&mut self) {
        if let Some(p) = self.planner.as_mut() {
            self.next = p.next(None, self.candidates.len());
        }
    }

    /// Whether `now` is outside every fault window (memory and descriptors are sampled only
    /// then: while a process is dead and coming back, its peers' connections to it close and
    /// reopen).
    pub(super) fn outside_windows(&self, now: MonoTime) -> bool {
        !self.window.holds(now)
    }

    /// Counts the samples lost since the last call (`lost` is the run's total so far) as inside
    /// or outside a fault window.
    pub(super) fn note_lost(&mut self, lost: u64, now: MonoTime) {
        let fresh = lost.saturating_sub(self.lost_seen);
        self.lost_seen = lost;
        if self.window.holds(now) {
            self.lost_inside += fresh;
        } else {
            self.lost_outside += fresh;
        }
    }

    /// One pass of supervision: injects the fault due, takes the hung for dead, schedules the
    /// restart of the dead (`died`, and the hung) and starts those due.
    pub(super) fn supervise(
        &mut self,
        procs: &mut [Proc],
        restarter: &Restarter<'_>,
        clock: RunClock,
        died: &[usize],
        (now, stopping): (MonoTime, bool),
        resume_point: impl Fn() -> Option<(u64, Vec<u8>)>,
    ) -> Result<(), StackError> {
        if stopping {
            return Ok(());
        }
        let mut died = died.to_vec();
        self.detect_hangs(procs, restarter.hang_ns, clock, now, &mut died);
        for &i in &died {
            self.handle_death(procs, i, restarter, clock, now)?;
        }
        // Restarts due: the process joins the run already flying; a sim with the newest
        // checkpoints of the aircraft it flew.
        for p in procs.iter_mut() {
            if p.restart_at.is_some_and(|t| now >= t) {
                p.restart_at = None;
                let mut extra = vec!["--join-at-ns".to_string(), clock.t0.nanos().to_string()];
                let resume = match p.kind {
                    LoopKind::Sim => {
                        let (_, bytes) = resume_point().ok_or_else(|| StackError::Process {
                            name: p.name.clone(),
                            detail: "died before its first checkpoint: nothing to resume the \
                                     aircraft from"
                                .into(),
                        })?;
                        extra.push("--resume".into());
                        Some(bytes)
                    }
                    _ => None,
                };
                p.spawn(restarter.exe, &extra, resume.as_deref())?;
                self.restarts += 1;
            }
        }
        Ok(())
    }

    /// Opens the record of a fault hitting `target` (named `name`) at `at`; it becomes the one
    /// in progress if none is.
    fn open(
        &mut self,
        what: String,
        (name, target): (String, Candidate),
        at: MonoTime,
        t0: MonoTime,
    ) -> usize {
        let record = self.records.push(
            at,
            FaultRecord {
                what,
                process: name,
                at_s: at.secs_since(t0),
                detection: None,
                detected_after_s: None,
                rejoined_after_s: None,
                failsafe: Vec::new(),
                recovered_after_s: None,
            },
        );
        if self.active.is_none() {
            self.active = Some(Active {
                record,
                target,
                back_at: None,
                hit: None,
            });
        }
        self.records.fold(self.active.map(|a| a.record));
        self.window = FaultWindow::Open;
        record
    }

    /// The record of the fault in progress on process `index`, opening one for a fault the
    /// launcher did not inject.
    fn record_of(
        &mut self,
        what: &str,
        proc: &Proc,
        index: usize,
        now: MonoTime,
        t0: MonoTime,
    ) -> usize {
        match self.active {
            Some(a) if a.target == Candidate::Process(index) => a.record,
            _ => {
                // Another fault in progress, or none: this one stands on its own.
                let name = proc.incarnation_name();
                self.records.open_of(&name).unwrap_or_else(|| {
                    let target = (name, Candidate::Process(index));
                    self.open(what.to_string(), target, now, t0)
                })
            }
        }
    }

    /// Notes how a fault was detected, unless it already was.
    fn detected(&mut self, record: usize, how: Detection, now: MonoTime) {
        if self.records[record].detection.is_none() {
            let at = self.records.at(record);
            self.records[record].detection = Some(how);
            self.records[record].detected_after_s = Some(now.secs_since(at));
        }
    }

    /// Injects the next planned fault when its time has come and no fault is in progress (a
    /// process killed or stopped, or a link taken down), and brings a cut link back when its
    /// time has come, stopping or not.
    pub(super) fn inject(
        &mut self,
        procs: &mut [Proc],
        clock: RunClock,
        (now, stopping): (MonoTime, bool),
    ) -> Result<(), StackError> {
        if let Some(cut) = self.cut.as_mut()
            && cut.up.is_none()
            && (now >= cut.up_at || stopping)
        {
            let link = &self.links[cut.link];
            netns::set_veth(&link.veth, true).map_err(|e| {
                StackError::Hosts(format!("bringing host {}'s link back: {e}", link.host))
            })?;
            cut.up = Some(now);
        }
        let Some(f) = self.next else {
            return Ok(());
        };
        if stopping
            || self.active.is_some()
            || clock.run_s(now) < f.at_s
            || now.plus(2_000_000_000) >= clock.end
        {
            return Ok(());
        }
        let target = self.candidates[f.candidate % self.candidates.len()];
        match target {
            Candidate::Process(i) => {
                if !procs[i].ready || procs[i].exit.is_some() {
                    return Ok(());
                }
                let (what, signal) = match f.kind {
                    FaultKind::Kill => ("injected kill (SIGKILL)", Signal::SIGKILL),
                    FaultKind::Hang => ("injected hang (SIGSTOP)", Signal::SIGSTOP),
                };
                let name = procs[i].incarnation_name();
                self.open(what.into(), (name, target), now, clock.t0);
                if let Some(a) = self.active.as_mut() {
                    a.hit = Some(procs[i].incarnation);
                }
                procs[i].signal(signal);
            }
            Candidate::Link(l) => {
                // Room for the longest cut, TCP's retransmission back-off and the re-forming.
                if now.plus(((LINK_DOWN_S.end + 5.0) * 1e9) as u64) >= clock.end {
                    return Ok(());
                }
                let behind = |p: &&Proc| on_host(p, &self.links[l].host);
                if procs
                    .iter()
                    .filter(behind)
                    .any(|p| !p.ready || p.exit.is_some())
                {
                    return Ok(());
                }
                // A link is cut whatever kind was drawn: down for a drawn time, then back.
                let down_s = match self.planner.as_mut() {
                    Some(p) => p.link_down_s(),
                    None => return Ok(()),
                };
                let link = &self.links[l];
                netns::set_veth(&link.veth, false).map_err(|e| {
                    StackError::Hosts(format!("cutting host {}'s link: {e}", link.host))
                })?;
                let what = format!("injected link cut ({down_s:.3} s down)");
                let name = format!("link {}", link.host);
                self.open(what, (name, target), now, clock.t0);
                self.cut = Some(Cut {
                    link: l,
                    up_at: now.plus((down_s * 1e9) as u64),
                    up: None,
                });
            }
        }
        self.next = None;
        Ok(())
    }

    /// A process whose heartbeat stopped is hung: it is killed and treated as dead.
    fn detect_hangs(
        &mut self,
        procs: &mut [Proc],
        hang_ns: u64,
        clock: RunClock,
        now: MonoTime,
        died: &mut Vec<usize>,
    ) {
        let sim = procs
            .iter()
            .find(|p| p.kind == LoopKind::Sim)
            .map(|s| sim_flying_since(s.exit.is_some(), s.ready_at, s.heartbeat_at, now));
        for (i, p) in procs.iter_mut().enumerate() {
            let Some(ready) = p.ready_at else { continue };
            let Some(last) = silent_since(p.kind, p.heartbeat_at.unwrap_or(ready).max(ready), sim)
            else {
                continue;
            };
            if p.exit.is_none() && !p.done && now.since(last) > hang_ns {
                let r = self.record_of("hung (heartbeat stopped)", p, i, now, clock.t0);
                let at = self.records.at(r);
                self.records[r].detection = Some(Detection::Heartbeat);
                self.records[r].detected_after_s = Some(now.secs_since(at));
                // A stopped process is killed as it is (SIGKILL needs no SIGCONT).
                p.kill();
                p.check_exit();
                died.push(i);
            }
        }
    }

    /// A dead process: notes the detection, cleans up its iceoryx2 resources and schedules its
    /// restart, or fails the run when the policy gives up on it.
    fn handle_death(
        &mut self,
        procs: &mut [Proc],
        i: usize,
        restarter: &Restarter<'_>,
        clock: RunClock,
        now: MonoTime,
    ) -> Result<(), StackError> {
        let p = &mut procs[i];
        if p.done {
            return Ok(());
        }
        let what = format!(
            "died ({})",
            p.exit.map_or_else(|| "gone".to_string(), |e| e.to_string())
        );
        let r = self.record_of(&what, p, i, now, clock.t0);
        self.detected(r, Detection::Exit, now);
        let _ = restarter.ipc.cleanup_dead_nodes();
        let lived_s = now.secs_since(p.started);
        let injected = self
            .active
            .is_some_and(|a| a.target == Candidate::Process(i) && a.hit == Some(p.incarnation));
        let decision = if injected {
            restarter.policy.on_injected_death()
        } else {
            restarter
                .policy
                .on_death(&mut p.history, clock.run_s(now), lived_s)
        };
        match decision {
            RestartDecision::After(backoff_s) => {
                let at = now.plus((backoff_s * 1e9) as u64);
                p.retire();
                if at.plus(1_000_000_000) < clock.end {
                    p.restart_at = Some(at);
                } else {
                    // Too close to the end to come back: the run ends without it.
                    p.done = true;
                    p.exit = Some(Exited::Gone);
                }
                Ok(())
            }
            RestartDecision::GiveUp { restarts } => Err(StackError::Process {
                name: p.name.clone(),
                detail: give_up_detail(
                    &self.records[r],
                    (restarts, restarter.policy.window_s),
                    restarter.hang_ns,
                    p.args.iter().any(|a| a == "--sched-idle"),
                ),
            }),
        }
    }

    /// Follows a cut of link `l` (record `r`): notes its detection once every process behind
    /// it has been silent for [`LINK_SILENT_NS`], and returns `now` (noting the rejoin) once
    /// each has been heard since the link came back.
    fn link_back(&mut self, procs: &[Proc], l: usize, r: usize, now: MonoTime) -> Option<MonoTime> {
        let at = self.records.at(r);
        let host = &self.links[l].host;
        let behind = || procs.iter().filter(|p| on_host(p, host));
        let heard = |p: &Proc| p.heartbeat_at.or(p.ready_at);
        if self.records[r].detection.is_none()
            && behind().all(|p| heard(p).is_none_or(|h| now.since(h.max(at)) > LINK_SILENT_NS))
        {
            self.records[r].detection = Some(Detection::Heartbeat);
            self.records[r].detected_after_s = Some(now.secs_since(at));
        }
        let up = self.cut.filter(|c| c.link == l).and_then(|c| c.up)?;
        if !behind().all(|p| heard(p).is_some_and(|h| h > up)) {
            return None;
        }
        self.records[r].rejoined_after_s = Some(now.secs_since(at));
        Some(now)
    }

    /// Follows the fault in progress: when its process is back, notes the rejoin; tracks every
    /// process's fail-safe; and closes the fault once the formation has re-formed (every
    /// wingman within [`REFORMED_ERROR_M`] of its slot, no process in its fail-safe by a
    /// heartbeat sent after the rejoin) or the recovery limit has passed.
    pub(super) fn note_recovery(
        &mut self,
        scenario: &Scenario,
        procs: &[Proc],
        last_row: Option<&[VehicleState]>,
        ticks: usize,
        clock: RunClock,
        now: MonoTime,
    ) {
        let Some(Active {
            record: r,
            target,
            back_at,
            ..
        }) = self.active
        else {
            return;
        };
        let at = self.records.at(r);
        let since = |t: MonoTime| t.secs_since(at);
        let back_at = match target {
            Candidate::Process(i) => {
                let p = &procs[i];
                if self.records[r].rejoined_after_s.is_none()
                    && p.ready
                    && p.exit.is_none()
                    && p.started > at
                {
                    self.records[r].rejoined_after_s = Some(since(p.ready_at.unwrap_or(now)));
                }
                // Its current incarnation's: one that died again is not back.
                p.ready_at
                    .filter(|_| self.records[r].rejoined_after_s.is_some())
            }
            Candidate::Link(l) => {
                let back = back_at.or_else(|| self.link_back(procs, l, r, now));
                if let Some(a) = self.active.as_mut() {
                    a.back_at = back;
                }
                back
            }
        };
        for q in procs {
            // A spell that began after the fault (or just before it: the same outage) is the
            // fault's.
            let Some(spell) = q.failsafe else { continue };
            if spell.entered.plus(50_000_000) < at {
                continue;
            }
            let name = q.incarnation_name();
            let entered_after_s = since(spell.entered.max(at));
            let duration_s = since(spell.left.unwrap_or(now)) - entered_after_s;
            let spells = &mut self.records[r].failsafe;
            match spells
                .iter_mut()
                .find(|s| s.process == name && (s.entered_after_s - entered_after_s).abs() < 1e-9)
            {
                Some(s) => s.duration_s = duration_s,
                None => spells.push(FailSafeSpell {
                    process: name,
                    entered_after_s,
                    duration_s,
                }),
            }
        }
        let back = back_at.is_some();
        // Calm only by statistics that every live process sent after the rejoin: a heartbeat
        // from before it may predate a fail-safe spell the fault caused (the sim's comes 20 ms
        // after an autopilot dies, its heartbeat every 100 ms).
        let rejoined_at = back_at;
        let heard_since = |q: &Proc| {
            q.exit.is_some() || rejoined_at.is_some_and(|t| q.heartbeat_at.is_some_and(|h| h > t))
        };
        let calm = procs
            .iter()
            .all(|q| heard_since(q) && q.failsafe.is_none_or(|s| s.left.is_some()));
        let reformed = last_row.is_some_and(|row| {
            let t = ticks.saturating_sub(1) as f64 * scenario.rates.autopilot_period_s;
            crate::metrics::formation_error_max_m(scenario, row, t) <= REFORMED_ERROR_M
        });
        if back && calm && reformed {
            self.records[r].recovered_after_s = Some(since(now));
        }
        // A link still down is not over, whatever the limit: the next fault waits for it.
        let link_down = self.cut.is_some_and(|c| c.up.is_none());
        if (back && calm && reformed || since(now) > RECOVERY_LIMIT_S) && !link_down {
            self.active = None;
            self.cut = None;
            self.window = FaultWindow::ClosesAt(now.plus((FAULT_WINDOW_TAIL_S * 1e9) as u64));
            let end_s = clock.run_s(now);
            if let Some(planner) = self.planner.as_mut() {
                self.next = planner.next(Some(end_s), self.candidates.len());
            }
        }
    }
}

/// The sim's latest start if it is flying now (alive, ready, its own heartbeat fresh), else
/// `None`. A sim that has just stopped is not yet hung by its heartbeat, but an autopilot
/// whose last heartbeat came before the sim's already looks silent: an hour's soak took 5
/// autopilots for hung after 2 of 11 sim hangs before the sim had to be fresh.
fn sim_flying_since(
    exited: bool,
    ready_at: Option<MonoTime>,
    heartbeat_at: Option<MonoTime>,
    now: MonoTime,
) -> Option<MonoTime> {
    let ready = ready_at.filter(|_| !exited)?;
    (now.since(heartbeat_at.unwrap_or(ready).max(ready)) <= SIM_FRESH_NS).then_some(ready)
}

/// Where a process's silence counts from, given its last sign of life `last` and the sim's
/// state (`None` without a sim; `Some(None)` while it is not flying): `None` if its silence
/// does not count now. An autopilot's loop runs on the sim's states: while the sim is silent
/// (hung, dead, restarting) so is every autopilot, and from the sim's return each has its own
/// heartbeat interval again. The silence is the sim's fault, not theirs.
fn silent_since(kind: LoopKind, last: MonoTime, sim: Option<Option<MonoTime>>) -> Option<MonoTime> {
    match (kind, sim) {
        (LoopKind::Autopilot, Some(Some(back))) => Some(last.max(back)),
        (LoopKind::Autopilot, Some(None)) => None,
        _ => Some(last),
    }
}

impl Drop for FaultBook {
    /// A run that ends, however, with a link down brings it back: its host must still be
    /// heard to say it has finished.
    fn drop(&mut self) {
        if let Some(cut) = self.cut.filter(|c| c.up.is_none()) {
            let link = &self.links[cut.link];
            if let Err(e) = netns::set_veth(&link.veth, true) {
                eprintln!("formation: bringing host {}'s link back: {e}", link.host);
            }
        }
    }
}

/// Whether `p` runs on the aircraft host `host` (behind its link).
fn on_host(p: &Proc, host: &str) -> bool {
    p.remote.as_ref().is_some_and(|(h, _)| h == host)
}

/// Why the launcher gives up on a process: how it ended this last time (`restarts` within
/// `window_s` before it), and for a process taken for hung, that a process starved of CPU stops
/// its heartbeat too: above all one in SCHED_IDLE (`idle`, the MPC without `--rt`), which any
/// other work on the machine starves altogether.
fn give_up_detail(
    last: &FaultRecord,
    (restarts, window_s): (usize, f64),
    hang_ns: u64,
    idle: bool,
) -> String {
    let starved = if idle {
        "it runs in SCHED_IDLE without --rt, so any other work on the machine takes all its \
         CPU: fly on an idle machine, or with --rt"
    } else {
        "a process starved of CPU by other work on the machine stops its heartbeat too"
    };
    let how = match last.detection {
        Some(Detection::Heartbeat) => format!(
            "{}: its heartbeat stopped for over {:.1} s and it was killed ({starved})",
            last.what,
            hang_ns as f64 * 1e-9
        ),
        _ => last.what.clone(),
    };
    format!(
        "after {restarts} restarts within {window_s} s, {how} at {:.1} s of the run; not \
         restarting",
        last.at_s
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_keep_the_newest_and_the_fault_in_progress_and_tally_every_one() {
        let record = |n: usize| FaultRecord {
            what: "injected kill (SIGKILL)".into(),
            process: format!("autopilot_proc {}", n % 3),
            at_s: n as f64,
            detection: Some(Detection::Exit),
            detected_after_s: Some(0.001),
            rejoined_after_s: Some(0.12),
            failsafe: Vec::new(),
            recovered_after_s: (n != 0).then_some(0.3),
        };
        let mut r = Records::default();
        // Fault 0 stays in progress for a while: it is never folded.
        let first = r.push(at(0.0), record(0));
        for n in 1..=FAULTS_KEPT + 10 {
            let k = r.push(at(n as f64), record(n));
            assert_eq!(k, n);
            r.fold(Some(first));
        }
        assert_eq!(r.kept.len(), FAULTS_KEPT + 11);
        assert_eq!((r[first].at_s, r.at(first)), (0.0, at(0.0)));
        // Once over, it folds with the rest, and the log holds the newest FAULTS_KEPT in
        // full and every fault tallied.
        r.fold(None);
        assert_eq!(r.kept.len(), FAULTS_KEPT);
        let newest = FAULTS_KEPT + 10;
        assert_eq!(r[newest].at_s, newest as f64);
        assert_eq!(r.open_of("autopilot_proc 0"), None);
        let log = r.into_log();
        assert_eq!(log.records.len(), FAULTS_KEPT);
        assert_eq!(log.records[0].at_s, 11.0);
        assert_eq!(log.faults(), newest as u64 + 1);
        assert_eq!(log.recovered(), newest as u64);
    }

    #[test]
    fn giving_up_on_a_hung_process_says_it_may_have_been_starved() {
        let record = |what: &str, detection| FaultRecord {
            what: what.into(),
            process: "mpc".into(),
            at_s: 71.96,
            detection: Some(detection),
            detected_after_s: Some(1.0),
            rejoined_after_s: None,
            failsafe: Vec::new(),
            recovered_after_s: None,
        };
        let detail =
            |what: &str, how| give_up_detail(&record(what, how), (5, 60.0), 1_000_000_000, false);
        assert_eq!(
            give_up_detail(
                &record("hung (heartbeat stopped)", Detection::Heartbeat),
                (5, 60.0),
                1_000_000_000,
                true
            ),
            "after 5 restarts within 60 s, hung (heartbeat stopped): its heartbeat stopped for \
             over 1.0 s and it was killed (it runs in SCHED_IDLE without --rt, so any other work \
             on the machine takes all its CPU: fly on an idle machine, or with --rt) at 72.0 s \
             of the run; not restarting"
        );
        assert_eq!(
            detail("hung (heartbeat stopped)", Detection::Heartbeat),
            "after 5 restarts within 60 s, hung (heartbeat stopped): its heartbeat stopped for \
             over 1.0 s and it was killed (a process starved of CPU by other work on the machine \
             stops its heartbeat too) at 72.0 s of the run; not restarting"
        );
        assert_eq!(
            detail("died (exited with signal: 11)", Detection::Exit),
            "after 5 restarts within 60 s, died (exited with signal: 11) at 72.0 s of the run; \
             not restarting"
        );
    }

    fn at(s: f64) -> MonoTime {
        MonoTime::from_nanos((s * 1e9) as u64)
    }

    #[test]
    fn an_autopilot_that_waits_on_a_stopped_sim_is_not_hung() {
        let hang_ns = (runtime::process::HANG_AFTER_S * 1e9) as u64;
        // The sim ready at 1 s, its last heartbeat at 100.0 s, then stopped; the autopilot's
        // last heartbeat came at 99.95 s, before the sim's.
        let sim = |now: f64| {
            Some(sim_flying_since(
                false,
                Some(at(1.0)),
                Some(at(100.0)),
                at(now),
            ))
        };
        let hung = |now: f64| {
            silent_since(LoopKind::Autopilot, at(99.95), sim(now))
                .is_some_and(|from| at(now).since(from) > hang_ns)
        };
        // At 100.96 s the autopilot has been silent 1.01 s, the sim only 0.96 s: the sim's
        // fault, not the autopilot's.
        assert!(!hung(100.96));
        assert_eq!(sim(100.96), Some(None));
        // While the sim's heartbeat is fresh its states flow, and the autopilot's silence
        // counts from its own last heartbeat (or the sim's return, if later).
        assert_eq!(sim(100.2), Some(Some(at(1.0))));
        assert_eq!(
            silent_since(LoopKind::Autopilot, at(0.5), sim(100.2)),
            Some(at(1.0))
        );
        // A dead or restarting sim: no autopilot's silence counts.
        assert_eq!(
            sim_flying_since(true, Some(at(1.0)), Some(at(100.0)), at(100.05)),
            None
        );
        assert_eq!(sim_flying_since(false, None, None, at(100.05)), None);
        // A sim back at 102 s, not heard yet: flying from its return, for a while.
        assert_eq!(
            sim_flying_since(false, Some(at(102.0)), None, at(102.1)),
            Some(at(102.0))
        );
        // Other processes' silence always counts, from their own last heartbeat.
        assert_eq!(
            silent_since(LoopKind::Mpc, at(99.95), sim(100.96)),
            Some(at(99.95))
        );
        assert_eq!(
            silent_since(LoopKind::Sim, at(99.95), None),
            Some(at(99.95))
        );
    }
}
