//! What a soak watches besides the flight: every process's resident memory and open file
//! descriptors, sampled from `/proc` (the only IO here), and the growth of each after its
//! warm-up; and the invariants a soak must hold, judged from the run's report (pure).

use crate::faults::FaultLog;
use serde::Serialize;

/// Growth of resident memory after warm-up that a soak tolerates (bytes): the 1 MB.
pub const RSS_GROWTH_LIMIT_BYTES: u64 = 1_000_000;

/// Resident memory (bytes) and open file descriptors of process `pid`, if it is alive.
pub fn sample_process(pid: u32) -> Option<(u64, u64)> {
    let statm = std::fs::read_to_string(format!("/proc/{pid}/statm")).ok()?;
    let resident_pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    let page = nix::unistd::sysconf(nix::unistd::SysconfVar::PAGE_SIZE)
        .ok()
        .flatten()
        .unwrap_or(4096)
        .max(1) as u64;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64;
    Some((resident_pages * page, fds))
}

/// One process incarnation's memory and descriptors over its life.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ResourceTrack {
    baseline: Option<(u64, u64)>,
    last: Option<(u64, u64)>,
    max_rss_bytes: u64,
    max_fds: u64,
}

impl ResourceTrack {
    /// Notes a sample taken `age_s` into the incarnation's life; the first one at or after
    /// `warmup_s` is the baseline.
    pub fn note(&mut self, age_s: f64, warmup_s: f64, rss_bytes: u64, fds: u64) {
        self.last = Some((rss_bytes, fds));
        if age_s < warmup_s {
            return;
        }
        self.baseline.get_or_insert((rss_bytes, fds));
        self.max_rss_bytes = self.max_rss_bytes.max(rss_bytes);
        self.max_fds = self.max_fds.max(fds);
    }

    /// The report of this track, for process `process`.
    pub fn report(&self, process: &str) -> ResourceReport {
        let (rss0, fd0) = self.baseline.unwrap_or((0, 0));
        let (rss_last, fd_last) = self.last.unwrap_or((0, 0));
        ResourceReport {
            process: process.to_string(),
            measured_after_warmup: self.baseline.is_some(),
            rss_baseline_bytes: rss0,
            rss_last_bytes: rss_last,
            rss_growth_bytes: self
                .baseline
                .map_or(0, |_| self.max_rss_bytes.saturating_sub(rss0)),
            fds_baseline: fd0,
            fds_last: fd_last,
            fds_growth: self
                .baseline
                .map_or(0, |_| self.max_fds.saturating_sub(fd0)),
        }
    }
}

/// One process incarnation's memory and descriptors, for the report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct ResourceReport {
    /// The process (its name in the deadline table).
    pub process: String,
    /// It lived past its warm-up (otherwise no growth is measured).
    pub measured_after_warmup: bool,
    /// Resident memory at the end of the warm-up (bytes).
    pub rss_baseline_bytes: u64,
    /// Resident memory when last sampled (bytes).
    pub rss_last_bytes: u64,
    /// The largest resident memory after warm-up minus the baseline (bytes).
    pub rss_growth_bytes: u64,
    /// Open descriptors at the end of the warm-up.
    pub fds_baseline: u64,
    /// Open descriptors when last sampled.
    pub fds_last: u64,
    /// The most open descriptors after warm-up minus the baseline.
    pub fds_growth: u64,
}

impl ResourceReport {
    /// Folds another incarnation's report into this one (the row of a process's oldest
    /// incarnations): measured if either was, and each of memory and descriptors from whichever
    /// grew more.
    pub fn fold_in(&mut self, other: &ResourceReport) {
        if !other.measured_after_warmup {
            return;
        }
        let first = !self.measured_after_warmup;
        self.measured_after_warmup = true;
        if first || other.rss_growth_bytes > self.rss_growth_bytes {
            self.rss_baseline_bytes = other.rss_baseline_bytes;
            self.rss_last_bytes = other.rss_last_bytes;
            self.rss_growth_bytes = other.rss_growth_bytes;
        }
        if first || other.fds_growth > self.fds_growth {
            self.fds_baseline = other.fds_baseline;
            self.fds_last = other.fds_last;
            self.fds_growth = other.fds_growth;
        }
    }
}

/// One invariant of a soak and whether it held.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Invariant {
    /// What must hold.
    pub name: String,
    /// Whether it held.
    pub held: bool,
    /// What was measured.
    pub measured: String,
}

