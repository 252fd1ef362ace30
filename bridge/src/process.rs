//! `bridge_proc`: one host's bridge as a process. It opens the host's run and its zenoh
//! session, says hello until every peer has, prints `ready` on stdout, carries samples until
//! SIGTERM or SIGINT (or, told `finished CODE` on stdin, until it has said so to its peers),
//! then prints what it carried as one JSON line and exits 0.
//!
//! Its stdin closing (its parent gone) stops it too.
//!
//! Its stdout, one line each: `plan JSON` (fetching: the world's plan), `ready`, `finished
//! HOST CODE JSON` (a peer host has finished, with its bridge's counts), and last the counts.

use crate::bridge::{Bridge, BridgeCommand, BridgeConfig, BridgeError, BridgeEvent, HostRole};
use std::io::Write;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// The command line of `bridge_proc`.
#[derive(Debug, clap::Parser)]
#[command(name = "bridge_proc", version, about = "One host's bridge over zenoh")]
pub struct BridgeCli {
    /// The run's key prefix on zenoh.
    #[arg(long)]
    pub run: String,
    /// This host's name.
    #[arg(long)]
    pub host: String,
    /// The host's iceoryx2 run namespace.
    #[arg(long)]
    pub namespace: String,
    /// Aircraft in the run.
    #[arg(long)]
    pub vehicles: usize,
    /// The aircraft this host carries (none: the world host).
    #[arg(long, value_delimiter = ',')]
    pub aircraft: Vec<u32>,
    /// Endpoints to listen on.
    #[arg(long, value_delimiter = ',')]
    pub listen: Vec<String>,
    /// The other hosts' endpoints.
    #[arg(long, value_delimiter = ',')]
    pub connect: Vec<String>,
    /// The other hosts' names.
    #[arg(long, value_delimiter = ',')]
    pub peers: Vec<String>,
    /// Seconds to wait for every peer's hello.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Wait while a link cannot take a sample instead of dropping it (lockstep).
    #[arg(long)]
    pub block: bool,
    /// Whether the hosts share one CLOCK_MONOTONIC (`shared`: namespaces of one machine) or
    /// each has its own (`own`: machines; times coming in are moved by measured offsets).
    #[arg(long, value_enum, default_value = "own")]
    pub clocks: crate::bridge::Clocks,
    /// The world host's name.
    #[arg(long, default_value = "world")]
    pub world: String,
    /// The host of each aircraft, in aircraft order.
    #[arg(long, value_delimiter = ',')]
    pub aircraft_hosts: Vec<String>,
    /// The world host's: a file with the run's plan, handed to every peer.
    #[arg(long)]
    pub plan: Option<std::path::PathBuf>,
    /// An aircraft host's: wait for the world's plan and print it before `ready`.
    #[arg(long)]
    pub fetch_plan: bool,
}

/// One line of a bridge's stdout for `event`.
pub fn event_line(event: &BridgeEvent) -> String {
    match event {
        BridgeEvent::Ready => "ready".into(),
        BridgeEvent::Plan(plan) => format!("plan {plan}"),
        BridgeEvent::PeerFinished { host, code, stats } => format!(
            "finished {host} {code} {}",
            serde_json::to_string(stats).unwrap_or_else(|_| "null".into())
        ),
    }
}

/// Reads a line of a bridge's stdout (the inverse of [`event_line`]); `None` for its last
/// line (the counts) or anything else.
pub fn parse_event(line: &str) -> Option<BridgeEvent> {
    if line == "ready" {
        return Some(BridgeEvent::Ready);
    }
    if let Some(plan) = line.strip_prefix("plan ") {
        return Some(BridgeEvent::Plan(plan.to_string()));
    }
    let rest = line.strip_prefix("finished ")?;
    let mut words = rest.splitn(3, ' ');
    let host = words.next()?.to_string();
    let code = words.next()?.parse().ok()?;
    let stats = words.next().and_then(|j| serde_json::from_str(j).ok());
    Some(BridgeEvent::PeerFinished { host, code, stats })
}

/// Runs the bridge of `cli` until a signal.
pub fn run(cli: &BridgeCli) -> Result<crate::bridge::BridgeStats, BridgeError> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(signal, Arc::clone(&stop));
    }
    let ipc = runtime::ipc::RunIpc::open(
        &cli.namespace,
        &format!("bridge_{}", cli.host),
        cli.vehicles,
    )?;
    let plan = match &cli.plan {
        Some(path) => Some(std::fs::read_to_string(path).map_err(|e| {
            BridgeError::Plan(format!("cannot read the plan {}: {e}", path.display()))
        })?),
        None => None,
    };
    let config = BridgeConfig {
        run: cli.run.clone(),
        host: cli.host.clone(),
        role: if cli.aircraft.is_empty() {
            HostRole::World
        } else {
            HostRole::Aircraft(cli.aircraft.clone())
        },
        vehicles: cli.vehicles,
        listen: cli.listen.clone(),
        connect: cli.connect.clone(),
        peers: cli.peers.clone(),
        block: cli.block,
        plan,
        fetch_plan: cli.fetch_plan,
        clocks: cli.clocks,
        world: cli.world.clone(),
        aircraft_hosts: cli.aircraft_hosts.clone(),
    };
    let timeout = Duration::try_from_secs_f64(cli.timeout)
        .map_err(|_| BridgeError::Argument(format!("--timeout {}: not seconds", cli.timeout)))?;
    let bridge = Bridge::open(config, &ipc)?;
    // `finished CODE` on stdin: this host's processes have ended. Its end: whoever started the
    // bridge is gone, and so is the reason to run.
    let (tx, commands) = std::sync::mpsc::channel();
    let orphaned = Arc::clone(&stop);
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::stdin().lock().lines().map_while(Result::ok) {
            if let Some(code) = line
                .strip_prefix("finished ")
                .and_then(|c| c.trim().parse().ok())
                && tx.send(BridgeCommand::Finished(code)).is_err()
            {
                return;
            }
        }
        orphaned.store(true, std::sync::atomic::Ordering::Relaxed);
    });
    bridge.run(
        &cli.namespace,
        timeout,
        &mut |event| {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{}", event_line(&event));
            let _ = out.flush();
        },
        &commands,
        &stop,
    )
}

/// `bridge_proc`'s main.
pub fn process_main() -> ExitCode {
    let cli = <BridgeCli as clap::Parser>::parse();
    runtime::process::set_process_name(&format!("bridge_{}", cli.host));
    match run(&cli) {
        Ok(stats) => {
            runtime::outln!(
                "{}",
                serde_json::to_string(&stats).unwrap_or_else(|_| "{}".into())
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bridge_proc {}: {e}", cli.host);
            ExitCode::FAILURE
        }
    }
}
