//! The sim process: the plant node ([`plant::Fleet`]) behind the transport, run by the process
//! executor ([`runtime::executor`]). This module only connects the node to its ports; the plant
//! never sees a port or a clock.
//!
//! The sim is the clock master. At tick k it publishes every aircraft's state (seq k), takes
//! each autopilot's actuator command computed from it, and advances each plant one autopilot
//! period under its command. Lockstep waits for every command, and keeps within
//! [`shared::schedule::RECORD_WINDOW`] ticks of the launcher's recording so the recording loses
//! nothing. Realtime releases tick k at t_0 + k T, waits for each command up to
//! `T / ACTUATOR_WINDOW_DIVISOR` after it published the states (the autopilot's deadline), holds the
//! previous command for one that is late (counted), and flies the trim controls of an aircraft
//! without a fresh command for [`ACTUATOR_STALE_PERIODS`] periods (its fail-safe, counted).

use plant::{Controls, Fleet};
use runtime::executor::{
    self, Clock, Cycle, CycleContext, NodeSpec, Overrun, ProcessNode, Release, Wake, Waking,
};
use runtime::process::{ProcessArgs, ProcessError, now, untraced_stamp};
use runtime::transport::{Publish, Receive, Transport, received, sent};
use shared::failsafe::{Freshness, StalenessWatch};
use shared::loop_stats::{CycleTimes, LoopAccount};
use shared::samples::{ActuatorSample, LoopKind, PlantCheckpointSample, VehicleStateSample};
use shared::schedule::{ACTUATOR_STALE_PERIODS, ACTUATOR_WINDOW_DIVISOR, Schedule, Timeline};
use shared::time::MonoTime;
use shared::topic::{Sample, Topic};
use std::io::Read;

/// The plant node behind its ports.
pub struct SimNode<X: Transport> {
    fleet: Fleet,
    timeline: Timeline,
    states: Vec<X::Publisher<VehicleStateSample>>,
    /// With sensors: each aircraft's true state, for the launcher's recording (its controllers
    /// read the estimate on `states`).
    truths: Vec<X::Publisher<VehicleStateSample>>,
    /// Each aircraft's plant checkpoint after every period, for the launcher to resume a
    /// restarted sim from.
    checkpoints: Vec<X::Publisher<PlantCheckpointSample>>,
    actuators: Vec<X::Subscriber<ActuatorSample>>,
    /// Realtime: one per aircraft, fresh while its commands answer recent states.
    watches: Vec<StalenessWatch>,
    /// This tick's controls, one per aircraft.
    controls: Vec<Controls>,
    /// Realtime: how long after the states' publication a command may come (ns).
    window_ns: u64,
    /// A restarted sim: the tick its fleet was restored at, until its first cycle flies the
    /// aircraft on from there to the tick it joins at.
    resume_tick: Option<u64>,
}

impl<X: Transport> SimNode<X> {
    /// The node with an actuator window of `window_ns` (`--actuator-window-us`).
    pub fn with_window(mut self, window_ns: u64) -> Self {
        self.window_ns = window_ns;
        self
    }

    /// The node of a restarted sim whose fleet holds the state of tick `tick` (restored from
    /// the checkpoints): its first cycle flies every aircraft on from there, with no command
    /// (held, then trim: the sim's fail-safe rule), to the tick it joins at.
    pub fn resumed_at(mut self, tick: u64) -> Self {
        self.resume_tick = Some(tick);
        self
    }

    /// Opens the node's ports on `transport`: a state publisher and an actuator subscriber
    /// per aircraft, waking the autopilots when `waking.states` and woken by their commands when
    /// `waking.commands`.
    pub fn open(
        transport: &X,
        fleet: Fleet,
        timeline: Timeline,
        waking: Waking,
    ) -> Result<Self, ProcessError> {
        let n = fleet.len() as u32;
        Ok(Self {
            states: (0..n)
                .map(|i| transport.publisher(Topic::state(i), waking.states))
                .collect::<Result<_, _>>()?,
            truths: (0..n)
                .filter(|_| fleet.has_sensors())
                .map(|i| transport.publisher(Topic::truth(i), false))
                .collect::<Result<_, _>>()?,
            checkpoints: (0..n)
                .map(|i| transport.publisher(Topic::checkpoint(i), false))
                .collect::<Result<_, _>>()?,
            actuators: (0..n)
                .map(|i| transport.subscriber(Topic::actuator(i), waking.commands))
                .collect::<Result<_, _>>()?,
            watches: Vec::new(),
            controls: vec![Controls::Hold; fleet.len()],
            window_ns: timeline.period_ns() / ACTUATOR_WINDOW_DIVISOR,
            resume_tick: None,
            fleet,
            timeline,
        })
    }
}

impl<X: Transport> ProcessNode for SimNode<X> {
    fn spec(&self) -> NodeSpec {
        NodeSpec {
            process: "sim_proc",
            kind: LoopKind::Sim,
            instance: 0,
            period_s: self.timeline.period_s(),
            realtime_deadline_ns: self.timeline.period_ns(),
            release: Release::Clocked {
                overrun: Overrun::RunLate,
                paces_recording: true,
            },
            // Its states go out on the microsecond of their release.
            wake: Wake::SleepThenPoll,
            cycles: self.timeline.ticks(),
        }
    }

