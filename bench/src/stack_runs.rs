//! The running process stack, measured from its own report: end-to-end latency in real time
//! (state -> actuator, state -> guidance) with and without the real-time setup, and lockstep
//! speed (simulated seconds per wall second) for the whole multi-process stack.

use formation::metrics;
use formation::report::{self, LatencyReport};
use formation::stack::{self, StackSpec};
use runtime::process::{ClockArg, ModeArg, apply_overrides};
use serde::Serialize;
use std::time::Instant;

/// One stack run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct StackRun {
    /// Scenario name.
    pub scenario: String,
    /// The MPC mode flown.
    pub mode: String,
    /// `realtime` or `lockstep`.
    pub clock: String,
    /// Whether the real-time setup (`--rt`) was on.
    pub rt: bool,
    /// Simulated seconds flown.
    pub sim_s: f64,
    /// Wall seconds it took, start-up and shut-down included.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub speed: f64,
    /// The report's end-to-end latencies (us).
    pub latency_us: Option<LatencyReport>,
    /// MPC deadline misses (all MPC processes).
    pub mpc_deadline_misses: u64,
    /// MPC cycles (all MPC processes).
    pub mpc_cycles: u64,
    /// MPC execution p99 (us), worst MPC process.
    pub mpc_execution_p99_us: f64,
    /// Late actuator commands the sim held over.
    pub late_actuator_commands: u64,
}

/// Flies `scenario` (a shipped name) as the process stack for `duration_s` on `clock`.
pub fn fly(
    scenario_name: &str,
    duration_s: f64,
    clock: ClockArg,
    rt: bool,
    mode: Option<ModeArg>,
) -> Result<StackRun, String> {
    let mut scenario = shared::shipped::load(scenario_name).map_err(|e| e.to_string())?;
    apply_overrides(&mut scenario, mode, None);
    let spec = StackSpec {
        scenario: scenario_name.to_string(),
        mode,
        architecture: None,
        duration_s,
        timeout_s: 60.0,
        clock,
        rt,
        wake: Default::default(),
        autopilots: Default::default(),
        priorities: scenario.realtime.priorities,
        pins: scenario.realtime.pin,
        attach: None,
        namespace: None,
        // A benchmark measures a healthy stack: a death fails it.
        restart: None,
        faults: None,
        warmup_s: 20.0,
    };
    let started = Instant::now();
    let (recording, loops) = stack::run(
        &scenario,
        &spec,
        &mut |_| {},
        &mut formation::runlog::NoRecorder,
    )
    .map_err(|e| e.to_string())?;
    let wall_s = started.elapsed().as_secs_f64();
    let clock_name = match clock {
        ClockArg::Realtime => "realtime",
        ClockArg::Lockstep => "lockstep",
    };
    let m = metrics::compute(&scenario, &recording.states, recording.sample_period_s);
    let mut r = report::build(&scenario, &recording, &m, clock_name);
    report::add_stack(&mut r, &loops.loops, loops.launcher_ipc);
    let by_kind = r.loops.as_ref();
    let mpc = by_kind.map(|l| l.mpc.as_slice()).unwrap_or(&[]);
    Ok(StackRun {
        scenario: scenario_name.to_string(),
        mode: scenario.mpc.mode.to_string(),
        clock: clock_name.to_string(),
        rt,
        sim_s: m.sim_time_s,
        wall_s,
        speed: m.sim_time_s / wall_s,
        latency_us: r.latency_us,
        mpc_deadline_misses: mpc.iter().map(|l| l.deadline_misses).sum(),
        mpc_cycles: mpc.iter().map(|l| l.cycles).sum(),
        mpc_execution_p99_us: mpc.iter().map(|l| l.execution_us.p99).fold(0.0, f64::max),
        late_actuator_commands: by_kind
            .map(|l| l.sim.iter().map(|s| s.late_inputs).sum())
            .unwrap_or(0),
    })
}
