//! The formation MPC as a whole: from the aircraft's states and the scenario's route, formation
//! and obstacles to one guidance command per aircraft, every MPC period.
//!
//! Architectures (the scenario's `formation.architecture`):
//! - leader-follower: aircraft 0 tracks the route; every other aircraft tracks its slot, an offset
//!   in the leader's frame, along the leader's predicted path (its plan, heading and turn rate at
//!   every step), not only its current state;
//! - virtual structure: every aircraft tracks its slot around a virtual point that moves along the
//!   route.
//!
//! Modes (`mpc.mode`):
//! - centralized: one QP for the whole formation; in leader-follower the wingmen's errors are
//!   relative to the leader's decision variables, so leader and wingmen plan together;
//! - decentralized: one QP per aircraft, as each aircraft's own computer would solve it, with its
//!   neighbours' latest published plans as moving constraints and, for a wingman, the leader's
//!   latest published plan as the reference.
//!
//! What a decentralized aircraft knows of the others is its own **view**: the newest plan of
//! each that has reached it. Without a link model every plan reaches every aircraft by the next
//! cycle (the plans of the cycle before, and an aircraft with none yet is taken straight on from
//! its state). With one (the scenario's `[links]`), plans reach it only through
//! [`FormationMpc::deliver_plan`], late or never: an aircraft never heard from is not in its QP,
//! a plan is used shifted by its age (straight on past its end). Either way a plan older than
//! one MPC period (a neighbour not heard from, or whose solve failed) is kept clear by a margin
//! that grows with its age ([`staleness_margin_m`]), and the QP holds the aircraft the
//! scenario's `mpc.neighbours` rule picks among those known.
//!
//! Every plan starts from the state predicted to the moment its command takes effect (the
//! compute delay), along the previous plan. A QP that fails leaves the aircraft on its previous
//! plan, which is carried forward in time; the failure is counted.

use crate::config::{ConfigError, MpcConfig};
use crate::guidance::{
    MeasuredSpeeds, TimedPlan, command_from_plan, course_rate, horizontal_direction,
};
use crate::problem::{
    AgentInput, FormationQp, NeighbourInput, ObstacleInput, ProblemError, ProblemInput,
    ProblemShape, Solution, Tracking,
};
use nalgebra::{Vector2, Vector3};
pub use shared::AltitudeLoopModel;
use shared::formation::{Architecture, slot_to_ned};
use shared::scenario::{MpcMode, NeighbourRule, Scenario};
use shared::{GuidanceCommand, VehicleState};
use thiserror::Error;

/// Fraction of the bank limit's lateral acceleration a plan may use; the rest is the autopilot's
/// headroom for correcting its own errors.
pub const PLAN_BANK_FRACTION: f64 = 0.85;

/// Added to the scenario's d_min in the plans (m): the autopilot follows a plan to within about
/// 1-2 m (the formation error of the triangle run), and a neighbour's published plan is one MPC
/// period old, so plans that just touch d_min would let the aircraft themselves pass closer.
pub const SEPARATION_TRACKING_MARGIN_M: f64 = 2.0;

/// Why the MPC could not be built or stepped.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MpcError {
    /// The scenario's MPC settings are unusable.
    #[error("MPC settings: {0}")]
    Config(#[from] ConfigError),
    /// A QP could not be built.
    #[error("building the QP: {0}")]
    Build(#[source] ProblemError),
    /// The step got a different number of states than the scenario has aircraft.
    #[error("expected {expected} vehicle states, got {got}")]
    VehicleCount {
        /// Aircraft in the scenario.
        expected: usize,
        /// States given.
        got: usize,
    },
    /// A state held NaN or infinity.
    #[error("vehicle state {0} is not finite")]
    BadState(usize),
    /// An aircraft index outside the scenario.
    #[error("aircraft {0} is not in the scenario")]
    NoSuchAircraft(usize),
    /// A plan was offered for an aircraft this MPC plans for itself.
    #[error("aircraft {0} is planned here; its plan cannot be set from outside")]
    OwnAircraft(usize),
    /// A one-aircraft MPC needs the decentralized mode.
    #[error("an MPC for one aircraft of several needs mpc.mode = decentralized")]
    NotDecentralized,
    /// A plan was delivered to an aircraft this MPC does not plan for.
    #[error("aircraft {0} is not planned here; a plan cannot be delivered to it")]
    NotOwned(usize),
    /// Settings only the decentralized mode has, in a centralized MPC.
    #[error(transparent)]
    NeedsDecentralized(#[from] shared::scenario::NeedsDecentralized),
}

/// One other aircraft in one aircraft's QP this cycle (decentralized).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeighbourUse {
    /// The aircraft planning.
    pub aircraft: usize,
    /// The other aircraft kept clear of.
    pub neighbour: usize,
    /// How old the plan of it was at the plan's start (s): one MPC period when it is the plan of
    /// the cycle before; `None` when none has come yet and it is taken straight on from its state
    /// (no link model only).
    pub age_s: Option<f64>,
    /// The margin its age added to the minimum separation (m).
    pub margin_m: f64,
}

/// Why a solve gave no usable plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SolveFailure {
    /// Clarabel ended with this status.
    Solver(clarabel::solver::SolverStatus),
    /// The data could not be passed to the solver (a non-finite number, or clarabel refused it).
    Data,
}

/// What one QP solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveRecord {
    /// Whether a usable solution came back.
    pub solved: bool,
    /// Why not, when it did not.
    pub failure: Option<SolveFailure>,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Largest slack (m).
    pub max_slack_m: f64,
    /// Clarabel's own measurement of its solve time (s).
    pub solver_time_s: f64,
}

/// The result of one MPC cycle.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MpcOutput {
    /// One command per aircraft this MPC plans for ([`FormationMpc::owned`], in that order), to
    /// take effect at `effective_time_s`.
    pub commands: Vec<GuidanceCommand>,
    /// When the commands take effect (s): the cycle's time plus the compute delay.
    pub effective_time_s: f64,
    /// One record per QP solved this cycle (one centralized, or one per aircraft).
    pub solves: Vec<SolveRecord>,
    /// Decentralized: every other aircraft each QP held, by aircraft planning then neighbour.
    pub neighbours: Vec<NeighbourUse>,
}

