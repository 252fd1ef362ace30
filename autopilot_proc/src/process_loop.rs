//! The autopilot process of one aircraft: the autopilot node ([`AutopilotNode`]) behind the
//! transport, run by the process executor ([`runtime::executor`]). This module only connects
//! the node to its ports; the autopilot never sees a port or a clock.
//!
//! Released by its aircraft's state of tick k, it takes the guidance the schedule names and
//! answers with the actuator command, stamped with the state it answers. Lockstep waits for the
//! state of tick k and, at the tick an MPC cycle's command takes effect
//! ([`Timeline::guidance_due_at`]), for that cycle's guidance. Realtime answers the newest
//! state and takes the newest guidance that has come; its deadline is the sim's actuator
//! window, and guidance planned from a state older than [`GUIDANCE_STALE_PERIODS`] MPC periods
//! is stale: the node then holds wings level at its altitude and airspeed (its fail-safe,
//! counted) until fresh guidance comes.

use autopilot::{AutopilotNode, GuidanceInput};
use runtime::executor::{
    self, Clock, Cycle, CycleContext, NodeSpec, ProcessNode, Release, Wake, Waking,
};
use runtime::process::{ProcessArgs, ProcessError, now, traced_stamp};
use runtime::transport::{Publish, Receive, Transport, received, sent};
use shared::VehicleState;
use shared::failsafe::{Freshness, StalenessWatch};
use shared::loop_stats::{CycleTimes, LoopAccount};
use shared::samples::{ActuatorSample, GuidanceSample, LoopKind, VehicleStateSample};
use shared::schedule::{ACTUATOR_WINDOW_DIVISOR, GUIDANCE_STALE_PERIODS, Timeline};
use shared::time::MonoTime;
use shared::topic::Topic;

/// One aircraft's autopilot node behind its ports.
pub struct AutopilotProcess<X: Transport> {
    node: AutopilotNode,
    vehicle: u32,
    timeline: Timeline,
    state_in: X::Subscriber<VehicleStateSample>,
    guidance_in: X::Subscriber<GuidanceSample>,
    actuator_out: X::Publisher<ActuatorSample>,
    /// Realtime: fresh while the guidance was planned from a recent state.
    guidance_watch: Option<StalenessWatch>,
    /// The state of the last cycle: what a warming dry run of the law flies.
    last_state: Option<VehicleState>,
}

impl<X: Transport> AutopilotProcess<X> {
    /// Opens aircraft `vehicle`'s ports on `transport`: its state subscriber sleeps on an event
    /// when `waking.states`, its command publisher wakes the sim when `waking.commands`, its
    /// guidance subscriber sleeps until
    /// guidance comes when `waking.scheduled` (lockstep) and polls for the newest otherwise.
    pub fn open(
        transport: &X,
        node: AutopilotNode,
        vehicle: u32,
        timeline: Timeline,
        waking: Waking,
    ) -> Result<Self, ProcessError> {
        Ok(Self {
            state_in: transport.subscriber(Topic::state(vehicle), waking.states)?,
            guidance_in: transport.subscriber(Topic::guidance(vehicle), waking.scheduled)?,
            actuator_out: transport.publisher(Topic::actuator(vehicle), waking.commands)?,
            guidance_watch: None,
            last_state: None,
            node,
            vehicle,
            timeline,
        })
    }
}

impl<X: Transport> ProcessNode for AutopilotProcess<X> {
    fn spec(&self) -> NodeSpec {
        let period_s = self.timeline.period_s();
        NodeSpec {
            process: "autopilot_proc",
            kind: LoopKind::Autopilot,
            instance: self.vehicle,
            period_s,
            // Released by its state's publication, it must answer within the sim's window.
            realtime_deadline_ns: self.timeline.period_ns() / ACTUATOR_WINDOW_DIVISOR,
            release: Release::OnInput,
            // Its state is due at the sim's release of its tick.
            wake: Wake::SleepThenPoll,
            cycles: self.timeline.ticks(),
        }
    }

    fn started<C: Clock>(&mut self, clock: &C, start: MonoTime) {
        // Its grace runs from the first release (the start comes a little ahead of it), or
        // from now for a restart joining a run already flying.
        let bound_ns = GUIDANCE_STALE_PERIODS * self.timeline.mpc_period_ns();
        self.guidance_watch = clock.staleness_watch(bound_ns, start.max(now()));
    }

    fn input_queued(&self) -> Result<bool, ProcessError> {
        Ok(self.state_in.queued()?)
    }

    fn warm(&mut self) {
        if let Some(state) = &self.last_state {
            // On a copy: the node itself is not touched.
            let mut dry = self.node.clone();
            let no_news = GuidanceInput {
                new: None,
                stale: false,
            };
            let _ = std::hint::black_box(dry.step(state, no_news));
        }
        let _ = self.guidance_in.queued();
        self.actuator_out.warm();
    }

