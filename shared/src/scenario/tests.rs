use super::*;
use proptest::prelude::*;
use std::f64::consts::PI;

/// A valid scenario that spells out every table, so that each test can change one line.
const BASE: &str = r#"name = "base"
duration_s = 120.0

[aircraft]
model = "aerosonde"

[formation]
shape = "triangle"
spacing_m = 35.0
architecture = "leader_follower"

[vehicles]
count = 3

[route]
kind = "waypoints"
turn_radius_m = 300.0
closed = false
waypoints = [
    { north_m = 0.0, east_m = 0.0, altitude_m = 100.0, airspeed_mps = 25.0 },
    { north_m = 1500.0, east_m = 0.0, altitude_m = 100.0, airspeed_mps = 24.0 },
    { north_m = 1500.0, east_m = 1500.0, altitude_m = 130.0, airspeed_mps = 26.0 },
]

[[obstacles]]
north_m = 800.0
east_m = 100.0
radius_m = 30.0

[wind]
north_mps = 0.0
east_mps = 0.0
down_mps = 0.0
gusts = "light"
seed = 3

[rates]
physics_hz = 1000.0
autopilot_hz = 200.0
mpc_hz = 10.0

[mpc]
prediction_step_s = 0.5
horizon = 20
control_horizon = 10
constraint_horizon = 20
d_min_m = 10.0
obstacle_margin_m = 10.0
slack_penalty = 10000.0
mode = "centralized"

[mpc.weights]
position = 1.0
velocity = 0.5
acceleration = 2.0
terminal_position = 5.0
terminal_velocity = 2.5
vertical_scale = 1.0

[mpc.bounds]
airspeed_min_mps = 18.0
airspeed_max_mps = 35.0
bank_max_deg = 30.0
climb_rate_max_mps = 5.0
accel_along_max_mps2 = 2.0
accel_vertical_max_mps2 = 2.0
altitude_min_m = 20.0
altitude_max_m = 1000.0
"#;

const FILE: &str = "test.toml";

/// BASE with the first occurrence of `from` replaced by `to`.
fn edit(from: &str, to: &str) -> String {
    edit_text(BASE, from, to)
}

fn edit_text(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "the base scenario has no `{from}`");
    text.replacen(from, to, 1)
}

fn load(text: &str) -> std::result::Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(text, FILE)
}

fn error_of(text: &str) -> ScenarioError {
    match load(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e,
    }
}

/// The text fails validation on `field`, and the message names the file and the field and
/// contains `needle`.
fn assert_invalid(text: &str, field: &str, needle: &str) -> ScenarioError {
    let e = error_of(text);
    let msg = e.to_string();
    assert!(
        matches!(e, ScenarioError::Invalid { .. }),
        "not a semantic error: {msg}"
    );
    assert_eq!(e.field(), Some(field), "{msg}");
    assert!(msg.starts_with(FILE), "{msg}");
    assert!(msg.contains(&format!("`{field}`")), "{msg}");
    assert!(msg.contains(needle), "`{needle}` not in: {msg}");
    e
}

/// 1-based line of the first line of BASE containing `needle`.
fn base_line(needle: &str) -> usize {
    BASE.lines().position(|l| l.contains(needle)).unwrap() + 1
}

#[test]
fn the_base_scenario_is_valid_and_resolved() {
    let s = load(BASE).unwrap();
    assert_eq!(s.name, "base");
    assert_eq!(s.duration_s, 120.0);
    assert_eq!(s.aircraft, AircraftParams::aerosonde());
    assert_eq!(s.formation.shape, FormationShape::Triangle);
    assert_eq!(s.formation.architecture, Architecture::LeaderFollower);
    assert_eq!(s.formation.spacing_m, 35.0);
    assert_eq!(s.formation.slots[2], Vector3::new(-35.0, 35.0, 0.0));
    assert_eq!(s.vehicle_count(), 3);
    // Each vehicle starts in its slot around the route's start, on its course, at its speed
    // (the first leg flies at the second waypoint's 24 m/s).
    for (v, slot) in s.vehicles.iter().zip(&s.formation.slots) {
        assert_eq!(v.position_ned_m, Vector3::new(slot.x, slot.y, -100.0));
        assert_eq!(v.course_rad, 0.0);
        assert_eq!(v.airspeed_mps, 24.0);
    }
    assert_eq!(s.obstacles.len(), 1);
    assert_eq!(s.obstacles[0].center_ne_m, Vector2::new(800.0, 100.0));
    assert_eq!(s.obstacles[0].top_altitude_m, None);
    assert_eq!(s.wind.gusts, GustLevel::Light);
    assert_eq!(s.wind.seed, 3);
    assert_eq!(s.rates.physics_steps_per_autopilot_period(), 5);
    assert_eq!(s.rates.autopilot_periods_per_mpc_period(), 20);
    assert_eq!(s.mpc.bounds.bank_max_rad, 30f64.to_radians());
    assert_eq!(s.mpc.compute_delay_s, 0.005);
    assert!(s.events.is_empty());
    assert!(!s.route.is_closed());
}

#[test]
fn everything_but_name_duration_formation_and_route_has_defaults() {
    let text = r#"
name = "minimal"
duration_s = 60
[formation]
shape = "column"
spacing_m = 30
[route]
kind = "racetrack"
straight_length_m = 1000
turn_radius_m = 300
altitude_m = 100
airspeed_mps = 25
"#;
    let s = load(text).unwrap();
    assert_eq!(s.vehicle_count(), 3);
    assert_eq!(s.aircraft, AircraftParams::aerosonde());
    assert_eq!(s.formation.architecture, Architecture::LeaderFollower);
    assert!(s.obstacles.is_empty());
    assert_eq!(
        s.wind,
        WindSpec {
            steady_ned_mps: Vector3::zeros(),
            gusts: GustLevel::None,
            seed: 1
        }
    );
    assert_eq!(
        s.rates,
        Rates {
            physics_step_s: 0.001,
            autopilot_period_s: 0.005,
            mpc_period_s: 0.1
        }
    );
    let m = s.mpc;
    assert_eq!(
        (
            m.prediction_step_s,
            m.horizon,
            m.control_horizon,
            m.constraint_horizon
        ),
        (0.5, 20, 10, 20)
    );
    assert_eq!(m.weights, MpcWeights::default());
    assert_eq!(
        (
            m.weights.position,
            m.weights.velocity,
            m.weights.acceleration
        ),
        (1.0, 0.5, 2.0)
    );
    assert_eq!(
        (
            m.weights.terminal_position,
            m.weights.terminal_velocity,
            m.weights.vertical_scale
        ),
        (5.0, 2.5, 1.0)
    );
    let b = m.bounds;
    assert_eq!(
        (b.airspeed_min_mps, b.airspeed_max_mps, b.climb_rate_max_mps),
        (18.0, 35.0, 5.0)
    );
    assert!((b.bank_max_rad - PI / 6.0).abs() < 1e-15);
    assert_eq!(
        (
            b.accel_along_max_mps2,
            b.accel_vertical_max_mps2,
            b.altitude_min_m,
            b.altitude_max_m
        ),
        (2.0, 2.0, 20.0, 1000.0)
    );
    assert_eq!(
        (m.d_min_m, m.obstacle_margin_m, m.slack_penalty),
        (10.0, 10.0, 1e4)
    );
    assert_eq!(m.mode, MpcMode::Centralized);
    assert_eq!(m.compute_delay_s, s.rates.autopilot_period_s);
    assert!(s.route.is_closed());
}

#[test]
fn the_annotated_example_in_the_module_doc_is_a_valid_scenario() {
    let source = include_str!("mod.rs");
    let example: String = source
        .lines()
        .skip_while(|l| *l != "//! ```toml")
        .skip(1)
        .take_while(|l| *l != "//! ```")
        .map(|l| {
            l.strip_prefix("//! ")
                .unwrap_or(l.trim_start_matches("//!"))
        })
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(example.contains("[mpc.bounds]"), "{example}");
    let s = Scenario::from_toml_str(&example, "doc.toml").unwrap();
    assert_eq!(s.name, "triangle");
    assert_eq!(s.events.len(), 2);
    assert_eq!(s.mpc, load(BASE).unwrap().mpc);
}

#[test]
fn the_scenario_serializes_to_json_with_its_name() {
    let s = load(BASE).unwrap();
    let json = serde_json::to_value(&s).unwrap();
    assert_eq!(json["name"], "base");
}

// ---- parse errors: file, line, column and field ----

fn assert_parse_error(text: &str, line: usize, field: Option<&str>, needle: &str) {
    let e = error_of(text);
    let msg = e.to_string();
    let ScenarioError::Parse {
        file,
        line: l,
        column,
        field: f,
        ..
    } = &e
    else {
        panic!("not a parse error: {msg}");
    };
    assert_eq!(file, FILE);
    assert_eq!(*l, line, "{msg}");
    assert_eq!(f.as_deref(), field, "{msg}");
    assert!(
        msg.starts_with(&format!("{FILE}:{line}:{column}: ")),
        "{msg}"
    );
    if let Some(f) = field {
        assert!(msg.contains(&format!("`{f}`")), "{msg}");
    }
    assert!(msg.contains(needle), "`{needle}` not in: {msg}");
}

#[test]
fn unknown_keys_are_refused_with_file_line_column_and_field() {
    let line = base_line("control_horizon");
    let text = edit("control_horizon = 10", "control_horizn = 10");
    assert_parse_error(&text, line, Some("mpc.control_horizn"), "unknown field");
    let e = error_of(&text);
    assert!(matches!(e, ScenarioError::Parse { column: 1, .. }));

    let line = base_line("terminal_velocity");
    let text = edit("terminal_velocity = 2.5", "terminal_velocty = 2.5");
    assert_parse_error(
        &text,
        line,
        Some("mpc.weights.terminal_velocty"),
        "unknown field",
    );

    let line = base_line("north_m = 1500.0, east_m = 0.0");
    let text = edit(
        "altitude_m = 100.0, airspeed_mps = 24.0",
        "alt_m = 100.0, airspeed_mps = 24.0",
    );
    assert_parse_error(&text, line, Some("route.waypoints[1].alt_m"), "alt_m");

    let text = format!("{BASE}\n[extra]\nkey = 1\n");
    let line = text.lines().count() - 1;
    assert_parse_error(&text, line, Some("extra"), "unknown field");
}

#[test]
fn wrong_types_and_values_are_refused_with_the_field() {
    let line = base_line("count = 3");
    assert_parse_error(
        &edit("count = 3", "count = \"three\""),
        line,
        Some("vehicles.count"),
        "invalid type",
    );
    assert_parse_error(
        &edit("count = 3", "count = -1"),
        line,
        Some("vehicles.count"),
        "-1",
    );
    assert_parse_error(
        &edit("count = 3", "count = 3.5"),
        line,
        Some("vehicles.count"),
        "floating point",
    );
    let line = base_line("shape = \"triangle\"");
    assert_parse_error(
        &edit("shape = \"triangle\"", "shape = \"diamond\""),
        line,
        Some("formation.shape"),
        "diamond",
    );
    let line = base_line("gusts");
    assert_parse_error(
        &edit("gusts = \"light\"", "gusts = \"severe\""),
        line,
        Some("wind.gusts"),
        "severe",
    );
    let line = base_line("model");
    assert_parse_error(
        &edit("model = \"aerosonde\"", "model = \"cessna\""),
        line,
        Some("aircraft.model"),
        "cessna",
    );
}

#[test]
fn missing_keys_and_broken_toml_are_refused() {
    let e = error_of(&edit("duration_s = 120.0\n", ""));
    assert!(e.to_string().contains("duration_s"), "{e}");
    assert!(e.to_string().starts_with("test.toml:1:1: "), "{e}");
    let line = base_line("[formation]");
    assert_parse_error(
        &edit("shape = \"triangle\"\n", ""),
        line,
        Some("formation"),
        "shape",
    );
    assert_parse_error(&edit("[mpc]", "[mpc"), base_line("[mpc]"), None, "");
    assert_parse_error("name = \"unterminated\n", 1, None, "");
    // A syntax error inside a key's value names the key: the parser recovers the rest.
    assert_parse_error(
        &edit("horizon = 20", "horizon = 2x0"),
        base_line("horizon = 20"),
        Some("mpc.horizon"),
        "",
    );
    assert_parse_error(
        &edit("altitude_m = 130.0", "altitude_m = 13x0.0"),
        base_line("altitude_m = 130.0"),
        Some("route.waypoints[2].altitude_m"),
        "invalid float",
    );
    // A key left out has nothing to name; a quoted key that is not bare is quoted in the path.
    assert_parse_error(
        &edit("horizon = 20", "= 20"),
        base_line("horizon = 20"),
        None,
        "",
    );
    assert_parse_error(
        &edit("horizon = 20", "\"hori zon\" = 20"),
        base_line("horizon = 20"),
        Some("mpc.\"hori zon\""),
        "unknown field",
    );
    assert_parse_error(
        &edit("horizon = 20", "horizon = 20\nhorizon = 21"),
        base_line("horizon = 20") + 1,
        None,
        "duplicate",
    );
    // A partial aircraft table is refused by the schema, naming what is missing.
    let e = error_of(&edit(
        "model = \"aerosonde\"",
        "model = \"aerosonde\"\n[aircraft.params]\nmass_kg = 3.0",
    ));
    assert_eq!(e.field(), Some("aircraft.params"), "{e}");
    assert!(e.to_string().contains("missing field"), "{e}");
}

