//! The launcher of the multi-process stack: it starts sim_proc, one autopilot_proc per aircraft
//! and the MPC (one mpc_proc, or one per aircraft decentralized) under a fresh iceoryx2
//! namespace, waits until each reports ready, starts them, records every state and MPC cycle
//! they publish, and at the end (the run's end, a failure, Ctrl-C or SIGTERM) stops them, reaps
//! them and removes the run's iceoryx2 files. The recording goes through the same metrics and
//! report code as the in-process run.
//!
//! The processes are this same executable started under another name (`argv[0]` `sim_proc`,
//! `autopilot_proc`, `mpc_proc`; see `main.rs`), so `cargo run` needs to build nothing else and
//! `ps` shows each by name; the workspace also builds them as their own binaries for running by
//! hand.

mod fault_book;
mod host_part;
mod hosts;
mod procs;
mod recording;
mod supervise;
mod tables;

pub use host_part::{HostError, HostOutcome, check_host, run_host};
pub use hosts::{CutDone, HostTraffic, HostsSpec, LinkCut, Placement, RunPlan, host_namespace};
pub use tables::{faults_table, hosts_table, loops_table};

use crate::faults::{FaultLog, FaultSpec, RestartPolicy};
use crate::progress::RunProgress;
use crate::recorder::Recorder;
use crate::recording::Recording;
use crate::soak::ResourceReport;
use fault_book::Restarter;
use procs::{Exited, Proc, reap};
use recording::Inboxes;
use runtime::executor::WakeBy;
use runtime::ipc::{Outbox, RunIpc, remove_run_files};
use runtime::process::{ArchitectureArg, ClockArg, ModeArg, arg_name, now, untraced_stamp};
use runtime::transport::TransportError;
use shared::samples::{ControlCode, ControlSample, IpcCounts, LoopKind, LoopStatsSample};
use shared::scenario::{MpcMode, PerProcess, Scenario};
use shared::topic::Topic;
use std::sync::atomic::Ordering;
use std::time::Duration;
use supervise::Supervisor;
use thiserror::Error;

/// Why a stack run failed.
#[derive(Debug, Error)]
pub enum StackError {
    /// IPC failed.
    #[error(transparent)]
    Ipc(#[from] TransportError),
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
    /// The hosts (namespaces, bridges) could not be set up.
    #[error("hosts: {0}")]
    Hosts(String),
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
    /// What wakes the realtime loops (`--wake`).
    pub wake: WakeBy,
    /// How the autopilots run as processes (`--autopilots`).
    pub autopilots: Autopilots,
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
    /// Spread the run over hosts: on this machine a network namespace for the world (the sim)
    /// and one per aircraft (its autopilot and MPC), bridged over zenoh (root only), or the
    /// machines of a deployment file.
    pub hosts: Option<HostsSpec>,
}

/// How the autopilots run as processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Autopilots {
    /// One `autopilot_proc` per aircraft (as on the aircraft's own computer).
    #[default]
    PerAircraft,
    /// One `autopilot_proc` serving every aircraft in turn: one poller instead of one per
    /// aircraft, for a machine with fewer cores than loops.
    OneProcess,
}

/// Runs the stack process this executable was started as, if its name (`argv[0]`) is one:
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
        Some("bridge_proc") => Some(bridge::process::process_main()),
        _ => None,
    }
}

/// The final loop statistics of every process of a stack run.
#[derive(Debug, Clone)]
pub struct StackStats {
    /// One per process incarnation: its name and its last LoopStats sample (a restarted
    /// process's earlier incarnations are named with their number and `died`).
    pub loops: Vec<(String, LoopStatsSample)>,
    /// Every fault (injected, or a death or hang the launcher noticed): the newest in full,
    /// all of them tallied.
    pub faults: FaultLog,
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
    /// Over several hosts: what each host's bridge carried over zenoh.
    pub hosts: Vec<HostTraffic>,
    /// Over several hosts: the link cuts made, with when each went down and came back.
    pub cuts: Vec<CutDone>,
    /// The run's start (its first release), on CLOCK_MONOTONIC.
    pub started: shared::time::MonoTime,
}

