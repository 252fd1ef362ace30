//! Reliability of the process stack: a soak with faults injected recovers from every one; bad
//! samples injected into a live run's services are dropped and counted, never
//! propagated; two runs at once never see each other's samples.
//!
//! The soak runs in real time, so which process is hit when is the seeded plan's, but how long
//! each step takes is the machine's: these tests assert what must hold whatever the timing (every
//! fault detected, the process back, the formation re-formed, nothing lost outside fault windows,
//! nothing leaked or left); the bounds in seconds are the soak's own verdict (`formation soak`
//! judges them and exits 1 if one fails, and CI runs it).

use runtime::ipc::RunIpc;
use runtime::transport::Receive;
use shared::GuidanceCommand;
use shared::samples::{ActuatorSample, GuidanceSample, VehicleStateSample};
use shared::topic::Topic;
use std::io::BufRead;
use std::process::{Command, Stdio};
use std::time::Duration;

/// The tests of this file run one at a time: two realtime stacks (or a realtime one beside a
/// lockstep one, which takes every CPU it can) on a 2-core machine would starve each other's
/// MPC, and the flight these tests judge would be the machine's, not the stack's.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn scratch(name: &str) -> String {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("reliability");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name).display().to_string()
}

fn read_report(path: &str) -> serde_json::Value {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null)
}

/// Every entry of /dev/shm and the user's run directory whose name starts with `prefix`.
fn files_starting_with(prefix: &str) -> Vec<String> {
    ["/dev/shm".to_string(), runtime::ipc::runs_dir()]
        .iter()
        .flat_map(|d| std::fs::read_dir(d).into_iter().flatten().flatten())
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path().display().to_string())
        .collect()
}

