//! A run over several hosts, from the world host's side. A [`bridge::deploy::Deployment`]
//! says which host runs what: made for hosts on this machine (`--hosts per-aircraft`: each a
//! network namespace joined by veth links, root needed) or read from a file (`--deploy FILE`:
//! real machines, each started by `formation host NAME --deploy FILE`). Either way the world
//! runs the sim and the launcher, hands every host the run's plan (its processes' command
//! lines and the scenario's text) through its bridge, and learns over zenoh when each host has
//! finished. On this machine the launcher also starts each aircraft host's `formation host` in
//! its namespace, so that both ways run the same host code. Here: the namespaces, the bridges'
//! and hosts' start, readiness and stop, the scheduled link cuts, and what is left to clean.

use bridge::bridge::{BridgeEvent, BridgeStats};
use bridge::deploy::{Deployment, Host, Part};
use bridge::netns::{self, Namespaces, NetError};
use runtime::process::now;
use shared::MonoTime;
use shared::samples::LoopKind;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The zenoh port every host listens on over namespaces (each host has an address of its own).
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

/// Where the hosts are.
#[derive(Debug, Clone, PartialEq)]
pub enum Placement {
    /// Each aircraft on a network namespace of this machine (root only).
    PerAircraft,
    /// On the machines a deployment file names; this process is its world host.
    Deploy(Deployment),
}

/// How a run is spread over hosts.
#[derive(Debug, Clone, PartialEq)]
pub struct HostsSpec {
    /// Where the hosts are.
    pub placement: Placement,
    /// Links to take down and up during the run (namespaces only).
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
    /// Its bridge's counts (`None` if it ended without saying).
    pub stats: Option<BridgeStats>,
}

/// A host that has said it finished: its exit code (0: every process ended well) and counts.
#[derive(Debug, Clone)]
pub(super) struct Finished {
    pub(super) host: String,
    pub(super) code: i32,
    pub(super) stats: Option<BridgeStats>,
}

/// The hosts that have finished, as the world's bridge heard them.
pub(super) type FinishedHosts = Arc<Mutex<Vec<Finished>>>;

/// What the placeholders in a plan's command lines stand for on each host: the scenario file
/// it was given and its own iceoryx2 namespace.
pub const PLAN_SCENARIO: &str = "{scenario}";
/// See [`PLAN_SCENARIO`].
pub const PLAN_NAMESPACE: &str = "{namespace}";

/// What the world hands every host before the run: the scenario's text and, for each process
/// not on the world, its host and command line (with [`PLAN_SCENARIO`] and
/// [`PLAN_NAMESPACE`] where the host's own go).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunPlan {
    /// The world's version of this program: a host of another version refuses the plan (the
    /// samples' layouts may differ).
    pub version: String,
    /// The world's deployment (as [`Deployment::to_toml`] writes it): a host given another
    /// file refuses the plan.
    pub deployment: String,
    /// The scenario file's name (its last path component).
    pub scenario_file: String,
    /// Its text.
    pub scenario_text: String,
    /// Every process to start on a host other than the world.
    pub processes: Vec<RemoteProcess>,
}

/// One process a host starts.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RemoteProcess {
    /// The host.
    pub host: String,
    /// Its name in the run's tables (`mpc_proc 1`).
    pub name: String,
    /// argv[0]: `autopilot_proc` or `mpc_proc`.
    pub argv0: String,
    /// Its arguments.
    pub args: Vec<String>,
}

/// The part of the run a process of `kind`, aircraft `instance`, is.
pub fn part_of(kind: LoopKind, instance: u32) -> Part {
    match kind {
        LoopKind::Sim => Part::Sim,
        LoopKind::Autopilot => Part::Autopilot(instance),
        LoopKind::Mpc => Part::Mpc(instance),
    }
}

