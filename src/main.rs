//! `formation`: the command line of the formation-flight stack.

use aircraft_model::{TrimRequest, trim};
use clap::{Parser, Subcommand};
use formation::demo::{self, Experiment};
use formation::faults::{FaultKind, FaultSpec, RestartPolicy, Target};
use formation::progress::{ProgressDisplay, ProgressMode};
use formation::runlog::{NoRecorder, Recorder, RunEnd, RunInfo, RunLog};
use formation::stack::{self, Autopilots, StackSpec};
use formation::trim_report::TrimReport;
use formation::{formation_run, metrics, plots, report, scenario_files, soak};
use runtime::executor::WakeBy;
use runtime::process::{ArchitectureArg, ClockArg, ModeArg, error_line};
use shared::AircraftParams;
use shared::scenario::PerProcess;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "formation",
    version,
    about = "Formation-flight MPC on a real-time stack"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Fly a scenario with the formation MPC (the default command, with the `triangle` scenario).
    Run {
        /// A shipped scenario's name (`formation scenarios` lists them) or a scenario file.
        scenario: Option<String>,
        /// Step sim, autopilot and MPC in this one process on simulated time instead (the
        /// reference the process stack is checked against).
        #[arg(long, conflicts_with = "clock")]
        inprocess: bool,
        /// The clock of the process stack (sim_proc, autopilot_proc and mpc_proc as separate
        /// processes over iceoryx2): realtime (default) or lockstep (the sim is the clock
        /// master, as fast as the processes compute).
        #[arg(long, value_enum)]
        clock: Option<ClockArg>,
        /// Simulated seconds to fly (default: the scenario's duration).
        #[arg(long)]
        duration: Option<f64>,
        #[command(flatten)]
        outputs: OutputArgs,
        /// Real-time setup of every process: SCHED_FIFO (see --priorities), mlockall, a
        /// pre-faulted stack. Without the privilege each process warns once and goes on.
        #[arg(long, conflicts_with = "inprocess")]
        rt: bool,
        /// What wakes a realtime loop on the 200 Hz path: `poll`, a timed sleep until just before
        /// its release or input is due, then a poll (the sim and the autopilots); `sim-polls`,
        /// the sim so and the autopilots on their state's event; `event`, both on events.
        #[arg(
            long,
            value_enum,
            default_value = "event",
            conflicts_with = "inprocess"
        )]
        wake: WakeBy,
        /// How the autopilots run: `per-aircraft`, a process each; `one-process`, one process
        /// serving every aircraft in turn (one poller where cores are few).
        #[arg(
            long,
            value_enum,
            default_value = "per-aircraft",
            conflicts_with = "inprocess"
        )]
        autopilots: Autopilots,
        /// SCHED_FIFO priorities with --rt: sim,autopilot,mpc (default: the scenario's
        /// [realtime] priorities, 70,80,60 unless it says otherwise; a polling --wake needs the
        /// sim above the autopilots).
        #[arg(long, value_delimiter = ',')]
        priorities: Option<Vec<i32>>,
        /// Pin the processes to CPUs: sim,autopilot,mpc, e.g. 0,1,1 (default: the scenario's
        /// [realtime] pin, if any).
        #[arg(long, value_delimiter = ',', conflicts_with = "inprocess")]
        pin: Option<Vec<usize>>,
        /// Start no process: print the command lines of sim_proc, autopilot_proc and mpc_proc
        /// for this namespace, wait (up to 10 min) for them to be started by hand and report
        /// ready, then run and record them as usual.
        #[arg(long, value_name = "NAMESPACE", conflicts_with = "inprocess")]
        attach: Option<String>,
        /// Override the scenario's MPC mode.
        #[arg(long, value_enum)]
        mode: Option<ModeArg>,
        /// Override the scenario's formation architecture.
        #[arg(long, value_enum)]
        architecture: Option<ArchitectureArg>,
        /// Run in this iceoryx2 namespace instead of a fresh one (for injecting samples into
        /// the live run from another process, as the tests do).
        #[arg(long, conflicts_with_all = ["inprocess", "attach"])]
        namespace: Option<String>,
        /// Spread the processes over hosts on this machine (root only): `per-aircraft` makes a
        /// network namespace for the world (the sim) and one for each aircraft (its autopilot
        /// and MPC, decentralized), joined by veth links, the samples between them over zenoh.
        #[arg(long, value_enum, conflicts_with_all = ["inprocess", "attach", "namespace"])]
        hosts: Option<HostsArg>,
        /// Run as the world host of a deployment over several machines (the sim and the
        /// launcher here; every other host started with `formation host NAME --deploy FILE`).
        #[arg(
            long,
            value_name = "FILE",
            conflicts_with_all = ["inprocess", "attach", "namespace", "hosts"]
        )]
        deploy: Option<std::path::PathBuf>,
        /// With --hosts: take aircraft A's host off the network at T seconds after the start
        /// for D seconds (`A@T+D`, e.g. `1@30+2`); may be given several times.
        #[arg(long, value_name = "A@T+D", requires = "hosts")]
        cut: Vec<String>,
    },
    /// Fly the process stack in real time for a long time, lap after lap of a closed route,
    /// watching the invariants: no collision, no sample lost outside fault windows, memory and
    /// descriptors flat, no file left; with --faults, kill and hang processes at random (over
    /// --hosts, cut aircraft hosts' links) and check that the stack recovers. Exit status 0 only
    /// if every invariant held.
    Soak {
        /// A shipped scenario's name or a scenario file with a closed route (default: circuit).
        scenario: Option<String>,
        /// Seconds to fly (wall and simulated: the soak runs in real time).
        #[arg(long)]
        duration: f64,
        /// Inject faults: SIGKILL or SIGSTOP a randomly chosen process at random times (over
        /// --hosts: cut a randomly chosen aircraft host's link).
        #[arg(long)]
        faults: bool,
        /// Seed of the fault plan (which target, which fault, when).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// What --faults may hit: kinds of process (default sim,autopilot,mpc), or over --hosts
        /// the aircraft hosts' links (`link`, the default there: the launcher restarts no
        /// process on another host).
        #[arg(long, value_enum, value_delimiter = ',')]
        targets: Option<Vec<Target>>,
        /// The faults --faults injects.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "kill,hang")]
        fault_kinds: Vec<FaultKind>,
        /// Mean seconds from one fault's recovery to the next fault.
        #[arg(long, default_value_t = 20.0)]
        fault_gap: f64,
        /// Seconds of warm-up before memory and descriptors are watched and faults begin
        /// (default: a quarter of the duration, at most 20).
        #[arg(long)]
        warmup: Option<f64>,
        #[command(flatten)]
        outputs: OutputArgs,
        /// Real-time setup of every process (as for `run`).
        #[arg(long)]
        rt: bool,
        /// Override the scenario's MPC mode.
        #[arg(long, value_enum)]
        mode: Option<ModeArg>,
        /// Spread the processes over hosts on this machine, as for `run` (root only; needs the
        /// decentralized mode).
        #[arg(long, value_enum)]
        hosts: Option<HostsArg>,
    },
    /// Validate a scenario and print what it describes (aircraft, formation, route, obstacles,
    /// wind, rates, MPC sizes) without flying it. Exit status 2 if it is not valid.
    Check {
        /// A scenario file, or a shipped scenario's name.
        scenario: String,
    },
    /// List the shipped scenarios (each usable by name in place of a file).
    Scenarios,
    /// Fly a scenario decentralized in process over a grid of link models between the
    /// aircraft, latency by loss, and print what the formation did at each point (collisions,
    /// smallest separation, formation error) as a markdown table. Exit status 1 if any point
    /// had a collision.
    Sweep {
        /// A shipped scenario's name or a scenario file (default: triangle).
        scenario: Option<String>,
        /// The latencies (ms).
        #[arg(long, value_delimiter = ',', default_value = "0,100,200,500")]
        latency_ms: Vec<f64>,
        /// The independent losses (%).
        #[arg(long, value_delimiter = ',', default_value = "0,10,30")]
        loss_pct: Vec<f64>,
        /// The losses in Gilbert-Elliott bursts (%: the long-run share; each bad spell four
        /// plans, 0.4 s, on average); none with an empty list.
        #[arg(long, value_delimiter = ',', default_value = "30")]
        burst_pct: Vec<f64>,
        /// The jitter on top of each latency (ms).
        #[arg(long, default_value_t = 20.0)]
        jitter_ms: f64,
        /// The link model's seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write the points as JSON here.
        #[arg(long)]
        report: Option<std::path::PathBuf>,
        /// Draw the sweep (sweep.png, sweep.svg) into this directory.
        #[arg(long, value_name = "DIR")]
        plot: Option<std::path::PathBuf>,
    },
    /// Watch a running stack: every process's deadline accounting, misses, late inputs,
    /// latencies and fail-safe, and the samples published per second, from the loops'
    /// heartbeats. Without a namespace, list this user's running runs.
    Top {
        /// The run's namespace (a run prints it; `formation top` lists them).
        namespace: Option<String>,
        /// Print one plain snapshot and exit, instead of the live screen: for scripts.
        #[arg(long)]
        once: bool,
    },
    /// Make a run's report again from its log (`--log FILE.mcap`): the summary, the deadline
    /// table of a stack run, and with --report the JSON report.
    Report {
        /// The log.
        log: std::path::PathBuf,
        /// Write the JSON report here.
        #[arg(long)]
        report: Option<std::path::PathBuf>,
        /// Draw the run's figures from the log into this directory (as `run --plot` does).
        #[arg(long, value_name = "DIR")]
        plot: Option<std::path::PathBuf>,
    },
    /// Run one aircraft host's part of a deployment over several machines: wait for the other
    /// hosts and the world's plan, run the processes the deployment puts here until the world
    /// stops them, and exit 0 if they all ended well.
    Host {
        /// The host's name in the deployment.
        name: String,
        /// The deployment file (the same on every host).
        #[arg(long, value_name = "FILE")]
        deploy: std::path::PathBuf,
        /// The iceoryx2 namespace of the host's processes (default `fh<pid>`).
        #[arg(long)]
        namespace: Option<String>,
    },
    /// Fly the autopilot flight demo: one aircraft through course, altitude and airspeed steps.
    Demo,
    /// Trim the Aerosonde for a straight or turning, level, climbing or descending flight.
    Trim {
        /// Airspeed (m/s).
        #[arg(long, allow_negative_numbers = true)]
        airspeed: f64,
        /// Flight-path angle (deg, positive climbing).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        gamma: f64,
        /// Turn radius (m): positive turns right, negative left; omit for straight flight.
        #[arg(long, allow_negative_numbers = true)]
        radius: Option<f64>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// What a run writes besides its summary (`run` and `soak`).
#[derive(Debug, Default, clap::Args)]
struct OutputArgs {
    /// Write the JSON report here.
    #[arg(long)]
    report: Option<std::path::PathBuf>,
    /// Write the run's figures (map, altitude, formation error, separation, MPC compute time,
    /// loop execution times) into this directory, as PNG and SVG.
    #[arg(long, value_name = "DIR")]
    plot: Option<std::path::PathBuf>,
    /// No progress display while the run goes on (by default a bar on a terminal, a line at
    /// every tenth of the run otherwise, on stderr).
    #[arg(long, short)]
    quiet: bool,
    /// Record every sample of the run in this MCAP file (opens in Foxglove; `formation report
    /// FILE` makes the report again from it).
    #[arg(long, value_name = "FILE.mcap")]
    log: Option<std::path::PathBuf>,
    /// Serve the run live to Foxglove (Open connection, Foxglove WebSocket) on this address
    /// (127.0.0.1:8765 if none; port 0 picks a free one): the log's channels, as it flies.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = formation::live::DEFAULT_ADDR)]
    live: Option<std::net::SocketAddr>,
    /// With --live: before flying, wait for a client to subscribe to one of its channels.
    #[arg(long, requires = "live")]
    live_wait: bool,
}

/// A user's mistake: one line on stderr, exit status 2.
fn usage_error(message: impl std::fmt::Display) -> ExitCode {
    eprintln!("formation: {message}");
    ExitCode::from(2)
}

/// Counts allocations, so that the stack's processes (this executable under other names) can
/// report their steady-state loops' allocations.
#[global_allocator]
static ALLOCATOR: runtime::alloc_count::CountingAllocator = runtime::alloc_count::CountingAllocator;

fn main() -> ExitCode {
    // The launcher starts the stack's processes as this executable under their own names.
    if let Some(code) = stack::run_as_named_process() {
        return code;
    }
    // A file-size limit (ulimit -f) then fails a write with EFBIG, which the log reports and
    // survives, instead of killing the launcher with SIGXFSZ mid-flight.
    // SAFETY: setting a signal to be ignored installs no handler; nothing else runs yet.
    let _ = unsafe {
        nix::sys::signal::signal(
            nix::sys::signal::Signal::SIGXFSZ,
            nix::sys::signal::SigHandler::SigIgn,
        )
    };
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => match e.kind() {
            clap::error::ErrorKind::DisplayHelp
            | clap::error::ErrorKind::DisplayVersion
            | clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => e.exit(),
            _ => {
                let rendered = e.to_string();
                let first = rendered.lines().next().unwrap_or("bad arguments");
                return usage_error(first.trim_start_matches("error: "));
            }
        },
    };
    let command = cli.command.unwrap_or(Command::Run {
        scenario: None,
        inprocess: false,
        clock: None,
        rt: false,
        wake: WakeBy::Event,
        autopilots: Autopilots::PerAircraft,
        priorities: None,
        pin: None,
        attach: None,
        duration: None,
        outputs: OutputArgs::default(),
        mode: None,
        architecture: None,
        namespace: None,
        hosts: None,
        deploy: None,
        cut: Vec::new(),
    });
    match command {
        Command::Run {
            scenario,
            inprocess,
            clock,
            rt,
            wake,
            autopilots,
            priorities,
            pin,
            attach,
            duration,
            outputs,
            mode,
            architecture,
            namespace,
            hosts,
            deploy,
            cut,
        } => run_scenario(
            scenario.as_deref().unwrap_or(scenario_files::DEFAULT),
            // The process stack on the realtime clock unless told otherwise.
            (!inprocess).then(|| clock.unwrap_or(ClockArg::Realtime)),
            StackSetup {
                rt,
                wake,
                autopilots,
                priorities,
                pin,
                attach,
                namespace,
                faults: None,
                warmup_s: None,
                soak: false,
                hosts,
                deploy,
                cuts: cut,
            },
            duration,
            &outputs,
            mode,
            architecture,
        ),
        Command::Soak {
            scenario,
            duration,
            faults,
            seed,
            targets,
            fault_kinds,
            fault_gap,
            warmup,
            outputs,
            rt,
            mode,
            hosts,
        } => {
            let targets = match soak_targets(targets, hosts.is_some()) {
                Ok(t) => t,
                Err(e) => return usage_error(e),
            };
            if !duration.is_finite() || duration <= 0.0 {
                return usage_error(format!(
                    "--duration must be a positive number of seconds, got {duration}"
                ));
            }
            let warmup_s = warmup.unwrap_or((duration / 4.0).min(20.0));
            if !warmup_s.is_finite() || warmup_s < 0.0 || warmup_s >= duration {
                return usage_error(format!(
                    "--warmup must be at least 0 and shorter than --duration, got {warmup_s}"
                ));
            }
            if !fault_gap.is_finite() || fault_gap <= 0.0 {
                return usage_error(format!(
                    "--fault-gap must be a positive number of seconds, got {fault_gap}"
                ));
            }
            run_scenario(
                scenario.as_deref().unwrap_or("circuit"),
                Some(ClockArg::Realtime),
                StackSetup {
                    rt,
                    wake: WakeBy::Event,
                    autopilots: Autopilots::PerAircraft,
                    priorities: None,
                    pin: None,
                    attach: None,
                    namespace: None,
                    faults: faults.then_some(FaultSpec {
                        seed,
                        targets,
                        kinds: fault_kinds,
                        first_after_s: warmup_s,
                        mean_gap_s: fault_gap,
                    }),
                    warmup_s: Some(warmup_s),
                    soak: true,
                    hosts,
                    deploy: None,
                    cuts: Vec::new(),
                },
                Some(duration),
                &outputs,
                mode,
                None,
            )
        }
        Command::Check { scenario } => run_check(&scenario),
        Command::Top { namespace, once } => top(namespace.as_deref(), once),
        Command::Report { log, report, plot } => {
            report_from_log(&log, report.as_deref(), plot.as_deref())
        }
        Command::Scenarios => match formation::inspect::list_shipped() {
            Ok(text) => {
                runtime::out!("{text}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("formation: a shipped scenario does not load: {e}");
                ExitCode::FAILURE
            }
        },
        Command::Sweep {
            scenario,
            latency_ms,
            loss_pct,
            burst_pct,
            jitter_ms,
            seed,
            report,
            plot,
        } => {
            let losses = loss_pct
                .iter()
                .map(|&p| formation::sweep::Loss::Independent(p / 100.0))
                .chain(
                    burst_pct
                        .iter()
                        .map(|&p| formation::sweep::Loss::Bursts(p / 100.0)),
                )
                .collect::<Vec<_>>();
            run_sweep(
                scenario.as_deref().unwrap_or("triangle"),
                &latency_ms.iter().map(|l| l / 1e3).collect::<Vec<_>>(),
                &losses,
                jitter_ms / 1e3,
                seed,
                report.as_deref(),
                plot.as_deref(),
            )
        }
        Command::Host {
            name,
            deploy,
            namespace,
        } => run_host(&name, &deploy.display().to_string(), namespace),
        Command::Demo => run_demo(),
        Command::Trim {
            airspeed,
            gamma,
            radius,
            json,
        } => run_trim(airspeed, gamma, radius, json),
    }
}

/// `sim,autopilot,mpc` from the command line; `None` unless there are exactly three.
fn per_process<T: Copy>(values: &[T]) -> Option<PerProcess<T>> {
    match *values {
        [sim, autopilot, mpc] => Some(PerProcess {
            sim,
            autopilot,
            mpc,
        }),
        _ => None,
    }
}

/// `--rt`, `--priorities`, `--pin`, `--attach`, `--namespace`, and what a soak adds.
struct StackSetup {
    rt: bool,
    wake: WakeBy,
    autopilots: Autopilots,
    priorities: Option<Vec<i32>>,
    pin: Option<Vec<usize>>,
    attach: Option<String>,
    namespace: Option<String>,
    faults: Option<FaultSpec>,
    warmup_s: Option<f64>,
    /// Judge the soak's invariants at the end (and exit 1 if one failed).
    soak: bool,
    /// `--hosts`.
    hosts: Option<HostsArg>,
    /// `--deploy`.
    deploy: Option<std::path::PathBuf>,
    /// `--cut`, as given.
    cuts: Vec<String>,
}

/// How the processes are spread over hosts (`--hosts`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum HostsArg {
    /// A network namespace for the world and one per aircraft, on this machine.
    PerAircraft,
}

