//! One Aerosonde under the autopilot, in a few lines: trim it straight and level at 25 m/s, then
//! ask the autopilot for a 90 degree turn and a 20 m climb, and watch it get there.
//!
//! `cargo run --release --example fly_one_aircraft`

use aircraft_model::{TrimRequest, trim};
use autopilot::{Autopilot, DesignParams};
use plant::{Aircraft, WindModel};
use shared::{AircraftParams, GuidanceCommand};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let params = AircraftParams::aerosonde();
    let (physics_step_s, steps_per_period) = (0.001, 5); // 1 kHz physics, 200 Hz autopilot
    let period_s = physics_step_s * steps_per_period as f64;

    // The plant starts at its trim: heading north, 100 m up, controls at their trim values.
    let start = trim(&params, &TrimRequest::level(25.0))?;
    let mut initial = start.state;
    initial.position_ned_m.z = -100.0;
    let wind = WindModel::calm(physics_step_s)?;
    let mut plane = Aircraft::new(params.clone(), initial, start.command, wind, physics_step_s)?;

    // The autopilot designs its gains from the same model, and starts from the plant's state.
    let mut autopilot = Autopilot::new(&params, &DesignParams::default(), period_s)?;
    autopilot.reset(&plane.vehicle_state());
    let target = GuidanceCommand::hold(25.0, 90f64.to_radians(), 120.0);

    println!("  t (s)  airspeed (m/s)  course (deg)  altitude (m)");
    for k in 0..=(40.0 / period_s) as u64 {
        let state = plane.vehicle_state();
        if k % 1000 == 0 {
            println!(
                "{:7.1}  {:14.2}  {:12.1}  {:12.2}",
                state.time_s,
                state.airspeed_mps,
                state.course_rad.to_degrees(),
                state.altitude_m()
            );
        }
        let command = autopilot.step(&target, &state)?;
        plane.fly_period(Some(&command), steps_per_period)?;
    }
    Ok(())
}
