//! The in-process executor: the formation flown in one process on simulated time. It steps the
//! same three nodes the process stack runs (the plant [`Fleet`], one [`AutopilotNode`] per
//! aircraft, the [`FormationMpc`]) by the same [`Timeline`], on one thread.
//! Deterministic: nothing here reads a clock except to measure compute time, which never feeds
//! back into the flight.
//!
//! Timing per autopilot period T_ap (5 ms by default): every MPC period the MPC reads all states
//! and plans; its commands take effect one compute delay later (the scenario's
//! `mpc.compute_delay_s`, one autopilot period by default), as they would arrive from another
//! process; then every aircraft's autopilot and plant advance one period.

use crate::closed_loop::{ClosedLoop, LoopError, LoopRates};
use crate::progress::RunProgress;
use crate::recorder::{NoRecorder, Recorder};
use aircraft_model::envelope::{CornerError, Corners, check_corners};
use autopilot::{AutopilotNode, DesignError, DesignParams, GuidanceInput};
use mpc::exchange::PlanLinks;
use mpc::{AltitudeLoopModel, FormationMpc, MpcError};
use plant::{Controls, Fleet, FleetError, start_plant};
use runtime::process::untraced_stamp;
use shared::SimTime;
use shared::samples::{ActuatorSample, GuidanceSample, VehicleStateSample};
use shared::scenario::Scenario;
use shared::schedule::Timeline;
use shared::{GuidanceCommand, VehicleState};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use thiserror::Error;

/// Why a run could not start or go on.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RunError {
    /// An aircraft could not be built at its start.
    #[error(transparent)]
    Fleet(#[from] FleetError),
    /// A closed loop failed.
    #[error("vehicle {vehicle}: {source}")]
    Loop {
        /// The vehicle.
        vehicle: usize,
        /// Why.
        source: LoopError,
    },
    /// The MPC failed (a configuration error; failed solves are counted, not errors).
    #[error("MPC: {0}")]
    Mpc(#[from] MpcError),
    /// The autopilot could not be designed for the scenario's aircraft.
    #[error("autopilot design: {0}")]
    Design(#[from] DesignError),
    /// An aircraft cannot fly a corner of the envelope the MPC plans within.
    #[error(
        "vehicle {vehicle}'s airframe does not fly mpc.bounds: {source}; narrow the bounds or \
         give it another airframe"
    )]
    Airframe {
        /// The vehicle.
        vehicle: usize,
        /// The corner, and why.
        source: CornerError,
    },
    /// The rates do not divide.
    #[error(
        "the MPC period must be a whole number of autopilot periods and the autopilot period a whole number of physics steps"
    )]
    Rates,
}

pub use crate::recording::{MpcCycle, Recording, vehicle_period_histogram};

fn whole_ratio(a: f64, b: f64) -> Option<u64> {
    let r = (a / b).round();
    ((r - a / b).abs() < 1e-6 && r >= 1.0).then_some(r as u64)
}

/// Builds one closed loop per vehicle at its start condition (the sim process builds the same
/// plants with [`plant::start_plant`]).
pub fn build_loops(scenario: &Scenario) -> Result<Vec<ClosedLoop>, RunError> {
    let loop_rates = loop_rates(scenario)?;
    let design = DesignParams::default();
    (0..scenario.vehicles.len())
        .map(|i| {
            let (plant, _) = start_plant(scenario, i)?;
            ClosedLoop::from_plant(plant, &scenario.airframes[i].model, &design, loop_rates)
                .map_err(|source| RunError::Loop { vehicle: i, source })
        })
        .collect()
}

/// The physics step and steps per autopilot period of `scenario`.
pub fn loop_rates(scenario: &Scenario) -> Result<LoopRates, RunError> {
    let rates = &scenario.rates;
    let per_control =
        whole_ratio(rates.autopilot_period_s, rates.physics_step_s).ok_or(RunError::Rates)?;
    Ok(LoopRates {
        physics_step_s: rates.physics_step_s,
        physics_steps_per_control: u32::try_from(per_control).map_err(|_| RunError::Rates)?,
    })
}

/// Whether every vehicle's airframe (the model its controllers know) flies the corners of the
/// envelope the MPC plans within: level at `mpc.bounds.airspeed_max_mps`, a `bank_max_deg` turn
/// at `airspeed_min_mps`, and `climb_rate_max_mps` at its start airspeed. The plan is the same
/// for the formation, so it must suit each airframe in it. Every way of flying checks it before
/// the first step.
pub fn check_airframes(scenario: &Scenario) -> Result<(), RunError> {
    let b = &scenario.mpc.bounds;
    for (vehicle, (frame, start)) in scenario
        .airframes
        .iter()
        .zip(&scenario.vehicles)
        .enumerate()
    {
        let corners = Corners {
            airspeed_min_mps: b.airspeed_min_mps,
            airspeed_max_mps: b.airspeed_max_mps,
            bank_max_rad: b.bank_max_rad,
            climb_rate_max_mps: b.climb_rate_max_mps,
            cruise_mps: start.airspeed_mps,
        };
        check_corners(&frame.model, &corners)
            .map_err(|source| RunError::Airframe { vehicle, source })?;
    }
    Ok(())
}

