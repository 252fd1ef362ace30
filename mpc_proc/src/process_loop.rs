//! The MPC process: [`FormationMpc`] behind iceoryx2, for the whole formation (centralized) or for
//! one aircraft (decentralized, one process per aircraft). The thin IO loop around the pure
//! controller, which never sees IPC or a clock.
//!
//! Lockstep: at every MPC tick m it waits for every aircraft's state of tick m and, when
//! decentralized, for every other aircraft's plan of the previous cycle; it plans, then publishes
//! each owned aircraft's guidance (in force one compute delay later), its plan, and the cycle's
//! solve records.
//!
//! Realtime: cycle c is released at t_0 + c T_mpc on CLOCK_MONOTONIC; it plans from every
//! aircraft's newest state (and, decentralized, the others' newest plans), and a cycle that
//! overruns skips to the next release still ahead, counting what it skipped. A cycle whose newest
//! states are older than half a period (the sim dead or hung) does not plan (its fail-safe,
//! counted). A restarted MPC (`--join-at-ns`) joins at the first release still ahead.

use mpc::published::{path_sample, plan_from_sample};
use mpc::{AltitudeLoopModel, FormationMpc};
use runtime::ipc::{Checked, Outbox, RunIpc, traffic};
use runtime::process::{
    ClockArg, LauncherLink, ProcessArgs, ProcessError, finish, heartbeat_every, monotonic_ns,
    publish_stats, sleep_until_ns, wait_for, wait_until,
};
use shared::VehicleState;
use shared::failsafe::{Freshness, StalenessWatch};
use shared::loop_stats::{CycleTimes, LoopAccount};
use shared::samples::{
    GuidanceSample, LoopKind, MAX_SOLVES, MpcCycleSample, PredictedPathSample, Stamp,
    VehicleStateSample, sim_time_to_ns,
};
use shared::scenario::MpcMode;
use shared::schedule::Schedule;
use shared::topic::Topic;

