//! Records one QP case and solves its stage forms over and over with the Riccati interior
//! point: a steady load for a profiler, and the iteration counts of cold and warm starts.
//!
//! ```text
//! cargo run --release -p bench --example stage_profile -- --aircraft 3 --horizon 20 --warm
//! perf record -g target/release/examples/stage_profile --rounds 50
//! ```

use bench::qp::{QpCase, record};
use bench::stats::summarize;
use clap::Parser;
use shared::scenario::MpcMode;
use std::process::ExitCode;
use std::time::Instant;

/// Solve recorded stage QPs repeatedly and print their time and iterations.
#[derive(Parser)]
struct Args {
    /// Aircraft in the formation.
    #[arg(long, default_value_t = 3)]
    aircraft: usize,
    /// Prediction horizon Np (steps).
    #[arg(long, default_value_t = 20)]
    horizon: usize,
    /// One QP per aircraft instead of one for the formation.
    #[arg(long)]
    decentralized: bool,
    /// MPC cycles to fly and record.
    #[arg(long, default_value_t = 10)]
    cycles: usize,
    /// Passes over the recorded QPs.
    #[arg(long, default_value_t = 20)]
    rounds: usize,
    /// Start each solve from the last one's solution, as the MPC does.
    #[arg(long)]
    warm: bool,
    /// The warm start's floor on row slacks and multipliers (`Settings::warm_floor`).
    #[arg(long, default_value_t = stage_qp::Settings::default().warm_floor)]
    warm_floor: f64,
    /// Print each stage's shape.
    #[arg(long)]
    shapes: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let case = QpCase {
        aircraft: args.aircraft,
        horizon: args.horizon,
        mode: if args.decentralized {
            MpcMode::Decentralized
        } else {
            MpcMode::Centralized
        },
    };
    let recorded = match record(case, args.cycles.max(1)) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("stage_profile: {e}");
            return ExitCode::from(2);
        }
    };
    let Some(first) = recorded.stages.first() else {
        eprintln!("stage_profile: no QP recorded");
        return ExitCode::from(2);
    };
    if args.shapes {
        for (k, s) in first.stages.iter().enumerate() {
            let coefs: usize = s.rows.iter().map(|r| r.coefs.len()).sum();
            println!(
                "stage {k}: nu {} nx {} rows {} ({coefs} coefficients) slacks {} dynamics {}",
                s.nu,
                s.nx,
                s.rows.len(),
                s.slacks.len(),
                s.dynamics.len(),
            );
        }
    }
    let settings = stage_qp::Settings {
        warm_floor: args.warm_floor,
        ..stage_qp::Settings::default()
    };
    let mut solver = match stage_qp::Solver::new(first, settings) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("stage_profile: {e}");
            return ExitCode::FAILURE;
        }
    };
    let (mut times_ns, mut iterations) = (Vec::new(), Vec::new());
    for _ in 0..args.rounds.max(1) {
        for qp in &recorded.stages {
            let started = Instant::now();
            let outcome = if args.warm {
                solver.solve_warm(qp)
            } else {
                solver.solve(qp)
            };
            times_ns.push(started.elapsed().as_nanos() as u64);
            match outcome {
                Ok(s) => iterations.push(s.iterations),
                Err(e) => {
                    eprintln!("stage_profile: a solve failed: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
    }
    let total_us = times_ns.iter().sum::<u64>() as f64 / 1e3;
    let total_iterations: u32 = iterations.iter().sum();
    let time_us = summarize(&times_ns);
    iterations.sort_unstable();
    println!(
        "{} solves ({}): p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; iterations p50 {} max {}; {:.1} us per iteration",
        time_us.count,
        if args.warm { "warm" } else { "cold" },
        time_us.p50 / 1e3,
        time_us.p99 / 1e3,
        time_us.max / 1e3,
        iterations[iterations.len() / 2],
        iterations[iterations.len() - 1],
        total_us / f64::from(total_iterations.max(1)),
    );
    ExitCode::SUCCESS
}