/// What a soak's faults may hit: `given`, or the default for where it runs. On one host any
/// process (the launcher restarts it); over hosts only links (the launcher restarts no process
/// on another host, and a link is what a host has that one machine does not).
fn soak_targets(given: Option<Vec<Target>>, over_hosts: bool) -> Result<Vec<Target>, String> {
    let targets = given.unwrap_or_else(|| {
        if over_hosts {
            vec![Target::Link]
        } else {
            vec![Target::Sim, Target::Autopilot, Target::Mpc]
        }
    });
    match (
        over_hosts,
        targets.iter().find(|t| (**t == Target::Link) != over_hosts),
    ) {
        (true, Some(t)) => Err(format!(
            "--targets {}: over --hosts the launcher restarts no process on another host; \
             a soak's faults there are link cuts (--targets link)",
            clap::ValueEnum::to_possible_value(t).map_or("?".into(), |v| v.get_name().to_string())
        )),
        (false, Some(_)) => {
            Err("--targets link cuts an aircraft host's link: it needs --hosts per-aircraft".into())
        }
        (_, None) => Ok(targets),
    }
}

/// `A@T+D`: aircraft A's host cut off at T s for D s.
fn parse_cut(text: &str, vehicles: usize) -> Result<stack::LinkCut, String> {
    let bad = || {
        format!(
            "--cut {text}: expected A@T+D (aircraft, seconds after the start, seconds down), e.g. 1@30+2"
        )
    };
    let (a, rest) = text.split_once('@').ok_or_else(bad)?;
    let (t, d) = rest.split_once('+').ok_or_else(bad)?;
    let aircraft: u32 = a.trim().parse().map_err(|_| bad())?;
    let at_s: f64 = t.trim().parse().map_err(|_| bad())?;
    let for_s: f64 = d.trim().parse().map_err(|_| bad())?;
    if aircraft as usize >= vehicles {
        return Err(format!(
            "--cut {text}: no aircraft {aircraft} (the scenario has 0..={})",
            vehicles.saturating_sub(1)
        ));
    }
    if !(at_s.is_finite() && at_s >= 0.0 && for_s.is_finite() && for_s > 0.0) {
        return Err(format!("--cut {text}: T must be >= 0 and D > 0 seconds"));
    }
    Ok(stack::LinkCut {
        aircraft,
        at_s,
        for_s,
    })
}

