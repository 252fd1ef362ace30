//! The scenario file as written: serde structs that mirror the TOML layout one to one, refuse
//! unknown keys and fill in defaults. [`super::Scenario::from_toml_str`] validates them into the
//! typed [`super::Scenario`]. Defaults live here, next to the keys they belong to.

use super::{GustLevel, LinearSolver, MpcMode, MpcWeights, QpSolver};
use crate::AircraftParams;
use crate::formation::{Architecture, FormationShape};
use crate::route::Waypoint;
use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawScenario {
    pub name: String,
    pub duration_s: f64,
    #[serde(default)]
    pub aircraft: RawAircraft,
    pub formation: RawFormation,
    #[serde(default)]
    pub vehicles: RawVehicles,
    pub route: RawRoute,
    #[serde(default)]
    pub obstacles: Vec<RawObstacle>,
    #[serde(default)]
    pub wind: RawWind,
    #[serde(default)]
    pub rates: RawRates,
    #[serde(default)]
    pub mpc: RawMpc,
    #[serde(default)]
    pub realtime: RawRealtime,
    pub links: Option<RawLinks>,
    /// `[sensors]`: the navigation sensors; without it the controllers read the truth.
    pub sensors: Option<crate::sensors::SensorSpec>,
}

/// `[links]`: the link model between the aircraft's own computers (decentralized).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLinks {
    #[serde(default = "default_links_seed")]
    pub seed: u64,
    pub latency_s: Option<f64>,
    pub jitter_s: Option<f64>,
    pub loss: Option<f64>,
    pub burst: Option<RawBurst>,
    pub range_m: Option<f64>,
    #[serde(default)]
    pub overrides: Vec<RawLinkOverride>,
}

fn default_links_seed() -> u64 {
    1
}

/// Gilbert-Elliott burst loss.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBurst {
    pub p_good_to_bad: f64,
    pub p_bad_to_good: f64,
    #[serde(default)]
    pub loss_good: f64,
    #[serde(default = "default_loss_bad")]
    pub loss_bad: f64,
}

fn default_loss_bad() -> f64 {
    1.0
}

/// `[[links.overrides]]`: `between = [a, b]` (both ways) or `from` and `to` (one way).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLinkOverride {
    pub between: Option<[i64; 2]>,
    pub from: Option<i64>,
    pub to: Option<i64>,
    pub latency_s: Option<f64>,
    pub jitter_s: Option<f64>,
    pub loss: Option<f64>,
    pub burst: Option<RawBurst>,
    pub range_m: Option<f64>,
}

/// `mpc.neighbours`: which other aircraft each aircraft's QP holds (decentralized).
#[derive(Debug, Clone, Copy, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawNeighbours {
    pub range_m: Option<f64>,
    pub nearest: Option<i64>,
}

/// `[realtime]`: the process stack's real-time setup (`docs/ARCHITECTURE.md`, "Real-time setup").
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRealtime {
    #[serde(default)]
    pub priorities: RawPriorities,
    pub pin: Option<RawPins>,
}

/// SCHED_FIFO priorities with `--rt`: the autopilot above the sim above the MPC.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPriorities {
    #[serde(default = "default_sim_priority")]
    pub sim: i64,
    #[serde(default = "default_autopilot_priority")]
    pub autopilot: i64,
    #[serde(default = "default_mpc_priority")]
    pub mpc: i64,
}

impl Default for RawPriorities {
    fn default() -> Self {
        Self {
            sim: default_sim_priority(),
            autopilot: default_autopilot_priority(),
            mpc: default_mpc_priority(),
        }
    }
}

fn default_sim_priority() -> i64 {
    70
}

fn default_autopilot_priority() -> i64 {
    80
}

fn default_mpc_priority() -> i64 {
    60
}

/// A CPU per process kind; all three are required when pinning.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPins {
    pub sim: i64,
    pub autopilot: i64,
    pub mpc: i64,
}

/// The built-in aircraft models.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(super) enum AircraftModel {
    #[default]
    Aerosonde,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawAircraft {
    #[serde(default)]
    pub model: AircraftModel,
    pub params: Option<AircraftParams>,
    /// `[[aircraft.vehicle]]`: vehicles that are another airframe than the rest.
    #[serde(default)]
    pub vehicle: Vec<RawVehicleAircraft>,
    /// `[aircraft.mismatch]`: how every plant differs from the model its controllers know.
    pub mismatch: Option<RawMismatch>,
}

/// One `[[aircraft.vehicle]]` entry: vehicle `index` is `model` (or `[aircraft]`'s) with the
/// keys of `params` replaced, and its plant is off by its own `mismatch`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawVehicleAircraft {
    pub index: usize,
    pub model: Option<AircraftModel>,
    /// Keys of `aircraft.params` (tables nested as there) that differ for this vehicle.
    pub params: Option<toml::Table>,
    pub mismatch: Option<RawMismatch>,
}