/// The command line of host `host`'s bridge in `deployment`, on iceoryx2 run `namespace`.
pub fn bridge_args(deployment: &Deployment, host: &Host, namespace: &str) -> Vec<String> {
    let peers = deployment.peers_of(&host.name);
    let list = |f: &dyn Fn(&Host) -> String| peers.iter().map(|p| f(p)).collect::<Vec<_>>();
    let mut args = vec![
        "--run".to_string(),
        deployment.run.clone(),
        "--host".into(),
        host.name.clone(),
        "--namespace".into(),
        namespace.to_string(),
        "--vehicles".into(),
        deployment.vehicles().to_string(),
        "--listen".into(),
        host.endpoint.text.clone(),
        "--connect".into(),
        list(&|p| p.endpoint.text.clone()).join(","),
        "--peers".into(),
        list(&|p| p.name.clone()).join(","),
        "--timeout".into(),
        format!("{}", deployment.wait_s),
        "--clocks".into(),
        match deployment.clocks {
            bridge::bridge::Clocks::Shared => "shared".into(),
            bridge::bridge::Clocks::Own => "own".into(),
        },
        "--world".into(),
        deployment.world().name.clone(),
        "--aircraft-hosts".into(),
        deployment.aircraft_hosts().join(","),
    ];
    let aircraft: Vec<String> = host.aircraft().iter().map(u32::to_string).collect();
    if !aircraft.is_empty() {
        args.extend(["--aircraft".into(), aircraft.join(",")]);
    }
    args
}

/// A bridge_proc child: its stdin (to say the host finished), the events it prints, the
/// peers' ends it has heard of, and its last counts.
pub(super) struct BridgeChild {
    host: String,
    child: Child,
    stdin: Option<ChildStdin>,
    events: mpsc::Receiver<BridgeEvent>,
    stats: Arc<Mutex<Option<BridgeStats>>>,
}

