//! Scenarios: what to fly, with what, for how long. A scenario is a TOML file; this module parses
//! it (from a string: `shared` does no IO) and validates it into a [`Scenario`] that the launcher,
//! the plant, the autopilot and the MPC can trust without checking again.
//!
//! # The file format
//!
//! Units are in the key names; angles in files are degrees (`_deg`), in the validated structs
//! radians. Positions are metres north and east of the scenario origin, altitudes metres up.
//! Only `name`, `duration_s`, `[formation]` and `[route]` must be given; every other table, and
//! every key not marked *required* below, has the default shown. Unknown keys are errors.
//!
//! ```toml
//! name = "triangle"            # required; names the run in reports
//! duration_s = 240.0           # required; simulated seconds, > 0
//!
//! [aircraft]
//! model = "aerosonde"          # the only built-in (Beard & McLain's Aerosonde)
//! # [aircraft.params]          # optional: a full AircraftParams table replacing the model
//! # [aircraft.mismatch]        # optional: every plant off from the model its autopilot and
//! # mass = 1.0                 #   the MPC know, as factors in [0.5, 2]: mass (the inertias
//! # thrust = 1.0               #   with it) and propeller thrust
//!
//! # [[aircraft.vehicle]]       # optional: a vehicle that is another airframe
//! # index = 2                  # required: the vehicle, below vehicles.count, once
//! # model = "aerosonde"        # the model it starts from; [aircraft]'s without it
//! # params = { mass_kg = 13.5, propulsion = { max_voltage_v = 37.0 } }
//! #                            # keys of aircraft.params that differ for it (not gravity_mps2
//! #                            # or air_density_kgm3: they are the world's)
//! # mismatch = { mass = 1.2 }  # its own [aircraft.mismatch], in place of the one for all
//!
//! [formation]                  # required
//! shape = "triangle"           # required: triangle | line_abreast | column | custom
//! spacing_m = 35.0             # required for the built-in shapes, refused for custom
//! architecture = "leader_follower"   # leader_follower | virtual_structure
//! # offsets = [[0, 0, 0], [-30, -30, 0], [-30, 30, 0]]
//! #                            # custom only, one per vehicle: formation frame, x forward,
//! #                            # y right, z down (m); under leader_follower slot 0 is [0, 0, 0]
//!
//! [[formation.events]]         # optional, any number, in increasing time
//! at_s = 60.0                  # required, in [0, duration_s)
//! shape = "line_abreast"       # a new shape and/or spacing_m (or offsets, for custom); a key left
//! spacing_m = 40.0             # out keeps its value; the slots are laid out afresh
//! # description = "..."        # optional text for logs; one is made up otherwise
//!
//! [[formation.events]]
//! at_s = 120.0
//! swap = [1, 2]                # or: two vehicles exchange slots (not the leader, under
//!                              # leader_follower); alone, without shape, spacing or offsets
//!
//! [vehicles]
//! count = 3                    # 1 ..= MAX_VEHICLES (16)
//! # [[vehicles.initial]]       # optional, exactly `count` entries, vehicle 0 first; without
//! # north_m = 0.0              # them each vehicle starts in its slot around the route's point
//! # east_m = 0.0               # at t = 0, on the route's course at the route's speed
//! # altitude_m = 100.0
//! # course_deg = 0.0
//! # airspeed_mps = 25.0
//!
//! [route]                      # required
//! kind = "waypoints"           # required: waypoints | racetrack | figure_eight
//! turn_radius_m = 300.0        # waypoints, racetrack: fillet / semicircle radius, required
//! closed = false               # waypoints: join the last waypoint back to the first
//! waypoints = [                # waypoints, required: at least 2 (3 if closed)
//!     { north_m = 0.0, east_m = 0.0, altitude_m = 100.0, airspeed_mps = 25.0 },
//!     { north_m = 1500.0, east_m = 0.0, altitude_m = 100.0, airspeed_mps = 25.0 },
//!     { north_m = 1500.0, east_m = 1500.0, altitude_m = 150.0, airspeed_mps = 25.0 },
//! ]
//! # Racetrack: center_north_m, center_east_m (0), heading_deg (0: the first straight's course),
//! #   straight_length_m (required), turn_radius_m, altitude_m, airspeed_mps (required),
//! #   clockwise (true).
//! # Figure-eight: center_north_m, center_east_m (0), heading_deg (0: the course at the
//! #   crossing), loop_radius_m, altitude_m, airspeed_mps (required).
//!
//! [[obstacles]]                # optional, any number: vertical cylinders
//! north_m = 800.0              # required: centre at t = 0
//! east_m = 0.0                 # required
//! radius_m = 40.0              # required, > 0
//! # top_altitude_m = 150.0     # none: unbounded above
//! velocity_north_mps = 0.0     # constant drift of the cylinder
//! velocity_east_mps = 0.0
//!
//! [wind]
//! north_mps = 0.0              # steady wind, the direction it blows towards (NED)
//! east_mps = 0.0
//! down_mps = 0.0
//! gusts = "none"               # none | light | moderate (Dryden, MIL-F-8785C)
//! seed = 1                     # of the gust generator
//!
//! [rates]                      # each period a whole multiple of the one above it
//! physics_hz = 1000.0          # at most MAX_PHYSICS_HZ (100 kHz)
//! autopilot_hz = 200.0
//! mpc_hz = 10.0
//!
//! [mpc]
//! prediction_step_s = 0.5
//! horizon = 20                 # Np, 1 ..= MAX_HORIZON (200)
//! control_horizon = 10         # Nu, 1 ..= Np
//! constraint_horizon = 20      # Nc, 1 ..= Np
//! d_min_m = 10.0               # minimum separation, >= the 3 m collision distance
//! obstacle_margin_m = 10.0     # added to every obstacle's radius
//! slack_penalty = 1e4          # exact L1 penalty per metre of softened constraint
//! mode = "centralized"         # centralized | decentralized
//! qp_solver = "riccati"        # riccati (the stage-structured interior point) | clarabel
//! linear_solver = "qdldl"      # qdldl | faer: clarabel's KKT solver (see bench/)
//! # compute_delay_s = 0.005    # default one autopilot period; less than one MPC period
//! # neighbours = { range_m = 400.0, nearest = 4 }
//! #                            # decentralized: the aircraft each QP holds, those heard from
//! #                            # within range_m (> 0) at the plan's start, at most the nearest
//! #                            # `nearest` (1..=16); either or both. Default: every other one
//!
//! [mpc.weights]                # all >= 0, acceleration > 0
//! position = 1.0               # Q, position part
//! velocity = 0.5               # Q, velocity part
//! acceleration = 2.0           # R
//! terminal_position = 5.0      # P, position part
//! terminal_velocity = 2.5      # P, velocity part
//! vertical_scale = 1.0         # multiplies the vertical components of Q and P
//!
//! [mpc.bounds]
//! airspeed_min_mps = 18.0
//! airspeed_max_mps = 35.0
//! bank_max_deg = 30.0
//! climb_rate_max_mps = 5.0
//! accel_along_max_mps2 = 2.0
//! accel_vertical_max_mps2 = 2.0
//! altitude_min_m = 20.0
//! altitude_max_m = 1000.0
//!
//! [realtime]                   # the process stack's real-time setup (`formation run --rt`)
//! priorities = { sim = 70, autopilot = 80, mpc = 60 }   # SCHED_FIFO 1..=99 (these defaults)
//! # pin = { sim = 0, autopilot = 1, mpc = 1 }          # a CPU per process kind; none: unpinned
//!
//! # [links]                    # optional, decentralized only: the link model between the
//! #                            # aircraft's own computers, applied to the plans they exchange
//! #                            # (not to the sim's states and commands: sensors and servos)
//! # seed = 1                   # of every draw of the model
//! # latency_s = 0.0            # >= 0, plus a uniform jitter in [0, jitter_s)
//! # jitter_s = 0.0             # >= 0
//! # loss = 0.0                 # independent loss, in [0, 1]
//! # burst = { p_good_to_bad = 0.02, p_bad_to_good = 0.25, loss_good = 0.0, loss_bad = 1.0 }
//! #                            # Gilbert-Elliott, stepped once per sample: loss_good defaults
//! #                            # to 0, loss_bad to 1; p_bad_to_good > 0
//! # range_m = 1000.0           # nothing arrives from farther than this (> 0); none: no limit
//! #
//! # [[links.overrides]]        # optional, any number; a key left out keeps the table's value
//! # between = [0, 2]           # both ways; or `from = 0` and `to = 2`, one way
//! # latency_s = 0.3
//! ```
//!
//! Without `[links]`, every plan reaches every other aircraft by the next MPC cycle (the
//! shared-memory stack on one machine).
//!
//! # What validation checks
//!
//! Beyond the schema (types, required and unknown keys), every number must be finite, and speeds,
//! radii, spacings, rates, durations and the like positive. Then, against each other: the vehicle
//! count, the horizons (Nu, Nc within Np), the rates (whole multiples), the formation (slots,
//! base and after every event, at least `d_min_m` apart; counts of offsets and initial states;
//! event times), the route against the MPC's bounds (airspeeds and altitudes in their bands, turn
//! radii no tighter than the bank limit allows, R >= V^2 / (g tan bank_max), climb rates within
//! the limit), the formation against the route (every slot, in every turn, at a speed inside the
//! airspeed band with the steady wind from any side, and within the bank limit), and the starts
//! (no two vehicles closer than `d_min_m`, none within an obstacle's radius plus margin).
//!
//! Errors name the file, the line where there is one, and the field path
//! (`mpc.control_horizon`, `route.waypoints[2].airspeed_mps`), and say what is wrong. A text that
//! is not TOML gets line and column, and the key the error lies in where the parser could recover
//! it (`horizon = 2x0`), not where it cannot (a duplicate key, a key with no value).

mod airframes;
mod locate;
mod raw;
#[cfg(test)]
mod tests;

use crate::AircraftParams;
use crate::ParamsError;
use crate::aircraft::Airframe;
use crate::formation::{
    self, Architecture, FormationError, FormationShape, closest_pair, min_slot_distance,
    slot_to_ned,
};
use crate::route::{Route, RouteError, TurnSample, wrap_pi};
use crate::sensors::{SensorProblem, SensorSpec};
pub use airframes::MISMATCH_RANGE;
pub use links::LinkTable;
use links::{Burst, LinkError, LinkOverride, LinkParams};
use locate::{Locator, line_col};
use nalgebra::{Vector2, Vector3};
use raw::{
    RawBounds, RawFormation, RawMpc, RawRates, RawRealtime, RawRoute, RawScenario, RawVehicles,
    RawWind, RouteKind, RouteTiming,
};
use serde::{Deserialize, Serialize};
use std::fmt;
use thiserror::Error;