/// The MPC's model of the autopilots' altitude loops, from their own designs. The design puts
/// every airframe's loop at the same frequency and damping; the band is the narrowest of the
/// formation's, so a plan keeps every aircraft's loop in its linear range.
pub fn altitude_loop_model(scenario: &Scenario) -> Result<AltitudeLoopModel, RunError> {
    let design = DesignParams::default();
    let first = scenario
        .airframes
        .first()
        .map_or(&scenario.aircraft, |f| &f.model);
    let mut model = autopilot::altitude_loop_model(first, &design)?;
    for frame in &scenario.airframes {
        let own = autopilot::altitude_loop_model(&frame.model, &design)?;
        model.band_m = model.band_m.min(own.band_m);
    }
    Ok(model)
}

/// Flies `scenario` for `duration_s` of simulated time.
pub fn run(scenario: &Scenario, duration_s: f64) -> Result<Recording, RunError> {
    fly(
        scenario,
        duration_s,
        |_| {},
        |_| {},
        |_| {},
        &mut NoRecorder,
        None,
    )
}

/// [`run`], telling `on_progress` after every MPC cycle how far it has got, and `recorder`
/// every state, command and plan as the samples the process stack would publish. The deadline
/// misses it reports are the cycles slower than their period (an MPC cycle than the MPC period,
/// an aircraft's autopilot period than that period), since nothing here waits for a clock.
/// Once `stop` is set (by Ctrl-C, say) the run ends after the tick it is in: the recording
/// holds the ticks flown.
pub fn run_recorded(
    scenario: &Scenario,
    duration_s: f64,
    on_progress: impl FnMut(&RunProgress),
    recorder: &mut dyn Recorder,
    stop: &AtomicBool,
) -> Result<Recording, RunError> {
    fly(
        scenario,
        duration_s,
        |_| {},
        |_| {},
        on_progress,
        recorder,
        Some(stop),
    )
}

/// [`run`], calling `after_mpc` after every MPC cycle with the MPC, whose QPs then hold the data
/// just solved: how benchmarks record the QPs a flight poses.
pub fn run_observed(
    scenario: &Scenario,
    duration_s: f64,
    after_mpc: impl FnMut(&FormationMpc),
) -> Result<Recording, RunError> {
    run_prepared(scenario, duration_s, |_| {}, after_mpc)
}

/// [`run_observed`], with `prepare` called on the MPC before the first cycle (a benchmark asks
/// it to keep every QP's stage form).
pub fn run_prepared(
    scenario: &Scenario,
    duration_s: f64,
    prepare: impl FnOnce(&mut FormationMpc),
    after_mpc: impl FnMut(&FormationMpc),
) -> Result<Recording, RunError> {
    fly(
        scenario,
        duration_s,
        prepare,
        after_mpc,
        |_| {},
        &mut NoRecorder,
        None,
    )
}