/// The report's `soak` section.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoakReport {
    /// Wall seconds of warm-up before memory and descriptors are watched.
    pub warmup_s: f64,
    /// Faults injected.
    pub faults_injected: usize,
    /// Faults after which the formation re-formed within the limit.
    pub faults_recovered: usize,
    /// Restarts the launcher made.
    pub restarts: usize,
    /// Samples lost outside fault windows (every subscriber's count, the launcher's included).
    pub lost_outside_fault_windows: u64,
    /// Samples lost inside them.
    pub lost_inside_fault_windows: u64,
    /// Deadline misses of every loop, all incarnations.
    pub deadline_misses: u64,
    /// Memory and descriptors per process incarnation (the launcher's last).
    pub resources: Vec<ResourceReport>,
    /// Entries of the run's files left after exit.
    pub files_left_after_exit: Vec<String>,
    /// Every invariant, held or not.
    pub invariants: Vec<Invariant>,
    /// True if every invariant held.
    pub passed: bool,
}

/// What a soak's invariants are judged on.
#[derive(Debug, Clone, PartialEq)]
pub struct SoakFacts<'a> {
    /// Collision events.
    pub collisions: usize,
    /// Samples lost outside fault windows.
    pub lost_outside: u64,
    /// Samples lost inside them.
    pub lost_inside: u64,
    /// Every fault: the newest in full, all tallied.
    pub faults: &'a FaultLog,
    /// Restarts made.
    pub restarts: usize,
    /// Deadline misses, all loops.
    pub deadline_misses: u64,
    /// Resources of every process incarnation; the launcher's is named `launcher`.
    pub resources: Vec<ResourceReport>,
    /// The run's files left after exit.
    pub files_left: Vec<String>,
    /// Warm-up (s).
    pub warmup_s: f64,
    /// The autopilot's bound from an MPC fault to its fail-safe (s): two MPC periods.
    pub guidance_failsafe_bound_s: f64,
}

/// Judges a soak's invariants.
pub fn judge(f: SoakFacts<'_>) -> SoakReport {
    let mut inv = Vec::new();
    let mut check = |name: &str, held: bool, measured: String| {
        inv.push(Invariant {
            name: name.to_string(),
            held,
            measured,
        });
    };
    check(
        "no collision",
        f.collisions == 0,
        format!("{} collisions", f.collisions),
    );
    check(
        "no sample lost outside fault windows",
        f.lost_outside == 0,
        format!(
            "{} lost outside, {} inside fault windows",
            f.lost_outside, f.lost_inside
        ),
    );
    // The launcher included: its recording streams, in memory that does not grow with the run.
    let processes: Vec<&ResourceReport> = f
        .resources
        .iter()
        .filter(|r| r.measured_after_warmup)
        .collect();
    let worst_rss = processes.iter().max_by_key(|r| r.rss_growth_bytes);
    check(
        "resident memory of every process flat after warm-up (growth under 1 MB)",
        processes
            .iter()
            .all(|r| r.rss_growth_bytes < RSS_GROWTH_LIMIT_BYTES),
        match worst_rss {
            Some(r) => format!(
                "largest growth {} kB ({}), {} processes measured",
                r.rss_growth_bytes / 1000,
                r.process,
                processes.len()
            ),
            None => "no process lived past its warm-up".into(),
        },
    );
    let fd_grown: Vec<String> = f
        .resources
        .iter()
        .filter(|r| r.measured_after_warmup && r.fds_growth > 0)
        .map(|r| format!("{} +{}", r.process, r.fds_growth))
        .collect();
    check(
        "no file descriptor leaked (launcher included)",
        fd_grown.is_empty(),
        if fd_grown.is_empty() {
            "no growth after warm-up".into()
        } else {
            fd_grown.join(", ")
        },
    );
    check(
        "no iceoryx2 file left after exit",
        f.files_left.is_empty(),
        format!("{} files left", f.files_left.len()),
    );
    let injected = f.faults.injected() as usize;
    let recovered = f.faults.recovered() as usize;
    let all = f.faults.faults();
    check(
        "every fault recovered: process back, formation re-formed within 15 s",
        recovered as u64 == all,
        format!("{recovered} of {all} faults"),
    );
    let late: Vec<String> = f
        .faults
        .tallies
        .iter()
        .filter(|t| t.target == "mpc_proc")
        .flat_map(|t| {
            t.failsafe
                .iter()
                .filter(|s| s.process == "autopilot_proc")
                .filter(|s| s.entered_max_s > f.guidance_failsafe_bound_s)
                .map(move |s| {
                    format!(
                        "an autopilot at up to {:.3} s after an MPC's {} ({} spells)",
                        s.entered_max_s, t.what, s.spells
                    )
                })
        })
        .collect();
    check(
        "autopilots enter their fail-safe within two MPC periods of an MPC fault",
        late.is_empty(),
        if late.is_empty() {
            "all within the bound".into()
        } else {
            late.join("; ")
        },
    );
    let passed = inv.iter().all(|i| i.held);
    SoakReport {
        warmup_s: f.warmup_s,
        faults_injected: injected,
        faults_recovered: recovered,
        restarts: f.restarts,
        lost_outside_fault_windows: f.lost_outside,
        lost_inside_fault_windows: f.lost_inside,
        deadline_misses: f.deadline_misses,
        resources: f.resources,
        files_left_after_exit: f.files_left,
        invariants: inv,
        passed,
    }
}