pub use crate::limits::{MAX_HORIZON, MAX_VEHICLES};

/// The fastest physics rate a scenario may ask for (Hz): a 10 us step, a hundred times finer than
/// the default 1 ms, which RK4 on this plant already resolves; faster only makes runs endless.
pub const MAX_PHYSICS_HZ: f64 = 100_000.0;

/// A validated scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    /// Name, for reports.
    pub name: String,
    /// Simulated duration (s).
    pub duration_s: f64,
    /// The airframe of every vehicle that `airframes` does not make another (validated).
    pub aircraft: AircraftParams,
    /// Each vehicle's airframe, in vehicle order: the model its autopilot and the MPC are
    /// designed from, and the plant that flies (`[[aircraft.vehicle]]`, `mismatch`).
    pub airframes: Vec<Airframe>,
    /// The formation at t = 0.
    pub formation: FormationSpec,
    /// Changes of the formation, in increasing time.
    pub events: Vec<FormationEvent>,
    /// Initial conditions, one per vehicle; vehicle 0 is the leader under leader-follower.
    pub vehicles: Vec<VehicleStart>,
    /// The reference trajectory.
    pub route: Route,
    /// Vertical cylinders to keep clear of.
    pub obstacles: Vec<Obstacle>,
    /// Steady wind and turbulence.
    pub wind: WindSpec,
    /// Loop rates.
    pub rates: Rates,
    /// Settings of the outer loop.
    pub mpc: MpcSettings,
    /// Real-time setup of the process stack.
    pub realtime: RealtimeSpec,
    /// The link model between the aircraft's own computers (decentralized); `None`: every
    /// plan reaches every aircraft by the next MPC cycle, as over shared memory.
    pub links: Option<LinkTable>,
    /// The sensors each aircraft navigates by (`[sensors]`); `None`: the controllers read the
    /// true state.
    pub sensors: Option<SensorSpec>,
}

/// Which other aircraft each aircraft's QP holds (decentralized, `mpc.neighbours`): every one it
/// knows of, or those within a range, or the nearest few, or the nearest few within a range.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct NeighbourRule {
    /// Only aircraft at most this far away (m) at the plan's start.
    pub range_m: Option<f64>,
    /// At most this many, the nearest first (ties to the lower index).
    pub nearest: Option<usize>,
}

impl NeighbourRule {
    /// Every aircraft: the rule without a range or a count.
    pub const ALL: Self = Self {
        range_m: None,
        nearest: None,
    };

    /// Whether it holds every aircraft.
    pub fn is_all(&self) -> bool {
        self.range_m.is_none() && self.nearest.is_none()
    }
}

/// A run whose settings ask for what only the decentralized mode has: names the setting.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error(
    "{0} models what each aircraft's own computer hears, which needs mpc.mode = \"decentralized\"; this run is centralized"
)]
pub struct NeedsDecentralized(pub &'static str);

/// One value per process kind of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct PerProcess<T> {
    /// sim_proc.
    pub sim: T,
    /// Every autopilot_proc.
    pub autopilot: T,
    /// Every mpc_proc.
    pub mpc: T,
}

impl<T: Copy> PerProcess<T> {
    /// The value for processes of `kind`.
    pub fn of(&self, kind: crate::samples::LoopKind) -> T {
        match kind {
            crate::samples::LoopKind::Sim => self.sim,
            crate::samples::LoopKind::Autopilot => self.autopilot,
            crate::samples::LoopKind::Mpc => self.mpc,
        }
    }
}

/// `[realtime]`: what `--rt` and pinning apply, unless the command line says otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct RealtimeSpec {
    /// SCHED_FIFO priorities (1..=99).
    pub priorities: PerProcess<i32>,
    /// The CPU of each process kind; `None`: the scheduler chooses.
    pub pin: Option<PerProcess<usize>>,
}

/// The highest CPU number a scenario may pin to (whether the machine has it is checked at launch).
pub const MAX_CPU: usize = 1023;

/// The formation at the start.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FormationSpec {
    /// Its shape.
    pub shape: FormationShape,
    /// Spacing of a built-in shape (m); for a custom shape, the smallest distance between two of
    /// its slots (0 for a single aircraft).
    pub spacing_m: f64,
    /// How it is held.
    pub architecture: Architecture,
    /// Resolved offsets, one per vehicle, in the formation frame (x forward, y right, z down; m).
    pub slots: Vec<Vector3<f64>>,
}

/// From `time_s` on, the formation's slots are `slots` (a change of shape, spacing or a swap of
/// two vehicles' slots).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FormationEvent {
    /// When it takes effect (s).
    pub time_s: f64,
    /// The slots from then on, one per vehicle (formation frame; m).
    pub slots: Vec<Vector3<f64>>,
    /// What changed, for logs and reports.
    pub description: String,
}

/// Where and how a vehicle starts: in trimmed, wings-level flight.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VehicleStart {
    /// Position north, east, down (m).
    pub position_ned_m: Vector3<f64>,
    /// Course over ground, in (-pi, pi] (rad).
    pub course_rad: f64,
    /// Heading (yaw), in (-pi, pi] (rad): the course, except on a route flown at airspeed in a
    /// crosswind, where the aircraft starts crabbed into the wind to track the course.
    pub heading_rad: f64,
    /// Airspeed (m/s).
    pub airspeed_mps: f64,
}

/// A vertical cylinder, possibly drifting at constant velocity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Obstacle {
    /// Centre north, east at t = 0 (m).
    pub center_ne_m: Vector2<f64>,
    /// Radius (m).
    pub radius_m: f64,
    /// Altitude of the top (m); `None`: unbounded above.
    pub top_altitude_m: Option<f64>,
    /// Velocity of the centre (m/s).
    pub velocity_ne_mps: Vector2<f64>,
}

impl Obstacle {
    /// Centre north, east at time `t_s` (m).
    pub fn center_at(&self, t_s: f64) -> Vector2<f64> {
        self.center_ne_m + self.velocity_ne_mps * t_s
    }

    /// Horizontal distance from the surface (m), negative inside; `f64::INFINITY` above the top.
    pub fn clearance_m(&self, position_ned_m: &Vector3<f64>, t_s: f64) -> f64 {
        if self
            .top_altitude_m
            .is_some_and(|top| -position_ned_m.z > top)
        {
            return f64::INFINITY;
        }
        (position_ned_m.xy() - self.center_at(t_s)).norm() - self.radius_m
    }
}

/// Turbulence intensity (Dryden, MIL-F-8785C low altitude).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GustLevel {
    /// No turbulence.
    None,
    /// Light turbulence.
    Light,
    /// Moderate turbulence.
    Moderate,
}

/// Wind over the whole scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindSpec {
    /// Steady wind, the direction it blows towards, NED (m/s).
    pub steady_ned_mps: Vector3<f64>,
    /// Turbulence.
    pub gusts: GustLevel,
    /// Seed of the gust generator.
    pub seed: u64,
}

/// Loop periods. Each is a whole multiple of the one below it: the autopilot period of the physics
/// step, the MPC period of the autopilot period (checked to 1e-9 relative).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rates {
    /// Physics (RK4) step (s).
    pub physics_step_s: f64,
    /// Autopilot period (s).
    pub autopilot_period_s: f64,
    /// MPC period (s).
    pub mpc_period_s: f64,
}

impl Rates {
    /// Physics steps per autopilot period (the whole number the validation checked).
    pub fn physics_steps_per_autopilot_period(&self) -> u64 {
        (self.autopilot_period_s / self.physics_step_s).round() as u64
    }

    /// Autopilot periods per MPC period (the whole number the validation checked).
    pub fn autopilot_periods_per_mpc_period(&self) -> u64 {
        (self.mpc_period_s / self.autopilot_period_s).round() as u64
    }
}

/// The direct solver clarabel factors each interior-point iteration's KKT system with.
///
/// QDLDL is the default: on the QPs `bench` records (3 to 9 aircraft, Np 10 to 40, both modes;
/// BENCHMARKS.md) the two are within about 20 % of each other, either way, everywhere but for 9
/// aircraft centralized, where faer is 7 to 8 times slower. A machine where faer wins can say
/// so in its scenario.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinearSolver {
    /// QDLDL: clarabel's own sparse LDL' (AMD ordering, no supernodes).
    #[default]
    Qdldl,
    /// faer's sparse LDL' (supernodal where the fill allows).
    Faer,
}

/// The solver of the MPC's QP.
///
/// `riccati`, the default, solves the QP in stage form by a Riccati-recursion interior point
/// (`lib/stage_qp`), whose cost grows linearly with the horizon, each cycle starting from the
/// last cycle's solution; it ignores `linear_solver`. `clarabel` solves the same QP as one
/// sparse problem, with the KKT solver `linear_solver`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum QpSolver {
    /// Clarabel, with its KKT solver `linear_solver`.
    Clarabel,
    /// The stage-structured Riccati interior point.
    #[default]
    Riccati,
}

/// One QP for the formation, or one per aircraft.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MpcMode {
    /// One QP for the whole formation.
    Centralized,
    /// One QP per aircraft, its neighbours' latest predicted paths as constraints.
    Decentralized,
}

/// Weights of the MPC cost (paper eq. 4): stage weights Q (position, velocity) and R
/// (acceleration), terminal weight P.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcWeights {
    /// Q, on position error (1/m^2).
    pub position: f64,
    /// Q, on velocity error (s^2/m^2).
    pub velocity: f64,
    /// R, on the acceleration input (s^4/m^2).
    pub acceleration: f64,
    /// P, on the terminal position error (1/m^2).
    pub terminal_position: f64,
    /// P, on the terminal velocity error (s^2/m^2).
    pub terminal_velocity: f64,
    /// Multiplies the vertical components of Q and P.
    pub vertical_scale: f64,
}

impl Default for MpcWeights {
    fn default() -> Self {
        Self {
            position: 1.0,
            velocity: 0.5,
            acceleration: 2.0,
            terminal_position: 5.0,
            terminal_velocity: 2.5,
            vertical_scale: 1.0,
        }
    }
}

/// Bounds on the MPC's inputs and outputs (paper eq. 3), chosen so that every plan is one the
/// aircraft under its autopilot can fly.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MpcBounds {
    /// Lowest airspeed (m/s).
    pub airspeed_min_mps: f64,
    /// Highest airspeed (m/s).
    pub airspeed_max_mps: f64,
    /// Largest bank angle (rad); limits the turn rate to g tan(bank) / V.
    pub bank_max_rad: f64,
    /// Largest |climb rate| (m/s).
    pub climb_rate_max_mps: f64,
    /// Largest |acceleration| along the path (m/s^2).
    pub accel_along_max_mps2: f64,
    /// Largest |vertical acceleration| (m/s^2).
    pub accel_vertical_max_mps2: f64,
    /// Lowest altitude (m).
    pub altitude_min_m: f64,
    /// Highest altitude (m).
    pub altitude_max_m: f64,
}