/// Why `run` or `soak` stopped before its end: a user's mistake (one line, exit 2) or a failure
/// (one line, exit 1).
enum Stop {
    Usage(String),
    Failed(String),
}

impl Stop {
    fn usage(message: impl std::fmt::Display) -> Self {
        Self::Usage(message.to_string())
    }

    fn exit(self) -> ExitCode {
        match self {
            Self::Usage(message) => usage_error(message),
            Self::Failed(message) => {
                eprintln!("formation: {message}");
                ExitCode::FAILURE
            }
        }
    }
}

/// A flown run: what it recorded, the clock's name, and the process stack's accounting.
struct Flown {
    recording: formation_run::Recording,
    clock_name: String,
    loops: Option<stack::StackStats>,
    /// Cut short by Ctrl-C or SIGTERM.
    interrupted: bool,
}

fn run_scenario(
    name: &str,
    clock: Option<ClockArg>,
    rt: StackSetup,
    duration: Option<f64>,
    outputs: &OutputArgs,
    mode: Option<ModeArg>,
    architecture: Option<ArchitectureArg>,
) -> ExitCode {
    let outcome = (|| -> Result<bool, Stop> {
        let mut scenario = scenario_files::load(name).map_err(Stop::usage)?;
        runtime::process::apply_overrides(&mut scenario, mode, architecture);
        scenario
            .check_mode()
            .map_err(|e| Stop::usage(format!("{name}: {e}")))?;
        let duration_s = check_run(&scenario, &rt, duration, outputs)?;
        let mut log = open_log(name, &scenario, clock, duration_s, outputs)?;
        let mut no_recorder = NoRecorder;
        let recorder: &mut dyn Recorder = match log.as_mut() {
            Some(l) => l,
            None => &mut no_recorder,
        };
        let flown = match clock {
            None => fly_in_process(&scenario, duration_s, outputs.quiet, recorder)?,
            Some(clock) => {
                let spec = stack_spec(name, &scenario, clock, &rt, duration_s, mode, architecture)?;
                fly_stack(&scenario, &spec, outputs.quiet, recorder)?
            }
        };
        let metrics = flown.recording.metrics();
        let report = build_report(&scenario, &flown, &metrics, &rt);
        print_outcome(&report, &flown, &metrics);
        let mut report = report;
        if let Some(log) = log {
            report.log = finish_log(log, &flown, &metrics, rt.soak, outputs);
        }
        write_outputs(&scenario, &flown, &report, outputs)?;
        // A log that ended early fails the run, once everything else is written.
        if let Some(why) = report.log.as_ref().and_then(|l| l.ended_early.as_ref()) {
            return Err(Stop::Failed(format!("the log is incomplete: {why}")));
        }
        Ok(report.soak.as_ref().is_none_or(|s| s.passed))
    })();
    match outcome {
        Ok(true) => ExitCode::SUCCESS,
        // A soak whose invariants did not hold.
        Ok(false) => ExitCode::FAILURE,
        Err(stop) => stop.exit(),
    }
}

