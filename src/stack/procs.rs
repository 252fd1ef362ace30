//! The process table: every process of a run with its current incarnation and what is left of
//! the earlier ones; starting, signalling, killing and reaping them; reading their status and
//! heartbeats.

use super::StackError;
use crate::faults::RestartHistory;
use crate::recorder::Recorder;
use crate::soak::{ResourceReport, ResourceTrack};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use runtime::ipc::Checked;
use runtime::process::now;
use shared::MonoTime;
use shared::samples::{LoopKind, LoopStatsSample, ProcessState, StatusSample};
use std::collections::VecDeque;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// A fail-safe spell as a process's heartbeats tell it: when it began and, once over, when it
/// ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct FailsafeSpell {
    /// When the process entered its fail-safe.
    pub(super) entered: MonoTime,
    /// When it left it, if it has.
    pub(super) left: Option<MonoTime>,
}

/// One process of the run (its current incarnation, and what is left of the earlier ones).
pub(super) struct Proc {
    pub(super) name: String,
    pub(super) kind: LoopKind,
    pub(super) instance: u32,
    /// argv[0] and the arguments it was started with, to start it again.
    pub(super) argv0: String,
    pub(super) args: Vec<String>,
    /// None for a process started by hand (`--attach`): its pid comes with its status.
    pub(super) child: Option<Child>,
    pub(super) pid: Option<u32>,
    /// Over several hosts: the network namespace it runs in.
    pub(super) netns: Option<std::sync::Arc<std::fs::File>>,
    /// Run by another host (named): it is not this machine's to signal, and it has ended when
    /// its host says it has finished.
    pub(super) remote: Option<(String, super::hosts::FinishedHosts)>,
    pub(super) status: Checked<StatusSample>,
    pub(super) stats: Checked<LoopStatsSample>,
    pub(super) ready: bool,
    pub(super) done: bool,
    pub(super) final_stats: Option<LoopStatsSample>,
    pub(super) exit: Option<Exited>,
    /// 1 for the process first started, 2 after its first restart, and so on.
    pub(super) incarnation: u32,
    /// When this incarnation was started.
    pub(super) started: MonoTime,
    /// When it reported ready, and when its last heartbeat (LoopStats sample) came.
    pub(super) ready_at: Option<MonoTime>,
    pub(super) heartbeat_at: Option<MonoTime>,
    /// Its newest statistics (a killed incarnation's last word).
    pub(super) last_stats: Option<LoopStatsSample>,
    /// Its latest fail-safe spell, while it is alive.
    pub(super) failsafe: Option<FailsafeSpell>,
    /// Dead, to be started again at this time.
    pub(super) restart_at: Option<MonoTime>,
    pub(super) history: RestartHistory,
    /// Its earlier incarnations.
    pub(super) retired: Retired,
    pub(super) resources: ResourceTrack,
}

/// A process's earlier incarnations: the newest [`RETIRED_KEPT`] one by one (their last
/// statistics and their memory and descriptors), older ones folded into one row of each.
#[derive(Default)]
pub(super) struct Retired {
    /// Their numbers, names and last statistics (an incarnation that sent none has none).
    stats: VecDeque<(u32, String, LoopStatsSample)>,
    /// Their numbers and resources (every one has them).
    resources: VecDeque<(u32, ResourceReport)>,
    folded: Option<Folded>,
}

/// Earlier incarnations a process keeps one by one; older ones are folded into one row of
/// statistics and one of resources, so that a process restarted for days costs the launcher
/// the same memory as one restarted a few times.
pub(super) const RETIRED_KEPT: usize = 8;

/// A process's oldest incarnations, folded: which, their statistics and their resources.
struct Folded {
    first: u32,
    last: u32,
    stats: Option<LoopStatsSample>,
    resources: ResourceReport,
}

impl Folded {
    /// The name of the folded row.
    fn name(&self, process: &str) -> String {
        format!("{process} #{}-#{} (died)", self.first, self.last)
    }
}

