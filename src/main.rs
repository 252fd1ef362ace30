//! `formation`: the command line of the formation-flight stack.

use clap::{Parser, Subcommand};
use formation::demo::{self, Experiment};
use formation::trim_report::TrimReport;
use shared::AircraftParams;
use sim_proc::{TrimRequest, trim};
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "formation",
    version,
    about = "Formation-flight MPC on a real-time stack"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Fly the autopilot flight demo (the default until the MPC and the process stack exist).
    Demo,
    /// Trim the Aerosonde for a straight or turning, level, climbing or descending flight.
    Trim {
        /// Airspeed (m/s).
        #[arg(long, allow_negative_numbers = true)]
        airspeed: f64,
        /// Flight-path angle (deg, positive climbing).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        gamma: f64,
        /// Turn radius (m): positive turns right, negative left; omit for straight flight.
        #[arg(long, allow_negative_numbers = true)]
        radius: Option<f64>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// A user's mistake: one line on stderr, exit status 2.
fn usage_error(message: impl std::fmt::Display) -> ExitCode {
    eprintln!("formation: {message}");
    ExitCode::from(2)
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => match e.kind() {
            clap::error::ErrorKind::DisplayHelp
            | clap::error::ErrorKind::DisplayVersion
            | clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => e.exit(),
            _ => {
                let rendered = e.to_string();
                let first = rendered.lines().next().unwrap_or("bad arguments");
                return usage_error(first.trim_start_matches("error: "));
            }
        },
    };
    match cli.command.unwrap_or(Command::Demo) {
        Command::Demo => run_demo(),
        Command::Trim {
            airspeed,
            gamma,
            radius,
            json,
        } => run_trim(airspeed, gamma, radius, json),
    }
}

fn run_trim(airspeed: f64, gamma_deg: f64, radius: Option<f64>, json: bool) -> ExitCode {
    let request = TrimRequest {
        airspeed_mps: airspeed,
        flight_path_rad: gamma_deg.to_radians(),
        turn_radius_m: radius,
    };
    match trim(&AircraftParams::aerosonde(), &request) {
        Ok(t) => {
            let report = TrimReport::from(&t);
            if json {
                match serde_json::to_string(&report) {
                    Ok(s) => println!("{s}"),
                    Err(e) => {
                        eprintln!("formation: cannot encode the trim as JSON: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            } else {
                print!("{}", report.to_text());
            }
            ExitCode::SUCCESS
        }
        Err(e) if e.is_request_error() => usage_error(format!("no trim: {e}")),
        Err(e) => {
            eprintln!("formation: trim failed: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run_demo() -> ExitCode {
    println!(
        "Flight demo (issue 2): one Aerosonde, 6-DOF plant at 1 kHz (RK4) under the PID autopilot \
         at 200 Hz,\nstarted at trim at {} m/s, {} m. This is not yet the formation: the MPC and \
         the multi-process\nstack come in later issues.\n",
        demo::START_AIRSPEED_MPS,
        demo::START_ALTITUDE_M
    );
    let started = std::time::Instant::now();
    let mut runs = Vec::new();
    for experiment in Experiment::ALL {
        match demo::fly(experiment) {
            Ok(run) => runs.push(run),
            Err(e) => {
                eprintln!("formation: demo run '{}' failed: {e}", experiment.name());
                return ExitCode::FAILURE;
            }
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    print!("{}", demo::report(&runs));
    let simulated_s: f64 = runs
        .iter()
        .filter_map(|r| r.samples.last())
        .map(|s| s.state.time_s)
        .sum();
    println!(
        "\nFlew {simulated_s:.0} s of simulated time in {wall_s:.2} s of wall time \
         ({:.0}x real time, one core).",
        simulated_s / wall_s
    );
    ExitCode::SUCCESS
}
