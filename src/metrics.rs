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
    /// Of it, the time no state was recorded (s): the sim was down, and its restart flew the
    /// aircraft on from their checkpoints; no figure covers it.
    pub unobserved_s: f64,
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

/// Where and when a run came closest: two aircraft to each other, and any aircraft to each
/// obstacle. What the figures enlarge and name; not part of the report.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Encounters {
    /// The closest two aircraft came (`None` with one aircraft).
    pub closest: Option<Encounter>,
    /// Per obstacle, the closest any aircraft came to its surface (`None` while every aircraft
    /// flew above it).
    pub passes: Vec<Option<Encounter>>,
}

impl Encounters {
    /// The closest pass of any obstacle.
    pub fn closest_pass(&self) -> Option<Encounter> {
        self.passes
            .iter()
            .flatten()
            .min_by(|a, b| a.distance_m.total_cmp(&b.distance_m))
            .copied()
    }
}

/// One closest approach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encounter {
    /// When (s).
    pub time_s: f64,
    /// The aircraft (of a pair, the lower index).
    pub aircraft: usize,
    /// The other aircraft of the pair, or the obstacle.
    pub other: usize,
    /// The distance (m): between the two aircraft, or from the obstacle's surface.
    pub distance_m: f64,
    /// Where (east, north; m): the pair's midpoint, or the aircraft.
    pub east_north_m: (f64, f64),
}

fn rms(sum_sq: f64, n: usize) -> f64 {
    if n == 0 {
        0.0
    } else {
        (sum_sq / n as f64).sqrt()
    }
}

