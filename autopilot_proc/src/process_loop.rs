//! The autopilot process of one aircraft: [`Autopilot`] behind iceoryx2. The thin IO loop around
//! the pure autopilot, which never sees IPC or a clock.
//!
//! Lockstep: at tick k it waits for its aircraft's state of tick k; if an MPC command takes
//! effect at tick k (the MPC cycle of tick m, effective one compute delay later, as in the
//! in-process run) it waits for the guidance computed from tick m; then it steps the autopilot and
//! publishes the actuator command, stamped with the state it answers.
//!
//! Realtime: released by the arrival of its state (an event wake-up), it takes the newest
//! guidance that has arrived and answers at once; its deadline is the sim's actuator window.
//! Guidance planned from a state older than [`GUIDANCE_STALE_PERIODS`] MPC periods is stale: the
//! autopilot then holds wings level at its altitude and airspeed (its fail-safe, counted) until
//! fresh guidance comes.

use autopilot::Autopilot;
use autopilot::DesignParams;
use runtime::ipc::{Checked, Outbox, RunIpc, traffic};
use runtime::process::{
    ClockArg, LauncherLink, ProcessArgs, ProcessError, finish, heartbeat_every, monotonic_ns,
    publish_stats, wait_for,
};
use shared::GuidanceCommand;
use shared::failsafe::{Freshness, StalenessWatch};
use shared::loop_stats::{CycleTimes, LoopAccount};
use shared::samples::{
    ActuatorSample, GuidanceSample, LoopKind, Stamp, VehicleStateSample, sim_time_to_ns,
};
use shared::schedule::{ACTUATOR_WINDOW_DIVISOR, GUIDANCE_STALE_PERIODS, effective_tick};
use shared::topic::Topic;