/// Settings of the outer loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MpcSettings {
    /// Prediction step (s).
    pub prediction_step_s: f64,
    /// Prediction horizon Np (steps).
    pub horizon: usize,
    /// Control horizon Nu, 1..=Np (steps).
    pub control_horizon: usize,
    /// Constraint horizon Nc, 1..=Np (steps).
    pub constraint_horizon: usize,
    /// Cost weights.
    pub weights: MpcWeights,
    /// Input and output bounds.
    pub bounds: MpcBounds,
    /// Minimum separation between two aircraft (m).
    pub d_min_m: f64,
    /// Margin added to every obstacle's radius (m).
    pub obstacle_margin_m: f64,
    /// Exact (L1) penalty per metre of softened constraint.
    pub slack_penalty: f64,
    /// Centralized or decentralized.
    pub mode: MpcMode,
    /// Clarabel's KKT solver.
    pub linear_solver: LinearSolver,
    /// The QP's solver.
    pub qp_solver: QpSolver,
    /// The MPC plans from the state predicted this far ahead, when its command takes effect (s).
    pub compute_delay_s: f64,
    /// Which other aircraft each aircraft's QP holds (decentralized).
    pub neighbours: NeighbourRule,
}

/// A scenario that cannot be loaded.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ScenarioError {
    /// The text is not TOML, or does not fit the schema (an unknown key, a wrong type, a missing
    /// key).
    #[error("{file}:{line}:{column}: {}{message}", field_prefix(.field))]
    Parse {
        /// The file name given.
        file: String,
        /// Line (from 1).
        line: usize,
        /// Column (from 1, in characters).
        column: usize,
        /// The key path the error is at, where it is known.
        field: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// The text fits the schema but a value is not acceptable.
    #[error("{file}{}: `{field}` {problem}", line_suffix(.line))]
    Invalid {
        /// The file name given.
        file: String,
        /// Line of the field (or of the nearest enclosing key present), where it is known.
        line: Option<usize>,
        /// The key path, e.g. `mpc.control_horizon`.
        field: String,
        /// What is wrong with it (boxed: the error travels up every validation step, and the
        /// common case, success, should not pay for its size).
        problem: Box<Problem>,
    },
}

fn field_prefix(field: &Option<String>) -> String {
    field.as_ref().map_or(String::new(), |f| format!("`{f}`: "))
}

fn line_suffix(line: &Option<usize>) -> String {
    line.map_or(String::new(), |l| format!(":{l}"))
}

impl ScenarioError {
    /// The key path the error is about, where it is known.
    pub fn field(&self) -> Option<&str> {
        match self {
            ScenarioError::Parse { field, .. } => field.as_deref(),
            ScenarioError::Invalid { field, .. } => Some(field),
        }
    }

    /// What is wrong, for a semantic error.
    pub fn problem(&self) -> Option<&Problem> {
        match self {
            ScenarioError::Parse { .. } => None,
            ScenarioError::Invalid { problem, .. } => Some(problem),
        }
    }

    /// The line the error is at, where it is known.
    pub fn line(&self) -> Option<usize> {
        match self {
            ScenarioError::Parse { line, .. } => Some(*line),
            ScenarioError::Invalid { line, .. } => *line,
        }
    }
}

/// What is wrong with a value. The message reads after the field's name.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Problem {
    /// NaN or infinite.
    #[error("is not a finite number")]
    NotFinite,
    /// Zero or negative where only positive values make sense.
    #[error("must be positive, got {value}")]
    NotPositive {
        /// The value given.
        value: f64,
    },
    /// Negative where only zero or more makes sense.
    #[error("must not be negative, got {value}")]
    Negative {
        /// The value given.
        value: f64,
    },
    /// An empty text.
    #[error("must not be empty")]
    Empty,
    /// A number outside the values allowed.
    #[error("is {value}, must be {allowed}")]
    OutOfRange {
        /// The value given.
        value: f64,
        /// What is allowed, in words.
        allowed: String,
    },
    /// A count outside its range.
    #[error("is {value}, must be in {min}..={max}{why}")]
    CountOutOfRange {
        /// The value given.
        value: usize,
        /// Smallest allowed.
        min: usize,
        /// Largest allowed.
        max: usize,
        /// Where the limit comes from, if from another field (starts with a space).
        why: String,
    },
    /// A list whose length must equal the vehicle count.
    #[error("has {got} entries but vehicles.count is {expected}")]
    CountMismatch {
        /// The vehicle count.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// A key the file must give in this context.
    #[error("is required {context}")]
    Required {
        /// When it is required, e.g. `for route kind racetrack`.
        context: String,
    },
    /// A key that does not belong in this context.
    #[error("does not apply {context}")]
    NotApplicable {
        /// The context, e.g. `to route kind figure_eight`.
        context: String,
    },
    /// A loop period that is not a whole multiple of the one it is stepped by.
    #[error(
        "gives a period of {period_s:.6} s, not a whole multiple of the {base} of {base_s:.6} s"
    )]
    NotMultiple {
        /// The period (s).
        period_s: f64,
        /// The period it must be a multiple of (s).
        base_s: f64,
        /// What that period is.
        base: &'static str,
    },
    /// Two slots of a formation closer than the minimum separation.
    #[error(
        "puts slots {a} and {b} {distance_m:.2} m apart, closer than mpc.d_min_m ({d_min_m} m)"
    )]
    SlotsTooClose {
        /// One slot.
        a: usize,
        /// The other.
        b: usize,
        /// Their distance (m).
        distance_m: f64,
        /// The minimum separation (m).
        d_min_m: f64,
    },
    /// Under leader-follower, slot 0 is the leader and defines the formation frame.
    #[error(
        "gives slot 0 the offset [{}, {}, {}]; under leader_follower slot 0 is the leader's and \
         must be [0, 0, 0]", .offset[0], .offset[1], .offset[2]
    )]
    LeaderSlotNotOrigin {
        /// The offset given (m).
        offset: [f64; 3],
    },
    /// A swap that does not name two different vehicles.
    #[error(
        "is [{i}, {j}]; a swap names two different vehicles, each below vehicles.count ({count})"
    )]
    BadSwap {
        /// First index.
        i: usize,
        /// Second index.
        j: usize,
        /// The vehicle count.
        count: usize,
    },
    /// A swap that moves the leader of a leader-follower formation.
    #[error(
        "moves vehicle 0, the leader; under leader_follower the leader's slot defines the frame"
    )]
    SwapsLeader,
    /// An event that changes nothing.
    #[error("changes nothing: give shape, spacing_m or offsets, or swap")]
    EmptyEvent,
    /// An event time outside the run.
    #[error("is {value} s, outside [0, duration_s = {duration_s}) s")]
    EventTimeOutsideRun {
        /// The time given (s).
        value: f64,
        /// The run's duration (s).
        duration_s: f64,
    },
    /// An event not after the one before it.
    #[error(
        "is {value} s, not after the previous event at {previous} s; list events in time order"
    )]
    EventsUnsorted {
        /// The time given (s).
        value: f64,
        /// The previous event's time (s).
        previous: f64,
    },
    /// A speed outside the MPC's airspeed band.
    #[error("is {value} m/s, outside the airspeed band [{min}, {max}] m/s of mpc.bounds")]
    AirspeedOutsideBand {
        /// The speed (m/s).
        value: f64,
        /// Lower end of the band (m/s).
        min: f64,
        /// Upper end (m/s).
        max: f64,
    },
    /// An altitude outside the MPC's altitude band.
    #[error("is {value} m, outside the altitude band [{min}, {max}] m of mpc.bounds")]
    AltitudeOutsideBand {
        /// The altitude (m).
        value: f64,
        /// Lower end (m).
        min: f64,
        /// Upper end (m).
        max: f64,
    },
    /// A turn tighter than the bank limit allows at its speed.
    #[error(
        "is {radius_m} m, tighter than the {min_radius_m:.1} m that {speed_mps} m/s{} allows \
         with mpc.bounds.bank_max_deg = {bank_max_deg:.1}: R >= V^2 / (g tan bank_max)",
        at_waypoint(.waypoint)
    )]
    TurnTooTight {
        /// The radius (m).
        radius_m: f64,
        /// The speed flown in the turn (m/s).
        speed_mps: f64,
        /// The tightest radius at that speed (m).
        min_radius_m: f64,
        /// The bank limit (deg).
        bank_max_deg: f64,
        /// The waypoint whose fillet it is, for waypoint routes.
        waypoint: Option<usize>,
    },
    /// A climb or descent steeper than the climb-rate limit.
    #[error(
        "asks for a vertical rate of {rate_mps:.2} m/s, above mpc.bounds.climb_rate_max_mps \
         ({max_mps} m/s); spread the altitude change over a longer leg"
    )]
    ClimbTooSteep {
        /// The vertical rate (m/s).
        rate_mps: f64,
        /// The limit (m/s).
        max_mps: f64,
    },
    /// The steady wind takes the airspeed out of the band on the route.
    #[error(
        "of {wind_mps:.1} m/s, against or behind the route's {speed_mps} m/s, needs airspeeds \
         outside the band [{min}, {max}] m/s of mpc.bounds"
    )]
    WindOutsideBand {
        /// Horizontal wind speed (m/s).
        wind_mps: f64,
        /// Route speed (m/s).
        speed_mps: f64,
        /// Lower end of the band (m/s).
        min: f64,
        /// Upper end (m/s).
        max: f64,
    },
    /// On a route flown at airspeed, a slot (or the reference itself) that would fly outside the
    /// airspeed band somewhere in a turn, in the steady wind.
    #[error(
        "puts {} at {airspeed_mps:.1} m/s of airspeed on course {course_deg:.0} deg in the \
         {radius_m} m turn{} with the {wind_mps:.1} m/s wind, {by_mps:.1} m/s outside the band \
         [{min}, {max}] m/s of mpc.bounds; widen the route's turns or tighten the formation",
        who(.slot),
        at_waypoint(.waypoint)
    )]
    AirspeedInWind {
        /// The slot; `None` for the reference itself.
        slot: Option<usize>,
        /// Its airspeed there (m/s).
        airspeed_mps: f64,
        /// The course over ground there (deg, clockwise from north).
        course_deg: f64,
        /// The turn's radius (m).
        radius_m: f64,
        /// Horizontal steady wind (m/s).
        wind_mps: f64,
        /// How far outside the band (m/s).
        by_mps: f64,
        /// Lower end of the band (m/s).
        min: f64,
        /// Upper end (m/s).
        max: f64,
        /// The waypoint whose fillet it is, for waypoint routes.
        waypoint: Option<usize>,
    },
    /// On a route flown at airspeed, a slot (or the reference itself) that would need more bank
    /// than the limit somewhere in a turn, in the steady wind.
    #[error(
        "puts {} on {bank_deg:.1} deg of bank on course {course_deg:.0} deg in the {radius_m} m \
         turn{} with the {wind_mps:.1} m/s wind, {by_deg:.1} deg above \
         mpc.bounds.bank_max_deg ({bank_max_deg:.1}); widen the route's turns or slow it{}",
        who(.slot),
        at_waypoint(.waypoint),
        if .slot.is_some() { ", or tighten the formation" } else { "" }
    )]
    BankInWind {
        /// The slot; `None` for the reference itself.
        slot: Option<usize>,
        /// The bank needed (deg).
        bank_deg: f64,
        /// How far above the limit (deg).
        by_deg: f64,
        /// The course over ground there (deg, clockwise from north).
        course_deg: f64,
        /// The turn's radius (m).
        radius_m: f64,
        /// Horizontal steady wind (m/s).
        wind_mps: f64,
        /// The bank limit (deg).
        bank_max_deg: f64,
        /// The waypoint whose fillet it is, for waypoint routes.
        waypoint: Option<usize>,
    },
    /// In some turn of the route a slot moves too slowly or too fast for the airspeed band.
    #[error(
        "puts slot {slot} at {slot_speed_mps:.1} m/s over the ground in the {radius_m} m turn{} \
         ({wind_mps:.1} m/s of wind either way), outside the airspeed band [{min}, {max}] m/s of \
         mpc.bounds; widen the route's turns or tighten the formation",
        at_waypoint(.waypoint)
    )]
    SlotSpeedInTurn {
        /// The slot.
        slot: usize,
        /// The route's turn radius (m).
        radius_m: f64,
        /// The slot's ground speed in the turn (m/s).
        slot_speed_mps: f64,
        /// Horizontal steady wind (m/s).
        wind_mps: f64,
        /// Lower end of the band (m/s).
        min: f64,
        /// Upper end (m/s).
        max: f64,
        /// The waypoint whose fillet it is, for waypoint routes.
        waypoint: Option<usize>,
    },
    /// In some turn of the route a slot needs more bank than the limit.
    #[error(
        "puts slot {slot} on a turn needing {bank_deg:.1} deg of bank in the {radius_m} m turn{}, \
         above mpc.bounds.bank_max_deg ({bank_max_deg:.1}); widen the route's turns or tighten the \
         formation",
        at_waypoint(.waypoint)
    )]
    SlotBankInTurn {
        /// The slot.
        slot: usize,
        /// The route's turn radius (m).
        radius_m: f64,
        /// Bank the slot's circle needs (deg).
        bank_deg: f64,
        /// The limit (deg).
        bank_max_deg: f64,
        /// The waypoint whose fillet it is, for waypoint routes.
        waypoint: Option<usize>,
    },
    /// Two vehicles start closer than the minimum separation.
    #[error(
        "puts vehicles {a} and {b} {distance_m:.2} m apart at the start, closer than mpc.d_min_m \
         ({d_min_m} m)"
    )]
    VehiclesTooClose {
        /// One vehicle.
        a: usize,
        /// The other.
        b: usize,
        /// Their distance (m).
        distance_m: f64,
        /// The minimum separation (m).
        d_min_m: f64,
    },
    /// A vehicle starts inside an obstacle or its margin.
    #[error(
        "has vehicle {vehicle} start {clearance_m:.1} m from its surface, inside \
         mpc.obstacle_margin_m ({margin_m} m)"
    )]
    StartsInsideObstacle {
        /// The vehicle.
        vehicle: usize,
        /// Its distance from the surface (m; negative inside).
        clearance_m: f64,
        /// The margin (m).
        margin_m: f64,
    },
    /// A lower bound not below its upper bound.
    #[error("is {max}, not above {min_field} ({min})")]
    BoundsInverted {
        /// The upper bound given.
        max: f64,
        /// The lower bound's field.
        min_field: &'static str,
        /// The lower bound given.
        min: f64,
    },
    /// The route cannot be built.
    #[error("does not make a flyable route: {0}")]
    Route(RouteError),
    /// A sensor parameter that no sensor can have.
    #[error("{0}")]
    Sensor(SensorProblem),
    /// The formation cannot be laid out.
    #[error("does not make a formation: {0}")]
    Formation(FormationError),
    /// The aircraft parameters are not physical.
    #[error("does not describe a real aircraft: {0}")]
    Aircraft(ParamsError),
    /// A key that the table it is in does not have.
    #[error("is not a key here; the keys here are: {known}")]
    UnknownKey {
        /// The keys the table has, comma-separated.
        known: String,
    },
    /// A value of the wrong kind.
    #[error("must be {expected}")]
    WrongType {
        /// What it must be, in words.
        expected: &'static str,
    },
    /// A key of the world, not of one airframe.
    #[error(
        "describes the world the aircraft fly in, the same for every vehicle: set it in \
         [aircraft.params]"
    )]
    WorldKey,
    /// A vehicle given its own airframe twice.
    #[error("names a vehicle that aircraft.vehicle[{earlier}] already names")]
    VehicleNamedTwice {
        /// The entry that named it first.
        earlier: usize,
    },
    /// A table that could not be read back into its type.
    #[error("cannot be read: {0}")]
    Unreadable(String),
}