/// Checks what can be checked before anything flies; returns the duration (s).
fn check_run(
    scenario: &shared::Scenario,
    rt: &StackSetup,
    duration: Option<f64>,
    outputs: &OutputArgs,
) -> Result<f64, Stop> {
    if rt.soak && !scenario.route.is_closed() {
        return Err(Stop::usage(format!(
            "soak: scenario {} has an open route; a soak loops its route, so it needs a closed \
             one (a racetrack, a figure eight or closed waypoints; the shipped `circuit` is one)",
            scenario.name
        )));
    }
    // A restarted sim resumes its plants from checkpoints that do not hold the navigation
    // filters' state: with sensors, its faults cannot be recovered from as promised.
    if scenario.sensors.is_some()
        && rt
            .faults
            .as_ref()
            .is_some_and(|f| f.targets.contains(&Target::Sim))
    {
        return Err(Stop::usage(format!(
            "--faults: scenario {} has [sensors], and a restarted sim cannot resume its \
             navigation filters (their state is not in the plant checkpoints); give \
             --targets autopilot,mpc",
            scenario.name
        )));
    }
    // An airframe that cannot fly the MPC's bounds is the scenario's mistake: told before
    // anything starts, as `formation check` tells it.
    formation::formation_run::check_airframes(scenario)
        .map_err(|e| Stop::usage(format!("{}: {}", scenario.name, error_line(&e))))?;
    let duration_s = duration.unwrap_or(scenario.duration_s);
    if !duration_s.is_finite() || duration_s <= 0.0 {
        return Err(Stop::usage(format!(
            "--duration must be a positive number of seconds, got {duration_s}"
        )));
    }
    // A directory that cannot be made is the user's mistake, told before anything flies.
    if let Some(dir) = &outputs.plot {
        std::fs::create_dir_all(dir)
            .map_err(|e| Stop::usage(format!("--plot: cannot create {}: {e}", dir.display())))?;
    }
    Ok(duration_s)
}