// ---- semantic checks: each names the field ----

#[test]
fn name_and_duration_are_checked() {
    assert_invalid(&edit("name = \"base\"", "name = \" \""), "name", "empty");
    for bad in ["0.0", "-5.0"] {
        assert_invalid(
            &edit("duration_s = 120.0", &format!("duration_s = {bad}")),
            "duration_s",
            "must be positive",
        );
    }
}

#[test]
fn vehicle_count_must_be_between_one_and_the_limit() {
    for bad in [0, 17, 1000] {
        assert_invalid(
            &edit("count = 3", &format!("count = {bad}")),
            "vehicles.count",
            "1..=16",
        );
    }
    assert!(load(&edit("count = 3", "count = 1")).is_ok());
    // Sixteen in a chevron of 10 m (rank 8 is 80 m out) still hold their slots in 300 m turns.
    let text = edit("count = 3", "count = 16");
    let s = load(&edit_text(&text, "spacing_m = 35.0", "spacing_m = 10.0")).unwrap();
    assert_eq!(s.vehicle_count(), MAX_VEHICLES);
}

#[test]
fn formation_slots_closer_than_d_min_are_refused() {
    let line = base_line("spacing_m = 35.0");
    // A triangle's nearest slots are spacing * sqrt(2) apart: 7.1 m < 10 m.
    let e = assert_invalid(
        &edit("spacing_m = 35.0", "spacing_m = 5.0"),
        "formation.spacing_m",
        "closer than mpc.d_min_m",
    );
    assert_eq!(e.line(), Some(line));
    assert!(matches!(
        e.problem(),
        Some(Problem::SlotsTooClose { a: 0, b: 1, .. })
    ));
    assert_invalid(
        &edit("d_min_m = 10.0", "d_min_m = 50.0"),
        "formation.spacing_m",
        "closer than mpc.d_min_m (50 m)",
    );
    let custom = edit(
        "shape = \"triangle\"\nspacing_m = 35.0",
        "shape = \"custom\"\noffsets = [[0, 0, 0], [-30, -30, 0], [-30, -25, 5]]",
    );
    assert_invalid(&custom, "formation.offsets", "slots 1 and 2");
}

#[test]
fn event_slots_closer_than_d_min_are_refused() {
    let text = format!("{BASE}\n[[formation.events]]\nat_s = 30.0\nspacing_m = 6.0\n");
    assert_invalid(
        &text,
        "formation.events[0].spacing_m",
        "closer than mpc.d_min_m",
    );
    let text = format!(
        "{BASE}\n[[formation.events]]\nat_s = 30.0\nshape = \"custom\"\noffsets = [[0, 0, 0], [-20, 0, 0], [-25, 0, 0]]\n"
    );
    assert_invalid(&text, "formation.events[0].offsets", "slots 1 and 2");
}

#[test]
fn horizons_must_fit_inside_the_prediction_horizon() {
    let line = base_line("control_horizon");
    let e = assert_invalid(
        &edit("control_horizon = 10", "control_horizon = 25"),
        "mpc.control_horizon",
        "is 25, must be in 1..=20 (mpc.horizon)",
    );
    assert_eq!(e.line(), Some(line));
    assert_invalid(
        &edit("control_horizon = 10", "control_horizon = 0"),
        "mpc.control_horizon",
        "1..=20",
    );
    assert_invalid(
        &edit("constraint_horizon = 20", "constraint_horizon = 21"),
        "mpc.constraint_horizon",
        "1..=20",
    );
    assert_invalid(
        &edit("constraint_horizon = 20", "constraint_horizon = 0"),
        "mpc.constraint_horizon",
        "1..=20",
    );
    for bad in [0, 201] {
        assert_invalid(
            &edit("horizon = 20", &format!("horizon = {bad}")),
            "mpc.horizon",
            "1..=200",
        );
    }
    // Np below the default Nu: Nu is then the one out of range.
    assert_invalid(
        &edit("horizon = 20", "horizon = 5"),
        "mpc.control_horizon",
        "1..=5",
    );
}

#[test]
fn the_prediction_step_must_be_positive() {
    for bad in ["0.0", "-0.1"] {
        assert_invalid(
            &edit(
                "prediction_step_s = 0.5",
                &format!("prediction_step_s = {bad}"),
            ),
            "mpc.prediction_step_s",
            "must be positive",
        );
    }
}

#[test]
fn a_vehicle_starting_inside_an_obstacle_and_its_margin_is_refused() {
    // The right wingman starts at (-35, 35); a 10 m cylinder 5 m from it, margin 10 m.
    let text = edit(
        "north_m = 800.0\neast_m = 100.0\nradius_m = 30.0",
        "north_m = -35.0\neast_m = 50.0\nradius_m = 10.0",
    );
    let e = assert_invalid(
        &text,
        "obstacles[0]",
        "vehicle 2 start 5.0 m from its surface",
    );
    assert_eq!(e.line(), Some(base_line("[[obstacles]]")));
    // Outside the radius but inside the margin counts too; beyond it is fine.
    let text = edit(
        "north_m = 800.0\neast_m = 100.0\nradius_m = 30.0",
        "north_m = -35.0\neast_m = 54.0\nradius_m = 10.0",
    );
    assert_invalid(
        &text,
        "obstacles[0]",
        "start 9.0 m from its surface, inside mpc.obstacle_margin_m",
    );
    let text = edit(
        "north_m = 800.0\neast_m = 100.0\nradius_m = 30.0",
        "north_m = -35.0\neast_m = 66.0\nradius_m = 10.0",
    );
    assert!(load(&text).is_ok());
    // Under the top it counts; above it the cylinder is no obstacle.
    let text = edit(
        "north_m = 800.0\neast_m = 100.0\nradius_m = 30.0",
        "north_m = -35.0\neast_m = 40.0\nradius_m = 10.0\ntop_altitude_m = 90.0",
    );
    assert!(load(&text).is_ok());
}

#[test]
fn rates_must_be_whole_multiples_of_the_physics_step() {
    assert_invalid(
        &edit("autopilot_hz = 200.0", "autopilot_hz = 300.0"),
        "rates.autopilot_hz",
        "not a whole multiple of the physics step",
    );
    // Faster than the physics: a period below one step.
    assert_invalid(
        &edit("autopilot_hz = 200.0", "autopilot_hz = 2500.0"),
        "rates.autopilot_hz",
        "not a whole multiple",
    );
    assert_invalid(
        &edit("mpc_hz = 10.0", "mpc_hz = 30.0"),
        "rates.mpc_hz",
        "not a whole multiple of the autopilot period",
    );
    assert_invalid(
        &edit("physics_hz = 1000.0", "physics_hz = 1e6"),
        "rates.physics_hz",
        "at most 100000 Hz",
    );
    // 1200 Hz, 200 Hz (6 steps), 8 Hz (25 periods): whole multiples, though 1/1200 is not exact.
    let text = edit("physics_hz = 1000.0", "physics_hz = 1200.0");
    let s = load(&edit_text(&text, "mpc_hz = 10.0", "mpc_hz = 8.0")).unwrap();
    assert_eq!(s.rates.physics_steps_per_autopilot_period(), 6);
    assert_eq!(s.rates.autopilot_periods_per_mpc_period(), 25);
    for (key, line) in [
        ("physics_hz = 1000.0", "rates.physics_hz"),
        ("autopilot_hz = 200.0", "rates.autopilot_hz"),
        ("mpc_hz = 10.0", "rates.mpc_hz"),
    ] {
        let (name, _) = key.split_once(" = ").unwrap();
        assert_invalid(
            &edit(key, &format!("{name} = 0.0")),
            line,
            "must be positive",
        );
    }
}

#[test]
fn non_positive_speeds_radii_and_spacings_are_refused() {
    let cases = [
        (
            "altitude_m = 100.0, airspeed_mps = 24.0",
            "altitude_m = 100.0, airspeed_mps = 0.0",
            "route.waypoints[1].airspeed_mps",
        ),
        (
            "altitude_m = 100.0, airspeed_mps = 24.0",
            "altitude_m = 100.0, airspeed_mps = -24.0",
            "route.waypoints[1].airspeed_mps",
        ),
        (
            "turn_radius_m = 300.0",
            "turn_radius_m = 0.0",
            "route.turn_radius_m",
        ),
        (
            "spacing_m = 35.0",
            "spacing_m = -35.0",
            "formation.spacing_m",
        ),
        ("radius_m = 30.0", "radius_m = 0.0", "obstacles[0].radius_m"),
        (
            "slack_penalty = 10000.0",
            "slack_penalty = 0.0",
            "mpc.slack_penalty",
        ),
        (
            "climb_rate_max_mps = 5.0",
            "climb_rate_max_mps = 0.0",
            "mpc.bounds.climb_rate_max_mps",
        ),
        (
            "accel_along_max_mps2 = 2.0",
            "accel_along_max_mps2 = -1.0",
            "mpc.bounds.accel_along_max_mps2",
        ),
        (
            "airspeed_min_mps = 18.0",
            "airspeed_min_mps = 0.0",
            "mpc.bounds.airspeed_min_mps",
        ),
    ];
    for (from, to, field) in cases {
        assert_invalid(&edit(from, to), field, "must be positive");
    }
    assert_invalid(
        &edit("obstacle_margin_m = 10.0", "obstacle_margin_m = -1.0"),
        "mpc.obstacle_margin_m",
        "must not be negative",
    );
    let racetrack = r#"[route]
kind = "racetrack"
straight_length_m = 1000
turn_radius_m = 300
altitude_m = 100
airspeed_mps = 0
"#;
    let start = BASE.find("[route]").unwrap();
    let end = BASE.find("[[obstacles]]").unwrap();
    let text = format!("{}{racetrack}\n{}", &BASE[..start], &BASE[end..]);
    assert_invalid(&text, "route.airspeed_mps", "must be positive");
    let text = edit_text(&text, "airspeed_mps = 0", "airspeed_mps = 25");
    assert!(load(&text).is_ok());
    assert_invalid(
        &edit_text(&text, "straight_length_m = 1000", "straight_length_m = -1"),
        "route.straight_length_m",
        "must not be negative",
    );
}

#[test]
fn route_airspeeds_outside_the_band_are_refused() {
    let e = assert_invalid(
        &edit(
            "altitude_m = 130.0, airspeed_mps = 26.0",
            "altitude_m = 130.0, airspeed_mps = 40.0",
        ),
        "route.waypoints[2].airspeed_mps",
        "outside the airspeed band [18, 35]",
    );
    assert_eq!(
        e.line(),
        Some(base_line("north_m = 1500.0, east_m = 1500.0"))
    );
    assert_invalid(
        &edit("airspeed_min_mps = 18.0", "airspeed_min_mps = 24.5"),
        "route.waypoints[1].airspeed_mps",
        "outside the airspeed band",
    );
    assert_invalid(
        &edit("airspeed_max_mps = 35.0", "airspeed_max_mps = 15.0"),
        "mpc.bounds.airspeed_max_mps",
        "not above mpc.bounds.airspeed_min_mps",
    );
}

#[test]
fn turns_tighter_than_the_bank_limit_allows_are_refused() {
    // At 24 m/s, 30 deg of bank allows 101.7 m.
    let e = assert_invalid(
        &edit("turn_radius_m = 300.0", "turn_radius_m = 90.0"),
        "route.turn_radius_m",
        "tighter than the 101.7 m that 24 m/s at waypoint 1 allows",
    );
    assert!(e.to_string().contains("R >= V^2 / (g tan bank_max)"), "{e}");
    assert_invalid(
        &edit("bank_max_deg = 30.0", "bank_max_deg = 5.0"),
        "route.turn_radius_m",
        "tighter than",
    );
    for bad in ["0.0", "90.0", "-10.0"] {
        assert_invalid(
            &edit("bank_max_deg = 30.0", &format!("bank_max_deg = {bad}")),
            "mpc.bounds.bank_max_deg",
            "between 0 and 90",
        );
    }
}

#[test]
fn climbs_steeper_than_the_limit_are_refused() {
    // 600 m up over about 1.4 km at 26 m/s: about 11 m/s.
    assert_invalid(
        &edit("altitude_m = 130.0", "altitude_m = 700.0"),
        "route.waypoints[2].altitude_m",
        "above mpc.bounds.climb_rate_max_mps (5 m/s)",
    );
    assert_invalid(
        &edit("climb_rate_max_mps = 5.0", "climb_rate_max_mps = 0.3"),
        "route.waypoints[2].altitude_m",
        "vertical rate of 0.5",
    );
}

#[test]
fn route_altitudes_outside_the_band_are_refused() {
    assert_invalid(
        &edit("altitude_m = 130.0", "altitude_m = 1500.0"),
        "route.waypoints[2].altitude_m",
        "outside the altitude band",
    );
    assert_invalid(
        &edit("altitude_max_m = 1000.0", "altitude_max_m = 10.0"),
        "mpc.bounds.altitude_max_m",
        "not above",
    );
}

