//! `bridge_proc`: one host's bridge as a process. It opens the host's run and its zenoh
//! session, says hello until every peer has, prints `ready` on stdout, carries samples until
//! SIGTERM or SIGINT, then prints what it carried as one JSON line and exits 0.

use crate::bridge::{Bridge, BridgeConfig, BridgeError, HostRole};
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
    };
    let bridge = Bridge::open(config, &ipc)?;
    bridge.run(
        &cli.namespace,
        Duration::from_secs_f64(cli.timeout),
        || {
            println!("ready");
            let _ = std::io::stdout().flush();
        },
        &stop,
    )
}

/// `bridge_proc`'s main.
pub fn process_main() -> ExitCode {
    let cli = <BridgeCli as clap::Parser>::parse();
    runtime::process::set_process_name(&format!("bridge_{}", cli.host));
    match run(&cli) {
        Ok(stats) => {
            println!(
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
