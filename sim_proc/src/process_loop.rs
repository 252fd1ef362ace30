//! The sim process: the scenario's plants ([`plant::fleet`]) behind iceoryx2. This module is the
//! thin IO loop around the pure plant; the plant itself never sees IPC or a clock.
//!
//! Lockstep (the sim is the clock master): at tick k it publishes every aircraft's state (seq k),
//! waits for every autopilot's actuator command computed from it, then advances each plant one
//! autopilot period under its command. It never runs more than [`RECORD_WINDOW`] ticks ahead of
//! what the launcher has recorded, so the recording loses nothing.
//!
//! Realtime: tick k is released at t_0 + k T on CLOCK_MONOTONIC (absolute, no drift); the sim
//! publishes the states, waits for each autopilot's command up to a window after the release
//! (its deadline), holds the previous command for one that is late (counted), and steps. An
//! aircraft without a fresh command for [`ACTUATOR_STALE_PERIODS`] periods (its autopilot dead
//! or hung) flies its trim controls until one comes (the fail-safe, counted).

use plant::Aircraft;
use plant::start_plant;
use runtime::ipc::{Checked, Outbox, RunIpc, traffic};
use runtime::process::{
    ClockArg, LauncherLink, ProcessArgs, ProcessError, finish, heartbeat_every, monotonic_ns,
    publish_stats, sleep_until_ns, wait_for, wait_until,
};
use shared::ActuatorCommand;
use shared::failsafe::{Freshness, StalenessWatch};
use shared::loop_stats::{CycleTimes, LoopAccount};
use shared::samples::{ActuatorSample, LoopKind, Stamp, VehicleStateSample, sim_time_to_ns};
use shared::schedule::{ACTUATOR_STALE_PERIODS, ACTUATOR_WINDOW_DIVISOR, Schedule};
use shared::topic::Topic;
use std::time::Duration;

/// Ticks the sim may run ahead of the launcher's recording in lockstep (well inside a
/// subscriber's queue of [`runtime::ipc::SUBSCRIBER_BUFFER`] samples).
pub const RECORD_WINDOW: u64 = 128;

