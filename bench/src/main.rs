//! `bench`: runs the benchmark suite and writes `bench-results/<mode>.json` and `.md`.
//!
//! `cargo run --release -p bench -- quick` (about 3 minutes on 2 cores) or `-- full`.

use bench::ipc::{self, Transport};
use bench::suite::{self, Section, SuiteMode};
use clap::{Parser, Subcommand};
use runtime::process::arg_name;
use std::path::PathBuf;
use std::process::ExitCode;

/// Counts allocations: the stack's processes, started as this executable, report them.
#[global_allocator]
static ALLOCATOR: runtime::alloc_count::CountingAllocator = runtime::alloc_count::CountingAllocator;

#[derive(Debug, Parser)]
#[command(name = "bench", about = "Benchmarks of the formation stack")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Every benchmark, short: about 3 minutes on 2 cores.
    Quick {
        /// Directory for quick.json and quick.md.
        #[arg(long, default_value = "bench-results")]
        out: PathBuf,
        /// Run only these parts (default: all).
        #[arg(long, value_enum, value_delimiter = ',')]
        only: Vec<Section>,
    },
    /// Every benchmark at full length: about 20 minutes on 2 cores.
    Full {
        /// Directory for full.json and full.md.
        #[arg(long, default_value = "bench-results")]
        out: PathBuf,
        /// Run only these parts (default: all).
        #[arg(long, value_enum, value_delimiter = ',')]
        only: Vec<Section>,
    },
    /// The echoing end of a ping-pong (started by the suite).
    #[command(hide = true)]
    IpcPeer {
        #[arg(long, value_enum)]
        transport: Transport,
        #[arg(long)]
        namespace: String,
        #[arg(long)]
        socket: PathBuf,
        #[arg(long)]
        cpu: Option<usize>,
    },
}

fn main() -> ExitCode {
    // The stack runs start sim_proc, autopilot_proc and mpc_proc as this executable.
    if let Some(code) = formation::stack::run_as_named_process() {
        return code;
    }
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            let rendered = e.to_string();
            let first = rendered.lines().next().unwrap_or("bad arguments");
            eprintln!("bench: {}", first.trim_start_matches("error: "));
            return ExitCode::from(2);
        }
    };
    let (mode, out, only) = match cli.command {
        Command::IpcPeer {
            transport,
            namespace,
            socket,
            cpu,
        } => {
            return match ipc::peer(transport, &namespace, &socket, cpu) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("bench ipc-peer: {e}");
                    ExitCode::FAILURE
                }
            };
        }
        Command::Quick { out, only } => (SuiteMode::Quick, out, only),
        Command::Full { out, only } => (SuiteMode::Full, out, only),
    };
    let sections = if only.is_empty() {
        Section::ALL.to_vec()
    } else {
        only
    };
    if let Err(e) = std::fs::create_dir_all(&out) {
        eprintln!("bench: cannot create {}: {e}", out.display());
        return ExitCode::from(2);
    }
    let exe = match std::env::current_exe() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("bench: cannot find this executable: {e}");
            return ExitCode::FAILURE;
        }
    };
    let name = arg_name(mode);
    let mut command = format!("cargo run --release -p bench -- {name}");
    if sections != Section::ALL {
        let names: Vec<String> = sections.iter().map(|&s| arg_name(s)).collect();
        command += &format!(" --only {}", names.join(","));
    }
    if cfg!(feature = "osqp") {
        command = command.replace("-p bench", "-p bench --features osqp");
    }
    let report = suite::run(mode, &sections, &exe, command);
    let markdown = suite::markdown(&report);
    let json = match serde_json::to_string_pretty(&report) {
        Ok(j) => j,
        Err(e) => {
            eprintln!("bench: cannot encode the results: {e}");
            return ExitCode::FAILURE;
        }
    };
    let json_path = out.join(format!("{name}.json"));
    let md_path = out.join(format!("{name}.md"));
    for (path, text) in [(&json_path, json + "\n"), (&md_path, markdown.clone())] {
        if let Err(e) = std::fs::write(path, text) {
            eprintln!("bench: cannot write {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    print!("{markdown}");
    println!(
        "\nwritten: {} and {}",
        json_path.display(),
        md_path.display()
    );
    if report.skipped.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
