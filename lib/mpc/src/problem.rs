//! The formation QP: the paper's eq. 4 over a horizon of Np steps for one or more aircraft, with
//! the guidance model as equality constraints and the envelope, separation and obstacle limits as
//! inequalities, solved by clarabel.
//!
//! Decision variables, per aircraft: the states x_k = (p_k, v_k) in NED for k = 1..Np and the
//! inputs u_j for j = 0..Nu-1 (u_k = u_{Nu-1} for k >= Nu): the horizontal acceleration
//! (north, east) and the commanded down position (minus the altitude command); then one slack per separation
//! or obstacle constraint row, and one per aircraft and step for its state limits (airspeed band,
//! climb rate, altitude band), which are soft so that a plan exists from any state a disturbance
//! can leave the aircraft in. Input limits (turn, along-track, vertical acceleration) are hard.
//! The cost is
//!
//! ```text
//!   sum_{k=1}^{Np-1} |p_k - r_k|^2_Q + |v_k - rv_k|^2_Qv  +  |p_Np - r_Np|^2_P + |v_Np - rv_Np|^2_Pv
//!   + sum_{k=0}^{Np-1} |a_k|^2_R  +  rho * sum(slack)
//! ```
//!
//! where the reference (r, rv) is either absolute (the route, or a leader's published plan plus a
//! slot offset) or relative to another aircraft's decision variables in the same QP (centralized
//! leader-follower: p_w - p_l - o_k), which keeps the cost matrix constant.
//!
//! The structure (sparsity of P and A, cone sizes) is fixed when the problem is built; every cycle
//! overwrites q, A and b in place (clarabel's `update_q`, `update_A`, `update_b`). Nothing in a
//! scenario changes the structure: constraints that are not needed at a step (pairs far apart, an
//! obstacle the aircraft flies above) keep their row with zero coefficients. So no case rebuilds.

use crate::config::MpcConfig;
use crate::sparse::{Pattern, Triplets};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use shared::scenario::QpSolver;
use thiserror::Error;

mod stage_form;
pub use stage_form::StageForm;

/// How an aircraft's position is scored.
#[derive(Debug, Clone, PartialEq)]
pub enum Tracking {
    /// Towards fixed reference positions and velocities at steps 1..=Np.
    Absolute {
        /// Reference positions, NED (m), one per step 1..=Np.
        positions: Vec<Vector3<f64>>,
        /// Reference velocities, NED (m/s), one per step 1..=Np.
        velocities: Vec<Vector3<f64>>,
    },
    /// Towards another aircraft of the same QP plus an offset: p - p_leader - offset_k.
    Relative {
        /// Index of the leader among the QP's aircraft.
        leader: usize,
        /// Slot offsets in NED (m), one per step 1..=Np.
        offsets: Vec<Vector3<f64>>,
        /// Time derivatives of the offsets (m/s), one per step 1..=Np.
        offset_rates: Vec<Vector3<f64>>,
    },
}

/// One aircraft's data for a cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentInput {
    /// Position at the start of the plan, NED (m).
    pub position_ned_m: Vector3<f64>,
    /// Velocity at the start of the plan, NED (m/s).
    pub velocity_ned_mps: Vector3<f64>,
    /// What it tracks.
    pub tracking: Tracking,
    /// The previous plan's positions at steps 1..=Np (shifted to this cycle): where the
    /// separation and obstacle constraints are linearised.
    pub linearisation_positions: Vec<Vector3<f64>>,
    /// The previous plan's horizontal direction of travel (unit) at steps 0..=Np: where the
    /// airspeed and turn limits are linearised.
    pub linearisation_directions: Vec<Vector2<f64>>,
    /// The altitude command the autopilot holds at the start of the plan (m): with the measured
    /// climb rate it gives the altitude loop's integral state when no previous plan carries it.
    pub altitude_command_in_force_m: f64,
    /// The altitude loop's integral state at the start (m s), if the caller knows it; `None`
    /// estimates it from the measured climb rate and the command in force, which is what the
    /// controller does: a value carried along the previous plan drifts away from the autopilot's
    /// real integrator, which the climb rate measures.
    pub altitude_loop_integral: Option<f64>,
}

/// A moving circle in the horizontal plane to stay out of.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleInput {
    /// Centre at steps 1..=Np, north-east (m).
    pub centers_ne_m: Vec<Vector2<f64>>,
    /// Radius (m), before the margin.
    pub radius_m: f64,
    /// Top altitude (m); above it plus the margin there is nothing to avoid.
    pub top_altitude_m: Option<f64>,
}

/// Everything that changes from cycle to cycle.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ProblemInput {
    /// The QP's aircraft.
    pub agents: Vec<AgentInput>,
    /// Other aircraft to keep clear of (decentralized): their published paths, and the margin
    /// their age calls for.
    pub neighbours: Vec<NeighbourInput>,
    /// Obstacles.
    pub obstacles: Vec<ObstacleInput>,
    /// Steady wind, NED (m/s): the airspeed band applies to velocity minus wind.
    pub wind_ned_mps: Vector3<f64>,
}

/// Another aircraft to keep clear of, as known to the one planning (decentralized).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NeighbourInput {
    /// Its positions at steps 1..=Np, NED (m): its published plan carried to this cycle.
    pub path: Vec<Vector3<f64>>,
    /// Added to the minimum separation from it at every step (m): how far it may be off that
    /// path because what is known of it is old. Zero for a plan of the cycle before.
    pub margin_m: f64,
}

/// The fixed shape of a problem.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProblemShape {
    /// Aircraft whose plans are decided in this QP.
    pub agents: usize,
    /// For each, `Some(l)` if it tracks an offset from agent `l` (centralized leader-follower).
    pub leader_of: Vec<Option<usize>>,
    /// External paths to keep clear of.
    pub neighbours: usize,
    /// Obstacles.
    pub obstacles: usize,
}

/// One aircraft's plan: the guidance model's trajectory from the start state.
#[derive(Debug, PartialEq, Default)]
pub struct AgentPlan {
    /// Positions at steps 0..=Np, NED (m); step 0 is the start state.
    pub positions_ned_m: Vec<Vector3<f64>>,
    /// Velocities at steps 0..=Np, NED (m/s).
    pub velocities_ned_mps: Vec<Vector3<f64>>,
    /// Accelerations over steps 0..Np-1, NED (m/s^2): the horizontal input, and the vertical
    /// acceleration the altitude loop gives at the start of each step.
    pub accelerations_ned_mps2: Vec<Vector3<f64>>,
    /// Altitude commands over steps 0..Np-1 (m): the vertical input.
    pub altitude_commands_m: Vec<f64>,
    /// The altitude loop's integral state at steps 0..=Np (m s).
    pub altitude_loop_integrals: Vec<f64>,
}

impl Clone for AgentPlan {
    fn clone(&self) -> Self {
        Self {
            positions_ned_m: self.positions_ned_m.clone(),
            velocities_ned_mps: self.velocities_ned_mps.clone(),
            accelerations_ned_mps2: self.accelerations_ned_mps2.clone(),
            altitude_commands_m: self.altitude_commands_m.clone(),
            altitude_loop_integrals: self.altitude_loop_integrals.clone(),
        }
    }

    /// Into the vectors already there (no heap call once they have the plan's length).
    fn clone_from(&mut self, source: &Self) {
        self.positions_ned_m.clone_from(&source.positions_ned_m);
        self.velocities_ned_mps
            .clone_from(&source.velocities_ned_mps);
        self.accelerations_ned_mps2
            .clone_from(&source.accelerations_ned_mps2);
        self.altitude_commands_m
            .clone_from(&source.altitude_commands_m);
        self.altitude_loop_integrals
            .clone_from(&source.altitude_loop_integrals);
    }
}

impl AgentPlan {
    /// Every vector emptied, its storage kept.
    fn clear(&mut self) {
        self.positions_ned_m.clear();
        self.velocities_ned_mps.clear();
        self.accelerations_ned_mps2.clear();
        self.altitude_commands_m.clear();
        self.altitude_loop_integrals.clear();
    }

