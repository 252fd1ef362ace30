//! One formation QP, solved once: the shipped `triangle` scenario's three aircraft at their start,
//! planned for by the centralized MPC (one QP for the formation), and the guidance it sends each
//! autopilot.
//!
//! `cargo run --release --example solve_formation_qp`

use autopilot::DesignParams;
use mpc::FormationMpc;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scenario = shared::shipped::load("triangle")?;
    // The MPC's guidance model needs the autopilot's closed altitude loop, as data.
    let altitude_loop =
        autopilot::altitude_loop_model(&scenario.aircraft, &DesignParams::default())?;
    let mut mpc = FormationMpc::new(&scenario, altitude_loop)?;

    // Every aircraft's state at the start, as the sim would publish it.
    let states = (0..scenario.vehicles.len())
        .map(|i| plant::start_plant(&scenario, i).map(|(p, _)| p.vehicle_state()))
        .collect::<Result<Vec<_>, _>>()?;

    let out = mpc.step(0.0, &states)?;
    for record in &out.solves {
        println!(
            "QP solved: {}, {} interior-point iterations, {:.2} ms (clarabel), largest slack {:.3} m",
            record.solved,
            record.iterations,
            record.solver_time_s * 1e3,
            record.max_slack_m
        );
    }
    println!("in force from t = {:.3} s:", out.effective_time_s);
    for (vehicle, command) in mpc.owned().iter().zip(&out.commands) {
        println!(
            "  aircraft {vehicle}: airspeed {:.2} m/s, course {:.1} deg, altitude {:.2} m",
            command.airspeed_mps,
            command.course_rad.to_degrees(),
            command.altitude_m
        );
    }
    Ok(())
}