/// Drops from the final window `last` the rows before `end` less [`WINDOW_S`].
fn trim_window(last: &mut std::collections::VecDeque<(f64, Vec<f64>)>, end: f64) {
    while last.front().is_some_and(|(t0, _)| *t0 < end - WINDOW_S) {
        last.pop_front();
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

/// Computes every figure from `states[k][i]` sampled every `sample_period_s`: [`Online`] fed
/// every row.
pub fn compute(scenario: &Scenario, states: &[Vec<VehicleState>], sample_period_s: f64) -> Metrics {
    let mut online = Online::new(scenario, sample_period_s);
    for row in states {
        online.push(row);
    }
    online.metrics()
}

/// The figures computed as the rows arrive, in memory that does not grow with the run: running
/// sums and extremes, and the formation errors of the last [`WINDOW_S`] (the final window, which
/// only the run's end places). Fed the rows of [`compute`], it gives the same figures to the bit.
#[derive(Debug, Clone)]
pub struct Online {
    scenario: Scenario,
    sample_period_s: f64,
    rows: usize,
    unobserved: usize,
    collisions: usize,
    in_collision: Vec<bool>,
    formation: (f64, usize, f64),
    tracking: (f64, usize),
    /// Per wingman (index 0 unused): sum of squares, count, largest.
    per: Vec<(f64, usize, f64)>,
    /// The rows that may still fall in the final window: (time, each wingman's error).
    last: std::collections::VecDeque<(f64, Vec<f64>)>,
    /// The closest approaches so far: the smallest separation and clearance are theirs.
    encounters: Encounters,
}

impl Online {
    /// Nothing recorded yet, of `scenario`'s aircraft sampled every `sample_period_s`.
    pub fn new(scenario: &Scenario, sample_period_s: f64) -> Self {
        let n = scenario.vehicles.len();
        Self {
            scenario: scenario.clone(),
            sample_period_s,
            rows: 0,
            unobserved: 0,
            collisions: 0,
            in_collision: vec![false; n * n + n * scenario.obstacles.len()],
            formation: (0.0, 0, 0.0),
            tracking: (0.0, 0),
            per: vec![(0.0, 0, 0.0); n],
            last: std::collections::VecDeque::with_capacity(
                (WINDOW_S / sample_period_s).ceil() as usize + 2,
            ),
            encounters: Encounters {
                closest: None,
                passes: vec![None; scenario.obstacles.len()],
            },
        }
    }

    /// Where and when the rows so far came closest.
    pub fn encounters(&self) -> &Encounters {
        &self.encounters
    }

    /// Rows taken so far, unobserved ones included.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Takes `rows` rows with no state (the sim was down): time goes on, no figure sees them.
    pub fn skip(&mut self, rows: u64) {
        self.rows += rows as usize;
        self.unobserved += rows as usize;
        trim_window(&mut self.last, self.rows as f64 * self.sample_period_s);
    }

    /// Takes the next row: every aircraft's state at time `rows() * sample_period_s`.
    pub fn push(&mut self, row: &[VehicleState]) {
        let scenario = &self.scenario;
        let n = scenario.vehicles.len().min(row.len());
        let t = self.rows as f64 * self.sample_period_s;
        self.rows += 1;
        for i in 0..n {
            for j in (i + 1)..n {
                let d = (row[i].position_ned_m - row[j].position_ned_m).norm();
                // A NaN distance is no approach (as `f64::min` would pass it over).
                if !d.is_nan() && self.encounters.closest.is_none_or(|c| d < c.distance_m) {
                    let mid = 0.5 * (row[i].position_ned_m + row[j].position_ned_m);
                    self.encounters.closest = Some(Encounter {
                        time_s: t,
                        aircraft: i,
                        other: j,
                        distance_m: d,
                        east_north_m: (mid.y, mid.x),
                    });
                }
                let now = d < Scenario::COLLISION_DISTANCE_M;
                let flag = &mut self.in_collision[i * n + j];
                if now && !*flag {
                    self.collisions += 1;
                }
                *flag = now;
            }
            for (o, obstacle) in scenario.obstacles.iter().enumerate() {
                let c = obstacle.clearance_m(&row[i].position_ned_m, t);
                let pass = &mut self.encounters.passes[o];
                if c.is_finite() && pass.is_none_or(|p| c < p.distance_m) {
                    let p = row[i].position_ned_m;
                    *pass = Some(Encounter {
                        time_s: t,
                        aircraft: i,
                        other: o,
                        distance_m: c,
                        east_north_m: (p.y, p.x),
                    });
                }
                let now = c < 0.0;
                let flag = &mut self.in_collision[n * n + i * scenario.obstacles.len() + o];
                if now && !*flag {
                    self.collisions += 1;
                }
                *flag = now;
            }
        }
        let settled = t >= WINDOW_S;
        let mut errors = Vec::with_capacity(n.saturating_sub(1));
        for i in 1..n {
            let e = (row[i].position_ned_m - slot_position(scenario, row, i, t)).norm();
            if settled {
                let f = &mut self.formation;
                f.0 += e * e;
                f.1 += 1;
                f.2 = f.2.max(e);
                let p = &mut self.per[i];
                p.0 += e * e;
                p.1 += 1;
                p.2 = p.2.max(e);
            }
            errors.push(e);
        }
        // The final window as it stands now: rows at or after the end less the window.
        let end = self.rows as f64 * self.sample_period_s;
        trim_window(&mut self.last, end);
        if t >= end - WINDOW_S {
            self.last.push_back((t, errors));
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
            self.tracking.0 += e * e;
            self.tracking.1 += 1;
        }
    }

    /// The figures of the rows taken so far.
    pub fn metrics(&self) -> Metrics {
        let n = self.scenario.vehicles.len();
        let (mut final_sum, mut final_n) = (0.0, 0usize);
        for (_, errors) in &self.last {
            for e in errors {
                final_sum += e * e;
                final_n += 1;
            }
        }
        Metrics {
            sim_time_s: self.rows as f64 * self.sample_period_s,
            unobserved_s: self.unobserved as f64 * self.sample_period_s,
            collisions: self.collisions,
            min_separation_m: self
                .encounters
                .closest
                .map_or(f64::INFINITY, |c| c.distance_m),
            // Above every obstacle all along (no pass): infinitely clear.
            min_obstacle_clearance_m: (!self.scenario.obstacles.is_empty()).then(|| {
                self.encounters
                    .closest_pass()
                    .map_or(f64::INFINITY, |p| p.distance_m)
            }),
            formation_error_rms_m: rms(self.formation.0, self.formation.1),
            formation_error_max_m: self.formation.2,
            formation_error_final_rms_m: rms(final_sum, final_n),
            tracking_error_rms_m: rms(self.tracking.0, self.tracking.1),
            wingmen: (1..n)
                .map(|i| WingmanError {
                    vehicle: i,
                    rms_m: rms(self.per[i].0, self.per[i].1),
                    max_m: self.per[i].2,
                })
                .collect(),
        }
    }
}

/// The figures of a run against time, one row per sample taken: what the plots draw. Rows can
/// be thinned to every other one ([`Series::keep_every_other`]), which is how a recording keeps
/// them in bounded memory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Simulated time of each row (s).
    pub time_s: Vec<f64>,
    /// `north_m[i]`, `east_m[i]`: vehicle i's position (m).
    pub north_m: Vec<Vec<f64>>,
    /// See [`Series::north_m`].
    pub east_m: Vec<Vec<f64>>,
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

impl Series {
    /// No rows yet, for `scenario`'s aircraft.
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_capacity(scenario, 0)
    }

    /// No rows yet, with room for `rows` in memory already touched: up to that many, the
    /// series' resident memory does not grow.
    pub fn with_capacity(scenario: &Scenario, rows: usize) -> Self {
        let n = scenario.vehicles.len();
        let column = || {
            let mut v = Vec::with_capacity(rows);
            // Written once, so the pages are resident from the start.
            v.resize(rows, 0.0);
            v.clear();
            v
        };
        let columns = |k: usize| (0..k).map(|_| column()).collect();
        Self {
            time_s: column(),
            north_m: columns(n),
            east_m: columns(n),
            altitude_m: columns(n),
            route_altitude_m: column(),
            formation_error_m: columns(n.saturating_sub(1)),
            min_separation_m: column(),
            min_obstacle_clearance_m: if scenario.obstacles.is_empty() {
                Vec::new()
            } else {
                column()
            },
        }
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// True with no row.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    /// Adds the row of `row`, every aircraft's state at time `t`, by the rules of [`compute`].
    pub fn push(&mut self, scenario: &Scenario, row: &[VehicleState], t: f64) {
        let n = self.altitude_m.len().min(row.len());
        self.time_s.push(t);
        for (i, s) in row.iter().enumerate().take(n) {
            self.north_m[i].push(s.position_ned_m.x);
            self.east_m[i].push(s.position_ned_m.y);
            self.altitude_m[i].push(s.altitude_m());
        }
        self.route_altitude_m
            .push(-scenario.route.at_time(t).position_ned_m.z);
        for i in 1..n {
            let e = (row[i].position_ned_m - slot_position(scenario, row, i, t)).norm();
            self.formation_error_m[i - 1].push(e);
        }
        let mut separation = f64::INFINITY;
        for i in 0..row.len() {
            for j in (i + 1)..row.len() {
                separation = separation.min((row[i].position_ned_m - row[j].position_ned_m).norm());
            }
        }
        self.min_separation_m.push(separation);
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
            self.min_obstacle_clearance_m.push(clearance);
        }
    }

    /// Drops every other row, keeping the first.
    pub fn keep_every_other(&mut self) {
        fn halve(v: &mut Vec<f64>) {
            let mut k = 0;
            v.retain(|_| {
                k += 1;
                k % 2 == 1
            });
        }
        halve(&mut self.time_s);
        halve(&mut self.route_altitude_m);
        halve(&mut self.min_separation_m);
        halve(&mut self.min_obstacle_clearance_m);
        for v in self
            .north_m
            .iter_mut()
            .chain(&mut self.east_m)
            .chain(&mut self.altitude_m)
            .chain(&mut self.formation_error_m)
        {
            halve(v);
        }
    }
}

/// The rows of [`Series`] from `states[k][i]` sampled every `sample_period_s`, one every
/// `every`-th sample.
pub fn series(
    scenario: &Scenario,
    states: &[Vec<VehicleState>],
    sample_period_s: f64,
    every: usize,
) -> Series {
    let mut out = Series::new(scenario);
    for (k, row) in states.iter().enumerate().step_by(every.max(1)) {
        out.push(scenario, row, k as f64 * sample_period_s);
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