const INITIAL: &str = r#"
[[vehicles.initial]]
north_m = 0.0
east_m = 0.0
altitude_m = 100.0
course_deg = 370.0
airspeed_mps = 25.0

[[vehicles.initial]]
north_m = -40.0
east_m = -40.0
altitude_m = 100.0
course_deg = 0.0
airspeed_mps = 25.0

[[vehicles.initial]]
north_m = -40.0
east_m = 40.0
altitude_m = 110.0
course_deg = -90.0
airspeed_mps = 25.0
"#;

fn with_initial(initial: &str) -> String {
    edit("count = 3\n", &format!("count = 3\n{initial}"))
}

#[test]
fn explicit_initial_states_are_taken_and_checked() {
    let s = load(&with_initial(INITIAL)).unwrap();
    assert_eq!(
        s.vehicles[2].position_ned_m,
        Vector3::new(-40.0, 40.0, -110.0)
    );
    assert!((s.vehicles[0].course_rad - 10f64.to_radians()).abs() < 1e-12);
    assert!((s.vehicles[2].course_rad + PI / 2.0).abs() < 1e-12);
    // Count mismatch.
    let two = INITIAL.rsplit_once("[[vehicles.initial]]").unwrap().0;
    assert_invalid(
        &with_initial(two),
        "vehicles.initial",
        "has 2 entries but vehicles.count is 3",
    );
    assert_invalid(
        &with_initial(&INITIAL.replacen("airspeed_mps = 25.0", "airspeed_mps = 12.0", 1)),
        "vehicles.initial[0].airspeed_mps",
        "outside the airspeed band",
    );
    assert_invalid(
        &with_initial(&INITIAL.replacen("airspeed_mps = 25.0", "airspeed_mps = 0.0", 1)),
        "vehicles.initial[0].airspeed_mps",
        "must be positive",
    );
    assert_invalid(
        &with_initial(&INITIAL.replacen("altitude_m = 100.0", "altitude_m = 5.0", 1)),
        "vehicles.initial[0].altitude_m",
        "outside the altitude band",
    );
    assert_invalid(
        &with_initial(&INITIAL.replacen(
            "north_m = -40.0\neast_m = -40.0",
            "north_m = -5.0\neast_m = -5.0",
            1,
        )),
        "vehicles.initial[1]",
        "vehicles 0 and 1",
    );
}

#[test]
fn custom_offsets_are_counted_and_the_leader_stays_at_the_origin() {
    let custom = |offsets: &str| {
        edit(
            "shape = \"triangle\"\nspacing_m = 35.0",
            &format!("shape = \"custom\"\noffsets = {offsets}"),
        )
    };
    let s = load(&custom("[[0, 0, 0], [-30, -30, 0], [-30, 30, -5]]")).unwrap();
    assert_eq!(s.formation.slots[2], Vector3::new(-30.0, 30.0, -5.0));
    assert!((s.formation.spacing_m - 30.0 * 2f64.sqrt()).abs() < 1e-12);
    assert_invalid(
        &custom("[[0, 0, 0], [-30, -30, 0]]"),
        "formation.offsets",
        "has 2 entries but vehicles.count is 3",
    );
    assert_invalid(
        &custom("[[10, 0, 0], [-30, -30, 0], [-30, 30, 0]]"),
        "formation.offsets",
        "slot 0 the offset [10, 0, 0]",
    );
    let vs = edit_text(
        &custom("[[10, 0, 0], [-30, -30, 0], [-30, 30, 0]]"),
        "\"leader_follower\"",
        "\"virtual_structure\"",
    );
    assert!(load(&vs).is_ok(), "any offsets under virtual_structure");
    assert_invalid(
        &edit(
            "shape = \"triangle\"\nspacing_m = 35.0",
            "shape = \"custom\"",
        ),
        "formation.offsets",
        "is required for shape custom",
    );
    assert_invalid(
        &edit("shape = \"triangle\"", "shape = \"custom\""),
        "formation.spacing_m",
        "does not apply to shape custom",
    );
    assert_invalid(
        &edit(
            "spacing_m = 35.0",
            "spacing_m = 35.0\noffsets = [[0, 0, 0], [-30, -30, 0], [-30, 30, 0]]",
        ),
        "formation.offsets",
        "does not apply to shape triangle",
    );
    assert_invalid(
        &edit("spacing_m = 35.0\n", ""),
        "formation.spacing_m",
        "is required for shape triangle",
    );
}

fn with_events(events: &str) -> String {
    format!("{BASE}\n{events}")
}

#[test]
fn events_change_the_slots_in_time_order() {
    let s = load(&with_events(
        r#"
[[formation.events]]
at_s = 10.0
shape = "line_abreast"

[[formation.events]]
at_s = 20.0
swap = [1, 2]

[[formation.events]]
at_s = 30.0
spacing_m = 40.0
description = "open up"
"#,
    ))
    .unwrap();
    assert_eq!(s.events.len(), 3);
    assert_eq!(s.slots_at(0.0), s.formation.slots.as_slice());
    assert_eq!(s.slots_at(9.999), s.formation.slots.as_slice());
    assert_eq!(s.slots_at(10.0)[1], Vector3::new(0.0, -35.0, 0.0));
    assert_eq!(
        s.events[0].description,
        "line_abreast formation, spacing 35 m"
    );
    assert_eq!(s.slots_at(25.0)[1], Vector3::new(0.0, 35.0, 0.0));
    assert_eq!(s.slots_at(25.0)[2], Vector3::new(0.0, -35.0, 0.0));
    assert_eq!(s.events[1].description, "vehicles 1 and 2 swap slots");
    // A spacing change keeps the shape and lays it out afresh.
    assert_eq!(s.slots_at(1e9)[1], Vector3::new(0.0, -40.0, 0.0));
    assert_eq!(s.events[2].description, "open up");
}

#[test]
fn event_times_must_lie_in_the_run_and_be_sorted() {
    for bad in ["120.0", "-1.0", "500.0"] {
        assert_invalid(
            &with_events(&format!(
                "[[formation.events]]\nat_s = {bad}\nspacing_m = 40.0\n"
            )),
            "formation.events[0].at_s",
            "outside [0, duration_s = 120) s",
        );
    }
    let two = |a: f64, b: f64| {
        with_events(&format!(
            "[[formation.events]]\nat_s = {a:?}\nspacing_m = 40.0\n\
             [[formation.events]]\nat_s = {b:?}\nspacing_m = 45.0\n"
        ))
    };
    let e = assert_invalid(
        &two(50.0, 40.0),
        "formation.events[1].at_s",
        "not after the previous event at 50 s",
    );
    let text = two(50.0, 40.0);
    let line = text.lines().position(|l| l == "at_s = 40.0").unwrap() + 1;
    assert_eq!(e.line(), Some(line));
    assert_invalid(&two(50.0, 50.0), "formation.events[1].at_s", "not after");
    assert!(load(&two(0.0, 50.0)).is_ok());
}

#[test]
fn bad_events_are_refused() {
    let event = |body: &str| with_events(&format!("[[formation.events]]\nat_s = 10.0\n{body}\n"));
    assert_invalid(
        &event("swap = [0, 1]"),
        "formation.events[0].swap",
        "the leader",
    );
    assert_invalid(
        &event("swap = [1, 3]"),
        "formation.events[0].swap",
        "below vehicles.count (3)",
    );
    assert_invalid(
        &event("swap = [2, 2]"),
        "formation.events[0].swap",
        "two different vehicles",
    );
    assert_invalid(
        &event("swap = [1, 2]\nspacing_m = 40.0"),
        "formation.events[0].spacing_m",
        "together with swap",
    );
    assert_invalid(&event(""), "formation.events[0]", "changes nothing");
    assert_invalid(
        &event("shape = \"custom\""),
        "formation.events[0].offsets",
        "required for shape custom",
    );
    let vs = edit_text(
        &event("swap = [0, 1]"),
        "\"leader_follower\"",
        "\"virtual_structure\"",
    );
    assert!(load(&vs).is_ok(), "virtual structure may swap any two");
}

#[test]
fn nan_and_infinity_are_refused_everywhere() {
    let cases = [
        ("duration_s = 120.0", "duration_s = nan", "duration_s"),
        ("spacing_m = 35.0", "spacing_m = nan", "formation.spacing_m"),
        (
            "turn_radius_m = 300.0",
            "turn_radius_m = inf",
            "route.turn_radius_m",
        ),
        (
            "north_m = 1500.0, east_m = 0.0",
            "north_m = nan, east_m = 0.0",
            "route.waypoints[1].north_m",
        ),
        (
            "east_m = 1500.0, altitude_m = 130.0",
            "east_m = 1500.0, altitude_m = -inf",
            "route.waypoints[2].altitude_m",
        ),
        ("north_m = 800.0", "north_m = nan", "obstacles[0].north_m"),
        (
            "radius_m = 30.0",
            "radius_m = 30.0\ntop_altitude_m = nan",
            "obstacles[0].top_altitude_m",
        ),
        (
            "radius_m = 30.0",
            "radius_m = 30.0\nvelocity_east_mps = inf",
            "obstacles[0].velocity_east_mps",
        ),
        ("north_mps = 0.0", "north_mps = nan", "wind.north_mps"),
        ("down_mps = 0.0", "down_mps = inf", "wind.down_mps"),
        (
            "physics_hz = 1000.0",
            "physics_hz = nan",
            "rates.physics_hz",
        ),
        ("mpc_hz = 10.0", "mpc_hz = inf", "rates.mpc_hz"),
        (
            "prediction_step_s = 0.5",
            "prediction_step_s = nan",
            "mpc.prediction_step_s",
        ),
        ("d_min_m = 10.0", "d_min_m = nan", "mpc.d_min_m"),
        (
            "slack_penalty = 10000.0",
            "slack_penalty = inf",
            "mpc.slack_penalty",
        ),
        (
            "mode = \"centralized\"",
            "mode = \"centralized\"\ncompute_delay_s = nan",
            "mpc.compute_delay_s",
        ),
        ("position = 1.0", "position = nan", "mpc.weights.position"),
        (
            "vertical_scale = 1.0",
            "vertical_scale = inf",
            "mpc.weights.vertical_scale",
        ),
        (
            "bank_max_deg = 30.0",
            "bank_max_deg = nan",
            "mpc.bounds.bank_max_deg",
        ),
        (
            "altitude_min_m = 20.0",
            "altitude_min_m = -inf",
            "mpc.bounds.altitude_min_m",
        ),
        (
            "airspeed_max_mps = 35.0",
            "airspeed_max_mps = nan",
            "mpc.bounds.airspeed_max_mps",
        ),
    ];
    for (from, to, field) in cases {
        assert_invalid(&edit(from, to), field, "is not a finite number");
    }
    assert_invalid(
        &with_initial(&INITIAL.replacen("course_deg = 0.0", "course_deg = nan", 1)),
        "vehicles.initial[1].course_deg",
        "not a finite number",
    );
    assert_invalid(
        &with_events("[[formation.events]]\nat_s = nan\nspacing_m = 40.0\n"),
        "formation.events[0].at_s",
        "not a finite number",
    );
    assert_invalid(
        &edit(
            "shape = \"triangle\"\nspacing_m = 35.0",
            "shape = \"custom\"\noffsets = [[0, 0, 0], [-30, nan, 0], [-30, 30, 0]]",
        ),
        "formation.offsets[1]",
        "not a finite number",
    );
}

#[test]
fn mpc_settings_are_checked() {
    assert_invalid(
        &edit("acceleration = 2.0", "acceleration = 0.0"),
        "mpc.weights.acceleration",
        "must be positive",
    );
    assert_invalid(
        &edit("position = 1.0", "position = -1.0"),
        "mpc.weights.position",
        "must not be negative",
    );
    assert_invalid(
        &edit("d_min_m = 10.0", "d_min_m = 2.0"),
        "mpc.d_min_m",
        "at least the collision distance, 3 m",
    );
    assert_invalid(
        &edit(
            "mode = \"centralized\"",
            "mode = \"centralized\"\ncompute_delay_s = 0.1",
        ),
        "mpc.compute_delay_s",
        "less than one MPC period (0.1 s)",
    );
    assert_invalid(
        &edit(
            "mode = \"centralized\"",
            "mode = \"centralized\"\ncompute_delay_s = -0.01",
        ),
        "mpc.compute_delay_s",
        "must not be negative",
    );
    // Left to its default, one autopilot period, the delay is too long only for an MPC as fast
    // as the autopilot: the rate is blamed, at its line, even with no `[mpc]` table to point at.
    let e = assert_invalid(
        &edit("mpc_hz = 10.0", "mpc_hz = 200.0"),
        "rates.mpc_hz",
        "below rates.autopilot_hz (200 Hz) while mpc.compute_delay_s is left to its default",
    );
    assert_eq!(e.line(), Some(base_line("mpc_hz")), "{e}");
    let no_mpc = "name = \"x\"\nduration_s = 60\n[formation]\nshape = \"column\"\nspacing_m = 30\n\
                  [route]\nkind = \"racetrack\"\nstraight_length_m = 1000\nturn_radius_m = 300\n\
                  altitude_m = 100\nairspeed_mps = 25\n[rates]\nautopilot_hz = 10\n";
    let e = assert_invalid(no_mpc, "rates.mpc_hz", "is 10, must be below");
    assert_eq!(e.line(), Some(12), "the [rates] header: {e}");
    let s = load(&edit(
        "mode = \"centralized\"",
        "mode = \"decentralized\"\ncompute_delay_s = 0.02",
    ))
    .unwrap();
    assert_eq!(s.mpc.mode, MpcMode::Decentralized);
    assert_eq!(s.mpc.compute_delay_s, 0.02);
}

