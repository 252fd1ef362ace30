//! The MPC process: the formation MPC node ([`FormationMpc`]) behind the transport, for the
//! whole formation (centralized) or for one aircraft (decentralized, one process per aircraft),
//! run by the process executor ([`runtime::executor`]). This module only connects the node to
//! its ports; the controller never sees a port or a clock.
//!
//! Cycle c runs at tick m = c T_mpc / T_ap. It plans from every aircraft's state of one tick
//! and, when it plans for one aircraft, the others' plans of the previous cycle; then it
//! publishes each owned aircraft's guidance (in force one compute delay later), its plan, and
//! the cycle's solve records. Lockstep waits for the states of tick m and the plans of the
//! cycle before. Realtime releases cycle c at t_0 + c T_mpc, plans from the newest states and
//! plans, and a cycle that overruns skips to the next release still ahead, counting what it
//! skipped. A cycle whose newest states are older than half a period (the sim dead or hung)
//! does not plan (its fail-safe, counted). A restarted MPC (`--join-at-ns`) joins at the first
//! release still ahead.

use mpc::exchange::PlanLinks;
use mpc::published::{path_sample, plan_from_sample_into};
use mpc::{AltitudeLoopModel, FormationMpc, MpcOutput, TimedPlan};
use runtime::executor::{
    self, Clock, Cycle, CycleContext, NodeSpec, Overrun, ProcessNode, Release, Wake, Waking,
};
use runtime::process::{ProcessArgs, ProcessError, now, traced_stamp};
use runtime::transport::{Publish, Transport, received, sent};
use shared::VehicleState;
use shared::failsafe::{Freshness, StalenessWatch};
use shared::limits::MAX_VEHICLES;
use shared::loop_stats::{CycleTimes, LoopAccount};
use shared::samples::{
    GuidanceSample, LoopKind, MAX_SOLVES, MpcCycleSample, NeighbourRecord, PredictedPathSample,
    Stamp, VehicleStateSample,
};
use shared::scenario::MpcMode;
use shared::schedule::{Schedule, Timeline};
use shared::time::{MonoTime, SimTime};
use shared::topic::Topic;

/// The MPC node behind its ports.
pub struct MpcProcess<X: Transport> {
    mpc: FormationMpc,
    owned: Vec<u32>,
    instance: u32,
    timeline: Timeline,
    states_in: Vec<X::Subscriber<VehicleStateSample>>,
    /// The others' plans, when this process plans for one aircraft only.
    paths_in: Vec<(usize, X::Subscriber<PredictedPathSample>)>,
    guidance_out: Vec<X::Publisher<GuidanceSample>>,
    path_out: Vec<X::Publisher<PredictedPathSample>>,
    cycles_out: X::Publisher<MpcCycleSample>,
    /// Realtime: fresh while the newest states are recent.
    state_watch: Option<StalenessWatch>,
    newest: Vec<Option<VehicleStateSample>>,
    states: Vec<VehicleState>,
    stamps: Vec<Stamp>,
    /// The cycle's output and the last plan received, kept so that a cycle makes no heap call.
    out: MpcOutput,
    received_plan: TimedPlan,
    /// With the scenario's link model: the links into the aircraft planned here, which every
    /// plan received goes through before the MPC sees it.
    plan_links: Option<PlanLinks>,
    compute_delay_s: f64,
    /// Decentralized: this cycle's record of each other aircraft (its cycle record carries it,
    /// so that the launcher keeps the run's link statistics as the in-process run does).
    neighbour_records: [NeighbourRecord; MAX_VEHICLES],
}

