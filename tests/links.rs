//! The decentralized formation over a link model between the aircraft, in process: at every
//! latency up to 500 ms and every loss up to 30 % (bursts included) on triangle, crossing and
//! obstacles, no collision and no separation below d_min - 0.5 m; on triangle at 100 ms and
//! 10 %, the formation error within 3 m rms. And with neighbours in range, each swarm9
//! aircraft's QP smaller than with all 8 others, and still no collision.

use formation::sweep::{self, Loss, SweepPoint};
use formation::{formation_run, inspect, scenario_files};
use shared::scenario::{MpcMode, NeighbourRule, Scenario};

const LATENCIES_S: [f64; 4] = [0.0, 0.1, 0.2, 0.5];
const LOSSES: [Loss; 4] = [
    Loss::Independent(0.0),
    Loss::Independent(0.1),
    Loss::Independent(0.3),
    Loss::Bursts(0.3),
];
const JITTER_S: f64 = 0.02;
const SEED: u64 = 1;

fn sweep_bars(name: &str) -> Vec<SweepPoint> {
    let base = scenario_files::load(name).expect("shipped scenario");
    let points = sweep::sweep(&base, &LATENCIES_S, &LOSSES, JITTER_S, SEED, 1, |_| {}).unwrap();
    println!("{name}:\n{}", sweep::markdown(&points));
    assert_eq!(points.len(), 16);
    for p in &points {
        let at = format!(
            "{name} at {} ms, loss {}",
            p.latency_s * 1e3,
            p.loss.label()
        );
        assert_eq!(p.collisions, 0, "{at}");
        assert!(
            p.min_separation_m >= base.mpc.d_min_m - 0.5,
            "{at}: separation {}",
            p.min_separation_m
        );
        // The model dropped about the share asked for (over 6 links of 1000-2400 plans).
        assert!(
            (p.dropped_share - p.loss.share()).abs() < 0.05,
            "{at}: dropped {}",
            p.dropped_share
        );
    }
    points
}

#[test]
fn triangle_keeps_clear_and_in_formation_over_every_link() {
    let points = sweep_bars("triangle");
    let p = points
        .iter()
        .find(|p| p.latency_s == 0.1 && p.loss == Loss::Independent(0.1))
        .unwrap();
    assert!(
        p.formation_error_rms_m <= 3.0,
        "formation rms {}",
        p.formation_error_rms_m
    );
}

#[test]
fn crossing_keeps_clear_over_every_link() {
    sweep_bars("crossing");
}

#[test]
fn obstacles_keeps_clear_over_every_link() {
    sweep_bars("obstacles");
}

fn swarm9(rule: NeighbourRule) -> Scenario {
    let mut s = scenario_files::load("swarm9").expect("shipped scenario");
    s.mpc.mode = MpcMode::Decentralized;
    s.mpc.neighbours = rule;
    s
}

#[test]
fn swarm9_with_neighbours_in_range_solves_smaller_qps_and_keeps_clear() {
    let all = swarm9(NeighbourRule::ALL);
    let near = swarm9(NeighbourRule {
        range_m: Some(80.0),
        nearest: Some(4),
    });
    let sizes = |s: &Scenario| inspect::qp_sizes(s).unwrap();
    let (big, small) = (sizes(&all), sizes(&near));
    assert_eq!((big.len(), small.len()), (9, 9));
    for (b, s) in big.iter().zip(&small) {
        assert!(s.variables < b.variables, "{s:?} vs {b:?}");
        assert!(s.constraints < b.constraints, "{s:?} vs {b:?}");
    }
    let recording = formation_run::run(&near, near.duration_s).unwrap();
    let m = recording.metrics();
    assert_eq!(m.collisions, 0);
    assert!(
        m.min_separation_m >= near.mpc.d_min_m - 0.5,
        "{}",
        m.min_separation_m
    );
    // Every QP held at most 4 others, all within 80 m at its plan's start.
    let x = recording.exchange.as_ref().unwrap();
    for (i, track) in x.neighbours.iter().enumerate() {
        assert!(
            track.max <= 4 && track.cycles > 0,
            "aircraft {i}: {track:?}"
        );
        assert!(
            track.min >= 1,
            "aircraft {i} flew with no neighbour: {track:?}"
        );
    }
}