    /// Writes aircraft `ag`'s plan from its solved variables, its storage reused. `state(k, c)`
    /// is component c of step k's state (k in 1..=Np): 0-2 the position, 3-4 the horizontal
    /// velocity, [`XI_COMPONENT`] the altitude loop's integral; `input(k, c)` component c of step
    /// k's input (k in 0..Np): 0-1 the horizontal acceleration, 2 the altitude command, down.
    /// Both solvers lay their variables out so. The plan's climb rate is the one the altitude
    /// loop gives under the command.
    fn write(
        &mut self,
        cfg: &MpcConfig,
        ag: &AgentInput,
        state: impl Fn(usize, usize) -> f64,
        input: impl Fn(usize, usize) -> f64,
    ) {
        let np = cfg.horizon;
        let (a1, a2) = altitude_loop_coefficients(
            cfg.altitude_loop_natural_frequency_rps,
            cfg.altitude_loop_damping,
        );
        self.clear();
        self.positions_ned_m.push(ag.position_ned_m);
        self.velocities_ned_mps.push(ag.velocity_ned_mps);
        self.altitude_loop_integrals.push(vertical_start(cfg, ag).1);
        for k in 1..=np {
            self.positions_ned_m
                .push(Vector3::from_fn(|c, _| state(k, c)));
            self.velocities_ned_mps
                .push(Vector3::new(state(k, 3), state(k, 4), 0.0));
            self.altitude_loop_integrals.push(state(k, XI_COMPONENT));
        }
        let z_command = |k: usize| input(k.min(np - 1), 2);
        for (k, v) in self.velocities_ned_mps.iter_mut().enumerate() {
            v.z = a1 * (z_command(k) - self.positions_ned_m[k].z)
                + a2 * self.altitude_loop_integrals[k];
        }
        let velocities = &self.velocities_ned_mps;
        for k in 0..np {
            self.altitude_commands_m.push(-input(k, 2));
            self.accelerations_ned_mps2.push(Vector3::new(
                input(k, 0),
                input(k, 1),
                (velocities[k + 1].z - velocities[k].z) / cfg.step_s,
            ));
        }
    }
}

/// The outcome of one solve.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Solution {
    /// One plan per agent.
    pub plans: Vec<AgentPlan>,
    /// Solver status.
    pub status: SolverStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Largest slack (m): above zero, a separation or obstacle constraint had to give.
    pub max_slack_m: f64,
    /// Largest slack on a state limit (airspeed m/s, climb rate m/s or altitude m).
    pub max_state_slack: f64,
    /// Objective value.
    pub objective: f64,
    /// Clarabel's own measurement of its solve time (s).
    pub solver_time_s: f64,
}

/// Why a problem could not be built or solved.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ProblemError {
    /// The input's sizes do not match the problem's shape.
    #[error("problem input does not match its shape: {0}")]
    Shape(&'static str),
    /// A leader index is out of range or an agent leads itself.
    #[error("agent {agent} follows leader {leader}, which is not another agent of this QP")]
    BadLeader {
        /// The follower.
        agent: usize,
        /// Its leader index.
        leader: usize,
    },
    /// Clarabel refused the problem data, or an in-place update of it.
    #[error("clarabel refused {what}")]
    Solver {
        /// What was given to it.
        what: &'static str,
        /// Clarabel's error.
        #[source]
        source: SolverFault,
    },
    /// The solver ended without a usable solution.
    #[error("QP not solved: {0:?}")]
    NotSolved(SolverStatus),
    /// An input number is NaN or infinite.
    #[error("problem input holds a non-finite number")]
    NotFinite,
    /// The stage solver refused the problem in stage form.
    #[error("the stage solver refused the problem")]
    Stage {
        /// Its error.
        #[source]
        source: stage_qp::SolveError,
    },
}

/// Clarabel's own error, kept as the source of [`ProblemError::Solver`]. Shared, so that the
/// errors stay cloneable; two are equal when they are the same error.
#[derive(Debug, Clone)]
pub struct SolverFault(std::sync::Arc<dyn std::error::Error + Send + Sync>);

impl SolverFault {
    fn of(
        what: &'static str,
        error: impl std::error::Error + Send + Sync + 'static,
    ) -> ProblemError {
        ProblemError::Solver {
            what,
            source: Self(std::sync::Arc::new(error)),
        }
    }
}

impl PartialEq for SolverFault {
    fn eq(&self, other: &Self) -> bool {
        std::sync::Arc::ptr_eq(&self.0, &other.0)
    }
}

impl std::fmt::Display for SolverFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for SolverFault {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

const STATE: usize = 6;
/// The state component holding the altitude loop's integral, in both solvers' layouts (the
/// sparse QP's sixth state slot; the stage form's too).
const XI_COMPONENT: usize = 5;
const INPUT: usize = 3;

/// Exact zero-order-hold discretisation over `dt` of the autopilot's closed altitude loop, in
/// down position z and the loop's integral state xi = integral of (z_c - z):
///
/// ```text
/// z'  = 2 zeta w_n (z_c - z) + w_n^2 xi       (the PI altitude loop with the pitch loop taken as fast)
/// xi' = z_c - z
/// ```
///
/// whose transfer function z/z_c = (2 zeta w_n s + w_n^2) / (s^2 + 2 zeta w_n s + w_n^2) is the
/// design model of the altitude loop (`autopilot_proc::design`). Returns (Phi, Gamma) with
/// (z, xi)_{k+1} = Phi (z, xi)_k + Gamma z_c,k.
pub fn altitude_loop_discrete(
    natural_frequency_rps: f64,
    damping: f64,
    dt_s: f64,
) -> (Matrix2<f64>, Vector2<f64>) {
    let (a1, a2) = altitude_loop_coefficients(natural_frequency_rps, damping);
    let mut m = Matrix3::zeros();
    m[(0, 0)] = -a1;
    m[(0, 1)] = a2;
    m[(0, 2)] = a1;
    m[(1, 0)] = -1.0;
    m[(1, 2)] = 1.0;
    let e = (m * dt_s).exp();
    (
        e.fixed_view::<2, 2>(0, 0).into_owned(),
        e.fixed_view::<2, 1>(0, 2).into_owned(),
    )
}

/// (2 zeta w_n, w_n^2): the proportional and integral coefficients of the altitude loop.
pub fn altitude_loop_coefficients(natural_frequency_rps: f64, damping: f64) -> (f64, f64) {
    (
        2.0 * damping * natural_frequency_rps,
        natural_frequency_rps * natural_frequency_rps,
    )
}

/// Weight on the altitude command's distance from the previous plan's altitude (1/m^2): small
/// against the position weights, so the command is decided by tracking, not by this term.
const ALTITUDE_COMMAND_WEIGHT: f64 = 0.0001;

/// One cycle's QP as clarabel receives it: minimise 1/2 x'Px + q'x subject to Ax + s = b with s
/// in the zero cone for the first `equalities` rows and in the nonnegative cone for the rest.
/// A snapshot for benchmarks and for other solvers ([`FormationQp::data`]).
#[derive(Debug, Clone)]
pub struct QpData {
    /// The cost matrix, upper triangle.
    pub p: CscMatrix<f64>,
    /// The linear cost.
    pub q: Vec<f64>,
    /// The constraint matrix.
    pub a: CscMatrix<f64>,
    /// The constraint right-hand side.
    pub b: Vec<f64>,
    /// Number of equality rows (first in `a`).
    pub equalities: usize,
    /// The column of the first aircraft's first horizontal input (north acceleration at step 0).
    pub first_input_column: usize,
}

/// The QP of one MPC instance: structure built once, data updated every cycle.
pub struct FormationQp {
    config: MpcConfig,
    shape: ProblemShape,
    n_vars: usize,
    n_eq: usize,
    n_rows: usize,
    pairs: Vec<(usize, usize)>,
    a_pattern: Pattern,
    p_matrix: CscMatrix<f64>,
    solver: DefaultSolver<f64>,
    vertical_phi: Matrix2<f64>,
    vertical_gamma: Vector2<f64>,
    /// The coefficient of each separation and obstacle slack in its own row: -1, the soft
    /// constraint, always outside tests; 0 makes the rows hard (`set_keep_out_slack`, test only).
    keep_out_slack_coefficient: f64,
    /// The same QP in stage form.
    form: StageForm,
    /// The stage solver, when the QP's solver is `riccati` (clarabel then holds a placeholder).
    stage_solver: Option<stage_qp::Solver>,
    /// The stage QP the stage solver solves, rewritten in place every cycle.
    stage_problem: stage_qp::StageQp,
    /// The monotonic clock the stage solver's time is read from (s), if one was handed over.
    stopwatch: Option<fn() -> f64>,
    /// The stage form of the last solve, kept when asked (`keep_stage_form`).
    last_stage: Option<stage_qp::StageQp>,
    keep_stage: bool,
    // Scratch, reused every cycle.
    a_triplets: Triplets,
    a_values: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
}

impl std::fmt::Debug for FormationQp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FormationQp")
            .field("shape", &self.shape)
            .field("n_vars", &self.n_vars)
            .field("n_rows", &self.n_rows)
            .finish()
    }
}

pub use shared::scenario::LinearSolver;

