//! The whole suite: what runs in the quick and the full mode, the JSON it writes and the
//! Markdown table made from it.

use crate::ipc::{self, PingPong, Transport};
use crate::plant::{self, StepCost};
use crate::qp::{self, QpCase, SolverRun};
use crate::stack_runs::{self, Deployment, StackRun};
use crate::wakeup::{self, WakeupProbe};
use mpc::LINEAR_SOLVERS;
use runtime::process::{ClockArg, ModeArg};
use serde::Serialize;
use shared::scenario::MpcMode;
use std::fmt::Write as _;
use std::time::Instant;

/// How much to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SuiteMode {
    /// Every benchmark, short (about 3 minutes on 2 cores).
    Quick,
    /// Every benchmark at full length (about 20 minutes on 2 cores).
    Full,
}

/// A part of the suite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Section {
    /// Cross-process ping-pongs and the cache-line floor.
    Ipc,
    /// Plant and autopilot cost.
    Plant,
    /// MPC solves on recorded QPs.
    Qp,
    /// Process-stack runs: realtime latency, swarm9 decentralized, lockstep speed.
    Stack,
}

impl Section {
    /// Every section, in the order the suite runs them.
    pub const ALL: [Section; 4] = [Section::Ipc, Section::Plant, Section::Qp, Section::Stack];
}

/// The sizes of one mode.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    round_trips: u64,
    qp_cycles: usize,
    plant_steps: u64,
    realtime_s: f64,
    lockstep_s: f64,
    wakeups: u64,
}

impl SuiteMode {
    fn sizes(self) -> Sizes {
        match self {
            SuiteMode::Quick => Sizes {
                round_trips: 100_000,
                qp_cycles: 10,
                plant_steps: 200_000,
                realtime_s: 10.0,
                lockstep_s: 10.0,
                wakeups: 400,
            },
            SuiteMode::Full => Sizes {
                round_trips: 1_000_000,
                qp_cycles: 100,
                plant_steps: 2_000_000,
                realtime_s: 120.0,
                lockstep_s: 60.0,
                wakeups: 2000,
            },
        }
    }
}

/// The machine the suite ran on.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// CPU model (from /proc/cpuinfo).
    pub cpu: String,
    /// CPUs this process may run on.
    pub cpus: usize,
    /// Kernel release.
    pub kernel: String,
    /// Whether the CPU flags say it runs under a hypervisor.
    pub virtualized: bool,
}

impl Machine {
    /// Reads the running machine.
    pub fn read() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let field = |name: &str| {
            cpuinfo
                .lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split(':').nth(1))
                .map(|v| v.trim().to_string())
        };
        Self {
            cpu: field("model name").unwrap_or_else(|| "unknown".into()),
            cpus: runtime::process::pinnable_cpus(),
            kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
                .map(|s| s.trim().to_string())
                .unwrap_or_else(|_| "unknown".into()),
            virtualized: field("flags").is_some_and(|f| f.split(' ').any(|x| x == "hypervisor")),
        }
    }
}

/// One QP size and every solver's figures on its recorded QPs.
#[derive(Debug, Clone, Serialize)]
pub struct QpCaseReport {
    /// The size.
    pub case: QpCase,
    /// Decision variables.
    pub variables: usize,
    /// Constraint rows.
    pub constraints: usize,
    /// QPs solved (recorded from the flight).
    pub qps: usize,
    /// Dimension of the KKT system.
    pub kkt_dimension: usize,
    /// Nonzeros of its LDL' factor (QDLDL, AMD ordering).
    pub kkt_factor_nonzeros: usize,
    /// One entry per solver.
    pub solvers: Vec<SolverRun>,
    /// The faster clarabel linear solver at p50.
    pub faster_clarabel: String,
    /// Against the first solver (clarabel-qdldl): the largest relative objective difference and
    /// the largest first-input difference (m/s^2) of every other solver.
    pub differences: Vec<SolutionDifference>,
}

/// How far another solver's answers are from clarabel-qdldl's on the same QPs.
#[derive(Debug, Clone, Serialize)]
pub struct SolutionDifference {
    /// The other solver.
    pub solver: String,
    /// Largest |f - f_ref| / max(1, |f_ref|) over the QPs.
    pub objective_rel: f64,
    /// Largest difference in the first aircraft's first horizontal input (m/s^2).
    pub first_input_mps2: f64,
}

