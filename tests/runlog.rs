//! `--log FILE.mcap`: every sample of the run in MCAP with schemas Foxglove knows, read back
//! here with the mcap crate; and `formation report FILE.mcap` makes the same report again.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("runlog");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

mod common;
use common::formation_ok as formation;

/// Per topic: (schema name, schema encoding, message encoding, messages), every message's data
/// checked to be a JSON object; and the messages of `keep` topics.
type Topics = BTreeMap<String, (String, String, String, u64)>;

fn read(path: &Path, keep: &[&str]) -> (Topics, BTreeMap<String, Vec<serde_json::Value>>) {
    let bytes = std::fs::read(path).unwrap();
    let mut topics: Topics = BTreeMap::new();
    let mut kept: BTreeMap<String, Vec<serde_json::Value>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        let entry = topics.entry(m.channel.topic.clone()).or_insert((
            schema.name.clone(),
            schema.encoding.clone(),
            m.channel.message_encoding.clone(),
            0,
        ));
        entry.3 += 1;
        let value: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert!(value.is_object(), "{}", m.channel.topic);
        if keep.contains(&m.channel.topic.as_str()) {
            kept.entry(m.channel.topic.clone()).or_default().push(value);
        }
        // The schema itself is a JSON Schema of an object, titled with its name.
        let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(s["title"], schema.name.as_str());
        assert_eq!(s["type"], "object");
    }
    (topics, kept)
}

fn count(topics: &Topics, topic: &str) -> u64 {
    topics.get(topic).map_or(0, |t| t.3)
}

