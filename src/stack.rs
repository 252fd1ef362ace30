//! The launcher of the multi-process stack: it starts sim_proc, one autopilot_proc per aircraft
//! and the MPC (one mpc_proc, or one per aircraft decentralized) under a fresh iceoryx2
//! namespace, waits until each reports ready, starts them, records every state and MPC cycle
//! they publish, and at the end (the run's end, a failure, Ctrl-C or SIGTERM) stops them, reaps
//! them and removes the run's iceoryx2 files. The recording goes through the same metrics and
//! report code as the in-process run.
//!
//! The processes are this same executable started under another name (argv[0] `sim_proc`,
//! `autopilot_proc`, `mpc_proc`; see `main.rs`), so `cargo run` needs to build nothing else and
//! `ps` shows each by name; the workspace also builds them as their own binaries for running by
//! hand.

use crate::faults::{
    Detection, FailSafeSpell, FaultKind, FaultPlanner, FaultRecord, FaultSpec, PlannedFault,
    RECOVERY_LIMIT_S, REFORMED_ERROR_M, RestartDecision, RestartHistory, RestartPolicy,
};
use crate::formation_run::{MpcCycle, Recording};
use crate::progress::RunProgress;
use crate::runlog::Recorder;
use crate::soak::{ResourceReport, ResourceTrack};
use mpc::SolveRecord;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use runtime::ipc::{Checked, IpcError, Outbox, RunIpc, remove_run_files, traffic};
use runtime::process::{
    ArchitectureArg, ClockArg, ModeArg, arg_name, monotonic_ns, untraced_stamp,
};
use shared::VehicleState;
use shared::samples::{
    ActuatorSample, ControlCode, ControlSample, GuidanceSample, IpcCounts, LoopKind,
    LoopStatsSample, MpcCycleSample, PredictedPathSample, ProcessState, StatusSample,
    VehicleStateSample,
};
use shared::scenario::{MpcMode, PerProcess, Scenario};
use shared::topic::Topic;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;
use thiserror::Error;

/// Why a stack run failed.
#[derive(Debug, Error)]
pub enum StackError {
    /// IPC failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A process could not be started.
    #[error("cannot start {name}: {source}")]
    Spawn {
        /// The process.
        name: String,
        /// Why.
        source: std::io::Error,
    },
    /// A process ended badly.
    #[error("{name} failed: {detail}")]
    Process {
        /// The process.
        name: String,
        /// Its exit status or report.
        detail: String,
    },
    /// The autopilot could not be designed for the scenario's aircraft (the MPC needs its
    /// altitude loop).
    #[error(transparent)]
    Design(Box<crate::formation_run::RunError>),
    /// Something did not happen in time.
    #[error("timed out waiting for {0}")]
    Timeout(String),
    /// The run was interrupted (Ctrl-C or SIGTERM) before it started.
    #[error("interrupted before the run started; the processes were stopped")]
    Interrupted,
    /// A recorded stream has a hole.
    #[error("the recording lost {0}")]
    Lost(String),
}

/// How the launcher names the run's settings to its processes.
#[derive(Debug, Clone)]
pub struct StackSpec {
    /// The scenario as the user named it (a shipped name or a path).
    pub scenario: String,
    /// `--mode` given, if any.
    pub mode: Option<ModeArg>,
    /// `--architecture` given, if any.
    pub architecture: Option<ArchitectureArg>,
    /// Simulated seconds to fly.
    pub duration_s: f64,
    /// Seconds a process or the launcher waits for an expected sample before giving up.
    pub timeout_s: f64,
    /// How time advances.
    pub clock: ClockArg,
    /// Real-time setup in every process (SCHED_FIFO, mlockall, pre-faulted stack).
    pub rt: bool,
    /// SCHED_FIFO priorities with `rt`.
    pub priorities: PerProcess<i32>,
    /// CPUs to pin to.
    pub pins: Option<PerProcess<usize>>,
    /// Start no process: wait in this namespace for processes started by hand (the launcher
    /// prints their command lines), then run and record them as usual.
    pub attach: Option<String>,
    /// Run in this namespace instead of a fresh one (for a test that injects samples into the
    /// live run).
    pub namespace: Option<String>,
    /// Restart a process that dies or hangs under this policy (realtime only); without it a
    /// death fails the run.
    pub restart: Option<RestartPolicy>,
    /// Inject faults (`formation soak --faults`).
    pub faults: Option<FaultSpec>,
    /// Wall seconds a process runs before its memory and descriptors are watched.
    pub warmup_s: f64,
}

/// Runs the stack process this executable was started as, if its name (argv[0]) is one:
/// `sim_proc`, `autopilot_proc` or `mpc_proc`. The launcher starts every process as its own
/// executable under those names, so any binary that launches the stack calls this first.
pub fn run_as_named_process() -> Option<std::process::ExitCode> {
    let argv0 = std::env::args_os().next().and_then(|a| {
        std::path::Path::new(&a)
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
    });
    match argv0.as_deref() {
        Some("sim_proc") => Some(sim_proc::process_loop::process_main()),
        Some("autopilot_proc") => Some(autopilot_proc::process_loop::process_main()),
        Some("mpc_proc") => Some(mpc_proc::process_loop::process_main()),
        _ => None,
    }
}

/// How long an attaching launcher waits for processes started by hand to report ready.
const ATTACH_READY_TIMEOUT_S: f64 = 600.0;

/// Everything the launcher subscribes to besides status and statistics: the states and MPC
/// cycles it records, and the commands and plans it counts.
struct Inboxes {
    states: Vec<Checked<VehicleStateSample>>,
    cycles: Vec<Checked<MpcCycleSample>>,
    actuators: Vec<Checked<ActuatorSample>>,
    guidance: Vec<Checked<GuidanceSample>>,
    paths: Vec<Checked<PredictedPathSample>>,
}