/// Everything one run of the suite measured.
#[derive(Debug, Clone, Serialize)]
pub struct SuiteReport {
    /// Quick or full.
    pub mode: SuiteMode,
    /// The command that reproduces it.
    pub command: String,
    /// Where it ran.
    pub machine: Machine,
    /// Wall seconds the suite took.
    pub wall_s: f64,
    /// Cross-process ping-pongs and the cache-line floor.
    pub ipc: Vec<PingPong>,
    /// Measurements that failed, one line each (the suite then exits with status 1).
    pub skipped: Vec<String>,
    /// Set-ups this machine does not allow, left out on purpose (no CPU pair to pin to, no
    /// permission to hold the CPUs awake): one line each; not a failure.
    pub not_possible: Vec<String>,
    /// MPC solves on recorded QPs.
    pub qp: Vec<QpCaseReport>,
    /// Plant and autopilot cost.
    pub steps: Vec<StepCost>,
    /// Process-stack runs: realtime latency and lockstep speed.
    pub stack: Vec<StackRun>,
    /// The machine's own wake-up floor, before and after the stack runs.
    pub wakeup: Vec<WakeupProbe>,
}

/// The QP sizes of the suite: aircraft 3, 6, 9 x Np 10, 20, 40 x both modes.
pub fn qp_cases() -> Vec<QpCase> {
    let mut cases = Vec::new();
    for aircraft in [3, 6, 9] {
        for horizon in [10, 20, 40] {
            for mode in [MpcMode::Centralized, MpcMode::Decentralized] {
                cases.push(QpCase {
                    aircraft,
                    horizon,
                    mode,
                });
            }
        }
    }
    cases
}

fn progress(started: Instant, what: &str) {
    eprintln!("[{:6.1} s] {what}", started.elapsed().as_secs_f64());
}

/// Runs `sections` of the suite. `exe` is this executable (the IPC peer is started from it).
pub fn run(
    mode: SuiteMode,
    sections: &[Section],
    exe: &std::path::Path,
    command: String,
) -> SuiteReport {
    let sizes = mode.sizes();
    let started = Instant::now();
    let mut report = SuiteReport {
        mode,
        command,
        machine: Machine::read(),
        wall_s: 0.0,
        ipc: Vec::new(),
        skipped: Vec::new(),
        not_possible: Vec::new(),
        qp: Vec::new(),
        steps: Vec::new(),
        stack: Vec::new(),
        wakeup: Vec::new(),
    };
    let triangle = shared::shipped::load("triangle").expect("the shipped triangle scenario loads");
    for &section in sections {
        match section {
            Section::Ipc => ipc_section(&mut report, &sizes, exe, &triangle, started),
            Section::Plant => plant_section(&mut report, &sizes, &triangle, started),
            Section::Qp => qp_section(&mut report, &sizes, started),
            Section::Stack => stack_section(&mut report, &sizes, started),
        }
    }
    report.wall_s = started.elapsed().as_secs_f64();
    progress(started, "done");
    report
}

