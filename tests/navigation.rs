//! Flying on sensors: every aircraft's autopilot and the MPC read the navigation estimate of the
//! shipped `navigation` scenario's sensors (typical small-UAV values), flown in process on
//! simulated time and judged by the metrics module against the truth.

use formation::report::Report;
use formation::{formation_run, report, scenario_files};
use shared::scenario::{MpcMode, Scenario};
use std::path::PathBuf;
use std::process::Command;

fn fly(mut scenario: Scenario, mode: MpcMode) -> (Scenario, Report, formation_run::Recording) {
    scenario.mpc.mode = mode;
    let recording = formation_run::run(&scenario, scenario.duration_s).expect("run");
    let m = recording.metrics();
    let r = report::build(&scenario, &recording, &m, "inprocess");
    println!("{}", report::summary(&r));
    println!("{}", serde_json::to_string(&r.estimation).unwrap());
    (scenario, r, recording)
}

/// The text of a shipped scenario.
fn shipped(name: &str) -> &'static str {
    shared::shipped::SHIPPED
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .unwrap()
}

/// The navigation scenario's `[sensors]` tables, as text.
fn sensors_tables() -> &'static str {
    let text = shipped("navigation");
    &text[text.find("\n[sensors]").expect("a [sensors] table")..]
}

/// The triangle's bars: no collision, formation rms <= 3 m and max <= 10 m after 20 s,
/// tracking rms <= 5 m, separation >= d_min - 0.5 m.
fn assert_triangle_bars(s: &Scenario, r: &Report) {
    let m = &r.metrics;
    assert_eq!(m.collisions, 0);
    assert!(
        m.formation_error_rms_m <= 3.0,
        "rms {}",
        m.formation_error_rms_m
    );
    assert!(
        m.formation_error_max_m <= 10.0,
        "max {}",
        m.formation_error_max_m
    );
    assert!(
        m.tracking_error_rms_m <= 5.0,
        "tracking {}",
        m.tracking_error_rms_m
    );
    assert!(m.min_separation_m >= s.mpc.d_min_m - 0.5);
}

/// The estimate of typical sensors: within the GNSS's shared error in position, a few tenths in
/// velocity and attitude, never untrustworthy.
fn assert_typical_estimate(r: &Report) {
    let e = r
        .estimation
        .as_ref()
        .expect("a run with sensors reports its estimate");
    assert_eq!(e.ticks, (r.metrics.sim_time_s / 0.005).round() as u64);
    assert!(e.position_m.rms <= 3.0 && e.position_m.max <= 10.0, "{e:?}");
    assert!(e.altitude_m.rms <= 1.0, "{e:?}");
    assert!(e.velocity_mps.rms <= 0.3, "{e:?}");
    assert!(e.roll_deg.rms <= 1.0 && e.pitch_deg.rms <= 1.0, "{e:?}");
    assert!(e.yaw_deg.rms <= 1.0, "{e:?}");
    assert!(e.airspeed_mps.rms <= 0.2, "{e:?}");
    // Not the truth: the estimate is off by what the sensors make it.
    assert!(e.position_m.rms > 0.05 && e.roll_deg.rms > 0.01, "{e:?}");
    assert!(e.untrusted.is_empty(), "{e:?}");
}

fn navigation_bars(mode: MpcMode) {
    let scenario = scenario_files::load("navigation").unwrap();
    let (s, r, _) = fly(scenario, mode);
    assert_triangle_bars(&s, &r);
    assert_typical_estimate(&r);
}

#[test]
fn the_triangle_on_typical_sensors_keeps_its_bars_centralized() {
    navigation_bars(MpcMode::Centralized);
}

#[test]
fn the_triangle_on_typical_sensors_keeps_its_bars_decentralized() {
    navigation_bars(MpcMode::Decentralized);
}

#[test]
fn obstacles_on_typical_sensors_keeps_its_bars() {
    let text = format!("{}\n{}", shipped("obstacles"), sensors_tables());
    let scenario = Scenario::from_toml_str(&text, "obstacles-sensors.toml").unwrap();
    for mode in [MpcMode::Centralized, MpcMode::Decentralized] {
        let (_, r, _) = fly(scenario.clone(), mode);
        let m = &r.metrics;
        assert_eq!(m.collisions, 0, "{mode}");
        let clearance = m.min_obstacle_clearance_m.unwrap();
        assert!(clearance >= 0.0, "{mode}: clearance {clearance}");
        assert!(
            m.formation_error_final_rms_m <= 3.0,
            "{mode}: final rms {}",
            m.formation_error_final_rms_m
        );
        assert_typical_estimate(&r);
    }
}

