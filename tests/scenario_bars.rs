//! The scenario bars: every shipped scenario flown in process on simulated time, centralized and
//! decentralized (triangle also as a virtual structure; mixed, the triangle flown by a mixed
//! formation off from its model, by the triangle's bars; windy, and the triangle's route in a
//! crosswind, both flown at airspeed, by the same bars), judged by the metrics module.

use formation::report::Report;
use formation::{formation_run, report, scenario_files};
use shared::formation::Architecture;
use shared::scenario::{MpcMode, QpSolver, Scenario};

fn fly(name: &str, mode: MpcMode, architecture: Option<Architecture>) -> (Scenario, Report) {
    fly_with(name, mode, architecture, QpSolver::Clarabel)
}

fn fly_with(
    name: &str,
    mode: MpcMode,
    architecture: Option<Architecture>,
    solver: QpSolver,
) -> (Scenario, Report) {
    fly_spec(
        scenario_files::load(name).expect("shipped scenario"),
        mode,
        architecture,
        solver,
    )
}

fn fly_spec(
    mut scenario: Scenario,
    mode: MpcMode,
    architecture: Option<Architecture>,
    solver: QpSolver,
) -> (Scenario, Report) {
    scenario.mpc.mode = mode;
    scenario.mpc.qp_solver = solver;
    if let Some(a) = architecture {
        scenario.formation.architecture = a;
    }
    let recording = formation_run::run(&scenario, scenario.duration_s).expect("run");
    let m = recording.metrics();
    let r = report::build(&scenario, &recording, &m, "inprocess");
    println!("{}", report::summary(&r));
    (scenario, r)
}

/// Every MPC cycle solved its QPs (one, or one per aircraft), and every failure is counted.
fn assert_accounted(scenario: &Scenario, r: &Report) {
    let per_cycle = match scenario.mpc.mode {
        MpcMode::Centralized => 1,
        MpcMode::Decentralized => scenario.vehicles.len(),
    };
    let expected_cycles =
        (r.metrics.sim_time_s / scenario.rates.mpc_period_s - 1e-9).ceil() as usize;
    assert_eq!(r.mpc.cycles, expected_cycles);
    assert_eq!(r.mpc.solves, r.mpc.cycles * per_cycle);
    assert!(r.mpc.failures <= r.mpc.solves);
}

fn triangle_bars(mode: MpcMode, architecture: Option<Architecture>, solver: QpSolver) {
    formation_bars("triangle", mode, architecture, solver);
}

/// The triangle's bars, on its route, for `name`.
fn formation_bars(name: &str, mode: MpcMode, architecture: Option<Architecture>, solver: QpSolver) {
    let (s, r) = fly_with(name, mode, architecture, solver);
    assert_formation_bars(&s, &r);
}

/// The triangle's bars: no collision; formation error rms <= 3 m and max <= 10 m after the first
/// 20 s; tracking rms <= 5 m; separation >= d_min - 0.5 m; every cycle accounted for.
fn assert_formation_bars(s: &Scenario, r: &Report) {
    assert_eq!(r.metrics.collisions, 0);
    assert!(
        r.metrics.formation_error_rms_m <= 3.0,
        "formation rms {}",
        r.metrics.formation_error_rms_m
    );
    assert!(
        r.metrics.formation_error_max_m <= 10.0,
        "formation max {}",
        r.metrics.formation_error_max_m
    );
    assert!(
        r.metrics.tracking_error_rms_m <= 5.0,
        "tracking rms {}",
        r.metrics.tracking_error_rms_m
    );
    assert!(
        r.metrics.min_separation_m >= s.mpc.d_min_m - 0.5,
        "separation {}",
        r.metrics.min_separation_m
    );
    assert_accounted(s, r);
}

/// One test per MPC mode of `$bars(mode, args...)`.
macro_rules! in_both_modes {
    ($centralized:ident, $decentralized:ident, $bars:ident $(, $arg:expr)*) => {
        #[test]
        fn $centralized() {
            $bars(MpcMode::Centralized $(, $arg)*);
        }

        #[test]
        fn $decentralized() {
            $bars(MpcMode::Decentralized $(, $arg)*);
        }
    };
}

in_both_modes!(
    triangle_centralized,
    triangle_decentralized,
    triangle_bars,
    None,
    QpSolver::Clarabel
);
in_both_modes!(
    triangle_virtual_structure_centralized,
    triangle_virtual_structure_decentralized,
    triangle_bars,
    Some(Architecture::VirtualStructure),
    QpSolver::Clarabel
);
// The same bars with the stage-structured Riccati interior point solving the QPs.
in_both_modes!(
    triangle_centralized_riccati,
    triangle_decentralized_riccati,
    triangle_bars,
    None,
    QpSolver::Riccati
);

/// Three different airframes, every plant 20 % heavier than its controllers' model: the
/// triangle's route within the triangle's bars.
fn mixed_bars(mode: MpcMode) {
    formation_bars("mixed", mode, None, QpSolver::Clarabel);
}

in_both_modes!(mixed_centralized, mixed_decentralized, mixed_bars);

/// The racetrack flown at airspeed in a 12 m/s crosswind with moderate gusts: the triangle's
/// bars.
fn windy_bars(mode: MpcMode) {
    formation_bars("windy", mode, None, QpSolver::Clarabel);
}

in_both_modes!(windy_centralized, windy_decentralized, windy_bars);