/// Clarabel's name of `method` (its `direct_solve_method` setting).
pub fn clarabel_method(method: LinearSolver) -> &'static str {
    match method {
        LinearSolver::Qdldl => "qdldl",
        LinearSolver::Faer => "faer",
    }
}

/// Both linear solvers, in report order.
pub const LINEAR_SOLVERS: [LinearSolver; 2] = [LinearSolver::Qdldl, LinearSolver::Faer];

/// The clarabel settings every formation QP is solved with, for `method`.
///
/// Presolve off and structural zeros kept: both are required for in-place data updates.
/// Equilibration and iterative refinement off: on the QPs of a triangle flight (recorded by
/// `bench`, Np 20 and 30, the same 40 QPs each way) equilibration took the interior point from
/// 16 iterations to 11 without it, and refinement spent a third of each KKT solve; together
/// they halved the solve time (Np 30: p50 15.4 -> 7.6 ms) for objectives equal to 1e-9
/// relative. The QP is already scaled (metres, seconds, weights near 1), which is why
/// equilibration only costs here. The tolerances stay clarabel's defaults (1e-8).
pub fn solver_settings(method: LinearSolver) -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .equilibrate_enable(false)
        .iterative_refinement_enable(false)
        .max_iter(100)
        .direct_solve_method(clarabel_method(method).to_string())
        .build()
        .expect("static clarabel settings are valid")
}

impl FormationQp {
    /// Sets clarabel's iteration limit (tests force failed solves with it).
    #[cfg(test)]
    pub(crate) fn set_max_iterations(&mut self, max_iter: u32) {
        let mut settings = self.solver.settings().clone();
        settings.max_iter = max_iter;
        self.solver
            .update_settings(settings)
            .expect("the iteration limit may change between solves");
    }

    /// Tightens clarabel's tolerances to `tol` (tests compare other solvers with its answers).
    #[cfg(test)]
    pub(crate) fn set_tolerances(&mut self, tol: f64) {
        let mut settings = self.solver.settings().clone();
        settings.tol_gap_abs = tol;
        settings.tol_gap_rel = tol;
        settings.tol_feas = tol;
        settings.tol_ktratio = tol;
        self.solver
            .update_settings(settings)
            .expect("tolerances may change between solves");
    }

    /// Takes the slacks out of the separation and obstacle rows (`false`) or puts them back
    /// (`true`, as built). Without them each row reads -n.(p - p_other) <= -d_min exactly: the
    /// hard-constrained problem, which tests solve to show what the slack is for. The slack's
    /// coefficient stays in the matrix as a stored zero, so the structure, and the solver, are
    /// the same; the slack itself is then tied to nothing and its penalty keeps it at zero.
    #[cfg(test)]
    pub(crate) fn set_keep_out_slack(&mut self, enabled: bool) {
        self.keep_out_slack_coefficient = if enabled { -1.0 } else { 0.0 };
    }

    /// Builds the structure for `shape` and sets it up with `input`'s data.
    pub fn new(
        config: MpcConfig,
        shape: ProblemShape,
        input: &ProblemInput,
    ) -> Result<Self, ProblemError> {
        if shape.leader_of.len() != shape.agents {
            return Err(ProblemError::Shape("leader_of has one entry per agent"));
        }
        for (agent, l) in shape.leader_of.iter().enumerate() {
            if let Some(leader) = *l
                && (leader >= shape.agents || leader == agent)
            {
                return Err(ProblemError::BadLeader { agent, leader });
            }
        }
        let pairs: Vec<(usize, usize)> = (0..shape.agents)
            .flat_map(|a| ((a + 1)..shape.agents).map(move |b| (a, b)))
            .collect();
        let np = config.horizon;
        let nc = config.constraint_horizon;
        let per_agent = STATE * np + INPUT * config.control_horizon;
        let n_separation_slacks =
            nc * (pairs.len() + shape.agents * (shape.neighbours + shape.obstacles));
        let n_vars = per_agent * shape.agents + n_separation_slacks + shape.agents * np;
        let (vertical_phi, vertical_gamma) = altitude_loop_discrete(
            config.altitude_loop_natural_frequency_rps,
            config.altitude_loop_damping,
            config.step_s,
        );
        let mut qp = Self {
            vertical_phi,
            vertical_gamma,
            keep_out_slack_coefficient: -1.0,
            n_vars,
            n_eq: 0,
            n_rows: 0,
            pairs,
            a_pattern: Pattern::new(&Triplets::default(), 0, 0),
            p_matrix: CscMatrix::zeros((0, 0)),
            solver: placeholder_solver()?,
            form: StageForm::new(config.clone(), shape.clone()),
            stage_solver: None,
            stage_problem: stage_qp::StageQp::default(),
            stopwatch: None,
            last_stage: None,
            keep_stage: false,
            a_triplets: Triplets::default(),
            a_values: Vec::new(),
            q: vec![0.0; n_vars],
            b: Vec::new(),
            config,
            shape,
        };
        qp.check_input(input)?;
        let p_triplets = qp.cost_matrix();
        let p_pattern = Pattern::new(&p_triplets, n_vars, n_vars);
        qp.p_matrix = p_pattern.matrix(&p_triplets);
        qp.assemble(input);
        qp.a_pattern = Pattern::new(&qp.a_triplets, qp.n_rows, n_vars);
        if qp.config.qp_solver == QpSolver::Riccati {
            qp.form.build_into(input, &mut qp.stage_problem);
            let solver = stage_qp::Solver::new(&qp.stage_problem, stage_qp::Settings::default())
                .map_err(|source| ProblemError::Stage { source })?;
            qp.stage_solver = Some(solver);
            return Ok(qp);
        }
        let a = qp.a_pattern.matrix(&qp.a_triplets);
        let cones = [
            SupportedConeT::ZeroConeT(qp.n_eq),
            SupportedConeT::NonnegativeConeT(qp.n_rows - qp.n_eq),
        ];
        qp.solver = DefaultSolver::new(
            &qp.p_matrix,
            &qp.q,
            &a,
            &qp.b,
            &cones,
            solver_settings(qp.config.linear_solver),
        )
        .map_err(|e| SolverFault::of("the problem data", e))?;
        Ok(qp)
    }

    /// Number of decision variables.
    pub fn variables(&self) -> usize {
        self.n_vars
    }

    /// Number of constraint rows (equalities first).
    pub fn constraints(&self) -> usize {
        self.n_rows
    }

    /// The fixed shape.
    pub fn shape(&self) -> &ProblemShape {
        &self.shape
    }

    /// The QP data of the last [`FormationQp::solve`] (or of construction): the same numbers
    /// clarabel solved. With `qp_solver = "riccati"` the sparse form is not assembled per
    /// solve, and this is the data of construction; [`FormationQp::stage_data`] is the QP solved.
    pub fn data(&self) -> QpData {
        QpData {
            p: self.p_matrix.clone(),
            q: self.q.clone(),
            a: self.a_pattern.matrix(&self.a_triplets),
            b: self.b.clone(),
            equalities: self.n_eq,
            first_input_column: self.input_var(0, 0, 0),
        }
    }

    fn state_var(&self, agent: usize, k: usize, component: usize) -> usize {
        debug_assert!(k >= 1 && k <= self.config.horizon);
        agent * (STATE * self.config.horizon + INPUT * self.config.control_horizon)
            + STATE * (k - 1)
            + component
    }

    /// The input variable applied over step k (held after the control horizon).
    fn input_var(&self, agent: usize, k: usize, component: usize) -> usize {
        let j = k.min(self.config.control_horizon - 1);
        agent * (STATE * self.config.horizon + INPUT * self.config.control_horizon)
            + STATE * self.config.horizon
            + INPUT * j
            + component
    }

    fn slack_base(&self) -> usize {
        self.shape.agents * (STATE * self.config.horizon + INPUT * self.config.control_horizon)
    }

    /// The slack shared by agent `a`'s state limits (airspeed, climb rate, altitude) at step k:
    /// after the separation and obstacle slacks.
    fn state_slack(&self, a: usize, k: usize) -> usize {
        self.n_vars - self.shape.agents * self.config.horizon + a * self.config.horizon + (k - 1)
    }

    /// Down position and altitude-loop integral state at the plan's start. The integral is not
    /// measured: it follows from the measured climb rate and the command in force, through
    /// z' = a1 (z_c - z) + a2 xi.
    fn vertical_start(&self, ag: &AgentInput) -> (f64, f64) {
        vertical_start(&self.config, ag)
    }

