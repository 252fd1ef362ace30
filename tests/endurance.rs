//! What a run that goes on for days needs: the launcher's memory flat however long the flight
//! (its recording streams), and a log that survives the run's end whatever it is: SIGKILL,
//! Ctrl-C, a full disk.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};

mod common;
use common::formation_ok as formation;

fn scratch(name: &str) -> String {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("endurance");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let _ = std::fs::remove_file(&path);
    path.display().to_string()
}

fn json_of(path: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("report written")).unwrap()
}

/// The growth of resident memory after warm-up a long run may show (bytes): the soak's bound.
const FLAT_BYTES: u64 = formation::soak::RSS_GROWTH_LIMIT_BYTES;

#[test]
fn a_lockstep_run_of_ten_times_its_scenario_keeps_the_launcher_memory_flat() {
    // The triangle cut to 30 s, flown for ten times that. The old launcher kept every state:
    // 110 kB a second of flight, 30 MB over these 300 s.
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/triangle.toml"
    ))
    .unwrap();
    assert_eq!(text.matches("duration_s = 240.0").count(), 1);
    let scenario = scratch("triangle_30s.toml");
    std::fs::write(
        &scenario,
        text.replace("duration_s = 240.0", "duration_s = 30.0"),
    )
    .unwrap();
    let report = scratch("ten_times.json");
    formation(&[
        "run",
        &scenario,
        "--clock",
        "lockstep",
        "--duration",
        "300",
        "--quiet",
        "--report",
        &report,
    ]);
    let r = json_of(&report);
    assert_eq!(r["sim_time_s"].as_f64(), Some(300.0));
    let resources = r["resources"].as_array().expect("the stack's resources");
    let launcher = resources
        .iter()
        .find(|x| x["process"] == "launcher")
        .expect("the launcher's own track");
    // Its warm-up is 20 s of the flight recorded: 280 s of the 300 measured, from /proc.
    assert_eq!(launcher["measured_after_warmup"], true, "{launcher}");
    let growth = launcher["rss_growth_bytes"].as_u64().unwrap();
    assert!(
        growth < FLAT_BYTES,
        "the launcher grew {growth} bytes over 280 s of flight: {launcher}"
    );
    assert_eq!(launcher["fds_growth"], 0, "{launcher}");
}

/// Starts `formation run triangle --inprocess` for `duration` s with its log at `log` (and
/// `extra` arguments); returns the child once the log holds `bytes`.
fn in_process_run_writing(
    log: &str,
    duration: &str,
    extra: &[&str],
    bytes: u64,
) -> std::process::Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(["run", "triangle", "--inprocess", "--duration", duration])
        .args(["--log", log])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start formation");
    // Off a terminal the run prints a progress line at every tenth of its flight: by the
    // first the log has been written for a while. Then wait for the size asked.
    let mut progress = BufReader::new(child.stderr.take().expect("piped stderr"));
    let mut line = String::new();
    assert!(progress.read_line(&mut line).unwrap() > 0, "no progress");
    while std::fs::metadata(log).map_or(0, |m| m.len()) < bytes {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before its log held {bytes} bytes"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // The rest of stderr drains on its own thread: the run must not block on a full pipe.
    std::thread::spawn(move || std::io::copy(&mut progress, &mut std::io::sink()));
    child
}

fn signal(child: &std::process::Child, signal: nix::sys::signal::Signal) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), signal)
        .expect("signal the run");
}

/// The trajectory digest of the triangle flown in process for `sim_time_s`.
fn digest_of_a_whole_run(sim_time_s: f64, name: &str) -> String {
    let report = scratch(name);
    formation(&[
        "run",
        "triangle",
        "--inprocess",
        "--duration",
        &format!("{sim_time_s}"),
        "--quiet",
        "--report",
        &report,
    ]);
    json_of(&report)["trajectory_digest"]
        .as_str()
        .unwrap()
        .to_string()
}