fn at_waypoint(waypoint: &Option<usize>) -> String {
    waypoint.map_or(String::new(), |w| format!(" at waypoint {w}"))
}

fn who(slot: &Option<usize>) -> String {
    slot.map_or("the route's reference".into(), |s| format!("slot {s}"))
}

impl Scenario {
    /// Distance below which two aircraft count as collided (m): 3.0, the same in every scenario.
    pub const COLLISION_DISTANCE_M: f64 = 3.0;

    /// Parses and validates a scenario. `file_name` is only used in error messages.
    pub fn from_toml_str(
        text: &str,
        file_name: &str,
    ) -> std::result::Result<Scenario, ScenarioError> {
        let raw: RawScenario =
            toml::from_str(text).map_err(|e| parse_error(text, file_name, &e))?;
        let cx = Ctx {
            file: file_name,
            loc: Locator::new(text),
        };
        build(&cx, raw)
    }

    /// The formation slots in force at time `t_s` (the base formation, or the latest event at or
    /// before `t_s`).
    pub fn slots_at(&self, t_s: f64) -> &[Vector3<f64>] {
        self.events
            .iter()
            .rev()
            .find(|e| e.time_s <= t_s)
            .map_or(&self.formation.slots, |e| &e.slots)
    }

    /// Number of vehicles.
    pub fn vehicle_count(&self) -> usize {
        self.vehicles.len()
    }

    /// Whether the settings that only the decentralized mode has (`[links]`, `mpc.neighbours`)
    /// fit the mode: check it again after a `--mode` that overrides the file's.
    pub fn check_mode(&self) -> std::result::Result<(), NeedsDecentralized> {
        if self.mpc.mode == MpcMode::Decentralized {
            Ok(())
        } else if self.links.is_some() {
            Err(NeedsDecentralized("[links]"))
        } else if !self.mpc.neighbours.is_all() {
            Err(NeedsDecentralized("mpc.neighbours"))
        } else {
            Ok(())
        }
    }
}

fn parse_error(text: &str, file: &str, e: &toml::de::Error) -> ScenarioError {
    let span = e.span();
    let offset = span.as_ref().map_or(0, |s| s.start);
    let (line, column) = line_col(text, offset);
    // An empty span is the parser speaking of the document as a whole (a missing top-level key);
    // its message names the key, and there is no key at that offset to name.
    let field = match span {
        Some(s) if !s.is_empty() => Locator::new(text).path_at(offset),
        _ => None,
    };
    ScenarioError::Parse {
        file: file.to_string(),
        line,
        column,
        field,
        message: e.message().trim().to_string(),
    }
}

/// What validation needs to word an error.
struct Ctx<'a> {
    file: &'a str,
    loc: Locator<'a>,
}

type Result<T> = std::result::Result<T, ScenarioError>;

impl Ctx<'_> {
    fn err(&self, field: &str, problem: Problem) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_string(),
            line: self.loc.line_of(field),
            field: field.to_string(),
            problem: Box::new(problem),
        }
    }

    fn finite(&self, field: &str, value: f64) -> Result<f64> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.err(field, Problem::NotFinite))
        }
    }

    fn positive(&self, field: &str, value: f64) -> Result<f64> {
        if self.finite(field, value)? > 0.0 {
            Ok(value)
        } else {
            Err(self.err(field, Problem::NotPositive { value }))
        }
    }

    fn non_negative(&self, field: &str, value: f64) -> Result<f64> {
        if self.finite(field, value)? >= 0.0 {
            Ok(value)
        } else {
            Err(self.err(field, Problem::Negative { value }))
        }
    }

    fn in_band(&self, field: &str, value: f64, b: &MpcBounds) -> Result<f64> {
        if (b.airspeed_min_mps..=b.airspeed_max_mps).contains(&value) {
            Ok(value)
        } else {
            Err(self.err(
                field,
                Problem::AirspeedOutsideBand {
                    value,
                    min: b.airspeed_min_mps,
                    max: b.airspeed_max_mps,
                },
            ))
        }
    }

    fn altitude_in_band(&self, field: &str, value: f64, b: &MpcBounds) -> Result<f64> {
        if (b.altitude_min_m..=b.altitude_max_m).contains(&value) {
            Ok(value)
        } else {
            Err(self.err(
                field,
                Problem::AltitudeOutsideBand {
                    value,
                    min: b.altitude_min_m,
                    max: b.altitude_max_m,
                },
            ))
        }
    }
}