/// The soak's verdict, a line per invariant.
pub fn summary(r: &SoakReport) -> String {
    let mut out = format!(
        "soak: {} faults injected, {} recovered, {} restarts; {} samples lost outside fault \
         windows, {} inside; {} deadline misses\n",
        r.faults_injected,
        r.faults_recovered,
        r.restarts,
        r.lost_outside_fault_windows,
        r.lost_inside_fault_windows,
        r.deadline_misses
    );
    for i in &r.invariants {
        out.push_str(&format!(
            "  [{}] {}: {}\n",
            if i.held { "held" } else { "FAILED" },
            i.name,
            i.measured
        ));
    }
    out.push_str(if r.passed {
        "soak passed: every invariant held\n"
    } else {
        "soak FAILED: an invariant did not hold\n"
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faults::{FailSafeSpell, FaultRecord};

    #[test]
    fn growth_counts_from_the_end_of_the_warm_up() {
        let mut t = ResourceTrack::default();
        t.note(1.0, 10.0, 50_000_000, 40); // warm-up: not counted
        t.note(10.0, 10.0, 8_000_000, 20);
        t.note(20.0, 10.0, 8_400_000, 21);
        t.note(30.0, 10.0, 8_200_000, 20);
        let r = t.report("mpc_proc");
        assert!(r.measured_after_warmup);
        assert_eq!((r.rss_growth_bytes, r.fds_growth), (400_000, 1));
        assert_eq!((r.rss_last_bytes, r.fds_last), (8_200_000, 20));
        assert!(!ResourceTrack::default().report("x").measured_after_warmup);
    }

    fn fault(process: &str, recovered: Option<f64>, failsafe_after: f64) -> FaultRecord {
        FaultRecord {
            what: "injected kill".into(),
            process: process.into(),
            at_s: 30.0,
            detection: None,
            detected_after_s: Some(0.001),
            rejoined_after_s: Some(0.2),
            failsafe: vec![FailSafeSpell {
                process: "autopilot_proc 1".into(),
                entered_after_s: failsafe_after,
                duration_s: 0.3,
            }],
            recovered_after_s: recovered,
        }
    }

    #[test]
    fn a_soak_passes_only_if_every_invariant_held() {
        let resource = |p: &str, growth: u64, fds: u64| ResourceReport {
            process: p.into(),
            measured_after_warmup: true,
            rss_baseline_bytes: 1,
            rss_last_bytes: 1,
            rss_growth_bytes: growth,
            fds_baseline: 1,
            fds_last: 1,
            fds_growth: fds,
        };
        let faults = FaultLog::from_records(vec![fault("mpc_proc", Some(3.0), 0.15)]);
        let good = || SoakFacts {
            collisions: 0,
            lost_outside: 0,
            lost_inside: 12,
            faults: &faults,
            restarts: 1,
            deadline_misses: 4,
            resources: vec![
                resource("sim_proc", 10_000, 0),
                resource("launcher", 200_000, 0),
            ],
            files_left: vec![],
            warmup_s: 20.0,
            guidance_failsafe_bound_s: 0.2,
        };
        let r = judge(good());
        assert!(r.passed, "{:?}", r.invariants);
        assert_eq!((r.faults_injected, r.faults_recovered), (1, 1));
        let fails = |f: SoakFacts<'_>| !judge(f).passed;
        assert!(fails(SoakFacts {
            collisions: 1,
            ..good()
        }));
        assert!(fails(SoakFacts {
            lost_outside: 1,
            ..good()
        }));
        assert!(fails(SoakFacts {
            resources: vec![resource("autopilot_proc 0", 1_000_000, 0)],
            ..good()
        }));
        assert!(fails(SoakFacts {
            resources: vec![resource("launcher", 0, 2)],
            ..good()
        }));
        // The launcher is held to the same bound as every process.
        assert!(fails(SoakFacts {
            resources: vec![resource("launcher", 1_000_000, 0)],
            ..good()
        }));
        assert!(fails(SoakFacts {
            files_left: vec!["/dev/shm/x".into()],
            ..good()
        }));
        let slow = FaultLog::from_records(vec![fault("mpc_proc", Some(16.0), 0.15)]);
        assert!(fails(SoakFacts {
            faults: &slow,
            ..good()
        }));
        let never = FaultLog::from_records(vec![fault("mpc_proc", None, 0.15)]);
        assert!(fails(SoakFacts {
            faults: &never,
            ..good()
        }));
        let late = FaultLog::from_records(vec![fault("mpc_proc", Some(3.0), 0.25)]);
        assert!(fails(SoakFacts {
            faults: &late,
            ..good()
        }));
    }
}