    fn check_input(&self, input: &ProblemInput) -> Result<(), ProblemError> {
        let np = self.config.horizon;
        if input.agents.len() != self.shape.agents {
            return Err(ProblemError::Shape("one AgentInput per agent"));
        }
        if input.neighbours.len() != self.shape.neighbours
            || input.neighbours.iter().any(|n| n.path.len() != np)
        {
            return Err(ProblemError::Shape("one path of Np points per neighbour"));
        }
        if input.obstacles.len() != self.shape.obstacles
            || input.obstacles.iter().any(|o| o.centers_ne_m.len() != np)
        {
            return Err(ProblemError::Shape("one centre per step per obstacle"));
        }
        let finite3 = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        let finite2 = |v: &Vector2<f64>| v.iter().all(|x| x.is_finite());
        for (a, agent) in input.agents.iter().enumerate() {
            if agent.linearisation_positions.len() != np
                || agent.linearisation_directions.len() != np + 1
            {
                return Err(ProblemError::Shape("linearisation points per step"));
            }
            let ok = match &agent.tracking {
                Tracking::Absolute {
                    positions,
                    velocities,
                } => {
                    if positions.len() != np || velocities.len() != np {
                        return Err(ProblemError::Shape("one reference per step"));
                    }
                    if self.shape.leader_of[a].is_some() {
                        return Err(ProblemError::Shape("a follower needs relative tracking"));
                    }
                    positions.iter().all(finite3) && velocities.iter().all(finite3)
                }
                Tracking::Relative {
                    leader,
                    offsets,
                    offset_rates,
                } => {
                    if offsets.len() != np || offset_rates.len() != np {
                        return Err(ProblemError::Shape("one offset per step"));
                    }
                    if self.shape.leader_of[a] != Some(*leader) {
                        return Err(ProblemError::Shape(
                            "relative tracking must follow the shape's leader",
                        ));
                    }
                    offsets.iter().all(finite3) && offset_rates.iter().all(finite3)
                }
            };
            let ok = ok
                && finite3(&agent.position_ned_m)
                && finite3(&agent.velocity_ned_mps)
                && agent.altitude_command_in_force_m.is_finite()
                && agent.altitude_loop_integral.is_none_or(f64::is_finite)
                && agent.linearisation_positions.iter().all(finite3)
                && agent.linearisation_directions.iter().all(finite2);
            if !ok {
                return Err(ProblemError::NotFinite);
            }
        }
        let ok = input
            .neighbours
            .iter()
            .all(|n| n.path.iter().all(finite3) && n.margin_m.is_finite() && n.margin_m >= 0.0)
            && input
                .obstacles
                .iter()
                .all(|o| o.centers_ne_m.iter().all(finite2) && o.radius_m.is_finite())
            && finite3(&input.wind_ned_mps);
        if ok {
            Ok(())
        } else {
            Err(ProblemError::NotFinite)
        }
    }

    /// Diagonal weight of state component `c` (0..3 position, 3..5 horizontal velocity) at step
    /// k. Component 5 is the altitude loop's integral state, which is not scored: the vertical is
    /// tracked by position.
    fn state_weight(&self, k: usize, c: usize) -> f64 {
        state_weight(&self.config, k, c)
    }

    /// The constant cost matrix P (upper triangle): 2 x the quadratic weights.
    fn cost_matrix(&self) -> Triplets {
        let mut t = Triplets::default();
        let cfg = &self.config;
        let upper = |t: &mut Triplets, i: usize, j: usize, v: f64| {
            t.push(i.min(j), i.max(j), v);
        };
        for a in 0..self.shape.agents {
            for k in 1..=cfg.horizon {
                for c in 0..STATE {
                    let w = 2.0 * self.state_weight(k, c);
                    let i = self.state_var(a, k, c);
                    upper(&mut t, i, i, w);
                    if let Some(l) = self.shape.leader_of[a] {
                        let j = self.state_var(l, k, c);
                        upper(&mut t, j, j, w);
                        upper(&mut t, i, j, -w);
                    }
                }
            }
            for j in 0..cfg.control_horizon {
                // The last free input is applied for every step from Nu-1 to Np-1.
                let uses = if j + 1 == cfg.control_horizon {
                    cfg.horizon - cfg.control_horizon + 1
                } else {
                    1
                };
                for c in 0..2 {
                    let i = self.input_var(a, j, c);
                    upper(&mut t, i, i, 2.0 * cfg.weight_acceleration * uses as f64);
                }
                // The altitude command is kept near where the plan goes (a small effort term;
                // the band constraint bounds it).
                let i = self.input_var(a, j, 2);
                upper(&mut t, i, i, 2.0 * ALTITUDE_COMMAND_WEIGHT * uses as f64);
            }
        }
        // A whisker of curvature on the slacks keeps the KKT system quasi-definite.
        for s in self.slack_base()..self.n_vars {
            upper(&mut t, s, s, 1e-6);
        }
        t
    }