impl Inboxes {
    /// Takes every queued command and plan (counted by their subscribers) and hands it to
    /// `recorder`; true if any came.
    fn drain_commands(&mut self, recorder: &mut dyn Recorder) -> Result<bool, IpcError> {
        let mut any = false;
        for inbox in &mut self.actuators {
            while let Some(s) = inbox.take()? {
                recorder.actuator(&s);
                any = true;
            }
        }
        for inbox in &mut self.guidance {
            while let Some(s) = inbox.take()? {
                recorder.guidance(&s);
                any = true;
            }
        }
        for inbox in &mut self.paths {
            while let Some(s) = inbox.take()? {
                recorder.path(&s);
                any = true;
            }
        }
        Ok(any)
    }

    /// The launcher's own receiving, per sample kind ([`shared::samples::IPC_KINDS`] order).
    fn traffic(&self) -> [IpcCounts; 4] {
        [
            traffic(None, self.states.iter()),
            traffic(None, self.actuators.iter()),
            traffic(None, self.guidance.iter()),
            traffic(None, self.paths.iter()),
        ]
    }
}

/// One process of the run (its current incarnation, and what is left of the earlier ones).
struct Proc {
    name: String,
    kind: LoopKind,
    instance: u32,
    /// argv[0] and the arguments it was started with, to start it again.
    argv0: String,
    args: Vec<String>,
    /// None for a process started by hand (`--attach`): its pid comes with its status.
    child: Option<Child>,
    pid: Option<u32>,
    status: Checked<StatusSample>,
    stats: Checked<LoopStatsSample>,
    ready: bool,
    done: bool,
    final_stats: Option<LoopStatsSample>,
    exit: Option<Exited>,
    /// 1 for the process first started, 2 after its first restart, and so on.
    incarnation: u32,
    /// When this incarnation was started (CLOCK_MONOTONIC, ns).
    started_ns: u64,
    /// When it reported ready, and when its last heartbeat (LoopStats sample) came.
    ready_ns: Option<u64>,
    heartbeat_ns: Option<u64>,
    /// Its newest statistics (a killed incarnation's last word).
    last_stats: Option<LoopStatsSample>,
    /// Dead, to be started again at this time (ns).
    restart_at_ns: Option<u64>,
    history: RestartHistory,
    /// Earlier incarnations: their names and last statistics.
    retired: Vec<(String, LoopStatsSample)>,
    resources: ResourceTrack,
    retired_resources: Vec<ResourceReport>,
}

/// How a process ended.
#[derive(Debug, Clone, Copy)]
enum Exited {
    /// A child of the launcher, with its exit status.
    Status(std::process::ExitStatus),
    /// A process started by hand is gone (its exit status goes to whoever started it).
    Gone,
}

impl Proc {
    /// Notices the process's end, if it has ended.
    fn check_exit(&mut self) -> Option<Exited> {
        if self.exit.is_none() {
            self.exit = match (&mut self.child, self.pid) {
                (Some(child), _) => child.try_wait().ok().flatten().map(Exited::Status),
                (None, Some(pid)) if !alive(pid) => Some(Exited::Gone),
                (None, _) => None,
            };
        }
        self.exit
    }

    /// Sends `signal` to the process (if it is still running).
    fn signal(&self, signal: Signal) {
        if let (Some(pid), None) = (self.pid, self.exit) {
            // A process that is already gone has nothing left to signal.
            let _ = kill(Pid::from_raw(pid as i32), signal);
        }
    }

    /// Ends the process at once.
    fn kill(&mut self) {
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
    fn incarnation_name(&self) -> String {
        if self.incarnation == 1 {
            self.name.clone()
        } else {
            format!("{} #{}", self.name, self.incarnation)
        }
    }

    /// Starts the process (again): this executable under its argv[0], with `extra` arguments.
    fn spawn(&mut self, exe: &std::path::Path, extra: &[String]) -> Result<(), StackError> {
        let child = Command::new(exe)
            .arg0(&self.argv0)
            .args(&self.args)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .map_err(|source| StackError::Spawn {
                name: self.name.clone(),
                source,
            })?;
        self.pid = Some(child.id());
        self.child = Some(child);
        self.started_ns = monotonic_ns();
        Ok(())
    }

    /// Files this incarnation away after its death, and makes ready for the next.
    fn retire(&mut self) {
        let name = format!("{} (died)", self.incarnation_name());
        if let Some(s) = self.last_stats {
            self.retired.push((name.clone(), s));
        }
        self.retired_resources.push(self.resources.report(&name));
        self.resources = ResourceTrack::default();
        self.incarnation += 1;
        self.child = None;
        self.pid = None;
        self.ready = false;
        self.done = false;
        self.final_stats = None;
        self.exit = None;
        self.ready_ns = None;
        self.heartbeat_ns = None;
        self.last_stats = None;
    }
}

impl std::fmt::Display for Exited {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Status(s) => write!(f, "exited with {s}"),
            Self::Gone => write!(f, "ended"),
        }
    }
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

/// The final loop statistics of every process of a stack run.
#[derive(Debug, Clone)]
pub struct StackStats {
    /// One per process incarnation: its name and its last LoopStats sample (a restarted
    /// process's earlier incarnations are named with their number and `died`).
    pub loops: Vec<(String, LoopStatsSample)>,
    /// Every fault: injected, or a death or hang the launcher noticed.
    pub faults: Vec<FaultRecord>,
    /// Restarts made.
    pub restarts: usize,
    /// Samples lost (every subscriber's count) outside and inside fault windows (a fault's
    /// window runs from it to one second after its recovery).
    pub lost_outside_faults: u64,
    /// See `lost_outside_faults`.
    pub lost_inside_faults: u64,
    /// Memory and descriptors of every process incarnation, and the launcher's (`launcher`).
    pub resources: Vec<ResourceReport>,
    /// The run's files still present after the launcher's cleanup at exit.
    pub files_left: Vec<String>,
    /// The run was cut short by Ctrl-C or SIGTERM: the recording ends where it stopped.
    pub interrupted: bool,
    /// The launcher's own receiving, per sample kind ([`shared::samples::IPC_KINDS`] order).
    pub launcher_ipc: [IpcCounts; 4],
}

