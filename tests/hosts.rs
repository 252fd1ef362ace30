//! The formation over several hosts on this machine (`--hosts per-aircraft`): a network
//! namespace for the world and one per aircraft, joined by veth links, the samples between
//! them over zenoh. In lockstep the in-process trajectory, bit for bit, with and without a link
//! model; in realtime for 120 s no collision, the formation held, no MPC deadline missed, no
//! sample lost; a host cut off for 2 s kept clear of and back in formation; a soak whose faults
//! are link cuts, each detected, rejoined and re-formed within its bound; after every run
//! nothing left: no process, namespace, veth or iceoryx2 file.
//!
//! A deployment file over namespaces the test makes itself, each host started by its own
//! `formation host NAME --deploy FILE` as on a machine of its own: the in-process trajectory
//! again, and every host ending well. A deployment's mistakes (an unknown host or process, an
//! endpoint this machine cannot listen on) exit 2 with one line before anything starts.
//!
//! Making namespaces needs root. Without it every test here that makes them says so on stderr,
//! loudly, and checks only that the run is refused with exit status 2 before anything starts.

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
    let run = [
        "run",
        scenario,
        "--duration",
        duration_s,
        "--report",
        report,
        "-q",
    ];
    let (pid, out) = formation(&[&run[..], args].concat());
    let report = std::fs::read_to_string(report)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    (pid, out, report)
}

/// `formation ARGS...` to its end: its pid and its output.
fn formation(args: &[&str]) -> (u32, std::process::Output) {
    let child = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start formation");
    let pid = child.id();
    (pid, child.wait_with_output().expect("run formation"))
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
        // Each host's MPC's record of its links and neighbours reached the world's report.
        assert_eq!(hosts["links"], reference["links"], "{name}");
        assert_eq!(hosts["neighbours"], reference["neighbours"], "{name}");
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
    let scenario = formation::scenario_files::load("triangle").unwrap();
    let mut series = formation::metrics::Series::new(&scenario);
    formation::runlog::read_visiting(std::path::Path::new(&log), |t, row| {
        if t >= up + 15.0 {
            series.push(&scenario, row, t);
        }
    })
    .expect("the run's log");
    let e: Vec<f64> = series.formation_error_m[0].clone();
    assert!(e.len() > 1000, "{} samples after the return", e.len());
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    let max = e.iter().cloned().fold(0.0, f64::max);
    assert!(
        rms <= 3.0 && max <= 10.0,
        "aircraft 1 after the return: rms {rms}, max {max}"
    );
    assert!(left_behind(pid).is_empty(), "{:?}", left_behind(pid));
}

#[test]
fn a_soak_over_hosts_cuts_links_and_recovers_from_every_cut() {
    if !needs_root("soak_link_cuts") {
        return;
    }
    let _one = one_at_a_time();
    let report = scratch("soak_links.json");
    let _ = std::fs::remove_file(&report);
    let (pid, out) = formation(&[
        "soak",
        "circuit",
        "--mode",
        "decentralized",
        "--hosts",
        "per-aircraft",
        "--faults",
        "--duration",
        "70",
        "--warmup",
        "10",
        "--fault-gap",
        "6",
        "--report",
        &report,
        "-q",
    ]);
    ok(&out, "soak over hosts with link cuts");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(r["soak"]["passed"], true, "{stdout}");
    assert_eq!(r["collisions"], 0, "{stdout}");
    assert_eq!(r["soak"]["lost_outside_fault_windows"], 0, "{stdout}");
    assert_eq!(r["soak"]["restarts"], 0, "{stdout}");
    let faults = r["faults"].as_array().expect("faults");
    assert!(faults.len() >= 3, "{} faults: {stdout}", faults.len());
    let mut hosts = std::collections::BTreeSet::new();
    for f in faults {
        let what = f["what"].as_str().unwrap();
        let down_s: f64 = what
            .strip_prefix("injected link cut (")
            .and_then(|w| w.strip_suffix(" s down)"))
            .and_then(|d| d.parse().ok())
            .unwrap_or_else(|| panic!("not a link cut: {f}"));
        assert!((0.5..=3.0).contains(&down_s), "{f}");
        hosts.insert(f["process"].as_str().unwrap().to_string());
        // Noticed by the silence of every process behind the link (heartbeats every 0.1 s),
        // back once each was heard after the link came up, re-formed within the limit.
        assert_eq!(f["detection"], "heartbeat", "{f}");
        let detected = f["detected_after_s"].as_f64().unwrap();
        assert!(detected > 0.25 && detected < 0.6, "{f}");
        // How soon after the link's return the backlog flows is TCP's: its retransmission
        // timer, from 0.2 s and doubling while the link was down, fires up to 1.6 s after a
        // return within 3 s.
        let rejoined = f["rejoined_after_s"].as_f64().unwrap();
        assert!(rejoined > down_s - 0.001 && rejoined < down_s + 2.5, "{f}");
        let recovered = f["recovered_after_s"].as_f64().unwrap();
        assert!(recovered >= rejoined && recovered <= 15.0, "{f}");
        // The sim heard no command for the aircraft cut off: its fail-safe held it.
        let spells = f["failsafe"].as_array().unwrap();
        assert!(spells.iter().any(|s| s["process"] == "sim_proc"), "{f}");
    }
    assert!(
        hosts.len() >= 2 && hosts.iter().all(|h| h.starts_with("link a")),
        "{hosts:?}"
    );
    assert!(left_behind(pid).is_empty(), "{:?}", left_behind(pid));
}

