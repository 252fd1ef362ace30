//! The multi-process stack: in lockstep the same trajectory as the in-process run, bit for bit;
//! in realtime a complete recording; and after every run (finished or stopped by a signal)
//! nothing left behind: no process, no iceoryx2 file.

use std::process::Command;

/// Runs `formation run triangle` with `args` for 60 s of simulated time; returns the launcher's
/// pid, its output, and its report.
fn fly(args: &[&str], report: &str) -> (u32, std::process::Output, serde_json::Value) {
    fly_for("60", args, report)
}

/// [`fly`] for `duration_s` of simulated time.
fn fly_for(
    duration_s: &str,
    args: &[&str],
    report: &str,
) -> (u32, std::process::Output, serde_json::Value) {
    fly_scenario("triangle", duration_s, args, report)
}

/// `formation run SCENARIO --duration DURATION_S --report REPORT ARGS...`.
fn fly_scenario(
    scenario: &str,
    duration_s: &str,
    args: &[&str],
    report: &str,
) -> (u32, std::process::Output, serde_json::Value) {
    // A report left by an earlier run must not stand in for this one's.
    let _ = std::fs::remove_file(report);
    let child = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args([
            "run",
            scenario,
            "--duration",
            duration_s,
            "--report",
            report,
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
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    (pid, out, report)
}

fn scratch(name: &str) -> String {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("stack");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name).display().to_string()
}

/// Every file of the runs a launcher with this pid made (its namespaces start with
/// `formation_<pid>_`), in /dev/shm, /tmp/iceoryx2 and the user's run directory.
fn leftovers(launcher_pid: u32) -> Vec<String> {
    files_starting_with(&format!("formation_{launcher_pid}_"))
}

/// Every entry of /dev/shm, /tmp/iceoryx2 and the user's run directory whose name starts with `prefix`.
fn files_starting_with(prefix: &str) -> Vec<String> {
    [
        "/dev/shm".to_string(),
        "/tmp/iceoryx2".to_string(),
        runtime::ipc::runs_dir(),
    ]
    .iter()
    .flat_map(|d| std::fs::read_dir(d).into_iter().flatten().flatten())
    .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
    .map(|e| e.path().display().to_string())
    .collect()
}

/// Live processes whose command line names one of this launcher's namespaces.
fn orphans(launcher_pid: u32) -> Vec<String> {
    let needle = format!("formation_{launcher_pid}_");
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains(&needle))
        .collect()
}

/// No loop's steady state calls the system heap (the MPC with the default stage solver: its
/// inputs, plans and output are written in place); iceoryx2's per-sample block comes from the
/// fixed pool, armed at the steady state, so what the first cycles build and keep (the MPC's
/// QP) stays out of it and every loop keeps it nearly empty.
fn assert_allocation_free(report: &serde_json::Value, what: &str) {
    for kind in ["sim", "autopilot", "mpc"] {
        for l in report["loops"][kind].as_array().unwrap() {
            assert_eq!(l["steady_state_allocations"], 0, "{what}: {l}");
            // The pool did serve (one block per sample sent), and never held more than a few.
            assert!(
                l["steady_state_pool_blocks"].as_u64().unwrap() > 0,
                "{what}: {l}"
            );
            assert!(
                l["pool_high_water_blocks"].as_u64().unwrap() <= 16,
                "{what}: {l}"
            );
        }
    }
}

/// The triangle, decentralized, over a link model of 200 ms (plus up to 20 ms of jitter) and
/// 10 % loss, as a scenario file.
fn triangle_over_links(name: &str) -> String {
    let text = include_str!("../scenarios/triangle.toml")
        .replace("mode = \"centralized\"", "mode = \"decentralized\"");
    assert!(text.contains("mode = \"decentralized\""));
    let path = scratch(name);
    std::fs::write(
        &path,
        format!("{text}\n[links]\nseed = 11\nlatency_s = 0.2\njitter_s = 0.02\nloss = 0.1\n"),
    )
    .unwrap();
    path
}