/// Recorded ticks between two progress reports (0.1 s at 200 Hz).
const PROGRESS_EVERY_TICKS: usize = 20;

/// How far after the start command the first realtime release is (ns).
const START_MARGIN_NS: u64 = 200_000_000;

/// Routes SIGINT and SIGTERM to the flag the launcher polls, so that it stops its processes and
/// cleans up instead of dying with them running. Registered once per process; every run clears
/// the flag when it starts.
fn interrupted() -> &'static Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&flag)) {
                eprintln!("formation: warning: cannot catch signal {signal}: {e}");
            }
        }
        flag
    })
}

fn unique_namespace() -> String {
    format!(
        "formation_{}_{}",
        std::process::id(),
        monotonic_ns() % 1_000_000_000
    )
}

impl StackSpec {
    /// The command line every process gets.
    fn args(&self, namespace: &str) -> Vec<String> {
        let mut a = vec![
            "--scenario".to_string(),
            self.scenario.clone(),
            "--namespace".into(),
            namespace.into(),
            "--clock".into(),
            arg_name(self.clock),
            "--duration".into(),
            format!("{}", self.duration_s),
            "--timeout".into(),
            format!("{}", self.timeout_s),
        ];
        if let Some(m) = self.mode {
            a.extend(["--mode".into(), arg_name(m)]);
        }
        if let Some(ar) = self.architecture {
            a.extend(["--architecture".into(), arg_name(ar)]);
        }
        a
    }

    /// The real-time setup of a process of `kind`.
    fn rt_args(&self, kind: LoopKind) -> Vec<String> {
        let mut a = Vec::new();
        if self.rt {
            a.extend([
                "--rt".into(),
                "--priority".into(),
                self.priorities.of(kind).to_string(),
            ]);
        } else if kind == LoopKind::Mpc && self.clock == ClockArg::Realtime {
            // Without priorities, the MPC takes the CPU only when the 200 Hz loops leave it.
            a.push("--sched-idle".into());
        }
        if let Some(pins) = self.pins {
            a.extend(["--cpu".into(), pins.of(kind).to_string()]);
        }
        a
    }
}

/// Flies `scenario` (named to the processes by `spec`) as separate processes on `spec.clock`.
pub fn run(
    scenario: &Scenario,
    spec: &StackSpec,
    on_progress: &mut dyn FnMut(&RunProgress),
    recorder: &mut dyn Recorder,
) -> Result<(Recording, StackStats), StackError> {
    interrupted().store(false, Ordering::SeqCst);
    let namespace = spec
        .attach
        .clone()
        .or_else(|| spec.namespace.clone())
        .unwrap_or_else(unique_namespace);
    // --rt: CPUs kept out of deep idle for the run (released when the file closes).
    let _awake = if spec.rt {
        match runtime::process::hold_cpus_awake() {
            Ok(f) => Some(f),
            Err(e) => {
                eprintln!(
                    "formation: warning: cannot keep the CPUs out of deep idle \
                     (/dev/cpu_dma_latency: {e}); wake-ups will be slower"
                );
                None
            }
        }
    } else {
        None
    };
    let result = fly(scenario, spec, &namespace, on_progress, recorder);
    // Whatever happened, leave no iceoryx2 file behind (every process has been reaped by now).
    let cleaned = remove_run_files(&namespace);
    let (recording, mut stats) = result?;
    cleaned?;
    stats.files_left = runtime::ipc::run_files(&namespace);
    Ok((recording, stats))
}