/// `mismatch`: factors from the model the autopilot and the MPC are designed for to the plant.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawMismatch {
    #[serde(default = "one")]
    pub mass: f64,
    #[serde(default = "one")]
    pub thrust: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFormation {
    pub shape: FormationShape,
    pub spacing_m: Option<f64>,
    #[serde(default = "default_architecture")]
    pub architecture: Architecture,
    pub offsets: Option<Vec<[f64; 3]>>,
    #[serde(default)]
    pub events: Vec<RawEvent>,
}

fn default_architecture() -> Architecture {
    Architecture::LeaderFollower
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawEvent {
    pub at_s: f64,
    pub shape: Option<FormationShape>,
    pub spacing_m: Option<f64>,
    pub offsets: Option<Vec<[f64; 3]>>,
    pub swap: Option<[usize; 2]>,
    pub description: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawVehicles {
    #[serde(default = "default_count")]
    pub count: usize,
    pub initial: Option<Vec<RawInitial>>,
}

impl Default for RawVehicles {
    fn default() -> Self {
        Self {
            count: default_count(),
            initial: None,
        }
    }
}

/// Three aircraft: the default formation, a triangle of a leader and two wingmen.
fn default_count() -> usize {
    3
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawInitial {
    pub north_m: f64,
    pub east_m: f64,
    pub altitude_m: f64,
    pub course_deg: f64,
    pub airspeed_mps: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(super) enum RouteKind {
    Waypoints,
    Racetrack,
    FigureEight,
}

impl RouteKind {
    pub fn name(self) -> &'static str {
        match self {
            RouteKind::Waypoints => "waypoints",
            RouteKind::Racetrack => "racetrack",
            RouteKind::FigureEight => "figure_eight",
        }
    }
}

/// What the route's speeds are: speeds over the ground (the reference keeps to a timetable, and
/// the aircraft fly whatever airspeed the wind asks), or airspeeds (the reference advances at the
/// ground speed the airspeed and the steady wind give).
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(super) enum RouteTiming {
    #[default]
    GroundSpeed,
    Airspeed,
}

/// One flat table for every kind of route, so that the parser can point at an unknown key
/// exactly; which keys each kind needs (and refuses) is checked in validation.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRoute {
    pub kind: RouteKind,
    #[serde(default)]
    pub timing: RouteTiming,
    // waypoints
    pub waypoints: Option<Vec<Waypoint>>,
    pub closed: Option<bool>,
    // waypoints and racetrack
    pub turn_radius_m: Option<f64>,
    // racetrack and figure_eight
    pub center_north_m: Option<f64>,
    pub center_east_m: Option<f64>,
    pub heading_deg: Option<f64>,
    pub altitude_m: Option<f64>,
    pub airspeed_mps: Option<f64>,
    // racetrack
    pub straight_length_m: Option<f64>,
    pub clockwise: Option<bool>,
    // figure_eight
    pub loop_radius_m: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawObstacle {
    pub north_m: f64,
    pub east_m: f64,
    pub radius_m: f64,
    pub top_altitude_m: Option<f64>,
    #[serde(default)]
    pub velocity_north_mps: f64,
    #[serde(default)]
    pub velocity_east_mps: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawWind {
    #[serde(default)]
    pub north_mps: f64,
    #[serde(default)]
    pub east_mps: f64,
    #[serde(default)]
    pub down_mps: f64,
    #[serde(default = "default_gusts")]
    pub gusts: GustLevel,
    #[serde(default = "default_seed")]
    pub seed: u64,
}

impl Default for RawWind {
    fn default() -> Self {
        Self {
            north_mps: 0.0,
            east_mps: 0.0,
            down_mps: 0.0,
            gusts: default_gusts(),
            seed: default_seed(),
        }
    }
}

fn default_gusts() -> GustLevel {
    GustLevel::None
}

fn default_seed() -> u64 {
    1
}

/// `[rates]`: physics 1 kHz, autopilot 200 Hz, MPC 10 Hz by default (`docs/ARCHITECTURE.md`,
/// "Data flow and rates").
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRates {
    #[serde(default = "default_physics_hz")]
    pub physics_hz: f64,
    #[serde(default = "default_autopilot_hz")]
    pub autopilot_hz: f64,
    #[serde(default = "default_mpc_hz")]
    pub mpc_hz: f64,
}

impl Default for RawRates {
    fn default() -> Self {
        Self {
            physics_hz: default_physics_hz(),
            autopilot_hz: default_autopilot_hz(),
            mpc_hz: default_mpc_hz(),
        }
    }
}

fn default_physics_hz() -> f64 {
    1000.0
}

fn default_autopilot_hz() -> f64 {
    200.0
}

fn default_mpc_hz() -> f64 {
    10.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawMpc {
    #[serde(default = "default_prediction_step_s")]
    pub prediction_step_s: f64,
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    #[serde(default = "default_control_horizon")]
    pub control_horizon: usize,
    #[serde(default = "default_horizon")]
    pub constraint_horizon: usize,
    #[serde(default)]
    pub weights: MpcWeights,
    #[serde(default)]
    pub bounds: RawBounds,
    #[serde(default = "default_d_min_m")]
    pub d_min_m: f64,
    #[serde(default = "default_obstacle_margin_m")]
    pub obstacle_margin_m: f64,
    #[serde(default = "default_slack_penalty")]
    pub slack_penalty: f64,
    #[serde(default = "default_mode")]
    pub mode: MpcMode,
    #[serde(default)]
    pub linear_solver: LinearSolver,
    #[serde(default)]
    pub qp_solver: QpSolver,
    /// `None`: one autopilot period.
    pub compute_delay_s: Option<f64>,
    /// `None`: every other aircraft.
    pub neighbours: Option<RawNeighbours>,
}

impl Default for RawMpc {
    fn default() -> Self {
        Self {
            prediction_step_s: default_prediction_step_s(),
            horizon: default_horizon(),
            control_horizon: default_control_horizon(),
            constraint_horizon: default_horizon(),
            weights: MpcWeights::default(),
            bounds: RawBounds::default(),
            d_min_m: default_d_min_m(),
            obstacle_margin_m: default_obstacle_margin_m(),
            slack_penalty: default_slack_penalty(),
            mode: default_mode(),
            linear_solver: LinearSolver::default(),
            qp_solver: QpSolver::default(),
            compute_delay_s: None,
            neighbours: None,
        }
    }
}

/// 20 steps of 0.5 s: a 10 s horizon sees 250 m ahead at 25 m/s, so the MPC sees an obstacle
/// several seconds before the aircraft reach it.
fn default_prediction_step_s() -> f64 {
    0.5
}

fn default_horizon() -> usize {
    20
}

fn default_control_horizon() -> usize {
    10
}

fn default_d_min_m() -> f64 {
    10.0
}

fn default_obstacle_margin_m() -> f64 {
    10.0
}

/// An exact (L1) penalty is exact once it exceeds the largest Lagrange multiplier of the hard
/// constraint (Nocedal & Wright, "Numerical Optimization", theorem 17.3); 1e4 per metre is far
/// above what the tracking costs of a few metres weigh.
fn default_slack_penalty() -> f64 {
    1e4
}

fn default_mode() -> MpcMode {
    MpcMode::Centralized
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBounds {
    #[serde(default = "default_airspeed_min")]
    pub airspeed_min_mps: f64,
    #[serde(default = "default_airspeed_max")]
    pub airspeed_max_mps: f64,
    #[serde(default = "default_bank_max_deg")]
    pub bank_max_deg: f64,
    #[serde(default = "default_climb_rate_max")]
    pub climb_rate_max_mps: f64,
    #[serde(default = "default_accel")]
    pub accel_along_max_mps2: f64,
    #[serde(default = "default_accel")]
    pub accel_vertical_max_mps2: f64,
    #[serde(default = "default_altitude_min")]
    pub altitude_min_m: f64,
    #[serde(default = "default_altitude_max")]
    pub altitude_max_m: f64,
}

impl Default for RawBounds {
    fn default() -> Self {
        Self {
            airspeed_min_mps: default_airspeed_min(),
            airspeed_max_mps: default_airspeed_max(),
            bank_max_deg: default_bank_max_deg(),
            climb_rate_max_mps: default_climb_rate_max(),
            accel_along_max_mps2: default_accel(),
            accel_vertical_max_mps2: default_accel(),
            altitude_min_m: default_altitude_min(),
            altitude_max_m: default_altitude_max(),
        }
    }
}

/// The band over which the trim and the autopilot were checked (README, "Trim": 18-35 m/s).
fn default_airspeed_min() -> f64 {
    18.0
}

fn default_airspeed_max() -> f64 {
    35.0
}

/// The autopilot's bank limit (README, "Autopilot": bank +-30 deg).
fn default_bank_max_deg() -> f64 {
    30.0
}

/// 5 m/s is 11.5 deg of flight-path angle at 25 m/s, beyond the +-5 deg over which the trim was
/// checked (README, "Trim"): a bound on the plan, not a rate to fly routes at. The shipped routes
/// climb at 2 m/s or less.
fn default_climb_rate_max() -> f64 {
    5.0
}

fn default_accel() -> f64 {
    2.0
}

fn default_altitude_min() -> f64 {
    20.0
}

fn default_altitude_max() -> f64 {
    1000.0
}