fn build(cx: &Ctx<'_>, raw: RawScenario) -> Result<Scenario> {
    let name = raw.name.trim();
    if name.is_empty() {
        return Err(cx.err("name", Problem::Empty));
    }
    let duration_s = cx.positive("duration_s", raw.duration_s)?;
    let aircraft = airframes::base(cx, &raw.aircraft)?;
    let rates = rates(cx, &raw.rates)?;
    let mpc = mpc(cx, &raw.mpc, &raw.rates, &rates)?;
    let count = raw.vehicles.count;
    if !(1..=MAX_VEHICLES).contains(&count) {
        return Err(cx.err(
            "vehicles.count",
            Problem::CountOutOfRange {
                value: count,
                min: 1,
                max: MAX_VEHICLES,
                why: String::new(),
            },
        ));
    }
    let airframes = airframes::airframes(cx, &raw.aircraft, &aircraft, count)?;
    let (formation, formation_field, events) =
        formation_and_events(cx, &raw.formation, count, duration_s, &mpc)?;
    let wind = wind(cx, &raw.wind)?;
    let route = route(cx, &raw.route, &mpc, &aircraft, &wind)?;
    let slot_sets = std::iter::once((formation_field, &formation.slots)).chain(
        events
            .iter()
            .enumerate()
            .map(|(k, e)| (format!("formation.events[{k}]"), &e.slots)),
    );
    check_formation_flyable(cx, &route, slot_sets, &mpc, &aircraft, &wind)?;
    let obstacles = obstacles(cx, &raw.obstacles)?;
    let vehicles = vehicles(cx, &raw.vehicles, &formation.slots, &route, &mpc)?;
    check_starts(cx, &raw.vehicles, &vehicles, &obstacles, &mpc)?;
    Ok(Scenario {
        name: name.to_string(),
        duration_s,
        aircraft,
        airframes,
        formation,
        events,
        vehicles,
        route,
        obstacles,
        wind,
        rates,
        mpc,
        realtime: realtime(cx, &raw.realtime)?,
        links: links(cx, raw.links.as_ref(), count)?,
        sensors: match &raw.sensors {
            None => None,
            Some(spec) => {
                spec.check(rates.autopilot_period_s)
                    .map_err(|(key, problem)| {
                        cx.err(&format!("sensors.{key}"), Problem::Sensor(problem))
                    })?;
                Some(spec.clone())
            }
        },
    })
    .and_then(|s| match s.check_mode() {
        // The file's own mode must allow its decentralized settings (a `--mode` given later is
        // checked again by `Scenario::check_mode`).
        Err(NeedsDecentralized(what)) => Err(cx.err(
            if what == "[links]" {
                "links"
            } else {
                "mpc.neighbours"
            },
            Problem::NotApplicable {
                context: "to mpc.mode = \"centralized\": it models what each aircraft's own \
                          computer hears (decentralized)"
                    .into(),
            },
        )),
        Ok(()) => Ok(s),
    })
}

fn realtime(cx: &Ctx<'_>, raw: &RawRealtime) -> Result<RealtimeSpec> {
    // A whole number in min..=max, or an error naming `what` is allowed.
    let whole = |field: &str, value: i64, min: usize, max: usize, what: &str| -> Result<usize> {
        usize::try_from(value)
            .ok()
            .filter(|v| (min..=max).contains(v))
            .ok_or_else(|| {
                cx.err(
                    field,
                    Problem::OutOfRange {
                        value: value as f64,
                        allowed: format!("{what} in {min}..={max}"),
                    },
                )
            })
    };
    let priority =
        |field: &str, v: i64| whole(field, v, 1, 99, "a SCHED_FIFO priority").map(|v| v as i32);
    let cpu = |field: &str, v: i64| whole(field, v, 0, MAX_CPU, "a CPU number");
    let p = &raw.priorities;
    Ok(RealtimeSpec {
        priorities: PerProcess {
            sim: priority("realtime.priorities.sim", p.sim)?,
            autopilot: priority("realtime.priorities.autopilot", p.autopilot)?,
            mpc: priority("realtime.priorities.mpc", p.mpc)?,
        },
        pin: match &raw.pin {
            None => None,
            Some(pin) => Some(PerProcess {
                sim: cpu("realtime.pin.sim", pin.sim)?,
                autopilot: cpu("realtime.pin.autopilot", pin.autopilot)?,
                mpc: cpu("realtime.pin.mpc", pin.mpc)?,
            }),
        },
    })
}

/// Whether `period` is a whole multiple (at least one) of `base`, to 1e-9 relative: frequencies
/// in hertz rarely give periods that divide exactly in binary floating point.
fn whole_multiple(period: f64, base: f64) -> bool {
    let ratio = period / base;
    let n = ratio.round();
    n >= 1.0 && (ratio - n).abs() <= 1e-9 * ratio
}

fn rates(cx: &Ctx<'_>, raw: &RawRates) -> Result<Rates> {
    let physics_hz = cx.positive("rates.physics_hz", raw.physics_hz)?;
    if physics_hz > MAX_PHYSICS_HZ {
        return Err(cx.err(
            "rates.physics_hz",
            Problem::OutOfRange {
                value: physics_hz,
                allowed: format!("at most {MAX_PHYSICS_HZ} Hz"),
            },
        ));
    }
    let autopilot_hz = cx.positive("rates.autopilot_hz", raw.autopilot_hz)?;
    let mpc_hz = cx.positive("rates.mpc_hz", raw.mpc_hz)?;
    let rates = Rates {
        physics_step_s: 1.0 / physics_hz,
        autopilot_period_s: 1.0 / autopilot_hz,
        mpc_period_s: 1.0 / mpc_hz,
    };
    if !whole_multiple(rates.autopilot_period_s, rates.physics_step_s) {
        return Err(cx.err(
            "rates.autopilot_hz",
            Problem::NotMultiple {
                period_s: rates.autopilot_period_s,
                base_s: rates.physics_step_s,
                base: "physics step (rates.physics_hz)",
            },
        ));
    }
    if !whole_multiple(rates.mpc_period_s, rates.autopilot_period_s) {
        return Err(cx.err(
            "rates.mpc_hz",
            Problem::NotMultiple {
                period_s: rates.mpc_period_s,
                base_s: rates.autopilot_period_s,
                base: "autopilot period (rates.autopilot_hz)",
            },
        ));
    }
    Ok(rates)
}

fn mpc(cx: &Ctx<'_>, raw: &RawMpc, raw_rates: &RawRates, rates: &Rates) -> Result<MpcSettings> {
    let prediction_step_s = cx.positive("mpc.prediction_step_s", raw.prediction_step_s)?;
    let np = raw.horizon;
    let horizon_check = |field: &str, value: usize, max: usize, why: &str| {
        if (1..=max).contains(&value) {
            Ok(value)
        } else {
            Err(cx.err(
                field,
                Problem::CountOutOfRange {
                    value,
                    min: 1,
                    max,
                    why: why.to_string(),
                },
            ))
        }
    };
    horizon_check("mpc.horizon", np, MAX_HORIZON, "")?;
    let nu = horizon_check(
        "mpc.control_horizon",
        raw.control_horizon,
        np,
        " (mpc.horizon)",
    )?;
    let nc = horizon_check(
        "mpc.constraint_horizon",
        raw.constraint_horizon,
        np,
        " (mpc.horizon)",
    )?;
    let w = raw.weights;
    for (name, value) in [
        ("position", w.position),
        ("velocity", w.velocity),
        ("terminal_position", w.terminal_position),
        ("terminal_velocity", w.terminal_velocity),
        ("vertical_scale", w.vertical_scale),
    ] {
        cx.non_negative(&format!("mpc.weights.{name}"), value)?;
    }
    // R > 0 makes the QP strictly convex in the inputs, so its solution is unique.
    cx.positive("mpc.weights.acceleration", w.acceleration)?;
    let bounds = bounds(cx, &raw.bounds)?;
    let d_min_m = cx.finite("mpc.d_min_m", raw.d_min_m)?;
    if d_min_m < Scenario::COLLISION_DISTANCE_M {
        return Err(cx.err(
            "mpc.d_min_m",
            Problem::OutOfRange {
                value: d_min_m,
                allowed: format!(
                    "at least the collision distance, {} m",
                    Scenario::COLLISION_DISTANCE_M
                ),
            },
        ));
    }
    let obstacle_margin_m = cx.non_negative("mpc.obstacle_margin_m", raw.obstacle_margin_m)?;
    let slack_penalty = cx.positive("mpc.slack_penalty", raw.slack_penalty)?;
    let compute_delay_s = match raw.compute_delay_s {
        Some(d) => cx.non_negative("mpc.compute_delay_s", d)?,
        None => rates.autopilot_period_s,
    };
    if raw.compute_delay_s.is_none() && compute_delay_s >= rates.mpc_period_s {
        // The default delay, one autopilot period, is too long only when the MPC runs at the
        // autopilot's rate. Blame the rate the file gave: a key left out has no line to point at
        // (and with no `[mpc]` table, nothing of `mpc` has one).
        return Err(cx.err(
            "rates.mpc_hz",
            Problem::OutOfRange {
                value: raw_rates.mpc_hz,
                allowed: format!(
                    "below rates.autopilot_hz ({} Hz) while mpc.compute_delay_s is left to its \
                     default, one autopilot period, which must be less than one MPC period",
                    raw_rates.autopilot_hz
                ),
            },
        ));
    }
    if compute_delay_s >= rates.mpc_period_s {
        return Err(cx.err(
            "mpc.compute_delay_s",
            Problem::OutOfRange {
                value: compute_delay_s,
                allowed: format!(
                    "less than one MPC period ({} s), or the next plan would start before this \
                     one takes effect",
                    rates.mpc_period_s
                ),
            },
        ));
    }
    Ok(MpcSettings {
        prediction_step_s,
        horizon: np,
        control_horizon: nu,
        constraint_horizon: nc,
        weights: w,
        bounds,
        d_min_m,
        obstacle_margin_m,
        slack_penalty,
        mode: raw.mode,
        linear_solver: raw.linear_solver,
        qp_solver: raw.qp_solver,
        compute_delay_s,
        neighbours: neighbours(cx, raw.neighbours)?,
    })
}

fn neighbours(cx: &Ctx<'_>, raw: Option<raw::RawNeighbours>) -> Result<NeighbourRule> {
    let Some(raw) = raw else {
        return Ok(NeighbourRule::ALL);
    };
    let range_m = raw
        .range_m
        .map(|r| cx.positive("mpc.neighbours.range_m", r))
        .transpose()?;
    let nearest = match raw.nearest {
        Some(k) if (1..=MAX_VEHICLES as i64).contains(&k) => Some(k as usize),
        Some(k) => {
            return Err(cx.err(
                "mpc.neighbours.nearest",
                Problem::OutOfRange {
                    value: k as f64,
                    allowed: format!("a whole number in 1..={MAX_VEHICLES}"),
                },
            ));
        }
        None => None,
    };
    if range_m.is_none() && nearest.is_none() {
        return Err(cx.err(
            "mpc.neighbours",
            Problem::Required {
                context: "to say range_m, nearest or both (leave the key out for every aircraft)"
                    .into(),
            },
        ));
    }
    Ok(NeighbourRule { range_m, nearest })
}

