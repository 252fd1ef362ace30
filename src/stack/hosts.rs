//! A run over several hosts on this machine (`--hosts per-aircraft`): a world host (the sim;
//! the launcher records through its iceoryx2 run) and one host per aircraft (its autopilot and
//! its MPC), each a network namespace with its own iceoryx2 run, joined by veth links, with
//! one bridge per host carrying the samples that cross hosts over zenoh
//! (`bridge::bridge`). Here: the namespaces, the bridges' start, readiness and stop, the
//! scheduled link cuts, and what is left to clean.

use bridge::bridge::BridgeStats;
use bridge::netns::{self, Namespaces, NetError};
use runtime::process::now;
use shared::time::MonoTime;
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The zenoh port every host listens on (each host has an address of its own).
pub const ZENOH_PORT: u16 = 7447;

/// Over hosts the sim waits for each command up to four fifths of the period after publishing
/// the states (on one host a fifth): the round trip crosses two bridges and the network twice
/// (about 1 ms at the median here, against 0.1 ms over shared memory).
pub fn actuator_window_us(scenario: &shared::Scenario) -> u64 {
    (scenario.rates.autopilot_period_s * 0.8 * 1e6).round() as u64
}

/// One aircraft host's link taken down at `at_s` after the start, for `for_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkCut {
    /// The aircraft whose host is cut off.
    pub aircraft: u32,
    /// Seconds after the start.
    pub at_s: f64,
    /// Seconds down.
    pub for_s: f64,
}

/// How a run is spread over hosts.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HostsSpec {
    /// Links to take down and up during the run.
    pub cuts: Vec<LinkCut>,
}

/// A cut as it happened (monotonic times).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CutDone {
    /// The cut planned.
    pub cut: LinkCut,
    /// When the link went down and came back.
    pub down: MonoTime,
    /// See `down`.
    pub up: Option<MonoTime>,
}

/// What one host's bridge carried.
#[derive(Debug, Clone)]
pub struct HostTraffic {
    /// The host.
    pub host: String,
    /// Its bridge's counts (`None` if it died without saying).
    pub stats: Option<BridgeStats>,
}

/// The name of host `k` (0: world, k: aircraft k - 1).
pub fn host_name(k: usize) -> String {
    if k == 0 {
        "world".into()
    } else {
        format!("a{}", k - 1)
    }
}

/// The iceoryx2 namespace of host `k` in run `namespace`: the run's own for the world, a short
/// one of the launcher's pid for an aircraft host (iceoryx2's socket paths must stay under the
/// 108 bytes of a Unix socket address).
pub fn host_namespace(namespace: &str, k: usize) -> String {
    if k == 0 {
        namespace.to_string()
    } else {
        format!("fh{}a{}", std::process::id(), k - 1)
    }
}

/// The host of a process of `kind`, aircraft `instance`.
pub fn host_of(kind: shared::samples::LoopKind, instance: u32) -> usize {
    match kind {
        shared::samples::LoopKind::Sim => 0,
        _ => instance as usize + 1,
    }
}

/// The hosts of a run: their namespaces and bridges.
pub struct Hosts {
    pub(super) namespaces: Namespaces,
    /// The namespaces' files, opened for children to enter, one per host.
    pub(super) netns: Vec<Arc<std::fs::File>>,
    bridges: Vec<(String, Child, mpsc::Receiver<String>)>,
    pub(super) cuts: Arc<Mutex<Vec<CutDone>>>,
}

impl Hosts {
    /// Makes the namespaces of a run of `vehicles` aircraft (root needed), after removing what
    /// crashed runs left.
    pub fn create(vehicles: usize) -> Result<Self, NetError> {
        netns::check_root()?;
        for gone in netns::remove_stale() {
            eprintln!("formation: removed {gone}, left by a run that is gone");
        }
        let names: Vec<String> = (0..=vehicles).map(host_name).collect();
        let namespaces = Namespaces::create(std::process::id(), &names)?;
        let netns = namespaces
            .hosts()
            .iter()
            .map(|h| netns::open(&h.ns).map(Arc::new))
            .collect::<Result<_, _>>()?;
        Ok(Self {
            namespaces,
            netns,
            bridges: Vec::new(),
            cuts: Arc::new(Mutex::new(Vec::new())),
        })
    }

    /// Host `k`'s zenoh endpoint.
    fn endpoint(&self, k: usize) -> String {
        format!("tcp/{}:{ZENOH_PORT}", self.namespaces.hosts()[k].address)
    }