/// The run's MCAP log, if `--log` asked for one.
fn open_log(
    name: &str,
    scenario: &shared::Scenario,
    clock: Option<ClockArg>,
    duration_s: f64,
    outputs: &OutputArgs,
) -> Result<Option<RunLog>, Stop> {
    let targets = formation::runlog::LogTargets {
        file: outputs.log.clone(),
        live: outputs.live,
    };
    if targets.is_empty() {
        return Ok(None);
    }
    let (scenario_text, scenario_file) = scenario_files::load_text(name).map_err(Stop::usage)?;
    let info = RunInfo {
        scenario_text,
        scenario_file,
        mode: scenario.mpc.mode,
        architecture: scenario.formation.architecture,
        clock: clock.map_or_else(|| "inprocess".to_string(), runtime::process::arg_name),
        duration_s,
        log_format: formation::log_codec::LOG_FORMAT,
        written_by: String::new(),
    };
    // A realtime run never waits for its log; one on simulated time keeps its file whole. The
    // live view alone is never waited for.
    let when_full = match (clock, &targets.file) {
        (Some(ClockArg::Realtime), _) | (_, None) => formation::runlog::WhenFull::Drop,
        _ => formation::runlog::WhenFull::Wait,
    };
    let log = RunLog::create(&targets, scenario, &info, when_full).map_err(|e| match &e {
        formation::runlog::LogError::Live(_) => Stop::usage(format!("--live: {e}")),
        _ => Stop::usage(format!("--log: {e}")),
    })?;
    if let Some(addr) = log.live_addr() {
        runtime::outln!(
            "live: ws://{addr} (in Foxglove: Open connection..., Foxglove WebSocket, this URL)"
        );
        if outputs.live_wait {
            runtime::outln!(
                "live: waiting for a client to subscribe before flying (Ctrl-C to stop)"
            );
            log.wait_for_live_client();
        }
    }
    Ok(Some(log))
}

/// The launcher's settings for flying `scenario` as processes on `clock`, every argument checked.
fn stack_spec(
    name: &str,
    scenario: &shared::Scenario,
    clock: ClockArg,
    rt: &StackSetup,
    duration_s: f64,
    mode: Option<ModeArg>,
    architecture: Option<ArchitectureArg>,
) -> Result<StackSpec, Stop> {
    let priorities = match rt.priorities.as_deref().map(per_process) {
        None => scenario.realtime.priorities,
        Some(Some(p))
            if [p.sim, p.autopilot, p.mpc]
                .iter()
                .all(|v| (1..=99).contains(v)) =>
        {
            p
        }
        Some(_) => {
            return Err(Stop::usage(
                "--priorities takes three SCHED_FIFO priorities 1..=99: sim,autopilot,mpc",
            ));
        }
    };
    if rt.rt && rt.wake != WakeBy::Event && priorities.sim <= priorities.autopilot {
        return Err(Stop::usage(format!(
            "--wake {} with --rt needs the sim above the autopilots (it polls for their \
             commands, and they must not spin where it cannot run): --priorities {},{},{} \
             puts the sim at or below them; try --priorities 80,70,60",
            runtime::process::arg_name(rt.wake),
            priorities.sim,
            priorities.autopilot,
            priorities.mpc
        )));
    }
    let pins = match rt.pin.as_deref().map(per_process) {
        None => scenario.realtime.pin,
        Some(Some(p)) => Some(p),
        Some(None) => {
            return Err(Stop::usage(
                "--pin takes three CPU numbers: sim,autopilot,mpc",
            ));
        }
    };
    for ns in rt.attach.iter().chain(&rt.namespace) {
        runtime::ipc::run_config(ns)
            .map_err(|e| Stop::usage(format!("--attach/--namespace: {}", error_line(&e))))?;
    }
    if let Some(ns) = &rt.namespace
        && !runtime::ipc::run_files(ns).is_empty()
    {
        return Err(Stop::usage(format!(
            "--namespace {ns}: a run is already using it"
        )));
    }
    if let Some(pins) = pins {
        let cpus = runtime::process::pinnable_cpus();
        if let Some(bad) = [pins.sim, pins.autopilot, pins.mpc]
            .into_iter()
            .find(|&c| c >= cpus)
        {
            return Err(Stop::usage(format!(
                "cannot pin to CPU {bad}: this machine has CPUs 0..={} \
                 (from --pin or the scenario's [realtime] pin)",
                cpus.saturating_sub(1)
            )));
        }
    }
    Ok(StackSpec {
        scenario: name.to_string(),
        mode,
        architecture,
        duration_s,
        timeout_s: 60.0,
        clock,
        rt: rt.rt,
        wake: rt.wake,
        autopilots: rt.autopilots,
        priorities,
        pins,
        attach: rt.attach.clone(),
        namespace: rt.namespace.clone(),
        restart: Some(RestartPolicy::default()),
        faults: rt.faults.clone(),
        warmup_s: rt.warmup_s.unwrap_or(20.0),
        hosts: match (rt.hosts, &rt.deploy) {
            (None, None) => None,
            (_, Some(file)) => {
                let d = bridge::deploy::Deployment::load(&file.display().to_string())
                    .map_err(Stop::usage)?;
                d.check_scenario(
                    scenario.vehicles.len(),
                    scenario.mpc.mode == shared::scenario::MpcMode::Decentralized,
                )
                .map_err(Stop::usage)?;
                if rt.autopilots != Autopilots::PerAircraft {
                    return Err(Stop::usage(
                        "--deploy runs each aircraft's autopilot on its host: it cannot be \
                         combined with --autopilots one-process",
                    ));
                }
                if !rt.cuts.is_empty() {
                    return Err(Stop::usage(
                        "--cut takes a host's veth down: it needs --hosts per-aircraft",
                    ));
                }
                d.world()
                    .endpoint
                    .try_bind(&d.world().name)
                    .map_err(Stop::usage)?;
                Some(stack::HostsSpec {
                    placement: stack::Placement::Deploy(d),
                    cuts: Vec::new(),
                })
            }
            (Some(HostsArg::PerAircraft), None) => {
                if scenario.mpc.mode != shared::scenario::MpcMode::Decentralized {
                    return Err(Stop::usage(
                        "--hosts per-aircraft puts each aircraft's MPC on its own host: it needs \
                         the decentralized mode (--mode decentralized)",
                    ));
                }
                if rt.autopilots != Autopilots::PerAircraft {
                    return Err(Stop::usage(
                        "--hosts per-aircraft runs each aircraft's autopilot on its host: it \
                         cannot be combined with --autopilots one-process",
                    ));
                }
                if let Err(e) = bridge::netns::check_root() {
                    return Err(Stop::usage(format!("--hosts per-aircraft: {e}")));
                }
                let cuts = rt
                    .cuts
                    .iter()
                    .map(|c| parse_cut(c, scenario.vehicles.len()))
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(Stop::usage)?;
                if !cuts.is_empty() && clock != ClockArg::Realtime {
                    return Err(Stop::usage(
                        "--cut takes a link down for wall seconds: it needs --clock realtime",
                    ));
                }
                Some(stack::HostsSpec {
                    placement: stack::Placement::PerAircraft,
                    cuts,
                })
            }
        },
    })
}