/// The ping-pongs: pinned and unpinned with the CPUs held out of deep idle (the best case of
/// every transport, as `--rt` runs have it), and pinned without (what a blocking wake-up costs
/// on this machine when nothing holds the CPUs awake).
fn ipc_section(
    report: &mut SuiteReport,
    sizes: &Sizes,
    exe: &std::path::Path,
    triangle: &shared::scenario::Scenario,
    started: Instant,
) {
    let state = formation::formation_run::build_loops(triangle)
        .ok()
        .and_then(|l| l.first().map(|l| l.plant().vehicle_state()))
        .expect("the triangle's first aircraft trims");
    for (pinned, held_awake) in [(true, true), (false, true), (true, false)] {
        if pinned && runtime::process::pinnable_cpus() < 2 {
            report.not_possible.push(format!(
                "pinned ping-pongs: this process may run on {} CPU(s), pinning needs 2",
                runtime::process::pinnable_cpus()
            ));
            continue;
        }
        let awake = if held_awake {
            match runtime::process::hold_cpus_awake() {
                Ok(f) => Some(f),
                Err(e) => {
                    let line =
                        format!("ping-pongs with the CPUs held awake (/dev/cpu_dma_latency: {e})");
                    if !report.not_possible.contains(&line) {
                        report.not_possible.push(line);
                    }
                    continue;
                }
            }
        } else {
            None
        };
        let label = format!(
            "{}, CPUs {}",
            if pinned { "pinned" } else { "unpinned" },
            if held_awake {
                "held awake"
            } else {
                "free to idle"
            }
        );
        progress(started, &format!("cache-line floor, {label}"));
        match ipc::cache_line_floor(pinned, sizes.round_trips) {
            Ok(p) => report.ipc.push(PingPong {
                cpus_held_awake: held_awake,
                ..p
            }),
            Err(e) => report.skipped.push(format!("cache-line floor: {e}")),
        }
        for transport in Transport::ALL {
            // zenoh's runtime threads are the process's, made once by the thread that first
            // opens a session: they take its namespace and its CPU mask for the rest of the
            // run. So zenoh is measured once, unpinned, with the CPUs held awake.
            if transport == Transport::ZenohNetns && (pinned || !held_awake) {
                continue;
            }
            progress(
                started,
                &format!(
                    "ping-pong {} ({label}), {} round trips",
                    transport.name(),
                    sizes.round_trips
                ),
            );
            match ipc::ping_pong(exe, transport, pinned, sizes.round_trips, &state) {
                Ok(p) => report.ipc.push(PingPong {
                    cpus_held_awake: held_awake,
                    ..p
                }),
                Err(e) => report.skipped.push(format!("ping-pong: {e}")),
            }
        }
        drop(awake);
    }
}

/// Plant steps in calm and turbulent air, and autopilot steps.
fn plant_section(
    report: &mut SuiteReport,
    sizes: &Sizes,
    triangle: &shared::scenario::Scenario,
    started: Instant,
) {
    for scenario in ["triangle", "gusts"] {
        progress(started, &format!("plant step ({scenario})"));
        match shared::shipped::load(scenario)
            .map_err(|e| e.to_string())
            .and_then(|s| plant::plant_cost(&s, sizes.plant_steps))
        {
            Ok(c) => report.steps.push(c),
            Err(e) => report.skipped.push(format!("plant ({scenario}): {e}")),
        }
    }
    progress(started, "autopilot step");
    match plant::autopilot_cost(triangle, sizes.plant_steps) {
        Ok(c) => report.steps.push(c),
        Err(e) => report.skipped.push(format!("autopilot: {e}")),
    }
}

/// Every QP case, recorded and solved by every solver.
fn qp_section(report: &mut SuiteReport, sizes: &Sizes, started: Instant) {
    for case in qp_cases() {
        progress(
            started,
            &format!("QP {}: recording {} cycles", case.label(), sizes.qp_cycles),
        );
        match qp_case(case, sizes.qp_cycles) {
            Ok(r) => report.qp.push(r),
            Err(e) => report.skipped.push(format!("QP {}: {e}", case.label())),
        }
    }
}

/// One stack run of the suite: scenario, clock, `--rt`, MPC mode, deployment, simulated seconds.
type StackCase = (
    &'static str,
    ClockArg,
    bool,
    Option<ModeArg>,
    Deployment,
    f64,
);

/// The process stack: realtime latency with and without `--rt`, with events and polled,
/// swarm9 decentralized, and lockstep speed; the machine's wake-up floor before and after.
fn stack_section(report: &mut SuiteReport, sizes: &Sizes, started: Instant) {
    let (events, polled) = (Deployment::default(), Deployment::polled());
    let rt = sizes.realtime_s;
    let runs: [StackCase; 8] = [
        ("triangle", ClockArg::Realtime, false, None, events, rt),
        ("triangle", ClockArg::Realtime, true, None, events, rt),
        ("triangle", ClockArg::Realtime, false, None, polled, rt),
        ("triangle", ClockArg::Realtime, true, None, polled, rt),
        (
            "swarm9",
            ClockArg::Realtime,
            false,
            Some(ModeArg::Decentralized),
            events,
            rt,
        ),
        (
            "triangle",
            ClockArg::Realtime,
            false,
            Some(ModeArg::Decentralized),
            Deployment::hosts(),
            rt,
        ),
        (
            "triangle",
            ClockArg::Lockstep,
            false,
            None,
            events,
            sizes.lockstep_s,
        ),
        (
            "swarm9",
            ClockArg::Lockstep,
            false,
            None,
            events,
            sizes.lockstep_s,
        ),
    ];
    progress(started, "the machine's wake-up floor");
    report
        .wakeup
        .push(wakeup::probe("before the stack runs", sizes.wakeups));
    for (scenario, clock, rt, mpc_mode, deployment, duration_s) in runs {
        progress(
            started,
            &format!(
                "stack {scenario}{} {clock:?}{}{} for {duration_s} s",
                mpc_mode.map_or(String::new(), |m| format!(" {m:?}")),
                if rt { " --rt" } else { "" },
                setup_suffix(&deployment.options(rt)),
            ),
        );
        match stack_runs::fly(scenario, duration_s, clock, rt, mpc_mode, deployment) {
            Ok(r) => report.stack.push(r),
            Err(e) => report.skipped.push(format!("stack {scenario}: {e}")),
        }
    }
    progress(started, "the machine's wake-up floor");
    report
        .wakeup
        .push(wakeup::probe("after the stack runs", sizes.wakeups));
}