    /// Fills the constraint triplets, b and q for `input`, in a fixed order.
    fn assemble(&mut self, input: &ProblemInput) {
        let cfg = self.config.clone();
        let (np, nc, dt) = (cfg.horizon, cfg.constraint_horizon, cfg.step_s);
        let mut t = std::mem::take(&mut self.a_triplets);
        t.clear();
        let mut b = std::mem::take(&mut self.b);
        b.clear();
        let mut row = 0usize;

        // Equalities: the guidance model. Horizontally a double integrator driven by the
        // acceleration; vertically the closed altitude loop driven by the altitude command.
        let (phi, gamma) = (self.vertical_phi, self.vertical_gamma);
        for a in 0..self.shape.agents {
            let ag = &input.agents[a];
            for k in 0..np {
                for c in 0..2 {
                    // Position: p_{k+1} - p_k - dt v_k - dt^2/2 a_k = 0.
                    t.push(row, self.state_var(a, k + 1, c), 1.0);
                    t.push(row, self.input_var(a, k, c), -0.5 * dt * dt);
                    if k == 0 {
                        b.push(ag.position_ned_m[c] + dt * ag.velocity_ned_mps[c]);
                    } else {
                        t.push(row, self.state_var(a, k, c), -1.0);
                        t.push(row, self.state_var(a, k, 3 + c), -dt);
                        b.push(0.0);
                    }
                    row += 1;
                    // Velocity: v_{k+1} - v_k - dt a_k = 0.
                    t.push(row, self.state_var(a, k + 1, 3 + c), 1.0);
                    t.push(row, self.input_var(a, k, c), -dt);
                    if k == 0 {
                        b.push(ag.velocity_ned_mps[c]);
                    } else {
                        t.push(row, self.state_var(a, k, 3 + c), -1.0);
                        b.push(0.0);
                    }
                    row += 1;
                }
                // Vertical: (z, xi)_{k+1} = Phi (z, xi)_k + Gamma z_c,k.
                let (z0, xi0) = self.vertical_start(ag);
                for (r, var_next) in [
                    (0, self.state_var(a, k + 1, 2)),
                    (1, self.state_var(a, k + 1, 5)),
                ] {
                    t.push(row, var_next, 1.0);
                    t.push(row, self.input_var(a, k, 2), -gamma[r]);
                    if k == 0 {
                        b.push(phi[(r, 0)] * z0 + phi[(r, 1)] * xi0);
                    } else {
                        t.push(row, self.state_var(a, k, 2), -phi[(r, 0)]);
                        t.push(row, self.state_var(a, k, 5), -phi[(r, 1)]);
                        b.push(0.0);
                    }
                    row += 1;
                }
            }
        }
        self.n_eq = row;

        // Inequalities, G x <= h.
        let wind_h = Vector2::new(input.wind_ned_mps.x, input.wind_ned_mps.y);
        for a in 0..self.shape.agents {
            let ag = &input.agents[a];
            for k in 1..=np {
                let d = ag.linearisation_directions[k];
                let (vn, ve) = (self.state_var(a, k, 3), self.state_var(a, k, 4));
                // Airspeed band along the direction of travel: Vmin <= d.(v - w) <= Vmax.
                // The state limits are soft, with one slack per step: a gust or the autopilot's
                // own error can put the aircraft outside them, and the plan must still exist.
                let s_k = self.state_slack(a, k);
                let d_wind = d.dot(&wind_h);
                let pd = self.state_var(a, k, 2);
                // Airspeed band, altitude band (altitude = -down).
                let rows: [(&[(usize, f64)], f64); 4] = [
                    (&[(vn, d.x), (ve, d.y)], cfg.airspeed_max_mps + d_wind),
                    (&[(vn, -d.x), (ve, -d.y)], -(cfg.airspeed_min_mps + d_wind)),
                    (&[(pd, -1.0)], cfg.altitude_max_m),
                    (&[(pd, 1.0)], -cfg.altitude_min_m),
                ];
                for (coefs, bound) in rows {
                    for &(var, c) in coefs {
                        t.push(row, var, c);
                    }
                    t.push(row, s_k, -1.0);
                    b.push(bound);
                    row += 1;
                }
            }
            for k in 0..np {
                let d = ag.linearisation_directions[k];
                let n = Vector2::new(-d.y, d.x);
                let (an, ae, ad) = (
                    self.input_var(a, k, 0),
                    self.input_var(a, k, 1),
                    self.input_var(a, k, 2),
                );
                // Turn limit: |n.a| <= g tan(bank limit); along-track: |d.a| <= limit.
                for (dir, limit) in [
                    (n, cfg.lateral_accel_max_mps2),
                    (d, cfg.along_accel_max_mps2),
                ] {
                    t.push(row, an, dir.x);
                    t.push(row, ae, dir.y);
                    b.push(limit);
                    row += 1;
                    t.push(row, an, -dir.x);
                    t.push(row, ae, -dir.y);
                    b.push(limit);
                    row += 1;
                }
                // Vertical: the climb rate under the step's command, z'_k = a1 (z_c,k - z_k) +
                // a2 xi_k, within the climb limit, and its change per step within the vertical
                // acceleration limit (both soft, on the next step's state slack: a disturbance can
                // leave the aircraft climbing faster than the limits allow); the command within
                // the autopilot's band of the predicted altitude (hard: commanding the predicted
                // altitude always meets it).
                let (a1, a2) = altitude_loop_coefficients(
                    cfg.altitude_loop_natural_frequency_rps,
                    cfg.altitude_loop_damping,
                );
                let (z0, xi0) = self.vertical_start(ag);
                let s_next = self.state_slack(a, k + 1);
                // Pushes coef * z'_k into `row` and returns the constant part it contributes.
                let climb_rate = |t: &mut Triplets, row: usize, k: usize, coef: f64| -> f64 {
                    t.push(row, self.input_var(a, k, 2), coef * a1);
                    if k == 0 {
                        coef * (-a1 * z0 + a2 * xi0)
                    } else {
                        t.push(row, self.state_var(a, k, 2), -coef * a1);
                        t.push(row, self.state_var(a, k, 5), coef * a2);
                        0.0
                    }
                };
                for sign in [1.0, -1.0] {
                    let constant = climb_rate(&mut t, row, k, sign);
                    t.push(row, s_next, -1.0);
                    b.push(cfg.climb_rate_max_mps - constant);
                    row += 1;
                }
                let step_change = cfg.vertical_accel_max_mps2 * dt;
                for sign in [1.0, -1.0] {
                    let mut constant = climb_rate(&mut t, row, k, sign);
                    if k == 0 {
                        constant -= sign * ag.velocity_ned_mps.z;
                    } else {
                        constant += climb_rate(&mut t, row, k - 1, -sign);
                    }
                    t.push(row, s_next, -1.0);
                    b.push(step_change - constant);
                    row += 1;
                }
                if k < cfg.control_horizon {
                    for sign in [1.0, -1.0] {
                        // sign (z_c,k - z_k) <= band.
                        t.push(row, ad, sign);
                        if k == 0 {
                            b.push(cfg.altitude_band_m + sign * z0);
                        } else {
                            t.push(row, self.state_var(a, k, 2), -sign);
                            b.push(cfg.altitude_band_m);
                        }
                        row += 1;
                    }
                }
            }
        }

        // Separation and obstacle rows: -n.(p - p_other) - s <= -d_min, linearised about the
        // previous plan, with n the unit vector between the linearisation points. Rows that are
        // not needed keep zero coefficients and read -s <= 0.
        let mut slack = self.slack_base();
        let activation = cfg.activation_distance_m;
        for &(i, j) in &self.pairs {
            for k in 1..=nc {
                let pi = input.agents[i].linearisation_positions[k - 1];
                let pj = input.agents[j].linearisation_positions[k - 1];
                let n = separation_normal(&(pi - pj), activation);
                for c in 0..3 {
                    let coef = n.map_or(0.0, |n| n[c]);
                    t.push(row, self.state_var(i, k, c), -coef);
                    t.push(row, self.state_var(j, k, c), coef);
                }
                t.push(row, slack, self.keep_out_slack_coefficient);
                b.push(if n.is_some() {
                    -cfg.separation_min_m
                } else {
                    0.0
                });
                row += 1;
                slack += 1;
            }
        }
        for a in 0..self.shape.agents {
            for neighbour in &input.neighbours {
                let d_min = cfg.separation_min_m + neighbour.margin_m;
                for k in 1..=nc {
                    let pa = input.agents[a].linearisation_positions[k - 1];
                    let pn = neighbour.path[k - 1];
                    let n = separation_normal(&(pa - pn), activation + neighbour.margin_m);
                    for c in 0..3 {
                        let coef = n.map_or(0.0, |n| n[c]);
                        t.push(row, self.state_var(a, k, c), -coef);
                    }
                    t.push(row, slack, self.keep_out_slack_coefficient);
                    b.push(n.map_or(0.0, |n| -d_min - n.dot(&pn)));
                    row += 1;
                    slack += 1;
                }
            }
            for obstacle in &input.obstacles {
                for k in 1..=nc {
                    let pa = input.agents[a].linearisation_positions[k - 1];
                    let (m, bound) = obstacle_row(&cfg, obstacle, &pa, k)
                        .map_or((Vector2::zeros(), 0.0), |(m, b)| (m, b));
                    for c in 0..2 {
                        t.push(row, self.state_var(a, k, c), -m[c]);
                    }
                    t.push(row, slack, self.keep_out_slack_coefficient);
                    b.push(bound);
                    row += 1;
                    slack += 1;
                }
            }
        }
        // Slacks are non-negative.
        for s in self.slack_base()..self.n_vars {
            t.push(row, s, -1.0);
            b.push(0.0);
            row += 1;
        }
        debug_assert_eq!(slack, self.n_vars - self.shape.agents * np);
        self.n_rows = row;

        // Linear cost: -2 Q r for absolute references, +-2 Q o for relative ones, rho per slack.
        self.q.iter_mut().for_each(|v| *v = 0.0);
        for (a, ag) in input.agents.iter().enumerate() {
            for k in 1..=np {
                for c in 0..STATE {
                    let w2 = 2.0 * self.state_weight(k, c);
                    let i = self.state_var(a, k, c);
                    match &ag.tracking {
                        Tracking::Absolute {
                            positions,
                            velocities,
                        } => {
                            let r = if c < 3 {
                                positions[k - 1][c]
                            } else {
                                velocities[k - 1][c - 3]
                            };
                            self.q[i] -= w2 * r;
                        }
                        Tracking::Relative {
                            leader,
                            offsets,
                            offset_rates,
                        } => {
                            let o = if c < 3 {
                                offsets[k - 1][c]
                            } else {
                                offset_rates[k - 1][c - 3]
                            };
                            self.q[i] -= w2 * o;
                            let l = self.state_var(*leader, k, c);
                            self.q[l] += w2 * o;
                        }
                    }
                }
            }
        }
        for (a, ag) in input.agents.iter().enumerate() {
            for j in 0..cfg.control_horizon {
                let uses = if j + 1 == cfg.control_horizon {
                    np - cfg.control_horizon + 1
                } else {
                    1
                };
                let z_lin = ag.linearisation_positions[j].z;
                let i = self.input_var(a, j, 2);
                self.q[i] -= 2.0 * ALTITUDE_COMMAND_WEIGHT * uses as f64 * z_lin;
            }
        }
        for s in self.slack_base()..self.n_vars {
            self.q[s] = cfg.slack_penalty;
        }
        self.a_triplets = t;
        self.b = b;
    }

    /// Hands over the monotonic clock (seconds) the stage solver's time is read from; without
    /// one, a `riccati` solve reports 0 s. Clarabel times itself.
    pub fn set_stopwatch(&mut self, now_s: fn() -> f64) {
        self.stopwatch = Some(now_s);
    }

    /// Keeps the stage form of every later solve, for [`FormationQp::stage_data`].
    pub fn keep_stage_form(&mut self) {
        self.keep_stage = true;
    }

    /// The stage form of the last solve, if [`FormationQp::keep_stage_form`] asked for it: the
    /// same QP as [`FormationQp::data`], for the stage solver.
    pub fn stage_data(&self) -> Option<&stage_qp::StageQp> {
        self.last_stage.as_ref()
    }

    /// Updates the data in place for `input` and solves.
    pub fn solve(&mut self, input: &ProblemInput) -> Result<Solution, ProblemError> {
        let mut solution = Solution::default();
        self.solve_into(input, &mut solution)?;
        Ok(solution)
    }