#[test]
fn route_keys_must_fit_the_route_kind() {
    assert_invalid(
        &edit("kind = \"waypoints\"", "kind = \"racetrack\""),
        "route.waypoints",
        "does not apply to route kind racetrack",
    );
    assert_invalid(
        &edit("closed = false", "closed = false\nloop_radius_m = 300.0"),
        "route.loop_radius_m",
        "does not apply to route kind waypoints",
    );
    let start = BASE.find("[route]").unwrap();
    let end = BASE.find("[[obstacles]]").unwrap();
    let with_route = |route: &str| format!("{}{route}\n{}", &BASE[..start], &BASE[end..]);
    assert_invalid(
        &with_route(
            "[route]\nkind = \"racetrack\"\nturn_radius_m = 300\naltitude_m = 100\nairspeed_mps = 25\n",
        ),
        "route.straight_length_m",
        "is required for route kind racetrack",
    );
    assert_invalid(
        &with_route("[route]\nkind = \"waypoints\"\nturn_radius_m = 300\n"),
        "route.waypoints",
        "is required for route kind waypoints",
    );
    assert_invalid(
        &with_route("[route]\nkind = \"figure_eight\"\naltitude_m = 100\nairspeed_mps = 25\n"),
        "route.loop_radius_m",
        "is required",
    );
    let eight = with_route(
        "[route]\nkind = \"figure_eight\"\ncenter_north_m = 500\nheading_deg = 90\nloop_radius_m = 300\naltitude_m = 100\nairspeed_mps = 25\n",
    );
    let s = load(&eight).unwrap();
    assert!((s.vehicles[0].course_rad - PI / 2.0).abs() < 1e-12);
    assert!((s.vehicles[0].position_ned_m - Vector3::new(500.0, 0.0, -100.0)).norm() < 1e-9);
}

#[test]
fn route_geometry_errors_point_at_the_waypoint() {
    // Two 90-degree fillets of 300 m need 600 m of a 500 m leg.
    let text = edit(
        "north_m = 1500.0, east_m = 1500.0, altitude_m = 130.0",
        "north_m = 1500.0, east_m = 500.0, altitude_m = 130.0, airspeed_mps = 26.0 },\n    { north_m = 0.0, east_m = 500.0, altitude_m = 130.0",
    );
    let e = assert_invalid(&text, "route.waypoints[2]", "need 600.0 m of it");
    assert_eq!(
        e.line(),
        Some(base_line("north_m = 1500.0, east_m = 1500.0"))
    );
    let text = edit(
        "north_m = 1500.0, east_m = 0.0",
        "north_m = 0.0, east_m = 0.0",
    );
    assert_invalid(&text, "route.waypoints[1]", "coincide");
    let text = edit(
        "waypoints = [\n    { north_m = 0.0, east_m = 0.0, altitude_m = 100.0, airspeed_mps = 25.0 },\n",
        "waypoints = [\n",
    );
    let text = edit_text(&text, "closed = false", "closed = true");
    assert_invalid(&text, "route", "at least 3 waypoints");
}

#[test]
fn formations_that_cannot_hold_their_slots_in_the_turns_are_refused() {
    // 150 m out, the outer wingman of a 300 m turn at 24 m/s would fly at 38 m/s.
    assert_invalid(
        &edit("spacing_m = 35.0", "spacing_m = 150.0"),
        "formation.spacing_m",
        "outside the airspeed band",
    );
    // In a 110 m turn (the leader needs 27.6 deg of bank) the outer wingman of a 20 m triangle
    // needs 32.5 deg.
    let text = edit("spacing_m = 35.0", "spacing_m = 20.0");
    let e = assert_invalid(
        &edit_text(&text, "turn_radius_m = 300.0", "turn_radius_m = 110.0"),
        "formation.spacing_m",
        "deg of bank",
    );
    assert!(matches!(
        e.problem(),
        Some(Problem::SlotBankInTurn { slot: 1, .. })
    ));
    // Events are held to the same standard.
    assert_invalid(
        &with_events("[[formation.events]]\nat_s = 10.0\nspacing_m = 150.0\n"),
        "formation.events[0]",
        "outside the airspeed band",
    );
    // A steady wind counts from any side: 4 m/s takes the inner wingman's 21.4 m/s under 18,
    // though the route's own 24 and 26 m/s stay inside the band.
    assert_invalid(
        &edit("east_mps = 0.0", "east_mps = 4.0"),
        "formation.spacing_m",
        "4.0 m/s of wind",
    );
    assert_invalid(
        &edit("east_mps = 0.0", "east_mps = 12.0"),
        "wind",
        "against or behind the route's",
    );
}

#[test]
fn aircraft_parameters_can_be_replaced_and_are_validated() {
    let mut table = String::from("[aircraft.params]\n");
    for line in toml::to_string(&AircraftParams::aerosonde())
        .unwrap()
        .lines()
    {
        match line.strip_prefix('[') {
            Some(rest) => table.push_str(&format!("[aircraft.params.{rest}\n")),
            None => table.push_str(&format!("{line}\n")),
        }
    }
    let heavy = table.replacen("mass_kg = 11.0", "mass_kg = 13.5", 1);
    let text = edit(
        "model = \"aerosonde\"\n",
        &format!("model = \"aerosonde\"\n{heavy}"),
    );
    let s = load(&text).unwrap();
    assert_eq!(s.aircraft.mass_kg, 13.5);
    let bad = table.replacen("mass_kg = 11.0", "mass_kg = 0.0", 1);
    let text = edit(
        "model = \"aerosonde\"\n",
        &format!("model = \"aerosonde\"\n{bad}"),
    );
    let e = assert_invalid(&text, "aircraft.params.mass_kg", "must be positive");
    assert_eq!(
        e.line(),
        Some(text.lines().position(|l| l == "mass_kg = 0.0").unwrap() + 1)
    );
}

#[test]
fn each_vehicle_is_its_airframe_and_its_plant_is_off_by_the_mismatch() {
    // Without [[aircraft.vehicle]] or a mismatch, every vehicle is [aircraft] and flies it.
    let s = load(BASE).unwrap();
    assert_eq!(s.airframes.len(), 3);
    for f in &s.airframes {
        assert_eq!(f.model, AircraftParams::aerosonde());
        assert_eq!(f.plant, f.model);
        assert!(f.mismatch.is_none());
    }
    let text = edit(
        "model = \"aerosonde\"\n",
        "model = \"aerosonde\"\n\
         [aircraft.mismatch]\n\
         mass = 1.2\n\n\
         [[aircraft.vehicle]]\n\
         index = 2\n\
         params = { mass_kg = 13, propulsion = { max_voltage_v = 37.0, c_t = [0.09, -0.06, -0.1] } }\n\
         mismatch = { thrust = 0.9 }\n",
    );
    let s = load(&text).unwrap();
    let a = AircraftParams::aerosonde();
    // Vehicles 0 and 1: the model, their plants 20 % heavier with the inertias.
    for f in &s.airframes[..2] {
        assert_eq!(f.model, a);
        assert_eq!(f.plant.mass_kg, a.mass_kg * 1.2);
        assert_eq!(f.plant.jy_kgm2, a.jy_kgm2 * 1.2);
        assert_eq!(f.plant.propulsion, a.propulsion);
    }
    // Vehicle 2: its own keys (an integer reads as a number), its own mismatch in place of the one
    // for all.
    let v2 = &s.airframes[2];
    assert_eq!(v2.model.mass_kg, 13.0);
    assert_eq!(v2.model.propulsion.max_voltage_v, 37.0);
    assert_eq!(v2.model.propulsion.c_t, [0.09, -0.06, -0.1]);
    assert_eq!(v2.model.span_m, a.span_m);
    assert_eq!(v2.plant.mass_kg, 13.0);
    assert_eq!(
        v2.plant.propulsion.c_t,
        [0.09 * 0.9, -0.06 * 0.9, -0.1 * 0.9]
    );
}

#[test]
fn a_vehicle_airframe_that_cannot_be_refuses_with_its_key_and_line() {
    let with = |entry: &str| {
        edit(
            "model = \"aerosonde\"\n",
            &format!("model = \"aerosonde\"\n\n[[aircraft.vehicle]]\n{entry}\n"),
        )
    };
    let e = assert_invalid(
        &with("index = 1\nparams = { mass_kgg = 13.0 }"),
        "aircraft.vehicle[0].params.mass_kgg",
        "is not a key here; the keys here are: air_density_kgm3, chord_m,",
    );
    assert!(e.line().is_some());
    assert_invalid(
        &with("index = 1\nparams = { propulsion = { max_voltage_v = \"37\" } }"),
        "aircraft.vehicle[0].params.propulsion.max_voltage_v",
        "must be a number",
    );
    assert_invalid(
        &with("index = 1\nparams = { propulsion = { c_t = [0.1, 0.2] } }"),
        "aircraft.vehicle[0].params.propulsion.c_t",
        "a list of 3 numbers",
    );
    assert_invalid(
        &with("index = 1\nparams = { longitudinal = 3.0 }"),
        "aircraft.vehicle[0].params.longitudinal",
        "must be a table",
    );
    assert_invalid(
        &with("index = 1\nparams = { gravity_mps2 = 9.0 }"),
        "aircraft.vehicle[0].params.gravity_mps2",
        "the same for every vehicle",
    );
    let text = with("index = 1\nparams = { mass_kg = -2.0 }");
    let e = assert_invalid(
        &text,
        "aircraft.vehicle[0].params.mass_kg",
        "must be positive, got -2",
    );
    assert_eq!(
        e.line(),
        Some(
            text.lines()
                .position(|l| l.starts_with("params ="))
                .unwrap()
                + 1
        )
    );
    assert_invalid(
        &with("index = 3"),
        "aircraft.vehicle[0].index",
        "must be in 0..=2",
    );
    assert_invalid(
        &with("index = 1\n\n[[aircraft.vehicle]]\nindex = 1"),
        "aircraft.vehicle[1].index",
        "aircraft.vehicle[0] already names",
    );
    assert_invalid(
        &with("index = 1\nmismatch = { mass = 2.5 }"),
        "aircraft.vehicle[0].mismatch.mass",
        "must be in [0.5, 2]",
    );
    assert_invalid(
        &with("index = 1\nmismatch = { thrust = -1 }"),
        "aircraft.vehicle[0].mismatch.thrust",
        "must be positive",
    );
    let e = error_of(&with("index = 1\nmismatch = { drag = 1.1 }"));
    assert!(e.to_string().contains("drag"), "{e}");
}

#[test]
fn obstacles_move_and_measure_clearance_from_their_surface() {
    let o = Obstacle {
        center_ne_m: Vector2::new(100.0, 0.0),
        radius_m: 20.0,
        top_altitude_m: Some(150.0),
        velocity_ne_mps: Vector2::new(0.0, 2.5),
    };
    assert_eq!(o.center_at(4.0), Vector2::new(100.0, 10.0));
    let p = Vector3::new(100.0, 50.0, -100.0);
    assert_eq!(o.clearance_m(&p, 0.0), 30.0);
    assert_eq!(o.clearance_m(&p, 20.0), -20.0);
    assert_eq!(
        o.clearance_m(&Vector3::new(100.0, 50.0, -151.0), 20.0),
        f64::INFINITY
    );
    let tall = Obstacle {
        top_altitude_m: None,
        ..o
    };
    assert_eq!(
        tall.clearance_m(&Vector3::new(100.0, 50.0, -5000.0), 0.0),
        30.0
    );
}

#[test]
fn the_collision_distance_is_three_metres() {
    assert_eq!(Scenario::COLLISION_DISTANCE_M, 3.0);
}

// ---- the shipped scenarios ----

const SHIPPED: [(&str, &str); 10] = [
    (
        "triangle.toml",
        include_str!("../../../scenarios/triangle.toml"),
    ),
    (
        "obstacles.toml",
        include_str!("../../../scenarios/obstacles.toml"),
    ),
    (
        "crossing.toml",
        include_str!("../../../scenarios/crossing.toml"),
    ),
    ("gusts.toml", include_str!("../../../scenarios/gusts.toml")),
    (
        "reconfigure.toml",
        include_str!("../../../scenarios/reconfigure.toml"),
    ),
    (
        "swarm9.toml",
        include_str!("../../../scenarios/swarm9.toml"),
    ),
    (
        "circuit.toml",
        include_str!("../../../scenarios/circuit.toml"),
    ),
    ("mixed.toml", include_str!("../../../scenarios/mixed.toml")),
    ("windy.toml", include_str!("../../../scenarios/windy.toml")),
    (
        "navigation.toml",
        include_str!("../../../scenarios/navigation.toml"),
    ),
];