impl Retired {
    /// Files away incarnation `n`, named `name`, with its last statistics (if it sent any) and
    /// its resources; folds the oldest beyond [`RETIRED_KEPT`].
    pub(super) fn push(
        &mut self,
        n: u32,
        name: String,
        stats: Option<LoopStatsSample>,
        report: ResourceReport,
    ) {
        if let Some(s) = stats {
            self.stats.push_back((n, name, s));
        }
        self.resources.push_back((n, report));
        while self.resources.len() > RETIRED_KEPT {
            let Some((n, report)) = self.resources.pop_front() else {
                break;
            };
            match self.folded.as_mut() {
                Some(f) => {
                    f.last = n;
                    f.resources.fold_in(&report);
                }
                None => {
                    self.folded = Some(Folded {
                        first: n,
                        last: n,
                        stats: None,
                        resources: report,
                    })
                }
            }
            let Some(f) = self.folded.as_mut() else {
                break;
            };
            // Its statistics, if it sent any (the kept ones are of the same incarnations).
            if self.stats.front().is_some_and(|r| r.0 == n)
                && let Some((_, _, stats)) = self.stats.pop_front()
            {
                match f.stats.as_mut() {
                    Some(into) => shared::loop_stats::fold_incarnation(into, &stats),
                    None => f.stats = Some(stats),
                }
            }
        }
    }

    /// Their rows of the deadline table, for process `process`: the folded one first.
    pub(super) fn rows<'a>(
        &'a self,
        process: &'a str,
    ) -> impl Iterator<Item = (String, LoopStatsSample)> + 'a {
        let folded = self
            .folded
            .as_ref()
            .and_then(|f| f.stats.map(|s| (f.name(process), s)));
        folded
            .into_iter()
            .chain(self.stats.iter().map(|(_, name, s)| (name.clone(), *s)))
    }

    /// Their memory and descriptors, for process `process`: the folded ones' worst first.
    pub(super) fn resources<'a>(
        &'a self,
        process: &'a str,
    ) -> impl Iterator<Item = ResourceReport> + 'a {
        let folded = self.folded.as_ref().map(|f| ResourceReport {
            process: f.name(process),
            ..f.resources.clone()
        });
        folded
            .into_iter()
            .chain(self.resources.iter().map(|(_, r)| r.clone()))
    }

    /// Their statistics, folded ones included (for sums: misses, losses).
    pub(super) fn stats(&self) -> impl Iterator<Item = &LoopStatsSample> {
        self.folded
            .iter()
            .flat_map(|f| f.stats.iter())
            .chain(self.stats.iter().map(|(_, _, s)| s))
    }
}

/// How a process ended.
#[derive(Debug, Clone, Copy)]
pub(super) enum Exited {
    /// A child of the launcher, with its exit status.
    Status(std::process::ExitStatus),
    /// A process started by hand is gone (its exit status goes to whoever started it).
    Gone,
    /// A process on another host: its host finished with this exit code.
    Remote(i32),
}

impl std::fmt::Display for Exited {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Status(s) => write!(f, "exited with {s}"),
            Self::Gone => write!(f, "ended"),
            Self::Remote(0) => write!(f, "ended (its host finished)"),
            Self::Remote(code) => write!(f, "ended, its host finished with code {code}"),
        }
    }
}

impl Proc {
    /// A process not started yet, that will run `argv0` with `args`, listening on its status
    /// and heartbeat inboxes.
    pub(super) fn new(
        name: String,
        (kind, instance): (LoopKind, u32),
        (argv0, args): (String, Vec<String>),
        (status, stats): (Checked<StatusSample>, Checked<LoopStatsSample>),
    ) -> Self {
        Self {
            name,
            kind,
            instance,
            argv0,
            args,
            child: None,
            pid: None,
            netns: None,
            remote: None,
            status,
            stats,
            ready: false,
            done: false,
            final_stats: None,
            exit: None,
            incarnation: 1,
            started: now(),
            ready_at: None,
            heartbeat_at: None,
            last_stats: None,
            failsafe: None,
            restart_at: None,
            history: RestartHistory::default(),
            retired: Retired::default(),
            resources: ResourceTrack::default(),
        }
    }

    /// Notices the process's end, if it has ended.
    pub(super) fn check_exit(&mut self) -> Option<Exited> {
        if self.exit.is_none()
            && let Some((host, finished)) = &self.remote
        {
            self.exit = finished.lock().ok().and_then(|f| {
                f.iter()
                    .find(|f| f.host == *host)
                    .map(|f| Exited::Remote(f.code))
            });
        } else if self.exit.is_none() {
            self.exit = match (&mut self.child, self.pid) {
                (Some(child), _) => child.try_wait().ok().flatten().map(Exited::Status),
                (None, Some(pid)) if !alive(pid) => Some(Exited::Gone),
                (None, _) => None,
            };
        }
        self.exit
    }

    /// Sends `signal` to the process (if it is still running).
    pub(super) fn signal(&self, signal: Signal) {
        if let (Some(pid), None) = (self.pid, self.exit) {
            // A process that is already gone has nothing left to signal.
            let _ = kill(Pid::from_raw(pid as i32), signal);
        }
    }