#[test]
fn a_soak_s_targets_must_fit_where_it_runs() {
    // Checked before anything starts, root or not.
    for (args, expect) in [
        (
            &["--targets", "link"][..],
            "--targets link cuts an aircraft host's link: it needs --hosts per-aircraft",
        ),
        (
            &["--hosts", "per-aircraft", "--targets", "link,mpc"][..],
            "--targets mpc: over --hosts the launcher restarts no process on another host",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_formation"))
            .args(["soak", "--faults", "--duration", "5"])
            .args(args)
            .output()
            .expect("start formation");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(expect), "{args:?}: {err}");
    }
}

/// A deployment of the triangle's three aircraft, each on a host of its own, at `addresses`
/// (the world's first), written to `name`; `edit` changes its text first.
fn deployment_file(name: &str, addresses: &[&str], edit: &dyn Fn(String) -> String) -> String {
    let mut text = format!("run = \"{}\"\nwait_s = 60\n", name.replace('.', "_"));
    for (k, address) in addresses.iter().enumerate() {
        let (host, runs) = match k {
            0 => ("world".to_string(), "\"sim\"".to_string()),
            k => (
                format!("a{}", k - 1),
                format!("\"autopilot {0}\", \"mpc {0}\"", k - 1),
            ),
        };
        text += &format!(
            "\n[[host]]\nname = \"{host}\"\nendpoint = \"tcp/{address}:7447\"\nruns = [{runs}]\n"
        );
    }
    let path = scratch(name);
    std::fs::write(&path, edit(text)).unwrap();
    path
}

/// `formation ARGS...`: exits 2 with one line on stderr that contains `expect`.
fn refused(args: &[&str], expect: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(args)
        .output()
        .expect("start formation");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
    assert!(err.contains(expect), "{args:?}: {err}");
}

#[test]
fn a_deployment_s_mistakes_exit_2_with_one_line_before_anything_starts() {
    let local = ["127.0.0.1", "127.0.0.2", "127.0.0.3", "127.0.0.4"];
    let good = deployment_file("deploy-good.toml", &local, &|t| t);
    let radar = deployment_file("deploy-radar.toml", &local, &|t| {
        t.replace("\"mpc 1\"", "\"radar 1\"")
    });
    // TEST-NET-1 (RFC 5737) is on no interface of this machine.
    let elsewhere = ["192.0.2.1", "192.0.2.2", "192.0.2.3", "192.0.2.4"];
    let far = deployment_file("deploy-far.toml", &elsewhere, &|t| t);
    let radar_line = format!("{radar}:17: unknown process \"radar 1\"");
    let cases: [(&[&str], &str); 8] = [
        (
            &["host", "a7", "--deploy", &good],
            "no host named a7 (the hosts: world, a0, a1, a2)",
        ),
        (
            &["host", "world", "--deploy", &good],
            "it is the world host",
        ),
        (
            &["host", "a0", "--deploy", "/no/such/deploy.toml"],
            "cannot read deployment file /no/such/deploy.toml",
        ),
        (
            &[
                "run",
                "triangle",
                "--mode",
                "decentralized",
                "--deploy",
                &radar,
            ],
            &radar_line,
        ),
        (
            &["run", "triangle", "--deploy", &good],
            "it needs the decentralized mode",
        ),
        (
            &[
                "run",
                "swarm9",
                "--mode",
                "decentralized",
                "--deploy",
                &good,
            ],
            "it places aircraft 0..2 but the scenario has 9",
        ),
        (
            &["host", "a1", "--deploy", &far],
            "host a1: cannot listen on tcp/192.0.2.3:7447",
        ),
        (
            &[
                "run",
                "triangle",
                "--mode",
                "decentralized",
                "--deploy",
                &far,
            ],
            "host world: cannot listen on tcp/192.0.2.1:7447",
        ),
    ];
    for (args, expect) in cases {
        refused(args, expect);
    }
}