/// The shipped triangle route flown at airspeed in 10 m/s of wind from the west (refused on its
/// ground-speed timetable): its own bars.
fn triangle_crosswind_bars(mode: MpcMode) {
    let text = shared::shipped::SHIPPED
        .iter()
        .find(|(n, _)| *n == "triangle")
        .map(|(_, t)| *t)
        .unwrap()
        .replacen(
            "kind = \"waypoints\"",
            "kind = \"waypoints\"\ntiming = \"airspeed\"",
            1,
        )
        .replacen("gusts = \"none\"", "east_mps = 10.0\ngusts = \"none\"", 1);
    let scenario = Scenario::from_toml_str(&text, "triangle-crosswind.toml").expect("valid");
    assert!(scenario.route.timing_wind_ne_mps().is_some());
    let (s, r) = fly_spec(scenario, mode, None, QpSolver::Clarabel);
    assert_formation_bars(&s, &r);
}

in_both_modes!(
    triangle_crosswind_centralized,
    triangle_crosswind_decentralized,
    triangle_crosswind_bars
);

/// The triangle with `extra` after its `[aircraft]` table.
fn triangle_with(extra: &str) -> Scenario {
    let text = shared::shipped::SHIPPED
        .iter()
        .find(|(n, _)| *n == "triangle")
        .map(|(_, t)| *t)
        .unwrap();
    let text = text.replacen(
        "model = \"aerosonde\"\n",
        &format!("model = \"aerosonde\"\n{extra}\n"),
        1,
    );
    Scenario::from_toml_str(&text, "triangle-with.toml").expect("valid")
}

#[test]
fn the_plant_flies_the_plant_and_the_autopilot_is_designed_from_the_model() {
    // A: wingman 1's plant 20 % heavier than its model. B: wingman 1 modelled as that heavier
    // plant, no mismatch. C: the triangle.
    let a = triangle_with("[[aircraft.vehicle]]\nindex = 1\nmismatch = { mass = 1.2 }");
    let heavy = &a.airframes[1].plant;
    let b = triangle_with(&format!(
        "[[aircraft.vehicle]]\nindex = 1\nparams = {{ mass_kg = {:?}, jx_kgm2 = {:?}, \
         jy_kgm2 = {:?}, jz_kgm2 = {:?}, jxz_kgm2 = {:?} }}",
        heavy.mass_kg, heavy.jx_kgm2, heavy.jy_kgm2, heavy.jz_kgm2, heavy.jxz_kgm2
    ));
    let c = triangle_with("");
    assert_eq!(&b.airframes[1].plant, heavy);
    let loops = |s: &Scenario| formation_run::build_loops(s).expect("builds");
    let (la, lb, lc) = (loops(&a), loops(&b), loops(&c));
    // A's plant is B's; A's autopilot is C's.
    assert_eq!(la[1].plant().params(), heavy);
    assert_eq!(la[1].plant().params(), lb[1].plant().params());
    assert_eq!(la[1].autopilot().gains(), lc[1].autopilot().gains());
    assert_ne!(la[1].autopilot().gains(), lb[1].autopilot().gains());
    // And so they fly: A neither as B (the same plant, other gains) nor as C.
    let digest = |s: &Scenario| {
        formation_run::run(s, 5.0)
            .expect("flies")
            .trajectory_digest()
    };
    let (da, db, dc) = (digest(&a), digest(&b), digest(&c));
    assert_ne!(da, db);
    assert_ne!(da, dc);
    assert_ne!(db, dc);
}

fn obstacles_bars(mode: MpcMode, solver: QpSolver) {
    let (s, r) = fly_with("obstacles", mode, None, solver);
    assert_eq!(r.metrics.collisions, 0);
    let clearance = r
        .metrics
        .min_obstacle_clearance_m
        .expect("the scenario has obstacles");
    assert!(clearance >= 0.0, "obstacle clearance {clearance}");
    assert!(
        r.metrics.formation_error_final_rms_m <= 3.0,
        "final formation rms {}",
        r.metrics.formation_error_final_rms_m
    );
    assert_accounted(&s, &r);
}

fn crossing_bars(mode: MpcMode, solver: QpSolver) {
    let (s, r) = fly_with("crossing", mode, None, solver);
    assert_eq!(r.metrics.collisions, 0);
    assert!(
        r.metrics.min_separation_m >= s.mpc.d_min_m - 0.5,
        "separation {}",
        r.metrics.min_separation_m
    );
    assert_accounted(&s, &r);
}

fn safe_and_accounted(mode: MpcMode, name: &str) {
    let (s, r) = fly(name, mode, None);
    assert_eq!(r.metrics.collisions, 0);
    assert_accounted(&s, &r);
}

in_both_modes!(
    obstacles_centralized,
    obstacles_decentralized,
    obstacles_bars,
    QpSolver::Clarabel
);
in_both_modes!(
    obstacles_centralized_riccati,
    obstacles_decentralized_riccati,
    obstacles_bars,
    QpSolver::Riccati
);
in_both_modes!(
    crossing_centralized,
    crossing_decentralized,
    crossing_bars,
    QpSolver::Clarabel
);
in_both_modes!(
    crossing_centralized_riccati,
    crossing_decentralized_riccati,
    crossing_bars,
    QpSolver::Riccati
);
in_both_modes!(
    gusts_centralized,
    gusts_decentralized,
    safe_and_accounted,
    "gusts"
);
in_both_modes!(
    reconfigure_centralized,
    reconfigure_decentralized,
    safe_and_accounted,
    "reconfigure"
);
in_both_modes!(
    swarm9_centralized,
    swarm9_decentralized,
    safe_and_accounted,
    "swarm9"
);

#[test]
fn the_same_scenario_gives_bit_identical_trajectories() {
    for mode in [MpcMode::Centralized, MpcMode::Decentralized] {
        let mut scenario = scenario_files::load("gusts").unwrap();
        scenario.mpc.mode = mode;
        let digest = || {
            let rec = formation_run::run(&scenario, 30.0).unwrap();
            rec.trajectory_digest()
        };
        assert_eq!(digest(), digest(), "{mode:?}");
    }
}
