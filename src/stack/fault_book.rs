//! Supervision under a restart policy: injecting the planned faults, taking a process whose
//! heartbeat stopped as hung, restarting the dead into the running flight, following each fault
//! to its recovery, and counting the samples lost inside and outside fault windows.

use super::StackError;
use super::procs::{Exited, Proc};
use crate::faults::{
    Detection, FailSafeSpell, FaultKind, FaultPlanner, FaultRecord, FaultSpec, PlannedFault,
    RECOVERY_LIMIT_S, REFORMED_ERROR_M, RestartDecision, RestartPolicy,
};
use nix::sys::signal::Signal;
use runtime::ipc::RunIpc;
use shared::scenario::Scenario;
use shared::{MonoTime, VehicleState};

/// Seconds after a fault's recovery during which lost samples still count as the fault's
/// (a heartbeat carries its process's counts at most 0.1 s late).
const FAULT_WINDOW_TAIL_S: f64 = 1.0;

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

/// The fault in progress: its record and the process it hit.
#[derive(Debug, Clone, Copy)]
struct Active {
    record: usize,
    process: usize,
}

/// The launcher's running account of faults: the plan, the fault in progress, the records, and
/// the samples lost inside and outside fault windows.
pub(super) struct FaultBook {
    planner: Option<FaultPlanner>,
    next: Option<PlannedFault>,
    active: Option<Active>,
    pub(super) records: Vec<FaultRecord>,
    /// The fault windows so far.
    window: FaultWindow,
    lost_seen: u64,
    pub(super) lost_inside: u64,
    pub(super) lost_outside: u64,
    pub(super) restarts: usize,
    /// The processes the plan may hit (indices into the run's processes).
    candidates: Vec<usize>,
    /// When each record's fault happened, beside `records` (which carry it in seconds).
    at: Vec<MonoTime>,
}

impl FaultBook {
    /// The book of a run whose faults (if any) follow `faults`, among `procs`.
    pub(super) fn new(faults: Option<FaultSpec>, procs: &[Proc]) -> Self {
        let planner = faults.map(FaultPlanner::new);
        let candidates = match &planner {
            Some(p) => (0..procs.len())
                .filter(|&i| p.spec().targets.iter().any(|t| t.kind() == procs[i].kind))
                .collect(),
            None => Vec::new(),
        };
        Self {
            planner,
            next: None,
            active: None,
            records: Vec::new(),
            window: FaultWindow::NoneYet,
            lost_seen: 0,
            lost_inside: 0,
            lost_outside: 0,
            restarts: 0,
            candidates,
            at: Vec::new(),
        }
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
    ) -> Result<(), StackError> {
        if stopping {
            return Ok(());
        }
        self.inject_due(procs, clock, now);
        let mut died = died.to_vec();
        self.detect_hangs(procs, restarter.hang_ns, clock, now, &mut died);
        for &i in &died {
            self.handle_death(procs, i, restarter, clock, now)?;
        }
        // Restarts due: the process joins the run already flying.
        for p in procs.iter_mut() {
            if p.restart_at.is_some_and(|t| now >= t) {
                p.restart_at = None;
                p.spawn(
                    restarter.exe,
                    &["--join-at-ns".to_string(), clock.t0.nanos().to_string()],
                )?;
                self.restarts += 1;
            }
        }
        Ok(())
    }