use crate::signals::interrupted;

/// A fresh run namespace, `formation_<pid>_<6 digits of the clock>`: at most 24 characters
/// with a 7-digit pid (Linux allows pids up to 4194304). iceoryx2's socket paths, which hold
/// it, must stay under the 108 bytes of a Unix socket address: 27 characters already failed.
fn unique_namespace() -> String {
    format!(
        "formation_{}_{}",
        std::process::id(),
        now().nanos() % 1_000_000
    )
}

impl StackSpec {
    /// The command line every process gets, reading `scenario` on iceoryx2 run `namespace`.
    fn args(&self, scenario: &str, namespace: &str) -> Vec<String> {
        let mut a = vec![
            "--scenario".to_string(),
            scenario.to_string(),
            "--namespace".into(),
            namespace.into(),
            "--clock".into(),
            arg_name(self.clock),
            "--duration".into(),
            format!("{}", self.duration_s),
            "--timeout".into(),
            format!("{}", self.timeout_s),
        ];
        if self.clock == ClockArg::Realtime {
            a.extend(["--wake".into(), arg_name(self.wake)]);
        }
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
    runtime::outln!("namespace {namespace} (`formation top {namespace}` watches the run)");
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
    let mut hosts = match &spec.hosts {
        Some(h) => Some(
            hosts::Hosts::create(h, &namespace, scenario.vehicles.len(), spec.timeout_s)
                .map_err(|e| StackError::Hosts(e.to_string()))?,
        ),
        None => None,
    };
    let result = fly(
        scenario,
        spec,
        &namespace,
        hosts.as_mut(),
        on_progress,
        recorder,
    );
    let traffic = hosts.as_mut().map(|h| h.stop()).unwrap_or_default();
    let cuts = hosts
        .as_ref()
        .and_then(|h| h.cuts.lock().ok().map(|c| c.clone()))
        .unwrap_or_default();
    // Whatever happened, leave no iceoryx2 file behind (every process has been reaped by now),
    // on any host of this machine, nor any namespace or link.
    let namespaces: Vec<String> = std::iter::once(namespace.clone())
        .chain(hosts.iter().flat_map(|h| h.host_namespaces()))
        .collect();
    let mut cleaned = Ok(0);
    for ns in &namespaces {
        let c = remove_run_files(ns);
        if cleaned.is_ok() {
            cleaned = c;
        }
    }
    drop(hosts);
    let (recording, mut stats) = result?;
    cleaned?;
    stats.files_left = namespaces
        .iter()
        .flat_map(|ns| runtime::ipc::run_files(ns))
        .chain(bridge::netns::left_behind(std::process::id()))
        .collect();
    stats.hosts = traffic;
    stats.cuts = cuts;
    Ok((recording, stats))
}

/// One process the launcher starts: what it runs as and its own arguments.
struct Planned {
    /// argv[0]: `sim_proc`, `autopilot_proc` or `mpc_proc`.
    argv0: &'static str,
    kind: LoopKind,
    instance: u32,
    /// Its own arguments (`--vehicle i`), before the run's common ones.
    own: Vec<String>,
}

impl Planned {
    /// One process of its kind goes by its name, one of several adds its aircraft
    /// (`autopilot_proc 1`, `autopilot_proc 0,1,2`).
    fn name(&self) -> String {
        match self.own.get(1) {
            None => self.argv0.to_string(),
            Some(vehicles) => format!("{} {vehicles}", self.argv0),
        }
    }
}

/// Who runs: the sim, the autopilots (one process per aircraft, or one for all), and the MPC
/// (one, or one per aircraft).
fn plan_processes(scenario: &Scenario, autopilots: Autopilots) -> Vec<Planned> {
    let n = scenario.vehicles.len() as u32;
    let vehicle = |i: u32| vec!["--vehicle".to_string(), i.to_string()];
    let mut plan = vec![Planned {
        argv0: "sim_proc",
        kind: LoopKind::Sim,
        instance: 0,
        own: Vec::new(),
    }];
    match autopilots {
        Autopilots::PerAircraft => plan.extend((0..n).map(|i| Planned {
            argv0: "autopilot_proc",
            kind: LoopKind::Autopilot,
            instance: i,
            own: vehicle(i),
        })),
        Autopilots::OneProcess => {
            let all: Vec<String> = (0..n).map(|i| i.to_string()).collect();
            plan.push(Planned {
                argv0: "autopilot_proc",
                kind: LoopKind::Autopilot,
                instance: 0,
                own: vec!["--vehicle".to_string(), all.join(",")],
            });
        }
    }
    match scenario.mpc.mode {
        MpcMode::Centralized => plan.push(Planned {
            argv0: "mpc_proc",
            kind: LoopKind::Mpc,
            instance: 0,
            own: Vec::new(),
        }),
        MpcMode::Decentralized => plan.extend((0..n).map(|i| Planned {
            argv0: "mpc_proc",
            kind: LoopKind::Mpc,
            instance: i,
            own: vehicle(i),
        })),
    }
    plan
}

/// The launcher's subscriptions to what it records and counts.
fn open_inboxes(
    ipc: &RunIpc,
    scenario: &Scenario,
    plan: &[Planned],
) -> Result<Inboxes, TransportError> {
    let vehicles = || 0..scenario.vehicles.len() as u32;
    Ok(Inboxes {
        // The recorder polls, in both clocks (its passes are timed, `supervise::Supervisor::
        // pass`): a listener would cost the sim one notification per state it publishes.
        // With sensors the controllers read estimates; the recording is of the truth.
        states: vehicles()
            .map(|i| match scenario.sensors {
                Some(_) => ipc.subscriber(Topic::truth(i), false),
                None => ipc.subscriber(Topic::state(i), false),
            })
            .collect::<Result<_, _>>()?,
        estimates: vehicles()
            .filter(|_| scenario.sensors.is_some())
            .map(|i| ipc.subscriber(Topic::state(i), false))
            .collect::<Result<_, _>>()?,
        cycles: plan
            .iter()
            .filter(|p| p.kind == LoopKind::Mpc)
            .map(|p| ipc.subscriber(Topic::mpc_cycles(p.instance), false))
            .collect::<Result<_, _>>()?,
        actuators: vehicles()
            .map(|i| ipc.subscriber(Topic::actuator(i), false))
            .collect::<Result<_, _>>()?,
        guidance: vehicles()
            .map(|i| ipc.subscriber(Topic::guidance(i), false))
            .collect::<Result<_, _>>()?,
        paths: vehicles()
            .map(|i| ipc.subscriber(Topic::path(i), false))
            .collect::<Result<_, _>>()?,
        checkpoints: vehicles()
            .map(|i| ipc.subscriber(Topic::checkpoint(i), false))
            .collect::<Result<_, _>>()?,
    })
}

/// The MPC's own arguments: the autopilot's altitude loop, handed to it as data (it links no
/// autopilot).
fn mpc_args(scenario: &Scenario) -> Result<[String; 2], StackError> {
    // The stack checks what the in-process run checks before its first step.
    crate::formation_run::check_airframes(scenario).map_err(|e| StackError::Design(Box::new(e)))?;
    let altitude_loop = crate::formation_run::altitude_loop_model(scenario)
        .map_err(|e| StackError::Design(Box::new(e)))?;
    Ok([
        "--altitude-loop".to_string(),
        format!(
            "{},{},{}",
            altitude_loop.natural_frequency_rps, altitude_loop.damping, altitude_loop.band_m
        ),
    ])
}

/// The command line of `planned`, reading scenario `scenario_arg` on iceoryx2 run
/// `namespace`; over hosts with the sim's wait for commands `actuator_window_us`.
fn process_args(
    planned: &Planned,
    spec: &StackSpec,
    (scenario_arg, namespace): (&str, &str),
    mpc_args: &[String; 2],
    actuator_window_us: Option<u64>,
) -> Vec<String> {
    let kind = planned.kind;
    planned
        .own
        .iter()
        .cloned()
        .chain(spec.args(scenario_arg, namespace))
        .chain(spec.rt_args(kind))
        .chain(mpc_args.iter().filter(|_| kind == LoopKind::Mpc).cloned())
        .chain(
            actuator_window_us
                .map(|w| ["--actuator-window-us".to_string(), w.to_string()])
                .into_iter()
                .flatten(),
        )
        .collect()
}

/// The plan every other host takes from the world: the scenario's text and the command lines
/// of the processes placed on them.
fn run_plan(
    plan: &[Planned],
    spec: &StackSpec,
    (mpc_args, window): (&[String; 2], Option<u64>),
    hosts: &hosts::Hosts,
) -> Result<RunPlan, StackError> {
    let (text, file) =
        shared::shipped::load_text(&spec.scenario).map_err(|e| StackError::Hosts(e.to_string()))?;
    Ok(RunPlan {
        version: env!("CARGO_PKG_VERSION").to_string(),
        deployment: hosts.deployment.to_toml(),
        scenario_file: file,
        scenario_text: text,
        processes: plan
            .iter()
            .filter_map(|p| {
                let host = hosts.remote_host_of(hosts::part_of(p.kind, p.instance))?;
                Some(hosts::RemoteProcess {
                    host,
                    name: p.name(),
                    argv0: p.argv0.to_string(),
                    args: process_args(
                        p,
                        spec,
                        (hosts::PLAN_SCENARIO, hosts::PLAN_NAMESPACE),
                        mpc_args,
                        window,
                    ),
                })
            })
            .collect(),
    })
}

/// Starts every planned process of this host (or, attaching, prints the command lines to
/// start them by hand); over hosts, those of other hosts are their hosts' to start, and are
/// followed through the bridges. On a failed start the processes already started are returned
/// with the error.
fn start_processes(
    plan: Vec<Planned>,
    ipc: &RunIpc,
    scenario: &Scenario,
    spec: &StackSpec,
    namespace: &str,
    exe: &std::path::Path,
    hosts: Option<&mut hosts::Hosts>,
) -> Result<(Vec<Proc>, Option<StackError>), StackError> {
    let mpc_args = mpc_args(scenario)?;
    let window = hosts.as_ref().map(|_| hosts::actuator_window_us(scenario));
    let run_plan = match &hosts {
        Some(h) => Some(run_plan(&plan, spec, (&mpc_args, window), h)?),
        None => None,
    };
    let mut procs: Vec<Proc> = Vec::with_capacity(plan.len());
    if spec.attach.is_some() {
        runtime::outln!("Waiting for these processes, started by hand, to report ready:");
    }
    for planned in plan {
        let kind = planned.kind;
        let args = process_args(
            &planned,
            spec,
            (&spec.scenario, namespace),
            &mpc_args,
            window,
        );
        let remote = hosts.as_ref().and_then(|h| {
            h.remote_host_of(hosts::part_of(kind, planned.instance))
                .map(|host| (host, std::sync::Arc::clone(&h.finished)))
        });
        let mut proc = Proc::new(
            planned.name(),
            (kind, planned.instance),
            (planned.argv0.to_string(), args),
            (
                ipc.subscriber(Topic::status(kind, planned.instance), true)?,
                ipc.subscriber(Topic::loop_stats(kind, planned.instance), false)?,
            ),
        );
        if spec.attach.is_some() {
            runtime::outln!("  {} {}", planned.argv0, proc.args.join(" "));
        }
        proc.remote = remote;
        // On this machine's world host: in its network namespace.
        proc.netns = hosts.as_ref().and_then(|h| h.netns.first().cloned());
        procs.push(proc);
    }
    // The other hosts start their processes once they have the plan: only now that every
    // status inbox is open, so that no process's word of being ready comes before it.
    if let (Some(h), Some(plan)) = (hosts, run_plan) {
        h.start(exe, namespace, &plan, spec.clock == ClockArg::Lockstep)
            .map_err(StackError::Hosts)?;
    }
    let mut started = Vec::with_capacity(procs.len());
    let mut procs = procs.into_iter();
    for mut proc in procs.by_ref() {
        if proc.remote.is_some() || spec.attach.is_some() {
            started.push(proc);
            continue;
        }
        match proc.spawn(exe, &[], None) {
            Ok(()) => started.push(proc),
            Err(e) => {
                started.push(proc);
                started.extend(procs);
                return Ok((started, Some(e)));
            }
        }
    }
    Ok((started, None))
}

fn fly(
    scenario: &Scenario,
    spec: &StackSpec,
    namespace: &str,
    mut hosts: Option<&mut hosts::Hosts>,
    on_progress: &mut dyn FnMut(&RunProgress),
    recorder: &mut dyn Recorder,
) -> Result<(Recording, StackStats), StackError> {
    let ipc = RunIpc::open(namespace, "launcher", scenario.vehicles.len())?;
    let mut control: Outbox<ControlSample> = ipc.publisher(Topic::control(), true)?;
    let plan = plan_processes(scenario, spec.autopilots);
    let mut inboxes = open_inboxes(&ipc, scenario, &plan)?;
    let exe = std::env::current_exe().map_err(|source| StackError::Spawn {
        name: "formation".into(),
        source,
    })?;
    let (mut procs, spawn_error) = start_processes(
        plan,
        &ipc,
        scenario,
        spec,
        namespace,
        &exe,
        hosts.as_deref_mut(),
    )?;
    // Restarts and faults are for the realtime stack the launcher started itself, on one host.
    let restart = spec
        .restart
        .as_ref()
        .filter(|_| spec.clock == ClockArg::Realtime && spec.attach.is_none() && hosts.is_none());
    // Over hosts on this machine, a realtime fault plan cuts links rather than processes.
    let links = match (&hosts, spec.clock) {
        (Some(h), ClockArg::Realtime) if spec.faults.is_some() => h.links(),
        _ => Vec::new(),
    };
    let cuts = spec.hosts.as_ref().zip(hosts.as_deref());
    let mut on_start = |t0: shared::time::MonoTime| {
        if let Some((spec, h)) = cuts {
            h.schedule_cuts(spec, t0);
        }
    };
    let outcome = match spawn_error {
        Some(e) => Err(e),
        None => Supervisor {
            scenario,
            spec,
            procs: &mut procs,
            control: &mut control,
            inboxes: &mut inboxes,
            restarter: restart.map(|policy| Restarter {
                policy,
                ipc: &ipc,
                exe: &exe,
                hang_ns: (runtime::process::HANG_AFTER_S * 1e9) as u64,
            }),
            links,
            on_progress,
            recorder,
            on_start: &mut on_start,
        }
        .run(),
    };
    if outcome.is_err() {
        let _ = send_control(&mut control, ControlCode::Stop, 0);
    }
    reap(&mut procs, Duration::from_secs(10));
    let (recording, loops) = outcome?;
    for p in &procs {
        match p.exit {
            Some(Exited::Status(s)) if s.success() => {}
            Some(Exited::Gone | Exited::Remote(0)) => {}
            Some(Exited::Remote(code)) => {
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: format!("its host finished with code {code} (see its messages)"),
                });
            }
            Some(Exited::Status(s)) => {
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: format!("exited with {s}"),
                });
            }
            None => {
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: match &p.remote {
                        Some((host, _)) => format!("its host {host} did not say it finished"),
                        None => "did not exit and was killed".into(),
                    },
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
) -> Result<(), TransportError> {
    control.publish(ControlSample {
        stamp: untraced_stamp(control.published(), shared::SimTime::ZERO),
        code: code as u32,
        reserved: 0,
        value,
    })
}
