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
use formation::log_codec::ProtoSchema;

/// Per topic: (schema name, schema encoding, message encoding, messages), every message
/// decoded by the schema its channel carries (a JSON document checked to be an object); and
/// the messages of `keep` topics, as JSON.
type Topics = BTreeMap<String, (String, String, String, u64)>;

fn read(path: &Path, keep: &[&str]) -> (Topics, BTreeMap<String, Vec<serde_json::Value>>) {
    let bytes = std::fs::read(path).unwrap();
    let mut topics: Topics = BTreeMap::new();
    let mut kept: BTreeMap<String, Vec<serde_json::Value>> = BTreeMap::new();
    let mut decoders: BTreeMap<u16, ProtoSchema> = BTreeMap::new();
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
        let value: serde_json::Value = match schema.encoding.as_str() {
            "jsonschema" => {
                // The schema itself is a JSON Schema of an object, titled with its name.
                let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
                assert_eq!(s["title"], schema.name.as_str());
                assert_eq!(s["type"], "object");
                serde_json::from_slice(&m.data).unwrap()
            }
            "protobuf" => decoders
                .entry(schema.id)
                .or_insert_with(|| {
                    ProtoSchema::from_descriptors(&schema.name, &schema.data).unwrap()
                })
                .decode(&m.data)
                .unwrap(),
            other => panic!("{}: schema encoding {other}", m.channel.topic),
        };
        assert!(value.is_object(), "{}", m.channel.topic);
        if keep.contains(&m.channel.topic.as_str()) {
            kept.entry(m.channel.topic.clone()).or_default().push(value);
        }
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
    // The 3-D view's transforms at 50 Hz.
    assert_eq!(count(&topics, "/tf"), 3 * 1000);
    assert_eq!(count(&topics, "/mpc/cycles"), 200);
    assert_eq!(count(&topics, "/scene"), 40);
    assert_eq!(count(&topics, "/run/info"), 1);
    assert_eq!(count(&topics, "/run/end"), 1);
    // Foxglove's own schemas for the 3-D view and the project's, all protobuf; the two
    // documents JSON.
    for (topic, schema, encoding) in [
        ("/tf", "foxglove.FrameTransform", "protobuf"),
        ("/scene", "foxglove.SceneUpdate", "protobuf"),
        ("/aircraft/0/state", "formation.VehicleState", "protobuf"),
        ("/aircraft/2/plan", "formation.PredictedPath", "protobuf"),
        ("/mpc/cycles", "formation.MpcCycle", "protobuf"),
        ("/run/info", "formation.RunInfo", "json"),
        ("/run/end", "formation.RunEnd", "json"),
    ] {
        let t = &topics[topic];
        let schema_encoding = if encoding == "json" {
            "jsonschema"
        } else {
            encoding
        };
        assert_eq!(
            (t.0.as_str(), t.1.as_str(), t.2.as_str()),
            (schema, schema_encoding, encoding),
            "{topic}"
        );
    }
    // The schemas of Foxglove's messages are the foxglove crate's.
    let bytes = std::fs::read(&log).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    for (name, expected) in [
        (
            "foxglove.FrameTransform",
            <foxglove::messages::FrameTransform as foxglove::Encode>::get_schema(),
        ),
        (
            "foxglove.SceneUpdate",
            <foxglove::messages::SceneUpdate as foxglove::Encode>::get_schema(),
        ),
    ] {
        let s = summary.schemas.values().find(|s| s.name == name).unwrap();
        assert_eq!(s.data, expected.unwrap().data, "{name}");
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

#[test]
fn a_log_of_format_1_still_makes_its_report() {
    // Written by the version before protobuf (every message JSON): a 0.5 s in-process run of
    // `obstacles`, with the report that run made.
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let log = scratch("format1.mcap");
    std::fs::copy(fixtures.join("format1-obstacles-0.5s.mcap"), &log).unwrap();
    let mut expected = json_of(&fixtures.join("format1-obstacles-0.5s.json"));
    // The report names the file it was made from.
    expected["log"]["path"] = log.to_str().unwrap().into();
    assert_eq!(report_again(&log, "format1-again.json"), expected);
}

#[test]
fn a_log_of_a_newer_format_is_refused_with_one_line_naming_its_writer() {
    let path = scratch("format99.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
        let schema = w
            .add_schema("formation.RunInfo", "jsonschema", br#"{"type":"object"}"#)
            .unwrap();
        let channel = w
            .add_channel(schema, "/run/info", "json", &BTreeMap::new())
            .unwrap();
        let (text, file) = formation::scenario_files::load_text("triangle").unwrap();
        let info = serde_json::json!({
            "scenario_text": text, "scenario_file": file, "mode": "centralized",
            "architecture": "leader_follower", "clock": "inprocess", "duration_s": 1.0,
            "log_format": 99, "written_by": "formation 9.9.9"
        });
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 1,
            log_time: 0,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, info.to_string().as_bytes())
            .unwrap();
        w.finish().unwrap();
    }
    let out = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(["report", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("formation 9.9.9") && err.contains("log format 99"),
        "{err}"
    );
}