/// Runs the autopilot of aircraft `vehicle` to the end of the run.
pub fn run(args: &ProcessArgs, vehicle: u32) -> Result<(), ProcessError> {
    let scenario = args.load_scenario()?;
    let duration_s = args.duration_s(&scenario)?;
    let timeout = args.timeout()?;
    let realtime = args.clock == ClockArg::Realtime;
    let n = scenario.vehicles.len();
    if vehicle as usize >= n {
        return Err(ProcessError::Argument(format!(
            "--vehicle {vehicle}: the scenario has {n} aircraft"
        )));
    }
    let period_s = scenario.rates.autopilot_period_s;
    let period_ns = sim_time_to_ns(period_s);
    let mpc_every = scenario.rates.autopilot_periods_per_mpc_period();
    let mut autopilot = Autopilot::new(&scenario.aircraft, &DesignParams::default(), period_s)
        .map_err(ProcessError::failed("designing the autopilot"))?;

    let ipc = RunIpc::open(&args.namespace, &format!("autopilot_proc_{vehicle}"), n)?;
    let mut state_in = ipc.subscriber::<VehicleStateSample>(Topic::state(vehicle), true)?;
    // Realtime takes the newest guidance when its state comes, so it needs no listener (and the
    // MPC no notification); lockstep sleeps until the guidance due arrives.
    let mut guidance_in = ipc.subscriber::<GuidanceSample>(Topic::guidance(vehicle), !realtime)?;
    let mut actuator_out = ipc.publisher::<ActuatorSample>(Topic::actuator(vehicle), true)?;
    let mut stats = ipc.publisher(Topic::loop_stats(LoopKind::Autopilot, vehicle), false)?;
    let mut link = LauncherLink::open(&ipc, LoopKind::Autopilot, vehicle)?;
    runtime::process::apply_realtime_setup(
        args,
        "autopilot_proc",
        LoopKind::Autopilot,
        &scenario.realtime,
    );
    let start_ns = link.ready_and_wait_for_start(timeout, args.join_at_ns)?;
    // From here on iceoryx2's per-sample control block (and any other small block) comes from
    // the fixed pool, not the system heap.
    runtime::alloc_count::serve_small_blocks_from_pool();

    let ticks = (duration_s / period_s).round() as u64;
    // Realtime: released by its state's publication, it must answer within the sim's window.
    let deadline_ns = if realtime {
        period_ns / ACTUATOR_WINDOW_DIVISOR
    } else {
        period_ns
    };
    let mut account = LoopAccount::new(LoopKind::Autopilot, vehicle, period_ns, deadline_ns);
    let stats_every = heartbeat_every(period_s);
    let mut guidance: Option<GuidanceCommand> = None;
    // Realtime: guidance computed from a state older than two MPC periods is stale, and the
    // autopilot holds wings level at the altitude and airspeed it had when it went stale
    // (lockstep waits for every guidance, so nothing goes stale there).
    let mpc_period_ns = sim_time_to_ns(scenario.rates.mpc_period_s);
    // Its grace runs from the first release (the start comes a little ahead of it), or from
    // now for a restart joining a run already flying.
    let mut guidance_watch = realtime.then(|| {
        StalenessWatch::new(
            GUIDANCE_STALE_PERIODS * mpc_period_ns,
            start_ns.max(monotonic_ns()),
        )
    });
    let mut failsafe_command: Option<GuidanceCommand> = None;
    // A stop from the launcher ends the loop early; either way the final statistics go out.
    let outcome = (|| -> Result<(), ProcessError> {
        let mut next = 0u64;
        while next < ticks {
            let mut sample = wait_for(
                &mut state_in,
                &mut link,
                timeout,
                || format!("vehicle {vehicle}'s state of tick {next}"),
                |s| {
                    if realtime {
                        s.stamp.seq >= next
                    } else {
                        s.stamp.seq == next
                    }
                },
            )?;
            if realtime {
                // Behind: answer the newest state (the older ones are taken and dropped).
                if let Some(newer) = state_in.latest()? {
                    sample = newer;
                }
            }
            let k = sample.stamp.seq;
            next = k + 1;
            let state = sample.state();
            let command = match guidance {
                Some(g) => g,
                None => {
                    // The first state: start as the in-process loop does, reset to it and holding it.
                    autopilot.reset(&state);
                    GuidanceCommand::hold(state.airspeed_mps, state.course_rad, state.altitude_m())
                }
            };
            guidance = Some(command);
            // Only the latest MPC cycle's command can take effect (in process a newer cycle
            // replaces a command still pending).
            let mpc_tick = k - k % mpc_every;
            if realtime {
                // The newest guidance, applied as soon as it arrives.
                if let Some(g) = guidance_in.latest()? {
                    account
                        .record_latency(monotonic_ns().saturating_sub(g.stamp.source_publish_ns));
                    guidance = Some(g.command());
                    if let Some(w) = guidance_watch.as_mut() {
                        w.fresh(g.stamp.source_publish_ns);
                    }
                }
            } else if effective_tick(&scenario, mpc_tick) == k {
                let g = wait_for(
                    &mut guidance_in,
                    &mut link,
                    timeout,
                    || format!("vehicle {vehicle}'s guidance of the MPC cycle at tick {mpc_tick}"),
                    |g| g.stamp.source_seq == mpc_tick,
                )?;
                account.record_latency(monotonic_ns().saturating_sub(g.stamp.source_publish_ns));
                guidance = Some(g.command());
            }
            // In lockstep a cycle is released when its inputs are there.
            let started = monotonic_ns();
            let mut in_force = guidance.unwrap_or(command);
            if let Some(w) = guidance_watch.as_mut() {
                match w.assess(started) {
                    Freshness::Fresh => failsafe_command = None,
                    Freshness::Stale { .. } => {
                        in_force = *failsafe_command.get_or_insert_with(|| {
                            GuidanceCommand::hold(
                                state.airspeed_mps,
                                state.course_rad,
                                state.altitude_m(),
                            )
                        });
                    }
                }
                account.note_failsafe([&*w]);
            }
            let actuators = autopilot
                .step(&in_force, &state)
                .map_err(|e| ProcessError::failed(format!("tick {k}"))(e))?;
            // Its own sequence counts its commands (gaps are losses); the state it answers is
            // the source.
            let stamp = Stamp {
                seq: actuator_out.published(),
                sim_time_ns: sample.stamp.sim_time_ns,
                publish_ns: monotonic_ns(),
                source_seq: k,
                source_publish_ns: sample.stamp.publish_ns,
                // Set by the outbox.
                epoch_ns: 0,
            };
            actuator_out.publish(ActuatorSample::new(stamp, vehicle, &actuators))?;
            let finished = monotonic_ns();
            account.record(&CycleTimes {
                release_ns: if realtime {
                    sample.stamp.publish_ns
                } else {
                    started
                },
                start_ns: started,
                finish_ns: finished,
                sim_time_ns: sample.stamp.sim_time_ns,
                input_age_ns: Some(started.saturating_sub(sample.stamp.publish_ns)),
            });
            account.note_allocations(runtime::alloc_count::counts());
            if (k + 1).is_multiple_of(stats_every) {
                note_traffic(&mut account, &state_in, &actuator_out, &guidance_in);
                publish_stats(&mut stats, &mut account, stamp.sim_time_ns, false)?;
            }
        }
        Ok(())
    })();
    let end_ns = sim_time_to_ns(account.cycles() as f64 * period_s);
    finish(outcome, &mut link, || {
        note_traffic(&mut account, &state_in, &actuator_out, &guidance_in);
        publish_stats(&mut stats, &mut account, end_ns, true)
    })
}

/// The autopilot's traffic so far, into its account.
fn note_traffic(
    account: &mut LoopAccount,
    state_in: &Checked<VehicleStateSample>,
    actuator_out: &Outbox<ActuatorSample>,
    guidance_in: &Checked<GuidanceSample>,
) {
    account.set_ipc(0, traffic(None, [state_in]));
    account.set_ipc(1, traffic([actuator_out], None));
    account.set_ipc(2, traffic(None, [guidance_in]));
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