fn qp_case(case: QpCase, cycles: usize) -> Result<QpCaseReport, qp::QpBenchError> {
    let recorded = qp::record(case, cycles)?;
    let mut solvers = Vec::new();
    for method in LINEAR_SOLVERS {
        solvers.push(qp::solve_clarabel(&recorded, method)?);
    }
    solvers.push(qp::solve_stage(&recorded, false)?);
    solvers.push(qp::solve_stage(&recorded, true)?);
    #[cfg(feature = "osqp")]
    solvers.push(crate::osqp_solve::solve(&recorded)?);
    let faster_clarabel = solvers
        .iter()
        .filter(|s| s.solver.starts_with("clarabel"))
        .min_by(|a, b| a.solve_us.p50.total_cmp(&b.solve_us.p50))
        .map(|s| s.solver.clone())
        .unwrap_or_default();
    let reference = &solvers[0];
    let differences = solvers[1..]
        .iter()
        .map(|s| SolutionDifference {
            solver: s.solver.clone(),
            objective_rel: s
                .objectives
                .iter()
                .zip(&reference.objectives)
                .map(|(f, r)| (f - r).abs() / r.abs().max(1.0))
                .fold(0.0, f64::max),
            first_input_mps2: s
                .first_inputs
                .iter()
                .zip(&reference.first_inputs)
                .map(|(x, r)| (x[0] - r[0]).hypot(x[1] - r[1]))
                .fold(0.0, f64::max),
        })
        .collect();
    let (kkt_dimension, kkt_factor_nonzeros) = recorded.qps.first().map_or((0, 0), qp::kkt_fill);
    Ok(QpCaseReport {
        case,
        kkt_dimension,
        kkt_factor_nonzeros,
        variables: recorded.variables(),
        constraints: recorded.constraints(),
        qps: recorded.qps.len(),
        solvers,
        faster_clarabel,
        differences,
    })
}

/// A deployment's options after a space (nothing for the default).
fn setup_suffix(setup: &str) -> String {
    if setup.is_empty() {
        String::new()
    } else {
        format!(" {setup}")
    }
}

/// A deployment's options as a table cell ("-" for the default).
fn setup_cell(setup: &str) -> String {
    if setup.is_empty() {
        "-".to_string()
    } else {
        format!("`{setup}`")
    }
}

fn us(v: f64) -> String {
    if v >= 1000.0 {
        format!("{:.2} ms", v / 1000.0)
    } else {
        format!("{v:.2} us")
    }
}