/// The formation MPC, for the whole formation or for one aircraft of it.
///
/// [`FormationMpc::new`] plans for every aircraft: one QP (centralized) or one QP per aircraft
/// (decentralized), all in this instance. [`FormationMpc::for_aircraft`] plans for one aircraft
/// only, as that aircraft's own computer would (decentralized): the others' plans come in through
/// [`FormationMpc::set_published_plan`]. Both run the same per-aircraft code, so N one-aircraft
/// instances that exchange their plans every cycle fly exactly as one instance for all.
pub struct FormationMpc {
    scenario: Scenario,
    config: MpcConfig,
    mode: MpcMode,
    /// The aircraft planned here, ascending.
    owned: Vec<usize>,
    /// One QP (centralized), or one per owned aircraft (decentralized), each for every number
    /// of neighbours it has held (`qps[q][count]`), built on first use.
    qps: Vec<Vec<Option<FormationQp>>>,
    /// The latest plan of every owned aircraft, computed here (`None` for the others).
    plans: Vec<Option<TimedPlan>>,
    /// Decentralized: what each owned aircraft knows of every aircraft's plan (`views[q][j]`;
    /// its own entry is its own plan, refreshed every cycle).
    views: Vec<Vec<Option<TimedPlan>>>,
    /// Plans reach the views only through [`FormationMpc::deliver_plan`] (the scenario has a
    /// link model); otherwise every plan reaches every view by the next cycle.
    plans_delivered: bool,
    /// Which of the aircraft known each QP holds.
    neighbour_rule: NeighbourRule,
    /// The last command sent to each aircraft: what its autopilot holds when the next plan starts.
    last_commands: Vec<Option<GuidanceCommand>>,
    /// The monotonic clock (s) handed to every QP, for solvers that do not time themselves.
    stopwatch: Option<fn() -> f64>,
    /// Every QP keeps its last stage form (benchmarks).
    keep_stage_forms: bool,
    /// The cycle's working storage.
    scratch: Scratch,
}

/// What a cycle works in, kept from cycle to cycle: once every vector has its length (after the
/// first cycles), a cycle makes no heap call.
#[derive(Debug, Default)]
struct Scratch {
    /// Every aircraft's state at the plan's start (position, velocity).
    starts: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// One problem input per QP, rewritten in place.
    inputs: Vec<ProblemInput>,
    /// Decentralized: the other aircraft one QP holds, with their distance at the plan's start.
    candidates: Vec<(f64, usize)>,
    /// The last solve's answer; its plans trade storage with [`FormationMpc::plans`].
    solution: Solution,
}

impl std::fmt::Debug for FormationMpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FormationMpc")
            .field("config", &self.config)
            .field("mode", &self.mode)
            .finish()
    }
}

/// How far ahead of the command's effective time the autopilot's set-points are taken from the
/// plan (s): about 1/omega of the autopilot's course and airspeed loops (1 rad/s).
pub const COMMAND_LOOKAHEAD_S: f64 = 1.0;

/// Slack above this (m) counts as a constraint that had to give.
pub const SLACK_USED_M: f64 = 1e-3;

impl FormationMpc {
    /// The MPC of `scenario`, for aircraft whose autopilots answer altitude commands as
    /// `altitude_loop` says.
    pub fn new(scenario: &Scenario, altitude_loop: AltitudeLoopModel) -> Result<Self, MpcError> {
        scenario.check_mode()?;
        let s = &scenario.mpc;
        let g = scenario.aircraft.gravity_mps2;
        let config = MpcConfig {
            step_s: s.prediction_step_s,
            horizon: s.horizon,
            control_horizon: s.control_horizon,
            constraint_horizon: s.constraint_horizon,
            weight_position: s.weights.position,
            weight_velocity: s.weights.velocity,
            weight_acceleration: s.weights.acceleration,
            weight_terminal_position: s.weights.terminal_position,
            weight_terminal_velocity: s.weights.terminal_velocity,
            vertical_weight_scale: s.weights.vertical_scale,
            airspeed_min_mps: s.bounds.airspeed_min_mps,
            airspeed_max_mps: s.bounds.airspeed_max_mps,
            lateral_accel_max_mps2: PLAN_BANK_FRACTION * g * s.bounds.bank_max_rad.tan(),
            along_accel_max_mps2: s.bounds.accel_along_max_mps2,
            vertical_accel_max_mps2: s.bounds.accel_vertical_max_mps2,
            altitude_loop_natural_frequency_rps: altitude_loop.natural_frequency_rps,
            altitude_loop_damping: altitude_loop.damping,
            altitude_band_m: altitude_loop.band_m,
            climb_rate_max_mps: s.bounds.climb_rate_max_mps,
            altitude_min_m: s.bounds.altitude_min_m,
            altitude_max_m: s.bounds.altitude_max_m,
            separation_min_m: s.d_min_m + SEPARATION_TRACKING_MARGIN_M,
            obstacle_margin_m: s.obstacle_margin_m,
            slack_penalty: s.slack_penalty,
            activation_distance_m: 60.0 + 2.0 * s.d_min_m,
            linear_solver: s.linear_solver,
            qp_solver: s.qp_solver,
        };
        config.validate()?;
        let n = scenario.vehicles.len();
        let qp_count = match s.mode {
            MpcMode::Centralized => 1,
            MpcMode::Decentralized => n,
        };
        Ok(Self {
            scenario: scenario.clone(),
            config,
            mode: s.mode,
            owned: (0..n).collect(),
            qps: (0..qp_count).map(|_| Vec::new()).collect(),
            plans: vec![None; n],
            views: match s.mode {
                MpcMode::Centralized => Vec::new(),
                MpcMode::Decentralized => vec![vec![None; n]; n],
            },
            plans_delivered: scenario.links.is_some(),
            neighbour_rule: s.neighbours,
            last_commands: vec![None; n],
            stopwatch: None,
            keep_stage_forms: false,
            scratch: Scratch::default(),
        })
    }

    /// Makes every QP keep the stage form of its last solve ([`FormationQp::stage_data`]), for
    /// benchmarks that solve the same QPs with both solvers. It costs a build per solve.
    pub fn keep_stage_forms(&mut self) {
        self.keep_stage_forms = true;
        for qp in self.qps.iter_mut().flatten().flatten() {
            qp.keep_stage_form();
        }
    }

    /// Hands over a monotonic clock (seconds) to time the QP solves with, for a solver that
    /// does not time itself (`qp_solver = "riccati"`). The controller never reads it otherwise.
    pub fn set_stopwatch(&mut self, now_s: fn() -> f64) {
        self.stopwatch = Some(now_s);
        for qp in self.qps.iter_mut().flatten().flatten() {
            qp.set_stopwatch(now_s);
        }
    }

    /// The MPC of aircraft `vehicle` alone (decentralized mode only).
    pub fn for_aircraft(
        scenario: &Scenario,
        altitude_loop: AltitudeLoopModel,
        vehicle: usize,
    ) -> Result<Self, MpcError> {
        if scenario.mpc.mode != MpcMode::Decentralized {
            return Err(MpcError::NotDecentralized);
        }
        if vehicle >= scenario.vehicles.len() {
            return Err(MpcError::NoSuchAircraft(vehicle));
        }
        let mut mpc = Self::new(scenario, altitude_loop)?;
        mpc.owned = vec![vehicle];
        mpc.qps = vec![Vec::new()];
        mpc.views.truncate(1);
        Ok(mpc)
    }

    /// The aircraft this MPC plans for, ascending: the order of [`MpcOutput::commands`].
    pub fn owned(&self) -> &[usize] {
        &self.owned
    }