#[test]
fn lockstep_processes_over_a_link_model_fly_the_in_process_trajectory() {
    let scenario = triangle_over_links("triangle-links.toml");
    let (_, out, reference) = fly_scenario(
        &scenario,
        "60",
        &["--inprocess"],
        &scratch("inprocess-links.json"),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The model did act: every link dropped some plans and delayed the rest.
    let links = reference["links"].as_array().expect("a links report");
    assert_eq!(links.len(), 6);
    for l in links {
        // 600 cycles in 60 s; the last one's plans would arrive after the run.
        assert_eq!(l["sent"], 599, "{l}");
        assert!(l["dropped_loss"].as_u64().unwrap() > 20, "{l}");
        assert!(l["age_ms"]["p50"].as_f64().unwrap() >= 300.0, "{l}");
    }
    let (_, out, stack) = fly_scenario(
        &scenario,
        "60",
        &["--clock", "lockstep"],
        &scratch("lockstep-links.json"),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let digest = |r: &serde_json::Value| r["trajectory_digest"].as_str().map(str::to_string);
    assert!(digest(&reference).is_some());
    assert_eq!(
        digest(&stack),
        digest(&reference),
        "lockstep over links differs"
    );
    assert_eq!(stack["collisions"], reference["collisions"]);
    // The launcher keeps the same record of the links and the neighbours from the MPCs' cycle
    // records as the in-process run keeps: counts, plan ages, down spells, neighbours over time.
    assert_eq!(stack["links"], reference["links"]);
    assert_eq!(stack["neighbours"], reference["neighbours"]);
}

#[test]
fn lockstep_processes_fly_the_in_process_trajectory_and_leave_nothing() {
    for mode in ["centralized", "decentralized"] {
        let (_, out, reference) = fly(
            &["--inprocess", "--mode", mode],
            &scratch(&format!("inprocess-{mode}.json")),
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let (pid, out, stack) = fly(
            &["--clock", "lockstep", "--mode", mode],
            &scratch(&format!("lockstep-{mode}.json")),
        );
        assert!(
            out.status.success(),
            "{mode}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let summary = String::from_utf8_lossy(&out.stdout);
        assert!(summary.contains("clock lockstep"), "{summary}");
        assert!(summary.contains("autopilot_proc 2"), "{summary}");
        let digest = |r: &serde_json::Value| r["trajectory_digest"].as_str().map(str::to_string);
        assert!(digest(&reference).is_some());
        assert_eq!(
            digest(&stack),
            digest(&reference),
            "{mode}: lockstep digest differs"
        );
        // The stack's own accounting: every loop reports, every state published was recorded.
        let mpcs = if mode == "centralized" { 1 } else { 3 };
        assert_eq!(stack["loops"]["sim"].as_array().map(Vec::len), Some(1));
        assert_eq!(
            stack["loops"]["autopilot"].as_array().map(Vec::len),
            Some(3)
        );
        assert_eq!(stack["loops"]["mpc"].as_array().map(Vec::len), Some(mpcs));
        assert_eq!(stack["loops"]["sim"][0]["cycles"], 12_000);
        assert_eq!(stack["mpc"]["solves"], 600 * mpcs);
        let states = &stack["ipc"]["vehicle_state"];
        assert_eq!(states["published"], 36_000);
        assert_eq!(states["lost"], 0);
        assert_eq!(states["dropped_invalid"], 0);
        // Every command and plan reaches its consumer and the launcher, none lost: the sim and
        // the launcher take each actuator command, an autopilot and the launcher each guidance.
        let actuators = &stack["ipc"]["actuator_command"];
        assert_eq!(actuators["published"], 36_000);
        assert_eq!(actuators["received"], 2 * 36_000);
        assert_eq!(actuators["lost"], 0);
        let guidance = &stack["ipc"]["guidance_command"];
        assert_eq!(guidance["published"], 1_800);
        assert_eq!(guidance["received"], 2 * 1_800);
        assert_eq!(guidance["lost"], 0);
        assert_eq!(stack["ipc"]["predicted_path"]["lost"], 0);
        assert_allocation_free(&stack, mode);
        // Lockstep waits for every command: none is ever late.
        assert_eq!(stack["loops"]["sim"][0]["late_inputs"], 0, "{mode}");
        for key in ["state_to_actuator", "state_to_guidance"] {
            assert!(
                stack["latency_us"][key]["p99"]
                    .as_f64()
                    .is_some_and(|v| v > 0.0)
            );
        }
        assert_eq!(leftovers(pid), Vec::<String>::new(), "{mode}");
        assert_eq!(orphans(pid), Vec::<String>::new(), "{mode}");
    }
}

/// Every shipped scenario, with the simulated seconds each is flown for here: long enough to
/// reach what the scenario is about where that comes early (the crossing's and the
/// reconfiguration's first events, the first obstacle pass), short enough to keep the suite's time.
const SHIPPED_SPANS: [(&str, &str); 10] = [
    ("triangle", "10"),
    ("navigation", "10"),
    ("windy", "10"),
    ("mixed", "10"),
    ("circuit", "10"),
    ("crossing", "20"),
    ("gusts", "10"),
    ("obstacles", "32"),
    ("reconfigure", "15"),
    ("swarm9", "6"),
];

#[test]
fn lockstep_processes_fly_the_in_process_trajectory_of_every_shipped_scenario() {
    let shipped: Vec<&str> = shared::shipped::SHIPPED.iter().map(|(n, _)| *n).collect();
    let mut covered: Vec<&str> = SHIPPED_SPANS.iter().map(|(n, _)| *n).collect();
    covered.sort_unstable();
    let mut all = shipped.clone();
    all.sort_unstable();
    assert_eq!(covered, all, "every shipped scenario is flown here");
    for (scenario, duration) in SHIPPED_SPANS {
        let spec = shared::shipped::load(scenario).unwrap();
        let vehicles = spec.vehicles.len() as u64;
        let ticks = (duration.parse::<f64>().unwrap() / spec.rates.autopilot_period_s).round();
        for mode in ["centralized", "decentralized"] {
            let what = format!("{scenario} {mode}");
            let (_, out, reference) = fly_scenario(
                scenario,
                duration,
                &["--inprocess", "--mode", mode],
                &scratch(&format!("every-inprocess-{scenario}-{mode}.json")),
            );
            assert!(
                out.status.success(),
                "{what}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let (pid, out, stack) = fly_scenario(
                scenario,
                duration,
                &["--clock", "lockstep", "--mode", mode, "--quiet"],
                &scratch(&format!("every-lockstep-{scenario}-{mode}.json")),
            );
            assert!(
                out.status.success(),
                "{what}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let digest = &reference["trajectory_digest"];
            assert!(digest.is_string(), "{what}");
            assert_eq!(
                &stack["trajectory_digest"], digest,
                "{what}: lockstep digest differs"
            );
            // Every state of every aircraft was published and recorded, none lost.
            let states = &stack["ipc"]["vehicle_state"];
            assert_eq!(states["published"], ticks as u64 * vehicles, "{what}");
            assert_eq!(states["lost"], 0, "{what}");
            assert_eq!(states["dropped_invalid"], 0, "{what}");
            assert_eq!(leftovers(pid), Vec::<String>::new(), "{what}");
        }
    }
}

#[test]
fn sigterm_stops_the_processes_cleanly_and_still_reports() {
    for clock in ["lockstep", "realtime"] {
        sigterm_stops(clock);
    }
}

fn sigterm_stops(clock: &str) {
    let report = scratch(&format!("sigterm-{clock}.json"));
    let _ = std::fs::remove_file(&report);
    // In real time, 20 s: its first progress line (at 2 s) says the flight is under way.
    let duration = if clock == "realtime" { "20" } else { "240" };
    let mut child = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(["run", "triangle", "--clock", clock, "--duration", duration])
        .args(["--report", &report])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start formation");
    let pid = child.id();
    // Wait until the launcher says the run has started (it prints a line), then signal it.
    use std::io::{BufRead, Read};
    let mut lines = std::io::BufReader::new(child.stdout.take().expect("piped stdout"));
    let mut stdout = String::new();
    while !stdout.contains("started: ") {
        let mut line = String::new();
        assert!(
            lines.read_line(&mut line).unwrap() > 0,
            "no start: {stdout}"
        );
        stdout.push_str(&line);
    }
    assert_eq!(orphans(pid).len(), 5, "sim, three autopilots and the MPC");
    let mut progress = std::io::BufReader::new(child.stderr.take().expect("piped stderr"));
    if clock == "realtime" {
        // Flying: the first progress line (off a terminal, one at each tenth of the run).
        let mut line = String::new();
        while !line.starts_with("sim ") {
            line.clear();
            assert!(progress.read_line(&mut line).unwrap() > 0, "no progress");
        }
    }
    // The rest of stderr is read as it comes, on its own thread: the processes share the
    // launcher's stderr, and one that writes more than a pipe holds (an iceoryx2 warning can
    // print a whole port) must not block while stdout is read to its end.
    let stderr = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = progress.read_to_string(&mut text);
        text
    });
    // SAFETY: kill sends a signal to the child we started; it cannot affect this process.
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .expect("the launcher takes SIGTERM");
    lines.read_to_string(&mut stdout).unwrap();
    let status = child.wait().expect("formation exits");
    let stderr = stderr.join().expect("stderr read");
    assert!(status.success(), "{stderr}");
    assert!(stdout.contains("interrupted by a signal"), "{stdout}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).expect("report written")).unwrap();
    let flown = r["sim_time_s"].as_f64().unwrap();
    assert!(
        flown < duration.parse::<f64>().unwrap(),
        "{clock}: flew {flown} s"
    );
    // Every loop stopped with the run: none went on in its fail-safe once the sim had stopped
    // (the MPC did, in real time, until its 240 s were up).
    for kind in ["sim", "autopilot", "mpc"] {
        for l in r["loops"][kind].as_array().unwrap() {
            let cycles = l["failsafe_cycles"].as_u64().unwrap();
            assert!(
                cycles <= 2,
                "{clock}: {} {cycles} fail-safe cycles",
                l["process"]
            );
        }
    }
    assert_eq!(leftovers(pid), Vec::<String>::new());
    assert_eq!(orphans(pid), Vec::<String>::new());
}

#[test]
fn one_autopilot_process_for_every_aircraft_flies_the_same_lockstep_trajectory() {
    let (_, out, reference) = fly_for("20", &["--inprocess"], &scratch("one-ref.json"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (pid, out, stack) = fly_for(
        "20",
        &["--clock", "lockstep", "--autopilots", "one-process"],
        &scratch("one-process.json"),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(summary.contains("autopilot_proc 0,1,2"), "{summary}");
    assert_eq!(
        stack["trajectory_digest"], reference["trajectory_digest"],
        "one autopilot process: lockstep digest differs"
    );
    // One loop answers all three aircraft: 4000 cycles, 12000 commands, none lost.
    let autopilots = stack["loops"]["autopilot"].as_array().unwrap();
    assert_eq!(autopilots.len(), 1);
    assert_eq!(autopilots[0]["cycles"], 4_000);
    assert_eq!(stack["ipc"]["actuator_command"]["published"], 12_000);
    assert_eq!(stack["ipc"]["actuator_command"]["lost"], 0);
    assert_allocation_free(&stack, "one process");
    assert_eq!(leftovers(pid), Vec::<String>::new());
    assert_eq!(orphans(pid), Vec::<String>::new());
}

#[test]
fn a_polled_realtime_run_records_every_tick_and_reports_its_polling() {
    // What must hold on any machine: the run completes with every tick recorded, nothing lost,
    // no heap call in the 200 Hz loops, and the polling loops account for their polling (the
    // sim spins to each release, the autopilots' process polls for its states); the MPC never
    // polls.
    let report = scratch("polled.json");
    let (pid, out, r) = fly_for(
        "3",
        &[
            "--clock",
            "realtime",
            "--wake",
            "poll",
            "--autopilots",
            "one-process",
        ],
        &report,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!((r["sim_time_s"].as_f64().unwrap() - 3.0).abs() < 1e-9);
    assert_eq!(r["loops"]["sim"][0]["cycles"], 600);
    assert_allocation_free(&r, "polled");
    for kind in ["sim", "autopilot"] {
        let l = &r["loops"][kind][0];
        let share = l["poll_core_share"].as_f64().unwrap();
        assert!(share > 0.0 && share < 1.0, "{kind}: {l}");
        assert!(l["poll_us"]["p50"].as_f64().unwrap() > 0.0, "{kind}: {l}");
        assert!(l["wake_us"]["max"].as_f64().unwrap() > 0.0, "{kind}: {l}");
    }
    assert_eq!(r["loops"]["mpc"][0]["poll_core_share"], 0.0);
    for kind in ["vehicle_state", "actuator_command", "guidance_command"] {
        assert_eq!(r["ipc"][kind]["lost"], 0, "{kind}: {}", r["ipc"][kind]);
    }
    assert_eq!(leftovers(pid), Vec::<String>::new());
    assert_eq!(orphans(pid), Vec::<String>::new());
}

#[test]
fn a_short_realtime_run_records_every_tick_and_leaves_nothing() {
    // Realtime figures depend on the machine; this asserts only what must hold on any: the run
    // completes, every tick is recorded, every loop reports, nothing is left behind.
    let report = scratch("realtime.json");
    let (pid, out, r) = fly_for("3", &["--clock", "realtime"], &report);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    for name in [
        "sim_proc",
        "autopilot_proc 0",
        "autopilot_proc 2",
        "mpc_proc",
    ] {
        assert!(
            stdout.contains(name),
            "{name} missing from the loop table: {stdout}"
        );
    }
    assert_eq!(r["clock"], "realtime");
    assert!((r["sim_time_s"].as_f64().unwrap() - 3.0).abs() < 1e-9);
    assert_allocation_free(&r, "realtime");
    // A command's own sequence counts its samples: a state an autopilot skipped (it answers the
    // newest) is not a lost command, so the transport loses none.
    for kind in ["actuator_command", "guidance_command"] {
        assert_eq!(r["ipc"][kind]["lost"], 0, "{kind}: {}", r["ipc"][kind]);
        assert_eq!(r["ipc"][kind]["dropped_invalid"], 0, "{kind}");
    }
    assert_eq!(leftovers(pid), Vec::<String>::new());
    assert_eq!(orphans(pid), Vec::<String>::new());
}

#[test]
fn processes_started_by_hand_join_an_attaching_launcher_and_fly_the_same_trajectory() {
    use std::io::BufRead;
    use std::os::unix::process::CommandExt;
    let namespace = format!("attach_test_{}", std::process::id());
    let report = scratch("attach.json");
    let mut launcher = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(["run", "triangle", "--clock", "lockstep", "--duration", "10"])
        .args(["--attach", &namespace, "--report", &report])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start formation");
    // The launcher prints one command line per process it waits for; start each as a user would
    // (the standalone binaries are this executable under their names, as the launcher runs them).
    let mut lines = std::io::BufReader::new(launcher.stdout.take().expect("piped stdout"));
    let mut started = Vec::new();
    let mut out = String::new();
    while started.len() < 5 {
        let mut line = String::new();
        assert!(
            lines.read_line(&mut line).unwrap() > 0,
            "no commands: {out}"
        );
        out.push_str(&line);
        if let Some(command) = line.strip_prefix("  ") {
            let mut words = command.split_whitespace();
            let program = words.next().unwrap().to_string();
            let child = Command::new(env!("CARGO_BIN_EXE_formation"))
                .arg0(&program)
                .args(words)
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("start a process by hand");
            started.push((program, child));
        }
    }
    let names: Vec<&str> = started.iter().map(|(p, _)| p.as_str()).collect();
    assert_eq!(
        names,
        [
            "sim_proc",
            "autopilot_proc",
            "autopilot_proc",
            "autopilot_proc",
            "mpc_proc"
        ]
    );
    std::io::Read::read_to_string(&mut lines, &mut out).unwrap();
    let status = launcher.wait().expect("launcher exits");
    assert!(status.success(), "{out}");
    for (program, child) in started {
        let done = child.wait_with_output().unwrap();
        assert!(
            done.status.success(),
            "{program}: {}",
            String::from_utf8_lossy(&done.stderr)
        );
    }
    let (_, reference_out, reference) =
        fly_for("10", &["--inprocess"], &scratch("attach-inprocess.json"));
    assert!(reference_out.status.success());
    let attached: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(reference["trajectory_digest"].is_string());
    assert_eq!(
        attached["trajectory_digest"],
        reference["trajectory_digest"]
    );
    assert_eq!(
        attached["loops"]["autopilot"].as_array().map(Vec::len),
        Some(3)
    );
    assert_eq!(files_starting_with(&namespace), Vec::<String>::new());
}