impl BridgeChild {
    /// Starts `exe` as bridge_proc with `args` (in network namespace `netns`, if any); the
    /// peers' ends it hears of go into `finished`.
    pub(super) fn spawn(
        exe: &std::path::Path,
        host: &str,
        args: &[String],
        netns: Option<Arc<std::fs::File>>,
        finished: FinishedHosts,
    ) -> Result<Self, String> {
        let mut cmd = Command::new(exe);
        // A process group of its own: a Ctrl-C at the terminal reaches its parent, which stops
        // the run through it, and not the bridge that must carry the stop.
        cmd.arg0("bridge_proc")
            .args(args)
            .process_group(0)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped());
        if let Some(ns) = netns {
            // SAFETY: between fork and exec the child only makes the setns system call.
            unsafe {
                cmd.pre_exec(move || netns::enter(&ns));
            }
        }
        let mut child = cmd
            .spawn()
            .map_err(|e| format!("cannot start the bridge of host {host}: {e}"))?;
        let (tx, events) = mpsc::channel();
        let stats = Arc::new(Mutex::new(None));
        if let Some(out) = child.stdout.take() {
            let stats = Arc::clone(&stats);
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    match bridge::process::parse_event(&line) {
                        Some(BridgeEvent::PeerFinished { host, code, stats }) => {
                            if let Ok(mut f) = finished.lock() {
                                f.push(Finished { host, code, stats });
                            }
                        }
                        Some(event) => {
                            let _ = tx.send(event);
                        }
                        None => {
                            if let (Ok(s), Ok(mut slot)) =
                                (serde_json::from_str::<BridgeStats>(&line), stats.lock())
                            {
                                *slot = Some(s);
                            }
                        }
                    }
                }
            });
        }
        Ok(Self {
            host: host.to_string(),
            stdin: child.stdin.take(),
            child,
            events,
            stats,
        })
    }

    /// Waits up to `timeout_s` for `ready`, calling `check` meanwhile (an error from it, or
    /// the bridge's exit, ends the wait); returns the plan if the bridge printed one.
    pub(super) fn wait_ready(
        &mut self,
        timeout_s: f64,
        check: &mut dyn FnMut() -> Result<(), String>,
    ) -> Result<Option<String>, String> {
        let deadline = std::time::Instant::now() + Duration::from_secs_f64(timeout_s);
        let mut plan = None;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match self
                .events
                .recv_timeout(left.min(Duration::from_millis(100)))
            {
                Ok(BridgeEvent::Ready) => return Ok(plan),
                Ok(BridgeEvent::Plan(p)) => plan = Some(p),
                Ok(BridgeEvent::PeerFinished { .. }) => {}
                Err(mpsc::RecvTimeoutError::Timeout) if !left.is_zero() => {
                    if let Ok(Some(status)) = self.child.try_wait() {
                        return Err(format!(
                            "the bridge of host {} exited with {status} (see its message above)",
                            self.host
                        ));
                    }
                    check()?;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(format!(
                        "the bridge of host {} ended before it was ready (see its message above)",
                        self.host
                    ));
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    return Err(format!(
                        "the bridge of host {} did not become ready within {timeout_s} s",
                        self.host
                    ));
                }
            }
        }
    }

    /// Whether the bridge has exited.
    pub(super) fn exited(&mut self) -> bool {
        !matches!(self.child.try_wait(), Ok(None))
    }

    /// Tells the bridge this host's processes have ended with `code`: it says so to its peers
    /// for a second, then exits.
    pub(super) fn finish(&mut self, code: i32) {
        if let Some(stdin) = &mut self.stdin {
            let _ = writeln!(stdin, "finished {code}");
            let _ = stdin.flush();
        }
    }

    /// Waits up to `grace` for the bridge to exit (after SIGTERM if `terminate`), killing it
    /// after; returns its counts.
    pub(super) fn stop(&mut self, terminate: bool, grace: Duration) -> Option<BridgeStats> {
        if terminate {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(self.child.id() as i32),
                nix::sys::signal::Signal::SIGTERM,
            );
        }
        let began = std::time::Instant::now();
        while began.elapsed() < grace && !self.exited() {
            std::thread::sleep(Duration::from_millis(10));
        }
        if !self.exited() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
        // Its last line comes before its stdout closes; give the reader a moment to take it.
        let began = std::time::Instant::now();
        while began.elapsed() < Duration::from_secs(1) {
            if let Ok(s) = self.stats.lock()
                && s.is_some()
            {
                return s.clone();
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for BridgeChild {
    fn drop(&mut self) {
        if !self.exited() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// A directory of the launcher's own for the files it hands its children, removed at the end.
pub(super) struct RunDir(pub(super) std::path::PathBuf);

impl RunDir {
    /// Makes `formation-<pid>-<what>` in the temporary directory.
    pub(super) fn create(what: &str) -> Result<Self, String> {
        let dir = std::env::temp_dir().join(format!("formation-{}-{what}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|e| format!("cannot make {}: {e}", dir.display()))?;
        Ok(Self(dir))
    }

    /// Writes `text` to `name` in it.
    pub(super) fn write(&self, name: &str, text: &str) -> Result<std::path::PathBuf, String> {
        let path = self.0.join(name);
        std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        Ok(path)
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The hosts of a run, from the world's side: the deployment, on this machine the namespaces
/// and the aircraft hosts' `formation host` processes, and the world's bridge.
pub struct Hosts {
    pub(super) deployment: Deployment,
    namespaces: Option<Namespaces>,
    /// The namespaces' files, opened for children to enter, one per host (namespaces only).
    pub(super) netns: Vec<Arc<std::fs::File>>,
    world: Option<BridgeChild>,
    /// On this machine: each aircraft host's `formation host` process.
    host_procs: Vec<(String, Child)>,
    pub(super) finished: FinishedHosts,
    pub(super) cuts: Arc<Mutex<Vec<CutDone>>>,
    dir: Option<RunDir>,
}

impl Hosts {
    /// The hosts of `spec` for a run of `vehicles` aircraft whose iceoryx2 namespace (and, on
    /// this machine, zenoh key prefix) is `run`: on this machine the namespaces are made (root
    /// needed) after removing what crashed runs left.
    pub fn create(
        spec: &HostsSpec,
        run: &str,
        vehicles: usize,
        wait_s: f64,
    ) -> Result<Self, NetError> {
        let (deployment, namespaces, netns) = match &spec.placement {
            Placement::Deploy(d) => (d.clone(), None, Vec::new()),
            Placement::PerAircraft => {
                netns::check_root()?;
                for gone in netns::remove_stale() {
                    eprintln!("formation: removed {gone}, left by a run that is gone");
                }
                let names: Vec<String> = (0..=vehicles).map(bridge::deploy::host_name).collect();
                let namespaces = Namespaces::create(std::process::id(), &names)?;
                let netns = namespaces
                    .hosts()
                    .iter()
                    .map(|h| netns::open(&h.ns).map(Arc::new))
                    .collect::<Result<_, _>>()?;
                let addresses: Vec<String> = namespaces
                    .hosts()
                    .iter()
                    .map(|h| h.address.clone())
                    .collect();
                let d = Deployment::per_aircraft(run, &addresses, ZENOH_PORT, wait_s);
                (d, Some(namespaces), netns)
            }
        };
        Ok(Self {
            deployment,
            namespaces,
            netns,
            world: None,
            host_procs: Vec::new(),
            finished: Arc::default(),
            cuts: Arc::new(Mutex::new(Vec::new())),
            dir: None,
        })
    }

    /// The host that runs `part`, if not the world.
    pub(super) fn remote_host_of(&self, part: Part) -> Option<String> {
        self.deployment
            .host_of(part)
            .filter(|h| !h.is_world())
            .map(|h| h.name.clone())
    }

    /// Starts the world's bridge (with `plan`) and, on this machine, every aircraft host's
    /// `formation host`, and waits until the world's bridge has heard from every host (up to
    /// the deployment's wait). `block`: lockstep (puts wait rather than drop).
    pub fn start(
        &mut self,
        exe: &std::path::Path,
        namespace: &str,
        plan: &RunPlan,
        block: bool,
    ) -> Result<(), String> {
        let dir = RunDir::create("hosts")?;
        let plan_json = serde_json::to_string(plan).map_err(|e| format!("the plan: {e}"))?;
        let plan_file = dir.write("plan.json", &plan_json)?;
        let world = self.deployment.world().clone();
        let mut args = bridge_args(&self.deployment, &world, namespace);
        args.extend(["--plan".into(), plan_file.display().to_string()]);
        if block {
            args.push("--block".into());
        }
        self.world = Some(BridgeChild::spawn(
            exe,
            &world.name,
            &args,
            self.netns.first().cloned(),
            Arc::clone(&self.finished),
        )?);
        if self.namespaces.is_some() {
            let deploy_file = dir.write("deploy.toml", &self.deployment.to_toml())?;
            for (k, host) in self.deployment.hosts.iter().enumerate().skip(1) {
                let ns = Arc::clone(&self.netns[k]);
                let mut cmd = Command::new(exe);
                let namespace = host_namespace(&format!("{}{}", std::process::id(), host.name));
                // Its own process group, as on a machine of its own: the launcher stops it.
                cmd.arg0("formation")
                    .args(["host", &host.name, "--namespace", &namespace, "--deploy"])
                    .arg(&deploy_file)
                    .process_group(0)
                    .stdin(Stdio::null())
                    .stdout(Stdio::null());
                // SAFETY: between fork and exec the child only makes the setns system call.
                unsafe {
                    cmd.pre_exec(move || netns::enter(&ns));
                }
                let child = cmd
                    .spawn()
                    .map_err(|e| format!("cannot start host {}: {e}", host.name))?;
                self.host_procs.push((host.name.clone(), child));
            }
        }
        self.dir = Some(dir);
        let wait_s = self.deployment.wait_s + 5.0;
        let host_procs = &mut self.host_procs;
        let world = self.world.as_mut().ok_or("no world bridge")?;
        world.wait_ready(wait_s, &mut || {
            if super::interrupted().load(std::sync::atomic::Ordering::SeqCst) {
                return Err("interrupted while waiting for the hosts".into());
            }
            for (host, child) in host_procs.iter_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    return Err(format!("host {host} exited with {status} before the run"));
                }
            }
            Ok(())
        })?;
        Ok(())
    }

    /// The iceoryx2 namespaces of the aircraft hosts on this machine, for the check that
    /// nothing is left.
    pub(super) fn host_namespaces(&self) -> Vec<String> {
        self.host_procs
            .iter()
            .map(|(host, _)| host_namespace(&format!("{}{host}", std::process::id())))
            .collect()
    }

    /// The aircraft hosts' links a fault plan may cut (namespaces only: none for a deployment
    /// over real machines).
    pub(super) fn links(&self) -> Vec<netns::NetHost> {
        self.namespaces
            .as_ref()
            .and_then(|n| n.hosts().get(1..))
            .map_or_else(Vec::new, <[_]>::to_vec)
    }

    /// Schedules the link cuts of `spec` from the run's start `t0`, each on a thread of its
    /// own (namespaces only: a cut takes a host's veth down).
    pub fn schedule_cuts(&self, spec: &HostsSpec, t0: MonoTime) {
        let Some(namespaces) = &self.namespaces else {
            return;
        };
        for &cut in &spec.cuts {
            let Some(h) = namespaces.hosts().get(cut.aircraft as usize + 1) else {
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

    /// Stops the run's hosts: on this machine waits for each aircraft host to end (it ends
    /// once its processes have, after saying so; SIGTERM after 10 s, which it passes on to
    /// them, SIGKILL 15 s later), then stops the world's bridge; returns what each host's
    /// bridge carried (an aircraft host's as it said when it finished).
    pub fn stop(&mut self) -> Vec<HostTraffic> {
        let began = std::time::Instant::now();
        let running = |c: &mut Child| matches!(c.try_wait(), Ok(None));
        for (wait, signal) in [(10, Some(nix::sys::signal::Signal::SIGTERM)), (25, None)] {
            while began.elapsed() < Duration::from_secs(wait)
                && self.host_procs.iter_mut().any(|(_, c)| running(c))
            {
                std::thread::sleep(Duration::from_millis(10));
            }
            for (_, child) in self.host_procs.iter_mut() {
                if !running(child) {
                    continue;
                }
                match signal {
                    Some(s) => {
                        let _ = nix::sys::signal::kill(
                            nix::unistd::Pid::from_raw(child.id() as i32),
                            s,
                        );
                    }
                    None => {
                        let _ = child.kill();
                    }
                }
            }
        }
        for (_, child) in &mut self.host_procs {
            let _ = child.wait();
        }
        let world = self
            .world
            .as_mut()
            .and_then(|w| w.stop(true, Duration::from_secs(5)));
        let finished = self.finished.lock().map(|f| f.clone()).unwrap_or_default();
        self.deployment
            .hosts
            .iter()
            .enumerate()
            .map(|(k, h)| HostTraffic {
                host: h.name.clone(),
                stats: if k == 0 {
                    world.clone()
                } else {
                    finished
                        .iter()
                        .find(|f| f.host == h.name)
                        .and_then(|f| f.stats.clone())
                },
            })
            .collect()
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for (_, child) in &mut self.host_procs {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The iceoryx2 namespace of a host's processes, `fh<id>`: a `formation host`'s own pid, or on
/// this machine the launcher's pid and the host's name. Short, because iceoryx2's socket paths
/// must stay under the 108 bytes of a Unix socket address.
pub fn host_namespace(id: &str) -> String {
    format!("fh{id}")
}