    /// Takes aircraft `vehicle`'s latest published plan (from its own MPC, planning elsewhere)
    /// into the view of every aircraft planned here: the moving constraint and, for a wingman of
    /// that leader, the reference of the next cycle. The plan is copied into the one held before
    /// (no heap call in the steady state).
    pub fn set_published_plan(&mut self, vehicle: usize, plan: &TimedPlan) -> Result<(), MpcError> {
        if vehicle >= self.plans.len() {
            return Err(MpcError::NoSuchAircraft(vehicle));
        }
        if self.owned.contains(&vehicle) {
            return Err(MpcError::OwnAircraft(vehicle));
        }
        for view in &mut self.views {
            copy_plan(&mut view[vehicle], plan);
        }
        Ok(())
    }

    /// Aircraft `from`'s plan has reached aircraft `to` (planned here): it replaces what `to`
    /// knew of `from` (decentralized; with a link model, the only way plans reach an aircraft).
    /// No heap call in the steady state.
    pub fn deliver_plan(
        &mut self,
        to: usize,
        from: usize,
        plan: &TimedPlan,
    ) -> Result<(), MpcError> {
        if from >= self.plans.len() {
            return Err(MpcError::NoSuchAircraft(from));
        }
        let q = self
            .owned
            .iter()
            .position(|&i| i == to)
            .filter(|_| !self.views.is_empty())
            .ok_or(MpcError::NotOwned(to))?;
        if from == to {
            return Err(MpcError::OwnAircraft(from));
        }
        copy_plan(&mut self.views[q][from], plan);
        Ok(())
    }

    /// What aircraft `to` (planned here, decentralized) knows of aircraft `from`'s plan.
    pub fn view_of(&self, to: usize, from: usize) -> Option<&TimedPlan> {
        let q = self.owned.iter().position(|&i| i == to)?;
        self.views.get(q)?.get(from)?.as_ref()
    }

    /// The QP configuration in force.
    pub fn config(&self) -> &MpcConfig {
        &self.config
    }

    /// The QPs built so far: one (centralized) or one per owned aircraft (decentralized) and
    /// number of neighbours it has held.
    pub fn qps(&self) -> impl Iterator<Item = &FormationQp> {
        self.qps.iter().flatten().flatten()
    }

    /// The latest plan of every aircraft planned here (`None` before its first cycle, and for
    /// every aircraft planned elsewhere).
    pub fn plans(&self) -> &[Option<TimedPlan>] {
        &self.plans
    }

    /// One MPC cycle at simulated time `time_s` with the aircraft's current states (the
    /// workspace's `examples/solve_formation_qp.rs` runs one).
    pub fn step(&mut self, time_s: f64, states: &[VehicleState]) -> Result<MpcOutput, MpcError> {
        let mut out = MpcOutput::default();
        self.step_into(time_s, states, &mut out)?;
        Ok(out)
    }

    /// [`FormationMpc::step`] into `out`, whose vectors are reused: the cycle the MPC process
    /// runs, which makes no heap call in its steady state. On an error `out` must not be read.
    pub fn step_into(
        &mut self,
        time_s: f64,
        states: &[VehicleState],
        out: &mut MpcOutput,
    ) -> Result<(), MpcError> {
        let n = self.scenario.vehicles.len();
        if states.len() != n {
            return Err(MpcError::VehicleCount {
                expected: n,
                got: states.len(),
            });
        }
        if let Some(i) = (0..n).find(|&i| self.reads_state(i) && !states[i].is_finite()) {
            return Err(MpcError::BadState(i));
        }
        // The working storage is taken out for the cycle, so that it can be written while the
        // rest of the controller is read.
        let mut scratch = std::mem::take(&mut self.scratch);
        let result = self.cycle(time_s, states, &mut scratch, out);
        self.scratch = scratch;
        result
    }

    fn cycle(
        &mut self,
        time_s: f64,
        states: &[VehicleState],
        scratch: &mut Scratch,
        out: &mut MpcOutput,
    ) -> Result<(), MpcError> {
        let n = self.scenario.vehicles.len();
        let t0 = time_s + self.scenario.mpc.compute_delay_s;
        scratch.starts.clear();
        for (i, state) in states.iter().enumerate() {
            let start = if self.reads_state(i) {
                self.predicted_start(i, state, time_s, t0)
            } else {
                (Vector3::zeros(), Vector3::zeros())
            };
            scratch.starts.push(start);
        }
        out.solves.clear();
        out.neighbours.clear();
        match self.mode {
            MpcMode::Centralized => {
                scratch.inputs.resize_with(1, ProblemInput::default);
                let input = &mut scratch.inputs[0];
                input.agents.resize_with(n, empty_agent);
                for (i, agent) in input.agents.iter_mut().enumerate() {
                    self.fill_agent_input(agent, i, t0, scratch.starts[i], true, &self.plans);
                }
                input.neighbours.clear();
                self.fill_environment(input, t0);
                let record = self.solve_qp(0, 0, input, &mut scratch.solution, t0, 0..n)?;
                out.solves.push(record);
            }
            MpcMode::Decentralized => {
                // Every aircraft plans against what it knows of the others, as separate
                // computers running at once would: decide all, then publish all. Without a link
                // model, that is every plan of the cycle before.
                let mut views = std::mem::take(&mut self.views);
                for (q, view) in views.iter_mut().enumerate() {
                    for (j, known) in view.iter_mut().enumerate() {
                        let own = j == self.owned[q];
                        if (own || !self.plans_delivered)
                            && let Some(plan) = &self.plans[j]
                        {
                            copy_plan(known, plan);
                        }
                    }
                }
                let result = self.plan_each(t0, &views, scratch, out);
                self.views = views;
                result?;
            }
        }
        let g = self.scenario.aircraft.gravity_mps2;
        out.commands.clear();
        for &i in &self.owned {
            let command = match &self.plans[i] {
                Some(plan) => {
                    let now = MeasuredSpeeds {
                        airspeed_mps: states[i].airspeed_mps,
                        ground_speed_mps: Vector2::new(
                            states[i].velocity_ned_mps.x,
                            states[i].velocity_ned_mps.y,
                        )
                        .norm(),
                    };
                    command_from_plan(plan, t0, COMMAND_LOOKAHEAD_S, &now, g)
                }
                // No plan has ever been solved: hold what the aircraft is doing.
                None => GuidanceCommand::hold(
                    states[i].airspeed_mps,
                    states[i].course_rad,
                    states[i].altitude_m(),
                ),
            };
            self.last_commands[i] = Some(command);
            out.commands.push(command);
        }
        out.effective_time_s = t0;
        Ok(())
    }