/// Flies `scenario` in this process.
fn fly_in_process(
    scenario: &shared::Scenario,
    duration_s: f64,
    quiet: bool,
    recorder: &mut dyn Recorder,
) -> Result<Flown, Stop> {
    runtime::outln!(
        "Flying scenario {} ({} aircraft, {} MPC) for {duration_s} s of simulated time, in \
         process...",
        scenario.name,
        scenario.vehicles.len(),
        scenario.mpc.mode,
    );
    let mut display = ProgressDisplay::new(ProgressMode::detect(quiet), duration_s);
    let stop = formation::signals::interrupted();
    stop.store(false, std::sync::atomic::Ordering::SeqCst);
    let flown =
        formation_run::run_recorded(scenario, duration_s, |p| display.update(p), recorder, stop);
    let interrupted = stop.load(std::sync::atomic::Ordering::SeqCst);
    display.finish();
    let recording = flown.map_err(|e| Stop::Failed(format!("run failed: {}", error_line(&e))))?;
    if interrupted {
        runtime::outln!(
            "interrupted by a signal after {:.2} s of simulated time",
            recording.ticks() as f64 * recording.sample_period_s
        );
    }
    Ok(Flown {
        recording,
        clock_name: "inprocess".to_string(),
        loops: None,
        interrupted,
    })
}

/// Flies `scenario` as separate processes under the launcher.
fn fly_stack(
    scenario: &shared::Scenario,
    spec: &StackSpec,
    quiet: bool,
    recorder: &mut dyn Recorder,
) -> Result<Flown, Stop> {
    let clock_name = runtime::process::arg_name(spec.clock);
    // Only now that every argument has been checked.
    runtime::outln!(
        "Flying scenario {} ({} aircraft, {} MPC) for {} s of simulated time, as separate \
         processes, clock {clock_name}...",
        scenario.name,
        scenario.vehicles.len(),
        scenario.mpc.mode,
        spec.duration_s,
    );
    let mut display = ProgressDisplay::new(ProgressMode::detect(quiet), spec.duration_s);
    let flown = stack::run(scenario, spec, &mut |p| display.update(p), recorder);
    display.finish();
    let (recording, loops) =
        flown.map_err(|e| Stop::Failed(format!("run failed: {}", error_line(&e))))?;
    Ok(Flown {
        recording,
        clock_name,
        interrupted: loops.interrupted,
        loops: Some(loops),
    })
}

/// The run's report, with the stack's accounting and the soak's verdict where they apply.
fn build_report(
    scenario: &shared::Scenario,
    flown: &Flown,
    metrics: &metrics::Metrics,
    rt: &StackSetup,
) -> report::Report {
    let mut report = report::build(scenario, &flown.recording, metrics, &flown.clock_name);
    if let Some(loops) = &flown.loops {
        report::add_stack(&mut report, &loops.loops, loops.launcher_ipc);
        report.resources = Some(loops.resources.clone());
        report::add_faults(&mut report, &loops.faults, rt.soak);
        if rt.hosts.is_some() || rt.deploy.is_some() {
            let t0 = loops.started;
            report.hosts = Some(report::HostsReport {
                clock: if rt.deploy.is_some() {
                    "each host its own CLOCK_MONOTONIC: the latencies the sim measures (state -> \
                     actuator) are on the world's clock alone; the others cross hosts, so each \
                     bridge gives its peers' clock offsets and round trips from its hellos"
                } else {
                    "one CLOCK_MONOTONIC: every host is a network namespace of this machine"
                }
                .into(),
                bridges: loops
                    .hosts
                    .iter()
                    .map(|h| report::BridgeReport {
                        host: h.host.clone(),
                        traffic: h.stats.clone(),
                    })
                    .collect(),
                cuts: loops
                    .cuts
                    .iter()
                    .map(|c| report::CutReport {
                        aircraft: c.cut.aircraft,
                        down_s: c.down.secs_since(t0),
                        up_s: c.up.map(|u| u.secs_since(t0)),
                    })
                    .collect(),
            });
        }
        if rt.soak {
            report.soak = Some(soak::judge(soak::SoakFacts {
                collisions: metrics.collisions,
                lost_outside: loops.lost_outside_faults,
                lost_inside: loops.lost_inside_faults,
                faults: &loops.faults,
                restarts: loops.restarts,
                deadline_misses: loops.loops.iter().map(|(_, s)| s.deadline_misses).sum(),
                resources: loops.resources.clone(),
                files_left: loops.files_left.clone(),
                warmup_s: rt.warmup_s.unwrap_or(0.0),
                guidance_failsafe_bound_s: shared::schedule::GUIDANCE_STALE_PERIODS as f64
                    * scenario.rates.mpc_period_s,
            }));
        }
    }
    report
}

/// Prints the summary, and for the process stack its tables.
fn print_outcome(report: &report::Report, flown: &Flown, metrics: &metrics::Metrics) {
    runtime::out!("{}", report::summary(report));
    if let Some(loops) = &flown.loops {
        runtime::out!("{}", stack::loops_table(loops, report));
        runtime::out!("{}", stack::faults_table(&loops.faults));
        runtime::out!("{}", stack::hosts_table(&loops.hosts));
        if let Some(s) = &report.soak {
            runtime::out!("{}", soak::summary(s));
        }
        if loops.interrupted {
            runtime::outln!(
                "interrupted by a signal after {:.2} s of simulated time; the processes were stopped",
                metrics.sim_time_s
            );
        }
    }
}

