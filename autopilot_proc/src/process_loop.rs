//! The autopilot process of one aircraft, or of several: the autopilot node
//! ([`AutopilotNode`]) of each behind the transport, run by the process executor
//! ([`runtime::executor`]). This module only connects the nodes to their ports; the autopilot
//! never sees a port or a clock.
//!
//! Released by its aircraft's state of tick k (a process serving several answers each
//! aircraft's state in turn), it takes the guidance the schedule names and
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
use runtime::process::{LauncherLink, ProcessArgs, ProcessError, now, traced_stamp};
use runtime::transport::{Publish, Receive, Transport, received, sent};
use shared::VehicleState;
use shared::failsafe::{Freshness, StalenessWatch};
use shared::loop_stats::{CycleTimes, LoopAccount};
use shared::samples::{ActuatorSample, GuidanceSample, LoopKind, VehicleStateSample};
use shared::schedule::{ACTUATOR_WINDOW_DIVISOR, GUIDANCE_STALE_PERIODS, Timeline};
use shared::time::MonoTime;
use shared::topic::Topic;

/// One aircraft's autopilot node behind its ports.
struct Autopilot1<X: Transport> {
    node: AutopilotNode,
    vehicle: u32,
    state_in: X::Subscriber<VehicleStateSample>,
    guidance_in: X::Subscriber<GuidanceSample>,
    actuator_out: X::Publisher<ActuatorSample>,
    /// Realtime: fresh while the guidance was planned from a recent state.
    guidance_watch: Option<StalenessWatch>,
    /// The state of the last cycle: what a warming dry run of the law flies.
    last_state: Option<VehicleState>,
}

/// What one aircraft's share of a cycle did: the tick it answered and its times.
struct Answered {
    tick: u64,
    times: CycleTimes,
}

impl<X: Transport> Autopilot1<X> {
    /// Answers the newest state of tick `next` or later (polled for until `window`) with this
    /// aircraft's command.
    fn answer<C: Clock>(
        &mut self,
        clock: &C,
        link: &mut LauncherLink,
        account: &mut LoopAccount,
        timeline: &Timeline,
        next: u64,
        window: MonoTime,
    ) -> Result<Answered, ProcessError> {
        let vehicle = self.vehicle;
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
        let due = timeline.guidance_due_at(k);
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
        let stale = self
            .guidance_watch
            .as_mut()
            .is_some_and(|w| w.assess(started) != Freshness::Fresh);
        let input = GuidanceInput {
            new: guidance.map(|g| g.command()),
            stale,
            state_untrusted: sample.untrusted(),
        };
        let actuators = self
            .node
            .step(&state, input)
            .map_err(|e| ProcessError::failed(format!("vehicle {vehicle}, tick {k}"))(e))?;
        // Its own sequence counts its commands (gaps are losses); the state it answers is the
        // source.
        let stamp = traced_stamp(
            self.actuator_out.published(),
            sample.stamp.sim_time,
            k,
            sample.stamp.published,
        );
        let publishing = now();
        self.actuator_out
            .publish(ActuatorSample::new(stamp, vehicle, &actuators))?;
        let finish = now();
        account.record_publish(finish.since(publishing));
        Ok(Answered {
            tick: k,
            times: CycleTimes {
                release: clock.reported_release(sample.stamp.published, started),
                start: started,
                finish,
                sim_time: sample.stamp.sim_time,
                input_age_ns: Some(started.since(sample.stamp.published)),
            },
        })
    }

    /// A dry run of the law on a copy and a loan given back unsent: its next answer's memory
    /// touched, nothing changed.
    fn warm(&mut self) {
        if let Some(state) = &self.last_state {
            let mut dry = self.node.clone();
            let _ = std::hint::black_box(dry.step(state, GuidanceInput::NONE));
        }
        let _ = self.guidance_in.queued();
        self.actuator_out.warm();
    }
}