    /// [`FormationQp::solve`] into `out`, whose plans' storage is reused: with the stage solver
    /// and `out` kept from cycle to cycle, a solve makes no heap call. On an error `out` is left
    /// as it was or partly written, and must not be read.
    pub fn solve_into(
        &mut self,
        input: &ProblemInput,
        out: &mut Solution,
    ) -> Result<(), ProblemError> {
        self.check_input(input)?;
        out.plans
            .resize_with(input.agents.len(), AgentPlan::default);
        if let Some(solver) = self.stage_solver.as_mut() {
            let form = &self.form;
            let started = self.stopwatch.map(|now| now());
            let sqp = &mut self.stage_problem;
            form.build_into(input, sqp);
            let summary = solver.solve_warm(sqp).map_err(|e| match e {
                stage_qp::SolveError::MaxIterations { .. } => {
                    ProblemError::NotSolved(SolverStatus::MaxIterations)
                }
                stage_qp::SolveError::NotFinite(_)
                | stage_qp::SolveError::NotPositiveDefinite(_) => {
                    ProblemError::NotSolved(SolverStatus::NumericalError)
                }
                source => ProblemError::Stage { source },
            })?;
            let (max_slack_m, max_state_slack) = form.plans_into(
                input,
                |k| solver.stage_variables(k),
                |k| solver.stage_slacks(k),
                &mut out.plans,
            );
            let solver_time_s = match (started, self.stopwatch) {
                (Some(t0), Some(now)) => now() - t0,
                _ => 0.0,
            };
            if self.keep_stage {
                self.last_stage = Some(sqp.clone());
            }
            out.status = SolverStatus::Solved;
            out.iterations = summary.iterations;
            out.max_slack_m = max_slack_m;
            out.max_state_slack = max_state_slack;
            out.objective = summary.objective;
            out.solver_time_s = solver_time_s;
            return Ok(());
        }
        self.assemble(input);
        if self.keep_stage {
            self.last_stage = Some(self.form.build(input));
        }
        self.a_pattern
            .values_into(&self.a_triplets, &mut self.a_values);
        let update = |r: Result<(), clarabel::solver::DataUpdateError>| {
            r.map_err(|e| SolverFault::of("an update of the problem data", e))
        };
        update(self.solver.update_q(&self.q))?;
        update(self.solver.update_A(&self.a_values))?;
        update(self.solver.update_b(&self.b))?;
        // Clarabel's reported solve time is the sum of all its timers, which includes the one-off
        // setup and a post-processing timer that accumulates over solves; clearing both leaves
        // this solve's own time (the timers are clarabel's, so the library reads no clock).
        if let Some(timers) = self.solver.timers.as_mut() {
            timers.reset_timer("setup");
            timers.reset_timer("post-process");
        }
        self.solver.solve();
        let sol = &self.solver.solution;
        let status = sol.status;
        if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            return Err(ProblemError::NotSolved(status));
        }
        let x = &sol.x;
        let np = self.config.horizon;
        for ((a, ag), plan) in input.agents.iter().enumerate().zip(out.plans.iter_mut()) {
            plan.write(
                &self.config,
                ag,
                |k, c| x[self.state_var(a, k, c)],
                |k, c| x[self.input_var(a, k, c)],
            );
        }
        let state_slacks = self.n_vars - self.shape.agents * np;
        let max_slack_m = x[self.slack_base()..state_slacks]
            .iter()
            .cloned()
            .fold(0.0, f64::max);
        let max_state_slack = x[state_slacks..].iter().cloned().fold(0.0, f64::max);
        out.status = status;
        out.iterations = sol.iterations;
        out.max_slack_m = max_slack_m;
        out.max_state_slack = max_state_slack;
        out.objective = sol.obj_val;
        out.solver_time_s = sol.solve_time;
        Ok(())
    }
}

/// Down position and altitude-loop integral state at the plan's start under `cfg`'s altitude
/// loop. The integral is not measured: it follows from the measured climb rate and the command
/// in force, through z' = a1 (z_c - z) + a2 xi.
fn vertical_start(cfg: &MpcConfig, ag: &AgentInput) -> (f64, f64) {
    let (a1, a2) = altitude_loop_coefficients(
        cfg.altitude_loop_natural_frequency_rps,
        cfg.altitude_loop_damping,
    );
    let z0 = ag.position_ned_m.z;
    let zc = -ag.altitude_command_in_force_m;
    let xi0 = ag
        .altitude_loop_integral
        .unwrap_or((ag.velocity_ned_mps.z - a1 * (zc - z0)) / a2);
    (z0, xi0)
}

/// Diagonal weight of state component `c` (0..3 position, 3..5 horizontal velocity, 5 the
/// altitude loop's integral state, not scored) at step k.
fn state_weight(cfg: &MpcConfig, k: usize, c: usize) -> f64 {
    if c == 5 {
        return 0.0;
    }
    let terminal = k == cfg.horizon;
    let w = match (c < 3, terminal) {
        (true, false) => cfg.weight_position,
        (true, true) => cfg.weight_terminal_position,
        (false, false) => cfg.weight_velocity,
        (false, true) => cfg.weight_terminal_velocity,
    };
    if c % 3 == 2 {
        w * cfg.vertical_weight_scale
    } else {
        w
    }
}

/// The obstacle row at step k for an aircraft linearised at `pa`: `-m.p_ne - s <= bound`, with
/// `m` the unit vector from the obstacle's centre, or `None` when the aircraft cannot reach it
/// this cycle (above its top, or farther than the activation distance from its keep-out).
fn obstacle_row(
    cfg: &MpcConfig,
    obstacle: &ObstacleInput,
    pa: &Vector3<f64>,
    k: usize,
) -> Option<(Vector2<f64>, f64)> {
    let keep_out = obstacle.radius_m + cfg.obstacle_margin_m;
    let c_ne = obstacle.centers_ne_m[k - 1];
    let diff = Vector2::new(pa.x, pa.y) - c_ne;
    let dist = diff.norm();
    let above = obstacle
        .top_altitude_m
        .is_some_and(|top| -pa.z > top + cfg.obstacle_margin_m);
    if above || dist >= keep_out + cfg.activation_distance_m {
        return None;
    }
    let m = if dist > 1e-6 {
        diff / dist
    } else {
        Vector2::x()
    };
    Some((m, -keep_out - m.dot(&c_ne)))
}

/// The unit normal of a separation row between two linearisation points `diff = p - p_other`
/// apart, or `None` when they are too far apart for the row to be needed this cycle.
fn separation_normal(diff: &Vector3<f64>, activation_m: f64) -> Option<Vector3<f64>> {
    let dist = diff.norm();
    (dist < activation_m).then(|| {
        if dist > 1e-6 {
            diff / dist
        } else {
            Vector3::x()
        }
    })
}