/// `[links]`: the table's parameters, each override's over them.
fn links(cx: &Ctx<'_>, raw: Option<&raw::RawLinks>, count: usize) -> Result<Option<LinkTable>> {
    let Some(raw) = raw else {
        return Ok(None);
    };
    let params = |base: &str, over: &LinkParams, p: LinkFields<'_>| -> Result<LinkParams> {
        let burst = match p.burst {
            Some(b) => Some(
                Burst::new(b.p_good_to_bad, b.p_bad_to_good, b.loss_good, b.loss_bad)
                    .map_err(|e| link_error(cx, base, e))?,
            ),
            None => over.burst().copied(),
        };
        LinkParams::new(
            p.latency_s.unwrap_or(over.latency_s()),
            p.jitter_s.unwrap_or(over.jitter_s()),
            p.loss.unwrap_or(over.loss()),
            burst,
            p.range_m.or(over.range_m()),
        )
        .map_err(|e| link_error(cx, base, e))
    };
    let default = params(
        "links",
        &LinkParams::PERFECT,
        LinkFields {
            latency_s: raw.latency_s,
            jitter_s: raw.jitter_s,
            loss: raw.loss,
            burst: raw.burst.as_ref(),
            range_m: raw.range_m,
        },
    )?;
    let mut overrides = Vec::new();
    for (k, o) in raw.overrides.iter().enumerate() {
        let base = format!("links.overrides[{k}]");
        let index = |key: &str, v: i64| -> Result<u32> {
            if (0..count as i64).contains(&v) {
                Ok(v as u32)
            } else {
                Err(cx.err(
                    &format!("{base}.{key}"),
                    Problem::OutOfRange {
                        value: v as f64,
                        allowed: format!("an aircraft, 0..={}", count - 1),
                    },
                ))
            }
        };
        let pairs: Vec<(u32, u32)> = match (o.between, o.from, o.to) {
            (Some([a, b]), None, None) => {
                let (a, b) = (index("between", a)?, index("between", b)?);
                vec![(a, b), (b, a)]
            }
            (None, Some(from), Some(to)) => vec![(index("from", from)?, index("to", to)?)],
            _ => {
                return Err(cx.err(
                    &base,
                    Problem::Required {
                        context: "to name its link: between = [a, b] (both ways), or from and to \
                                  (one way), not both"
                            .into(),
                    },
                ));
            }
        };
        if pairs[0].0 == pairs[0].1 {
            return Err(cx.err(
                &base,
                Problem::OutOfRange {
                    value: f64::from(pairs[0].0),
                    allowed: "a link between two different aircraft".into(),
                },
            ));
        }
        let p = params(
            &base,
            &default,
            LinkFields {
                latency_s: o.latency_s,
                jitter_s: o.jitter_s,
                loss: o.loss,
                burst: o.burst.as_ref(),
                range_m: o.range_m,
            },
        )?;
        overrides.extend(pairs.into_iter().map(|(from, to)| LinkOverride {
            from,
            to,
            params: p,
        }));
    }
    Ok(Some(LinkTable {
        seed: raw.seed,
        default,
        overrides,
    }))
}

/// The parameter keys of `[links]` or of one of its overrides.
struct LinkFields<'a> {
    latency_s: Option<f64>,
    jitter_s: Option<f64>,
    loss: Option<f64>,
    burst: Option<&'a raw::RawBurst>,
    range_m: Option<f64>,
}

fn link_error(cx: &Ctx<'_>, base: &str, e: LinkError) -> ScenarioError {
    match e {
        LinkError::OutOfRange {
            name,
            value,
            allowed,
        } => cx.err(
            &format!("{base}.{name}"),
            Problem::OutOfRange {
                value,
                allowed: allowed.to_string(),
            },
        ),
    }
}

fn bounds(cx: &Ctx<'_>, raw: &RawBounds) -> Result<MpcBounds> {
    let airspeed_min_mps = cx.positive("mpc.bounds.airspeed_min_mps", raw.airspeed_min_mps)?;
    let airspeed_max_mps = cx.positive("mpc.bounds.airspeed_max_mps", raw.airspeed_max_mps)?;
    if airspeed_max_mps <= airspeed_min_mps {
        return Err(cx.err(
            "mpc.bounds.airspeed_max_mps",
            Problem::BoundsInverted {
                max: airspeed_max_mps,
                min_field: "mpc.bounds.airspeed_min_mps",
                min: airspeed_min_mps,
            },
        ));
    }
    let bank_max_deg = cx.finite("mpc.bounds.bank_max_deg", raw.bank_max_deg)?;
    if !(bank_max_deg > 0.0 && bank_max_deg < 90.0) {
        return Err(cx.err(
            "mpc.bounds.bank_max_deg",
            Problem::OutOfRange {
                value: bank_max_deg,
                allowed: "between 0 and 90 degrees, exclusive".into(),
            },
        ));
    }
    let altitude_min_m = cx.finite("mpc.bounds.altitude_min_m", raw.altitude_min_m)?;
    let altitude_max_m = cx.finite("mpc.bounds.altitude_max_m", raw.altitude_max_m)?;
    if altitude_max_m <= altitude_min_m {
        return Err(cx.err(
            "mpc.bounds.altitude_max_m",
            Problem::BoundsInverted {
                max: altitude_max_m,
                min_field: "mpc.bounds.altitude_min_m",
                min: altitude_min_m,
            },
        ));
    }
    Ok(MpcBounds {
        airspeed_min_mps,
        airspeed_max_mps,
        bank_max_rad: bank_max_deg.to_radians(),
        climb_rate_max_mps: cx.positive("mpc.bounds.climb_rate_max_mps", raw.climb_rate_max_mps)?,
        accel_along_max_mps2: cx
            .positive("mpc.bounds.accel_along_max_mps2", raw.accel_along_max_mps2)?,
        accel_vertical_max_mps2: cx.positive(
            "mpc.bounds.accel_vertical_max_mps2",
            raw.accel_vertical_max_mps2,
        )?,
        altitude_min_m,
        altitude_max_m,
    })
}

/// A formation as an event or the base table describes it, laid out for `count` vehicles.
/// Returns the slots, the spacing (for built-in shapes) and the field to blame for the spacing
/// of the slots.
fn layout(
    cx: &Ctx<'_>,
    base: &str,
    shape: FormationShape,
    spacing_m: Option<f64>,
    spacing_given: bool,
    offsets: Option<&[[f64; 3]]>,
    count: usize,
) -> Result<(Vec<Vector3<f64>>, Option<f64>, String)> {
    if shape == FormationShape::Custom {
        if spacing_given {
            return Err(cx.err(
                &format!("{base}.spacing_m"),
                Problem::NotApplicable {
                    context: "to shape custom, whose offsets set the spacing".into(),
                },
            ));
        }
        let field = format!("{base}.offsets");
        let Some(offsets) = offsets else {
            return Err(cx.err(
                &field,
                Problem::Required {
                    context: "for shape custom".into(),
                },
            ));
        };
        if offsets.len() != count {
            return Err(cx.err(
                &field,
                Problem::CountMismatch {
                    expected: count,
                    got: offsets.len(),
                },
            ));
        }
        let mut slots = Vec::with_capacity(count);
        for (i, o) in offsets.iter().enumerate() {
            for v in o {
                cx.finite(&format!("{field}[{i}]"), *v)?;
            }
            slots.push(Vector3::new(o[0], o[1], o[2]));
        }
        return Ok((slots, None, field));
    }
    if offsets.is_some() {
        return Err(cx.err(
            &format!("{base}.offsets"),
            Problem::NotApplicable {
                context: format!(
                    "to shape {}; give shape = \"custom\" to place slots one by one",
                    shape.name()
                ),
            },
        ));
    }
    let field = format!("{base}.spacing_m");
    let Some(spacing) = spacing_m else {
        return Err(cx.err(
            &field,
            Problem::Required {
                context: format!("for shape {}", shape.name()),
            },
        ));
    };
    let spacing = cx.positive(&field, spacing)?;
    let slots = formation::slot_offsets(shape, count, spacing, &[])
        .map_err(|e| cx.err(&field, Problem::Formation(e)))?;
    Ok((slots, Some(spacing), field))
}

fn check_leader(
    cx: &Ctx<'_>,
    field: &str,
    architecture: Architecture,
    slots: &[Vector3<f64>],
) -> Result<()> {
    match slots.first() {
        Some(s) if architecture == Architecture::LeaderFollower && *s != Vector3::zeros() => {
            Err(cx.err(
                field,
                Problem::LeaderSlotNotOrigin {
                    offset: [s.x, s.y, s.z],
                },
            ))
        }
        _ => Ok(()),
    }
}

fn check_spacing(cx: &Ctx<'_>, field: &str, slots: &[Vector3<f64>], d_min_m: f64) -> Result<()> {
    match closest_pair(slots) {
        Some((a, b, d)) if d.is_nan() || d < d_min_m => Err(cx.err(
            field,
            Problem::SlotsTooClose {
                a,
                b,
                distance_m: d,
                d_min_m,
            },
        )),
        _ => Ok(()),
    }
}

fn formation_and_events(
    cx: &Ctx<'_>,
    raw: &RawFormation,
    count: usize,
    duration_s: f64,
    mpc: &MpcSettings,
) -> Result<(FormationSpec, String, Vec<FormationEvent>)> {
    let arch = raw.architecture;
    let (slots, spacing, field) = layout(
        cx,
        "formation",
        raw.shape,
        raw.spacing_m,
        raw.spacing_m.is_some(),
        raw.offsets.as_deref(),
        count,
    )?;
    check_leader(cx, "formation.offsets", arch, &slots)?;
    check_spacing(cx, &field, &slots, mpc.d_min_m)?;
    let spec = FormationSpec {
        shape: raw.shape,
        // For a custom shape, its nearest spacing; a lone aircraft has none.
        spacing_m: spacing.unwrap_or_else(|| {
            let d = min_slot_distance(&slots);
            if d.is_finite() { d } else { 0.0 }
        }),
        architecture: arch,
        slots,
    };

    let mut events: Vec<FormationEvent> = Vec::with_capacity(raw.events.len());
    let (mut shape, mut spacing, mut current) = (raw.shape, spacing, spec.slots.clone());
    for (k, ev) in raw.events.iter().enumerate() {
        let base = format!("formation.events[{k}]");
        let at = format!("{base}.at_s");
        let time_s = cx.finite(&at, ev.at_s)?;
        if !(0.0..duration_s).contains(&time_s) {
            return Err(cx.err(
                &at,
                Problem::EventTimeOutsideRun {
                    value: time_s,
                    duration_s,
                },
            ));
        }
        if let Some(previous) = events.last().map(|e| e.time_s)
            && time_s <= previous
        {
            return Err(cx.err(
                &at,
                Problem::EventsUnsorted {
                    value: time_s,
                    previous,
                },
            ));
        }
        let (slots, what, field) = if let Some([i, j]) = ev.swap {
            let alone = [
                ("shape", ev.shape.is_some()),
                ("spacing_m", ev.spacing_m.is_some()),
                ("offsets", ev.offsets.is_some()),
            ];
            if let Some((key, _)) = alone.iter().find(|(_, given)| *given) {
                return Err(cx.err(
                    &format!("{base}.{key}"),
                    Problem::NotApplicable {
                        context: "together with swap; make them two events".into(),
                    },
                ));
            }
            let swap_field = format!("{base}.swap");
            if i >= count || j >= count || i == j {
                return Err(cx.err(&swap_field, Problem::BadSwap { i, j, count }));
            }
            if arch == Architecture::LeaderFollower && (i == 0 || j == 0) {
                return Err(cx.err(&swap_field, Problem::SwapsLeader));
            }
            let mut slots = current.clone();
            slots.swap(i, j);
            (
                slots,
                format!("vehicles {i} and {j} swap slots"),
                swap_field,
            )
        } else {
            if ev.shape.is_none() && ev.spacing_m.is_none() && ev.offsets.is_none() {
                return Err(cx.err(&base, Problem::EmptyEvent));
            }
            let new_shape = ev.shape.unwrap_or(shape);
            let (slots, new_spacing, field) = layout(
                cx,
                &base,
                new_shape,
                ev.spacing_m.or(spacing),
                ev.spacing_m.is_some(),
                ev.offsets.as_deref(),
                count,
            )?;
            check_leader(cx, &format!("{base}.offsets"), arch, &slots)?;
            let what = match new_spacing {
                Some(s) => format!("{} formation, spacing {s} m", new_shape.name()),
                None => "custom formation".to_string(),
            };
            shape = new_shape;
            spacing = new_spacing;
            (slots, what, field)
        };
        check_spacing(cx, &field, &slots, mpc.d_min_m)?;
        let description = match ev.description.as_deref().map(str::trim) {
            Some(d) if !d.is_empty() => d.to_string(),
            _ => what,
        };
        current = slots.clone();
        events.push(FormationEvent {
            time_s,
            slots,
            description,
        });
    }
    Ok((spec, field, events))
}