#[test]
fn a_sigkilled_run_log_reads_back_up_to_its_cut() {
    let log = scratch("killed.mcap");
    let mut child = in_process_run_writing(&log, "2400", &[], 12 << 20);
    signal(&child, nix::sys::signal::Signal::SIGKILL);
    let status = child.wait().unwrap();
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status),
        Some(9)
    );
    let report = scratch("killed.json");
    let out = formation(&["report", &log, "--report", &report]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("the log is cut off after"), "{stdout}");
    let r = json_of(&report);
    let cut = r["log_cut"].as_str().expect("the cut in the report");
    assert!(cut.contains("s of simulated time"), "{cut}");
    let flown = r["sim_time_s"].as_f64().unwrap();
    assert!(flown > 10.0 && flown < 2400.0, "read back {flown} s");
    // What reads back is the flight itself, to the bit, up to the last whole tick before the
    // cut: the same states as a run that ended there.
    assert_eq!(
        r["trajectory_digest"].as_str().unwrap(),
        digest_of_a_whole_run(flown, "killed_reference.json"),
        "{flown} s read back"
    );
    assert_eq!(r["mpc"]["failures"], 0);
}

#[test]
fn a_ctrl_c_in_process_run_finishes_its_log() {
    let log = scratch("ctrl_c.mcap");
    let report = scratch("ctrl_c.json");
    let mut child = in_process_run_writing(&log, "2400", &["--report", &report], 4 << 20);
    signal(&child, nix::sys::signal::Signal::SIGINT);
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut stdout).unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}: {stdout}");
    assert!(stdout.contains("interrupted by a signal after"), "{stdout}");
    assert!(stdout.contains("log: "), "{stdout}");
    let flown = json_of(&report);
    let again = scratch("ctrl_c_again.json");
    let out = formation(&["report", &log, "--report", &again]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!text.contains("cut off"), "{text}");
    let r = json_of(&again);
    // Whole: every tick flown, the same figures and digest as the run's own report.
    assert!(r["log_cut"].is_null(), "{}", r["log_cut"]);
    let t = r["sim_time_s"].as_f64().unwrap();
    assert!(t > 1.0 && t < 2400.0, "{t}");
    assert_eq!(r["sim_time_s"], flown["sim_time_s"]);
    assert_eq!(r["trajectory_digest"], flown["trajectory_digest"]);
    assert_eq!(r["mpc"]["cycles"], flown["mpc"]["cycles"]);
    assert_eq!(r["formation_error_rms_m"], flown["formation_error_rms_m"]);
}

#[test]
fn a_full_disk_ends_the_log_cleanly_and_the_run_report_is_still_written() {
    // A file-size limit of 2 MiB stands in for a disk that fills: writes past it fail (EFBIG)
    // as they would with ENOSPC; the launcher ignores SIGXFSZ to see the error.
    let log = scratch("full.mcap");
    let report = scratch("full.json");
    let out = Command::new("bash")
        .arg("-c")
        .arg(format!(
            "ulimit -f 2048 && exec {} run triangle --inprocess --duration 60 --quiet \
             --log {log} --report {report}",
            env!("CARGO_BIN_EXE_formation")
        ))
        .output()
        .expect("run bash");
    let stderr = String::from_utf8_lossy(&out.stderr);
    // The run says its log is incomplete, and fails for it, once everything else is written.
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("the log is incomplete"), "{stderr}");
    assert!(stderr.contains("File too large"), "{stderr}");
    assert_eq!(
        stderr.lines().count(),
        1,
        "one line about the log: {stderr}"
    );
    assert_eq!(std::fs::metadata(&log).unwrap().len(), 2048 * 1024);
    // The flight went on to its end, and its report is whole.
    let r = json_of(&report);
    assert_eq!(r["sim_time_s"].as_f64(), Some(60.0));
    assert_eq!(
        r["trajectory_digest"].as_str().unwrap(),
        digest_of_a_whole_run(60.0, "full_reference.json")
    );
    let ended = r["log"]["ended_early"]
        .as_str()
        .expect("the log's end told");
    assert!(ended.contains("File too large"), "{ended}");
    assert!(r["log"]["messages"].as_u64().unwrap() > 1000);
    // What the log holds reads back, cut off where the disk filled.
    let again = scratch("full_again.json");
    formation(&["report", &log, "--report", &again]);
    let back = json_of(&again);
    assert!(back["log_cut"].is_string(), "{}", back["log_cut"]);
    let t = back["sim_time_s"].as_f64().unwrap();
    assert!(t > 1.0 && t < 60.0, "{t}");
    assert_eq!(
        back["trajectory_digest"].as_str().unwrap(),
        digest_of_a_whole_run(t, "full_cut_reference.json")
    );
}