impl<X: Transport> MpcProcess<X> {
    /// Opens the ports of `mpc` (planning for every aircraft, or, `vehicle`, for one) on
    /// `transport`; its subscribers of states and plans sleep until those come when
    /// `waking.scheduled` (lockstep), and poll for the newest otherwise (realtime, released by
    /// its clock). Its guidance and plans wake their subscribers then too.
    pub fn open(
        transport: &X,
        mpc: FormationMpc,
        vehicle: Option<u32>,
        timeline: Timeline,
        waking: Waking,
        scenario: &shared::Scenario,
    ) -> Result<Self, ProcessError> {
        let waits = waking.scheduled;
        let n = mpc.plans().len() as u32;
        let owned: Vec<u32> = mpc.owned().iter().map(|&i| i as u32).collect();
        Ok(Self {
            states_in: (0..n)
                .map(|j| transport.subscriber(Topic::state(j), waits))
                .collect::<Result<_, _>>()?,
            paths_in: match vehicle {
                Some(v) => (0..n)
                    .filter(|&j| j != v)
                    .map(|j| Ok((j as usize, transport.subscriber(Topic::path(j), waits)?)))
                    .collect::<Result<_, ProcessError>>()?,
                None => Vec::new(),
            },
            guidance_out: owned
                .iter()
                .map(|&i| transport.publisher(Topic::guidance(i), waits))
                .collect::<Result<_, _>>()?,
            path_out: owned
                .iter()
                .map(|&i| transport.publisher(Topic::path(i), waits))
                .collect::<Result<_, _>>()?,
            cycles_out: transport.publisher(Topic::mpc_cycles(vehicle.unwrap_or(0)), false)?,
            state_watch: None,
            newest: vec![None; n as usize],
            states: Vec::with_capacity(n as usize),
            stamps: Vec::with_capacity(n as usize),
            out: MpcOutput::default(),
            received_plan: TimedPlan::default(),
            plan_links: scenario
                .links
                .as_ref()
                .filter(|_| vehicle.is_some())
                .map(|table| PlanLinks::new(table, n as usize, mpc.owned())),
            compute_delay_s: scenario.mpc.compute_delay_s,
            neighbour_records: [NeighbourRecord::default(); MAX_VEHICLES],
            instance: vehicle.unwrap_or(0),
            owned,
            mpc,
            timeline,
        })
    }

    /// Publishes cycle `cycle`'s guidance, plans and solve records, planned at tick `m`.
    fn publish(
        &mut self,
        cycle: u64,
        m: u64,
        out: &mpc::MpcOutput,
        compute_ns: u64,
    ) -> Result<(u64, u64), ProcessError> {
        let sim_time = self.stamps[0].sim_time;
        let effective = SimTime::from_secs(out.effective_time_s);
        for (idx, &v) in self.owned.iter().enumerate() {
            // Each command's own sequence counts this outbox's samples (a skipped release is
            // not a loss); the state tick it was planned from is the source.
            let stamp = traced_stamp(
                self.guidance_out[idx].published(),
                sim_time,
                m,
                self.stamps[v as usize].published,
            );
            self.guidance_out[idx].publish(GuidanceSample::new(
                stamp,
                v,
                effective,
                &out.commands[idx],
            ))?;
            let path = match &self.mpc.plans()[v as usize] {
                Some(plan) => path_sample(stamp, v, plan)
                    .map_err(|e| ProcessError::failed(format!("vehicle {v}'s path"))(e))?,
                None => PredictedPathSample::empty(stamp, v),
            };
            self.path_out[idx].publish(path)?;
        }
        let mut record = MpcCycleSample {
            stamp: traced_stamp(cycle, sim_time, m, self.stamps[0].published),
            instance: self.instance,
            solves: out.solves.len().min(MAX_SOLVES) as u32,
            compute_ns,
            ..MpcCycleSample::default()
        };
        // Decentralized (it takes the others' plans): what it knew of each.
        if !self.paths_in.is_empty() {
            let me = self.instance as usize;
            for (j, r) in self.neighbour_records.iter_mut().enumerate() {
                r.held = 0;
                r.aged = 0;
                r.age_s = 0.0;
                if let Some(c) = self.plan_links.as_ref().and_then(|l| l.count(j, me)) {
                    r.count = c;
                }
            }
            for u in out.neighbours.iter().filter(|u| u.aircraft == me) {
                if let Some(r) = self.neighbour_records.get_mut(u.neighbour) {
                    r.held = 1;
                    r.aged = u32::from(u.age_s.is_some());
                    r.age_s = u.age_s.unwrap_or(0.0);
                }
            }
            record.neighbours = self.neighbour_records;
        }
        let (mut failures, mut iterations_max) = (0, 0);
        for (s, r) in out.solves.iter().take(MAX_SOLVES).enumerate() {
            record.solved[s] = u32::from(r.solved);
            record.iterations[s] = r.iterations;
            record.max_slack_m[s] = r.max_slack_m;
            record.solver_time_s[s] = r.solver_time_s;
            failures += u64::from(!r.solved);
            iterations_max = iterations_max.max(u64::from(r.iterations));
        }
        self.cycles_out.publish(record)?;
        Ok((failures, iterations_max))
    }
}

impl<X: Transport> ProcessNode for MpcProcess<X> {
    fn spec(&self) -> NodeSpec {
        NodeSpec {
            process: "mpc_proc",
            kind: LoopKind::Mpc,
            instance: self.instance,
            period_s: self.timeline.mpc_period_s(),
            realtime_deadline_ns: self.timeline.mpc_period_ns(),
            release: Release::Clocked {
                overrun: Overrun::Skip,
                paces_recording: false,
            },
            // Its lateness is microseconds on a 100 ms period: no core is spent polling for it.
            wake: Wake::Sleep,
            cycles: self.timeline.mpc_cycles(),
        }
    }