    /// Decentralized: one QP per owned aircraft, each against its own view of the others.
    fn plan_each(
        &mut self,
        t0: f64,
        views: &[Vec<Option<TimedPlan>>],
        scratch: &mut Scratch,
        out: &mut MpcOutput,
    ) -> Result<(), MpcError> {
        let n = self.scenario.vehicles.len();
        scratch
            .inputs
            .resize_with(self.owned.len(), ProblemInput::default);
        for (q, view) in views.iter().enumerate() {
            let i = self.owned[q];
            let input = &mut scratch.inputs[q];
            input.agents.resize_with(1, empty_agent);
            let start = scratch.starts[i];
            self.fill_agent_input(&mut input.agents[0], i, t0, start, false, view);
            // The others it knows of, as the neighbour rule picks them, in index order.
            let candidates = &mut scratch.candidates;
            candidates.clear();
            for j in (0..n).filter(|&j| j != i) {
                let at_start = match &view[j] {
                    Some(plan) => plan.position_at(t0),
                    None if !self.plans_delivered => scratch.starts[j].0,
                    // Never heard from.
                    None => continue,
                };
                let distance_m = (at_start - start.0).norm();
                if self.neighbour_rule.range_m.is_none_or(|r| distance_m <= r) {
                    candidates.push((distance_m, j));
                }
            }
            if let Some(k) = self.neighbour_rule.nearest
                && candidates.len() > k
            {
                candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                candidates.truncate(k);
                candidates.sort_unstable_by_key(|c| c.1);
            }
            input
                .neighbours
                .resize_with(candidates.len(), NeighbourInput::default);
            for (into, &(_, j)) in input.neighbours.iter_mut().zip(candidates.iter()) {
                self.path_into(j, t0, &scratch.starts[j], view, &mut into.path);
                let age_s = view[j].as_ref().map(|p| t0 - p.start_time_s);
                into.margin_m = age_s.map_or(0.0, |age| self.staleness_margin_m(age));
                out.neighbours.push(NeighbourUse {
                    aircraft: i,
                    neighbour: j,
                    age_s,
                    margin_m: into.margin_m,
                });
            }
            self.fill_environment(input, t0);
            let count = input.neighbours.len();
            let record = self.solve_qp(q, count, input, &mut scratch.solution, t0, i..i + 1)?;
            out.solves.push(record);
        }
        Ok(())
    }

    /// Whether aircraft `i`'s state is read: with a link model an aircraft knows the others
    /// only by their plans, so only the owned aircraft's states are (the others need not be
    /// known).
    fn reads_state(&self, i: usize) -> bool {
        !self.plans_delivered || self.owned.contains(&i)
    }

    /// The margin kept from a neighbour whose newest plan known is `age_s` old at the plan's
    /// start ([`staleness_margin_m`] with this MPC's period and limits).
    fn staleness_margin_m(&self, age_s: f64) -> f64 {
        staleness_margin_m(
            age_s,
            self.scenario.rates.mpc_period_s,
            self.config.lateral_accel_max_mps2,
            2.0 * self.config.airspeed_max_mps,
        )
    }

    /// The shape of this MPC's QPs (one for all, or one per aircraft with `neighbours` others).
    fn shape(&self, neighbours: usize) -> ProblemShape {
        let n = self.scenario.vehicles.len();
        let obstacles = self.scenario.obstacles.len();
        match self.mode {
            MpcMode::Centralized => ProblemShape {
                agents: n,
                leader_of: (0..n).map(|i| self.centralized_leader(i)).collect(),
                neighbours: 0,
                obstacles,
            },
            MpcMode::Decentralized => ProblemShape {
                agents: 1,
                leader_of: vec![None],
                neighbours,
                obstacles,
            },
        }
    }

    /// Builds the QP on first use, solves it, and stores the plans of `vehicles` on success.
    fn solve_qp(
        &mut self,
        qp_index: usize,
        neighbours: usize,
        input: &ProblemInput,
        solution: &mut Solution,
        t0: f64,
        vehicles: std::ops::Range<usize>,
    ) -> Result<SolveRecord, MpcError> {
        if self.qps[qp_index].len() <= neighbours {
            self.qps[qp_index].resize_with(neighbours + 1, || None);
        }
        if self.qps[qp_index][neighbours].is_none() {
            let mut qp = FormationQp::new(self.config.clone(), self.shape(neighbours), input)
                .map_err(MpcError::Build)?;
            if let Some(now_s) = self.stopwatch {
                qp.set_stopwatch(now_s);
            }
            if self.keep_stage_forms {
                qp.keep_stage_form();
            }
            self.qps[qp_index][neighbours] = Some(qp);
        }
        let qp = self.qps[qp_index][neighbours]
            .as_mut()
            .expect("built above");
        match qp.solve_into(input, solution) {
            Ok(()) => {
                for (plan, i) in solution.plans.iter_mut().zip(vehicles) {
                    // The new plan and the old one trade storage: nothing is copied.
                    match &mut self.plans[i] {
                        Some(held) => {
                            held.start_time_s = t0;
                            held.step_s = self.config.step_s;
                            std::mem::swap(&mut held.plan, plan);
                        }
                        empty => {
                            *empty = Some(TimedPlan {
                                start_time_s: t0,
                                step_s: self.config.step_s,
                                plan: std::mem::take(plan),
                            });
                        }
                    }
                }
                Ok(SolveRecord {
                    solved: true,
                    failure: None,
                    iterations: solution.iterations,
                    max_slack_m: solution.max_slack_m,
                    solver_time_s: solution.solver_time_s,
                })
            }
            // The previous plan stays and is carried forward in time: the fallback.
            Err(e) => Ok(SolveRecord {
                solved: false,
                failure: Some(match e {
                    ProblemError::NotSolved(status) => SolveFailure::Solver(status),
                    _ => SolveFailure::Data,
                }),
                iterations: 0,
                max_slack_m: 0.0,
                solver_time_s: 0.0,
            }),
        }
    }

    fn centralized_leader(&self, i: usize) -> Option<usize> {
        match self.scenario.formation.architecture {
            Architecture::LeaderFollower if i != 0 => Some(0),
            _ => None,
        }
    }

    /// The state at the plan's start, predicted along the previous plan's acceleration.
    fn predicted_start(
        &self,
        i: usize,
        state: &VehicleState,
        time_s: f64,
        t0: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let delay = t0 - time_s;
        let a = self.plans[i]
            .as_ref()
            .map_or_else(Vector3::zeros, |p| p.acceleration_at(time_s));
        let p = state.position_ned_m + state.velocity_ned_mps * delay + a * (0.5 * delay * delay);
        let v = state.velocity_ned_mps + a * delay;
        (p, v)
    }