    /// Ends the process at once.
    pub(super) fn kill(&mut self) {
        match (&mut self.child, self.pid) {
            (Some(child), _) => {
                let _ = child.kill();
                let _ = child.wait();
            }
            (None, Some(pid)) => {
                let _ = kill(Pid::from_raw(pid as i32), Signal::SIGKILL);
            }
            (None, None) => {}
        }
    }

    /// The name of this incarnation in the deadline table.
    pub(super) fn incarnation_name(&self) -> String {
        if self.incarnation == 1 {
            self.name.clone()
        } else {
            format!("{} #{}", self.name, self.incarnation)
        }
    }

    /// Starts the process (again): this executable under its argv[0], with `extra` arguments,
    /// and `input` on its stdin (a restarted sim's checkpoints; nothing otherwise).
    pub(super) fn spawn(
        &mut self,
        exe: &std::path::Path,
        extra: &[String],
        input: Option<&[u8]>,
    ) -> Result<(), StackError> {
        let mut command = Command::new(exe);
        command
            .arg0(&self.argv0)
            .args(&self.args)
            .args(extra)
            .stdin(if input.is_some() {
                Stdio::piped()
            } else {
                Stdio::null()
            })
            .stdout(Stdio::null());
        if let Some(ns) = self.netns.clone() {
            // SAFETY: between fork and exec the child only makes the setns system call.
            unsafe {
                command.pre_exec(move || bridge::netns::enter(&ns));
            }
        }
        let mut child = command.spawn().map_err(|source| StackError::Spawn {
            name: self.name.clone(),
            source,
        })?;
        if let (Some(bytes), Some(mut stdin)) = (input, child.stdin.take()) {
            // A few kB: the pipe holds them without waiting for the child to read; closing it
            // ends the child's read.
            use std::io::Write;
            stdin.write_all(bytes).map_err(|source| StackError::Spawn {
                name: self.name.clone(),
                source,
            })?;
        }
        self.pid = Some(child.id());
        self.child = Some(child);
        self.started = now();
        Ok(())
    }

    /// Files this incarnation away after its death, and makes ready for the next.
    pub(super) fn retire(&mut self) {
        let name = format!("{} (died)", self.incarnation_name());
        let report = self.resources.report(&name);
        self.retired
            .push(self.incarnation, name, self.last_stats, report);
        self.resources = ResourceTrack::default();
        self.incarnation += 1;
        self.child = None;
        self.pid = None;
        self.ready = false;
        self.done = false;
        self.final_stats = None;
        self.exit = None;
        self.ready_at = None;
        self.heartbeat_at = None;
        self.last_stats = None;
    }

    /// Every incarnation's newest statistics: the folded ones', the dead ones' last and the
    /// living one's.
    pub(super) fn all_stats(&self) -> impl Iterator<Item = &LoopStatsSample> {
        self.retired.stats().chain(self.last_stats.iter())
    }

    /// Reads the status and heartbeats that have come, and notices an exit. True if the process
    /// died (ended before finishing its loop, or ended badly) since the last call.
    fn poll(&mut self, now: MonoTime, recorder: &mut dyn Recorder) -> Result<bool, StackError> {
        while let Some(s) = self.status.take()? {
            match s.state() {
                Ok(ProcessState::Ready) => {
                    self.ready = true;
                    self.ready_at = Some(now);
                    // Another host's pid means nothing here.
                    if self.remote.is_none() {
                        self.pid.get_or_insert(s.pid);
                    }
                }
                Ok(ProcessState::Done) => self.done = true,
                Ok(ProcessState::Failed) => {
                    return Err(StackError::Process {
                        name: self.name.clone(),
                        detail: "reported a failure (see its message above)".into(),
                    });
                }
                Err(_) => {}
            }
        }
        while let Some(s) = self.stats.take()? {
            if s.kind == self.kind as u32 && s.instance == self.instance {
                self.heartbeat_at = Some(now);
                self.last_stats = Some(s);
                self.failsafe = (s.failsafe_entered != MonoTime::ZERO).then_some(FailsafeSpell {
                    entered: s.failsafe_entered,
                    left: (s.failsafe_left != MonoTime::ZERO).then_some(s.failsafe_left),
                });
                if s.is_final == 1 {
                    self.final_stats = Some(s);
                }
                if recorder.enabled() {
                    recorder.loop_stats(&self.incarnation_name(), &s);
                }
            }
        }
        let seen = self.exit.is_some();
        let died_now = match self.check_exit() {
            Some(Exited::Status(status)) => !self.done || !status.success(),
            Some(Exited::Gone) => !self.done,
            Some(Exited::Remote(code)) => !self.done || code != 0,
            None => false,
        };
        if self.exit.is_some() {
            self.failsafe = None;
        }
        Ok(died_now && !seen)
    }
}

