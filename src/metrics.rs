//! Flight metrics, from the recorded states and the scenario alone: they know nothing of the
//! controller, so they judge the centralized and decentralized MPC, in process or across
//! processes, by one rule. This module is the only place these figures are computed.
//!
//! - collision: two aircraft closer than [`Scenario::COLLISION_DISTANCE_M`], or an aircraft
//!   inside an obstacle (below its top); counted once per entry into that condition;
//! - separation: the smallest distance between any two aircraft;
//! - obstacle clearance: the smallest horizontal distance from an aircraft to an obstacle's
//!   surface, where the aircraft is not above its top;
//! - formation error of a wingman (every aircraft but 0): its distance from its slot. In
//!   leader-follower the slot is the leader's recorded position plus the slot offset turned to the
//!   leader's recorded course; in a virtual structure, the route's point at that time plus the
//!   offset turned to the route's course;
//! - tracking error: in leader-follower, the leader's distance from the route's point at that
//!   time; in a virtual structure, the distance of the formation's virtual point (the mean of each
//!   aircraft's position less its turned slot offset) from the route's point.

use nalgebra::Vector3;
use serde::Serialize;
use shared::VehicleState;
use shared::formation::{Architecture, slot_to_ned};
use shared::scenario::Scenario;

/// Length of the settling window excluded from the run-wide formation figures, and of the final
/// window (s).
pub const WINDOW_S: f64 = 20.0;

/// One wingman's formation error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WingmanError {
    /// Vehicle index.
    pub vehicle: usize,
    /// RMS after the first 20 s (m).
    pub rms_m: f64,
    /// Largest after the first 20 s (m).
    pub max_m: f64,
}

/// The figures of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Simulated time covered (s).
    pub sim_time_s: f64,
    /// Collision events.
    pub collisions: usize,
    /// Smallest distance between two aircraft (m); infinite with one aircraft.
    pub min_separation_m: f64,
    /// Smallest clearance from an obstacle's surface (m); `None` without obstacles.
    pub min_obstacle_clearance_m: Option<f64>,
    /// RMS formation error over all wingmen after the first 20 s (m).
    pub formation_error_rms_m: f64,
    /// Largest formation error after the first 20 s (m).
    pub formation_error_max_m: f64,
    /// RMS formation error over the last 20 s (m).
    pub formation_error_final_rms_m: f64,
    /// RMS tracking error after the first 20 s (m).
    pub tracking_error_rms_m: f64,
    /// Per wingman.
    pub wingmen: Vec<WingmanError>,
}

fn rms(sum_sq: f64, n: usize) -> f64 {
    if n == 0 {
        0.0
    } else {
        (sum_sq / n as f64).sqrt()
    }
}

/// Where vehicle `i`'s slot is at sample `row`, time `t`.
fn slot_position(scenario: &Scenario, row: &[VehicleState], i: usize, t: f64) -> Vector3<f64> {
    let offset = scenario.slots_at(t)[i];
    match scenario.formation.architecture {
        Architecture::LeaderFollower => {
            let leader = &row[0];
            leader.position_ned_m + slot_to_ned(&offset, leader.course_rad)
        }
        Architecture::VirtualStructure => {
            let r = scenario.route.at_time(t);
            r.position_ned_m + slot_to_ned(&offset, r.course_rad)
        }
    }
}

/// The largest wingman's distance from its slot in one sample `row` at time `t` (m; 0 with one
/// aircraft): what the launcher watches to see a formation re-form after a fault.
pub fn formation_error_max_m(scenario: &Scenario, row: &[VehicleState], t: f64) -> f64 {
    (1..row.len())
        .map(|i| (row[i].position_ned_m - slot_position(scenario, row, i, t)).norm())
        .fold(0.0, f64::max)
}

