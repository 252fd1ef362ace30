//! Plant and autopilot cost, in process: ns per RK4 step of one aircraft (calm air and
//! Dryden turbulence), how many aircraft one core advances in real time at the physics rate,
//! and ns per autopilot step.

use serde::Serialize;
use shared::scenario::Scenario;
use std::time::Instant;

/// Cost of one model step.
#[derive(Debug, Clone, Serialize)]
pub struct StepCost {
    /// What was stepped.
    pub what: String,
    /// Steps timed.
    pub steps: u64,
    /// Mean wall time per step (ns).
    pub ns_per_step: f64,
    /// For the plant: aircraft one core advances in real time at the scenario's physics rate
    /// (period / cost per step); none for the autopilot.
    pub aircraft_per_core_realtime: Option<u64>,
}

/// Times `steps` plant steps of vehicle 0 of `scenario` (the sim's own `Aircraft`), in blocks
/// of one autopilot period with the trim command held, as the sim flies between commands.
pub fn plant_cost(scenario: &Scenario, steps: u64) -> Result<StepCost, String> {
    let (mut plant, command) =
        plant::start_plant(scenario, 0).map_err(|e| format!("plant: {e}"))?;
    let per_period = scenario.rates.physics_steps_per_autopilot_period();
    // Warm-up: one tenth.
    for _ in 0..(steps / 10).max(1) / per_period.max(1) {
        plant
            .fly_period(Some(&command), per_period)
            .map_err(|e| format!("plant: {e}"))?;
    }
    let periods = (steps / per_period.max(1)).max(1);
    let started = Instant::now();
    for _ in 0..periods {
        plant
            .fly_period(Some(&command), per_period)
            .map_err(|e| format!("plant: {e}"))?;
    }
    let timed = periods * per_period;
    let ns = started.elapsed().as_nanos() as f64 / timed as f64;
    let period_ns = scenario.rates.physics_step_s * 1e9;
    Ok(StepCost {
        what: format!(
            "plant RK4 step ({}, wind {:?})",
            scenario.name, scenario.wind.gusts
        ),
        steps: timed,
        ns_per_step: ns,
        aircraft_per_core_realtime: Some((period_ns / ns) as u64),
    })
}

/// Times `steps` autopilot steps of vehicle 0 of `scenario` on its start state, holding its
/// start as the guidance command.
pub fn autopilot_cost(scenario: &Scenario, steps: u64) -> Result<StepCost, String> {
    let loops = formation::formation_run::build_loops(scenario).map_err(|e| e.to_string())?;
    let lp = loops.first().ok_or("scenario without aircraft")?;
    let mut autopilot = lp.autopilot().clone();
    let state = lp.plant().vehicle_state();
    let guidance = shared::GuidanceCommand::hold(
        state.airspeed_mps + 1.0,
        state.course_rad + 0.1,
        state.altitude_m() + 5.0,
    );
    for _ in 0..(steps / 10).max(1) {
        std::hint::black_box(
            autopilot
                .step(&guidance, &state)
                .map_err(|e| e.to_string())?,
        );
    }
    let started = Instant::now();
    for _ in 0..steps {
        std::hint::black_box(
            autopilot
                .step(
                    std::hint::black_box(&guidance),
                    std::hint::black_box(&state),
                )
                .map_err(|e| e.to_string())?,
        );
    }
    Ok(StepCost {
        what: "autopilot step".into(),
        steps,
        ns_per_step: started.elapsed().as_nanos() as f64 / steps as f64,
        aircraft_per_core_realtime: None,
    })
}