#[test]
fn without_sensors_the_truth_is_flown_and_nothing_is_estimated() {
    // The navigation scenario without its [sensors] is the triangle: the same trajectory.
    let triangle = scenario_files::load("triangle").unwrap();
    let mut truth = scenario_files::load("navigation").unwrap();
    truth.sensors = None;
    truth.name = triangle.name.clone();
    let a = formation_run::run(&triangle, 20.0).unwrap();
    let b = formation_run::run(&truth, 20.0).unwrap();
    assert_eq!(a.trajectory_digest(), b.trajectory_digest());
    assert!(b.estimation.is_none());
    // With them, another trajectory, the same one twice.
    let sensed = scenario_files::load("navigation").unwrap();
    let c = formation_run::run(&sensed, 20.0).unwrap();
    let d = formation_run::run(&sensed, 20.0).unwrap();
    assert_ne!(a.trajectory_digest(), c.trajectory_digest());
    assert_eq!(c.trajectory_digest(), d.trajectory_digest());
}

#[test]
fn a_long_gnss_outage_is_caught_and_the_fail_safe_holds_course_until_fixes_return() {
    // No GNSS from 60 s to 120 s: dead reckoning on the IMU, the barometer and the heading
    // drifts until the filter's own horizontal deviation passes 5 m.
    let text = shipped("navigation").replacen(
        "bias_time_s = 1100.0",
        "bias_time_s = 1100.0\noutages = [{ at_s = 60.0, duration_s = 60.0 }]",
        1,
    );
    let scenario = Scenario::from_toml_str(&text, "navigation-outage.toml").unwrap();
    let (_, r, recording) = fly(scenario, MpcMode::Centralized);
    let e = r.estimation.as_ref().unwrap();
    assert_eq!(e.untrusted.len(), 3, "{e:?}");
    let series = recording.series();
    for u in &e.untrusted {
        assert!(u.first_s > 60.0 && u.first_s < 120.0, "{u:?}");
        // Trusted again within a few seconds of the fixes' return.
        let end_s = u.first_s + u.total_s;
        assert!(end_s > 120.0 && end_s < 125.0, "{u:?}");
        // In its fail-safe the autopilot holds the course it had: the true track turns by
        // under 5 deg over the spell, while the route itself turns through it.
        let track = |t: f64| {
            let k = series.time_s.iter().position(|&s| s >= t).unwrap();
            let (n, e) = (&series.north_m[u.vehicle], &series.east_m[u.vehicle]);
            (e[k + 1] - e[k]).atan2(n[k + 1] - n[k])
        };
        let (a, b) = (track(u.first_s + 0.5), track(120.0 - 0.5));
        let turned =
            (b - a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        assert!(turned.abs() < 5f64.to_radians(), "{u:?}: turned {turned}");
    }
    assert_eq!(r.metrics.collisions, 0);
    assert!(
        r.metrics.formation_error_final_rms_m <= 3.0,
        "final rms {}",
        r.metrics.formation_error_final_rms_m
    );
}

#[test]
fn bad_sensor_parameters_exit_2_naming_the_key() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("navigation");
    std::fs::create_dir_all(&dir).unwrap();
    for (from, to, key) in [
        ("rate_hz = 5.0", "rate_hz = 3.0", "sensors.gnss.rate_hz"),
        (
            "gyro_noise_dps = 0.13",
            "gyro_noise_dps = -1.0",
            "sensors.imu.gyro_noise_dps",
        ),
    ] {
        let path = dir.join(format!("{}.toml", key.replace('.', "-")));
        std::fs::write(&path, shipped("navigation").replacen(from, to, 1)).unwrap();
        for command in ["check", "run"] {
            let out = Command::new(env!("CARGO_BIN_EXE_formation"))
                .args([command, path.to_str().unwrap()])
                .args(if command == "check" {
                    &[][..]
                } else {
                    &["--inprocess", "--quiet"][..]
                })
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{command} {key}: {err}");
            assert!(err.contains(&format!("`{key}`")), "{err}");
            assert_eq!(err.lines().count(), 1, "{err}");
        }
    }
}

#[test]
fn the_log_keeps_the_estimates_and_its_report_is_the_runs() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("navigation");
    std::fs::create_dir_all(&dir).unwrap();
    let (log, run, again) = (
        dir.join("navigation.mcap"),
        dir.join("run.json"),
        dir.join("from-log.json"),
    );
    let formation = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_formation"))
            .args(args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let path = |p: &PathBuf| p.to_str().unwrap().to_string();
    formation(&[
        "run",
        "navigation",
        "--inprocess",
        "--quiet",
        "--duration",
        "10",
        "--log",
        &path(&log),
        "--report",
        &path(&run),
    ]);
    formation(&["report", &path(&log), "--report", &path(&again)]);
    let read = |p: &PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let (a, b) = (read(&run), read(&again));
    assert_eq!(a["estimation"]["ticks"], 2000);
    assert_eq!(a, b);
}