    fn started<C: Clock>(&mut self, clock: &C, start: MonoTime) {
        let bound_ns = ACTUATOR_STALE_PERIODS * self.timeline.period_ns();
        self.watches = (0..self.fleet.len())
            .filter_map(|_| clock.staleness_watch(bound_ns, start))
            .collect();
    }

    fn join_cycle(&self, schedule: &Schedule, now: MonoTime) -> u64 {
        // A restarted sim joins at the first release still ahead, never before its fleet.
        schedule
            .first_at_or_after(now)
            .max(self.resume_tick.unwrap_or(0))
    }

    fn warm(&mut self) {
        for out in &mut self.states {
            out.warm();
        }
        for out in &mut self.checkpoints {
            out.warm();
        }
        for inbox in &self.actuators {
            let _ = inbox.queued();
        }
    }

    fn cycle<C: Clock>(&mut self, cx: CycleContext<'_, C>) -> Result<Cycle, ProcessError> {
        let CycleContext {
            clock,
            link,
            account,
            cycle: k,
            release,
        } = cx;
        let started = now();
        let sim_time = self.timeline.sim_time(k);
        // Restarted: the aircraft flew on while no sim ran them, as a live sim would have
        // flown them without commands.
        if let Some(from) = self.resume_tick.take() {
            for i in 0..self.fleet.len() {
                self.fleet
                    .coast(i, k.saturating_sub(from), ACTUATOR_STALE_PERIODS)
                    .map_err(|e| ProcessError::failed(format!("resuming at tick {k}"))(e))?;
            }
        }
        for (i, out) in self.states.iter_mut().enumerate() {
            let state = self.fleet.state(i);
            out.publish(
                VehicleStateSample::new(untraced_stamp(k, sim_time), i as u32, &state)
                    .trusted_if(self.fleet.nav_trusted(i)),
            )?;
        }
        for (i, out) in self.truths.iter_mut().enumerate() {
            let truth = self.fleet.truth(i);
            out.publish(VehicleStateSample::new(
                untraced_stamp(k, sim_time),
                i as u32,
                &truth,
            ))?;
        }
        // In lockstep the cycle's own work is publishing and stepping; the waits for the
        // autopilots are the other processes' time and are left out.
        let mut own_ns = now().since(started);
        account.record_publish(own_ns);
        let mut oldest_input: Option<MonoTime> = None;
        // The autopilots get their window from the states' publication: a sim that woke late
        // (or catches up after a stall) does not take its own lateness out of their time.
        let window = started.max(release).plus(self.window_ns);
        // Every command is taken before any aircraft is flown, so that no command waits on
        // another aircraft's physics.
        for (i, inbox) in self.actuators.iter_mut().enumerate() {
            // Every command is counted in the latency when the sim takes it, also one that
            // comes too late for its tick (taken, and dropped, in the next).
            let command = clock.input_by(
                inbox,
                link,
                window,
                || format!("vehicle {i}'s actuator command for tick {k}"),
                |s| {
                    if s.stamp.source_seq != k {
                        account.record_latency(now().since(s.stamp.source_published));
                    }
                    s.stamp.source_seq == k
                },
            )?;
            self.controls[i] = match command {
                Some(c) => {
                    account.record_latency(now().since(c.stamp.source_published));
                    oldest_input =
                        Some(oldest_input.map_or(c.stamp.published, |o| o.min(c.stamp.published)));
                    if let Some(w) = self.watches.get_mut(i) {
                        w.fresh(c.stamp.source_published);
                    }
                    Controls::Command(c.command())
                }
                // Too late for this period: the previous command is held.
                None => {
                    account.count_late_input();
                    Controls::Hold
                }
            };
        }
        let stepping = now();
        for (i, &controls) in self.controls.iter().enumerate() {
            // No fresh command for several periods: the aircraft flies its trim.
            let stale = self
                .watches
                .get_mut(i)
                .is_some_and(|w| w.assess(release) != Freshness::Fresh);
            let controls = if stale { Controls::Trim } else { controls };
            self.fleet
                .fly_period(i, controls)
                .map_err(|e| ProcessError::failed(format!("tick {k}"))(e))?;
        }
        // Each aircraft as it now stands, at tick k + 1: what a restart resumes from.
        let next = untraced_stamp(k + 1, self.timeline.sim_time(k + 1));
        for (i, out) in self.checkpoints.iter_mut().enumerate() {
            out.publish(self.fleet.checkpoint(i, next))?;
        }
        own_ns += now().since(stepping);
        account.note_failsafe(&self.watches);
        Ok(Cycle::Ran {
            cycle: k,
            times: CycleTimes {
                release,
                start: started,
                finish: clock.reported_finish(started, own_ns),
                sim_time,
                // A cycle that took no command has no input age (it held the last one).
                input_age_ns: oldest_input.map(|o| now().since(o)),
            },
        })
    }