#[test]
fn a_deployment_file_flies_the_in_process_trajectory_with_each_host_started_by_hand() {
    if !needs_root("deployment_file") {
        return;
    }
    let _one = one_at_a_time();
    // Four "machines": namespaces made here, as an operator would have four computers.
    let names: Vec<String> = ["world", "a0", "a1", "a2"].map(String::from).to_vec();
    let net = bridge::netns::Namespaces::create(std::process::id(), &names).expect("namespaces");
    let addresses: Vec<&str> = net.hosts().iter().map(|h| h.address.as_str()).collect();
    let deploy = deployment_file("deploy-netns.toml", &addresses, &|t| t);
    let scenario = triangle_file("deploy-triangle.toml", "");
    let (_, out, reference) = fly(
        &scenario,
        "20",
        &["--inprocess"],
        &scratch("deploy-inprocess.json"),
    );
    ok(&out, "in process");
    let r = fly_deployment(
        &net,
        &names,
        &deploy,
        &scenario,
        "lockstep",
        "deploy-world.json",
    );
    assert!(digest(&reference).is_some());
    assert_eq!(digest(&r), digest(&reference), "the digest moved");
    assert_bridges_clean(&r, "deployment");
    assert!(r["hosts"]["clock"].as_str().unwrap().contains("its own"));
    // In realtime, with each host on a clock of its own as far as the bridges know: every
    // start time and stamp moved by a measured offset. On one machine the true offset is 0,
    // so each estimate must lie within half its shortest round trip.
    let r = fly_deployment(
        &net,
        &names,
        &deploy,
        &scenario,
        "realtime",
        "deploy-rt.json",
    );
    assert_eq!(r["collisions"], 0);
    assert_bridges_clean(&r, "deployment, realtime");
    for b in r["hosts"]["bridges"].as_array().unwrap() {
        for p in b["traffic"]["peers"].as_array().unwrap() {
            let (offset, rtt) = (
                p["offset_us"].as_f64().unwrap(),
                p["rtt_min_us"].as_f64().unwrap(),
            );
            assert!(offset.abs() <= rtt / 2.0 + 1.0, "{b}");
        }
    }
    let mpc_misses: u64 = r["loops"]["mpc"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["deadline_misses"].as_u64().unwrap())
        .sum();
    assert_eq!(mpc_misses, 0, "{}", r["loops"]["mpc"]);
    assert_eq!(r["ipc"]["vehicle_state"]["lost"], 0);
    drop(net);
    assert!(bridge::netns::left_behind(std::process::id()).is_empty());
}

/// Flies `scenario` for 20 s on `clock` from deployment `deploy` over namespaces `net`: each
/// aircraft host by its own `formation host`, in its namespace, started before the world, and
/// the world by `formation run --deploy`. Checks that every host ended well, said what it
/// carried, and left no iceoryx2 file; returns the world's report.
fn fly_deployment(
    net: &bridge::netns::Namespaces,
    names: &[String],
    deploy: &str,
    scenario: &str,
    clock: &str,
    report: &str,
) -> serde_json::Value {
    let hosts: Vec<std::process::Child> = (1..4)
        .map(|k| {
            Command::new("ip")
                .args(["netns", "exec", &net.hosts()[k].ns])
                .arg(env!("CARGO_BIN_EXE_formation"))
                .args(["host", &names[k], "--deploy", deploy])
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("start formation host")
        })
        .collect();
    let report = scratch(report);
    let _ = std::fs::remove_file(&report);
    let world = Command::new("ip")
        .args(["netns", "exec", &net.hosts()[0].ns])
        .arg(env!("CARGO_BIN_EXE_formation"))
        .args([
            "run",
            scenario,
            "--clock",
            clock,
            "--deploy",
            deploy,
            "--duration",
            "20",
            "--report",
            &report,
            "-q",
        ])
        .output()
        .expect("run the world");
    ok(&world, clock);
    let pids: Vec<u32> = hosts.iter().map(|h| h.id()).collect();
    for (k, h) in hosts.into_iter().enumerate() {
        let out = h.wait_with_output().expect("host");
        ok(&out, &names[k + 1]);
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            said.contains("autopilot_proc") && said.contains("mpc_proc"),
            "{said}"
        );
        assert!(said.contains("dropped 0 invalid, 0 lost"), "{said}");
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    // Each bridge measured its round trips to the other three.
    for b in r["hosts"]["bridges"].as_array().unwrap() {
        let peers = b["traffic"]["peers"].as_array().unwrap();
        assert_eq!(peers.len(), 3, "{b}");
        for p in peers {
            assert!(p["round_trips"].as_u64().unwrap() > 0, "{b}");
            assert!(p["rtt_min_us"].as_f64().unwrap() > 0.0, "{b}");
        }
    }
    for pid in pids {
        let ns = formation::stack::host_namespace(&pid.to_string());
        assert!(runtime::ipc::run_files(&ns).is_empty(), "{ns} left files");
    }
    r
}