/// Writes the log's last records and closes it and the live view; says what the file holds
/// (`None` without one). A log that ended early (a full disk) is told here, and the rest of the
/// run's outputs still follow.
fn finish_log(
    log: RunLog,
    flown: &Flown,
    metrics: &metrics::Metrics,
    soak: bool,
    outputs: &OutputArgs,
) -> Option<report::LogReport> {
    let loops = flown.loops.as_ref();
    let end = RunEnd {
        sim_time_s: metrics.sim_time_s,
        interrupted: flown.interrupted,
        launcher_ipc: loops.map(|l| l.launcher_ipc),
        vehicle_period_ns: formation::runlog::histogram_pairs(&flown.recording.vehicle_period_ns),
        faults: loops.map(|l| l.faults.records.clone()),
        fault_tallies: loops.map(|l| l.faults.tallies.clone()),
        soak,
        log_dropped: 0,
        resources: loops.map(|l| l.resources.clone()),
    };
    let dropped = log.dropped();
    let live = log.live_addr();
    let written = log.finish(&end);
    let Some(path) = outputs.log.as_ref().map(|p| p.display().to_string()) else {
        // The live view alone.
        match written {
            Ok(w) => runtime::outln!(
                "live: ws://{} closed ({} messages served{})",
                live.map(|a| a.to_string()).unwrap_or_default(),
                w.messages,
                if w.dropped > 0 {
                    format!(
                        "; {} samples dropped, the queue full (no loop waits for the live view)",
                        w.dropped
                    )
                } else {
                    String::new()
                }
            ),
            Err(e) => runtime::outln!("live: {}", error_line(&e)),
        }
        return None;
    };
    let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    let mut out = report::LogReport {
        path: path.clone(),
        messages: 0,
        bytes,
        dropped,
        ended_early: None,
    };
    match written {
        Ok(w) => {
            out.messages = w.messages;
            let dropped = if w.dropped > 0 {
                format!(
                    "; {} samples dropped, the log's queue full (a realtime run never waits \
                     for its log)",
                    w.dropped
                )
            } else {
                String::new()
            };
            runtime::outln!(
                "log: {path} ({} messages, {:.1} MB{dropped}; open it in Foxglove, or \
                 `formation report {path}`)",
                w.messages,
                bytes as f64 / 1e6
            );
        }
        Err(e) => {
            if let formation::runlog::LogError::Ended { messages, .. } = &e {
                out.messages = *messages;
            }
            out.ended_early = Some(error_line(&e));
        }
    }
    Some(out)
}

/// Writes the figures and the JSON report, where asked.
fn write_outputs(
    scenario: &shared::Scenario,
    flown: &Flown,
    report: &report::Report,
    outputs: &OutputArgs,
) -> Result<(), Stop> {
    if let Some(dir) = &outputs.plot {
        let stack_loops = flown.loops.as_ref().map(|l| l.loops.as_slice());
        let files = plots::write_run(
            dir,
            scenario,
            &flown.recording,
            stack_loops,
            &flown.clock_name,
        )
        .map_err(|e| Stop::Failed(error_line(&e)))?;
        runtime::outln!(
            "figures: {} files in {} ({})",
            files.len(),
            dir.display(),
            plots::FIGURES.join(", ")
        );
    }
    if let Some(path) = &outputs.report {
        let json = serde_json::to_string_pretty(report)
            .map_err(|e| Stop::Failed(format!("cannot encode the report: {e}")))?;
        std::fs::write(path, json + "\n")
            .map_err(|e| Stop::usage(format!("cannot write report {}: {e}", path.display())))?;
    }
    Ok(())
}

/// `formation top`: the runs, a snapshot of one, or one live on the terminal.
fn top(namespace: Option<&str>, once: bool) -> ExitCode {
    use formation::top_screen::{self, TopError};
    let Some(namespace) = namespace else {
        runtime::out!("{}", top_screen::list_text(&runtime::ipc::list_runs()));
        return ExitCode::SUCCESS;
    };
    let outcome = if once {
        top_screen::once(namespace, top_screen::ONCE_WAIT).map(|text| runtime::out!("{text}"))
    } else if !std::io::IsTerminal::is_terminal(&std::io::stdout()) {
        return usage_error("top: the live screen needs a terminal; --once prints a snapshot");
    } else {
        top_screen::live(namespace)
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ TopError::NoSuchRun { .. }) => usage_error(format!("top: {e}")),
        Err(e) => {
            eprintln!("formation: top: {}", error_line(&e));
            ExitCode::FAILURE
        }
    }
}

fn report_from_log(
    path: &std::path::Path,
    out: Option<&std::path::Path>,
    plot: Option<&std::path::Path>,
) -> ExitCode {
    let contents = match formation::runlog::read(path) {
        Ok(c) => c,
        Err(e) => return usage_error(e),
    };
    let scenario = match contents.info.scenario() {
        Ok(s) => s,
        Err(e) => return usage_error(format!("{}: its scenario: {e}", path.display())),
    };
    let recording = &contents.recording;
    let metrics = recording.metrics();
    let mut built = report::build(&scenario, recording, &metrics, &contents.info.clock);
    if let Some(ipc) = contents.end.launcher_ipc {
        report::add_stack(&mut built, &contents.loops, ipc);
        let records = contents.end.faults.clone().unwrap_or_default();
        let faults = match contents.end.fault_tallies.clone() {
            Some(tallies) => formation::faults::FaultLog { records, tallies },
            None => formation::faults::FaultLog::from_records(records),
        };
        report::add_faults(&mut built, &faults, contents.end.soak);
    }
    runtime::outln!(
        "From the log {} ({} states of {} aircraft):",
        path.display(),
        recording.ticks(),
        scenario.vehicles.len()
    );
    built.resources = contents.end.resources.clone();
    built.log = Some(report::LogReport {
        path: path.display().to_string(),
        messages: contents.counts.values().sum(),
        bytes: std::fs::metadata(path).map_or(0, |m| m.len()),
        dropped: contents.end.log_dropped,
        ended_early: None,
    });
    if let Some(cut) = &contents.cut {
        runtime::outln!("{}: {cut}", path.display());
        built.log_cut = Some(cut.to_string());
    }
    runtime::out!("{}", report::summary(&built));
    if let Some(dir) = plot {
        let stack_loops = contents
            .end
            .launcher_ipc
            .is_some()
            .then_some(contents.loops.as_slice());
        match plots::write_run(dir, &scenario, recording, stack_loops, &contents.info.clock) {
            Ok(files) => runtime::outln!("figures: {} files in {}", files.len(), dir.display()),
            Err(e) => return usage_error(e),
        }
    }
    if let Some(out) = out {
        let json = match serde_json::to_string_pretty(&built) {
            Ok(j) => j,
            Err(e) => {
                eprintln!("formation: cannot encode the report: {e}");
                return ExitCode::FAILURE;
            }
        };
        if let Err(e) = std::fs::write(out, json + "\n") {
            return usage_error(format!("cannot write report {}: {e}", out.display()));
        }
    }
    ExitCode::SUCCESS
}