fn wind(cx: &Ctx<'_>, raw: &RawWind) -> Result<WindSpec> {
    Ok(WindSpec {
        steady_ned_mps: Vector3::new(
            cx.finite("wind.north_mps", raw.north_mps)?,
            cx.finite("wind.east_mps", raw.east_mps)?,
            cx.finite("wind.down_mps", raw.down_mps)?,
        ),
        gusts: raw.gusts,
        seed: raw.seed,
    })
}

fn route(
    cx: &Ctx<'_>,
    raw: &RawRoute,
    mpc: &MpcSettings,
    aircraft: &AircraftParams,
    wind: &WindSpec,
) -> Result<Route> {
    let kind = raw.kind;
    let given = [
        ("waypoints", raw.waypoints.is_some()),
        ("closed", raw.closed.is_some()),
        ("turn_radius_m", raw.turn_radius_m.is_some()),
        ("center_north_m", raw.center_north_m.is_some()),
        ("center_east_m", raw.center_east_m.is_some()),
        ("heading_deg", raw.heading_deg.is_some()),
        ("altitude_m", raw.altitude_m.is_some()),
        ("airspeed_mps", raw.airspeed_mps.is_some()),
        ("straight_length_m", raw.straight_length_m.is_some()),
        ("clockwise", raw.clockwise.is_some()),
        ("loop_radius_m", raw.loop_radius_m.is_some()),
    ];
    let allowed: &[&str] = match kind {
        RouteKind::Waypoints => &["waypoints", "closed", "turn_radius_m"],
        RouteKind::Racetrack => &[
            "turn_radius_m",
            "center_north_m",
            "center_east_m",
            "heading_deg",
            "altitude_m",
            "airspeed_mps",
            "straight_length_m",
            "clockwise",
        ],
        RouteKind::FigureEight => &[
            "center_north_m",
            "center_east_m",
            "heading_deg",
            "altitude_m",
            "airspeed_mps",
            "loop_radius_m",
        ],
    };
    if let Some((key, _)) = given
        .iter()
        .find(|(key, present)| *present && !allowed.contains(key))
    {
        return Err(cx.err(
            &format!("route.{key}"),
            Problem::NotApplicable {
                context: format!("to route kind {}", kind.name()),
            },
        ));
    }
    let required = |key: &str, value: Option<f64>| {
        value.ok_or_else(|| {
            cx.err(
                &format!("route.{key}"),
                Problem::Required {
                    context: format!("for route kind {}", kind.name()),
                },
            )
        })
    };
    let b = &mpc.bounds;
    let route = match kind {
        RouteKind::Waypoints => {
            let Some(waypoints) = raw.waypoints.as_deref() else {
                return Err(cx.err(
                    "route.waypoints",
                    Problem::Required {
                        context: "for route kind waypoints".into(),
                    },
                ));
            };
            let radius = cx.positive(
                "route.turn_radius_m",
                required("turn_radius_m", raw.turn_radius_m)?,
            )?;
            for (i, w) in waypoints.iter().enumerate() {
                let p = format!("route.waypoints[{i}]");
                cx.finite(&format!("{p}.north_m"), w.north_m)?;
                cx.finite(&format!("{p}.east_m"), w.east_m)?;
                let altitude = cx.finite(&format!("{p}.altitude_m"), w.altitude_m)?;
                cx.altitude_in_band(&format!("{p}.altitude_m"), altitude, b)?;
                let field = format!("{p}.airspeed_mps");
                let speed = cx.positive(&field, w.airspeed_mps)?;
                cx.in_band(&field, speed, b)?;
            }
            Route::from_waypoints(waypoints, radius, raw.closed.unwrap_or(false))
        }
        RouteKind::Racetrack | RouteKind::FigureEight => {
            let center = [
                cx.finite("route.center_north_m", raw.center_north_m.unwrap_or(0.0))?,
                cx.finite("route.center_east_m", raw.center_east_m.unwrap_or(0.0))?,
            ];
            let heading_rad = cx
                .finite("route.heading_deg", raw.heading_deg.unwrap_or(0.0))?
                .to_radians();
            let altitude =
                cx.finite("route.altitude_m", required("altitude_m", raw.altitude_m)?)?;
            cx.altitude_in_band("route.altitude_m", altitude, b)?;
            let speed = cx.positive(
                "route.airspeed_mps",
                required("airspeed_mps", raw.airspeed_mps)?,
            )?;
            cx.in_band("route.airspeed_mps", speed, b)?;
            if kind == RouteKind::Racetrack {
                let straight = cx.non_negative(
                    "route.straight_length_m",
                    required("straight_length_m", raw.straight_length_m)?,
                )?;
                let radius = cx.positive(
                    "route.turn_radius_m",
                    required("turn_radius_m", raw.turn_radius_m)?,
                )?;
                Route::racetrack(
                    center,
                    heading_rad,
                    straight,
                    radius,
                    altitude,
                    speed,
                    raw.clockwise.unwrap_or(true),
                )
            } else {
                let radius = cx.positive(
                    "route.loop_radius_m",
                    required("loop_radius_m", raw.loop_radius_m)?,
                )?;
                Route::figure_eight(center, heading_rad, radius, altitude, speed)
            }
        }
    }
    .map_err(|e| {
        let field = match e.waypoint() {
            Some(i) => format!("route.waypoints[{i}]"),
            None => "route".to_string(),
        };
        cx.err(&field, Problem::Route(e))
    })?;
    let route = match raw.timing {
        RouteTiming::GroundSpeed => route,
        RouteTiming::Airspeed => {
            let w = wind.steady_ned_mps;
            route
                .at_airspeed([w.x, w.y])
                .map_err(|e| cx.err("wind", Problem::Route(e)))?
        }
    };

    let radius_field = if kind == RouteKind::FigureEight {
        "route.loop_radius_m"
    } else {
        "route.turn_radius_m"
    };
    let g_tan_bank = aircraft.gravity_mps2 * b.bank_max_rad.tan();
    // At airspeed the reference itself is checked like a slot at no offset (its airspeed is the
    // route's by construction, its bank changes with the ground speed round the turn), so the
    // closed form below is for a timetable's one speed a turn.
    if let Some(w) = route.timing_wind_ne_mps() {
        check_turns_in_wind(&route, &w, [(None, Vector3::zeros())], b, aircraft)
            .map_err(|p| cx.err(radius_field, p))?;
    }
    let timetable_turns = route
        .turns()
        .filter(|_| route.timing_wind_ne_mps().is_none());
    for turn in timetable_turns {
        let min_radius_m = turn.speed_mps * turn.speed_mps / g_tan_bank;
        // A relative hair of slack so that a radius computed from the formula itself passes.
        if turn.radius_m < min_radius_m * (1.0 - 1e-12) {
            return Err(cx.err(
                radius_field,
                Problem::TurnTooTight {
                    radius_m: turn.radius_m,
                    speed_mps: turn.speed_mps,
                    min_radius_m,
                    bank_max_deg: b.bank_max_rad.to_degrees(),
                    waypoint: turn.waypoint,
                },
            ));
        }
    }
    for climb in route.climbs() {
        if climb.rate_mps > b.climb_rate_max_mps {
            let field = match climb.to_waypoint {
                Some(i) => format!("route.waypoints[{i}].altitude_m"),
                None => "route".to_string(),
            };
            return Err(cx.err(
                &field,
                Problem::ClimbTooSteep {
                    rate_mps: climb.rate_mps,
                    max_mps: b.climb_rate_max_mps,
                },
            ));
        }
    }
    Ok(route)
}

/// Every slot in force at some time, in every turn of the route, must be flyable: the slot moves
/// on a circle about the turn's centre at the route's turn rate, so its ground speed is
/// omega * rho and its centripetal acceleration omega^2 * rho, with rho its distance from the
/// centre. With the steady wind blowing from any side (a turn sweeps the heading), the airspeed
/// must stay in the band; the bank tan(phi) = omega^2 rho / g within the limit. On the straights
/// the route's speed, with the wind either way, must stay in the band too.
fn check_formation_flyable<'a>(
    cx: &Ctx<'_>,
    route: &Route,
    slot_sets: impl Iterator<Item = (String, &'a Vec<Vector3<f64>>)>,
    mpc: &MpcSettings,
    aircraft: &AircraftParams,
    wind: &WindSpec,
) -> Result<()> {
    let b = &mpc.bounds;
    if let Some(w) = route.timing_wind_ne_mps() {
        for (field, slots) in slot_sets {
            let points = slots.iter().enumerate().map(|(s, o)| (Some(s), *o));
            check_turns_in_wind(route, &w, points, b, aircraft).map_err(|p| cx.err(&field, p))?;
        }
        return Ok(());
    }
    let wind_mps = wind.steady_ned_mps.xy().norm();
    let band_ok = |v: f64| v - wind_mps >= b.airspeed_min_mps && v + wind_mps <= b.airspeed_max_mps;
    for speed_mps in route.speeds() {
        if !band_ok(speed_mps) {
            return Err(cx.err(
                "wind",
                Problem::WindOutsideBand {
                    wind_mps,
                    speed_mps,
                    min: b.airspeed_min_mps,
                    max: b.airspeed_max_mps,
                },
            ));
        }
    }
    for (field, slots) in slot_sets {
        for turn in route.turns() {
            let omega = turn.speed_mps / turn.radius_m;
            for (slot, o) in slots.iter().enumerate() {
                // The centre is a radius to the right of the formation's path in a right turn.
                let lateral = if turn.clockwise {
                    turn.radius_m - o.y
                } else {
                    turn.radius_m + o.y
                };
                let rho = o.x.hypot(lateral);
                let slot_speed_mps = omega * rho;
                if !band_ok(slot_speed_mps) {
                    return Err(cx.err(
                        &field,
                        Problem::SlotSpeedInTurn {
                            slot,
                            radius_m: turn.radius_m,
                            slot_speed_mps,
                            wind_mps,
                            min: b.airspeed_min_mps,
                            max: b.airspeed_max_mps,
                            waypoint: turn.waypoint,
                        },
                    ));
                }
                let bank = (omega * omega * rho / aircraft.gravity_mps2).atan();
                if bank > b.bank_max_rad * (1.0 + 1e-12) {
                    return Err(cx.err(
                        &field,
                        Problem::SlotBankInTurn {
                            slot,
                            radius_m: turn.radius_m,
                            bank_deg: bank.to_degrees(),
                            bank_max_deg: b.bank_max_rad.to_degrees(),
                            waypoint: turn.waypoint,
                        },
                    ));
                }
            }
        }
    }
    Ok(())
}

