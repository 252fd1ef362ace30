//! `formation host NAME --deploy FILE`: one aircraft host's part of a run over several hosts.
//! It checks the deployment and that this machine can listen on the host's endpoint, starts
//! the host's bridge (which waits for every other host and takes the world's plan), starts the
//! processes the plan puts here on an iceoryx2 run of its own, waits for them to end (the
//! world's launcher releases and stops them over zenoh), tells the world how they ended, and
//! cleans up. The launcher runs the same on this machine for `--hosts per-aircraft`, each in
//! its host's namespace.

use super::hosts::{BridgeChild, PLAN_NAMESPACE, PLAN_SCENARIO, RunDir, RunPlan};
use bridge::bridge::{BridgeStats, FINISHED_HELLOS, HELLO_EVERY};
use bridge::deploy::{DeployError, Deployment};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use thiserror::Error;

/// How long a host's process has to end after SIGTERM before it is killed.
const KILL_AFTER: Duration = Duration::from_secs(10);

/// The processes a plan may have a host start.
const REMOTE_PROCESSES: [&str; 2] = ["autopilot_proc", "mpc_proc"];

/// Reads the world's `plan` for `host` of deployment `d`: the same version and deployment,
/// only the processes `host` runs; writes the scenario it carries. Returns the plan, the
/// directory holding the scenario, and the scenario's path.
fn take_plan(
    plan: &str,
    d: &Deployment,
    host: &bridge::deploy::Host,
) -> Result<(RunPlan, RunDir, String), String> {
    let plan: RunPlan =
        serde_json::from_str(plan).map_err(|e| format!("the world's plan does not read: {e}"))?;
    let version = env!("CARGO_PKG_VERSION");
    if plan.version != version {
        return Err(format!(
            "the world runs version {} of this program and this host {version}: run one \
             version everywhere",
            plan.version
        ));
    }
    if plan.deployment != d.to_toml() {
        return Err(format!(
            "the world's deployment is not this host's ({}): give every host the same file",
            d.file
        ));
    }
    for p in plan.processes.iter().filter(|p| p.host == host.name) {
        let vehicle = p
            .args
            .iter()
            .position(|a| a == "--vehicle")
            .and_then(|k| p.args.get(k + 1))
            .and_then(|v| v.parse::<u32>().ok());
        let here = vehicle.is_some_and(|v| host.aircraft().contains(&v));
        if !REMOTE_PROCESSES.contains(&p.argv0.as_str()) || !here {
            return Err(format!(
                "the world's plan has host {} run {} ({:?}), which the deployment does not put \
                 here",
                host.name, p.name, p.argv0
            ));
        }
    }
    let dir = RunDir::create(&format!("host-{}", host.name))?;
    let file_name = std::path::Path::new(&plan.scenario_file)
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".toml"))
        .unwrap_or_else(|| "scenario.toml".into());
    let scenario = dir
        .write(&file_name, &plan.scenario_text)?
        .display()
        .to_string();
    Ok((plan, dir, scenario))
}

/// Why a host's part did not run.
#[derive(Debug, Error)]
pub enum HostError {
    /// The deployment, the host or its endpoint is wrong (a user's mistake: exit 2).
    #[error(transparent)]
    Deploy(#[from] DeployError),
    /// The host named is the world: it is started by `formation run`.
    #[error(
        "host {0} runs the sim: it is the world host, started with `formation run SCENARIO \
         --deploy FILE`"
    )]
    IsWorld(String),
    /// Something failed while running.
    #[error("{0}")]
    Failed(String),
}

impl HostError {
    /// Whether it is the user's mistake (exit 2) rather than a failure (exit 1).
    pub fn is_usage(&self) -> bool {
        matches!(self, Self::Deploy(_) | Self::IsWorld(_))
    }
}

/// What a host's part did.
#[derive(Debug)]
pub struct HostOutcome {
    /// 0 if every process ended well.
    pub code: i32,
    /// Its bridge's counts.
    pub stats: Option<BridgeStats>,
    /// The processes it ran, each with how it ended.
    pub processes: Vec<(String, String)>,
}

/// Checks host `name` of deployment file `deploy` before anything starts: the file, the
/// host, and that this machine can listen on its endpoint.
pub fn check_host(name: &str, deploy: &str) -> Result<Deployment, HostError> {
    let d = Deployment::load(deploy)?;
    let host = d.host(name)?;
    if host.is_world() {
        return Err(HostError::IsWorld(name.to_string()));
    }
    host.endpoint.try_bind(name)?;
    Ok(d)
}