/// Computes every figure from `states[k][i]` sampled every `sample_period_s`.
pub fn compute(scenario: &Scenario, states: &[Vec<VehicleState>], sample_period_s: f64) -> Metrics {
    let n = scenario.vehicles.len();
    let end = states.len() as f64 * sample_period_s;
    let mut collisions = 0;
    let mut in_collision = vec![false; n * n + n * scenario.obstacles.len()];
    let mut min_separation_m = f64::INFINITY;
    let mut min_clearance = f64::INFINITY;
    let (mut f_sum, mut f_n, mut f_max) = (0.0, 0usize, 0.0f64);
    let (mut final_sum, mut final_n) = (0.0, 0usize);
    let (mut t_sum, mut t_n) = (0.0, 0usize);
    let mut per = vec![(0.0, 0usize, 0.0f64); n];
    for (k, row) in states.iter().enumerate() {
        let t = k as f64 * sample_period_s;
        for i in 0..n {
            for j in (i + 1)..n {
                let d = (row[i].position_ned_m - row[j].position_ned_m).norm();
                min_separation_m = min_separation_m.min(d);
                let now = d < Scenario::COLLISION_DISTANCE_M;
                let flag = &mut in_collision[i * n + j];
                if now && !*flag {
                    collisions += 1;
                }
                *flag = now;
            }
            for (o, obstacle) in scenario.obstacles.iter().enumerate() {
                let c = obstacle.clearance_m(&row[i].position_ned_m, t);
                min_clearance = min_clearance.min(c);
                let now = c < 0.0;
                let flag = &mut in_collision[n * n + i * scenario.obstacles.len() + o];
                if now && !*flag {
                    collisions += 1;
                }
                *flag = now;
            }
        }
        let settled = t >= WINDOW_S;
        let last = t >= end - WINDOW_S;
        for i in 1..n {
            let e = (row[i].position_ned_m - slot_position(scenario, row, i, t)).norm();
            if settled {
                f_sum += e * e;
                f_n += 1;
                f_max = f_max.max(e);
                let p = &mut per[i];
                p.0 += e * e;
                p.1 += 1;
                p.2 = p.2.max(e);
            }
            if last {
                final_sum += e * e;
                final_n += 1;
            }
        }
        if settled {
            let r = scenario.route.at_time(t);
            let tracked = match scenario.formation.architecture {
                Architecture::LeaderFollower => row[0].position_ned_m,
                Architecture::VirtualStructure => {
                    let slots = scenario.slots_at(t);
                    row.iter()
                        .zip(slots)
                        .map(|(s, o)| s.position_ned_m - slot_to_ned(o, r.course_rad))
                        .sum::<Vector3<f64>>()
                        / n as f64
                }
            };
            let e = (tracked - r.position_ned_m).norm();
            t_sum += e * e;
            t_n += 1;
        }
    }
    Metrics {
        sim_time_s: end,
        collisions,
        min_separation_m,
        min_obstacle_clearance_m: (!scenario.obstacles.is_empty()).then_some(min_clearance),
        formation_error_rms_m: rms(f_sum, f_n),
        formation_error_max_m: f_max,
        formation_error_final_rms_m: rms(final_sum, final_n),
        tracking_error_rms_m: rms(t_sum, t_n),
        wingmen: (1..n)
            .map(|i| WingmanError {
                vehicle: i,
                rms_m: rms(per[i].0, per[i].1),
                max_m: per[i].2,
            })
            .collect(),
    }
}

/// The figures of a run against time, one row every `every`-th recorded sample: what the plots
/// draw.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Simulated time of each row (s).
    pub time_s: Vec<f64>,
    /// `altitude_m[i]`: vehicle i's altitude (m).
    pub altitude_m: Vec<Vec<f64>>,
    /// The route's altitude (m).
    pub route_altitude_m: Vec<f64>,
    /// `formation_error_m[w]`: wingman w + 1's distance from its slot (m).
    pub formation_error_m: Vec<Vec<f64>>,
    /// The smallest distance between two aircraft (m); infinite with one aircraft.
    pub min_separation_m: Vec<f64>,
    /// The smallest clearance from an obstacle's surface (m), infinite where every aircraft is
    /// above every obstacle; empty without obstacles.
    pub min_obstacle_clearance_m: Vec<f64>,
}

