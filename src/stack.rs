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

use crate::formation_run::{MpcCycle, Recording};
use hdrhistogram::Histogram;
use mpc_proc::SolveRecord;
use shared::VehicleState;
use shared::ipc::{Checked, IpcError, Outbox, RunIpc, Topic, remove_run_files, traffic};
use shared::process::{ArchitectureArg, ClockArg, ModeArg, arg_name, monotonic_ns, untraced_stamp};
use shared::samples::{
    ActuatorSample, ControlCode, ControlSample, GuidanceSample, IpcCounts, LoopKind,
    LoopStatsSample, MpcCycleSample, PredictedPathSample, ProcessState, StatusSample,
    VehicleStateSample,
};
use shared::scenario::{MpcMode, PerProcess, Scenario};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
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
    /// Takes every queued command and plan (counted by their subscribers); true if any came.
    fn drain_commands(&mut self) -> Result<bool, IpcError> {
        let mut any = false;
        for inbox in &mut self.actuators {
            while inbox.take()?.is_some() {
                any = true;
            }
        }
        for inbox in &mut self.guidance {
            while inbox.take()?.is_some() {
                any = true;
            }
        }
        for inbox in &mut self.paths {
            while inbox.take()?.is_some() {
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

/// One process of the run.
struct Proc {
    name: String,
    kind: LoopKind,
    instance: u32,
    /// None for a process started by hand (`--attach`): its pid comes with its status.
    child: Option<Child>,
    pid: Option<u32>,
    status: Checked<StatusSample>,
    stats: Checked<LoopStatsSample>,
    ready: bool,
    done: bool,
    final_stats: Option<LoopStatsSample>,
    exit: Option<Exited>,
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

    /// Ends the process at once.
    fn kill(&mut self) {
        match (&mut self.child, self.pid) {
            (Some(child), _) => {
                let _ = child.kill();
                let _ = child.wait();
            }
            (None, Some(pid)) => {
                // SAFETY: kill sends a signal to the pid the process reported; nothing in this
                // process is touched.
                unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
            }
            (None, None) => {}
        }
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
    /// One per process: its name and its last LoopStats sample.
    pub loops: Vec<(String, LoopStatsSample)>,
    /// The run was cut short by Ctrl-C or SIGTERM: the recording ends where it stopped.
    pub interrupted: bool,
    /// The launcher's own receiving, per sample kind ([`shared::samples::IPC_KINDS`] order).
    pub launcher_ipc: [IpcCounts; 4],
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// How far after the start command the first realtime release is (ns).
const START_MARGIN_NS: u64 = 200_000_000;

extern "C" fn on_signal(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Routes SIGINT and SIGTERM to a flag the launcher polls, so that it stops its processes and
/// cleans up instead of dying with them running.
fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe; sigaction is given
    // a zeroed, then filled, struct we own.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as *const () as usize;
        libc::sigemptyset(&mut action.sa_mask);
        for signal in [libc::SIGINT, libc::SIGTERM] {
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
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
pub fn run(scenario: &Scenario, spec: &StackSpec) -> Result<(Recording, StackStats), StackError> {
    install_signal_handlers();
    INTERRUPTED.store(false, Ordering::SeqCst);
    let namespace = spec.attach.clone().unwrap_or_else(unique_namespace);
    // --rt: CPUs kept out of deep idle for the run (released when the file closes).
    let _awake = if spec.rt {
        match shared::process::hold_cpus_awake() {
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
    let result = fly(scenario, spec, &namespace);
    // Whatever happened, leave no iceoryx2 file behind (every process has been reaped by now).
    let cleaned = remove_run_files(&namespace);
    let out = result?;
    cleaned?;
    Ok(out)
}

fn fly(
    scenario: &Scenario,
    spec: &StackSpec,
    namespace: &str,
) -> Result<(Recording, StackStats), StackError> {
    let n = scenario.vehicles.len();
    let ipc = RunIpc::open(namespace, "launcher", n)?;
    let mut control: Outbox<ControlSample> = ipc.publisher(Topic::Control, true)?;
    let mpc_instances: Vec<Option<u32>> = match scenario.mpc.mode {
        MpcMode::Centralized => vec![None],
        MpcMode::Decentralized => (0..n as u32).map(Some).collect(),
    };
    let per_vehicle = |topic: fn(u32) -> Topic| (0..n as u32).map(topic);
    let mut inboxes = Inboxes {
        // The recorder sleeps on aircraft 0's states in lockstep (its flow control) and polls
        // in realtime: a listener costs the sim one notification per state it publishes.
        states: per_vehicle(Topic::State)
            .map(|t| ipc.subscriber(t, t == Topic::State(0) && spec.clock == ClockArg::Lockstep))
            .collect::<Result<_, _>>()?,
        cycles: mpc_instances
            .iter()
            .map(|v| ipc.subscriber(Topic::MpcCycles(v.unwrap_or(0)), false))
            .collect::<Result<_, _>>()?,
        actuators: per_vehicle(Topic::Actuator)
            .map(|t| ipc.subscriber(t, false))
            .collect::<Result<_, _>>()?,
        guidance: per_vehicle(Topic::Guidance)
            .map(|t| ipc.subscriber(t, false))
            .collect::<Result<_, _>>()?,
        paths: per_vehicle(Topic::Path)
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
        let status = ipc.subscriber(Topic::Status(kind, instance), true)?;
        let stats = ipc.subscriber(Topic::LoopStats(kind, instance), false)?;
        let args: Vec<String> = extra
            .iter()
            .chain(&common)
            .cloned()
            .chain(spec.rt_args(kind))
            .collect();
        let proc = |child: Option<Child>| Proc {
            name: name.clone(),
            kind,
            instance,
            pid: child.as_ref().map(Child::id),
            child,
            status,
            stats,
            ready: false,
            done: false,
            final_stats: None,
            exit: None,
        };
        if spec.attach.is_some() {
            println!("  {argv0} {}", args.join(" "));
            procs.push(proc(None));
            continue;
        }
        match Command::new(&exe)
            .arg0(&argv0)
            .args(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
        {
            Ok(child) => procs.push(proc(Some(child))),
            Err(source) => {
                spawn_error = Some(StackError::Spawn { name, source });
                break;
            }
        }
    }
    let outcome = match spawn_error {
        Some(e) => Err(e),
        None => supervise(scenario, spec, &mut procs, &mut control, &mut inboxes),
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

fn supervise(
    scenario: &Scenario,
    spec: &StackSpec,
    procs: &mut [Proc],
    control: &mut Outbox<ControlSample>,
    inboxes: &mut Inboxes,
) -> Result<(Recording, StackStats), StackError> {
    let n = scenario.vehicles.len();
    let timeout_ns = (spec.timeout_s * 1e9) as u64;
    let period_s = scenario.rates.autopilot_period_s;
    let ticks = (spec.duration_s / period_s).round() as usize;

    // Ready (processes started by hand get longer: someone is typing their command lines).
    let ready_timeout_ns = match spec.attach {
        Some(_) => (ATTACH_READY_TIMEOUT_S * 1e9) as u64,
        None => timeout_ns,
    };
    let began = monotonic_ns();
    while procs.iter().any(|p| !p.ready) {
        poll_processes(procs)?;
        if INTERRUPTED.load(Ordering::SeqCst) {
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
    send_control(control, ControlCode::Start, first_release)?;
    {
        use std::io::Write;
        let names: Vec<&str> = procs.iter().map(|p| p.name.as_str()).collect();
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "started: {}", names.join(", "));
        let _ = out.flush();
    }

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
        let finishing = procs.iter().all(|p| p.exit.is_some());
        // Ctrl-C or SIGTERM: ask every process to stop, and go on recording until they have.
        if INTERRUPTED.load(Ordering::SeqCst) && !stop_sent {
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
        progressed |= inboxes.drain_commands()?;
        for inbox in inboxes.cycles.iter_mut() {
            while let Some(c) = inbox.take()? {
                cycles.entry(c.stamp.seq).or_default().push(c);
                progressed = true;
            }
        }
        poll_processes(procs)?;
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
    poll_processes(procs)?;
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
    for inbox in inboxes.states.iter() {
        let c = inbox.counts();
        if c.lost > 0 || c.dropped_invalid > 0 {
            return Err(StackError::Lost(format!(
                "{:?}: {} lost, {} invalid",
                inbox.topic(),
                c.lost,
                c.dropped_invalid
            )));
        }
    }
    let recorded_ticks = states.len() as u64;
    let mpc_cycles = cycles
        .into_values()
        .filter(|parts| parts[0].stamp.source_seq < recorded_ticks)
        .map(|mut parts| {
            parts.sort_by_key(|c| c.instance);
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
    let loops = procs
        .iter()
        .filter_map(|p| p.final_stats.map(|s| (p.name.clone(), s)))
        .collect();
    Ok((
        Recording {
            sample_period_s: period_s,
            states,
            mpc_cycles,
            vehicle_period_ns: Histogram::new_with_bounds(1, 60_000_000_000, 3)
                .expect("static histogram bounds are valid"),
        },
        StackStats {
            loops,
            interrupted,
            launcher_ipc: inboxes.traffic(),
        },
    ))
}

/// Reads every process's status and statistics, and notices exits.
fn poll_processes(procs: &mut [Proc]) -> Result<(), StackError> {
    for p in procs.iter_mut() {
        while let Some(s) = p.status.take()? {
            match s.state() {
                Ok(ProcessState::Ready) => {
                    p.ready = true;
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
            if s.kind == p.kind as u32 && s.instance == p.instance && s.is_final == 1 {
                p.final_stats = Some(s);
            }
        }
        let seen = p.exit.is_some();
        match p.check_exit() {
            Some(Exited::Status(status)) if !seen && !status.success() => {
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: format!("exited with {status}"),
                });
            }
            Some(Exited::Gone) if !seen && !p.done => {
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: "ended before finishing its loop".into(),
                });
            }
            _ => {}
        }
    }
    Ok(())
}

/// The deadline table of a stack run: one row per process loop, then the end-to-end latencies
/// and the sample accounting.
pub fn loops_table(stats: &StackStats, report: &crate::report::Report) -> String {
    let us = |ns: u64| ns as f64 / 1e3;
    let mut out = String::from(
        "loop              period   cycles  misses skipped    late  exec p50/p99/max (us)        jitter p99 (us)\n",
    );
    for (name, s) in &stats.loops {
        out.push_str(&format!(
            "{:<16} {:>5.0} ms {:>8} {:>7} {:>7} {:>7}  {:>8.1} {:>8.1} {:>9.1}  {:>10.1}\n",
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