/// Reads every process's status and statistics, and notices exits; returns the processes that
/// died (exited before finishing their loop) since the last call.
pub(super) fn poll_processes(
    procs: &mut [Proc],
    recorder: &mut dyn Recorder,
) -> Result<Vec<usize>, StackError> {
    let now = now();
    let mut died = Vec::new();
    for (i, p) in procs.iter_mut().enumerate() {
        if p.poll(now, recorder)? {
            died.push(i);
        }
    }
    Ok(died)
}

/// Whether a process with this pid exists and has not ended (a zombie, ended but not yet
/// reaped by whoever started it, counts as ended).
fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name, which may itself hold spaces.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

/// Waits for every child to exit, killing those still running after `grace`.
pub(super) fn reap(procs: &mut [Proc], grace: Duration) {
    let began = now();
    loop {
        let mut running = false;
        for p in procs.iter_mut() {
            // One started by hand that never reported is nothing to wait for.
            let unknown = p.child.is_none() && p.pid.is_none() && p.remote.is_none();
            if p.check_exit().is_none() && !unknown {
                running = true;
            }
        }
        if !running {
            return;
        }
        if now().since(began) > grace.as_nanos() as u64 {
            for p in procs.iter_mut().filter(|p| p.exit.is_none()) {
                p.kill();
            }
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(process: &str, growth: u64) -> ResourceReport {
        ResourceReport {
            process: process.into(),
            measured_after_warmup: true,
            rss_baseline_bytes: 1_000_000,
            rss_last_bytes: 1_000_000 + growth,
            rss_growth_bytes: growth,
            fds_baseline: 10,
            fds_last: 10,
            fds_growth: 0,
        }
    }

    #[test]
    fn a_process_restarted_a_thousand_times_keeps_eight_incarnations_and_one_folded_row() {
        let mut r = Retired::default();
        for n in 1..=1000u32 {
            let stats = LoopStatsSample {
                cycles: 100,
                deadline_misses: u64::from(n % 2),
                ..Default::default()
            };
            // Incarnation 500 grew the most.
            let growth = if n == 500 { 700_000 } else { 1_000 };
            r.push(
                n,
                format!("autopilot_proc 0 #{n} (died)"),
                Some(stats),
                report("", growth),
            );
        }
        let rows: Vec<(String, LoopStatsSample)> = r.rows("autopilot_proc 0").collect();
        assert_eq!(rows.len(), 1 + RETIRED_KEPT);
        assert_eq!(rows[0].0, "autopilot_proc 0 #1-#992 (died)");
        assert_eq!(rows[1].0, "autopilot_proc 0 #993 (died)");
        // Nothing counted is lost by the folding.
        assert_eq!(r.stats().map(|s| s.cycles).sum::<u64>(), 100_000);
        assert_eq!(r.stats().map(|s| s.deadline_misses).sum::<u64>(), 500);
        assert_eq!(rows[0].1.cycles, 99_200);
        // The folded resources keep the worst growth.
        let resources: Vec<ResourceReport> = r.resources("autopilot_proc 0").collect();
        assert_eq!(resources.len(), 1 + RETIRED_KEPT);
        assert_eq!(resources[0].rss_growth_bytes, 700_000);
        assert_eq!(resources[0].process, rows[0].0);
        assert_eq!(r.stats.len() + r.resources.len(), 2 * RETIRED_KEPT);
    }

    #[test]
    fn an_incarnation_that_sent_no_statistics_folds_its_resources_only() {
        let mut r = Retired::default();
        for n in 1..=12u32 {
            // The odd ones died before their first heartbeat.
            let stats = (n % 2 == 0).then(|| LoopStatsSample {
                cycles: u64::from(n),
                ..Default::default()
            });
            r.push(n, format!("mpc_proc #{n} (died)"), stats, report("", 0));
        }
        let rows: Vec<String> = r.rows("mpc_proc").map(|(name, _)| name).collect();
        assert_eq!(
            rows,
            [
                "mpc_proc #1-#4 (died)",
                "mpc_proc #6 (died)",
                "mpc_proc #8 (died)",
                "mpc_proc #10 (died)",
                "mpc_proc #12 (died)"
            ]
        );
        // 2 + 4 folded, 6 + 8 + 10 + 12 kept.
        assert_eq!(r.stats().map(|s| s.cycles).sum::<u64>(), 42);
    }
}