/// The autopilots of one or more aircraft behind their ports: by default a process per
/// aircraft; one process serving several (`--vehicle 0,1,2`) is a deployment for a machine
/// with fewer cores than loops, where one poller answers every aircraft's state in turn. Its
/// deadline account covers all of them.
pub struct AutopilotProcess<X: Transport> {
    aircraft: Vec<Autopilot1<X>>,
    timeline: Timeline,
    /// Realtime: how long after its state's publication a command may reach the sim (ns).
    window_ns: u64,
}

impl<X: Transport> AutopilotProcess<X> {
    /// Opens each aircraft's ports on `transport` (`nodes`: the aircraft and its node): its
    /// state subscriber sleeps on an event when `waking.states`, its command publisher wakes the
    /// sim when `waking.commands`, its guidance subscriber sleeps until guidance comes when
    /// `waking.scheduled` (lockstep) and polls for the newest otherwise.
    pub fn open(
        transport: &X,
        nodes: Vec<(u32, AutopilotNode)>,
        timeline: Timeline,
        waking: Waking,
    ) -> Result<Self, ProcessError> {
        let aircraft = nodes
            .into_iter()
            .map(|(vehicle, node)| {
                Ok(Autopilot1 {
                    state_in: transport.subscriber(Topic::state(vehicle), waking.states)?,
                    guidance_in: transport
                        .subscriber(Topic::guidance(vehicle), waking.scheduled)?,
                    actuator_out: transport.publisher(Topic::actuator(vehicle), waking.commands)?,
                    guidance_watch: None,
                    last_state: None,
                    node,
                    vehicle,
                })
            })
            .collect::<Result<Vec<_>, ProcessError>>()?;
        if aircraft.is_empty() {
            return Err(ProcessError::Argument(
                "an autopilot process needs at least one aircraft".into(),
            ));
        }
        Ok(Self {
            aircraft,
            window_ns: timeline.period_ns() / ACTUATOR_WINDOW_DIVISOR,
            timeline,
        })
    }

    /// The process with an actuator window of `window_ns` (`--actuator-window-us`).
    pub fn with_window(mut self, window_ns: u64) -> Self {
        self.window_ns = window_ns;
        self
    }
}

