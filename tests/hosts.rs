//! The formation over several hosts on this machine (`--hosts per-aircraft`): a network
//! namespace for the world and one per aircraft, joined by veth links, the samples between
//! them over zenoh. In lockstep the in-process trajectory, bit for bit, with and without a link
//! model; in realtime for 120 s no collision, the formation held, no MPC deadline missed, no
//! sample lost; a host cut off for 2 s kept clear of and back in formation; after every run
//! nothing left: no process, namespace, veth or iceoryx2 file.
//!
//! Making namespaces needs root. Without it every test here says so on stderr, loudly, and
//! checks only that the run is refused with exit status 2 before anything starts.

use std::process::Command;
use std::sync::{Mutex, MutexGuard};

/// One run over hosts at a time: a lockstep run takes both cores, and a realtime run beside it
/// would measure the contention, not the stack.
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static RUNS: Mutex<()> = Mutex::new(());
    RUNS.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn root() -> bool {
    nix::unistd::geteuid().is_root()
}

/// Without root: says so loudly, and checks the refusal. Returns true if the test may go on.
fn needs_root(test: &str) -> bool {
    if root() {
        return true;
    }
    eprintln!(
        "\n*** {test}: NOT RUN: making network namespaces needs root; this run is uid {}. \
         Checking only that --hosts is refused. ***\n",
        nix::unistd::geteuid()
    );
    let out = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args([
            "run",
            "triangle",
            "--mode",
            "decentralized",
            "--hosts",
            "per-aircraft",
            "--duration",
            "1",
        ])
        .output()
        .expect("start formation");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("needs root"), "{err}");
    false
}

fn scratch(name: &str) -> String {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("hosts");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name).display().to_string()
}

/// The triangle, decentralized, as a scenario file, with `extra` appended.
fn triangle_file(name: &str, extra: &str) -> String {
    let text = include_str!("../scenarios/triangle.toml")
        .replace("mode = \"centralized\"", "mode = \"decentralized\"");
    assert!(text.contains("mode = \"decentralized\""));
    let path = scratch(name);
    std::fs::write(&path, format!("{text}\n{extra}")).unwrap();
    path
}

/// `formation run SCENARIO --duration D --report R ARGS...`: the launcher's pid, its output
/// and its report.
fn fly(
    scenario: &str,
    duration_s: &str,
    args: &[&str],
    report: &str,
) -> (u32, std::process::Output, serde_json::Value) {
    let _ = std::fs::remove_file(report);
    let child = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args([
            "run",
            scenario,
            "--duration",
            duration_s,
            "--report",
            report,
            "-q",
        ])
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start formation");
    let pid = child.id();
    let out = child.wait_with_output().expect("run formation");
    let report = std::fs::read_to_string(report)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    (pid, out, report)
}

/// What a launcher of `pid` may have left: iceoryx2 files of any of its hosts' runs,
/// namespaces, veths and bridges, processes.
fn left_behind(pid: u32) -> Vec<String> {
    let prefixes = [format!("formation_{pid}_"), format!("fh{pid}a")];
    let files = [
        "/dev/shm".to_string(),
        "/tmp/iceoryx2".to_string(),
        runtime::ipc::runs_dir(),
    ]
    .iter()
    .flat_map(|d| std::fs::read_dir(d).into_iter().flatten().flatten())
    .map(|e| e.path().display().to_string())
    .filter(|p| {
        prefixes
            .iter()
            .any(|x| p.rsplit('/').next().unwrap_or("").starts_with(x))
    })
    .collect::<Vec<_>>();
    let procs = std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| prefixes.iter().any(|x| c.contains(x.as_str())))
        .collect::<Vec<_>>();
    files
        .into_iter()
        .chain(procs)
        .chain(bridge::netns::left_behind(pid))
        .collect()
}