    /// Starts every host's bridge in its namespace and waits until each has heard from all
    /// the others (`timeout_s`).
    pub fn start_bridges(
        &mut self,
        exe: &std::path::Path,
        namespace: &str,
        vehicles: usize,
        timeout_s: f64,
        block: bool,
    ) -> Result<(), String> {
        let hosts = vehicles + 1;
        for k in 0..hosts {
            let others: Vec<usize> = (0..hosts).filter(|&o| o != k).collect();
            let list = |f: &dyn Fn(usize) -> String| {
                others.iter().map(|&o| f(o)).collect::<Vec<_>>().join(",")
            };
            let mut args = vec![
                "--run".to_string(),
                namespace.to_string(),
                "--host".into(),
                host_name(k),
                "--namespace".into(),
                host_namespace(namespace, k),
                "--vehicles".into(),
                vehicles.to_string(),
                "--listen".into(),
                self.endpoint(k),
                "--connect".into(),
                list(&|o| self.endpoint(o)),
                "--peers".into(),
                list(&|o| host_name(o)),
                "--timeout".into(),
                format!("{timeout_s}"),
            ];
            if k > 0 {
                args.extend(["--aircraft".into(), (k - 1).to_string()]);
            }
            if block {
                args.push("--block".into());
            }
            let ns = Arc::clone(&self.netns[k]);
            let mut cmd = Command::new(exe);
            cmd.arg0("bridge_proc")
                .args(&args)
                .stdin(Stdio::null())
                .stdout(Stdio::piped());
            // SAFETY: between fork and exec the child only makes the setns system call.
            unsafe {
                cmd.pre_exec(move || netns::enter(&ns));
            }
            let mut child = cmd
                .spawn()
                .map_err(|e| format!("cannot start the bridge of host {}: {e}", host_name(k)))?;
            let (tx, rx) = mpsc::channel();
            if let Some(out) = child.stdout.take() {
                std::thread::spawn(move || {
                    for line in BufReader::new(out).lines().map_while(Result::ok) {
                        if tx.send(line).is_err() {
                            break;
                        }
                    }
                });
            }
            self.bridges.push((host_name(k), child, rx));
        }
        let deadline = std::time::Instant::now() + Duration::from_secs_f64(timeout_s + 5.0);
        for (host, child, rx) in &mut self.bridges {
            loop {
                let left = deadline.saturating_duration_since(std::time::Instant::now());
                match rx.recv_timeout(left.min(Duration::from_millis(100))) {
                    Ok(line) if line == "ready" => break,
                    Ok(_) => {}
                    Err(mpsc::RecvTimeoutError::Timeout) if !left.is_zero() => {
                        if let Ok(Some(status)) = child.try_wait() {
                            return Err(format!("the bridge of host {host} exited with {status}"));
                        }
                    }
                    Err(_) => {
                        return Err(format!("the bridge of host {host} did not become ready"));
                    }
                }
            }
        }
        Ok(())
    }

    /// Schedules the link cuts of `spec` from the run's start `t0`, each on a thread of its
    /// own.
    pub fn schedule_cuts(&self, spec: &HostsSpec, t0: MonoTime) {
        for &cut in &spec.cuts {
            let Some(h) = self.namespaces.hosts().get(cut.aircraft as usize + 1) else {
                continue;
            };
            let veth = h.veth.clone();
            let done = Arc::clone(&self.cuts);
            std::thread::spawn(move || {
                let at = t0.plus((cut.at_s * 1e9) as u64);
                std::thread::sleep(Duration::from_nanos(at.since(now())));
                if let Err(e) = netns::set_veth(&veth, false) {
                    eprintln!("formation: cutting aircraft {}'s host: {e}", cut.aircraft);
                    return;
                }
                let down = now();
                let index = done.lock().map(|mut d| {
                    d.push(CutDone {
                        cut,
                        down,
                        up: None,
                    });
                    d.len() - 1
                });
                std::thread::sleep(Duration::from_secs_f64(cut.for_s));
                if let Err(e) = netns::set_veth(&veth, true) {
                    eprintln!("formation: restoring aircraft {}'s host: {e}", cut.aircraft);
                    return;
                }
                if let (Ok(k), Ok(mut d)) = (index, done.lock()) {
                    d[k].up = Some(now());
                }
            });
        }
    }

    /// Stops every bridge (SIGTERM) and returns what each carried.
    pub fn stop_bridges(&mut self) -> Vec<HostTraffic> {
        let mut traffic = Vec::new();
        for (host, child, rx) in &mut self.bridges {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(child.id() as i32),
                nix::sys::signal::Signal::SIGTERM,
            );
            // Its last line is its counts: read until it has exited (at most 5 s).
            let deadline = std::time::Instant::now() + Duration::from_secs(5);
            let mut stats = None;
            while std::time::Instant::now() < deadline {
                match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok(line) => stats = serde_json::from_str::<BridgeStats>(&line).ok().or(stats),
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    // The pipe closed: the bridge is gone and every line was read.
                    Err(mpsc::RecvTimeoutError::Disconnected) => break,
                }
            }
            if !matches!(child.try_wait(), Ok(Some(_))) {
                let _ = child.kill();
            }
            let _ = child.wait();
            traffic.push(HostTraffic {
                host: host.clone(),
                stats,
            });
        }
        self.bridges.clear();
        traffic
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for (_, child, _) in &mut self.bridges {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