impl<X: Transport> ProcessNode for AutopilotProcess<X> {
    fn spec(&self) -> NodeSpec {
        let period_s = self.timeline.period_s();
        NodeSpec {
            process: "autopilot_proc",
            kind: LoopKind::Autopilot,
            // Its first aircraft names it to the launcher.
            instance: self.aircraft[0].vehicle,
            period_s,
            // Released by its state's publication, it must answer within the sim's window.
            realtime_deadline_ns: self.window_ns,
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
        for a in &mut self.aircraft {
            a.guidance_watch = clock.staleness_watch(bound_ns, start.max(now()));
        }
    }

    fn input_queued(&self) -> Result<bool, ProcessError> {
        // The sim publishes every state of a tick back to back: the first one says the tick
        // has come.
        for a in &self.aircraft {
            if a.state_in.queued()? {
                return Ok(true);
            }
        }
        Ok(false)
    }

    fn warm(&mut self) {
        for a in &mut self.aircraft {
            a.warm();
        }
    }

    fn cycle<C: Clock>(&mut self, cx: CycleContext<'_, C>) -> Result<Cycle, ProcessError> {
        let CycleContext {
            clock,
            link,
            account,
            cycle: next,
            release: due,
        } = cx;
        // Polled for until the sim's actuator window closes: past it the answer is late anyway.
        // Overdue (the sim catching up), the window runs from now.
        let window = due.max(now()).plus(self.window_ns);
        let mut done: Option<Answered> = None;
        for a in &mut self.aircraft {
            let this = a.answer(clock, link, account, &self.timeline, next, window)?;
            // One cycle of all: released by its first state, finished with its last command,
            // its input as old as its oldest; it ran the newest tick any of them answered.
            done = Some(match done {
                None => this,
                Some(d) => Answered {
                    tick: d.tick.max(this.tick),
                    times: CycleTimes {
                        release: d.times.release.min(this.times.release),
                        start: d.times.start.min(this.times.start),
                        finish: this.times.finish,
                        sim_time: this.times.sim_time,
                        input_age_ns: d.times.input_age_ns.max(this.times.input_age_ns),
                    },
                },
            });
        }
        let watches = self
            .aircraft
            .iter()
            .filter_map(|a| a.guidance_watch.as_ref());
        account.note_failsafe(watches);
        // `open` refuses a process without aircraft.
        let Some(done) = done else {
            return Ok(Cycle::Skipped);
        };
        Ok(Cycle::Ran {
            cycle: done.tick,
            times: done.times,
        })
    }

    fn note_traffic(&self, account: &mut LoopAccount) {
        account.set_ipc(0, received(self.aircraft.iter().map(|a| &a.state_in)));
        account.set_ipc(1, sent(self.aircraft.iter().map(|a| &a.actuator_out)));
        account.set_ipc(2, received(self.aircraft.iter().map(|a| &a.guidance_in)));
    }
}

/// Runs the autopilots of aircraft `vehicles` (one, or several served by this one process) to
/// the end of the run.
pub fn run(args: &ProcessArgs, vehicles: &[u32]) -> Result<(), ProcessError> {
    let scenario = args.load_scenario()?;
    let timeline = Timeline::new(&scenario, args.duration_s(&scenario)?);
    let n = scenario.vehicles.len();
    if let Some(bad) = vehicles.iter().find(|&&v| v as usize >= n) {
        return Err(ProcessError::Argument(format!(
            "--vehicle {bad}: the scenario has {n} aircraft"
        )));
    }
    for (i, v) in vehicles.iter().enumerate() {
        if vehicles[..i].contains(v) {
            return Err(ProcessError::Argument(format!(
                "--vehicle names aircraft {v} twice"
            )));
        }
    }
    // Each aircraft's autopilot is designed from the model of its own airframe.
    let nodes = vehicles
        .iter()
        .map(|&v| {
            AutopilotNode::design(&scenario.airframes[v as usize].model, timeline.period_s())
                .map(|node| (v, node))
                .map_err(ProcessError::failed("designing the autopilot"))
        })
        .collect::<Result<_, _>>()?;
    let window_ns = args.actuator_window_ns(&timeline)?;
    let ipc = runtime::ipc::RunIpc::open(&args.namespace, &process_name(vehicles), n)?;
    executor::launch(args, &scenario, &ipc, |ipc, waking| {
        AutopilotProcess::open(ipc, nodes, timeline, waking).map(|p| p.with_window(window_ns))
    })
}

/// `autopilot_proc_0`, or `autopilot_proc_0_1_2` for a process serving several aircraft.
fn process_name(vehicles: &[u32]) -> String {
    let mut name = String::from("autopilot_proc");
    for v in vehicles {
        name.push_str(&format!("_{v}"));
    }
    name
}

/// The command line of `autopilot_proc`.
#[derive(Debug, clap::Parser)]
#[command(
    name = "autopilot_proc",
    version,
    about = "The autopilot process of one aircraft, or of several"
)]
struct Cli {
    /// The aircraft (0 is the leader); several (`--vehicle 0,1,2`) for one process serving
    /// them all.
    #[arg(long = "vehicle", value_delimiter = ',', required = true)]
    vehicles: Vec<u32>,
    #[command(flatten)]
    args: ProcessArgs,
}

/// `autopilot_proc`'s main: parses its command line, names the process, runs, and maps the
/// outcome to an exit status.
pub fn process_main() -> std::process::ExitCode {
    let cli = <Cli as clap::Parser>::parse();
    let name = process_name(&cli.vehicles).replacen("autopilot_proc", "autopilot", 1);
    runtime::process::set_process_name(&name);
    runtime::process::exit_code("autopilot_proc", run(&cli.args, &cli.vehicles))
}