    fn started<C: Clock>(&mut self, clock: &C, start: MonoTime) {
        // A cycle whose newest states are older than half an MPC period (the sim dead or hung)
        // does not plan; the autopilots then fall back on their fail-safe.
        self.state_watch =
            clock.staleness_watch(self.timeline.mpc_period_ns() / 2, start.max(now()));
    }

    fn join_cycle(&self, schedule: &Schedule, now: MonoTime) -> u64 {
        // A restarted MPC joins at the first release still ahead.
        schedule.first_at_or_after(now)
    }

    fn cycle<C: Clock>(&mut self, cx: CycleContext<'_, C>) -> Result<Cycle, ProcessError> {
        let CycleContext {
            clock,
            link,
            account,
            cycle,
            release,
        } = cx;
        let scheduled = self.timeline.mpc_tick(cycle);
        let half_period_ns = self.timeline.mpc_period_ns() / 2;
        // Realtime: every aircraft's newest state, all of one tick (the sim publishes them
        // together; a cycle released between two of them waits, at most half a period, for
        // the rest).
        let gathered = clock.gather(
            &mut self.states_in,
            &mut self.newest,
            link,
            scheduled,
            release.plus(half_period_ns),
            |j| format!("vehicle {j}'s state of tick {scheduled}"),
        )?;
        if let Some(watch) = self.state_watch.as_mut() {
            if let Some(oldest) = self
                .newest
                .iter()
                .flatten()
                .map(|s| s.stamp.published)
                .min()
                && gathered.is_some()
            {
                watch.fresh(oldest);
            }
            let fresh = watch.assess(now()) == Freshness::Fresh;
            account.note_failsafe([&*watch]);
            if !fresh {
                return Ok(Cycle::Skipped);
            }
        }
        // Nothing to plan from: the cycle is skipped.
        let Some(m) = gathered else {
            return Ok(Cycle::Skipped);
        };
        self.states.clear();
        self.stamps.clear();
        for s in self.newest.iter().flatten() {
            self.states.push(s.state());
            self.stamps.push(s.stamp);
        }
        // The others' plans of the cycle before (lockstep), or their newest (realtime).
        let previous = m.checked_sub(self.timeline.ticks_per_mpc_cycle());
        for r in &mut self.neighbour_records {
            r.fate = 0;
        }
        let records = &mut self.neighbour_records;
        for (j, inbox) in self.paths_in.iter_mut() {
            let j = *j;
            let plan = clock.scheduled_input(
                inbox,
                link,
                previous.is_some(),
                || {
                    format!(
                        "vehicle {j}'s plan of the MPC cycle at tick {}",
                        previous.unwrap_or_default()
                    )
                },
                |p| Some(p.stamp.source_seq) == previous,
            )?;
            if let Some(p) = plan
                && p.steps > 0
            {
                plan_from_sample_into(&p, &mut self.received_plan);
                match self.plan_links.as_mut() {
                    // Over the link model: judged, and held until due (below).
                    Some(links) => {
                        let planned_at = p.stamp.source_seq;
                        let sent_at = clock
                            .link_time(self.timeline.effective_tick(planned_at), p.stamp.published);
                        let unit_s = clock.link_unit_s(self.timeline.period_s());
                        let sent_s = PlanLinks::sent_time_s(
                            &self.timeline,
                            self.compute_delay_s,
                            planned_at,
                        );
                        links.offer(
                            &self.timeline,
                            self.compute_delay_s,
                            j,
                            planned_at,
                            &self.received_plan,
                            &self.mpc,
                            sent_at,
                            unit_s,
                            |_, fate| {
                                if let Some(r) = records.get_mut(j) {
                                    r.set_fate(&fate, sent_s);
                                }
                            },
                        );
                    }
                    None => self
                        .mpc
                        .set_published_plan(j, &self.received_plan)
                        .map_err(|e| ProcessError::failed(format!("vehicle {j}'s plan"))(e))?,
                }
            }
        }
        if let Some(links) = self.plan_links.as_mut() {
            let now_units = clock.link_time(m, now());
            links
                .deliver_due(now_units, &mut self.mpc)
                .map_err(|e| ProcessError::failed("a plan over its link".to_string())(e))?;
        }
        let started = now();
        self.mpc
            .step_into(self.timeline.time_s(m), &self.states, &mut self.out)
            .map_err(|e| ProcessError::failed(format!("MPC cycle at tick {m}"))(e))?;
        let computed = now();
        let out = std::mem::take(&mut self.out);
        let published = self.publish(cycle, m, &out, computed.since(started));
        self.out = out;
        account.record_publish(now().since(computed));
        let (failures, iterations_max) = published?;
        account.record_solves(self.out.solves.len() as u64, failures, iterations_max);
        let oldest = self
            .stamps
            .iter()
            .map(|s| s.published)
            .min()
            .unwrap_or(started);
        Ok(Cycle::Ran {
            cycle,
            times: CycleTimes {
                release: clock.reported_release(release, started),
                start: started,
                finish: now(),
                sim_time: self.stamps[0].sim_time,
                input_age_ns: Some(started.since(oldest)),
            },
        })
    }