/// Runs the MPC to the end of the run: for every aircraft (`vehicle` None, centralized or
/// decentralized in one process) or for aircraft `vehicle` alone (decentralized).
pub fn run(
    args: &ProcessArgs,
    vehicle: Option<u32>,
    altitude_loop: AltitudeLoopModel,
) -> Result<(), ProcessError> {
    let scenario = args.load_scenario()?;
    let duration_s = args.duration_s(&scenario)?;
    let timeout = args.timeout()?;
    let realtime = args.clock == ClockArg::Realtime;
    let n = scenario.vehicles.len();
    if !altitude_loop.is_valid() {
        return Err(ProcessError::Argument(format!(
            "--altitude-loop: every number must be finite and > 0, got {altitude_loop:?}"
        )));
    }
    let mut mpc = match vehicle {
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
    let owned: Vec<u32> = mpc.owned().iter().map(|&i| i as u32).collect();
    let instance = vehicle.unwrap_or(0);
    let period_s = scenario.rates.autopilot_period_s;
    let mpc_every = scenario.rates.autopilot_periods_per_mpc_period();
    let mpc_period_ns = sim_time_to_ns(scenario.rates.mpc_period_s);

    let node = match vehicle {
        Some(v) => format!("mpc_proc_{v}"),
        None => "mpc_proc".to_string(),
    };
    let ipc = RunIpc::open(&args.namespace, &node, n)?;
    // Realtime: released by its clock, it takes the newest states and polls for a missing one, so
    // the sim pays no wake-up notification to it per state; lockstep waits for each.
    let mut states_in: Vec<Checked<VehicleStateSample>> = (0..n as u32)
        .map(|j| ipc.subscriber(Topic::state(j), !realtime))
        .collect::<Result<_, _>>()?;
    // The others' plans, when this process plans for one aircraft only (realtime takes the
    // newest, so it needs no listener; lockstep sleeps until each arrives).
    let mut paths_in: Vec<(usize, Checked<PredictedPathSample>)> = match vehicle {
        Some(v) => (0..n as u32)
            .filter(|&j| j != v)
            .map(|j| Ok((j as usize, ipc.subscriber(Topic::path(j), !realtime)?)))
            .collect::<Result<_, ProcessError>>()?,
        None => Vec::new(),
    };
    let mut guidance_out: Vec<Outbox<GuidanceSample>> = owned
        .iter()
        .map(|&i| ipc.publisher(Topic::guidance(i), true))
        .collect::<Result<_, _>>()?;
    let mut path_out: Vec<Outbox<PredictedPathSample>> = owned
        .iter()
        .map(|&i| ipc.publisher(Topic::path(i), true))
        .collect::<Result<_, _>>()?;
    let mut cycles_out = ipc.publisher::<MpcCycleSample>(Topic::mpc_cycles(instance), false)?;
    let mut stats = ipc.publisher(Topic::loop_stats(LoopKind::Mpc, instance), false)?;
    let mut link = LauncherLink::open(&ipc, LoopKind::Mpc, instance)?;
    runtime::process::apply_realtime_setup(args, "mpc_proc", LoopKind::Mpc, &scenario.realtime);
    let start_ns = link.ready_and_wait_for_start(timeout, args.join_at_ns)?;
    // From here on iceoryx2's per-sample control block (and any other small block) comes from
    // the fixed pool, not the system heap.
    runtime::alloc_count::serve_small_blocks_from_pool();
    let schedule = Schedule {
        start_ns,
        period_ns: mpc_period_ns,
    };

    let ticks = (duration_s / period_s).round() as u64;
    let mut account = LoopAccount::new(LoopKind::Mpc, instance, mpc_period_ns, mpc_period_ns);
    let stats_every = heartbeat_every(scenario.rates.mpc_period_s);
    // Realtime: a cycle whose newest states are older than half an MPC period (the sim dead or
    // hung) does not plan: the MPC's fail-safe, counted; the autopilots then fall back on theirs.
    let mut state_watch =
        realtime.then(|| StalenessWatch::new(mpc_period_ns / 2, start_ns.max(monotonic_ns())));
    let mut states: Vec<VehicleState> = Vec::with_capacity(n);
    let mut stamps: Vec<Stamp> = Vec::with_capacity(n);
    // A stop from the launcher ends the loop early; either way the final statistics go out.
    let outcome = (|| -> Result<(), ProcessError> {
        // A restarted MPC joins at the first release still ahead.
        let mut cycle = match args.join_at_ns {
            Some(_) => monotonic_ns()
                .saturating_sub(start_ns)
                .div_ceil(mpc_period_ns),
            None => 0,
        };
        let mut newest: Vec<Option<VehicleStateSample>> = vec![None; n];
        while cycle * mpc_every < ticks {
            let release = if realtime {
                let r = schedule.release_ns(cycle);
                sleep_until_ns(r);
                r
            } else {
                monotonic_ns()
            };
            states.clear();
            stamps.clear();
            let m = if realtime {
                let m = newest_states(
                    &mut states_in,
                    &mut newest,
                    &mut link,
                    release,
                    mpc_period_ns,
                )?;
                let watch = state_watch.as_mut().expect("realtime has a state watch");
                if let Some(oldest) = newest.iter().flatten().map(|s| s.stamp.publish_ns).min()
                    && m.is_some()
                {
                    watch.fresh(oldest);
                }
                let fresh = watch.assess(monotonic_ns()) == Freshness::Fresh;
                account.note_failsafe([&*watch]);
                match m {
                    Some(m) if fresh => m,
                    // Nothing fresh to plan from: skip to the next release, unless the
                    // launcher has stopped the run (the sim stops first, so states go stale
                    // then; nothing else on this path looks at the launcher).
                    _ => {
                        if link.stop_requested()? {
                            return Err(ProcessError::Stopped);
                        }
                        if (cycle + 1).is_multiple_of(stats_every) {
                            publish_stats(&mut stats, &mut account, 0, false)?;
                        }
                        let (next, skipped) = schedule.next_after(cycle, monotonic_ns());
                        account.skipped(skipped);
                        cycle = next;
                        continue;
                    }
                }
            } else {
                let m = cycle * mpc_every;
                for (j, inbox) in states_in.iter_mut().enumerate() {
                    newest[j] = Some(wait_for(
                        inbox,
                        &mut link,
                        timeout,
                        || format!("vehicle {j}'s state of tick {m}"),
                        |s| s.stamp.seq == m,
                    )?);
                }
                m
            };
            for s in newest.iter().flatten() {
                states.push(s.state());
                stamps.push(s.stamp);
            }
            if realtime {
                // The others' newest plans, as they are.
                for (j, inbox) in paths_in.iter_mut() {
                    if let Some(p) = inbox.latest()?
                        && p.steps > 0
                    {
                        mpc.set_published_plan(*j, plan_from_sample(&p))
                            .map_err(|e| ProcessError::failed(format!("vehicle {j}'s plan"))(e))?;
                    }
                }
            } else if m > 0 {
                let previous = m - mpc_every;
                for (j, inbox) in paths_in.iter_mut() {
                    let p = wait_for(
                        inbox,
                        &mut link,
                        timeout,
                        || format!("vehicle {j}'s plan of the MPC cycle at tick {previous}"),
                        |p| p.stamp.source_seq == previous,
                    )?;
                    if p.steps > 0 {
                        mpc.set_published_plan(*j, plan_from_sample(&p))
                            .map_err(|e| ProcessError::failed(format!("vehicle {j}'s plan"))(e))?;
                    }
                }
            }
            let started = monotonic_ns();
            let out = mpc
                .step(m as f64 * period_s, &states)
                .map_err(|e| ProcessError::failed(format!("MPC cycle at tick {m}"))(e))?;
            let computed = monotonic_ns();
            let sim_ns = stamps[0].sim_time_ns;
            let effective_ns = sim_time_to_ns(out.effective_time_s);
            for (idx, &v) in owned.iter().enumerate() {
                // Each command's own sequence counts this outbox's samples (a skipped release
                // is not a loss); the state tick it was planned from is the source.
                let stamp = Stamp {
                    seq: guidance_out[idx].published(),
                    sim_time_ns: sim_ns,
                    publish_ns: monotonic_ns(),
                    source_seq: m,
                    source_publish_ns: stamps[v as usize].publish_ns,
                    // Set by the outbox.
                    epoch_ns: 0,
                };
                guidance_out[idx].publish(GuidanceSample::new(
                    stamp,
                    v,
                    effective_ns,
                    &out.commands[idx],
                ))?;
                let path = match &mpc.plans()[v as usize] {
                    Some(plan) => path_sample(stamp, v, plan)
                        .map_err(|e| ProcessError::failed(format!("vehicle {v}'s path"))(e))?,
                    None => PredictedPathSample::empty(stamp, v),
                };
                path_out[idx].publish(path)?;
            }
            let mut record = MpcCycleSample {
                stamp: Stamp {
                    seq: cycle,
                    sim_time_ns: sim_ns,
                    publish_ns: monotonic_ns(),
                    source_seq: m,
                    source_publish_ns: stamps[0].publish_ns,
                    // Set by the outbox.
                    epoch_ns: 0,
                },
                instance,
                solves: out.solves.len().min(MAX_SOLVES) as u32,
                compute_ns: computed - started,
                ..MpcCycleSample::default()
            };
            let mut failures = 0;
            let mut iterations_max = 0;
            for (s, r) in out.solves.iter().take(MAX_SOLVES).enumerate() {
                record.solved[s] = u32::from(r.solved);
                record.iterations[s] = r.iterations;
                record.max_slack_m[s] = r.max_slack_m;
                record.solver_time_s[s] = r.solver_time_s;
                failures += u64::from(!r.solved);
                iterations_max = iterations_max.max(u64::from(r.iterations));
            }
            cycles_out.publish(record)?;
            let finished = monotonic_ns();
            let oldest = stamps.iter().map(|s| s.publish_ns).min().unwrap_or(started);
            account.record(&CycleTimes {
                release_ns: if realtime { release } else { started },
                start_ns: started,
                finish_ns: finished,
                sim_time_ns: sim_ns,
                input_age_ns: Some(started.saturating_sub(oldest)),
            });
            account.note_allocations(runtime::alloc_count::counts());
            account.record_solves(out.solves.len() as u64, failures, iterations_max);
            if (cycle + 1).is_multiple_of(stats_every) {
                note_traffic(
                    &mut account,
                    &states_in,
                    &guidance_out,
                    &path_out,
                    &paths_in,
                );
                publish_stats(&mut stats, &mut account, sim_ns, false)?;
            }
            if realtime {
                // An overrun skips to the next release still ahead, counting the ones it missed.
                let (next, skipped) = schedule.next_after(cycle, monotonic_ns());
                account.skipped(skipped);
                cycle = next;
            } else {
                cycle += 1;
            }
        }
        Ok(())
    })();
    let end_ns = sim_time_to_ns(account.cycles() as f64 * scenario.rates.mpc_period_s);
    finish(outcome, &mut link, || {
        note_traffic(
            &mut account,
            &states_in,
            &guidance_out,
            &path_out,
            &paths_in,
        );
        publish_stats(&mut stats, &mut account, end_ns, true)
    })
}

/// The MPC's traffic so far, into its account.
fn note_traffic(
    account: &mut LoopAccount,
    states_in: &[Checked<VehicleStateSample>],
    guidance_out: &[Outbox<GuidanceSample>],
    path_out: &[Outbox<PredictedPathSample>],
    paths_in: &[(usize, Checked<PredictedPathSample>)],
) {
    account.set_ipc(0, traffic(None, states_in));
    account.set_ipc(2, traffic(guidance_out, None));
    account.set_ipc(3, traffic(path_out, paths_in.iter().map(|(_, p)| p)));
}

/// Realtime: every aircraft's newest state, all of one tick (the sim publishes them together; a
/// cycle released between two of them waits, at most half a period, for the rest). Returns the
/// tick, or `None` when some aircraft has no state at all (the caller skips the cycle).
fn newest_states(
    inboxes: &mut [Checked<VehicleStateSample>],
    newest: &mut [Option<VehicleStateSample>],
    link: &mut LauncherLink,
    release_ns: u64,
    period_ns: u64,
) -> Result<Option<u64>, ProcessError> {
    let deadline = release_ns + period_ns / 2;
    for (inbox, slot) in inboxes.iter_mut().zip(newest.iter_mut()) {
        if let Some(s) = inbox.latest()? {
            *slot = Some(s);
        }
        if slot.is_none() {
            *slot = wait_until(inbox, link, deadline, |_| true)?;
        }
    }
    let Some(target) = newest.iter().flatten().map(|s| s.stamp.seq).max() else {
        return Ok(None);
    };
    for (inbox, slot) in inboxes.iter_mut().zip(newest.iter_mut()) {
        if slot.is_none_or(|s| s.stamp.seq < target)
            && let Some(s) = wait_until(inbox, link, deadline, |s| s.stamp.seq >= target)?
        {
            *slot = Some(s);
        }
    }
    if newest.iter().any(Option::is_none) {
        return Ok(None);
    }
    Ok(Some(target))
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