fn report_again(log: &Path, name: &str) -> serde_json::Value {
    let out = scratch(name);
    let _ = std::fs::remove_file(&out);
    formation(&[
        "report",
        log.to_str().unwrap(),
        "--report",
        out.to_str().unwrap(),
    ]);
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

fn json_of(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn an_in_process_log_holds_every_sample_with_foxglove_schemas_and_makes_the_same_report() {
    let log = scratch("inprocess.mcap");
    let report = scratch("inprocess.json");
    formation(&[
        "run",
        "obstacles",
        "--inprocess",
        "--duration",
        "20",
        "--quiet",
        "--log",
        log.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    let (topics, kept) = read(&log, &["/tf", "/scene", "/run/info"]);
    // 20 s: 4000 ticks at 200 Hz, 200 MPC cycles at 10 Hz, 40 scene updates at 2 Hz.
    for i in 0..3 {
        assert_eq!(count(&topics, &format!("/aircraft/{i}/state")), 4000);
        assert_eq!(count(&topics, &format!("/aircraft/{i}/actuators")), 4000);
        assert_eq!(count(&topics, &format!("/aircraft/{i}/guidance")), 200);
        assert_eq!(count(&topics, &format!("/aircraft/{i}/plan")), 200);
    }
    assert_eq!(count(&topics, "/tf"), 3 * 4000);
    assert_eq!(count(&topics, "/mpc/cycles"), 200);
    assert_eq!(count(&topics, "/scene"), 40);
    assert_eq!(count(&topics, "/run/info"), 1);
    assert_eq!(count(&topics, "/run/end"), 1);
    // The schemas Foxglove draws in 3-D, as JSON Schema with JSON messages.
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransform"),
        ("/scene", "foxglove.SceneUpdate"),
        ("/aircraft/0/state", "formation.VehicleState"),
    ] {
        let t = &topics[topic];
        assert_eq!(
            (t.0.as_str(), t.1.as_str(), t.2.as_str()),
            (schema, "jsonschema", "json")
        );
    }
    // A transform places aircraft_i in the east-north-up world: aircraft 0 starts at the origin,
    // 100 m up, heading north (forward along +y: a yaw of +90 deg about z, w = cos 45 deg).
    let tf = &kept["/tf"][0];
    assert_eq!(tf["parent_frame_id"], "world");
    assert_eq!(tf["child_frame_id"], "aircraft_0");
    assert!((tf["translation"]["z"].as_f64().unwrap() - 100.0).abs() < 1e-6);
    let w = tf["rotation"]["w"].as_f64().unwrap();
    let z = tf["rotation"]["z"].as_f64().unwrap();
    assert!((w.abs() - 0.5f64.sqrt()).abs() < 1e-3 && (z.abs() - 0.5f64.sqrt()).abs() < 1e-3);
    // The scene: the route, the three obstacles, each aircraft and its plan.
    let ids: Vec<&str> = kept["/scene"][10]["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    for id in ["route", "obstacle_0", "obstacle_2", "aircraft_2", "plan_1"] {
        assert!(ids.contains(&id), "{id} in {ids:?}");
    }
    assert!(
        kept["/run/info"][0]["scenario_text"]
            .as_str()
            .unwrap()
            .contains("[route]")
    );
    // The report made from the log is the run's own, number for number.
    assert_eq!(report_again(&log, "inprocess-again.json"), json_of(&report));
    // And its figures are drawn from it.
    let dir = scratch("inprocess-figures");
    let _ = std::fs::remove_dir_all(&dir);
    formation(&[
        "report",
        log.to_str().unwrap(),
        "--plot",
        dir.to_str().unwrap(),
    ]);
    for stem in formation::plots::FIGURES {
        for ext in ["png", "svg"] {
            let f = dir.join(format!("{stem}.{ext}"));
            assert!(
                std::fs::metadata(&f).is_ok_and(|m| m.len() > 10_000),
                "{}",
                f.display()
            );
        }
    }
}

#[test]
fn a_stack_log_holds_every_process_heartbeat_and_makes_the_same_report() {
    let log = scratch("stack.mcap");
    let report = scratch("stack.json");
    formation(&[
        "run",
        "triangle",
        "--clock",
        "lockstep",
        "--duration",
        "10",
        "--quiet",
        "--log",
        log.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    let (topics, kept) = read(&log, &["/loops"]);
    // Every sample published: 10 s in lockstep, 2000 ticks, 100 MPC cycles, nothing lost.
    let r = json_of(&report);
    for kind in [
        "vehicle_state",
        "actuator_command",
        "guidance_command",
        "predicted_path",
    ] {
        assert_eq!(r["ipc"][kind]["lost"], 0, "{kind}");
    }
    assert_eq!(r["ipc"]["actuator_command"]["published"], 6000);
    for i in 0..3 {
        assert_eq!(count(&topics, &format!("/aircraft/{i}/state")), 2000);
        assert_eq!(count(&topics, &format!("/aircraft/{i}/actuators")), 2000);
        assert_eq!(count(&topics, &format!("/aircraft/{i}/guidance")), 100);
        assert_eq!(count(&topics, &format!("/aircraft/{i}/plan")), 100);
    }
    assert_eq!(count(&topics, "/mpc/cycles"), 100);
    // Heartbeats of every process, the last of each final.
    let mut last: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    for m in &kept["/loops"] {
        last.insert(
            m["process"].as_str().unwrap().to_string(),
            m["stats"].clone(),
        );
    }
    let names: Vec<&String> = last.keys().collect();
    assert_eq!(
        names,
        [
            "autopilot_proc 0",
            "autopilot_proc 1",
            "autopilot_proc 2",
            "mpc_proc",
            "sim_proc"
        ]
    );
    assert!(last.values().all(|s| s["is_final"] == 1));
    assert_eq!(last["sim_proc"]["cycles"], 2000);
    assert_eq!(report_again(&log, "stack-again.json"), json_of(&report));
}

#[test]
fn a_log_that_is_not_one_exits_2_with_one_line() {
    let not_mcap = scratch("not.mcap");
    std::fs::write(&not_mcap, "not an mcap file").unwrap();
    for path in [not_mcap.to_str().unwrap(), "/no/such/log.mcap"] {
        let out = Command::new(env!("CARGO_BIN_EXE_formation"))
            .args(["report", path])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{path}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(path), "{err}");
    }
    // A log file that cannot be created: before anything flies.
    let out = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args([
            "run",
            "triangle",
            "--inprocess",
            "--log",
            "/no/such/dir/x.mcap",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--log"));
}