fn fly(
    scenario: &Scenario,
    spec: &StackSpec,
    namespace: &str,
    on_progress: &mut dyn FnMut(&RunProgress),
    recorder: &mut dyn Recorder,
) -> Result<(Recording, StackStats), StackError> {
    let n = scenario.vehicles.len();
    let ipc = RunIpc::open(namespace, "launcher", n)?;
    let mut control: Outbox<ControlSample> = ipc.publisher(Topic::control(), true)?;
    let mpc_instances: Vec<Option<u32>> = match scenario.mpc.mode {
        MpcMode::Centralized => vec![None],
        MpcMode::Decentralized => (0..n as u32).map(Some).collect(),
    };
    let vehicles = || 0..n as u32;
    let mut inboxes = Inboxes {
        // The recorder sleeps on aircraft 0's states in lockstep (its flow control) and polls
        // in realtime: a listener costs the sim one notification per state it publishes.
        states: vehicles()
            .map(Topic::state)
            .map(|t| ipc.subscriber(t, t == Topic::state(0) && spec.clock == ClockArg::Lockstep))
            .collect::<Result<_, _>>()?,
        cycles: mpc_instances
            .iter()
            .map(|v| ipc.subscriber(Topic::mpc_cycles(v.unwrap_or(0)), false))
            .collect::<Result<_, _>>()?,
        actuators: vehicles()
            .map(Topic::actuator)
            .map(|t| ipc.subscriber(t, false))
            .collect::<Result<_, _>>()?,
        guidance: vehicles()
            .map(Topic::guidance)
            .map(|t| ipc.subscriber(t, false))
            .collect::<Result<_, _>>()?,
        paths: vehicles()
            .map(Topic::path)
            .map(|t| ipc.subscriber(t, false))
            .collect::<Result<_, _>>()?,
    };

    // Who runs: (argv[0], kind, instance, extra arguments).
    let mut plan: Vec<(String, LoopKind, u32, Vec<String>)> =
        vec![("sim_proc".into(), LoopKind::Sim, 0, vec![])];
    for i in 0..n as u32 {
        plan.push((
            "autopilot_proc".into(),
            LoopKind::Autopilot,
            i,
            vec!["--vehicle".into(), i.to_string()],
        ));
    }
    for v in &mpc_instances {
        let extra = v.map_or_else(Vec::new, |v| vec!["--vehicle".into(), v.to_string()]);
        plan.push(("mpc_proc".into(), LoopKind::Mpc, v.unwrap_or(0), extra));
    }
    let exe = std::env::current_exe().map_err(|source| StackError::Spawn {
        name: "formation".into(),
        source,
    })?;
    let common = spec.args(namespace);
    // The MPC is handed the autopilot's altitude loop as data (it links no autopilot).
    let altitude_loop = crate::formation_run::altitude_loop_model(scenario)
        .map_err(|e| StackError::Design(Box::new(e)))?;
    let mpc_args = [
        "--altitude-loop".to_string(),
        format!(
            "{},{},{}",
            altitude_loop.natural_frequency_rps, altitude_loop.damping, altitude_loop.band_m
        ),
    ];
    let mut procs: Vec<Proc> = Vec::with_capacity(plan.len());
    if spec.attach.is_some() {
        println!("Waiting for these processes, started by hand, to report ready:");
    }
    let mut spawn_error = None;
    for (argv0, kind, instance, extra) in plan {
        // One process of its kind goes by its name, one of several adds its instance.
        let name = if extra.is_empty() {
            argv0.clone()
        } else {
            format!("{argv0} {instance}")
        };
        let status = ipc.subscriber(Topic::status(kind, instance), true)?;
        let stats = ipc.subscriber(Topic::loop_stats(kind, instance), false)?;
        let args: Vec<String> = extra
            .iter()
            .chain(&common)
            .cloned()
            .chain(spec.rt_args(kind))
            .chain(mpc_args.iter().filter(|_| kind == LoopKind::Mpc).cloned())
            .collect();
        let mut proc = Proc {
            name: name.clone(),
            kind,
            instance,
            argv0: argv0.clone(),
            args,
            child: None,
            pid: None,
            status,
            stats,
            ready: false,
            done: false,
            final_stats: None,
            exit: None,
            incarnation: 1,
            started_ns: monotonic_ns(),
            ready_ns: None,
            heartbeat_ns: None,
            last_stats: None,
            restart_at_ns: None,
            history: RestartHistory::default(),
            retired: Vec::new(),
            resources: ResourceTrack::default(),
            retired_resources: Vec::new(),
        };
        if spec.attach.is_some() {
            println!("  {argv0} {}", proc.args.join(" "));
            procs.push(proc);
            continue;
        }
        match proc.spawn(&exe, &[]) {
            Ok(()) => procs.push(proc),
            Err(e) => {
                spawn_error = Some(e);
                break;
            }
        }
    }
    let outcome = match spawn_error {
        Some(e) => Err(e),
        None => supervise(
            scenario,
            spec,
            &ipc,
            &exe,
            &mut procs,
            &mut control,
            &mut inboxes,
            on_progress,
            recorder,
        ),
    };
    if outcome.is_err() {
        let _ = send_control(&mut control, ControlCode::Stop, 0);
    }
    reap(&mut procs, Duration::from_secs(10));
    let (recording, loops) = outcome?;
    for p in &procs {
        match p.exit {
            Some(Exited::Status(s)) if s.success() => {}
            Some(Exited::Gone) => {}
            Some(Exited::Status(s)) => {
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: format!("exited with {s}"),
                });
            }
            None => {
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: "did not exit and was killed".into(),
                });
            }
        }
    }
    Ok((recording, loops))
}

/// Sends `code` with its `value` to every process.
fn send_control(
    control: &mut Outbox<ControlSample>,
    code: ControlCode,
    value: u64,
) -> Result<(), IpcError> {
    control.publish(ControlSample {
        stamp: untraced_stamp(control.published(), 0),
        code: code as u32,
        reserved: 0,
        value,
    })
}