    fn step_times(&self, t0: f64) -> impl Iterator<Item = f64> + '_ {
        (1..=self.config.horizon).map(move |k| t0 + self.config.step_s * k as f64)
    }

    /// Into `path`: aircraft `j`'s path at steps 1..=Np, its latest plan carried to this cycle,
    /// or straight on from its start if it has none yet.
    fn path_into(
        &self,
        j: usize,
        t0: f64,
        start: &(Vector3<f64>, Vector3<f64>),
        plans: &[Option<TimedPlan>],
        path: &mut Vec<Vector3<f64>>,
    ) {
        match &plans[j] {
            Some(p) => p.positions_into(t0, self.config.step_s, self.config.horizon, path),
            None => {
                path.clear();
                path.extend(self.step_times(t0).map(|t| start.0 + start.1 * (t - t0)));
            }
        }
    }

    /// Aircraft `i`'s input to its QP, written into `agent`.
    fn fill_agent_input(
        &self,
        agent: &mut AgentInput,
        i: usize,
        t0: f64,
        start: (Vector3<f64>, Vector3<f64>),
        centralized: bool,
        plans: &[Option<TimedPlan>],
    ) {
        let (np, dt) = (self.config.horizon, self.config.step_s);
        self.path_into(i, t0, &start, plans, &mut agent.linearisation_positions);
        let directions = &mut agent.linearisation_directions;
        match &plans[i] {
            Some(p) => p.directions_into(t0, dt, np, directions),
            None => {
                directions.clear();
                directions.extend(std::iter::repeat_n(horizontal_direction(&start.1), np + 1));
            }
        }
        self.fill_tracking(&mut agent.tracking, i, t0, centralized, plans);
        agent.position_ned_m = start.0;
        agent.velocity_ned_mps = start.1;
        agent.altitude_command_in_force_m =
            self.last_commands[i].map_or(-start.0.z, |c| c.altitude_m);
        agent.altitude_loop_integral = None;
    }

    /// What aircraft `i` tracks over the horizon starting at `t0`, written into `tracking` (its
    /// kind replaced only if it changes, which it does not from cycle to cycle).
    fn fill_tracking(
        &self,
        tracking: &mut Tracking,
        i: usize,
        t0: f64,
        centralized: bool,
        plans: &[Option<TimedPlan>],
    ) {
        let route = &self.scenario.route;
        let slot = |t: f64| self.scenario.slots_at(t)[i];
        let leader_follower = self.scenario.formation.architecture == Architecture::LeaderFollower;
        if leader_follower && i != 0 {
            // The slot turns with the leader's predicted heading and moves with its turn rate.
            let leader_plan = plans[0].as_ref();
            let heading_and_rate = |t: f64| match leader_plan {
                Some(p) => {
                    let v = p.velocity_at(t);
                    (v.y.atan2(v.x), course_rate(&v, &p.acceleration_at(t)))
                }
                None => {
                    let r = route.at_time(t);
                    (r.course_rad, r.course_rate_rps)
                }
            };
            // The slot's offset and its rate at `t`, from one look at the leader's heading.
            let offset_and_rate = |t: f64| {
                let (chi, rate) = heading_and_rate(t);
                let o = slot(t);
                (slot_to_ned(&o, chi), rotated_offset_rate(&o, chi, rate))
            };
            if centralized {
                if !matches!(tracking, Tracking::Relative { .. }) {
                    *tracking = Tracking::Relative {
                        leader: 0,
                        offsets: Vec::new(),
                        offset_rates: Vec::new(),
                    };
                }
                if let Tracking::Relative {
                    leader,
                    offsets,
                    offset_rates,
                } = tracking
                {
                    *leader = 0;
                    offsets.clear();
                    offset_rates.clear();
                    for t in self.step_times(t0) {
                        let (o, o_rate) = offset_and_rate(t);
                        offsets.push(o);
                        offset_rates.push(o_rate);
                    }
                }
                return;
            }
            let (positions, velocities) = absolute(tracking);
            for t in self.step_times(t0) {
                let (o, o_rate) = offset_and_rate(t);
                let (p, v) = match leader_plan {
                    Some(p) => (p.position_at(t) + o, p.velocity_at(t) + o_rate),
                    None => {
                        let r = route.at_time(t);
                        (r.position_ned_m + o, r.velocity_ned_mps + o_rate)
                    }
                };
                positions.push(p);
                velocities.push(v);
            }
            return;
        }
        // The leader, or any aircraft of a virtual structure: the route's point (the virtual
        // point) plus the slot turned with the route's heading.
        let (positions, velocities) = absolute(tracking);
        for t in self.step_times(t0) {
            let r = route.at_time(t);
            let o = slot(t);
            positions.push(r.position_ned_m + slot_to_ned(&o, r.course_rad));
            velocities.push(
                r.velocity_ned_mps + rotated_offset_rate(&o, r.course_rad, r.course_rate_rps),
            );
        }
    }

    /// The obstacles over the horizon and the steady wind, written into `input`.
    fn fill_environment(&self, input: &mut ProblemInput, t0: f64) {
        let obstacles = &self.scenario.obstacles;
        input
            .obstacles
            .resize_with(obstacles.len(), || ObstacleInput {
                centers_ne_m: Vec::new(),
                radius_m: 0.0,
                top_altitude_m: None,
            });
        for (into, o) in input.obstacles.iter_mut().zip(obstacles) {
            into.centers_ne_m.clear();
            into.centers_ne_m
                .extend(self.step_times(t0).map(|t| o.center_at(t)));
            into.radius_m = o.radius_m;
            into.top_altitude_m = o.top_altitude_m;
        }
        input.wind_ned_mps = self.scenario.wind.steady_ned_mps;
    }
}

/// `plan` into `held`, reusing its storage.
fn copy_plan(held: &mut Option<TimedPlan>, plan: &TimedPlan) {
    match held {
        Some(h) => h.clone_from(plan),
        empty => *empty = Some(plan.clone()),
    }
}

/// The margin (m) to keep, on top of the minimum separation, from an aircraft whose newest plan
/// known is `age_s` old, when a fresh one comes every `period_s`: zero up to one period; past
/// it, how far the aircraft could have gone from that plan in the silence s = age - period,
/// turning at up to `accel_mps2` across it, a s^2 / 2, and from the speed `speed_max_mps` on
/// (reached at s = speed / a), at most that speed times s (the rest of the parabola's tangent).
/// It never shrinks as the silence grows: an aircraft not heard from is never assumed gone.
///
/// ```
/// use mpc::controller::staleness_margin_m;
/// assert_eq!(staleness_margin_m(0.1, 0.1, 5.0, 70.0), 0.0);
/// assert!((staleness_margin_m(1.1, 0.1, 5.0, 70.0) - 2.5).abs() < 1e-12);
/// // Past 14 s of silence, linear at 70 m/s.
/// let (a, b) = (staleness_margin_m(20.1, 0.1, 5.0, 70.0), staleness_margin_m(21.1, 0.1, 5.0, 70.0));
/// assert!((b - a - 70.0).abs() < 1e-9);
/// ```
pub fn staleness_margin_m(age_s: f64, period_s: f64, accel_mps2: f64, speed_max_mps: f64) -> f64 {
    // A hair of slack: ages of one period computed from two sums of times differ by rounding.
    let silence_s = age_s - period_s;
    if silence_s <= 1e-9 * period_s.max(1.0) {
        return 0.0;
    }
    let knee_s = speed_max_mps / accel_mps2;
    if silence_s <= knee_s {
        0.5 * accel_mps2 * silence_s * silence_s
    } else {
        speed_max_mps * silence_s - 0.5 * speed_max_mps * knee_s
    }
}