    fn note_traffic(&self, account: &mut LoopAccount) {
        account.set_ipc(0, sent(&self.states));
        account.set_ipc(1, received(&self.actuators));
    }

    fn finished(&self) {
        let refused = self.fleet.refused_commands();
        if refused > 0 {
            eprintln!("sim_proc: {refused} actuator commands refused by the plant");
        }
    }
}

/// Runs the sim process to the end of the run; `Ok` after a clean finish. A restart
/// (`--join-at-ns`) must be given every aircraft's checkpoint on `resume` (the launcher writes
/// them to its stdin): the fleet flies on from them.
pub fn run(args: &ProcessArgs, resume: Option<&mut dyn std::io::Read>) -> Result<(), ProcessError> {
    let scenario = args.load_scenario()?;
    let timeline = Timeline::new(&scenario, args.duration_s(&scenario)?);
    let mut fleet = Fleet::start(&scenario).map_err(ProcessError::failed("building the plants"))?;
    let resumed = match (args.join_at_ns, resume) {
        (None, None) => None,
        (Some(_), Some(input)) => Some(restore(&mut fleet, input)?),
        (Some(_), None) => {
            return Err(ProcessError::Argument(
                "sim_proc rejoins a run only with --resume: it holds the aircraft, and needs \
                 their checkpoints to fly them on"
                    .into(),
            ));
        }
        (None, Some(_)) => {
            return Err(ProcessError::Argument(
                "--resume is for a restart into a run already flying (--join-at-ns)".into(),
            ));
        }
    };
    let window_ns = args.actuator_window_ns(&timeline)?;
    let ipc = runtime::ipc::RunIpc::open(&args.namespace, "sim_proc", fleet.len())?;
    executor::launch(args, &scenario, &ipc, |ipc, waking| {
        SimNode::open(ipc, fleet, timeline, waking).map(|node| {
            let node = node.with_window(window_ns);
            match resumed {
                Some(tick) => node.resumed_at(tick),
                None => node,
            }
        })
    })
}

/// Reads every aircraft's checkpoint from `input` (their samples' bytes, one after another, as
/// the launcher writes them), checks them and restores `fleet` from them; returns their tick.
fn restore(fleet: &mut Fleet, input: &mut dyn std::io::Read) -> Result<u64, ProcessError> {
    let n = fleet.len();
    let size = std::mem::size_of::<PlantCheckpointSample>();
    let mut bytes = Vec::with_capacity(n * size);
    input
        .take((n * size + 1) as u64)
        .read_to_end(&mut bytes)
        .map_err(|e| ProcessError::Argument(format!("--resume: reading the checkpoints: {e}")))?;
    if bytes.len() != n * size {
        return Err(ProcessError::Argument(format!(
            "--resume: {} bytes of checkpoints, not {n} of {size} bytes",
            bytes.len()
        )));
    }
    let mut tick = None;
    let mut seen = vec![false; n];
    for chunk in bytes.chunks_exact(size) {
        let c = PlantCheckpointSample::from_bytes(chunk)
            .ok_or_else(|| ProcessError::Argument("--resume: a short checkpoint".into()))?;
        c.validate(n)
            .map_err(|e| ProcessError::Argument(format!("--resume: a checkpoint: {e}")))?;
        let i = c.vehicle as usize;
        if std::mem::replace(&mut seen[i], true) {
            return Err(ProcessError::Argument(format!(
                "--resume: aircraft {i}'s checkpoint twice"
            )));
        }
        if *tick.get_or_insert(c.stamp.seq) != c.stamp.seq {
            return Err(ProcessError::Argument(format!(
                "--resume: checkpoints of ticks {} and {}",
                tick.unwrap_or(0),
                c.stamp.seq
            )));
        }
        fleet
            .restore(&c)
            .map_err(|e| ProcessError::Argument(format!("--resume: {e}")))?;
    }
    tick.ok_or_else(|| ProcessError::Argument("--resume: no checkpoint".into()))
}

/// The command line of `sim_proc`.
#[derive(Debug, clap::Parser)]
#[command(
    name = "sim_proc",
    version,
    about = "The plant process of the formation stack"
)]
struct Cli {
    #[command(flatten)]
    args: ProcessArgs,
    /// With --join-at-ns: read every aircraft's checkpoint from stdin (the launcher writes the
    /// newest it has) and fly the aircraft on from them.
    #[arg(long, requires = "join_at_ns")]
    resume: bool,
}

/// `sim_proc`'s main: parses its command line, names the process, runs, and maps the outcome to
/// an exit status.
pub fn process_main() -> std::process::ExitCode {
    let cli = <Cli as clap::Parser>::parse();
    runtime::process::set_process_name("sim_proc");
    let mut stdin = std::io::stdin();
    let resume = cli.resume.then_some(&mut stdin as &mut dyn std::io::Read);
    runtime::process::exit_code("sim_proc", run(&cli.args, resume))
}
