//! The running process stack, measured from its own report: end-to-end latency in real time
//! (state -> actuator, state -> guidance) with and without the real-time setup, and lockstep
//! speed (simulated seconds per wall second) for the whole multi-process stack.

use formation::report::{self, LatencyReport, LoopReport};
use formation::stack::{self, Autopilots, StackSpec};
use runtime::executor::WakeBy;
use runtime::process::{ClockArg, ModeArg, apply_overrides};
use serde::Serialize;
use shared::scenario::PerProcess;
use std::time::Instant;

/// How the 200 Hz path is deployed: what wakes its loops, how the autopilots run, where the
/// processes are pinned and at which priorities (`formation run --wake --autopilots --pin
/// --priorities`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Deployment {
    /// What wakes the realtime loops.
    pub wake: WakeBy,
    /// One autopilot process per aircraft, or one for all.
    pub autopilots: Autopilots,
    /// CPUs to pin to (`None`: the scenario's).
    pub pins: Option<PerProcess<usize>>,
    /// SCHED_FIFO priorities with `--rt` (`None`: the scenario's).
    pub priorities: Option<PerProcess<i32>>,
    /// Each aircraft on its own namespace host, over zenoh (`--hosts per-aircraft`; root).
    pub hosts: bool,
}

impl Deployment {
    /// The polled deployment: sim and autopilots sleep until just before their input is due
    /// and poll, one process serves every autopilot, the sim alone on CPU 0 and the rest on
    /// CPU 1, the sim above the autopilots.
    pub fn polled() -> Self {
        Self {
            wake: WakeBy::Poll,
            autopilots: Autopilots::OneProcess,
            pins: Some(PerProcess {
                sim: 0,
                autopilot: 1,
                mpc: 1,
            }),
            priorities: Some(PerProcess {
                sim: 80,
                autopilot: 70,
                mpc: 60,
            }),
            hosts: false,
        }
    }

    /// Every aircraft on its own namespace host, the world on another, bridged over zenoh.
    pub fn hosts() -> Self {
        Self {
            hosts: true,
            ..Self::default()
        }
    }

    /// The options that select it on `formation run` (empty for the default).
    pub fn options(&self, rt: bool) -> String {
        let mut o = Vec::new();
        match self.wake {
            WakeBy::Event => {}
            WakeBy::Poll => o.push("--wake poll".to_string()),
            WakeBy::SimPolls => o.push("--wake sim-polls".to_string()),
        }
        if self.autopilots == Autopilots::OneProcess {
            o.push("--autopilots one-process".into());
        }
        if let Some(p) = self.pins {
            o.push(format!("--pin {},{},{}", p.sim, p.autopilot, p.mpc));
        }
        if self.hosts {
            o.push("--hosts per-aircraft".into());
        }
        if rt && let Some(p) = self.priorities {
            o.push(format!("--priorities {},{},{}", p.sim, p.autopilot, p.mpc));
        }
        o.join(" ")
    }
}

/// p50 and p99 (us).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct P50P99 {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// What one kind of loop's cycle cost, part by part (the worst loop of its kind at each
/// percentile).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LoopParts {
    /// How late its timed wake-ups came (us).
    pub wake_us: P50P99,
    /// How long a cycle that polled polled (us).
    pub poll_us: P50P99,
    /// Its execution: input, compute and publish (us).
    pub execution_us: P50P99,
    /// The publish alone (us).
    pub publish_us: P50P99,
    /// Its polling as a share of a core.
    pub poll_core_share: f64,
}

impl LoopParts {
    fn of(loops: &[LoopReport]) -> Self {
        let worst = |f: &dyn Fn(&LoopReport) -> (f64, f64)| {
            loops
                .iter()
                .map(f)
                .fold(P50P99::default(), |m, (a, b)| P50P99 {
                    p50: m.p50.max(a),
                    p99: m.p99.max(b),
                })
        };
        Self {
            wake_us: worst(&|l| (l.wake_us.p50, l.wake_us.p99)),
            poll_us: worst(&|l| (l.poll_us.p50, l.poll_us.p99)),
            execution_us: worst(&|l| (l.execution_us.p50, l.execution_us.p99)),
            publish_us: worst(&|l| (l.publish_us.p50, l.publish_us.p99)),
            poll_core_share: loops.iter().map(|l| l.poll_core_share).fold(0.0, f64::max),
        }
    }
}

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
    /// The deployment's options beyond `--rt` (empty: events, one process per aircraft).
    pub setup: String,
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
    /// Actuator commands the sim took (late ones included).
    pub actuator_commands: u64,
    /// Times the sim held an aircraft's trim for want of a fresh command.
    pub sim_failsafe_entries: u64,
    /// The sim's cycle, part by part.
    pub sim: LoopParts,
    /// The autopilots' cycles, part by part.
    pub autopilot: LoopParts,
}

/// Flies `scenario` (a shipped name) as the process stack for `duration_s` on `clock`.
pub fn fly(
    scenario_name: &str,
    duration_s: f64,
    clock: ClockArg,
    rt: bool,
    mode: Option<ModeArg>,
    deployment: Deployment,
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
        wake: deployment.wake,
        autopilots: deployment.autopilots,
        priorities: deployment
            .priorities
            .unwrap_or(scenario.realtime.priorities),
        pins: deployment.pins.or(scenario.realtime.pin),
        attach: None,
        namespace: None,
        // A benchmark measures a healthy stack: a death fails it.
        restart: None,
        faults: None,
        warmup_s: 20.0,
        hosts: deployment.hosts.then(|| stack::HostsSpec {
            placement: stack::Placement::PerAircraft,
            cuts: Vec::new(),
        }),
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
    let m = recording.metrics();
    let mut r = report::build(&scenario, &recording, &m, clock_name);
    report::add_stack(&mut r, &loops.loops, loops.launcher_ipc);
    let by_kind = r.loops.as_ref();
    let mpc = by_kind.map(|l| l.mpc.as_slice()).unwrap_or(&[]);
    Ok(StackRun {
        scenario: scenario_name.to_string(),
        mode: scenario.mpc.mode.to_string(),
        clock: clock_name.to_string(),
        rt,
        setup: deployment.options(rt),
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
        actuator_commands: r
            .ipc
            .as_ref()
            .and_then(|ipc| ipc.get("actuator_command"))
            .map_or(0, |c| c.published),
        sim_failsafe_entries: by_kind
            .map(|l| l.sim.iter().map(|s| s.failsafe_entries).sum())
            .unwrap_or(0),
        sim: LoopParts::of(by_kind.map(|l| l.sim.as_slice()).unwrap_or(&[])),
        autopilot: LoopParts::of(by_kind.map(|l| l.autopilot.as_slice()).unwrap_or(&[])),
    })
}