    fn cycle<C: Clock>(&mut self, cx: CycleContext<'_, C>) -> Result<Cycle, ProcessError> {
        let CycleContext {
            clock,
            link,
            account,
            cycle: next,
            release: due,
        } = cx;
        let vehicle = self.vehicle;
        // Polled for until the sim's actuator window closes: past it the answer is late anyway.
        let window = due.plus(self.timeline.period_ns() / ACTUATOR_WINDOW_DIVISOR);
        let sample = clock.next_input(
            &mut self.state_in,
            link,
            window,
            || format!("vehicle {vehicle}'s state of tick {next}"),
            |s| s.stamp.seq >= next,
        )?;
        let k = sample.stamp.seq;
        let state = sample.state();
        self.last_state = Some(state);
        let due = self.timeline.guidance_due_at(k);
        let guidance = clock.scheduled_input(
            &mut self.guidance_in,
            link,
            due.is_some(),
            || {
                format!(
                    "vehicle {vehicle}'s guidance of the MPC cycle at tick {}",
                    due.unwrap_or_default()
                )
            },
            |g| Some(g.stamp.source_seq) == due,
        )?;
        if let Some(g) = &guidance {
            account.record_latency(now().since(g.stamp.source_published));
            if let Some(w) = self.guidance_watch.as_mut() {
                w.fresh(g.stamp.source_published);
            }
        }
        // In lockstep a cycle is released when its inputs are there.
        let started = now();
        let stale = match self.guidance_watch.as_mut() {
            Some(w) => {
                let stale = w.assess(started) != Freshness::Fresh;
                account.note_failsafe([&*w]);
                stale
            }
            None => false,
        };
        let input = GuidanceInput {
            new: guidance.map(|g| g.command()),
            stale,
        };
        let actuators = self
            .node
            .step(&state, input)
            .map_err(|e| ProcessError::failed(format!("tick {k}"))(e))?;
        // Its own sequence counts its commands (gaps are losses); the state it answers is the
        // source.
        let stamp = traced_stamp(
            self.actuator_out.published(),
            sample.stamp.sim_time,
            k,
            sample.stamp.published,
        );
        self.actuator_out
            .publish(ActuatorSample::new(stamp, vehicle, &actuators))?;
        Ok(Cycle::Ran {
            cycle: k,
            times: CycleTimes {
                release: clock.reported_release(sample.stamp.published, started),
                start: started,
                finish: now(),
                sim_time: sample.stamp.sim_time,
                input_age_ns: Some(started.since(sample.stamp.published)),
            },
        })
    }

    fn note_traffic(&self, account: &mut LoopAccount) {
        account.set_ipc(0, received([&self.state_in]));
        account.set_ipc(1, sent([&self.actuator_out]));
        account.set_ipc(2, received([&self.guidance_in]));
    }
}

/// Runs the autopilot of aircraft `vehicle` to the end of the run.
pub fn run(args: &ProcessArgs, vehicle: u32) -> Result<(), ProcessError> {
    let scenario = args.load_scenario()?;
    let timeline = Timeline::new(&scenario, args.duration_s(&scenario)?);
    let n = scenario.vehicles.len();
    if vehicle as usize >= n {
        return Err(ProcessError::Argument(format!(
            "--vehicle {vehicle}: the scenario has {n} aircraft"
        )));
    }
    let node = AutopilotNode::design(&scenario.aircraft, timeline.period_s())
        .map_err(ProcessError::failed("designing the autopilot"))?;
    let ipc = runtime::ipc::RunIpc::open(&args.namespace, &format!("autopilot_proc_{vehicle}"), n)?;
    executor::launch(args, &scenario, &ipc, |ipc, waking| {
        AutopilotProcess::open(ipc, node, vehicle, timeline, waking)
    })
}

/// The command line of `autopilot_proc`.
#[derive(Debug, clap::Parser)]
#[command(
    name = "autopilot_proc",
    version,
    about = "One aircraft's autopilot process"
)]
struct Cli {
    /// The aircraft (0 is the leader).
    #[arg(long)]
    vehicle: u32,
    #[command(flatten)]
    args: ProcessArgs,
}

/// `autopilot_proc`'s main: parses its command line, names the process, runs, and maps the
/// outcome to an exit status.
pub fn process_main() -> std::process::ExitCode {
    let cli = <Cli as clap::Parser>::parse();
    runtime::process::set_process_name(&format!("autopilot_{}", cli.vehicle));
    runtime::process::exit_code("autopilot_proc", run(&cli.args, cli.vehicle))
}