fn run_sweep(
    name: &str,
    latencies_s: &[f64],
    losses: &[formation::sweep::Loss],
    jitter_s: f64,
    seed: u64,
    report: Option<&std::path::Path>,
    plot: Option<&std::path::Path>,
) -> ExitCode {
    use formation::sweep;
    let scenario = match scenario_files::load(name) {
        Ok(s) => s,
        Err(e) => return usage_error(e),
    };
    // Every link of the grid is checked before anything flies.
    for &l in latencies_s {
        for loss in losses {
            if let Err(e) = loss.params(l, jitter_s) {
                return usage_error(format!("formation sweep: {e}"));
            }
        }
    }
    if latencies_s.is_empty() || losses.is_empty() {
        return usage_error("formation sweep: no latency or no loss to sweep");
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let total = latencies_s.len() * losses.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let points = match sweep::sweep(
        &scenario,
        latencies_s,
        losses,
        jitter_s,
        seed,
        threads,
        |p| {
            let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            eprintln!(
                "[{k}/{total}] {} ms, loss {}: {} collisions, separation {:.1} m, formation rms {:.2} m",
                (p.latency_s * 1e3).round(),
                p.loss.label(),
                p.collisions,
                p.min_separation_m,
                p.formation_error_rms_m
            );
        },
    ) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("formation sweep: {}", error_line(&e));
            return ExitCode::FAILURE;
        }
    };
    runtime::outln!(
        "{} decentralized over links of {} ms jitter, seed {seed}: collisions / smallest \
         separation / formation rms",
        scenario.name,
        jitter_s * 1e3
    );
    runtime::out!("{}", sweep::markdown(&points));
    if let Some(path) = report {
        let text = serde_json::to_string_pretty(&points).unwrap_or_default();
        if let Err(e) = std::fs::write(path, text + "\n") {
            return usage_error(format!("cannot write {}: {e}", path.display()));
        }
    }
    if let Some(dir) = plot {
        match formation::plots::write_sweep(dir, &scenario, &points) {
            Ok(files) => {
                for f in files {
                    eprintln!("wrote {}", f.display());
                }
            }
            Err(e) => return usage_error(e),
        }
    }
    if points.iter().any(|p| p.collisions > 0) {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}

fn run_check(name: &str) -> ExitCode {
    let scenario = match scenario_files::load(name) {
        Ok(s) => s,
        Err(e) => return usage_error(e),
    };
    if let Err(e) = formation::formation_run::check_airframes(&scenario) {
        return usage_error(format!("{name}: {}", error_line(&e)));
    }
    match formation::inspect::qp_sizes(&scenario) {
        Ok(qps) => {
            runtime::out!("{}", formation::inspect::describe(&scenario, &qps));
            runtime::outln!("valid");
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(format!(
            "{name}: the MPC cannot be built for it: {}",
            error_line(&e)
        )),
    }
}

fn run_trim(airspeed: f64, gamma_deg: f64, radius: Option<f64>, json: bool) -> ExitCode {
    let request = TrimRequest {
        airspeed_mps: airspeed,
        flight_path_rad: gamma_deg.to_radians(),
        turn_radius_m: radius,
    };
    match trim(&AircraftParams::aerosonde(), &request) {
        Ok(t) => {
            let report = TrimReport::from(&t);
            if json {
                match serde_json::to_string(&report) {
                    Ok(s) => runtime::outln!("{s}"),
                    Err(e) => {
                        eprintln!("formation: cannot encode the trim as JSON: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            } else {
                runtime::out!("{}", report.to_text());
            }
            ExitCode::SUCCESS
        }
        Err(e) if e.is_request_error() => usage_error(format!("no trim: {e}")),
        Err(e) => {
            eprintln!("formation: trim failed: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `formation host NAME --deploy FILE`: checks the host (a mistake exits 2 before anything
/// starts), runs its part, prints how it went; exit 0 if every process ended well.
fn run_host(name: &str, deploy: &str, namespace: Option<String>) -> ExitCode {
    let d = match stack::check_host(name, deploy) {
        Ok(d) => d,
        Err(e) => return usage_error(error_line(&e)),
    };
    let namespace =
        namespace.unwrap_or_else(|| stack::host_namespace(&format!("{}", std::process::id())));
    if let Err(e) = runtime::ipc::run_config(&namespace) {
        return usage_error(format!("--namespace: {}", error_line(&e)));
    }
    match stack::run_host(name, &d, &namespace) {
        Ok(outcome) => {
            for (process, ended) in &outcome.processes {
                runtime::outln!("host {name}: {process}: {ended}");
            }
            if let Some(s) = &outcome.stats {
                runtime::outln!(
                    "host {name}: over zenoh sent {} samples ({} B), received {} ({} B), \
                     dropped {} invalid, {} lost",
                    s.sent.samples,
                    s.sent.bytes,
                    s.received.samples,
                    s.received.bytes,
                    s.dropped_invalid,
                    s.lost
                );
                for p in &s.peers {
                    runtime::outln!(
                        "host {name}: to {}: {} round trips, {:.0}/{:.0}/{:.0} us \
                         (min/mean/max), its clock {:+.0} us from this one",
                        p.host,
                        p.round_trips,
                        p.rtt_min_us,
                        p.rtt_mean_us,
                        p.rtt_max_us,
                        p.offset_us
                    );
                }
            }
            if outcome.code == 0 {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Err(e) if e.is_usage() => usage_error(error_line(&e)),
        Err(e) => {
            eprintln!("formation: host {name}: {}", error_line(&e));
            ExitCode::FAILURE
        }
    }
}

fn run_demo() -> ExitCode {
    runtime::outln!(
        "Autopilot flight demo: one Aerosonde, 6-DOF plant at 1 kHz (RK4) under the PID autopilot \
         at 200 Hz,\nstarted at trim at {} m/s, {} m, in process on simulated time.\n",
        demo::START_AIRSPEED_MPS,
        demo::START_ALTITUDE_M
    );
    let started = std::time::Instant::now();
    let mut runs = Vec::new();
    for experiment in Experiment::ALL {
        match demo::fly(experiment) {
            Ok(run) => runs.push(run),
            Err(e) => {
                eprintln!("formation: demo run '{}' failed: {e}", experiment.name());
                return ExitCode::FAILURE;
            }
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    runtime::out!("{}", demo::report(&runs));
    let simulated_s: f64 = runs
        .iter()
        .filter_map(|r| r.samples.last())
        .map(|s| s.state.time_s)
        .sum();
    runtime::outln!(
        "\nFlew {simulated_s:.0} s of simulated time in {wall_s:.2} s of wall time \
         ({:.0}x real time, one core).",
        simulated_s / wall_s
    );
    ExitCode::SUCCESS
}