fn ok(out: &std::process::Output, what: &str) {
    assert!(
        out.status.success(),
        "{what}: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn digest(r: &serde_json::Value) -> Option<String> {
    r["trajectory_digest"].as_str().map(str::to_string)
}

/// Every bridge reported, carried samples both ways, lost none and dropped none.
fn assert_bridges_clean(report: &serde_json::Value, what: &str) {
    let bridges = report["hosts"]["bridges"].as_array().expect("hosts report");
    assert_eq!(bridges.len(), 4, "{what}");
    for b in bridges {
        let t = &b["traffic"];
        assert!(t["sent"]["samples"].as_u64().unwrap() > 0, "{what}: {b}");
        assert!(t["received"]["bytes"].as_u64().unwrap() > 0, "{what}: {b}");
        assert_eq!(t["lost"], 0, "{what}: {b}");
        assert_eq!(t["dropped_invalid"], 0, "{what}: {b}");
    }
}

#[test]
fn lockstep_over_hosts_flies_the_in_process_trajectory_with_and_without_links() {
    if !needs_root("lockstep_over_hosts") {
        return;
    }
    let _one = one_at_a_time();
    for (name, extra) in [
        ("plain", ""),
        (
            "links",
            "[links]\nseed = 4\nlatency_s = 0.2\njitter_s = 0.02\nloss = 0.1\n",
        ),
    ] {
        let scenario = triangle_file(&format!("hosts-{name}.toml"), extra);
        let (_, out, reference) = fly(
            &scenario,
            "30",
            &["--inprocess"],
            &scratch(&format!("inprocess-{name}.json")),
        );
        ok(&out, name);
        let (pid, out, hosts) = fly(
            &scenario,
            "30",
            &["--clock", "lockstep", "--hosts", "per-aircraft"],
            &scratch(&format!("hosts-{name}.json")),
        );
        ok(&out, name);
        assert!(digest(&reference).is_some());
        assert_eq!(
            digest(&hosts),
            digest(&reference),
            "{name}: the digest moved"
        );
        assert_bridges_clean(&hosts, name);
        assert_eq!(hosts["ipc"]["vehicle_state"]["lost"], 0, "{name}");
        assert!(
            left_behind(pid).is_empty(),
            "{name}: {:?}",
            left_behind(pid)
        );
    }
}

#[test]
fn realtime_over_hosts_keeps_the_formation_for_120_s_and_loses_nothing() {
    if !needs_root("realtime_over_hosts") {
        return;
    }
    let _one = one_at_a_time();
    let (pid, out, r) = fly(
        "triangle",
        "120",
        &["--mode", "decentralized", "--hosts", "per-aircraft"],
        &scratch("realtime.json"),
    );
    ok(&out, "realtime");
    assert_eq!(r["collisions"], 0);
    let rms = r["formation_error_rms_m"].as_f64().unwrap();
    assert!(rms <= 3.0, "formation rms {rms}");
    for m in r["loops"]["mpc"].as_array().unwrap() {
        assert_eq!(m["deadline_misses"], 0, "{m}");
        assert_eq!(m["cycles"], 1200, "{m}");
    }
    for (kind, counts) in r["ipc"].as_object().unwrap() {
        assert_eq!(counts["lost"], 0, "{kind}: {counts}");
        assert_eq!(counts["dropped_invalid"], 0, "{kind}: {counts}");
    }
    assert_bridges_clean(&r, "realtime");
    assert!(
        r["hosts"]["clock"]
            .as_str()
            .unwrap()
            .contains("CLOCK_MONOTONIC"),
        "{}",
        r["hosts"]
    );
    assert!(left_behind(pid).is_empty(), "{:?}", left_behind(pid));
}

#[test]
fn a_host_cut_off_for_2_s_is_kept_clear_of_and_rejoins_within_15_s() {
    if !needs_root("host_cut") {
        return;
    }
    let _one = one_at_a_time();
    let log = scratch("cut.mcap");
    let (pid, out, r) = fly(
        "triangle",
        "50",
        &[
            "--mode",
            "decentralized",
            "--hosts",
            "per-aircraft",
            "--cut",
            "1@20+2",
            "--log",
            &log,
        ],
        &scratch("cut.json"),
    );
    ok(&out, "cut");
    assert_eq!(r["collisions"], 0);
    let d_min = r["d_min_m"].as_f64().unwrap();
    let sep = r["min_separation_m"].as_f64().unwrap();
    assert!(sep >= d_min - 0.5, "separation {sep}");
    let cut = &r["hosts"]["cuts"][0];
    assert_eq!(cut["aircraft"], 1, "{cut}");
    let (down, up) = (
        cut["down_s"].as_f64().unwrap(),
        cut["up_s"].as_f64().unwrap(),
    );
    assert!(
        (down - 20.0).abs() < 0.5 && (up - down - 2.0).abs() < 0.5,
        "{cut}"
    );
    // The cut aircraft's states stopped reaching its host: counted as lost there.
    assert!(r["ipc"]["vehicle_state"]["lost"].as_u64().unwrap() > 0);
    // Back in formation within 15 s of the return: from then on, aircraft 1 within the
    // triangle's bars (rms 3 m, max 10 m) of its slot.
    let contents = formation::runlog::read(std::path::Path::new(&log)).expect("the run's log");
    let scenario = formation::scenario_files::load("triangle").unwrap();
    let dt = contents.recording.sample_period_s;
    let series = formation::metrics::series(&scenario, &contents.recording.states, dt, 1);
    let from = ((up + 15.0) / dt).ceil() as usize;
    let e: Vec<f64> = series.formation_error_m[0][from..].to_vec();
    assert!(e.len() > 1000, "{} samples after the return", e.len());
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    let max = e.iter().cloned().fold(0.0, f64::max);
    assert!(
        rms <= 3.0 && max <= 10.0,
        "aircraft 1 after the return: rms {rms}, max {max}"
    );
    assert!(left_behind(pid).is_empty(), "{:?}", left_behind(pid));
}
