//! The benchmark parts measure what they say: every transport really carries the sample both
//! ways, the recorded QPs are the flight's and every solver solves them to the same answer, and
//! the report renders what was measured. No figure of speed is asserted.

use bench::ipc::{self, Transport};
use bench::qp::{self, QpCase};
use bench::{suite, wakeup};
use mpc::LINEAR_SOLVERS;
use shared::scenario::MpcMode;

fn start_state() -> shared::VehicleState {
    let triangle = shared::shipped::load("triangle").expect("loads");
    formation::formation_run::build_loops(&triangle).expect("builds")[0]
        .plant()
        .vehicle_state()
}

#[test]
fn every_transport_echoes_every_sample() {
    let exe = std::path::Path::new(env!("CARGO_BIN_EXE_bench"));
    let state = start_state();
    for transport in Transport::ALL {
        let p = ipc::ping_pong(exe, transport, false, 2000, &state)
            .unwrap_or_else(|e| panic!("{}: {e}", transport.name()));
        assert_eq!(p.transport, transport.name());
        assert_eq!(p.round_trips, 2000);
        // Every measured round trip is in the histogram: the echo of each ping came back.
        assert_eq!(p.one_way_us.count, 2000, "{}", transport.name());
        assert!(p.one_way_us.p50 > 0.0 && p.one_way_us.p50 <= p.one_way_us.max);
    }
    let floor = ipc::cache_line_floor(false, 2000).expect("runs");
    assert_eq!(floor.one_way_us.count, 2000);
}

#[test]
fn recorded_qps_are_the_flights_and_both_solvers_agree() {
    let case = QpCase {
        aircraft: 3,
        horizon: 10,
        mode: MpcMode::Centralized,
    };
    let recorded = qp::record(case, 4).expect("records");
    // One QP per MPC cycle, of the size the horizon gives: 3 x (6 x 10 states + 3 x 5 inputs)
    // + 3 x 10 separation slacks + 3 x 10 state slacks.
    assert_eq!(recorded.qps.len(), 4);
    assert_eq!(recorded.variables(), 3 * (60 + 15) + 30 + 30);
    // The data changes from cycle to cycle (the aircraft move): q is not the same twice.
    assert_ne!(recorded.qps[0].q, recorded.qps[3].q);
    let runs: Vec<_> = LINEAR_SOLVERS
        .iter()
        .map(|&m| qp::solve_clarabel(&recorded, m).expect("solves"))
        .collect();
    for r in &runs {
        assert_eq!(r.failed, 0, "{}", r.solver);
        assert_eq!(r.solve_us.count, 4);
        assert!(r.iterations_p50 > 0);
    }
    for (a, b) in runs[0].objectives.iter().zip(&runs[1].objectives) {
        assert!(
            (a - b).abs() <= 1e-6 * a.abs().max(1.0),
            "objectives {a} vs {b}"
        );
    }
    assert_eq!(runs[0].first_inputs.len(), 4);
    for (x, y) in runs[0].first_inputs.iter().zip(&runs[1].first_inputs) {
        for c in 0..2 {
            assert!((x[c] - y[c]).abs() < 1e-5, "first input {x:?} vs {y:?}");
        }
    }
    // The stage form of the same QPs, solved by the Riccati interior point from cold and from
    // warm starts, gives clarabel's answers.
    assert_eq!(recorded.stages.len(), 4);
    for warm in [false, true] {
        let stage = qp::solve_stage(&recorded, warm).expect("solves");
        assert_eq!(stage.failed, 0);
        for (a, b) in runs[0].objectives.iter().zip(&stage.objectives) {
            assert!(
                (a - b).abs() <= 1e-6 * a.abs().max(1.0),
                "warm {warm}: objectives {a} vs {b}"
            );
        }
        for (x, y) in runs[0].first_inputs.iter().zip(&stage.first_inputs) {
            for c in 0..2 {
                assert!(
                    (x[c] - y[c]).abs() < 1e-5,
                    "warm {warm}: first input {x:?} vs {y:?}"
                );
            }
        }
    }
    let (dim, nnz_l) = qp::kkt_fill(&recorded.qps[0]);
    assert_eq!(dim, recorded.variables() + recorded.constraints());
    assert!(nnz_l > 0);
}

#[test]
fn decentralized_cases_record_one_qp_per_aircraft_per_cycle() {
    let case = QpCase {
        aircraft: 6,
        horizon: 10,
        mode: MpcMode::Decentralized,
    };
    let scenario = qp::scenario_for(&case).expect("edits swarm9");
    assert_eq!(scenario.vehicles.len(), 6);
    assert_eq!(scenario.mpc.horizon, 10);
    assert_eq!(scenario.mpc.control_horizon, 5);
    assert_eq!(scenario.mpc.mode, MpcMode::Decentralized);
    let recorded = qp::record(case, 2).expect("records");
    assert_eq!(recorded.qps.len(), 2 * 6);
}