#[test]
fn the_soak_circuit_is_closed_and_laps_in_about_200_s() {
    let c = shipped("circuit.toml");
    assert!(c.route.is_closed());
    let lap = c.route.lap_duration_s();
    assert!((190.0..215.0).contains(&lap), "{lap}");
    // An hour's soak flies the same lap over and over: the route one lap on is where it was.
    let (a, b) = (c.route.at_time(50.0), c.route.at_time(50.0 + 17.0 * lap));
    assert!((a.position_ned_m - b.position_ned_m).norm() < 1e-6);
}

fn shipped(name: &str) -> Scenario {
    let (file, text) = SHIPPED.iter().find(|(f, _)| *f == name).unwrap();
    match Scenario::from_toml_str(text, file) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn every_shipped_scenario_validates() {
    for (file, text) in SHIPPED {
        let s = match Scenario::from_toml_str(text, file) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(format!("{}.toml", s.name), file);
        assert!(s.duration_s > 0.0);
    }
}

#[test]
fn the_scenario_folder_holds_only_files_this_test_knows() {
    // Tests may read files; the library may not. A new scenario must join SHIPPED to be checked.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut found: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    found.sort();
    let mut known: Vec<String> = SHIPPED.iter().map(|(f, _)| f.to_string()).collect();
    known.sort();
    assert_eq!(found, known);
}

#[test]
fn shipped_scenarios_have_what_issue_3_asks_for() {
    let tri = shipped("triangle.toml");
    assert_eq!(tri.vehicle_count(), 3);
    assert_eq!(tri.formation.shape, FormationShape::Triangle);
    assert_eq!(tri.formation.architecture, Architecture::LeaderFollower);
    assert!(tri.vehicles.iter().all(|v| v.airspeed_mps == 25.0));
    // Turns both ways, a climb and a descent.
    let rates: Vec<f64> = (0..2400)
        .map(|k| tri.route.at_time(k as f64 * 0.1))
        .map(|p| p.course_rate_rps)
        .collect();
    assert!(rates.iter().any(|r| *r > 0.0) && rates.iter().any(|r| *r < 0.0));
    let vz: Vec<f64> = (0..2400)
        .map(|k| tri.route.at_time(k as f64 * 0.1).velocity_ned_mps.z)
        .collect();
    assert!(vz.iter().any(|v| *v < -0.5) && vz.iter().any(|v| *v > 0.5));

    let obs = shipped("obstacles.toml");
    assert!(obs.obstacles.len() >= 2);
    assert!(obs.obstacles.iter().any(|o| o.velocity_ne_mps.norm() > 0.0));
    // At least one sits on the route: the reference passes inside it.
    let on_route = obs.obstacles.iter().any(|o| {
        (0..2400).any(|k| {
            let t = k as f64 * 0.1;
            o.clearance_m(&obs.route.at_time(t).position_ned_m, t) < 0.0
        })
    });
    assert!(on_route);

    let crossing = shipped("crossing.toml");
    assert!(!crossing.events.is_empty());
    let before = crossing.slots_at(0.0);
    let after = crossing.slots_at(crossing.events[0].time_s);
    assert_eq!((before[1], before[2]), (after[2], after[1]));

    let gusts = shipped("gusts.toml");
    assert_eq!(gusts.wind.gusts, GustLevel::Moderate);
    assert!(gusts.wind.steady_ned_mps.norm() > 0.0);

    let re = shipped("reconfigure.toml");
    let shapes: Vec<Vector3<f64>> = re.events.iter().map(|e| e.slots[2]).collect();
    assert_eq!(
        shapes,
        vec![
            Vector3::new(0.0, 35.0, 0.0),
            Vector3::new(-70.0, 0.0, 0.0),
            Vector3::new(-35.0, 35.0, 0.0)
        ]
    );

    let swarm = shipped("swarm9.toml");
    assert_eq!(swarm.vehicle_count(), 9);
}

// ---- robustness ----

fn mutate(text: &str, ops: &[(usize, usize, u8, String)]) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    for (at, len, kind, insert) in ops {
        if chars.is_empty() {
            chars.extend(insert.chars());
            continue;
        }
        let at = at % chars.len();
        let end = (at + len % 12).min(chars.len());
        match kind % 4 {
            0 => {
                chars.drain(at..end);
            }
            1 => {
                let tail: Vec<char> = chars.split_off(at);
                chars.extend(insert.chars());
                chars.extend(tail);
            }
            2 => {
                let replacement: Vec<char> = insert.chars().collect();
                chars.splice(at..end, replacement);
            }
            _ => {
                // Duplicate a stretch, as a careless paste would.
                let piece: Vec<char> = chars[at..end].to_vec();
                let tail: Vec<char> = chars.split_off(end);
                chars.extend(piece);
                chars.extend(tail);
            }
        }
    }
    chars.into_iter().collect()
}

/// Values that probe the validation: numbers at the edges, wrong types, TOML specials.
fn nasty_value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("0".to_string()),
        Just("-0.0".to_string()),
        Just("1e308".to_string()),
        Just("-1e308".to_string()),
        Just("5e-324".to_string()),
        Just("9223372036854775807".to_string()),
        Just("-9223372036854775808".to_string()),
        Just("\"text\"".to_string()),
        Just("true".to_string()),
        Just("[]".to_string()),
        Just("{}".to_string()),
        Just("[1, 2]".to_string()),
        (-1e6f64..1e6).prop_map(|v| format!("{v:?}")),
        (0u64..40).prop_map(|v| v.to_string()),
    ]
}