/// A one-variable solver to hold the place until the real one is built.
fn placeholder_solver() -> Result<DefaultSolver<f64>, ProblemError> {
    let p = CscMatrix::identity(1);
    let a = CscMatrix::identity(1);
    DefaultSolver::new(
        &p,
        &[0.0],
        &a,
        &[1.0],
        &[SupportedConeT::NonnegativeConeT(1)],
        solver_settings(LinearSolver::Qdldl),
    )
    .map_err(|e| SolverFault::of("the placeholder problem", e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::test_config;

    const V: f64 = 25.0;

    /// An aircraft at `start` flying north at 25 m/s, tracking the northbound line through
    /// `line_east_m` at altitude 100 m; linearised about straight flight from its own position.
    fn northbound(start: Vector3<f64>, line_east_m: f64, cfg: &MpcConfig) -> AgentInput {
        let np = cfg.horizon;
        let dt = cfg.step_s;
        let positions = (1..=np)
            .map(|k| Vector3::new(start.x + V * dt * k as f64, line_east_m, -100.0))
            .collect();
        AgentInput {
            position_ned_m: start,
            velocity_ned_mps: Vector3::new(V, 0.0, 0.0),
            tracking: Tracking::Absolute {
                positions,
                velocities: vec![Vector3::new(V, 0.0, 0.0); np],
            },
            linearisation_positions: (1..=np)
                .map(|k| start + Vector3::new(V * dt * k as f64, 0.0, 0.0))
                .collect(),
            linearisation_directions: vec![Vector2::new(1.0, 0.0); np + 1],
            altitude_command_in_force_m: -start.z,
            altitude_loop_integral: None,
        }
    }

    fn input(agents: Vec<AgentInput>) -> ProblemInput {
        ProblemInput {
            agents,
            neighbours: vec![],
            obstacles: vec![],
            wind_ned_mps: Vector3::zeros(),
        }
    }

    fn shape(agents: usize, obstacles: usize) -> ProblemShape {
        ProblemShape {
            agents,
            leader_of: vec![None; agents],
            neighbours: 0,
            obstacles,
        }
    }

    /// Three aircraft, the wingmen on relative tracking, one started too close to the leader
    /// (its separation row binds) and off its slot, all below their reference altitude (the
    /// climb limits bind), an obstacle ahead and a crosswind: the stage form and the sparse form
    /// reach the same optimum.
    fn busy_formation(cfg: &MpcConfig) -> (ProblemShape, ProblemInput) {
        let np = cfg.horizon;
        let leader = northbound(Vector3::new(0.0, 0.0, -80.0), 0.0, cfg);
        let mut left = northbound(Vector3::new(-6.0, -4.0, -85.0), 0.0, cfg);
        left.tracking = Tracking::Relative {
            leader: 0,
            offsets: vec![Vector3::new(-30.0, -30.0, 0.0); np],
            offset_rates: vec![Vector3::zeros(); np],
        };
        let mut right = northbound(Vector3::new(-20.0, 45.0, -70.0), 0.0, cfg);
        right.velocity_ned_mps = Vector3::new(23.0, -2.0, -1.5);
        right.tracking = Tracking::Relative {
            leader: 0,
            offsets: vec![Vector3::new(-30.0, 30.0, 0.0); np],
            offset_rates: vec![Vector3::zeros(); np],
        };
        let mut inp = input(vec![leader, left, right]);
        inp.obstacles.push(ObstacleInput {
            centers_ne_m: vec![Vector2::new(150.0, 20.0); np],
            radius_m: 25.0,
            top_altitude_m: Some(300.0),
        });
        inp.wind_ned_mps = Vector3::new(1.0, 4.0, 0.0);
        let shape = ProblemShape {
            agents: 3,
            leader_of: vec![None, Some(0), Some(0)],
            neighbours: 0,
            obstacles: 1,
        };
        (shape, inp)
    }

    #[test]
    fn the_stage_form_written_in_place_is_the_one_built_anew() {
        // Written over the stage QP of another formation's input (and over one of another
        // shape), the stage form is the one built from nothing, number for number.
        let cfg = test_config();
        let (shape, inp) = busy_formation(&cfg);
        let form = StageForm::new(cfg.clone(), shape);
        let want = form.build(&inp);
        let mut other = inp.clone();
        for ag in &mut other.agents {
            ag.position_ned_m.x += 40.0;
            ag.velocity_ned_mps.y -= 2.0;
        }
        let mut qp = form.build(&other);
        assert_ne!(qp, want);
        form.build_into(&inp, &mut qp);
        assert_eq!(qp, want);
        let short = MpcConfig {
            horizon: cfg.horizon / 2,
            control_horizon: cfg.control_horizon / 2,
            constraint_horizon: cfg.constraint_horizon / 2,
            ..cfg
        };
        let (short_shape, short_inp) = busy_formation(&short);
        let mut qp = StageForm::new(short, short_shape).build(&short_inp);
        form.build_into(&inp, &mut qp);
        assert_eq!(qp, want);
    }

    #[test]
    fn the_stage_form_reaches_the_sparse_forms_optimum() {
        for (nu, nc) in [(10, 20), (20, 20), (1, 8)] {
            let cfg = MpcConfig {
                control_horizon: nu,
                constraint_horizon: nc,
                ..test_config()
            };
            let (shape, inp) = busy_formation(&cfg);
            let mut qp = FormationQp::new(cfg.clone(), shape.clone(), &inp).unwrap();
            qp.set_tolerances(1e-11);
            let sol = qp.solve(&inp).unwrap();
            let form = StageForm::new(cfg.clone(), shape);
            let sqp = form.build(&inp);
            let settings = stage_qp::Settings {
                tolerance: 1e-11,
                ..stage_qp::Settings::default()
            };
            let mut solver = stage_qp::Solver::new(&sqp, settings).unwrap();
            let summary = solver.solve(&sqp).unwrap();
            let rel = (summary.objective - sol.objective).abs() / (1.0 + sol.objective.abs());
            eprintln!(
                "Nu {nu}: objective {} vs {} ({rel:.1e}), its {} vs {}, slack {} {}",
                summary.objective,
                sol.objective,
                summary.iterations,
                sol.iterations,
                sol.max_slack_m,
                sol.max_state_slack
            );
            assert!(
                rel < 1e-6,
                "Nu {nu}: objective {} vs {}",
                summary.objective,
                sol.objective
            );
            for (a, plan) in sol.plans.iter().enumerate() {
                let u = form.first_input(solver.stage_variables(0), a);
                let want = plan.accelerations_ned_mps2[0];
                assert!(
                    (u.x - want.x).abs() < 1e-5 && (u.y - want.y).abs() < 1e-5,
                    "Nu {nu}, aircraft {a}: {u} vs {want}"
                );
            }
            let positions = form.positions(|k| solver.stage_variables(k));
            for (a, plan) in sol.plans.iter().enumerate() {
                for k in 1..=cfg.horizon {
                    let d = (positions[a][k - 1] - plan.positions_ned_m[k]).norm();
                    assert!(d < 1e-4, "Nu {nu}, aircraft {a}, step {k}: {d} m apart");
                }
            }
        }
    }

    #[test]
    fn on_the_reference_the_plan_stays_on_it() {
        let cfg = test_config();
        let inp = input(vec![northbound(Vector3::new(0.0, 0.0, -100.0), 0.0, &cfg)]);
        let mut qp = FormationQp::new(cfg.clone(), shape(1, 0), &inp).unwrap();
        let sol = qp.solve(&inp).unwrap();
        let plan = &sol.plans[0];
        for (k, p) in plan.positions_ned_m.iter().enumerate() {
            assert!((p.x - V * cfg.step_s * k as f64).abs() < 1e-4, "{p}");
            assert!(p.y.abs() < 1e-4 && (p.z + 100.0).abs() < 1e-4);
        }
        assert!(sol.max_slack_m < 1e-6);
    }

    #[test]
    fn an_offset_start_converges_within_the_turn_limit() {
        let cfg = test_config();
        let inp = input(vec![northbound(
            Vector3::new(0.0, -40.0, -100.0),
            0.0,
            &cfg,
        )]);
        let mut qp = FormationQp::new(cfg.clone(), shape(1, 0), &inp).unwrap();
        let plan = qp.solve(&inp).unwrap().plans.remove(0);
        let last = plan.positions_ned_m.last().unwrap();
        assert!(
            last.y.abs() < 5.0,
            "still {} m off the line after 10 s",
            last.y
        );
        for a in &plan.accelerations_ned_mps2 {
            assert!(
                a.y.abs() <= cfg.lateral_accel_max_mps2 + 1e-6,
                "lateral {}",
                a.y
            );
            assert!(a.x.abs() <= cfg.along_accel_max_mps2 + 1e-6);
        }
        for v in &plan.velocities_ned_mps[1..] {
            assert!(v.x >= cfg.airspeed_min_mps - 1e-6 && v.x <= cfg.airspeed_max_mps + 1e-6);
        }
    }

    #[test]
    fn two_aircraft_too_close_are_pushed_to_the_minimum_separation() {
        let cfg = test_config();
        // Both track the same line, 4 m apart side by side: the cost pulls them together, the
        // separation constraint keeps them d_min apart.
        let inp = input(vec![
            northbound(Vector3::new(0.0, -2.0, -100.0), 0.0, &cfg),
            northbound(Vector3::new(0.0, 2.0, -100.0), 0.0, &cfg),
        ]);
        let mut qp = FormationQp::new(cfg.clone(), shape(2, 0), &inp).unwrap();
        let sol = qp.solve(&inp).unwrap();
        // Turning apart at the lateral limit each gains a t^2 / 2, so 4 m grows to 10 m only after
        // t = sqrt(6 / a) = 1.17 s: from step 3 (1.5 s) the hard constraint holds; before it the
        // slack takes up what no flyable plan can give.
        let feasible_from = (6.0 / cfg.lateral_accel_max_mps2).sqrt() / cfg.step_s;
        let first = feasible_from.ceil() as usize;
        assert_eq!(first, 3);
        for k in first..=cfg.constraint_horizon {
            let d = (sol.plans[0].positions_ned_m[k] - sol.plans[1].positions_ned_m[k]).norm();
            assert!(d >= cfg.separation_min_m - 1e-4, "step {k}: {d} m");
        }
        assert!(sol.max_slack_m > 0.0 && sol.max_slack_m < cfg.separation_min_m);
    }

    #[test]
    fn an_obstacle_on_the_line_is_passed_outside_its_margin() {
        let cfg = test_config();
        let obstacle = ObstacleInput {
            centers_ne_m: vec![Vector2::new(150.0, 3.0); cfg.horizon],
            radius_m: 20.0,
            top_altitude_m: None,
        };
        let mut agent = northbound(Vector3::new(0.0, 0.0, -100.0), 0.0, &cfg);
        // Linearise about a path already bent round it, as the previous cycle's plan would be.
        agent.linearisation_positions = (1..=cfg.horizon)
            .map(|k| {
                let n = V * cfg.step_s * k as f64;
                let bend = (40.0 - (n - 150.0).abs() * 0.3).max(0.0);
                Vector3::new(n, -bend, -100.0)
            })
            .collect();
        let mut inp = input(vec![agent]);
        inp.obstacles.push(obstacle.clone());
        let mut qp = FormationQp::new(cfg.clone(), shape(1, 1), &inp).unwrap();
        let sol = qp.solve(&inp).unwrap();
        assert!(sol.max_slack_m < 1e-5, "slack {}", sol.max_slack_m);
        for p in &sol.plans[0].positions_ned_m[1..] {
            let d = (Vector2::new(p.x, p.y) - obstacle.centers_ne_m[0]).norm();
            assert!(
                d >= obstacle.radius_m + cfg.obstacle_margin_m - 1e-4,
                "{d} m at {p}"
            );
        }
        // An obstacle with its top below the flight is ignored.
        inp.obstacles[0].top_altitude_m = Some(50.0);
        let sol = qp.solve(&inp).unwrap();
        assert!(
            sol.plans[0]
                .positions_ned_m
                .iter()
                .all(|p| p.y.abs() < 1e-3)
        );
    }

    /// A wall across the path: a cylinder of radius 1000 m centred on the line 1040 m ahead, so
    /// its margin (10 m) begins 30 m ahead of the aircraft. Flying straight towards the centre,
    /// every obstacle row is linearised with the normal pointing straight back, and reads
    /// `north_k - s_k <= 30`.
    fn wall_ahead(cfg: &MpcConfig) -> ObstacleInput {
        ObstacleInput {
            centers_ne_m: vec![Vector2::new(1040.0, 0.0); cfg.horizon],
            radius_m: 1000.0,
            top_altitude_m: None,
        }
    }

    /// An obstacle on the path with no room to pass makes the QP infeasible without its slack,
    /// and the slack keeps it solvable, with the violation the geometry forces.
    ///
    /// Geometry (test_config: dt 0.5 s, Np = Nc = 20, along-track limit 2 m/s^2, turn limit
    /// 5.1 m/s^2): braking as hard as the along-track limit allows, the aircraft is at
    /// `25 t - t^2` m, which passes the 30 m wall at step 3 (35.25 m at 1.5 s) and reaches 150 m at
    /// 10 s. No turn helps either, not even round the true circle: no acceleration the plan may
    /// use exceeds sqrt(2^2 + 5.1^2) = 5.5 m/s^2, so taking out 25 m/s of northward speed needs
    /// 57 m, while the wall, curved with a 1010 m radius, recedes by under 2 m within the 57 m of
    /// sideways travel that takes.
    #[test]
    fn an_obstacle_with_no_room_to_pass_is_infeasible_without_slack_and_solvable_with_it() {
        let cfg = test_config();
        let mut inp = input(vec![northbound(Vector3::new(0.0, 0.0, -100.0), 0.0, &cfg)]);
        inp.obstacles.push(wall_ahead(&cfg));
        let mut qp = FormationQp::new(cfg.clone(), shape(1, 1), &inp).unwrap();

        // Hard: clarabel proves it infeasible.
        qp.set_keep_out_slack(false);
        assert_eq!(
            qp.solve(&inp).unwrap_err(),
            ProblemError::NotSolved(SolverStatus::PrimalInfeasible)
        );
        // The same hard QP with the wall's top below the aircraft (its rows then zero) solves: the
        // infeasibility is the wall's, not the hook's.
        let mut below = inp.clone();
        below.obstacles[0].top_altitude_m = Some(50.0);
        let sol = qp.solve(&below).unwrap();
        assert!(
            sol.plans[0]
                .positions_ned_m
                .iter()
                .all(|p| p.y.abs() < 1e-3)
        );

        // Soft, as the controller runs it: solved, with no slack below the violation that braking
        // at the limit leaves at step Np (150 m - 30 m).
        qp.set_keep_out_slack(true);
        let sol = qp.solve(&inp).unwrap();
        assert!(matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ));
        let t_end = cfg.step_s * cfg.horizon as f64;
        let braked_end = V * t_end - 0.5 * cfg.along_accel_max_mps2 * t_end * t_end;
        let least_slack = braked_end - 30.0;
        assert!((least_slack - 120.0).abs() < 1e-9);
        let plan = &sol.plans[0];
        // The exact L1 penalty makes the slack the least violation: the plan brakes at the limit
        // over the whole horizon (to 150 m and 5 m/s), within the hard along-track limit, and
        // gives up the soft airspeed band for it (5 m/s is 13 m/s below its 18 m/s).
        assert!(
            (sol.max_slack_m - least_slack).abs() < 1e-3,
            "slack {} m, least {least_slack} m",
            sol.max_slack_m
        );
        assert!((plan.positions_ned_m[cfg.horizon].x - braked_end).abs() < 1e-3);
        for a in &plan.accelerations_ned_mps2 {
            assert!(a.x >= -cfg.along_accel_max_mps2 - 1e-6, "{a}");
        }
        assert!(
            (sol.max_state_slack - 13.0).abs() < 1e-3,
            "{}",
            sol.max_state_slack
        );
    }

    #[test]
    fn a_relative_follower_holds_its_offset_from_the_leader_plan() {
        let cfg = test_config();
        let np = cfg.horizon;
        let leader = northbound(Vector3::new(0.0, 0.0, -100.0), 0.0, &cfg);
        let offset = Vector3::new(-30.0, 30.0, 0.0);
        let mut wingman = northbound(Vector3::new(-30.0, 30.0, -100.0), 0.0, &cfg);
        wingman.tracking = Tracking::Relative {
            leader: 0,
            offsets: vec![offset; np],
            offset_rates: vec![Vector3::zeros(); np],
        };
        let inp = input(vec![leader, wingman]);
        let shape = ProblemShape {
            agents: 2,
            leader_of: vec![None, Some(0)],
            neighbours: 0,
            obstacles: 0,
        };
        let mut qp = FormationQp::new(cfg, shape, &inp).unwrap();
        let sol = qp.solve(&inp).unwrap();
        for k in 0..=np {
            let rel = sol.plans[1].positions_ned_m[k] - sol.plans[0].positions_ned_m[k];
            assert!((rel - offset).norm() < 1e-3, "step {k}: {rel}");
        }
    }

    #[test]
    fn updating_in_place_gives_the_solution_of_a_fresh_build() {
        let cfg = test_config();
        let first = input(vec![
            northbound(Vector3::new(0.0, -2.0, -100.0), 0.0, &cfg),
            northbound(Vector3::new(0.0, 25.0, -100.0), 30.0, &cfg),
        ]);
        let mut second = first.clone();
        second.agents[0] = northbound(Vector3::new(5.0, -12.0, -98.0), 3.0, &cfg);
        second.agents[0].linearisation_directions[3] = Vector2::new(0.8, 0.6);
        let mut updated = FormationQp::new(cfg.clone(), shape(2, 0), &first).unwrap();
        updated.solve(&first).unwrap();
        let a = updated.solve(&second).unwrap();
        let b = FormationQp::new(cfg, shape(2, 0), &second)
            .unwrap()
            .solve(&second)
            .unwrap();
        for (pa, pb) in a.plans.iter().zip(&b.plans) {
            for (x, y) in pa.positions_ned_m.iter().zip(&pb.positions_ned_m) {
                assert!((x - y).norm() < 1e-5, "{x} vs {y}");
            }
        }
    }

    #[test]
    fn mismatched_or_non_finite_input_is_refused() {
        let cfg = test_config();
        let inp = input(vec![northbound(Vector3::new(0.0, 0.0, -100.0), 0.0, &cfg)]);
        let mut qp = FormationQp::new(cfg.clone(), shape(1, 0), &inp).unwrap();
        let mut bad = inp.clone();
        bad.agents[0].position_ned_m.x = f64::NAN;
        assert_eq!(qp.solve(&bad).unwrap_err(), ProblemError::NotFinite);
        let two = input(vec![inp.agents[0].clone(), inp.agents[0].clone()]);
        assert!(matches!(qp.solve(&two), Err(ProblemError::Shape(_))));
        // The solver is still usable afterwards.
        assert!(qp.solve(&inp).is_ok());
    }
}