    fn note_traffic(&self, account: &mut LoopAccount) {
        account.set_ipc(0, received(&self.states_in));
        account.set_ipc(2, sent(&self.guidance_out));
        let mut paths = received(self.paths_in.iter().map(|(_, p)| p));
        paths.published = sent(&self.path_out).published;
        account.set_ipc(3, paths);
    }
}

/// Runs the MPC to the end of the run: for every aircraft (`vehicle` None, centralized or
/// decentralized in one process) or for aircraft `vehicle` alone (decentralized).
pub fn run(
    args: &ProcessArgs,
    vehicle: Option<u32>,
    altitude_loop: AltitudeLoopModel,
) -> Result<(), ProcessError> {
    let scenario = args.load_scenario()?;
    let timeline = Timeline::new(&scenario, args.duration_s(&scenario)?);
    let n = scenario.vehicles.len();
    if !altitude_loop.is_valid() {
        return Err(ProcessError::Argument(format!(
            "--altitude-loop: every number must be finite and > 0, got {altitude_loop:?}"
        )));
    }
    let mpc = match vehicle {
        None => FormationMpc::new(&scenario, altitude_loop),
        Some(v) if scenario.mpc.mode == MpcMode::Decentralized && (v as usize) < n => {
            FormationMpc::for_aircraft(&scenario, altitude_loop, v as usize)
        }
        Some(v) => {
            return Err(ProcessError::Argument(format!(
                "--vehicle {v}: needs a decentralized scenario with more than {v} aircraft"
            )));
        }
    }
    .map_err(ProcessError::failed("building the MPC"))?;
    let mut mpc = mpc;
    mpc.set_stopwatch(runtime::clock::now_s);
    let name = match vehicle {
        Some(v) => format!("mpc_proc_{v}"),
        None => "mpc_proc".to_string(),
    };
    let ipc = runtime::ipc::RunIpc::open(&args.namespace, &name, n)?;
    executor::launch(args, &scenario, &ipc, |ipc, waking| {
        MpcProcess::open(ipc, mpc, vehicle, timeline, waking, &scenario)
    })
}

/// The command line of `mpc_proc`.
#[derive(Debug, clap::Parser)]
#[command(name = "mpc_proc", version, about = "The formation MPC process")]
struct Cli {
    /// Plan for this aircraft only (decentralized); without it, for all.
    #[arg(long)]
    vehicle: Option<u32>,
    /// The autopilot's closed altitude loop, as the MPC's guidance model takes it: natural
    /// frequency (rad/s), damping, band half-width (m). The launcher computes it from the
    /// autopilot's design and passes it here, so this process links no autopilot.
    #[arg(
        long,
        value_name = "WN,ZETA,BAND",
        value_delimiter = ',',
        required = true
    )]
    altitude_loop: Vec<f64>,
    #[command(flatten)]
    args: ProcessArgs,
}

/// `mpc_proc`'s main: parses its command line, names the process, runs, and maps the outcome to
/// an exit status.
pub fn process_main() -> std::process::ExitCode {
    let cli = <Cli as clap::Parser>::parse();
    runtime::process::set_process_name(&match cli.vehicle {
        Some(v) => format!("mpc_{v}"),
        None => "mpc".to_string(),
    });
    let outcome = match cli.altitude_loop[..] {
        [natural_frequency_rps, damping, band_m] => run(
            &cli.args,
            cli.vehicle,
            AltitudeLoopModel {
                natural_frequency_rps,
                damping,
                band_m,
            },
        ),
        _ => Err(ProcessError::Argument(format!(
            "--altitude-loop takes three numbers (WN,ZETA,BAND), got {}",
            cli.altitude_loop.len()
        ))),
    };
    runtime::process::exit_code("mpc_proc", outcome)
}