/// Replaces what follows the first ` = ` of the `n`-th line that has one with `value`.
fn replace_value(text: &str, n: usize, value: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let assignments: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.contains(" = ") && !l.trim_start().starts_with('#'))
        .map(|(i, _)| i)
        .collect();
    let target = assignments[n % assignments.len()];
    lines
        .iter()
        .enumerate()
        .map(|(i, l)| {
            if i == target {
                let key = l.split(" = ").next().unwrap_or("");
                format!("{key} = {value}")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every shipped scenario and the base one: `SHIPPED.len() + 1` texts.
fn seeds() -> Vec<&'static str> {
    let mut s: Vec<&str> = SHIPPED.iter().map(|(_, t)| *t).collect();
    s.push(BASE);
    s
}

/// The file name the robustness tests give; every error must start with it.
const FUZZ: &str = "fuzz.toml";

/// Lines of `text` as an editor numbers them: after a final newline there is one more, empty,
/// line, where an error about the end of the text points.
fn line_count(text: &str) -> usize {
    text.matches('\n').count() + 1
}

/// What every error promises, whatever the text: it starts with `fuzz.toml:<line>:`, the line
/// one of the text's; a parse error goes on with its column, and names the key path it is in
/// where the text is well-formed TOML (the schema's errors: an unknown key, a wrong type, a
/// missing key) or where the parser could recover the key around a syntax error; a semantic
/// error names its field, on a line that mentions it.
fn check_error(text: &str, e: &ScenarioError) -> std::result::Result<(), TestCaseError> {
    let msg = e.to_string();
    let lines = line_count(text);
    match e {
        ScenarioError::Parse {
            file,
            line,
            column,
            field,
            message,
        } => {
            prop_assert_eq!(file, FUZZ);
            prop_assert!(
                (1..=lines).contains(line),
                "line {} of {}: {}",
                line,
                lines,
                msg
            );
            let line_text = text.split('\n').nth(line - 1).unwrap_or("");
            prop_assert!(
                (1..=line_text.chars().count() + 1).contains(column),
                "column {} of `{}`: {}",
                column,
                line_text,
                msg
            );
            let at = format!("{FUZZ}:{line}:{column}: ");
            prop_assert!(msg.starts_with(&at), "{}", msg);
            prop_assert!(!message.is_empty(), "{}", msg);
            match field {
                Some(f) => {
                    prop_assert!(!f.is_empty(), "{}", msg);
                    prop_assert!(msg.starts_with(&format!("{at}`{f}`: ")), "{}", msg);
                }
                None => {
                    // Well-formed TOML fails only the schema, and the schema's errors sit in a key
                    // or value, but for a top-level key left out: the document as a whole is at
                    // fault, at 1:1, and the message names the key.
                    if toml::de::DeTable::parse(text).is_ok() {
                        prop_assert!(
                            (*line, *column) == (1, 1) && message.starts_with("missing field `"),
                            "a schema error without its field: {}",
                            msg
                        );
                    }
                }
            }
        }
        ScenarioError::Invalid {
            file, line, field, ..
        } => {
            prop_assert_eq!(file, FUZZ);
            // Every field blamed is in the file, or sits in a table that is: the top-level
            // tables a scenario must have, or the one whose values make a default wrong.
            let Some(line) = *line else {
                return Err(TestCaseError::fail(format!("no line: {msg}")));
            };
            prop_assert!(
                (1..=lines).contains(&line),
                "line {} of {}: {}",
                line,
                lines,
                msg
            );
            prop_assert!(
                msg.starts_with(&format!("{FUZZ}:{line}: `{field}` ")),
                "{}",
                msg
            );
            // The line is the field's, or its nearest enclosing key's: it mentions one of the
            // path's keys, or it is an element of an array the path indexes.
            let line_text = text.split('\n').nth(line - 1).unwrap_or("");
            let keys: Vec<&str> = field
                .split(['.', '[', ']'])
                .filter(|k| !k.is_empty() && !k.chars().all(|c| c.is_ascii_digit()))
                .collect();
            prop_assert!(!keys.is_empty(), "{}", msg);
            prop_assert!(
                keys.iter().any(|k| line_text.contains(k)) || field.contains('['),
                "line {} (`{}`) does not mention {}: {}",
                line,
                line_text,
                field,
                msg
            );
        }
    }
    Ok(())
}

/// The robustness tests' settings: deterministic (a fixed seed, no failure files) unless
/// `PROPTEST_CASES` or `PROPTEST_RNG_SEED` ask for a longer or another run.
fn fuzz_config(cases: u32) -> ProptestConfig {
    let env = ProptestConfig::default();
    let given = |name: &str| std::env::var_os(name).is_some();
    ProptestConfig {
        cases: if given("PROPTEST_CASES") {
            env.cases
        } else {
            cases
        },
        rng_seed: if given("PROPTEST_RNG_SEED") {
            env.rng_seed
        } else {
            proptest::test_runner::RngSeed::Fixed(0x5ce7a210)
        },
        failure_persistence: None,
        ..env
    }
}

// ---- the seeds' structure, read independently of the parser under test ----

/// The type of a value in the schema.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Number,
    Text,
    Bool,
    Array,
    Table,
}

/// Every key of the schema but the aircraft parameters': the table it belongs to (`""` the top
/// level, `[]` any element of an array of tables), its name, the type of its value.
const SCHEMA: &[(&str, &str, Kind)] = {
    use Kind::*;
    &[
        ("", "name", Text),
        ("", "duration_s", Number),
        ("", "aircraft", Table),
        ("", "formation", Table),
        ("", "vehicles", Table),
        ("", "route", Table),
        ("", "obstacles", Array),
        ("", "wind", Table),
        ("", "rates", Table),
        ("", "mpc", Table),
        ("", "realtime", Table),
        ("aircraft", "model", Text),
        ("aircraft", "params", Table),
        ("aircraft", "mismatch", Table),
        ("aircraft", "vehicle", Array),
        ("aircraft.mismatch", "mass", Number),
        ("aircraft.mismatch", "thrust", Number),
        ("aircraft.vehicle[]", "index", Number),
        ("aircraft.vehicle[]", "model", Text),
        ("aircraft.vehicle[]", "params", Table),
        ("aircraft.vehicle[]", "mismatch", Table),
        ("aircraft.vehicle[].mismatch", "mass", Number),
        ("aircraft.vehicle[].mismatch", "thrust", Number),
        // Of a vehicle's parameters, the ones the seeds give.
        ("aircraft.vehicle[].params", "mass_kg", Number),
        ("aircraft.vehicle[].params", "jx_kgm2", Number),
        ("aircraft.vehicle[].params", "jy_kgm2", Number),
        ("aircraft.vehicle[].params", "jz_kgm2", Number),
        ("aircraft.vehicle[].params", "jxz_kgm2", Number),
        ("aircraft.vehicle[].params", "propulsion", Table),
        (
            "aircraft.vehicle[].params.propulsion",
            "max_voltage_v",
            Number,
        ),
        ("formation", "shape", Text),
        ("formation", "spacing_m", Number),
        ("formation", "architecture", Text),
        ("formation", "offsets", Array),
        ("formation", "events", Array),
        ("formation.events[]", "at_s", Number),
        ("formation.events[]", "shape", Text),
        ("formation.events[]", "spacing_m", Number),
        ("formation.events[]", "offsets", Array),
        ("formation.events[]", "swap", Array),
        ("formation.events[]", "description", Text),
        ("vehicles", "count", Number),
        ("vehicles", "initial", Array),
        ("vehicles.initial[]", "north_m", Number),
        ("vehicles.initial[]", "east_m", Number),
        ("vehicles.initial[]", "altitude_m", Number),
        ("vehicles.initial[]", "course_deg", Number),
        ("vehicles.initial[]", "airspeed_mps", Number),
        ("route", "kind", Text),
        ("route", "timing", Text),
        ("route", "waypoints", Array),
        ("route", "closed", Bool),
        ("route", "turn_radius_m", Number),
        ("route", "center_north_m", Number),
        ("route", "center_east_m", Number),
        ("route", "heading_deg", Number),
        ("route", "altitude_m", Number),
        ("route", "airspeed_mps", Number),
        ("route", "straight_length_m", Number),
        ("route", "clockwise", Bool),
        ("route", "loop_radius_m", Number),
        ("route.waypoints[]", "north_m", Number),
        ("route.waypoints[]", "east_m", Number),
        ("route.waypoints[]", "altitude_m", Number),
        ("route.waypoints[]", "airspeed_mps", Number),
        ("obstacles[]", "north_m", Number),
        ("obstacles[]", "east_m", Number),
        ("obstacles[]", "radius_m", Number),
        ("obstacles[]", "top_altitude_m", Number),
        ("obstacles[]", "velocity_north_mps", Number),
        ("obstacles[]", "velocity_east_mps", Number),
        ("wind", "north_mps", Number),
        ("wind", "east_mps", Number),
        ("wind", "down_mps", Number),
        ("wind", "gusts", Text),
        ("wind", "seed", Number),
        ("rates", "physics_hz", Number),
        ("rates", "autopilot_hz", Number),
        ("rates", "mpc_hz", Number),
        ("mpc", "prediction_step_s", Number),
        ("mpc", "horizon", Number),
        ("mpc", "control_horizon", Number),
        ("mpc", "constraint_horizon", Number),
        ("mpc", "weights", Table),
        ("mpc", "bounds", Table),
        ("mpc", "d_min_m", Number),
        ("mpc", "obstacle_margin_m", Number),
        ("mpc", "slack_penalty", Number),
        ("mpc", "mode", Text),
        ("mpc", "linear_solver", Text),
        ("mpc", "qp_solver", Text),
        ("mpc", "compute_delay_s", Number),
        ("mpc.weights", "position", Number),
        ("mpc.weights", "velocity", Number),
        ("mpc.weights", "acceleration", Number),
        ("mpc.weights", "terminal_position", Number),
        ("mpc.weights", "terminal_velocity", Number),
        ("mpc.weights", "vertical_scale", Number),
        ("mpc.bounds", "airspeed_min_mps", Number),
        ("mpc.bounds", "airspeed_max_mps", Number),
        ("mpc.bounds", "bank_max_deg", Number),
        ("mpc.bounds", "climb_rate_max_mps", Number),
        ("mpc.bounds", "accel_along_max_mps2", Number),
        ("mpc.bounds", "accel_vertical_max_mps2", Number),
        ("mpc.bounds", "altitude_min_m", Number),
        ("mpc.bounds", "altitude_max_m", Number),
        ("realtime", "priorities", Table),
        ("realtime", "pin", Table),
        ("realtime.priorities", "sim", Number),
        ("realtime.priorities", "autopilot", Number),
        ("realtime.priorities", "mpc", Number),
        ("realtime.pin", "sim", Number),
        ("realtime.pin", "autopilot", Number),
        ("realtime.pin", "mpc", Number),
        ("", "sensors", Table),
        ("sensors", "seed", Number),
        ("sensors", "imu", Table),
        ("sensors", "gnss", Table),
        ("sensors", "air_data", Table),
        ("sensors", "magnetometer", Table),
        ("sensors", "trust", Table),
        ("sensors.imu", "gyro_noise_dps", Number),
        ("sensors.imu", "gyro_bias_dps", Number),
        ("sensors.imu", "accel_noise_mps2", Number),
        ("sensors.imu", "accel_bias_mps2", Number),
        ("sensors.gnss", "rate_hz", Number),
        ("sensors.gnss", "latency_s", Number),
        ("sensors.gnss", "position_noise_m", Number),
        ("sensors.gnss", "altitude_noise_m", Number),
        ("sensors.gnss", "velocity_noise_mps", Number),
        ("sensors.gnss", "common_bias_m", Number),
        ("sensors.gnss", "common_bias_vertical_m", Number),
        ("sensors.gnss", "bias_time_s", Number),
        ("sensors.gnss", "outages", Array),
        ("sensors.gnss.outages[]", "at_s", Number),
        ("sensors.gnss.outages[]", "duration_s", Number),
        ("sensors.air_data", "airspeed_noise_mps", Number),
        ("sensors.air_data", "baro_noise_m", Number),
        ("sensors.air_data", "baro_bias_m", Number),
        ("sensors.magnetometer", "rate_hz", Number),
        ("sensors.magnetometer", "heading_noise_deg", Number),
        ("sensors.trust", "position_std_max_m", Number),
    ]
};

/// `formation.events[1]` -> `formation.events[]`, the name SCHEMA gives any element.
fn schema_table(table: &str) -> String {
    let mut out = String::new();
    let mut in_index = false;
    for c in table.chars() {
        match c {
            '[' => {
                in_index = true;
                out.push_str("[]");
            }
            ']' => in_index = false,
            _ if !in_index => out.push(c),
            _ => {}
        }
    }
    out
}

fn is_schema_key(table: &str, key: &str) -> bool {
    let t = schema_table(table);
    SCHEMA.iter().any(|(st, k, _)| *st == t && *k == key)
}

/// The type of a value as a seed writes it.
fn kind_of(value: &str) -> Kind {
    match value.trim_start().chars().next() {
        Some('"') => Kind::Text,
        Some('t' | 'f') => Kind::Bool,
        Some('[') => Kind::Array,
        Some('{') => Kind::Table,
        _ => Kind::Number,
    }
}

/// One value of a seed, as the test reads it.
#[derive(Debug, Clone)]
struct SeedValue {
    /// 0-based line.
    line: usize,
    /// Key path, e.g. `route.waypoints[2].altitude_m`.
    path: String,
    kind: Kind,
    /// Where it is written.
    at: ValueAt,
}

#[derive(Debug, Clone, PartialEq)]
enum ValueAt {
    /// `key = value` on a line of its own.
    Line,
    /// `key = [` opening an array over the lines up to (not including) this one, its `]`.
    MultiLine { close: usize },
    /// The element `{ ... }` of an array written one per line.
    Element,
    /// `key = value` inside such an element.
    InElement,
}

/// A seed, read line by line: its values, the table each line leaves the parser in, and which
/// lines lie inside a multi-line array (where no key can be inserted). The seeds are simple
/// enough (one key per line, arrays of inline tables one element per line) that this reading is
/// exact; it panics on a line it does not understand.
#[derive(Debug)]
struct SeedMap {
    lines: Vec<String>,
    values: Vec<SeedValue>,
    /// The table a key written after line `i` (0-based) would go in; `None` inside an array.
    table_after: Vec<Option<String>>,
    /// Every table path the seed has (headers and their parents), and every key path.
    present: Vec<String>,
    /// Lines holding a `[table]` or `[[array]]` header.
    headers: Vec<usize>,
}

fn seed_map(text: &str) -> SeedMap {
    let lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut values: Vec<SeedValue> = Vec::new();
    let mut table_after = Vec::new();
    let mut present: Vec<String> = Vec::new();
    let mut headers = Vec::new();
    let mut table = String::new();
    let mut array: Option<(String, usize, usize)> = None; // path, elements so far, opening line
    let mut array_counts: Vec<(String, usize)> = Vec::new();
    let join = |table: &str, key: &str| {
        if table.is_empty() {
            key.to_string()
        } else {
            format!("{table}.{key}")
        }
    };
    let mark = |present: &mut Vec<String>, path: &str| {
        // The path and each of its parents.
        for (i, c) in path.char_indices() {
            if c == '.' || c == '[' {
                present.push(path[..i].to_string());
            }
        }
        present.push(path.to_string());
    };
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim();
        if let Some((path, count, open)) = &mut array {
            if t == "]" {
                let v = values.iter_mut().find(|v| v.line == *open).unwrap();
                v.at = ValueAt::MultiLine { close: i };
                array = None;
            } else if t.is_empty() || t.starts_with('#') {
                // Nothing to read.
            } else if let Some(inner) = t.strip_prefix('{').and_then(|r| r.split_once('}')) {
                let element = format!("{path}[{count}]");
                *count += 1;
                mark(&mut present, &element);
                values.push(SeedValue {
                    line: i,
                    path: element.clone(),
                    kind: Kind::Table,
                    at: ValueAt::Element,
                });
                for pair in inner.0.split(',') {
                    let (k, v) = pair.split_once('=').expect("key = value in an element");
                    let p = format!("{element}.{}", k.trim());
                    mark(&mut present, &p);
                    values.push(SeedValue {
                        line: i,
                        path: p,
                        kind: kind_of(v),
                        at: ValueAt::InElement,
                    });
                }
            } else {
                panic!("seed line {} not understood: {line}", i + 1);
            }
            table_after.push(None);
            continue;
        }
        if t.is_empty() || t.starts_with('#') {
            // Nothing to read.
        } else if let Some(rest) = t.strip_prefix("[[") {
            let name = rest.split("]]").next().unwrap().trim().to_string();
            let n = match array_counts.iter_mut().find(|(p, _)| *p == name) {
                Some((_, n)) => {
                    *n += 1;
                    *n
                }
                None => {
                    array_counts.push((name.clone(), 0));
                    0
                }
            };
            table = format!("{name}[{n}]");
            mark(&mut present, &table);
            headers.push(i);
        } else if let Some(rest) = t.strip_prefix('[') {
            table = rest.split(']').next().unwrap().trim().to_string();
            mark(&mut present, &table);
            headers.push(i);
        } else if let Some((k, v)) = t.split_once(" = ") {
            let path = join(&table, k.trim());
            mark(&mut present, &path);
            if v.trim() == "[" {
                array = Some((path.clone(), 0, i));
            }
            values.push(SeedValue {
                line: i,
                path,
                kind: kind_of(v),
                at: ValueAt::Line,
            });
        } else {
            panic!("seed line {} not understood: {line}", i + 1);
        }
        table_after.push(array.is_none().then(|| table.clone()));
    }
    assert!(array.is_none(), "an array left open");
    SeedMap {
        lines,
        values,
        table_after,
        present,
        headers,
    }
}

impl SeedMap {
    fn text(lines: &[String]) -> String {
        let mut t = lines.join("\n");
        t.push('\n');
        t
    }

    /// Lines after which a key can go, with the table it would land in.
    fn insertion_points(&self) -> Vec<(usize, String)> {
        self.table_after
            .iter()
            .enumerate()
            .filter_map(|(i, t)| t.clone().map(|t| (i, t)))
            .collect()
    }

    /// Keys of the schema a table of this seed could have but does not: (line after which to
    /// insert, table, key, kind).
    fn absent_keys(&self) -> Vec<(usize, String, &'static str, Kind)> {
        let mut out = Vec::new();
        for (after, table) in self.insertion_points() {
            let t = schema_table(&table);
            for (st, key, kind) in SCHEMA {
                let path = if table.is_empty() {
                    key.to_string()
                } else {
                    format!("{table}.{key}")
                };
                if *st == t && !self.present.contains(&path) {
                    out.push((after, table.clone(), *key, *kind));
                }
            }
        }
        out
    }
}

/// A value of another type than `kind`. None of the arrays can be read as a table's fields in
/// order (each starts with a boolean, which no table of the schema starts with): serde takes a
/// table from an array that fills its fields one by one (`wind = [1.0, 2.0]` sets north_mps and
/// east_mps, `mpc = []` keeps every default), which the parser does not refuse.
fn wrong_value(kind: Kind, pick: usize) -> String {
    let pool: &[&str] = match kind {
        Kind::Number => &[
            "\"12.5\"",
            "true",
            "[true]",
            "[]",
            "{ x = 1 }",
            "1979-05-27",
        ],
        Kind::Text => &[
            "1.5",
            "7",
            "false",
            "[true]",
            "[]",
            "{ x = 1 }",
            "1979-05-27",
        ],
        Kind::Bool => &["1", "1.5", "\"true\"", "[true]", "{ x = 1 }", "1979-05-27"],
        Kind::Array => &["1", "\"[1, 2]\"", "true", "{ x = 1 }", "1979-05-27"],
        Kind::Table => &["1", "2.5", "\"x\"", "true", "[true]", "[true, 1]"],
    };
    pool[pick % pool.len()].to_string()
}

/// `seed` with `value` given to the `n`-th of its values, or with a key the schema has but the
/// seed does not inserted with it: the text, the path the error must name and its 1-based line.
fn with_wrong_type(seed: &str, n: usize, pick: usize) -> (String, String, usize) {
    let map = seed_map(seed);
    let mut lines = map.lines.clone();
    let absent = map.absent_keys();
    let k = n % (map.values.len() + absent.len());
    if let Some((after, table, key, kind)) = k.checked_sub(map.values.len()).map(|a| &absent[a]) {
        let value = wrong_value(*kind, pick);
        lines.insert(after + 1, format!("{key} = {value}"));
        let path = if table.is_empty() {
            key.to_string()
        } else {
            format!("{table}.{key}")
        };
        return (SeedMap::text(&lines), path, after + 2);
    }
    let v = &map.values[k];
    let value = wrong_value(v.kind, pick);
    let line = &lines[v.line];
    match v.at {
        ValueAt::Line => {
            let key = line.split(" = ").next().unwrap();
            lines[v.line] = format!("{key} = {value}");
        }
        ValueAt::MultiLine { close } => {
            let key = line.split(" = ").next().unwrap();
            lines[v.line] = format!("{key} = {value}");
            lines.drain(v.line + 1..=close);
        }
        ValueAt::Element => {
            let open = line.find('{').unwrap();
            let close = line.rfind('}').unwrap();
            lines[v.line] = format!("{}{value}{}", &line[..open], &line[close + 1..]);
        }
        ValueAt::InElement => {
            let key = v.path.rsplit('.').next().unwrap();
            let start = line.find(&format!("{key} = ")).unwrap() + key.len() + 3;
            let end = start + line[start..].find([',', '}']).unwrap();
            let end = line[..end].trim_end().len();
            lines[v.line] = format!("{}{value}{}", &line[..start], &line[end..]);
        }
    }
    (SeedMap::text(&lines), v.path.clone(), v.line + 1)
}