#[test]
fn markdown_lists_every_case_and_solver() {
    let report = suite::SuiteReport {
        mode: suite::SuiteMode::Quick,
        command: "cargo run --release -p bench -- quick".into(),
        machine: suite::Machine::read(),
        wall_s: 1.0,
        ipc: vec![],
        skipped: vec!["ping-pong: example".into()],
        not_possible: vec!["pinned ping-pongs: example".into()],
        qp: vec![],
        steps: vec![],
        stack: vec![polled_run()],
        wakeup: vec![wakeup::WakeupProbe {
            when: "before the stack runs".into(),
            threads: 2,
            loops: 2000,
            fifo: true,
            cpus_awake: true,
            mean_us: 38.5,
            late_us: bench::stats::Percentiles {
                count: 4000,
                p50: 37.0,
                p90: 50.0,
                p99: 72.5,
                p999: 86.9,
                max: 390.9,
            },
            over_1ms: 0,
        }],
    };
    let md = suite::markdown(&report);
    // The stack run, its late commands of all sent, and its deployment.
    assert!(
        md.contains(
            "| triangle | centralized | realtime | yes | `--wake poll --autopilots one-process --pin 0,1,1 --priorities 80,70,60` | 120 |"
        ),
        "{md}"
    );
    assert!(md.contains("| 3 / 72000 (0.004 %) | 0 |"), "{md}");
    // Its parts: wake, poll, exec, publish and polling share, for the sim and the autopilots.
    assert!(
        md.contains("| sim | 29.40 us / 68.60 us | 51.40 us / 165.40 us | 37.90 us / 73.70 us | 7.10 us / 17.10 us | 1.1 |"),
        "{md}"
    );
    assert!(md.contains("| autopilots | 35.80 us / "), "{md}");
    // The machine's floor.
    assert!(md.contains("#### The machine's own wake-up floor"));
    assert!(
        md.contains("| before the stack runs | 2 x 2000 | yes | yes | 38.50 us | 37.00 us | 72.50 us | 86.90 us | 390.90 us | 0 |"),
        "{md}"
    );
    assert!(md.contains("cargo run --release -p bench -- quick"));
    assert!(md.contains("Not measured (failed):\n\n- ping-pong: example"));
    assert!(md.contains("does not allow them:\n\n- pinned ping-pongs: example"));
    assert!(md.contains("### The process stack"));
}

#[test]
fn the_wake_up_probe_counts_every_wake_up_of_every_cpu() {
    let p = wakeup::probe("test", 10);
    let cpus = runtime::process::pinnable_cpus().max(1);
    assert_eq!(p.threads, cpus);
    assert_eq!(p.late_us.count, 10 * cpus as u64);
    assert!(p.late_us.p50 <= p.late_us.max && p.mean_us <= p.late_us.max);
    assert!(p.over_1ms <= p.late_us.count);
    if !p.fifo {
        eprintln!("the wake-up probe ran without SCHED_FIFO here (no privilege): ordinary threads");
    }
}

/// A realtime run of the polled deployment with `--rt`, as the suite records it.
fn polled_run() -> bench::stack_runs::StackRun {
    use bench::stack_runs::{Deployment, LoopParts, P50P99, StackRun};
    let pair = |p50, p99| P50P99 { p50, p99 };
    StackRun {
        scenario: "triangle".into(),
        mode: "centralized".into(),
        clock: "realtime".into(),
        rt: true,
        setup: Deployment::polled().options(true),
        sim_s: 120.0,
        wall_s: 120.8,
        speed: 0.99,
        latency_us: None,
        mpc_deadline_misses: 0,
        mpc_cycles: 1200,
        mpc_execution_p99_us: 4640.0,
        late_actuator_commands: 3,
        actuator_commands: 72_000,
        sim_failsafe_entries: 0,
        sim: LoopParts {
            wake_us: pair(29.4, 68.6),
            poll_us: pair(51.4, 165.4),
            execution_us: pair(37.9, 73.7),
            publish_us: pair(7.1, 17.1),
            poll_core_share: 0.011,
        },
        autopilot: LoopParts {
            wake_us: pair(35.8, 84.5),
            poll_us: pair(52.3, 150.8),
            execution_us: pair(8.4, 18.7),
            publish_us: pair(1.2, 3.1),
            poll_core_share: 0.011,
        },
    }
}