/// Runs host `name`'s part of deployment `d` (checked by [`check_host`]), its processes on
/// iceoryx2 run `namespace`.
pub fn run_host(name: &str, d: &Deployment, namespace: &str) -> Result<HostOutcome, HostError> {
    let failed = HostError::Failed;
    let host = d.host(name)?.clone();
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(signal, Arc::clone(&stop));
    }
    let namespace = namespace.to_string();
    let exe = std::env::current_exe().map_err(|e| failed(format!("this program's path: {e}")))?;
    let mut args = super::hosts::bridge_args(d, &host, &namespace);
    args.push("--fetch-plan".into());
    let mut bridge = BridgeChild::spawn(&exe, name, &args, None, Arc::default()).map_err(failed)?;
    runtime::outln!(
        "host {name}: waiting for the other hosts ({}) and the world's plan, up to {} s",
        d.peers_of(name)
            .iter()
            .map(|h| h.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        d.wait_s
    );
    let ready = bridge.wait_ready(d.wait_s + 5.0, &mut || {
        if stop.load(Ordering::Relaxed) {
            Err("interrupted".to_string())
        } else {
            Ok(())
        }
    });
    let prepared = ready.as_ref().map_err(Clone::clone).and_then(|plan| {
        let plan = plan
            .as_deref()
            .ok_or("the bridge became ready without the world's plan")?;
        take_plan(plan, d, &host)
    });
    let (plan, dir, scenario) = match prepared {
        Ok(p) => p,
        Err(e) => {
            // Tell the world (once its bridge carries samples), and leave nothing.
            bridge.finish(1);
            let _ = bridge.stop(ready.is_err(), HELLO_EVERY * (FINISHED_HELLOS + 30));
            let _ = runtime::ipc::remove_run_files(&namespace);
            return Err(failed(e));
        }
    };
    let mut children: Vec<(String, Child)> = Vec::new();
    let mut spawn_error = None;
    for p in plan.processes.iter().filter(|p| p.host == name) {
        let args: Vec<String> = p
            .args
            .iter()
            .map(|a| match a.as_str() {
                PLAN_SCENARIO => scenario.clone(),
                PLAN_NAMESPACE => namespace.clone(),
                _ => a.clone(),
            })
            .collect();
        match Command::new(&exe)
            .arg0(&p.argv0)
            .args(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
        {
            Ok(c) => children.push((p.name.clone(), c)),
            Err(e) => {
                spawn_error = Some(format!("cannot start {}: {e}", p.name));
                break;
            }
        }
    }
    if spawn_error.is_none() {
        runtime::outln!(
            "host {name}: started {} on iceoryx2 namespace {namespace}",
            children
                .iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    // Until every process has ended: they end when the world releases them, or on their own
    // time-outs if the world is gone. A signal here is passed on to them (SIGTERM, and SIGKILL
    // to what is still there KILL_AFTER later).
    let mut ended: Vec<Option<std::process::ExitStatus>> = vec![None; children.len()];
    let mut signalled: Option<std::time::Instant> = None;
    while ended.iter().any(Option::is_none) {
        for ((_, c), e) in children.iter_mut().zip(&mut ended) {
            if e.is_none() {
                *e = c.try_wait().ok().flatten();
            }
        }
        let bridge_gone = bridge.exited();
        if (stop.load(Ordering::Relaxed) || bridge_gone || spawn_error.is_some())
            && signalled.is_none()
        {
            for (_, c) in &children {
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(c.id() as i32),
                    nix::sys::signal::Signal::SIGTERM,
                );
            }
            signalled = Some(std::time::Instant::now());
        }
        if signalled.is_some_and(|at| at.elapsed() > KILL_AFTER) {
            for ((_, c), e) in children.iter_mut().zip(&ended) {
                if e.is_none() {
                    let _ = c.kill();
                }
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let all_well = spawn_error.is_none() && ended.iter().all(|e| e.is_some_and(|s| s.success()));
    let code = i32::from(!all_well);
    bridge.finish(code);
    let stats = bridge.stop(false, HELLO_EVERY * (FINISHED_HELLOS + 30));
    let _ = runtime::ipc::remove_run_files(&namespace);
    drop(dir);
    if let Some(e) = spawn_error {
        return Err(failed(e));
    }
    Ok(HostOutcome {
        code,
        stats,
        processes: children
            .iter()
            .zip(&ended)
            .map(|((n, _), e)| {
                (
                    n.clone(),
                    e.map_or_else(|| "unknown".into(), |s| s.to_string()),
                )
            })
            .collect(),
    })
}