/// A key the schema does not have, as it is written and as its path reads.
fn unknown_key() -> impl Strategy<Value = (String, String)> {
    prop_oneof![
        "[a-z][a-z0-9_]{0,11}".prop_map(|k| (k.clone(), k)),
        // Not a bare key: its path quotes it.
        "[a-z][a-z0-9_.-]{0,6}".prop_map(|k| (format!("\"{k} x\""), format!("\"{k} x\""))),
    ]
}

/// How an unknown key is written into a seed.
#[derive(Debug, Clone, Copy)]
enum Placement {
    /// `key = value` on a line of its own.
    Line,
    /// `key.sub = value`: a dotted key makes `key` a table.
    Dotted,
    /// `[table.key]` and a line under it, at the end of a table's body.
    Header,
    /// `key = value` inside a `{ ... }` element of an array.
    InElement,
}

/// `seed` with the unknown `key` written at one of its places: the text, the path the error must
/// name and its 1-based line; `None` if the seed has no place of that sort, or the key is one the
/// schema has there.
fn with_unknown_key(
    seed: &str,
    (key, key_path): &(String, String),
    placement: Placement,
    n: usize,
    value: &str,
) -> Option<(String, String, usize)> {
    let map = seed_map(seed);
    let mut lines = map.lines.clone();
    let join = |table: &str| {
        if table.is_empty() {
            key_path.clone()
        } else {
            format!("{table}.{key_path}")
        }
    };
    let (table, line) = match placement {
        Placement::Line | Placement::Dotted => {
            let points = map.insertion_points();
            let (after, table) = &points[n % points.len()];
            let written = match placement {
                Placement::Line => format!("{key} = {value}"),
                _ => format!("{key}.sub = {value}"),
            };
            lines.insert(after + 1, written);
            (table.clone(), after + 2)
        }
        Placement::Header => {
            // Tables (not elements of arrays of tables) and the end of their bodies: the line
            // before the next header, or the last line.
            let ends: Vec<(usize, String)> = map
                .insertion_points()
                .into_iter()
                .filter(|(after, table)| {
                    !table.contains('[')
                        && (map.headers.contains(&(after + 1)) || *after + 1 == map.lines.len())
                })
                .collect();
            let (after, table) = ends.get(n % ends.len().max(1))?.clone();
            let header = if table.is_empty() {
                key.clone()
            } else {
                format!("{table}.{key}")
            };
            lines.insert(after + 1, format!("[{header}]"));
            lines.insert(after + 2, format!("x = {value}"));
            (table, after + 2)
        }
        Placement::InElement => {
            let elements: Vec<&SeedValue> = map
                .values
                .iter()
                .filter(|v| v.at == ValueAt::Element)
                .collect();
            let v = elements.get(n % elements.len().max(1))?;
            let open = lines[v.line].find('{').unwrap() + 1;
            lines[v.line].insert_str(open, &format!(" {key} = {value},"));
            (v.path.clone(), v.line + 1)
        }
    };
    if is_schema_key(&table, key_path) {
        return None;
    }
    Some((SeedMap::text(&lines), join(&table), line))
}

#[test]
fn the_seeds_are_read_exactly() {
    let base = seed_map(BASE);
    let find = |path: &str| base.values.iter().find(|v| v.path == path).unwrap();
    assert_eq!(
        find("mpc.weights.vertical_scale").line + 1,
        base_line("vertical_scale")
    );
    let w = find("route.waypoints[2].altitude_m");
    assert_eq!(
        (w.line + 1, w.kind),
        (base_line("altitude_m = 130.0"), Kind::Number)
    );
    let close = BASE.lines().position(|l| l == "]").unwrap();
    assert_eq!(find("route.waypoints").at, ValueAt::MultiLine { close });
    assert_eq!(find("obstacles[0].radius_m").kind, Kind::Number);
    assert_eq!(find("wind.gusts").kind, Kind::Text);
    assert_eq!(find("route.closed").kind, Kind::Bool);
    // Every value of every seed is a key of the schema; every seed validates.
    for seed in seeds() {
        let map = seed_map(seed);
        for v in &map.values {
            let (table, key) = match v.path.rsplit_once('.') {
                Some((t, k)) => (t, k),
                None => ("", v.path.as_str()),
            };
            // An element's path ends in its array's key: `route.waypoints[2]`.
            let key = key.split('[').next().unwrap();
            assert!(is_schema_key(table, key), "{} not in SCHEMA", v.path);
        }
        assert!(Scenario::from_toml_str(seed, FUZZ).is_ok());
        assert!(!map.absent_keys().is_empty());
    }
    let crossing = seed_map(include_str!("../../../scenarios/crossing.toml"));
    assert!(
        crossing
            .present
            .contains(&"formation.events[1].swap".to_string())
    );
    // A wrong type and an unknown key, as the properties build them.
    let (text, path, line) = with_wrong_type(BASE, 0, 0);
    assert_eq!((path.as_str(), line), ("name", 1));
    assert!(text.starts_with("name = 1.5\n"), "{text}");
    let key = ("bogus".to_string(), "bogus".to_string());
    let (text, path, line) = with_unknown_key(BASE, &key, Placement::InElement, 1, "1").unwrap();
    assert_eq!(path, "route.waypoints[1].bogus");
    assert!(
        text.lines()
            .nth(line - 1)
            .unwrap()
            .contains("{ bogus = 1, north_m = 1500.0")
    );
}

proptest! {
    #![proptest_config(fuzz_config(512))]

    #[test]
    fn arbitrary_text_never_panics_and_errors_name_file_and_line(text in "\\PC*") {
        if let Err(e) = Scenario::from_toml_str(&text, FUZZ) {
            check_error(&text, &e)?;
        }
    }

    #[test]
    fn toml_like_text_never_panics_and_errors_name_file_and_line(
        text in "[a-z_\\[\\]\\.=\" 0-9\n{},-]{0,200}",
    ) {
        if let Err(e) = Scenario::from_toml_str(&text, FUZZ) {
            check_error(&text, &e)?;
        }
    }
}

proptest! {
    #![proptest_config(fuzz_config(2048))]

    #[test]
    fn mutated_scenarios_never_panic_and_errors_name_file_line_and_field(
        seed in 0usize..SHIPPED.len() + 1,
        ops in prop::collection::vec((any::<usize>(), any::<usize>(), any::<u8>(), "\\PC{0,8}"), 1..6),
    ) {
        let text = mutate(seeds()[seed], &ops);
        if let Err(e) = Scenario::from_toml_str(&text, FUZZ) {
            check_error(&text, &e)?;
        }
    }

    #[test]
    fn scenarios_with_odd_values_never_panic_and_errors_name_file_line_and_field(
        seed in 0usize..SHIPPED.len() + 1,
        edits in prop::collection::vec((any::<usize>(), nasty_value()), 1..4),
    ) {
        let mut text = seeds()[seed].to_string();
        for (n, value) in &edits {
            text = replace_value(&text, *n, value);
        }
        if let Err(e) = Scenario::from_toml_str(&text, FUZZ) {
            check_error(&text, &e)?;
        }
    }

    /// A value of the wrong type (a string or a table where a number goes, a number where a
    /// table or an array goes, ...), at any key of a seed or at a key the seed leaves out, is
    /// refused by the schema, at the line of the value, naming its key path (or a path inside
    /// the wrong value, where the error is about a part of it: `formation.shape.x` for
    /// `shape = { x = 1 }`, `wind[0]` for `wind = [true]`).
    #[test]
    fn wrong_types_are_refused_at_their_key_and_line(
        seed in 0usize..SHIPPED.len() + 1,
        n in any::<usize>(),
        pick in any::<usize>(),
    ) {
        let (text, path, line) = with_wrong_type(seeds()[seed], n, pick);
        let e = match Scenario::from_toml_str(&text, FUZZ) {
            Ok(_) => return Err(TestCaseError::fail(format!("accepted `{path}`:\n{text}"))),
            Err(e) => e,
        };
        check_error(&text, &e)?;
        let msg = e.to_string();
        let ScenarioError::Parse { line: l, field: Some(f), message, .. } = &e else {
            return Err(TestCaseError::fail(format!("not a parse error naming a field: {msg}")));
        };
        prop_assert_eq!(*l, line, "{}", msg);
        prop_assert!(
            *f == path || f.starts_with(&format!("{path}.")) || f.starts_with(&format!("{path}[")),
            "`{}` named instead of `{}`: {}", f, path, msg
        );
        prop_assert!(!message.starts_with("unknown field"), "{}", msg);
    }

    /// A key the schema does not have, written anywhere in a seed (a line of its own, a dotted
    /// key, a table header, a key of an inline table), with any value, is refused at the line it
    /// was written on, naming its path.
    #[test]
    fn unknown_keys_are_refused_at_their_path_and_line(
        seed in 0usize..SHIPPED.len() + 1,
        key in unknown_key(),
        placement in prop_oneof![
            Just(Placement::Line),
            Just(Placement::Dotted),
            Just(Placement::Header),
            Just(Placement::InElement),
        ],
        n in any::<usize>(),
        value in nasty_value(),
    ) {
        let Some((text, path, line)) = with_unknown_key(seeds()[seed], &key, placement, n, &value)
        else {
            return Ok(());
        };
        let e = match Scenario::from_toml_str(&text, FUZZ) {
            Ok(_) => return Err(TestCaseError::fail(format!("accepted `{path}`:\n{text}"))),
            Err(e) => e,
        };
        check_error(&text, &e)?;
        let msg = e.to_string();
        prop_assert!(
            matches!(&e, ScenarioError::Parse { line: l, field: Some(f), message, .. }
                if *l == line && *f == path && message.starts_with("unknown field")),
            "expected `{}` at line {}: {}", path, line, msg
        );
    }
}

// ---- [realtime] ----

#[test]
fn realtime_defaults_put_the_autopilot_above_the_sim_above_the_mpc_and_pin_nothing() {
    let s = load(BASE).unwrap();
    let p = s.realtime.priorities;
    assert_eq!((p.sim, p.autopilot, p.mpc), (70, 80, 60));
    assert_eq!(s.realtime.pin, None);
    assert_eq!(p.of(crate::samples::LoopKind::Autopilot), 80);
}

#[test]
fn realtime_priorities_and_pins_are_read_and_checked() {
    let text = format!(
        "{BASE}\n[realtime]\npriorities = {{ sim = 50, autopilot = 90, mpc = 10 }}\n\
         pin = {{ sim = 0, autopilot = 1, mpc = 1 }}\n"
    );
    let s = load(&text).unwrap();
    let p = s.realtime.priorities;
    assert_eq!((p.sim, p.autopilot, p.mpc), (50, 90, 10));
    let pin = s.realtime.pin.unwrap();
    assert_eq!((pin.sim, pin.autopilot, pin.mpc), (0, 1, 1));
    assert_eq!(pin.of(crate::samples::LoopKind::Mpc), 1);
    // A priority out of SCHED_FIFO's range, a negative CPU, a partial pin, an unknown key.
    let bad = format!("{BASE}\n[realtime]\npriorities = {{ autopilot = 100 }}\n");
    assert_invalid(&bad, "realtime.priorities.autopilot", "1..=99");
    let bad = format!("{BASE}\n[realtime]\npin = {{ sim = -1, autopilot = 0, mpc = 0 }}\n");
    assert_invalid(&bad, "realtime.pin.sim", "a CPU number");
    let lines = BASE.lines().count();
    let bad = format!("{BASE}\n[realtime]\npin = {{ sim = 0, autopilot = 1 }}\n");
    assert_parse_error(&bad, lines + 3, Some("realtime.pin"), "mpc");
    let bad = format!("{BASE}\n[realtime]\nnice = 5\n");
    assert_parse_error(&bad, lines + 3, Some("realtime.nice"), "unknown field");
}

#[test]
fn the_qp_solver_defaults_to_riccati_and_takes_clarabel() {
    assert_eq!(load(BASE).unwrap().mpc.qp_solver, QpSolver::Riccati);
    let text = edit(
        "mode = \"centralized\"",
        "mode = \"centralized\"\nqp_solver = \"clarabel\"",
    );
    assert_eq!(load(&text).unwrap().mpc.qp_solver, QpSolver::Clarabel);
    let text = edit(
        "mode = \"centralized\"",
        "mode = \"centralized\"\nqp_solver = \"osqp\"",
    );
    let line = base_line("mode = \"centralized\"") + 1;
    assert_parse_error(&text, line, Some("mpc.qp_solver"), "unknown variant");
}