    /// Opens the record of a fault hitting process `index` at `at`; it becomes the one in
    /// progress if none is.
    fn open(
        &mut self,
        what: String,
        proc: &Proc,
        index: usize,
        at: MonoTime,
        t0: MonoTime,
    ) -> usize {
        self.records.push(FaultRecord {
            what,
            process: proc.incarnation_name(),
            at_s: at.secs_since(t0),
            detection: None,
            detected_after_s: None,
            rejoined_after_s: None,
            failsafe: Vec::new(),
            recovered_after_s: None,
        });
        let record = self.records.len() - 1;
        if self.active.is_none() {
            self.active = Some(Active {
                record,
                process: index,
            });
        }
        self.at.push(at);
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
            Some(a) if a.process == index => a.record,
            _ => {
                // Another fault in progress, or none: this one stands on its own.
                let open = self.records.iter().rposition(|f| {
                    f.process == proc.incarnation_name() && f.recovered_after_s.is_none()
                });
                open.unwrap_or_else(|| self.open(what.to_string(), proc, index, now, t0))
            }
        }
    }

    /// Notes how a fault was detected, unless it already was.
    fn detected(&mut self, record: usize, how: Detection, now: MonoTime) {
        if self.records[record].detection.is_none() {
            let at = self.at[record];
            self.records[record].detection = Some(how);
            self.records[record].detected_after_s = Some(now.secs_since(at));
        }
    }

    /// Injects the next planned fault when its time has come and no fault is in progress.
    fn inject_due(&mut self, procs: &mut [Proc], clock: RunClock, now: MonoTime) {
        let Some(f) = self.next else { return };
        if self.active.is_some()
            || clock.run_s(now) < f.at_s
            || now.plus(2_000_000_000) >= clock.end
        {
            return;
        }
        let i = self.candidates[f.candidate % self.candidates.len()];
        if !procs[i].ready || procs[i].exit.is_some() {
            return;
        }
        let (what, signal) = match f.kind {
            FaultKind::Kill => ("injected kill (SIGKILL)", Signal::SIGKILL),
            FaultKind::Hang => ("injected hang (SIGSTOP)", Signal::SIGSTOP),
        };
        let record = self.open(what.into(), &procs[i], i, now, clock.t0);
        self.active = Some(Active { record, process: i });
        procs[i].signal(signal);
        self.next = None;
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
        for (i, p) in procs.iter_mut().enumerate() {
            let Some(ready) = p.ready_at else { continue };
            let last = p.heartbeat_at.unwrap_or(ready).max(ready);
            if p.exit.is_none() && !p.done && now.since(last) > hang_ns {
                let r = self.record_of("hung (heartbeat stopped)", p, i, now, clock.t0);
                let at = self.at[r];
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
        match restarter
            .policy
            .on_death(&mut p.history, clock.run_s(now), lived_s)
        {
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
                detail: format!(
                    "died again after {restarts} restarts within {} s; not restarting",
                    restarter.policy.window_s
                ),
            }),
        }
    }

    /// Follows the fault in progress: when its process is back, notes the rejoin; tracks every
    /// process's fail-safe; and closes the fault once the formation has re-formed (every
    /// wingman within [`REFORMED_ERROR_M`] of its slot, no process in its fail-safe by a
    /// heartbeat sent after the rejoin) or the recovery limit has passed.
    pub(super) fn note_recovery(
        &mut self,
        scenario: &Scenario,
        procs: &[Proc],
        states: &[Vec<VehicleState>],
        clock: RunClock,
        now: MonoTime,
    ) {
        let Some(Active {
            record: r,
            process: target,
        }) = self.active
        else {
            return;
        };
        let at = self.at[r];
        let since = |t: MonoTime| t.secs_since(at);
        let p = &procs[target];
        if self.records[r].rejoined_after_s.is_none()
            && p.ready
            && p.exit.is_none()
            && p.started > at
        {
            self.records[r].rejoined_after_s = Some(since(p.ready_at.unwrap_or(now)));
        }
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
        let back = self.records[r].rejoined_after_s.is_some();
        // Calm only by statistics that every live process sent after the rejoin: a heartbeat
        // from before it may predate a fail-safe spell the fault caused (the sim's comes 20 ms
        // after an autopilot dies, its heartbeat every 100 ms).
        let rejoined_at = p.ready_at.filter(|_| back);
        let heard_since = |q: &Proc| {
            q.exit.is_some() || rejoined_at.is_some_and(|t| q.heartbeat_at.is_some_and(|h| h > t))
        };
        let calm = procs
            .iter()
            .all(|q| heard_since(q) && q.failsafe.is_none_or(|s| s.left.is_some()));
        let reformed = states.last().is_some_and(|row| {
            let t = (states.len() - 1) as f64 * scenario.rates.autopilot_period_s;
            crate::metrics::formation_error_max_m(scenario, row, t) <= REFORMED_ERROR_M
        });
        if back && calm && reformed {
            self.records[r].recovered_after_s = Some(since(now));
        }
        if back && calm && reformed || since(now) > RECOVERY_LIMIT_S {
            self.active = None;
            self.window = FaultWindow::ClosesAt(now.plus((FAULT_WINDOW_TAIL_S * 1e9) as u64));
            let end_s = clock.run_s(now);
            if let Some(planner) = self.planner.as_mut() {
                self.next = planner.next(Some(end_s), self.candidates.len());
            }
        }
    }
}
