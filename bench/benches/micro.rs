//! In-process micro benchmarks (divan): one plant step, one autopilot step, one MPC cycle of
//! the triangle. `cargo bench -p bench`.

use formation::formation_run::{altitude_loop_model, build_loops};
use mpc::FormationMpc;
use shared::GuidanceCommand;

fn main() {
    divan::main();
}

fn triangle() -> shared::scenario::Scenario {
    shared::shipped::load("triangle").expect("the shipped triangle loads")
}

/// One 1 ms RK4 step of one Aerosonde in calm air, the trim command held.
#[divan::bench]
fn plant_step(bencher: divan::Bencher) {
    let scenario = triangle();
    let (mut plant, command) = plant::start_plant(&scenario, 0).expect("trims");
    bencher.bench_local(|| plant.fly_period(Some(&command), 1).expect("steps"));
}

/// One autopilot step on the start state, towards a changed set-point.
#[divan::bench]
fn autopilot_step(bencher: divan::Bencher) {
    let loops = build_loops(&triangle()).expect("builds");
    let mut autopilot = loops[0].autopilot().clone();
    let state = loops[0].plant().vehicle_state();
    let guidance = GuidanceCommand::hold(
        state.airspeed_mps + 1.0,
        state.course_rad + 0.1,
        state.altitude_m() + 5.0,
    );
    bencher.bench_local(|| {
        autopilot
            .step(divan::black_box(&guidance), divan::black_box(&state))
            .expect("steps")
    });
}

/// One centralized MPC cycle of the triangle (3 aircraft, Np 20) from its start states: QP
/// update and clarabel solve.
#[divan::bench(sample_count = 20)]
fn mpc_cycle_triangle(bencher: divan::Bencher) {
    let scenario = triangle();
    let loops = build_loops(&scenario).expect("builds");
    let states: Vec<_> = loops.iter().map(|l| l.plant().vehicle_state()).collect();
    let mut mpc = FormationMpc::new(&scenario, altitude_loop_model(&scenario).expect("designs"))
        .expect("builds");
    mpc.step(0.0, &states).expect("first cycle");
    bencher.bench_local(|| mpc.step(0.0, &states).expect("cycle"));
}
