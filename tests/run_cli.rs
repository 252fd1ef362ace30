//! `formation run`: the scenario run as a user starts it, its report file and its errors.

use std::path::PathBuf;
use std::process::Command;

fn formation(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(args)
        .output()
        .expect("run formation")
}

/// A path of this test's own under the target directory's temporary folder.
fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("run_cli");
    std::fs::create_dir_all(&dir).expect("scratch directory");
    dir.join(name)
}

#[test]
fn a_short_run_writes_a_report_with_every_key() {
    let path = scratch("triangle-5s.json");
    let out = formation(&[
        "run",
        "triangle",
        "--inprocess",
        "--duration",
        "5",
        "--report",
        path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(summary.contains("Scenario triangle"), "{summary}");
    assert!(summary.contains("QP solve"), "{summary}");
    let text = std::fs::read_to_string(&path).expect("report written");
    let r: serde_json::Value = serde_json::from_str(&text).expect("report is JSON");
    for key in [
        "scenario",
        "clock",
        "sim_time_s",
        "vehicles",
        "collisions",
        "min_separation_m",
        "min_obstacle_clearance_m",
        "formation_error_rms_m",
        "formation_error_max_m",
        "formation_error_final_rms_m",
        "tracking_error_rms_m",
        "mpc",
        "trajectory_digest",
    ] {
        assert!(r.get(key).is_some(), "report lacks {key}: {text}");
    }
    for key in [
        "solves",
        "failures",
        "slack_used",
        "slack_max_m",
        "iterations_p50",
        "iterations_max",
        "solve_ms",
    ] {
        assert!(r["mpc"].get(key).is_some(), "report lacks mpc.{key}");
    }
    for key in ["p50", "p99", "max"] {
        assert!(r["mpc"]["solve_ms"][key].as_f64().is_some_and(|v| v > 0.0));
    }
    assert_eq!(r["scenario"], "triangle");
    assert_eq!(r["clock"], "inprocess");
    assert_eq!(r["vehicles"], 3);
    assert!((r["sim_time_s"].as_f64().unwrap() - 5.0).abs() < 1e-9);
    assert!(r["min_obstacle_clearance_m"].is_null());
    // 5 s at 10 Hz, one QP per cycle centralized.
    assert_eq!(r["mpc"]["solves"], 50);
    let digest = r["trajectory_digest"].as_str().unwrap();
    assert_eq!(digest.len(), 64);
    assert!(digest.chars().all(|c| c.is_ascii_hexdigit()));
}

#[test]
fn a_bad_scenario_file_names_file_line_and_field_and_exits_2() {
    let path = scratch("bad.toml");
    std::fs::write(
        &path,
        "name = \"bad\"\nduration_s = 60.0\n\n[formation]\nshape = \"triangle\"\nspacingg_m = 35.0\n",
    )
    .unwrap();
    let out = formation(&["run", path.to_str().unwrap(), "--inprocess"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("bad.toml"), "{err}");
    assert!(err.contains(":6"), "{err}");
    assert!(err.contains("spacingg_m"), "{err}");
}

#[test]
fn an_unknown_scenario_and_a_bad_duration_exit_2() {
    let out = formation(&["run", "no-such-scenario", "--inprocess"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no-such-scenario"));
    let out = formation(&["run", "triangle", "--inprocess", "--duration=-3"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--duration"));
}

#[test]
fn bad_real_time_options_exit_2_before_any_process_starts() {
    for (args, needle) in [
        (
            &["run", "triangle", "--pin", "0,0,4096"][..],
            "cannot pin to CPU 4096",
        ),
        (&["run", "triangle", "--pin", "0,1"][..], "--pin"),
        (
            &["run", "triangle", "--rt", "--priorities", "70,80,0"][..],
            "--priorities",
        ),
        (&["run", "triangle", "--inprocess", "--rt"][..], "--rt"),
        // A polling sim below its polling autopilots would never get the CPU to publish.
        (
            &["run", "triangle", "--rt", "--wake", "poll"][..],
            "try --priorities 80,70,60",
        ),
        (
            &[
                "run",
                "triangle",
                "--rt",
                "--wake",
                "sim-polls",
                "--priorities",
                "70,70,60",
            ][..],
            "needs the sim above the autopilots",
        ),
        (
            &["run", "triangle", "--autopilots", "two"][..],
            "--autopilots",
        ),
    ] {
        let out = formation(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(
            !String::from_utf8_lossy(&out.stdout).contains("started:"),
            "{args:?}"
        );
    }
}

#[test]
fn check_describes_a_valid_file_and_refuses_a_bad_one_with_exit_2() {
    let path = scratch("check-obstacles.toml");
    let text = shared::shipped::SHIPPED
        .iter()
        .find(|(n, _)| *n == "obstacles")
        .map(|(_, t)| *t)
        .unwrap();
    std::fs::write(&path, text).unwrap();
    let out = formation(&["check", path.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let said = String::from_utf8_lossy(&out.stdout);
    // What the file describes, each part on its line: three obstacles, the QP's size.
    assert_eq!(said.matches("  obstacle ").count(), 3, "{said}");
    assert!(
        said.contains("3 aircraft: a leader and 2 wingmen"),
        "{said}"
    );
    assert!(said.contains("one QP a cycle: "), "{said}");
    assert!(said.trim_end().ends_with("valid"), "{said}");

    let bad = scratch("check-bad.toml");
    std::fs::write(&bad, text.replace("radius_m = 50.0", "radius_m = -50.0")).unwrap();
    let out = formation(&["check", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("check-bad.toml") && err.contains("radius_m"),
        "{err}"
    );
    assert!(out.stdout.is_empty());
}

#[test]
fn check_shows_each_airframes_gains_and_refuses_bounds_one_cannot_fly() {
    let out = formation(&["check", "mixed"]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        said.contains("3 aircraft: a leader and 2 wingmen, of 3 airframes"),
        "{said}"
    );
    // One block per airframe: its envelope, then the gains designed for it.
    let gains: Vec<&str> = said
        .lines()
        .filter(|l| l.trim_start().starts_with("autopilot at 25 m/s:"))
        .collect();
    assert_eq!(gains.len(), 3, "{said}");
    for v in 0..3 {
        assert!(said.contains(&format!("vehicle {v}: ")), "{said}");
        assert!(
            said.contains(&format!(
                "vehicle {v}'s plant is off from its model: mass x1.2"
            )),
            "{said}"
        );
    }
    // The heavier leader's gains are not the standard Aerosonde's.
    assert_ne!(gains[0], gains[1], "{said}");
    let levels: Vec<&str> = said.lines().filter(|l| l.contains("flies level")).collect();
    assert_eq!(levels.len(), 3, "{said}");

    // At the default 35 m/s the weak motor cannot fly the fastest plan: refused, naming it.
    let text = shared::shipped::SHIPPED
        .iter()
        .find(|(n, _)| *n == "mixed")
        .map(|(_, t)| *t)
        .unwrap();
    let fast = scratch("mixed-35.toml");
    std::fs::write(
        &fast,
        text.replace("airspeed_max_mps = 32.0", "airspeed_max_mps = 35.0"),
    )
    .unwrap();
    for args in [
        vec!["check", fast.to_str().unwrap()],
        vec![
            "run",
            fast.to_str().unwrap(),
            "--inprocess",
            "--duration",
            "1",
        ],
    ] {
        let out = formation(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.contains("vehicle 2's airframe does not fly mpc.bounds")
                && err.contains("35 m/s")
                && err.contains("throttle"),
            "{err}"
        );
    }
}

#[test]
fn scenarios_lists_every_shipped_one_and_each_checks() {
    let out = formation(&["scenarios"]);
    assert!(out.status.success());
    let listed = String::from_utf8_lossy(&out.stdout);
    for (name, _) in shared::shipped::SHIPPED {
        assert!(
            listed.lines().any(|l| l.starts_with(name)),
            "{name}: {listed}"
        );
        let out = formation(&["check", name]);
        assert!(out.status.success(), "{name}");
    }
}

#[test]
fn progress_is_a_line_per_tenth_off_a_terminal_and_quiet_silences_it() {
    // Off a terminal (the test's pipe): one plain line at each tenth of the run, on stderr.
    let out = formation(&["run", "triangle", "--inprocess", "--duration", "10"]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("sim ")).collect();
    assert_eq!(lines.len(), 10, "{err}");
    assert!(lines[0].starts_with("sim 1.0/10 s  real-time x"), "{err}");
    assert!(lines[9].starts_with("sim 10.0/10 s"), "{err}");
    assert!(
        lines.iter().all(|l| l.contains("deadline misses ")),
        "{err}"
    );
    // Nothing of it on stdout, where the summary goes.
    assert!(!String::from_utf8_lossy(&out.stdout).contains("real-time x"));
    let out = formation(&[
        "run",
        "triangle",
        "--inprocess",
        "--duration",
        "10",
        "--quiet",
    ]);
    assert!(out.status.success());
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `formation ARGS` with a stdout whose reader has already gone (`formation check | head -1`
/// once `head` has its line): every write to it fails with a broken pipe.
fn formation_into_a_closed_pipe(args: &[&str]) -> std::process::Output {
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(args)
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("run formation")
}

#[test]
fn a_closed_stdout_is_no_panic_and_the_run_still_writes_its_report() {
    let out = formation_into_a_closed_pipe(&["check", "triangle"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.code(), Some(0), "{stderr}");

    let path = scratch("closed-stdout-2s.json");
    let _ = std::fs::remove_file(&path);
    let out = formation_into_a_closed_pipe(&[
        "run",
        "triangle",
        "--inprocess",
        "--duration",
        "2",
        "--report",
        path.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("report written"))
            .expect("report is JSON");
    assert_eq!(r["sim_time_s"], 2.0, "the whole run flew");
}