#[test]
fn a_soak_with_faults_recovers_from_every_fault_and_leaves_nothing() {
    let _serial = one_at_a_time();
    let report = scratch("soak.json");
    let _ = std::fs::remove_file(&report);
    let out = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args([
            "soak",
            "--duration",
            "50",
            "--faults",
            "--fault-gap",
            "4",
            "--warmup",
            "10",
            "--seed",
            "11",
            "--report",
            &report,
        ])
        .output()
        .expect("run formation soak");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let r = read_report(&report);
    let soak = &r["soak"];
    assert!(
        soak.is_object(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Exit status 0 exactly when every invariant held.
    assert_eq!(out.status.success(), soak["passed"] == true, "{stdout}");
    let invariant = |name: &str| {
        soak["invariants"]
            .as_array()
            .unwrap()
            .iter()
            .find(|i| i["name"].as_str().unwrap().starts_with(name))
            .unwrap_or_else(|| panic!("no invariant {name}"))
            .clone()
    };
    for name in [
        "no collision",
        "no sample lost outside fault windows",
        "no file descriptor leaked",
        "no iceoryx2 file left after exit",
    ] {
        assert_eq!(invariant(name)["held"], true, "{name}: {stdout}");
    }
    assert_eq!(r["collisions"], 0);
    assert_eq!(soak["lost_outside_fault_windows"], 0);
    assert_eq!(
        soak["files_left_after_exit"].as_array().map(Vec::len),
        Some(0)
    );

    let faults = r["faults"].as_array().unwrap();
    assert!(faults.len() >= 4, "{stdout}");
    assert_eq!(soak["faults_injected"].as_u64(), Some(faults.len() as u64));
    assert_eq!(soak["restarts"].as_u64(), Some(faults.len() as u64));
    let mut kinds = std::collections::BTreeSet::new();
    for f in faults {
        let what = f["what"].as_str().unwrap();
        let process = f["process"].as_str().unwrap();
        // A kill is seen by its exit, a hang (SIGSTOP) by its heartbeat stopping.
        let detection = if what.contains("kill") {
            "exit"
        } else {
            assert!(what.contains("hang"), "{f}");
            "heartbeat"
        };
        kinds.insert(what.to_string());
        assert_eq!(f["detection"], detection, "{f}");
        assert!(f["detected_after_s"].as_f64().is_some(), "{f}");
        assert!(f["rejoined_after_s"].as_f64().is_some(), "{f}");
        assert!(f["recovered_after_s"].as_f64().is_some(), "{f}");
        let spells = f["failsafe"].as_array().unwrap();
        if process.starts_with("autopilot_proc") {
            // Its aircraft flew its trim until the autopilot was back (the restart takes longer
            // than the sim's staleness bound). The sim may be a restarted one (`sim_proc #2`).
            assert!(
                spells
                    .iter()
                    .any(|s| s["process"].as_str().unwrap().starts_with("sim_proc")),
                "{f}"
            );
        }
        if process.starts_with("mpc_proc") && what.contains("hang") {
            // Hung for a second before it was taken as dead: every autopilot held its own.
            let autopilots = spells
                .iter()
                .filter(|s| s["process"].as_str().unwrap().starts_with("autopilot_proc"))
                .count();
            assert_eq!(autopilots, 3, "{f}");
        }
    }
    assert_eq!(kinds.len(), 2, "both kills and hangs: {kinds:?}");
    // Every incarnation is in the deadline table; the restarted ones by number.
    let loops = &r["loops"];
    let rows: usize = ["sim", "autopilot", "mpc"]
        .iter()
        .map(|k| loops[k].as_array().unwrap().len())
        .sum();
    assert_eq!(rows, 5 + faults.len(), "{stdout}");
    assert!(stdout.contains("#2"), "{stdout}");
}

#[test]
fn a_killed_sim_is_restarted_and_flies_the_aircraft_on_from_their_checkpoints() {
    let _serial = one_at_a_time();
    let report = scratch("sim_kills.json");
    let _ = std::fs::remove_file(&report);
    let out = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args([
            "soak",
            "--duration",
            "40",
            "--faults",
            "--targets",
            "sim",
            "--fault-kinds",
            "kill",
            "--fault-gap",
            "6",
            "--warmup",
            "10",
            "--seed",
            "3",
            "--report",
            &report,
        ])
        .output()
        .expect("run formation soak");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let r = read_report(&report);
    assert!(
        r["soak"].is_object(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let faults = r["faults"].as_array().unwrap();
    assert!(faults.len() >= 2, "{stdout}");
    let limit_s = formation::faults::RECOVERY_LIMIT_S;
    let mut down_s = 0.0;
    for f in faults {
        assert!(
            f["process"].as_str().unwrap().starts_with("sim_proc"),
            "{f}"
        );
        assert_eq!(f["detection"], "exit", "{f}");
        let rejoined = f["rejoined_after_s"].as_f64().expect("the sim back");
        let recovered = f["recovered_after_s"]
            .as_f64()
            .expect("the formation re-formed");
        assert!(rejoined <= recovered && recovered <= limit_s, "{f}");
        down_s += rejoined;
    }
    // Every fault recovered, nothing lost outside the fault windows, no collision.
    assert_eq!(
        r["soak"]["faults_recovered"].as_u64(),
        Some(faults.len() as u64)
    );
    assert_eq!(r["soak"]["lost_outside_fault_windows"], 0, "{stdout}");
    assert_eq!(r["collisions"], 0);
    // The aircraft flew on from their checkpoints, not from their start: the flight keeps the
    // triangle's bars across every restart (a sim restarted from scratch would put them back at
    // the route's start, kilometres away).
    assert!(
        r["formation_error_max_m"].as_f64().unwrap() <= 10.0,
        "{stdout}"
    );
    assert!(
        r["tracking_error_rms_m"].as_f64().unwrap() <= 5.0,
        "{stdout}"
    );
    // The time no state was recorded is the sims' outages: each from its death to a little
    // after its successor reported ready (it publishes at the next tick).
    let unobserved = r["unobserved_s"].as_f64().unwrap();
    assert!(
        unobserved > 0.0 && unobserved <= down_s + 0.1 * faults.len() as f64,
        "unobserved {unobserved} s, down {down_s} s"
    );
    assert!(stdout.contains("sim_proc #2"), "{stdout}");
}

/// Waits (up to 30 s) for a sample on `inbox` (the live run's own) with a sequence number of at
/// least `min_seq`.
fn sample_from<T: shared::topic::Sample>(inbox: &mut runtime::ipc::Checked<T>, min_seq: u64) -> T {
    for _ in 0..30_000 {
        if let Some(s) = inbox.latest().unwrap()
            && s.stamp().seq >= min_seq
        {
            return s;
        }
        inbox.wait(Duration::from_millis(1)).unwrap();
    }
    panic!("no sample on {:?}", inbox.topic());
}

#[test]
fn bad_samples_injected_into_a_live_run_are_dropped_and_counted_and_the_flight_goes_on() {
    let _serial = one_at_a_time();
    let report = scratch("injected.json");
    let _ = std::fs::remove_file(&report);
    let namespace = format!("inject_{}", std::process::id());
    let mut child = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args([
            "run",
            "triangle",
            "--duration",
            "40",
            "--namespace",
            &namespace,
            "--report",
            &report,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start formation");
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    let mut stdout = String::new();
    for line in lines.by_ref() {
        let line = line.unwrap();
        stdout.push_str(&line);
        stdout.push('\n');
        if line.starts_with("started:") {
            break;
        }
    }
    assert!(stdout.contains("started:"), "{stdout}");

    // The injector: a publisher beside the real one on three live topics. It copies a real
    // sample's stamp (its epoch and sequence) and spoils it five ways.
    const ROUNDS: u64 = 10;
    const BAD_PER_ROUND: u64 = 5;
    {
        let ipc = RunIpc::open(&namespace, "injector", 3).unwrap();
        let mut state_in = ipc
            .subscriber::<VehicleStateSample>(Topic::state(0), false)
            .unwrap();
        let mut guidance_in = ipc
            .subscriber::<GuidanceSample>(Topic::guidance(1), false)
            .unwrap();
        let mut actuator_in = ipc
            .subscriber::<ActuatorSample>(Topic::actuator(2), false)
            .unwrap();
        let mut state_out = ipc
            .publisher::<VehicleStateSample>(Topic::state(0), false)
            .unwrap();
        let mut guidance_out = ipc
            .publisher::<GuidanceSample>(Topic::guidance(1), false)
            .unwrap();
        let mut actuator_out = ipc
            .publisher::<ActuatorSample>(Topic::actuator(2), false)
            .unwrap();
        // Two seconds into the flight every subscriber has taken samples of every topic, and the
        // "backward" sequence numbers (a second back) are behind what each has seen whichever
        // publisher's queue it reads first. (A subscriber that has seen nothing yet takes its
        // first sample as it comes: nothing before it to compare with.)
        for round in 0..ROUNDS {
            let s = sample_from(&mut state_in, 400 + round);
            let g = sample_from(&mut guidance_in, 20 + round);
            let a = sample_from(&mut actuator_in, 400 + round);
            // NaN, an aircraft outside the run, another aircraft's, a sequence number going
            // backward, and a dead incarnation's (an older epoch) with a sequence far ahead.
            let mut nan_state = s.state();
            nan_state.airspeed_mps = f64::NAN;
            let ahead = |mut st: shared::samples::Stamp| {
                st.seq += 1_000_000;
                st
            };
            let back = |mut st: shared::samples::Stamp, one_second: u64| {
                st.seq -= one_second;
                st
            };
            let dead = |mut st: shared::samples::Stamp| {
                st.seq += 1_000_000;
                st.epoch = shared::MonoTime::from_nanos(st.epoch.nanos() - 1);
                st
            };
            for bad in [
                VehicleStateSample::new(ahead(s.stamp), 0, &nan_state),
                VehicleStateSample::new(ahead(s.stamp), 7, &s.state()),
                VehicleStateSample::new(ahead(s.stamp), 1, &s.state()),
                VehicleStateSample::new(back(s.stamp, 200), 0, &s.state()),
                VehicleStateSample::new(dead(s.stamp), 0, &s.state()),
            ] {
                state_out.publish_as_given(bad).unwrap();
            }
            let cmd = g.command();
            let nan_cmd = GuidanceCommand {
                altitude_m: f64::NAN,
                ..cmd
            };
            let eff = g.effective;
            for bad in [
                GuidanceSample::new(ahead(g.stamp), 1, eff, &nan_cmd),
                GuidanceSample::new(ahead(g.stamp), 9, eff, &cmd),
                GuidanceSample::new(ahead(g.stamp), 0, eff, &cmd),
                GuidanceSample::new(back(g.stamp, 10), 1, eff, &cmd),
                GuidanceSample::new(dead(g.stamp), 1, eff, &cmd),
            ] {
                guidance_out.publish_as_given(bad).unwrap();
            }
            let mut nan_act = a.command();
            nan_act.elevator_rad = f64::INFINITY;
            for bad in [
                ActuatorSample::new(ahead(a.stamp), 2, &nan_act),
                ActuatorSample::new(ahead(a.stamp), 3, &a.command()),
                ActuatorSample::new(ahead(a.stamp), 0, &a.command()),
                ActuatorSample::new(back(a.stamp, 200), 2, &a.command()),
                ActuatorSample::new(dead(a.stamp), 2, &a.command()),
            ] {
                actuator_out.publish_as_given(bad).unwrap();
            }
        }
    }
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let status = child.wait().unwrap();
    let stderr = {
        let mut e = String::new();
        use std::io::Read;
        child.stderr.take().unwrap().read_to_string(&mut e).unwrap();
        e
    };
    assert!(status.success(), "{stdout}{}\n{stderr}", rest.join("\n"));
    let r = read_report(&report);
    // Every bad sample reached every subscriber of its topic, and each refused it: aircraft 0's
    // state has autopilot 0, the MPC and the launcher; a guidance topic its autopilot and the
    // launcher; an actuator topic the sim and the launcher.
    let injected = ROUNDS * BAD_PER_ROUND;
    let ipc = &r["ipc"];
    assert_eq!(
        ipc["vehicle_state"]["dropped_invalid"],
        3 * injected,
        "{ipc}"
    );
    assert_eq!(
        ipc["guidance_command"]["dropped_invalid"],
        2 * injected,
        "{ipc}"
    );
    assert_eq!(
        ipc["actuator_command"]["dropped_invalid"],
        2 * injected,
        "{ipc}"
    );
    for kind in [
        "vehicle_state",
        "guidance_command",
        "actuator_command",
        "predicted_path",
    ] {
        assert_eq!(ipc[kind]["lost"], 0, "{kind}: {ipc}");
    }
    // Never propagated: the flight is the triangle's as always (the scenario bars), every tick
    // recorded, no process died.
    assert_eq!(r["collisions"], 0);
    assert!(r["formation_error_rms_m"].as_f64().unwrap() <= 3.0, "{r}");
    assert!(r["formation_error_max_m"].as_f64().unwrap() <= 10.0, "{r}");
    assert_eq!(r["loops"]["sim"][0]["cycles"], 8_000);
    assert!(r.get("faults").is_none(), "{r}");
    assert_eq!(
        files_starting_with(&format!("{namespace}_")),
        Vec::<String>::new()
    );
}

#[test]
fn two_runs_at_once_never_see_each_others_samples() {
    let _serial = one_at_a_time();
    // Lockstep is deterministic: any sample of one run reaching the other would change its
    // trajectory or its counts.
    let reference = {
        let path = scratch("alone.json");
        let out = Command::new(env!("CARGO_BIN_EXE_formation"))
            .args([
                "run",
                "triangle",
                "--duration",
                "20",
                "--inprocess",
                "--report",
                &path,
            ])
            .output()
            .unwrap();
        assert!(out.status.success());
        read_report(&path)["trajectory_digest"].clone()
    };
    let start = |name: &str| {
        let path = scratch(name);
        let _ = std::fs::remove_file(&path);
        let child = Command::new(env!("CARGO_BIN_EXE_formation"))
            .args([
                "run",
                "triangle",
                "--duration",
                "20",
                "--clock",
                "lockstep",
                "--report",
                &path,
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        (child, path)
    };
    let runs = [start("twin_a.json"), start("twin_b.json")];
    for (child, path) in runs {
        let pid = child.id();
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let r = read_report(&path);
        assert_eq!(r["trajectory_digest"], reference, "{path}");
        let ipc = &r["ipc"];
        assert_eq!(ipc["vehicle_state"]["published"], 12_000);
        assert_eq!(ipc["actuator_command"]["received"], 2 * 12_000);
        assert_eq!(ipc["guidance_command"]["received"], 2 * 600);
        for kind in [
            "vehicle_state",
            "guidance_command",
            "actuator_command",
            "predicted_path",
        ] {
            assert_eq!(ipc[kind]["dropped_invalid"], 0, "{kind}");
            assert_eq!(ipc[kind]["lost"], 0, "{kind}");
        }
        assert_eq!(
            files_starting_with(&format!("formation_{pid}_")),
            Vec::<String>::new()
        );
    }
}
