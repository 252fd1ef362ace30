//! `formation top NAMESPACE --once` on a running lockstep stack: every process with its cycle
//! count, each the count of a heartbeat the run itself logged; and leaving it leaves the run as
//! it was (nothing lost, no file left behind).

use formation::log_codec::{Own, ProtoSchema};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("top");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A row of the snapshot's process table: name, heartbeat, simulated time, cycles. The name
/// is the first column, 20 characters wide.
fn rows(snapshot: &str) -> Vec<(String, u64, f64, u64)> {
    snapshot
        .lines()
        .skip_while(|l| !l.starts_with("process "))
        .skip(1)
        .take_while(|l| !l.starts_with("samples "))
        .map(|l| {
            let (name, rest) = l.split_at(20);
            let fields: Vec<&str> = rest.split_whitespace().collect();
            (
                name.trim().to_string(),
                fields[0].parse().unwrap(),
                fields[1].parse().unwrap(),
                fields[2].parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn top_once_shows_every_process_with_the_cycles_of_a_heartbeat_the_run_logged() {
    let ns = format!("top-once-{}", std::process::id());
    let log = scratch("lockstep.mcap");
    let report = scratch("lockstep.json");
    // Long enough to be under way whatever the machine: it is stopped once top has looked.
    let mut run = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args([
            "run",
            "triangle",
            "--clock",
            "lockstep",
            "--duration",
            "3600",
        ])
        .args(["--quiet", "--namespace", &ns])
        .args([
            "--log",
            log.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(run.stdout.take().unwrap());
    let mut said = String::new();
    while !said.contains("started: ") {
        let mut line = String::new();
        assert!(stdout.read_line(&mut line).unwrap() > 0, "no start: {said}");
        said.push_str(&line);
    }
    // Listed among the user's runs, then looked at.
    let list = Command::new(env!("CARGO_BIN_EXE_formation"))
        .arg("top")
        .output()
        .unwrap();
    assert!(list.status.success());
    assert!(String::from_utf8_lossy(&list.stdout).contains(&ns));
    let top = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(["top", &ns, "--once"])
        .output()
        .unwrap();
    let snapshot = String::from_utf8_lossy(&top.stdout).into_owned();
    assert!(
        top.status.success(),
        "{snapshot}{}",
        String::from_utf8_lossy(&top.stderr)
    );
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(run.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    stdout.read_to_string(&mut said).unwrap();
    assert!(run.wait().unwrap().success(), "{said}");
    println!("{snapshot}");

    // Every heartbeat the run logged, by process and sequence number.
    let bytes = std::fs::read(&log).unwrap();
    let schema = ProtoSchema::own(Own::LoopStats);
    let mut logged: BTreeMap<String, BTreeMap<u64, (f64, u64)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/loops" {
            let v = schema.decode(&m.data).unwrap();
            let stats = &v["stats"];
            logged
                .entry(v["process"].as_str().unwrap().to_string())
                .or_default()
                .insert(
                    stats["stamp"]["seq"].as_u64().unwrap(),
                    (
                        stats["stamp"]["sim_time_ns"].as_u64().unwrap() as f64 * 1e-9,
                        stats["cycles"].as_u64().unwrap(),
                    ),
                );
        }
    }
    let shown = rows(&snapshot);
    let names: Vec<&str> = shown.iter().map(|r| r.0.as_str()).collect();
    assert_eq!(
        names,
        [
            "sim_proc",
            "autopilot_proc 0",
            "autopilot_proc 1",
            "autopilot_proc 2",
            "mpc_proc"
        ],
        "{snapshot}"
    );
    for (name, heartbeat, sim_s, cycles) in &shown {
        let (logged_sim_s, logged_cycles) = logged[name][heartbeat];
        assert_eq!(*cycles, logged_cycles, "{name} heartbeat {heartbeat}");
        assert!((sim_s - logged_sim_s).abs() < 0.005, "{name}: {sim_s} s");
        assert!(*cycles > 0, "{name}: under way");
    }
    // The run went on as without a watcher: nothing lost, nothing of its files left.
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    for (kind, counts) in r["ipc"].as_object().unwrap() {
        assert_eq!(counts["lost"], 0, "{kind}");
    }
    assert_eq!(runtime::ipc::run_files(&ns), Vec::<String>::new());
}

#[test]
fn top_of_a_namespace_with_no_run_exits_2_naming_it() {
    let out = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(["top", "no-such-run-here", "--once"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("no-such-run-here"), "{err}");
}