/// Waits for every child to exit, killing those still running after `grace`.
fn reap(procs: &mut [Proc], grace: Duration) {
    let began = monotonic_ns();
    loop {
        let mut running = false;
        for p in procs.iter_mut() {
            // One started by hand that never reported is nothing to wait for.
            let unknown = p.child.is_none() && p.pid.is_none();
            if p.check_exit().is_none() && !unknown {
                running = true;
            }
        }
        if !running {
            return;
        }
        if monotonic_ns() - began > grace.as_nanos() as u64 {
            for p in procs.iter_mut().filter(|p| p.exit.is_none()) {
                p.kill();
            }
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The launcher's running account of faults: the plan, the fault in progress, the records, and
/// the samples lost inside and outside fault windows.
struct FaultBook {
    planner: Option<FaultPlanner>,
    next: Option<PlannedFault>,
    /// The fault in progress: its record's index and the process it hit.
    active: Option<(usize, usize)>,
    records: Vec<FaultRecord>,
    /// Each process's latest fail-safe spell as its heartbeats tell: when it began and, once
    /// over, when it ended (ns).
    failsafe: Vec<Option<(u64, Option<u64>)>>,
    /// The end of the last fault window (ns): samples lost before it are inside one.
    window_end_ns: u64,
    lost_seen: u64,
    lost_inside: u64,
    lost_outside: u64,
    restarts: usize,
    /// The processes the plan may hit (indices into the run's processes).
    candidates: Vec<usize>,
    /// When each record's fault happened (ns), beside `records` (which carry it in seconds).
    at_ns: Vec<u64>,
}

/// Seconds after a fault's recovery during which lost samples still count as the fault's
/// (a heartbeat carries its process's counts at most 0.1 s late).
const FAULT_WINDOW_TAIL_S: f64 = 1.0;

impl FaultBook {
    /// Opens the record of a fault hitting process `proc` at `at_ns`; it becomes the one in
    /// progress if none is.
    fn open(&mut self, what: String, proc: &Proc, index: usize, at_ns: u64, t0_ns: u64) -> usize {
        self.records.push(FaultRecord {
            what,
            process: proc.incarnation_name(),
            at_s: at_ns.saturating_sub(t0_ns) as f64 * 1e-9,
            detection: None,
            detected_after_s: None,
            rejoined_after_s: None,
            failsafe: Vec::new(),
            recovered_after_s: None,
        });
        let r = self.records.len() - 1;
        if self.active.is_none() {
            self.active = Some((r, index));
        }
        self.at_ns.push(at_ns);
        self.window_end_ns = u64::MAX;
        r
    }

    /// The record of the fault in progress on process `index`, opening one for a fault the
    /// launcher did not inject.
    fn record_of(&mut self, what: &str, proc: &Proc, index: usize, now: u64, t0: u64) -> usize {
        match self.active {
            Some((r, i)) if i == index => r,
            _ => {
                // Another fault in progress, or none: this one stands on its own.
                let open = self.records.iter().rposition(|f| {
                    f.process == proc.incarnation_name() && f.recovered_after_s.is_none()
                });
                open.unwrap_or_else(|| self.open(what.to_string(), proc, index, now, t0))
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn supervise(
    scenario: &Scenario,
    spec: &StackSpec,
    ipc: &RunIpc,
    exe: &std::path::Path,
    procs: &mut [Proc],
    control: &mut Outbox<ControlSample>,
    inboxes: &mut Inboxes,
    on_progress: &mut dyn FnMut(&RunProgress),
    recorder: &mut dyn Recorder,
) -> Result<(Recording, StackStats), StackError> {
    let n = scenario.vehicles.len();
    let timeout_ns = (spec.timeout_s * 1e9) as u64;
    let period_s = scenario.rates.autopilot_period_s;
    let ticks = (spec.duration_s / period_s).round() as usize;
    let realtime = spec.clock == ClockArg::Realtime;
    // Restarts and faults are for the realtime stack the launcher started itself.
    let restart = spec.restart.filter(|_| realtime && spec.attach.is_none());
    let mut book = FaultBook {
        planner: spec
            .faults
            .clone()
            .filter(|_| restart.is_some())
            .map(FaultPlanner::new),
        next: None,
        active: None,
        records: Vec::new(),
        failsafe: vec![None; procs.len()],
        window_end_ns: 0,
        lost_seen: 0,
        lost_inside: 0,
        lost_outside: 0,
        restarts: 0,
        candidates: Vec::new(),
        at_ns: Vec::new(),
    };
    book.candidates = match &book.planner {
        Some(p) => (0..procs.len())
            .filter(|&i| p.spec().targets.iter().any(|t| t.kind() == procs[i].kind))
            .collect(),
        None => Vec::new(),
    };

    // Ready (processes started by hand get longer: someone is typing their command lines).
    let ready_timeout_ns = match spec.attach {
        Some(_) => (ATTACH_READY_TIMEOUT_S * 1e9) as u64,
        None => timeout_ns,
    };
    let began = monotonic_ns();
    while procs.iter().any(|p| !p.ready) {
        if let Some(i) = poll_processes(procs, &mut book, recorder)?.first() {
            let p = &procs[*i];
            return Err(StackError::Process {
                name: p.name.clone(),
                detail: format!(
                    "{} before the run started",
                    p.exit.map_or_else(String::new, |e| e.to_string())
                ),
            });
        }
        if interrupted().load(Ordering::SeqCst) {
            return Err(StackError::Interrupted);
        }
        if monotonic_ns() - began > ready_timeout_ns {
            let waiting: Vec<&str> = procs
                .iter()
                .filter(|p| !p.ready)
                .map(|p| p.name.as_str())
                .collect();
            return Err(StackError::Timeout(format!(
                "{} to report ready",
                waiting.join(", ")
            )));
        }
        procs[0].status.wait(Duration::from_millis(10))?;
    }
    // Realtime: the first release a little ahead, so that every process is asleep waiting for
    // it rather than still reading the start.
    let first_release = monotonic_ns()
        + match spec.clock {
            ClockArg::Realtime => START_MARGIN_NS,
            ClockArg::Lockstep => 0,
        };
    let run_end_ns = first_release + (spec.duration_s * 1e9) as u64;
    send_control(control, ControlCode::Start, first_release)?;
    {
        use std::io::Write;
        let names: Vec<&str> = procs.iter().map(|p| p.name.as_str()).collect();
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "started: {}", names.join(", "));
        let _ = out.flush();
    }
    if let Some(p) = book.planner.as_mut() {
        book.next = p.next(None, book.candidates.len());
    }
    let run_s = |now: u64| now.saturating_sub(first_release) as f64 * 1e-9;
    let hang_ns = (runtime::process::HANG_AFTER_S * 1e9) as u64;
    let mut launcher_resources = ResourceTrack::default();
    let mut last_sample_ns = 0u64;

    // Record until every process is done.
    let mut states: Vec<Vec<VehicleState>> = Vec::with_capacity(ticks);
    let mut pending_rows: std::collections::BTreeMap<u64, Vec<Option<VehicleState>>> =
        std::collections::BTreeMap::new();
    let mut cycles: std::collections::BTreeMap<u64, Vec<MpcCycleSample>> =
        std::collections::BTreeMap::new();
    let mut last_progress = monotonic_ns();
    let mut recorded_sent: Option<u64> = None;
    let mut stop_sent = false;
    // The stop after every process was done is a release, not an interruption.
    let mut released = false;
    loop {
        // Once every process has exited, one more pass takes what is still queued.
        let finishing = procs
            .iter()
            .all(|p| p.exit.is_some() && p.restart_at_ns.is_none());
        // Ctrl-C or SIGTERM: ask every process to stop, and go on recording until they have.
        if interrupted().load(Ordering::SeqCst) && !stop_sent {
            send_control(control, ControlCode::Stop, 0)?;
            stop_sent = true;
        }
        let mut progressed = false;
        for (i, inbox) in inboxes.states.iter_mut().enumerate() {
            while let Some(s) = inbox.take()? {
                let r = pending_rows
                    .entry(s.stamp.seq)
                    .or_insert_with(|| vec![None; n]);
                r[i] = Some(s.state());
                recorder.state(&s);
                progressed = true;
            }
        }
        // Complete rows move to the recording in tick order.
        while let Some(entry) = pending_rows.first_entry() {
            if *entry.key() != states.len() as u64 || entry.get().iter().any(Option::is_none) {
                break;
            }
            let r = entry.remove();
            states.push(r.into_iter().flatten().collect());
            if states.len().is_multiple_of(PROGRESS_EVERY_TICKS) {
                on_progress(&RunProgress {
                    sim_time_s: states.len() as f64 * period_s,
                    deadline_misses: procs
                        .iter()
                        .flat_map(|p| p.retired.iter().map(|(_, s)| s).chain(p.last_stats.iter()))
                        .map(|s| s.deadline_misses)
                        .sum(),
                    wall_s: Some(run_s(monotonic_ns())),
                });
            }
        }
        // Lockstep flow control only: in realtime nothing waits for the recording, and a
        // notification no one sleeps on would only fill the processes' event queues.
        if spec.clock == ClockArg::Lockstep
            && let Some(last) = (states.len() as u64).checked_sub(1)
            && recorded_sent.is_none_or(|r| last >= r + 16)
        {
            send_control(control, ControlCode::Recorded, last)?;
            recorded_sent = Some(last);
        }
        progressed |= inboxes.drain_commands(recorder)?;
        for inbox in inboxes.cycles.iter_mut() {
            while let Some(c) = inbox.take()? {
                cycles.entry(c.stamp.seq).or_default().push(c);
                progressed = true;
            }
        }
        let died = poll_processes(procs, &mut book, recorder)?;
        let now = monotonic_ns();
        if restart.is_none() {
            if let Some(&i) = died.first() {
                let p = &procs[i];
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: match p.exit {
                        Some(Exited::Gone) => "ended before finishing its loop".into(),
                        Some(e) => e.to_string(),
                        None => "died".into(),
                    },
                });
            }
        } else if let Some(policy) = restart {
            supervise_faults(
                procs,
                &mut book,
                &policy,
                ipc,
                exe,
                &died,
                now,
                first_release,
                run_end_ns,
                hang_ns,
                stop_sent,
            )?;
            note_recovery(
                scenario,
                procs,
                &mut book,
                &states,
                period_s,
                now,
                first_release,
            );
            // Lost samples: every subscriber's count, the launcher's and each incarnation's.
            let lost: u64 = inboxes.traffic().iter().map(|c| c.lost).sum::<u64>()
                + procs
                    .iter()
                    .flat_map(|p| p.retired.iter().map(|(_, s)| s).chain(p.last_stats.iter()))
                    .flat_map(|s| s.ipc.iter())
                    .map(|c| c.lost)
                    .sum::<u64>();
            let fresh = lost.saturating_sub(book.lost_seen);
            book.lost_seen = lost;
            // u64::MAX while a fault is in progress.
            if now <= book.window_end_ns {
                book.lost_inside += fresh;
            } else {
                book.lost_outside += fresh;
            }
            // Memory and descriptors, once a second, outside fault windows only: while a process
            // is dead and coming back, its peers' connections to it close and reopen, and a
            // baseline or a peak taken then would be that, not a leak.
            if now > book.window_end_ns && now - last_sample_ns >= 1_000_000_000 {
                last_sample_ns = now;
                for p in procs.iter_mut().filter(|p| p.exit.is_none()) {
                    if let Some((rss, fds)) = p.pid.and_then(crate::soak::sample_process) {
                        let age = (now - p.started_ns) as f64 * 1e-9;
                        p.resources.note(age, spec.warmup_s, rss, fds);
                    }
                }
                if let Some((rss, fds)) = crate::soak::sample_process(std::process::id()) {
                    launcher_resources.note(run_s(now), spec.warmup_s, rss, fds);
                }
            }
        }
        if finishing {
            break;
        }
        // Every loop has finished: release the processes together (each waits for this with
        // its ports open, so none leaves while another's loop still runs).
        if !stop_sent && procs.iter().all(|p| p.done) {
            send_control(control, ControlCode::Stop, 0)?;
            stop_sent = true;
            released = true;
        }
        if progressed {
            last_progress = monotonic_ns();
        } else if monotonic_ns() - last_progress > timeout_ns {
            return Err(StackError::Timeout("the processes to make progress".into()));
        }
        if !progressed {
            match spec.clock {
                ClockArg::Lockstep => {
                    inboxes.states[0].wait(Duration::from_millis(5))?;
                }
                // Nothing on the 200 Hz path wakes the recorder: it looks every 5 ms (its
                // queues hold SUBSCRIBER_BUFFER samples, 1.28 s of states).
                ClockArg::Realtime => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    }
    poll_processes(procs, &mut book, recorder)?;
    let interrupted = stop_sent && !released;
    for p in procs.iter().filter(|_| !interrupted) {
        if !p.done {
            return Err(StackError::Process {
                name: p.name.clone(),
                detail: match p.exit {
                    Some(s) => format!("{s} before finishing"),
                    None => "did not finish".into(),
                },
            });
        }
    }
    if states.is_empty() || (!interrupted && states.len() != ticks) {
        return Err(StackError::Lost(format!(
            "states: {} of {ticks} ticks recorded",
            states.len()
        )));
    }
    // A state lost on the way is a hole in the recording; an invalid one (refused and counted)
    // is not, since the valid state of its tick arrived too.
    for inbox in inboxes.states.iter() {
        let c = inbox.counts();
        if c.lost > 0 {
            return Err(StackError::Lost(format!(
                "{:?}: {} lost",
                inbox.topic(),
                c.lost
            )));
        }
    }
    let recorded_ticks = states.len() as u64;
    let mpc_cycles = cycles
        .into_values()
        .filter(|parts| parts[0].stamp.source_seq < recorded_ticks)
        .map(|mut parts| {
            parts.sort_by_key(|c| c.instance);
            // A restarted MPC may have published the same cycle as its dead incarnation.
            parts.dedup_by_key(|c| c.instance);
            let solves: Vec<SolveRecord> = parts
                .iter()
                .flat_map(|c| {
                    (0..c.solves as usize).map(|s| SolveRecord {
                        solved: c.solved[s] == 1,
                        failure: None,
                        iterations: c.iterations[s],
                        max_slack_m: c.max_slack_m[s],
                        solver_time_s: c.solver_time_s[s],
                    })
                })
                .collect();
            MpcCycle {
                time_s: parts[0].stamp.source_seq as f64 * period_s,
                solves,
                compute_s: parts.iter().map(|c| c.compute_ns).max().unwrap_or(0) as f64 * 1e-9,
            }
        })
        .collect();
    let mut loops = Vec::new();
    let mut resources = Vec::new();
    for p in procs.iter() {
        loops.extend(p.retired.iter().cloned());
        if let Some(s) = p.final_stats {
            loops.push((p.incarnation_name(), s));
        }
        resources.extend(p.retired_resources.iter().cloned());
        resources.push(p.resources.report(&p.incarnation_name()));
    }
    resources.push(launcher_resources.report("launcher"));
    Ok((
        Recording {
            sample_period_s: period_s,
            states,
            mpc_cycles,
            vehicle_period_ns: crate::formation_run::vehicle_period_histogram(),
        },
        StackStats {
            loops,
            interrupted,
            launcher_ipc: inboxes.traffic(),
            faults: book.records,
            restarts: book.restarts,
            lost_outside_faults: book.lost_outside,
            lost_inside_faults: book.lost_inside,
            resources,
            files_left: Vec::new(),
        },
    ))
}

/// Realtime with a restart policy: injects the planned faults, takes a process whose heartbeat
/// stopped as hung (and kills it), cleans up after the dead, and starts them again.
#[allow(clippy::too_many_arguments)]
fn supervise_faults(
    procs: &mut [Proc],
    book: &mut FaultBook,
    policy: &RestartPolicy,
    ipc: &RunIpc,
    exe: &std::path::Path,
    died: &[usize],
    now: u64,
    t0: u64,
    run_end_ns: u64,
    hang_ns: u64,
    stopping: bool,
) -> Result<(), StackError> {
    let run_s = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
    // Inject the next planned fault when its time has come and no fault is in progress.
    if let Some(f) = book.next
        && book.active.is_none()
        && !stopping
        && run_s(now) >= f.at_s
        && now + 2_000_000_000 < run_end_ns
    {
        let i = book.candidates[f.candidate % book.candidates.len()];
        if procs[i].ready && procs[i].exit.is_none() {
            let what = match f.kind {
                FaultKind::Kill => "injected kill (SIGKILL)",
                FaultKind::Hang => "injected hang (SIGSTOP)",
            };
            let r = book.open(what.into(), &procs[i], i, now, t0);
            book.active = Some((r, i));
            procs[i].signal(match f.kind {
                FaultKind::Kill => Signal::SIGKILL,
                FaultKind::Hang => Signal::SIGSTOP,
            });
            book.next = None;
        }
    }
    // A process whose heartbeat stopped is hung: treated as dead.
    let mut died = died.to_vec();
    for (i, p) in procs.iter_mut().enumerate() {
        let Some(ready) = p.ready_ns else { continue };
        let last = p.heartbeat_ns.unwrap_or(ready).max(ready);
        if p.exit.is_none() && !p.done && !stopping && now.saturating_sub(last) > hang_ns {
            let r = book.record_of("hung (heartbeat stopped)", p, i, now, t0);
            let at = book.at_ns[r];
            book.records[r].detection = Some(Detection::Heartbeat);
            book.records[r].detected_after_s = Some(now.saturating_sub(at) as f64 * 1e-9);
            // A stopped process is killed as it is (SIGKILL needs no SIGCONT).
            p.kill();
            p.check_exit();
            died.push(i);
        }
    }
    // The dead: note the detection, clean up their iceoryx2 resources, schedule the restart.
    for &i in &died {
        let p = &mut procs[i];
        if p.done || stopping {
            continue;
        }
        let what = format!(
            "died ({})",
            p.exit.map_or_else(|| "gone".to_string(), |e| e.to_string())
        );
        let r = book.record_of(&what, p, i, now, t0);
        if book.records[r].detection.is_none() {
            let at = book.at_ns[r];
            book.records[r].detection = Some(Detection::Exit);
            book.records[r].detected_after_s = Some(now.saturating_sub(at) as f64 * 1e-9);
        }
        let _ = ipc.cleanup_dead_nodes();
        let lived_s = now.saturating_sub(p.started_ns) as f64 * 1e-9;
        match policy.on_death(&mut p.history, run_s(now), lived_s) {
            RestartDecision::After(backoff_s) => {
                let at = now + (backoff_s * 1e9) as u64;
                p.retire();
                if at + 1_000_000_000 < run_end_ns {
                    p.restart_at_ns = Some(at);
                } else {
                    // Too close to the end to come back: the run ends without it.
                    p.done = true;
                    p.exit = Some(Exited::Gone);
                }
            }
            RestartDecision::GiveUp { restarts } => {
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: format!(
                        "died again after {restarts} restarts within {} s; not restarting",
                        policy.window_s
                    ),
                });
            }
        }
    }
    // Restarts due: the process joins the run already flying.
    for p in procs.iter_mut() {
        if p.restart_at_ns.is_some_and(|t| now >= t) && !stopping {
            p.restart_at_ns = None;
            p.spawn(exe, &["--join-at-ns".to_string(), t0.to_string()])?;
            book.restarts += 1;
        }
    }
    Ok(())
}

/// Follows the fault in progress: when its process is back, notes the rejoin; tracks every
/// process's fail-safe; and closes the fault once the formation has re-formed (every wingman
/// within [`REFORMED_ERROR_M`] of its slot, no process in its fail-safe) or the recovery limit
/// has passed.
fn note_recovery(
    scenario: &Scenario,
    procs: &[Proc],
    book: &mut FaultBook,
    states: &[Vec<VehicleState>],
    period_s: f64,
    now: u64,
    t0: u64,
) {
    let Some((r, target)) = book.active else {
        return;
    };
    let at_ns = book.at_ns[r];
    let since = |t: u64| t.saturating_sub(at_ns) as f64 * 1e-9;
    let p = &procs[target];
    if book.records[r].rejoined_after_s.is_none()
        && p.ready
        && p.exit.is_none()
        && p.started_ns > at_ns
    {
        book.records[r].rejoined_after_s = Some(since(p.ready_ns.unwrap_or(now)));
    }
    for (i, q) in procs.iter().enumerate() {
        // A spell that began after the fault (or just before it: the same outage) is the fault's.
        let Some((entered, left)) = book.failsafe[i] else {
            continue;
        };
        if entered + 50_000_000 < at_ns {
            continue;
        }
        let name = q.incarnation_name();
        let entered_after_s = since(entered.max(at_ns));
        let duration_s = since(left.unwrap_or(now)) - entered_after_s;
        let spells = &mut book.records[r].failsafe;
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
    let back = book.records[r].rejoined_after_s.is_some();
    let calm = book
        .failsafe
        .iter()
        .all(|s| s.is_none_or(|(_, left)| left.is_some()));
    let reformed = states.last().is_some_and(|row| {
        let t = (states.len() - 1) as f64 * period_s;
        crate::metrics::formation_error_max_m(scenario, row, t) <= REFORMED_ERROR_M
    });
    if back && calm && reformed {
        book.records[r].recovered_after_s = Some(since(now));
    }
    if back && calm && reformed || since(now) > RECOVERY_LIMIT_S {
        book.active = None;
        book.window_end_ns = now + (FAULT_WINDOW_TAIL_S * 1e9) as u64;
        let end_s = now.saturating_sub(t0) as f64 * 1e-9;
        if let Some(planner) = book.planner.as_mut() {
            book.next = planner.next(Some(end_s), book.candidates.len());
        }
    }
}

/// Reads every process's status and statistics, and notices exits; returns the processes that
/// died (exited before finishing their loop) since the last call.
fn poll_processes(
    procs: &mut [Proc],
    book: &mut FaultBook,
    recorder: &mut dyn Recorder,
) -> Result<Vec<usize>, StackError> {
    let now = monotonic_ns();
    let mut died = Vec::new();
    for (i, p) in procs.iter_mut().enumerate() {
        while let Some(s) = p.status.take()? {
            match s.state() {
                Ok(ProcessState::Ready) => {
                    p.ready = true;
                    p.ready_ns = Some(now);
                    p.pid.get_or_insert(s.pid);
                }
                Ok(ProcessState::Done) => p.done = true,
                Ok(ProcessState::Failed) => {
                    return Err(StackError::Process {
                        name: p.name.clone(),
                        detail: "reported a failure (see its message above)".into(),
                    });
                }
                Err(_) => {}
            }
        }
        while let Some(s) = p.stats.take()? {
            if s.kind == p.kind as u32 && s.instance == p.instance {
                p.heartbeat_ns = Some(now);
                p.last_stats = Some(s);
                book.failsafe[i] = (s.failsafe_entered_ns != 0).then_some((
                    s.failsafe_entered_ns,
                    (s.failsafe_left_ns != 0).then_some(s.failsafe_left_ns),
                ));
                if s.is_final == 1 {
                    p.final_stats = Some(s);
                }
                if recorder.enabled() {
                    recorder.loop_stats(&p.incarnation_name(), &s);
                }
            }
        }
        let seen = p.exit.is_some();
        // Died: ended before finishing its loop, or ended badly.
        let died_now = match p.check_exit() {
            Some(Exited::Status(status)) => !p.done || !status.success(),
            Some(Exited::Gone) => !p.done,
            None => false,
        };
        if died_now && !seen {
            died.push(i);
        }
        if p.exit.is_some() {
            book.failsafe[i] = None;
        }
    }
    Ok(died)
}

/// The deadline table of a stack run: one row per process loop, then the end-to-end latencies
/// and the sample accounting.
pub fn loops_table(stats: &StackStats, report: &crate::report::Report) -> String {
    let us = |ns: u64| ns as f64 / 1e3;
    let mut out = String::from(
        "loop                        period   cycles  misses skipped    late  exec p50/p99/max (us)        jitter p99 (us) fail-safe\n",
    );
    for (name, s) in &stats.loops {
        out.push_str(&format!(
            "{:<26} {:>5.0} ms {:>8} {:>7} {:>7} {:>7}  {:>8.1} {:>8.1} {:>9.1}  {:>10.1} {:>9}\n",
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
pub fn faults_table(faults: &[FaultRecord]) -> String {
    if faults.is_empty() {
        return String::new();
    }
    let secs = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |s| format!("{s:.3}"));
    let mut out = String::from(
        "fault                    process                 at (s) detected rejoined recovered  fail-safe: process entered/for (s)\n",
    );
    for f in faults {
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