/// The rows of [`Series`] from `states[k][i]` sampled every `sample_period_s`, by the same rules
/// as [`compute`].
pub fn series(
    scenario: &Scenario,
    states: &[Vec<VehicleState>],
    sample_period_s: f64,
    every: usize,
) -> Series {
    let n = scenario.vehicles.len();
    let mut out = Series {
        altitude_m: vec![Vec::new(); n],
        formation_error_m: vec![Vec::new(); n.saturating_sub(1)],
        ..Series::default()
    };
    for (k, row) in states.iter().enumerate().step_by(every.max(1)) {
        let t = k as f64 * sample_period_s;
        out.time_s.push(t);
        for (i, s) in row.iter().enumerate().take(n) {
            out.altitude_m[i].push(s.altitude_m());
        }
        out.route_altitude_m
            .push(-scenario.route.at_time(t).position_ned_m.z);
        for i in 1..n.min(row.len()) {
            let e = (row[i].position_ned_m - slot_position(scenario, row, i, t)).norm();
            out.formation_error_m[i - 1].push(e);
        }
        let mut separation = f64::INFINITY;
        for i in 0..row.len() {
            for j in (i + 1)..row.len() {
                separation = separation.min((row[i].position_ned_m - row[j].position_ned_m).norm());
            }
        }
        out.min_separation_m.push(separation);
        if !scenario.obstacles.is_empty() {
            let clearance = row
                .iter()
                .flat_map(|s| {
                    scenario
                        .obstacles
                        .iter()
                        .map(move |o| o.clearance_m(&s.position_ned_m, t))
                })
                .fold(f64::INFINITY, f64::min);
            out.min_obstacle_clearance_m.push(clearance);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario_files;

    const PERIOD_S: f64 = 0.05;

    fn state(position_ned_m: Vector3<f64>, course_rad: f64) -> VehicleState {
        VehicleState {
            time_s: 0.0,
            position_ned_m,
            velocity_ned_mps: Vector3::new(course_rad.cos(), course_rad.sin(), 0.0) * 25.0,
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: course_rad,
            omega_body_rps: Vector3::zeros(),
            airspeed_mps: 25.0,
            alpha_rad: 0.0,
            beta_rad: 0.0,
            course_rad,
            flight_path_rad: 0.0,
            ground_speed_mps: 25.0,
        }
    }

    /// Every aircraft exactly on its slot around the route's point, for `duration_s`, then
    /// `edit(k, row)` applied to each row.
    fn perfect(
        scenario: &Scenario,
        duration_s: f64,
        edit: impl Fn(usize, &mut Vec<VehicleState>),
    ) -> Vec<Vec<VehicleState>> {
        let rows = (duration_s / PERIOD_S).round() as usize;
        (0..rows)
            .map(|k| {
                let t = k as f64 * PERIOD_S;
                let r = scenario.route.at_time(t);
                let mut row: Vec<VehicleState> = scenario
                    .slots_at(t)
                    .iter()
                    .map(|o| {
                        state(
                            r.position_ned_m + slot_to_ned(o, r.course_rad),
                            r.course_rad,
                        )
                    })
                    .collect();
                edit(k, &mut row);
                row
            })
            .collect()
    }

    #[test]
    fn a_perfect_formation_scores_zero_and_its_slot_spacing() {
        let scenario = scenario_files::load("triangle").unwrap();
        let m = compute(&scenario, &perfect(&scenario, 60.0, |_, _| {}), PERIOD_S);
        assert_eq!(m.collisions, 0);
        assert!(m.formation_error_rms_m < 1e-9 && m.formation_error_max_m < 1e-9);
        assert!(m.tracking_error_rms_m < 1e-9);
        assert_eq!(m.min_obstacle_clearance_m, None);
        let slots = scenario.slots_at(0.0);
        let spacing = shared::formation::min_slot_distance(slots);
        assert!((m.min_separation_m - spacing).abs() < 1e-9);
        assert!((m.sim_time_s - 60.0).abs() < 1e-9);
    }

    #[test]
    fn formation_error_is_the_distance_from_the_slot_after_the_settling_window() {
        let scenario = scenario_files::load("triangle").unwrap();
        // Wingman 1 is 2 m off its slot (vertically) throughout, and 10 m off in the first 20 s
        // only, which the run-wide figures leave out; wingman 2 is 4 m off in the last 20 s.
        let states = perfect(&scenario, 60.0, |k, row| {
            let t = k as f64 * PERIOD_S;
            row[1].position_ned_m.z += if t < WINDOW_S { 10.0 } else { 2.0 };
            if t >= 40.0 {
                row[2].position_ned_m.z += 4.0;
            }
        });
        let m = compute(&scenario, &states, PERIOD_S);
        assert!((m.wingmen[0].rms_m - 2.0).abs() < 1e-9);
        assert!((m.wingmen[0].max_m - 2.0).abs() < 1e-9);
        // Wingman 2: 4 m over half of the 40 s after the window.
        assert!((m.wingmen[1].rms_m - (16.0f64 / 2.0).sqrt()).abs() < 1e-9);
        assert!((m.formation_error_max_m - 4.0).abs() < 1e-9);
        // Over both wingmen: (4 + 8) / 2 mean square.
        assert!((m.formation_error_rms_m - 6.0f64.sqrt()).abs() < 1e-9);
        assert!((m.formation_error_final_rms_m - 10.0f64.sqrt()).abs() < 1e-9);
    }

    #[test]
    fn the_series_agree_with_the_run_wide_figures() {
        let scenario = scenario_files::load("obstacles").unwrap();
        let states = perfect(&scenario, 30.0, |k, row| {
            let t = k as f64 * PERIOD_S;
            row[1].position_ned_m.z += if t < 10.0 { 6.0 } else { 1.0 };
        });
        let m = compute(&scenario, &states, PERIOD_S);
        let s = series(&scenario, &states, PERIOD_S, 1);
        assert_eq!(s.time_s.len(), states.len());
        assert_eq!(s.formation_error_m.len(), 2);
        let smallest = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        assert_eq!(smallest(&s.min_separation_m), m.min_separation_m);
        assert_eq!(
            Some(smallest(&s.min_obstacle_clearance_m)),
            m.min_obstacle_clearance_m
        );
        assert!((s.formation_error_m[0][0] - 6.0).abs() < 1e-9);
        assert!((s.formation_error_m[0][300] - 1.0).abs() < 1e-9);
        assert!((s.altitude_m[0][0] - s.route_altitude_m[0]).abs() < 1e-9);
        // Every 10th row: 60 of 600.
        let thin = series(&scenario, &states, PERIOD_S, 10);
        assert_eq!(thin.time_s.len(), 60);
        assert_eq!(thin.time_s[1], 10.0 * PERIOD_S);
    }

    #[test]
    fn each_entry_into_a_collision_counts_once() {
        let scenario = scenario_files::load("triangle").unwrap();
        // Wingman 1 sits 2 m from the leader for two separate 1 s spells.
        let states = perfect(&scenario, 30.0, |k, row| {
            let t = k as f64 * PERIOD_S;
            if (10.0..11.0).contains(&t) || (15.0..16.0).contains(&t) {
                row[1].position_ned_m = row[0].position_ned_m + Vector3::new(0.0, 2.0, 0.0);
            }
        });
        let m = compute(&scenario, &states, PERIOD_S);
        assert_eq!(m.collisions, 2);
        assert!((m.min_separation_m - 2.0).abs() < 1e-9);
    }

    #[test]
    fn obstacle_clearance_is_to_the_surface_and_inside_is_a_collision() {
        let scenario = scenario_files::load("obstacles").unwrap();
        let obstacle = &scenario.obstacles[0];
        let c = obstacle.center_at(0.0);
        // Aircraft 2 parked 5 m inside the first obstacle's surface for one spell, long before
        // the formation reaches that obstacle (700 m up the route).
        let states = perfect(&scenario, 10.0, |k, row| {
            let t = k as f64 * PERIOD_S;
            if (5.0..6.0).contains(&t) {
                row[2].position_ned_m = Vector3::new(c.x + obstacle.radius_m - 5.0, c.y, -100.0);
            }
        });
        let m = compute(&scenario, &states, PERIOD_S);
        assert_eq!(m.collisions, 1);
        assert!((m.min_obstacle_clearance_m.unwrap() + 5.0).abs() < 1e-9);
    }

    #[test]
    fn virtual_structure_tracking_is_the_mean_of_the_slots() {
        let mut scenario = scenario_files::load("triangle").unwrap();
        scenario.formation.architecture = Architecture::VirtualStructure;
        // Every aircraft 3 m north of its slot: the virtual point is 3 m off, the slots too.
        let states = perfect(&scenario, 40.0, |_, row| {
            for s in row.iter_mut() {
                s.position_ned_m.x += 3.0;
            }
        });
        let m = compute(&scenario, &states, PERIOD_S);
        assert!((m.tracking_error_rms_m - 3.0).abs() < 1e-9);
        assert!((m.formation_error_rms_m - 3.0).abs() < 1e-9);
    }
}