/// An aircraft's input before its first cycle (every vector empty).
fn empty_agent() -> AgentInput {
    AgentInput {
        position_ned_m: Vector3::zeros(),
        velocity_ned_mps: Vector3::zeros(),
        tracking: Tracking::Absolute {
            positions: Vec::new(),
            velocities: Vec::new(),
        },
        linearisation_positions: Vec::new(),
        linearisation_directions: Vec::new(),
        altitude_command_in_force_m: 0.0,
        altitude_loop_integral: None,
    }
}

/// `tracking` as absolute references, emptied: its vectors kept if it was absolute already.
fn absolute(tracking: &mut Tracking) -> (&mut Vec<Vector3<f64>>, &mut Vec<Vector3<f64>>) {
    if let Tracking::Relative {
        offsets,
        offset_rates,
        ..
    } = tracking
    {
        *tracking = Tracking::Absolute {
            positions: std::mem::take(offsets),
            velocities: std::mem::take(offset_rates),
        };
    }
    match tracking {
        Tracking::Absolute {
            positions,
            velocities,
        }
        | Tracking::Relative {
            offsets: positions,
            offset_rates: velocities,
            ..
        } => {
            positions.clear();
            velocities.clear();
            (positions, velocities)
        }
    }
}

/// d/dt of a formation-frame offset turned to NED at course `chi` turning at `rate`.
fn rotated_offset_rate(offset: &Vector3<f64>, chi: f64, rate: f64) -> Vector3<f64> {
    let (s, c) = chi.sin_cos();
    Vector3::new(
        (-offset.x * s - offset.y * c) * rate,
        (offset.x * c - offset.y * s) * rate,
        0.0,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::scenario::QpSolver;

    const SCENARIO: &str = r#"
name = "unit"
duration_s = 60.0
[formation]
shape = "triangle"
spacing_m = 35.0
[route]
kind = "waypoints"
turn_radius_m = 300.0
waypoints = [
    { north_m = 0.0, east_m = 0.0, altitude_m = 100.0, airspeed_mps = 25.0 },
    { north_m = 3000.0, east_m = 0.0, altitude_m = 100.0, airspeed_mps = 25.0 },
]
"#;

    fn altitude_loop() -> AltitudeLoopModel {
        AltitudeLoopModel {
            natural_frequency_rps: 0.75,
            damping: 1.0,
            band_m: 1.3,
        }
    }

    /// Every aircraft at its start, flying its start course and speed, level.
    fn start_states(scenario: &Scenario) -> Vec<VehicleState> {
        scenario
            .vehicles
            .iter()
            .map(|v| {
                let (s, c) = v.course_rad.sin_cos();
                VehicleState {
                    time_s: 0.0,
                    position_ned_m: v.position_ned_m,
                    velocity_ned_mps: Vector3::new(c, s, 0.0) * v.airspeed_mps,
                    roll_rad: 0.0,
                    pitch_rad: 0.05,
                    yaw_rad: v.course_rad,
                    omega_body_rps: Vector3::zeros(),
                    airspeed_mps: v.airspeed_mps,
                    alpha_rad: 0.05,
                    beta_rad: 0.0,
                    course_rad: v.course_rad,
                    flight_path_rad: 0.0,
                    ground_speed_mps: v.airspeed_mps,
                }
            })
            .collect()
    }

    fn force_failures(mpc: &mut FormationMpc) {
        for qp in mpc.qps.iter_mut().flatten().flatten() {
            qp.set_max_iterations(1);
        }
    }

    #[test]
    fn a_failed_solve_keeps_the_previous_plan_carried_forward_and_is_counted() {
        for mode in [MpcMode::Centralized, MpcMode::Decentralized] {
            let mut scenario = Scenario::from_toml_str(SCENARIO, "unit.toml").unwrap();
            scenario.mpc.mode = mode;
            // The failure is forced through clarabel's iteration limit.
            scenario.mpc.qp_solver = QpSolver::Clarabel;
            let mut mpc = FormationMpc::new(&scenario, altitude_loop()).unwrap();
            let states = start_states(&scenario);
            let first = mpc.step(0.0, &states).unwrap();
            assert!(first.solves.iter().all(|s| s.solved && s.failure.is_none()));
            let plans = mpc.plans().to_vec();
            assert!(plans.iter().all(Option::is_some));

            force_failures(&mut mpc);
            let t = 0.1;
            let second = mpc.step(t, &states).unwrap();
            let expected_solves = match mode {
                MpcMode::Centralized => 1,
                MpcMode::Decentralized => 3,
            };
            assert_eq!(second.solves.len(), expected_solves);
            for s in &second.solves {
                assert!(!s.solved);
                assert_eq!(
                    s.failure,
                    Some(SolveFailure::Solver(
                        clarabel::solver::SolverStatus::MaxIterations
                    ))
                );
            }
            // The plans are the first cycle's, and the commands are those plans read at the new
            // cycle's effective time.
            assert_eq!(mpc.plans(), plans.as_slice());
            for (i, cmd) in second.commands.iter().enumerate() {
                let now = MeasuredSpeeds {
                    airspeed_mps: states[i].airspeed_mps,
                    ground_speed_mps: states[i].ground_speed_mps,
                };
                let plan = plans[i].as_ref().unwrap();
                let carried = command_from_plan(
                    plan,
                    second.effective_time_s,
                    COMMAND_LOOKAHEAD_S,
                    &now,
                    scenario.aircraft.gravity_mps2,
                );
                assert_eq!(*cmd, carried, "{mode:?} vehicle {i}");
            }
        }
    }

    /// One aircraft flying north at 25 m/s from the origin, and a wall across its path: a
    /// cylinder of radius 1000 m centred on the route 1040 m ahead, so that its margin (10 m)
    /// begins 30 m ahead. The start is 40 m from its surface, which the scenario accepts.
    const WALL_AHEAD: &str = r#"
name = "wall"
duration_s = 60.0
[formation]
shape = "column"
spacing_m = 35.0
[vehicles]
count = 1
[route]
kind = "waypoints"
turn_radius_m = 300.0
waypoints = [
    { north_m = 0.0, east_m = 0.0, altitude_m = 100.0, airspeed_mps = 25.0 },
    { north_m = 3000.0, east_m = 0.0, altitude_m = 100.0, airspeed_mps = 25.0 },
]
[[obstacles]]
north_m = 1040.0
east_m = 0.0
radius_m = 1000.0
"#;

    /// An obstacle on the path with no room to pass: the slack keeps every solve feasible and its
    /// size is recorded; the same QP without the slack is infeasible, and then the previous plan
    /// carried forward is flown and the failure is recorded.
    ///
    /// Geometry: each cycle's obstacle rows are linearised on the route's centre line, with the
    /// normal pointing straight back, and read `north_k - s_k <= 30`. The along-track limit is
    /// 2 m/s^2, so braking from 25 m/s as hard as it allows the plan is 25 T - T^2 = 150 m further
    /// on at the end of the 10 s horizon, 120 m past the wall; no turn within the bank limit stops
    /// the aircraft short of it either (see the QP test of the same wall in `problem`).
    #[test]
    fn an_obstacle_with_no_room_to_pass_is_flown_on_slack_or_on_the_fallback_and_counted() {
        let mut scenario = Scenario::from_toml_str(WALL_AHEAD, "wall.toml").unwrap();
        // The hard variant below removes the slack from clarabel's sparse form.
        scenario.mpc.qp_solver = QpSolver::Clarabel;
        let mut mpc = FormationMpc::new(&scenario, altitude_loop()).unwrap();
        let (np, dt) = (mpc.config().horizon, mpc.config().step_s);
        let t_end = dt * np as f64;
        let braking = 0.5 * mpc.config().along_accel_max_mps2 * t_end * t_end;
        assert_eq!(braking, 100.0);
        let wall_m = 1040.0 - 1000.0 - scenario.mpc.obstacle_margin_m;
        let mut states = start_states(&scenario);

        // Two cycles with the slack, the second mid-flight, from where the first plan put the
        // aircraft and linearised about that plan.
        for cycle in 0..2 {
            let t = 0.1 * f64::from(cycle);
            let out = mpc.step(t, &states).unwrap();
            let record = out.solves[0];
            assert!(record.solved && record.failure.is_none(), "{record:?}");
            // The least violation, which the exact L1 penalty makes the plan's: from its start
            // (the state predicted to the effective time) 10 s on at its start speed, less the
            // 100 m that braking at the limit takes off, past the wall at 30 m. 120.125 m on the
            // first cycle (start 0.125 m at 25 m/s), 120.615 m on the second (2.615 m, 24.8 m/s).
            let plan = mpc.plans()[0].as_ref().unwrap();
            let start = plan.plan.positions_ned_m[0].x;
            let speed = plan.plan.velocities_ned_mps[0].x;
            let least_slack = start + speed * t_end - braking - wall_m;
            assert!(least_slack > 120.0);
            assert!(
                (record.max_slack_m - least_slack).abs() < 1e-3,
                "cycle {cycle}: slack {} m, least {least_slack} m",
                record.max_slack_m
            );
            assert!(record.max_slack_m > SLACK_USED_M);
            let cmd = out.commands[0];
            assert!(cmd.is_finite(), "{cmd:?}");
            // It slows down, on course.
            assert!(
                cmd.airspeed_mps < 25.0 && cmd.course_rad.abs() < 1e-3,
                "{cmd:?}"
            );
            // The aircraft follows the plan to the next cycle.
            let t_next = t + 0.1;
            states[0].time_s = t_next;
            states[0].position_ned_m = plan.position_at(t_next);
            states[0].velocity_ned_mps = plan.velocity_at(t_next);
            states[0].airspeed_mps = states[0].velocity_ned_mps.norm();
            states[0].ground_speed_mps = states[0].velocity_ned_mps.xy().norm();
        }

        // The same QP without the slack: clarabel finds it infeasible, the failure is recorded,
        // the plan is the last one solved and the command is read from it at the new time.
        let plans = mpc.plans().to_vec();
        for qp in mpc.qps.iter_mut().flatten().flatten() {
            qp.set_keep_out_slack(false);
        }
        let out = mpc.step(0.2, &states).unwrap();
        assert_eq!(
            out.solves,
            vec![SolveRecord {
                solved: false,
                failure: Some(SolveFailure::Solver(
                    clarabel::solver::SolverStatus::PrimalInfeasible
                )),
                iterations: 0,
                max_slack_m: 0.0,
                solver_time_s: 0.0,
            }]
        );
        assert_eq!(mpc.plans(), plans.as_slice());
        let now = MeasuredSpeeds {
            airspeed_mps: states[0].airspeed_mps,
            ground_speed_mps: states[0].ground_speed_mps,
        };
        let carried = command_from_plan(
            plans[0].as_ref().unwrap(),
            out.effective_time_s,
            COMMAND_LOOKAHEAD_S,
            &now,
            scenario.aircraft.gravity_mps2,
        );
        assert_eq!(out.commands, vec![carried]);
        assert!(
            carried.is_finite() && carried.airspeed_mps < 25.0,
            "{carried:?}"
        );
    }

    #[test]
    fn one_mpc_per_aircraft_exchanging_plans_flies_as_one_mpc_for_all() {
        let mut scenario = Scenario::from_toml_str(SCENARIO, "unit.toml").unwrap();
        scenario.mpc.mode = MpcMode::Decentralized;
        let mut all = FormationMpc::new(&scenario, altitude_loop()).unwrap();
        let mut each: Vec<FormationMpc> = (0..3)
            .map(|i| FormationMpc::for_aircraft(&scenario, altitude_loop(), i).unwrap())
            .collect();
        let start = start_states(&scenario);
        for cycle in 0..6 {
            let t = 0.1 * f64::from(cycle);
            // The aircraft fly on straight; a wingman drifts 2 m right so the plans differ.
            let states: Vec<VehicleState> = start
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let mut s = *s;
                    s.position_ned_m += s.velocity_ned_mps * t;
                    if i == 1 {
                        s.position_ned_m.y += 2.0 * t;
                    }
                    s
                })
                .collect();
            let together = all.step(t, &states).unwrap();
            for (i, mpc) in each.iter_mut().enumerate() {
                let alone = mpc.step(t, &states).unwrap();
                assert_eq!(alone.commands, vec![together.commands[i]], "cycle {cycle}");
                // Everything but the measured solve time.
                let (a, b) = (alone.solves[0], together.solves[i]);
                assert_eq!(
                    (a.solved, a.iterations, a.max_slack_m),
                    (b.solved, b.iterations, b.max_slack_m)
                );
            }
            // Publish: every aircraft's plan to every other aircraft's MPC.
            let published: Vec<TimedPlan> = (0..3)
                .map(|i| each[i].plans()[i].clone().unwrap())
                .collect();
            for (i, mpc) in each.iter_mut().enumerate() {
                for (j, plan) in published.iter().enumerate() {
                    if i != j {
                        mpc.set_published_plan(j, plan).unwrap();
                    }
                }
            }
            assert_eq!(
                all.plans(),
                published
                    .into_iter()
                    .map(Some)
                    .collect::<Vec<_>>()
                    .as_slice()
            );
        }
        assert_eq!(
            each[0].set_published_plan(0, all.plans()[0].as_ref().unwrap()),
            Err(MpcError::OwnAircraft(0))
        );
        scenario.mpc.mode = MpcMode::Centralized;
        assert!(matches!(
            FormationMpc::for_aircraft(&scenario, altitude_loop(), 0),
            Err(MpcError::NotDecentralized)
        ));
    }

    /// The unit scenario, decentralized, over a perfect link model.
    fn over_links() -> Scenario {
        let mut scenario = Scenario::from_toml_str(SCENARIO, "unit.toml").unwrap();
        scenario.mpc.mode = MpcMode::Decentralized;
        scenario.links = Some(links::LinkTable {
            seed: 1,
            default: links::LinkParams::PERFECT,
            overrides: Vec::new(),
        });
        scenario
    }

    #[test]
    fn over_links_an_aircraft_knows_only_the_plans_delivered_to_it() {
        let scenario = over_links();
        let mut mpc = FormationMpc::new(&scenario, altitude_loop()).unwrap();
        let states = start_states(&scenario);
        // Nothing delivered: no QP holds a neighbour, whatever the states say.
        let out = mpc.step(0.0, &states).unwrap();
        assert!(out.neighbours.is_empty(), "{:?}", out.neighbours);
        assert!(mpc.view_of(1, 0).is_none());
        // Deliver aircraft 0's plan to aircraft 1 only.
        let plan0 = mpc.plans()[0].clone().unwrap();
        mpc.deliver_plan(1, 0, &plan0).unwrap();
        let mut later = states.clone();
        for s in &mut later {
            s.position_ned_m += s.velocity_ned_mps * 0.1;
        }
        let out = mpc.step(0.1, &later).unwrap();
        assert_eq!(out.neighbours.len(), 1);
        let u = out.neighbours[0];
        assert_eq!((u.aircraft, u.neighbour), (1, 0));
        // One MPC period old: no margin.
        assert!((u.age_s.unwrap() - 0.1).abs() < 1e-9);
        assert_eq!(u.margin_m, 0.0);
        // The others' states are not read: a NaN in them is no error.
        let mut blind = later.clone();
        blind[2].position_ned_m.x = f64::NAN;
        let mut one = FormationMpc::for_aircraft(&scenario, altitude_loop(), 1).unwrap();
        assert!(one.step(0.0, &blind).is_ok());
        blind[1].position_ned_m.x = f64::NAN;
        assert_eq!(one.step(0.1, &blind), Err(MpcError::BadState(1)));
        // Deliveries to aircraft planned elsewhere, or from itself, are refused.
        assert_eq!(one.deliver_plan(0, 2, &plan0), Err(MpcError::NotOwned(0)));
        assert_eq!(
            one.deliver_plan(1, 1, &plan0),
            Err(MpcError::OwnAircraft(1))
        );
        assert_eq!(
            one.deliver_plan(1, 7, &plan0),
            Err(MpcError::NoSuchAircraft(7))
        );
    }

    #[test]
    fn an_old_plan_is_kept_clear_by_a_margin_that_grows_with_its_age() {
        let scenario = over_links();
        let mut mpc = FormationMpc::new(&scenario, altitude_loop()).unwrap();
        let states = start_states(&scenario);
        mpc.step(0.0, &states).unwrap();
        let plan0 = mpc.plans()[0].clone().unwrap();
        mpc.deliver_plan(2, 0, &plan0).unwrap();
        let mut margins = Vec::new();
        for cycle in 1..=30 {
            let t = 0.1 * f64::from(cycle);
            let now: Vec<VehicleState> = states
                .iter()
                .map(|s| {
                    let mut s = *s;
                    s.position_ned_m += s.velocity_ned_mps * t;
                    s
                })
                .collect();
            let out = mpc.step(t, &now).unwrap();
            // Aircraft 2 still holds 0, heard from once at t = 0.
            let u = out
                .neighbours
                .iter()
                .find(|u| u.aircraft == 2 && u.neighbour == 0)
                .expect("an aircraft once heard from is never dropped");
            margins.push(u.margin_m);
            let expected = staleness_margin_m(
                u.age_s.unwrap(),
                0.1,
                mpc.config().lateral_accel_max_mps2,
                2.0 * mpc.config().airspeed_max_mps,
            );
            assert_eq!(u.margin_m, expected);
        }
        assert_eq!(margins[0], 0.0);
        assert!(
            margins.windows(2).all(|w| w[1] > w[0] || w[0] == 0.0),
            "{margins:?}"
        );
        assert!(margins[29] > 10.0, "{margins:?}");
    }

    #[test]
    fn the_neighbour_rule_keeps_the_nearest_within_range() {
        let mut scenario = Scenario::from_toml_str(SCENARIO, "unit.toml").unwrap();
        scenario.mpc.mode = MpcMode::Decentralized;
        let states = start_states(&scenario);
        let held = |rule: NeighbourRule| {
            let mut s = scenario.clone();
            s.mpc.neighbours = rule;
            let mut mpc = FormationMpc::new(&s, altitude_loop()).unwrap();
            let out = mpc.step(0.0, &states).unwrap();
            let sizes: Vec<usize> = mpc.qps().map(|q| q.constraints()).collect();
            let pairs: Vec<(usize, usize)> = out
                .neighbours
                .iter()
                .map(|u| (u.aircraft, u.neighbour))
                .collect();
            (pairs, sizes)
        };
        // The triangle: wingmen 35 m behind the leader on each side, 2 x 24.7 m apart.
        let (all, big) = held(NeighbourRule::ALL);
        assert_eq!(all, vec![(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]);
        let (one, small) = held(NeighbourRule {
            range_m: None,
            nearest: Some(1),
        });
        // Each keeps its nearest; the leader's two are equally near: the lower index.
        assert_eq!(one.len(), 3);
        assert!(one.contains(&(0, 1)));
        assert!(
            small.iter().zip(&big).all(|(s, b)| s < b),
            "{small:?} {big:?}"
        );
        let (none, _) = held(NeighbourRule {
            range_m: Some(1.0),
            nearest: None,
        });
        assert!(none.is_empty());
        // A centralized MPC refuses the rule.
        let mut centralized = scenario.clone();
        centralized.mpc.mode = MpcMode::Centralized;
        centralized.mpc.neighbours.nearest = Some(1);
        assert!(matches!(
            FormationMpc::new(&centralized, altitude_loop()),
            Err(MpcError::NeedsDecentralized(_))
        ));
    }

    #[test]
    fn commands_take_effect_one_compute_delay_later_and_follow_the_route() {
        let scenario = Scenario::from_toml_str(SCENARIO, "unit.toml").unwrap();
        let mut mpc = FormationMpc::new(&scenario, altitude_loop()).unwrap();
        let out = mpc.step(2.0, &start_states(&scenario)).unwrap();
        assert_eq!(out.effective_time_s, 2.0 + scenario.mpc.compute_delay_s);
        for cmd in &out.commands {
            // The route runs due north at 100 m, 25 m/s.
            assert!(cmd.course_rad.abs() < 0.05, "course {}", cmd.course_rad);
            assert!((cmd.altitude_m - 100.0).abs() <= 1.3 + 1e-9);
            assert!((cmd.airspeed_mps - 25.0).abs() < 3.0);
        }
    }

    #[test]
    fn a_state_count_or_a_bad_state_is_an_error() {
        let scenario = Scenario::from_toml_str(SCENARIO, "unit.toml").unwrap();
        let mut mpc = FormationMpc::new(&scenario, altitude_loop()).unwrap();
        let mut states = start_states(&scenario);
        assert_eq!(
            mpc.step(0.0, &states[..2]),
            Err(MpcError::VehicleCount {
                expected: 3,
                got: 2
            })
        );
        states[1].position_ned_m.x = f64::NAN;
        assert_eq!(mpc.step(0.0, &states), Err(MpcError::BadState(1)));
    }
}