fn fly(
    scenario: &Scenario,
    duration_s: f64,
    prepare: impl FnOnce(&mut FormationMpc),
    mut after_mpc: impl FnMut(&FormationMpc),
    mut on_progress: impl FnMut(&RunProgress),
    recorder: &mut dyn Recorder,
    stop: Option<&AtomicBool>,
) -> Result<Recording, RunError> {
    // The three nodes the process stack runs, here stepped on one thread by the timeline.
    loop_rates(scenario)?;
    check_airframes(scenario)?;
    let mut fleet = Fleet::start(scenario)?;
    let timeline = Timeline::new(scenario, duration_s);
    let period = timeline.period_s();
    let mut autopilots: Vec<AutopilotNode> = (0..fleet.len())
        .map(|i| {
            AutopilotNode::design(&scenario.airframes[i].model, period).map_err(|e| {
                RunError::Loop {
                    vehicle: i,
                    source: e.into(),
                }
            })
        })
        .collect::<Result<_, _>>()?;
    let logging = recorder.enabled();
    let mut mpc = FormationMpc::new(scenario, altitude_loop_model(scenario)?)?;
    mpc.set_stopwatch(runtime::clock::now_s);
    prepare(&mut mpc);
    let mpc_period_s = timeline.mpc_period_s();
    let n = fleet.len();
    // The latest MPC cycle's tick and its commands, until they take effect.
    let mut pending: Option<(u64, Vec<GuidanceCommand>)> = None;
    // Decentralized with a link model: every plan goes over its links to the other aircraft.
    let mut plan_links = scenario
        .links
        .as_ref()
        .map(|table| PlanLinks::new(table, n, mpc.owned()));
    let mut recording = Recording::new(scenario, period, plan_links.is_some());
    let period_ns = timeline.period_ns();
    let mut overruns = 0u64;
    for cycle in 0..timeline.ticks() {
        if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            break;
        }
        let t = timeline.time_s(cycle);
        // What the controllers read (with [sensors], the navigation estimate) and, with
        // sensors, the truth apart from it.
        let states: Vec<VehicleState> = (0..n).map(|i| fleet.state(i)).collect();
        let truths: Option<Vec<VehicleState>> = fleet
            .has_sensors()
            .then(|| (0..n).map(|i| fleet.truth(i)).collect());
        let truth = truths.as_deref().unwrap_or(&states);
        let stamp = untraced_stamp(cycle, timeline.sim_time(cycle));
        if logging {
            for (i, s) in truth.iter().enumerate() {
                recorder.state(&VehicleStateSample::new(stamp, i as u32, s));
            }
        }
        if truths.is_some() {
            // The estimates as the controllers read them this tick, trusted or not; they meet
            // the tick's truth row in the recording.
            for (i, s) in states.iter().enumerate() {
                let sample =
                    VehicleStateSample::new(stamp, i as u32, s).trusted_if(fleet.nav_trusted(i));
                recording.estimate(&sample);
                if logging {
                    recorder.estimate(&sample);
                }
            }
        }
        if timeline.mpc_runs_at(cycle) {
            let started = Instant::now();
            if let Some(links) = plan_links.as_mut() {
                links.deliver_due(cycle, &mut mpc)?;
            }
            let out = mpc.step(t, &states)?;
            let compute_s = started.elapsed().as_secs_f64();
            // A plan goes over the links only if a later cycle can take it in: the last
            // cycle's plans would arrive after the run (the processes' receivers never see
            // them, so neither count them).
            let taken_in = cycle + timeline.ticks_per_mpc_cycle() < timeline.ticks();
            if let Some(links) = plan_links.as_mut().filter(|_| taken_in) {
                let sent_at = timeline.effective_tick(cycle);
                let cd = scenario.mpc.compute_delay_s;
                let sent_s = PlanLinks::sent_time_s(&timeline, cd, cycle);
                for &j in mpc.owned() {
                    if let Some(plan) = &mpc.plans()[j] {
                        let mut exchange = recording.exchange.as_mut();
                        let mut note = |to: usize, fate: links::Fate| {
                            if let Some(x) = exchange.as_deref_mut() {
                                x.note_fate(j, to, sent_s, &fate);
                            }
                        };
                        links.offer(
                            &timeline, cd, j, cycle, plan, &mpc, sent_at, period, &mut note,
                        );
                    }
                }
            }
            if let Some(x) = recording.exchange.as_mut() {
                x.note_cycle(t, mpc.owned(), &out.neighbours);
            }
            after_mpc(&mpc);
            overruns += u64::from(compute_s > mpc_period_s);
            on_progress(&RunProgress {
                sim_time_s: t,
                deadline_misses: overruns,
                wall_s: None,
            });
            let record = MpcCycle {
                time_s: t,
                solves: out.solves,
                compute_s,
            };
            recording.push_cycle(&record);
            recorder.mpc_cycle(&record);
            if logging {
                let effective = SimTime::from_secs(out.effective_time_s);
                for (v, command) in mpc.owned().iter().zip(&out.commands) {
                    let v32 = *v as u32;
                    recorder.guidance(&GuidanceSample::new(stamp, v32, effective, command));
                    if let Some(Some(plan)) = mpc.plans().get(*v)
                        && let Ok(path) = mpc::published::path_sample(stamp, v32, plan)
                    {
                        recorder.path(&path);
                    }
                }
            }
            pending = Some((cycle, out.commands));
        }
        let due = match (&pending, timeline.guidance_due_at(cycle)) {
            (Some((m, _)), Some(due)) if *m == due => pending.take().map(|(_, c)| c),
            _ => None,
        };
        for (i, node) in autopilots.iter_mut().enumerate() {
            let started = Instant::now();
            let guidance = GuidanceInput {
                new: due.as_ref().map(|c| c[i]),
                stale: false,
                state_untrusted: !fleet.nav_trusted(i),
            };
            let actuators = node
                .step(&states[i], guidance)
                .map_err(|e| RunError::Loop {
                    vehicle: i,
                    source: e.into(),
                })?;
            fleet.fly_period(i, Controls::Command(actuators))?;
            let took_ns = started.elapsed().as_nanos().max(1) as u64;
            overruns += u64::from(took_ns > period_ns);
            let _ = recording.vehicle_period_ns.record(took_ns);
            if logging {
                recorder.actuator(&ActuatorSample::new(stamp, i as u32, &actuators));
            }
        }
        recording.push_row(truth);
    }
    let end_s = timeline.time_s(recording.ticks() as u64);
    if let Some(x) = recording.exchange.as_mut() {
        x.finish(end_s, |from, to| {
            plan_links.as_ref().and_then(|l| l.count(from, to))
        });
    }
    on_progress(&RunProgress {
        sim_time_s: end_s,
        deadline_misses: overruns,
        wall_s: None,
    });
    Ok(recording)
}