/// The Markdown tables of `r`.
pub fn markdown(r: &SuiteReport) -> String {
    let mut s = String::new();
    let m = &r.machine;
    let _ = writeln!(
        s,
        "Machine: {} x {}, kernel {}{}. Mode: {:?}, {:.0} s. Command: `{}`.\n",
        m.cpus,
        m.cpu,
        m.kernel,
        if m.virtualized {
            ", virtual machine"
        } else {
            ""
        },
        r.mode,
        r.wall_s,
        r.command
    );
    let _ = writeln!(
        s,
        "### IPC: one-way latency of a {}-byte VehicleStateSample (half a round trip)\n",
        ipc::SAMPLE_BYTES
    );
    let _ = writeln!(
        s,
        "CPUs \"awake\": /dev/cpu_dma_latency held at 0 (kept out of deep idle, as `--rt` runs \
         do); \"idle\": free to sleep, so a blocked receiver also pays the wake-up from idle.\n"
    );
    let _ = writeln!(
        s,
        "| transport | pinned | CPUs | round trips | p50 | p90 | p99 | p99.9 | max |\n|---|---|---|---:|---:|---:|---:|---:|---:|"
    );
    for p in &r.ipc {
        let o = &p.one_way_us;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            p.transport,
            if p.pinned { "0 / 1" } else { "no" },
            if p.cpus_held_awake { "awake" } else { "idle" },
            p.round_trips,
            us(o.p50),
            us(o.p90),
            us(o.p99),
            us(o.p999),
            us(o.max)
        );
    }
    for (pinned, awake) in [(true, true), (false, true), (true, false)] {
        let p50 = |t: &str| {
            r.ipc
                .iter()
                .find(|p| p.transport == t && p.pinned == pinned && p.cpus_held_awake == awake)
                .map(|p| p.one_way_us.p50)
        };
        if let (Some(polled), Some(event), Some(sock)) = (
            p50("iceoryx2-polled"),
            p50("iceoryx2-event"),
            p50("unix-socket"),
        ) {
            let _ = writeln!(
                s,
                "\n{}, CPUs {}: iceoryx2 / Unix socket at p50 = {:.2} (polled), {:.2} (event).",
                if pinned { "Pinned" } else { "Unpinned" },
                if awake { "awake" } else { "idle" },
                polled / sock,
                event / sock
            );
        }
    }
    let _ = writeln!(
        s,
        "\n### Plant and autopilot\n\n| what | steps | ns per step | aircraft per core in real time |\n|---|---:|---:|---:|"
    );
    for c in &r.steps {
        let _ = writeln!(
            s,
            "| {} | {} | {:.0} | {} |",
            c.what,
            c.steps,
            c.ns_per_step,
            c.aircraft_per_core_realtime
                .map_or("-".into(), |n| n.to_string())
        );
    }
    let _ = writeln!(
        s,
        "\n### MPC: wall time per solve on the QPs of a flight (solver built once, data updated in place)\n"
    );
    let _ = writeln!(
        s,
        "| aircraft | Np | mode | vars | rows | nnz(L) | QPs | solver | solve p50 | p99 | max | iterations p50/max | update p50 | failed |\n|---:|---:|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|"
    );
    for c in &r.qp {
        for sv in &c.solvers {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {}{} | {} | {} | {} | {}/{} | {} | {} |",
                c.case.aircraft,
                c.case.horizon,
                c.case.mode,
                c.variables,
                c.constraints,
                c.kkt_factor_nonzeros,
                c.qps,
                sv.solver,
                if sv.solver == c.faster_clarabel {
                    " (faster)"
                } else {
                    ""
                },
                us(sv.solve_us.p50),
                us(sv.solve_us.p99),
                us(sv.solve_us.max),
                sv.iterations_p50,
                sv.iterations_max,
                us(sv.update_us.p50),
                sv.failed
            );
        }
    }
    let diffs: Vec<String> =
        r.qp.iter()
            .flat_map(|c| {
                c.differences.iter().map(move |d| {
                    format!(
                        "{} {}: objective {:.1e}, first input {:.1e} m/s^2",
                        c.case.label(),
                        d.solver,
                        d.objective_rel,
                        d.first_input_mps2
                    )
                })
            })
            .collect();
    if !diffs.is_empty() {
        let _ = writeln!(
            s,
            "\nLargest difference from clarabel-qdldl (relative objective, first input):\n"
        );
        for d in diffs {
            let _ = writeln!(s, "- {d}");
        }
    }
    let _ = writeln!(
        s,
        "\n### The process stack\n\n\"set-up\" is the deployment's options beyond `--rt` (none: events wake the 200 Hz loops, one autopilot process per aircraft). \"late\" is actuator commands that missed their 1 ms window (the sim held the previous one), of all the commands sent; \"fail-safe\" the sim's entries into trim for an aircraft without a fresh command.\n\n| scenario | mode | clock | --rt | set-up | sim s | wall s | speed | state->actuator p50 / p99 | state->guidance p50 / p99 | MPC misses / cycles | MPC exec p99 | late / commands | fail-safe |\n|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for st in &r.stack {
        let lat = |f: fn(&formation::report::LatencyReport) -> (f64, f64)| {
            st.latency_us.as_ref().map_or("-".into(), |l| {
                let (a, b) = f(l);
                format!("{} / {}", us(a), us(b))
            })
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {:.0} | {:.1} | {:.2}x | {} | {} | {} / {} | {} | {} / {} ({:.3} %) | {} |",
            st.scenario,
            st.mode,
            st.clock,
            if st.rt { "yes" } else { "no" },
            setup_cell(&st.setup),
            st.sim_s,
            st.wall_s,
            st.speed,
            lat(|l| (l.state_to_actuator.p50, l.state_to_actuator.p99)),
            lat(|l| (l.state_to_guidance.p50, l.state_to_guidance.p99)),
            st.mpc_deadline_misses,
            st.mpc_cycles,
            us(st.mpc_execution_p99_us),
            st.late_actuator_commands,
            st.actuator_commands,
            100.0 * st.late_actuator_commands as f64 / st.actuator_commands.max(1) as f64,
            st.sim_failsafe_entries,
        );
    }
    let realtime: Vec<&StackRun> = r.stack.iter().filter(|st| st.clock == "realtime").collect();
    if !realtime.is_empty() {
        let _ = writeln!(
            s,
            "\n#### The 200 Hz path, part by part (realtime runs)\n\nPer loop kind, the worst loop of the kind at each percentile, p50 / p99: \"wake\" how late its timed wake-ups came after the time asked for (events: the sim's only; the autopilots are woken by the sim's publish), \"poll\" how long a cycle that polled spent polling, \"exec\" its cycle's work (input, compute, publish, accounting), \"publish\" the publish alone, and its polling as a share of a core.\n\n| scenario | --rt | set-up | loop | wake | poll | exec | publish | poll % core |\n|---|---|---|---|---:|---:|---:|---:|---:|"
        );
        for st in realtime {
            for (name, p) in [("sim", &st.sim), ("autopilots", &st.autopilot)] {
                let pair = |v: &stack_runs::P50P99| format!("{} / {}", us(v.p50), us(v.p99));
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {name} | {} | {} | {} | {} | {:.1} |",
                    st.scenario,
                    if st.rt { "yes" } else { "no" },
                    setup_cell(&st.setup),
                    pair(&p.wake_us),
                    pair(&p.poll_us),
                    pair(&p.execution_us),
                    pair(&p.publish_us),
                    100.0 * p.poll_core_share,
                );
            }
        }
    }
    if !r.wakeup.is_empty() {
        let _ = writeln!(
            s,
            "\n#### The machine's own wake-up floor\n\nWhat `cyclictest -m -p {} -t N -a -i {}` measures, in the same sitting: one thread per CPU, pinned, at SCHED_FIFO {} where allowed, memory locked, CPUs held out of deep idle, waking every {} ms to an absolute release; how late each wake-up came.\n\n| when | threads x wake-ups | SCHED_FIFO | CPUs awake | mean | p50 | p99 | p99.9 | max | >= 1 ms |\n|---|---:|---|---|---:|---:|---:|---:|---:|---:|",
            wakeup::PRIORITY,
            wakeup::INTERVAL_NS / 1000,
            wakeup::PRIORITY,
            wakeup::INTERVAL_NS / 1_000_000,
        );
        for w in &r.wakeup {
            let _ = writeln!(
                s,
                "| {} | {} x {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                w.when,
                w.threads,
                w.loops,
                if w.fifo { "yes" } else { "refused" },
                if w.cpus_awake { "yes" } else { "no" },
                us(w.mean_us),
                us(w.late_us.p50),
                us(w.late_us.p99),
                us(w.late_us.p999),
                us(w.late_us.max),
                w.over_1ms,
            );
        }
    }
    if !r.not_possible.is_empty() {
        let _ = writeln!(s, "\nLeft out, as this machine does not allow them:\n");
        for k in &r.not_possible {
            let _ = writeln!(s, "- {k}");
        }
    }
    if !r.skipped.is_empty() {
        let _ = writeln!(s, "\nNot measured (failed):\n");
        for k in &r.skipped {
            let _ = writeln!(s, "- {k}");
        }
    }
    s
}