/// Runs the sim process to the end of the run; `Ok` after a clean finish.
pub fn run(args: &ProcessArgs) -> Result<(), ProcessError> {
    let scenario = args.load_scenario()?;
    let duration_s = args.duration_s(&scenario)?;
    let timeout = args.timeout()?;
    let realtime = args.clock == ClockArg::Realtime;
    let n = scenario.vehicles.len();
    if args.join_at_ns.is_some() {
        return Err(ProcessError::Argument(
            "sim_proc cannot rejoin a run: it holds the aircraft, and restarting them from \
             their last published states is not built"
                .into(),
        ));
    }
    let (mut plants, trims): (Vec<Aircraft>, Vec<ActuatorCommand>) = (0..n)
        .map(|i| start_plant(&scenario, i))
        .collect::<Result<Vec<_>, _>>()
        .map_err(ProcessError::failed("building the plants"))?
        .into_iter()
        .unzip();
    let period_s = scenario.rates.autopilot_period_s;
    let steps_per_period = scenario.rates.physics_steps_per_autopilot_period();
    let period_ns = sim_time_to_ns(period_s);

    let ipc = RunIpc::open(&args.namespace, "sim_proc", n)?;
    let mut states: Vec<Outbox<VehicleStateSample>> = (0..n as u32)
        .map(|i| ipc.publisher(Topic::state(i), true))
        .collect::<Result<_, _>>()?;
    let mut actuators: Vec<Checked<ActuatorSample>> = (0..n as u32)
        .map(|i| ipc.subscriber(Topic::actuator(i), true))
        .collect::<Result<_, _>>()?;
    let mut stats = ipc.publisher(Topic::loop_stats(LoopKind::Sim, 0), false)?;
    let mut link = LauncherLink::open(&ipc, LoopKind::Sim, 0)?;
    runtime::process::apply_realtime_setup(args, "sim_proc", LoopKind::Sim, &scenario.realtime);
    let start_ns = link.ready_and_wait_for_start(timeout, None)?;
    // From here on iceoryx2's per-sample control block (and any other small block) comes from
    // the fixed pool, not the system heap.
    runtime::alloc_count::serve_small_blocks_from_pool();
    let schedule = Schedule {
        start_ns,
        period_ns,
    };
    // Realtime: how long after its release an autopilot's command may come and still be
    // applied over the period (the autopilot's deadline); a later one waits for the next period.
    let actuator_window_ns = period_ns / ACTUATOR_WINDOW_DIVISOR;

    let ticks = (duration_s / period_s).round() as u64;
    let mut account = LoopAccount::new(LoopKind::Sim, 0, period_ns, period_ns);
    let mut refused = 0u64;
    let stats_every = heartbeat_every(period_s);
    // Realtime: an aircraft whose last applied command answered a state older than
    // ACTUATOR_STALE_PERIODS periods gets its trim controls instead (lockstep waits for every
    // command).
    let mut command_watches: Vec<StalenessWatch> = if realtime {
        (0..n)
            .map(|_| StalenessWatch::new(ACTUATOR_STALE_PERIODS * period_ns, start_ns))
            .collect()
    } else {
        Vec::new()
    };
    // A stop from the launcher ends the loop early; either way the final statistics go out.
    let outcome = (|| -> Result<(), ProcessError> {
        for k in 0..ticks {
            let release = if realtime {
                // The plant cannot skip time: a late tick still runs, at once, and counts as a
                // miss when it ends past its deadline.
                let r = schedule.release_ns(k);
                sleep_until_ns(r);
                r
            } else {
                wait_for_recorder(&mut link, k, timeout)?;
                monotonic_ns()
            };
            let started = monotonic_ns();
            let t = k as f64 * period_s;
            let sim_ns = sim_time_to_ns(t);
            for (i, (plant, out)) in plants.iter().zip(states.iter_mut()).enumerate() {
                let stamp = Stamp {
                    seq: k,
                    sim_time_ns: sim_ns,
                    publish_ns: monotonic_ns(),
                    source_seq: Stamp::NO_SOURCE,
                    source_publish_ns: 0,
                    // Set by the outbox.
                    epoch_ns: 0,
                };
                out.publish(VehicleStateSample::new(
                    stamp,
                    i as u32,
                    &plant.vehicle_state(),
                ))?;
            }
            // In lockstep the cycle's own work is publishing and stepping; the waits for the
            // autopilots are the other processes' time and are left out.
            let mut compute_ns = monotonic_ns() - started;
            let mut oldest_input = u64::MAX;
            for (i, (plant, inbox)) in plants.iter_mut().zip(actuators.iter_mut()).enumerate() {
                let cmd = if realtime {
                    // Every command is counted in the latency when the sim takes it, also one
                    // that comes too late for its tick (taken, and dropped, in the next).
                    wait_until(inbox, &mut link, release + actuator_window_ns, |s| {
                        if s.stamp.source_seq != k {
                            account.record_latency(
                                monotonic_ns().saturating_sub(s.stamp.source_publish_ns),
                            );
                        }
                        s.stamp.source_seq == k
                    })?
                } else {
                    Some(wait_for(
                        inbox,
                        &mut link,
                        timeout,
                        || format!("vehicle {i}'s actuator command for tick {k}"),
                        |s| s.stamp.source_seq == k,
                    )?)
                };
                let stepping = monotonic_ns();
                let mut command = match cmd {
                    Some(cmd) => {
                        account
                            .record_latency(stepping.saturating_sub(cmd.stamp.source_publish_ns));
                        oldest_input = oldest_input.min(cmd.stamp.publish_ns);
                        if let Some(w) = command_watches.get_mut(i) {
                            w.fresh(cmd.stamp.source_publish_ns);
                        }
                        Some(cmd.command())
                    }
                    // Too late for this period: the previous command is held.
                    None => {
                        account.count_late_input();
                        None
                    }
                };
                // No fresh command for several periods: the aircraft flies its trim.
                if let Some(w) = command_watches.get_mut(i)
                    && w.assess(release) != Freshness::Fresh
                {
                    command = Some(trims[i]);
                }
                let applied = plant
                    .fly_period(command.as_ref(), steps_per_period)
                    .map_err(|e| ProcessError::failed(format!("vehicle {i}"))(e))?;
                // A non-finite command cannot pass validation; one the plant still refuses is
                // counted and the previous one held.
                if command.is_some() && !applied {
                    refused += 1;
                }
                compute_ns += monotonic_ns() - stepping;
            }
            // In lockstep a cycle is released when its inputs are there and its own work is its
            // compute time; in realtime it is released by the clock and ends when it ends.
            account.record(&CycleTimes {
                release_ns: release,
                start_ns: started,
                finish_ns: if realtime {
                    monotonic_ns()
                } else {
                    started + compute_ns
                },
                sim_time_ns: sim_ns,
                input_age_ns: Some(monotonic_ns().saturating_sub(oldest_input)),
            });
            account.note_allocations(runtime::alloc_count::counts());
            account.note_failsafe(&command_watches);
            if (k + 1).is_multiple_of(stats_every) {
                note_traffic(&mut account, &states, &actuators);
                publish_stats(&mut stats, &mut account, sim_ns, false)?;
            }
        }
        Ok(())
    })();
    let end_ns = sim_time_to_ns(account.cycles() as f64 * period_s);
    finish(outcome, &mut link, || {
        note_traffic(&mut account, &states, &actuators);
        publish_stats(&mut stats, &mut account, end_ns, true)?;
        if refused > 0 {
            eprintln!("sim_proc: {refused} actuator commands refused by the plant");
        }
        Ok(())
    })
}

/// The sim's traffic so far, into its account.
fn note_traffic(
    account: &mut LoopAccount,
    states: &[Outbox<VehicleStateSample>],
    actuators: &[Checked<ActuatorSample>],
) {
    account.set_ipc(0, traffic(states, None));
    account.set_ipc(1, traffic(None, actuators));
}

/// Holds tick `k` until the launcher has recorded up to `k - RECORD_WINDOW`.
fn wait_for_recorder(
    link: &mut LauncherLink,
    k: u64,
    timeout: Duration,
) -> Result<(), ProcessError> {
    if k < RECORD_WINDOW {
        return Ok(());
    }
    let began = monotonic_ns();
    loop {
        if link.recorded()?.is_some_and(|r| r + RECORD_WINDOW >= k) {
            return Ok(());
        }
        if link.stop_requested()? {
            return Err(ProcessError::Stopped);
        }
        if monotonic_ns() - began > timeout.as_nanos() as u64 {
            return Err(ProcessError::Timeout {
                what: format!("the launcher's recording of tick {}", k - RECORD_WINDOW),
                seconds: timeout.as_secs_f64(),
            });
        }
        link.wait(Duration::from_millis(10))?;
    }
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
}

/// `sim_proc`'s main: parses its command line, names the process, runs, and maps the outcome to
/// an exit status.
pub fn process_main() -> std::process::ExitCode {
    let cli = <Cli as clap::Parser>::parse();
    runtime::process::set_process_name("sim_proc");
    runtime::process::exit_code("sim_proc", run(&cli.args))
}