#[test]
fn the_linear_solver_defaults_to_qdldl_and_takes_faer() {
    assert_eq!(load(BASE).unwrap().mpc.linear_solver, LinearSolver::Qdldl);
    let text = edit(
        "mode = \"centralized\"",
        "mode = \"centralized\"\nlinear_solver = \"faer\"",
    );
    assert_eq!(load(&text).unwrap().mpc.linear_solver, LinearSolver::Faer);
    let text = edit(
        "mode = \"centralized\"",
        "mode = \"centralized\"\nlinear_solver = \"mkl\"",
    );
    let line = base_line("mode = \"centralized\"") + 1;
    assert_parse_error(&text, line, Some("mpc.linear_solver"), "unknown variant");
}

// ---- [links] and mpc.neighbours ----

fn decentralized(extra: &str) -> String {
    format!(
        "{}\n{extra}",
        edit("mode = \"centralized\"", "mode = \"decentralized\"")
    )
}

#[test]
fn a_links_table_is_resolved_with_its_overrides_over_its_defaults() {
    let s = load(&decentralized(
        "[links]\nseed = 9\nlatency_s = 0.1\njitter_s = 0.02\nloss = 0.05\n\
         burst = { p_good_to_bad = 0.02, p_bad_to_good = 0.25 }\n\
         [[links.overrides]]\nbetween = [0, 2]\nlatency_s = 0.4\n\
         [[links.overrides]]\nfrom = 1\nto = 0\nrange_m = 50.0\n",
    ))
    .unwrap();
    let t = s.links.as_ref().unwrap();
    assert_eq!(t.seed, 9);
    let d = t.params(1, 2);
    assert_eq!((d.latency_s(), d.jitter_s(), d.loss()), (0.1, 0.02, 0.05));
    let b = d.burst().unwrap();
    // loss_good and loss_bad default to 0 and 1.
    assert!((b.stationary_loss() - 0.02 / 0.27).abs() < 1e-12);
    for (from, to) in [(0, 2), (2, 0)] {
        let o = t.params(from, to);
        assert_eq!((o.latency_s(), o.loss()), (0.4, 0.05));
        assert!(o.burst().is_some());
    }
    assert_eq!(t.params(1, 0).range_m(), Some(50.0));
    assert_eq!(t.params(0, 1).range_m(), None);
    assert_eq!(s.mpc.neighbours, NeighbourRule::ALL);
    assert!(s.check_mode().is_ok());
}

#[test]
fn bad_links_are_refused_with_the_field() {
    let bad = |table: &str, field: &str, needle: &str| {
        assert_invalid(&decentralized(table), field, needle);
    };
    bad("[links]\nlatency_s = -0.1\n", "links.latency_s", ">= 0");
    bad("[links]\nloss = 1.5\n", "links.loss", "in [0, 1]");
    bad(
        "[links]\nburst = { p_good_to_bad = 0.1, p_bad_to_good = 0.0 }\n",
        "links.burst.p_bad_to_good",
        "(0, 1]",
    );
    bad("[links]\nrange_m = 0.0\n", "links.range_m", "> 0");
    bad(
        "[links]\n[[links.overrides]]\nbetween = [0, 3]\n",
        "links.overrides[0].between",
        "0..=2",
    );
    bad(
        "[links]\n[[links.overrides]]\nfrom = 1\nto = 1\n",
        "links.overrides[0]",
        "two different aircraft",
    );
    bad(
        "[links]\n[[links.overrides]]\nfrom = 1\n",
        "links.overrides[0]",
        "between = [a, b]",
    );
    bad(
        "[links]\n[[links.overrides]]\nbetween = [0, 1]\njitter_s = nan\n",
        "links.overrides[0].jitter_s",
        ">= 0",
    );
}

#[test]
fn the_neighbour_rule_is_a_range_a_count_or_both() {
    let rule = |text: &str| {
        load(&edit(
            "mode = \"centralized\"",
            &format!("mode = \"decentralized\"\nneighbours = {text}"),
        ))
        .map(|s| s.mpc.neighbours)
    };
    assert_eq!(
        rule("{ range_m = 400.0 }").unwrap(),
        NeighbourRule {
            range_m: Some(400.0),
            nearest: None
        }
    );
    assert_eq!(
        rule("{ nearest = 4, range_m = 300.0 }").unwrap(),
        NeighbourRule {
            range_m: Some(300.0),
            nearest: Some(4)
        }
    );
    let e = rule("{ nearest = 0 }").unwrap_err();
    assert_eq!(e.field(), Some("mpc.neighbours.nearest"), "{e}");
    let e = rule("{ range_m = -1.0 }").unwrap_err();
    assert_eq!(e.field(), Some("mpc.neighbours.range_m"), "{e}");
    let e = rule("{}").unwrap_err();
    assert_eq!(e.field(), Some("mpc.neighbours"), "{e}");
}

#[test]
fn links_and_neighbours_need_the_decentralized_mode() {
    let e = assert_invalid(
        &format!("{BASE}\n[links]\nloss = 0.1\n"),
        "links",
        "does not apply to mpc.mode = \"centralized\"",
    );
    assert!(e.line().is_some(), "{e}");
    assert_invalid(
        &edit(
            "mode = \"centralized\"",
            "mode = \"centralized\"\nneighbours = { nearest = 2 }",
        ),
        "mpc.neighbours",
        "decentralized",
    );
    // A `--mode` that overrides the file's is checked again.
    let mut s = load(&decentralized("[links]\nloss = 0.1\n")).unwrap();
    s.mpc.mode = MpcMode::Centralized;
    assert_eq!(
        s.check_mode().unwrap_err().to_string(),
        "[links] models what each aircraft's own computer hears, which needs mpc.mode = \
         \"decentralized\"; this run is centralized"
    );
}

/// A shipped scenario's text with `edits` (from, to) applied, each once.
fn shipped_with(name: &str, edits: &[(&str, &str)]) -> String {
    let text = crate::shipped::SHIPPED
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| t.to_string())
        .unwrap();
    edits
        .iter()
        .fold(text, |text, (from, to)| edit_text(&text, from, to))
}

#[test]
fn a_route_flown_at_airspeed_takes_a_crosswind_that_a_ground_speed_timetable_cannot() {
    // The triangle in 10 m/s of wind from the west: holding 25 m/s over the ground east would
    // need 35 m/s of airspeed (west, 15 m/s), but at airspeed the route is flyable.
    let crosswind = ("gusts = \"none\"", "east_mps = 10.0\ngusts = \"none\"");
    let timed = shipped_with("triangle", &[crosswind]);
    assert_invalid(&timed, "wind", "against or behind the route's 25 m/s");
    let text = shipped_with(
        "triangle",
        &[
            crosswind,
            (
                "kind = \"waypoints\"",
                "kind = \"waypoints\"\ntiming = \"airspeed\"",
            ),
        ],
    );
    let s = load(&text).unwrap();
    let w = s.route.timing_wind_ne_mps().unwrap();
    assert_eq!(w, Vector2::new(0.0, 10.0));
    // The first leg runs north, across the wind: crabbed 23.6 deg to the west at 25 m/s of
    // airspeed, making sqrt(25^2 - 10^2) = 22.9 m/s over the ground.
    let start = s.route.at_time(0.0);
    assert!((start.speed_mps - 525f64.sqrt()).abs() < 1e-9);
    for v in &s.vehicles {
        assert!(v.course_rad.abs() < 1e-12);
        assert!(
            (v.heading_rad + (10.0f64 / 25.0).asin()).abs() < 1e-9,
            "{v:?}"
        );
        assert!((v.airspeed_mps - 25.0).abs() < 1e-9);
    }
    // The shipped windy racetrack is refused on a timetable, accepted at airspeed.
    let windy = shipped_with("windy", &[]);
    assert!(load(&windy).unwrap().route.timing_wind_ne_mps().is_some());
    assert_invalid(
        &edit_text(
            &windy,
            "\ntiming = \"airspeed\"",
            "\ntiming = \"ground_speed\"",
        ),
        "wind",
        "needs airspeeds outside the band",
    );
}

#[test]
fn at_airspeed_each_turn_is_checked_in_the_wind_and_the_error_says_who_where_and_by_how_much() {
    let windy = shipped_with("windy", &[]);
    // 150 m out, the outer wingman runs too fast downwind in the 450 m turns.
    let e = assert_invalid(
        &edit_text(&windy, "spacing_m = 35.0", "spacing_m = 150.0"),
        "formation.spacing_m",
        "m/s of airspeed on course",
    );
    let Some(Problem::AirspeedInWind {
        slot: Some(_),
        airspeed_mps,
        by_mps,
        radius_m,
        wind_mps,
        ..
    }) = e.problem()
    else {
        panic!("{e}");
    };
    assert_eq!(*radius_m, 450.0);
    assert_eq!(*wind_mps, 12.0);
    assert!(
        (airspeed_mps - 35.0 - by_mps).abs() < 1e-9 && *by_mps > 0.0,
        "{e}"
    );
    // At 200 m the reference itself needs 35 deg of bank downwind (37 m/s over the ground).
    let e = assert_invalid(
        &edit_text(&windy, "turn_radius_m = 450.0", "turn_radius_m = 200.0"),
        "route.turn_radius_m",
        "puts the route's reference on",
    );
    let Some(Problem::BankInWind {
        slot: None,
        bank_deg,
        course_deg,
        ..
    }) = e.problem()
    else {
        panic!("{e}");
    };
    let expected = (37.0f64 * 37.0 / 200.0 / 9.81).atan().to_degrees();
    assert!((bank_deg - expected).abs() < 0.05, "{e}");
    // Downwind: the course is east, to within the clock's quarter degree.
    assert!((course_deg - 90.0).abs() < 0.3, "{e}");
    // Events are held to the same standard.
    let e = assert_invalid(
        &edit_text(
            &windy,
            "architecture = \"leader_follower\"",
            "architecture = \"leader_follower\"\n\n[[formation.events]]\nat_s = 10.0\nspacing_m = 150.0",
        ),
        "formation.events[0]",
        "outside the band",
    );
    assert!(matches!(e.problem(), Some(Problem::AirspeedInWind { .. })));
    // A wind the aircraft cannot make way against, and a timing that does not exist.
    assert_invalid(
        &edit_text(&windy, "east_mps = 12.0", "east_mps = 25.0"),
        "wind",
        "is not slower than the route's airspeed",
    );
    let e = error_of(&edit_text(
        &windy,
        "\ntiming = \"airspeed\"",
        "\ntiming = \"fast\"",
    ));
    assert_eq!(e.field(), Some("route.timing"), "{e}");
}

#[test]
fn sensors_are_read_checked_and_every_bad_key_is_named() {
    let nav = shipped_with("navigation", &[]);
    let s = load(&nav).unwrap();
    let spec = s.sensors.expect("the navigation scenario has sensors");
    assert_eq!(spec.seed, 5);
    assert_eq!(spec.gnss.rate_hz, 5.0);
    assert_eq!(spec.imu.gyro_noise_dps, 0.13);
    // Without [sensors] the controllers read the truth.
    assert!(load(BASE).unwrap().sensors.is_none());
    // A table with nothing in it takes the typical suite.
    let bare = load(&format!("{BASE}\n[sensors]\n")).unwrap();
    assert_eq!(bare.sensors, Some(crate::sensors::SensorSpec::default()));
    for (from, to, field, needle) in [
        (
            "gyro_noise_dps = 0.13",
            "gyro_noise_dps = -0.13",
            "sensors.imu.gyro_noise_dps",
            "must be a finite number >= 0",
        ),
        (
            "baro_noise_m = 0.8",
            "baro_noise_m = nan",
            "sensors.air_data.baro_noise_m",
            ">= 0",
        ),
        // 3 Hz is 66.7 autopilot periods of 5 ms.
        (
            "rate_hz = 5.0",
            "rate_hz = 3.0",
            "sensors.gnss.rate_hz",
            "not a whole number of autopilot periods (0.005 s)",
        ),
        (
            "latency_s = 0.1",
            "latency_s = 0.0123",
            "sensors.gnss.latency_s",
            "not a whole number of autopilot periods",
        ),
        (
            "rate_hz = 50.0",
            "rate_hz = 0.0",
            "sensors.magnetometer.rate_hz",
            "must be a finite number > 0",
        ),
        (
            "position_std_max_m = 5.0",
            "position_std_max_m = 0.0",
            "sensors.trust.position_std_max_m",
            "> 0",
        ),
    ] {
        let text = edit_text(&nav, from, to);
        let e = assert_invalid(&text, field, needle);
        assert_eq!(
            e.line(),
            Some(text.lines().position(|l| l.starts_with(to)).unwrap() + 1),
            "{e}"
        );
    }
    let outage = edit_text(
        &nav,
        "bias_time_s = 1100.0",
        "bias_time_s = 1100.0\noutages = [{ at_s = 30.0, duration_s = -1.0 }]",
    );
    assert_invalid(&outage, "sensors.gnss.outages[0].duration_s", ">= 0");
    // An unknown key is a parse error at its line.
    let e = error_of(&edit_text(
        &nav,
        "rate_hz = 5.0",
        "rate_hz = 5.0\nrate = 5.0",
    ));
    assert!(e.to_string().contains("rate"), "{e}");
    assert!(e.line().is_some(), "{e}");
}