/// On a route flown at airspeed, every point (a slot, or `None` for the reference itself, at its
/// offset in the formation frame: forward, right, down) in every turn, at every tick of the
/// turn's clock: its airspeed must stay in the band and its bank within the limit, in the
/// route's steady wind `w`. On the straights every slot flies the route's airspeed (the
/// formation translates), which is in the band already.
fn check_turns_in_wind(
    route: &Route,
    w: &Vector2<f64>,
    points: impl IntoIterator<Item = (Option<usize>, Vector3<f64>)>,
    b: &MpcBounds,
    aircraft: &AircraftParams,
) -> std::result::Result<(), Problem> {
    let samples = route.turn_samples();
    let wind_mps = w.norm();
    for (who, o) in points {
        // The worst point of each kind over the whole route: how far over is what matters.
        let mut worst_airspeed: Option<(f64, f64, &TurnSample)> = None;
        let mut worst_bank: Option<(f64, &TurnSample)> = None;
        for sample in &samples {
            let (airspeed_mps, bank_rad) = point_in_turn(sample, &o, w, aircraft.gravity_mps2);
            let by_mps = (b.airspeed_min_mps - airspeed_mps).max(airspeed_mps - b.airspeed_max_mps);
            if by_mps > 1e-9 && worst_airspeed.is_none_or(|(by, ..)| by_mps > by) {
                worst_airspeed = Some((by_mps, airspeed_mps, sample));
            }
            if bank_rad > b.bank_max_rad * (1.0 + 1e-12)
                && worst_bank.is_none_or(|(bank, _)| bank_rad > bank)
            {
                worst_bank = Some((bank_rad, sample));
            }
        }
        if let Some((by_mps, airspeed_mps, sample)) = worst_airspeed {
            return Err(Problem::AirspeedInWind {
                slot: who,
                airspeed_mps,
                course_deg: sample.course_rad.to_degrees(),
                radius_m: sample.turn.radius_m,
                wind_mps,
                by_mps,
                min: b.airspeed_min_mps,
                max: b.airspeed_max_mps,
                waypoint: sample.turn.waypoint,
            });
        }
        if let Some((bank_rad, sample)) = worst_bank {
            return Err(Problem::BankInWind {
                slot: who,
                bank_deg: bank_rad.to_degrees(),
                by_deg: (bank_rad - b.bank_max_rad).to_degrees(),
                course_deg: sample.course_rad.to_degrees(),
                radius_m: sample.turn.radius_m,
                wind_mps,
                bank_max_deg: b.bank_max_rad.to_degrees(),
                waypoint: sample.turn.waypoint,
            });
        }
    }
    Ok(())
}

/// How a point `o` off the reference (formation frame) flies at one point of a turn, in the
/// steady horizontal wind `w`: its airspeed (m/s) and the bank (rad) of the coordinated turn
/// that bends its air-relative path as its ground path bends.
///
/// The formation turns rigidly with the course: with `t` the track and `n = J t` 90 degrees to
/// its right, `r` the offset turned onto the course, `omega` the course rate, `V` the ground
/// speed, the point moves at `v = V t + omega J r` and accelerates at
/// `a = V' t + V omega n + omega' J r - omega^2 r`, `omega' = omega V' / V` on an arc. The wind
/// is steady, so the acceleration relative to the air is `a` too; the bank needs its part across
/// the air velocity `v - w`: `tan(bank) = |(v - w) x a| / (|v - w| g)`.
fn point_in_turn(s: &TurnSample, o: &Vector3<f64>, w: &Vector2<f64>, g_mps2: f64) -> (f64, f64) {
    let (sin, cos) = s.course_rad.sin_cos();
    let t = Vector2::new(cos, sin);
    let right = |x: Vector2<f64>| Vector2::new(-x.y, x.x);
    let r = slot_to_ned(o, s.course_rad).xy();
    let omega = s.course_rate_rps;
    let omega_rate = if s.speed_mps > 0.0 {
        omega * s.speed_rate_mps2 / s.speed_mps
    } else {
        0.0
    };
    let v = t * s.speed_mps + right(r) * omega;
    let a = t * s.speed_rate_mps2 + right(t) * (s.speed_mps * omega) + right(r) * omega_rate
        - r * (omega * omega);
    let air = v - w;
    let airspeed = air.norm();
    let across = if airspeed > 0.0 {
        (air.x * a.y - air.y * a.x).abs() / airspeed
    } else {
        a.norm()
    };
    (airspeed, (across / g_mps2).atan())
}

fn obstacles(cx: &Ctx<'_>, raw: &[raw::RawObstacle]) -> Result<Vec<Obstacle>> {
    raw.iter()
        .enumerate()
        .map(|(k, o)| {
            let p = format!("obstacles[{k}]");
            Ok(Obstacle {
                center_ne_m: Vector2::new(
                    cx.finite(&format!("{p}.north_m"), o.north_m)?,
                    cx.finite(&format!("{p}.east_m"), o.east_m)?,
                ),
                radius_m: cx.positive(&format!("{p}.radius_m"), o.radius_m)?,
                top_altitude_m: o
                    .top_altitude_m
                    .map(|top| cx.finite(&format!("{p}.top_altitude_m"), top))
                    .transpose()?,
                velocity_ne_mps: Vector2::new(
                    cx.finite(&format!("{p}.velocity_north_mps"), o.velocity_north_mps)?,
                    cx.finite(&format!("{p}.velocity_east_mps"), o.velocity_east_mps)?,
                ),
            })
        })
        .collect()
}

fn vehicles(
    cx: &Ctx<'_>,
    raw: &RawVehicles,
    slots: &[Vector3<f64>],
    route: &Route,
    mpc: &MpcSettings,
) -> Result<Vec<VehicleStart>> {
    let b = &mpc.bounds;
    let Some(initial) = raw.initial.as_deref() else {
        // In its slot around the route's start, on the route's course and at its speed (at
        // airspeed: crabbed into the wind so that it tracks the route's course).
        let start = route.at_time(0.0);
        let (heading_rad, airspeed_mps) = route.start_heading_and_airspeed();
        return slots
            .iter()
            .map(|slot| {
                let position_ned_m = start.position_ned_m + slot_to_ned(slot, start.course_rad);
                cx.altitude_in_band("formation", -position_ned_m.z, b)?;
                Ok(VehicleStart {
                    position_ned_m,
                    course_rad: start.course_rad,
                    heading_rad,
                    airspeed_mps,
                })
            })
            .collect();
    };
    if initial.len() != slots.len() {
        return Err(cx.err(
            "vehicles.initial",
            Problem::CountMismatch {
                expected: slots.len(),
                got: initial.len(),
            },
        ));
    }
    initial
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let p = format!("vehicles.initial[{i}]");
            let north = cx.finite(&format!("{p}.north_m"), s.north_m)?;
            let east = cx.finite(&format!("{p}.east_m"), s.east_m)?;
            let altitude_field = format!("{p}.altitude_m");
            let altitude = cx.finite(&altitude_field, s.altitude_m)?;
            cx.altitude_in_band(&altitude_field, altitude, b)?;
            let course = cx.finite(&format!("{p}.course_deg"), s.course_deg)?;
            let speed_field = format!("{p}.airspeed_mps");
            let airspeed_mps = cx.positive(&speed_field, s.airspeed_mps)?;
            cx.in_band(&speed_field, airspeed_mps, b)?;
            Ok(VehicleStart {
                position_ned_m: Vector3::new(north, east, -altitude),
                course_rad: wrap_pi(course.to_radians()),
                heading_rad: wrap_pi(course.to_radians()),
                airspeed_mps,
            })
        })
        .collect()
}

fn check_starts(
    cx: &Ctx<'_>,
    raw: &RawVehicles,
    starts: &[VehicleStart],
    obstacles: &[Obstacle],
    mpc: &MpcSettings,
) -> Result<()> {
    let vehicle_field = |i: usize| {
        if raw.initial.is_some() {
            format!("vehicles.initial[{i}]")
        } else {
            "formation".to_string()
        }
    };
    let positions: Vec<Vector3<f64>> = starts.iter().map(|s| s.position_ned_m).collect();
    if let Some((a, b, distance_m)) = closest_pair(&positions)
        && (distance_m.is_nan() || distance_m < mpc.d_min_m)
    {
        return Err(cx.err(
            &vehicle_field(b),
            Problem::VehiclesTooClose {
                a,
                b,
                distance_m,
                d_min_m: mpc.d_min_m,
            },
        ));
    }
    for (k, obstacle) in obstacles.iter().enumerate() {
        for (vehicle, p) in positions.iter().enumerate() {
            let clearance_m = obstacle.clearance_m(p, 0.0);
            if clearance_m < mpc.obstacle_margin_m {
                return Err(cx.err(
                    &format!("obstacles[{k}]"),
                    Problem::StartsInsideObstacle {
                        vehicle,
                        clearance_m,
                        margin_m: mpc.obstacle_margin_m,
                    },
                ));
            }
        }
    }
    Ok(())
}

impl fmt::Display for GustLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            GustLevel::None => "none",
            GustLevel::Light => "light",
            GustLevel::Moderate => "moderate",
        })
    }
}

impl fmt::Display for MpcMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MpcMode::Centralized => "centralized",
            MpcMode::Decentralized => "decentralized",
        })
    }
}
