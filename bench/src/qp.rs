//! MPC solve time on recorded QPs: the QPs a flight actually poses, recorded once per problem
//! size (aircraft x horizon x mode) from the in-process closed loop, then solved again, the same
//! sequence for every solver, with the solver built once and its data updated in place every
//! cycle as the MPC does.

use crate::stats::{Percentiles, summarize};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use formation::formation_run;
use mpc::{LinearSolver, QpData, clarabel_method, solver_settings};
use serde::Serialize;
use shared::scenario::{MpcMode, QpSolver, Scenario};
use std::time::Instant;
use thiserror::Error;

/// One problem size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct QpCase {
    /// Aircraft in the formation.
    pub aircraft: usize,
    /// Prediction horizon Np (the control horizon is Np/2, the constraint horizon Np).
    pub horizon: usize,
    /// One QP for all, or one per aircraft.
    pub mode: MpcMode,
}

impl QpCase {
    /// A short label: `3 ac Np 20 centralized`.
    pub fn label(&self) -> String {
        format!("{} ac Np {} {}", self.aircraft, self.horizon, self.mode)
    }
}

/// Why a case could not be recorded or solved.
#[derive(Debug, Error)]
pub enum QpBenchError {
    /// The scenario text could not be edited or parsed.
    #[error("scenario for {case}: {reason}")]
    Scenario {
        /// The case.
        case: String,
        /// Why.
        reason: String,
    },
    /// The in-process flight failed.
    #[error("flying {case}: {source}")]
    Flight {
        /// The case.
        case: String,
        /// Why.
        source: formation_run::RunError,
    },
    /// A solver refused the recorded data.
    #[error("{solver} on {case}: {reason}")]
    Solver {
        /// Which solver.
        solver: String,
        /// The case.
        case: String,
        /// Why.
        reason: String,
    },
}

/// The QPs of a flight of one case, in the order they were solved.
#[derive(Debug, Clone)]
pub struct RecordedQps {
    /// The case.
    pub case: QpCase,
    /// Every QP solved, one per cycle (centralized) or one per aircraft per cycle.
    pub qps: Vec<QpData>,
    /// The same QPs in stage form, in the same order.
    pub stages: Vec<stage_qp::StageQp>,
}

impl RecordedQps {
    /// Decision variables of each QP.
    pub fn variables(&self) -> usize {
        self.qps.first().map_or(0, |q| q.p.n)
    }

    /// Constraint rows of each QP.
    pub fn constraints(&self) -> usize {
        self.qps.first().map_or(0, |q| q.a.m)
    }
}

/// The scenario of `case`: `triangle` for 3 aircraft (the default route), `swarm9` with its
/// vehicle count set for more; the horizons and the mode set as the case says.
pub fn scenario_for(case: &QpCase) -> Result<Scenario, QpBenchError> {
    let err = |reason: String| QpBenchError::Scenario {
        case: case.label(),
        reason,
    };
    let name = if case.aircraft <= 3 {
        "triangle"
    } else {
        "swarm9"
    };
    let text = shared::shipped::SHIPPED
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .ok_or_else(|| err(format!("no shipped scenario {name}")))?;
    let mut doc: toml::Table = toml::from_str(text).map_err(|e| err(e.to_string()))?;
    // A table of the scenario, empty if it has none (its fields then take their defaults).
    let table = |doc: &mut toml::Table, key: &str| -> Result<toml::Table, QpBenchError> {
        match doc.get(key) {
            Some(toml::Value::Table(t)) => Ok(t.clone()),
            None => Ok(toml::Table::new()),
            Some(_) => Err(err(format!("{name}: `{key}` is not a table"))),
        }
    };
    let mut vehicles = table(&mut doc, "vehicles")?;
    vehicles.insert("count".into(), (case.aircraft as i64).into());
    doc.insert("vehicles".into(), vehicles.into());
    let mut mpc = table(&mut doc, "mpc")?;
    mpc.insert("horizon".into(), (case.horizon as i64).into());
    mpc.insert(
        "control_horizon".into(),
        ((case.horizon / 2).max(1) as i64).into(),
    );
    mpc.insert("constraint_horizon".into(), (case.horizon as i64).into());
    mpc.insert("mode".into(), case.mode.to_string().into());
    doc.insert("mpc".into(), mpc.into());
    let edited = toml::to_string(&doc).map_err(|e| err(e.to_string()))?;
    Scenario::from_toml_str(&edited, &format!("{name} edited for {}", case.label()))
        .map_err(|e| err(e.to_string()))
}

/// Flies `case` in process for `cycles` MPC cycles and keeps every QP it solved.
pub fn record(case: QpCase, cycles: usize) -> Result<RecordedQps, QpBenchError> {
    record_scenario(case, &scenario_for(&case)?, cycles)
}

/// Flies `scenario` (of the size `case` names) in process for `cycles` MPC cycles and keeps
/// every QP it solved.
pub fn record_scenario(
    case: QpCase,
    scenario: &Scenario,
    cycles: usize,
) -> Result<RecordedQps, QpBenchError> {
    let duration_s = scenario.rates.mpc_period_s * cycles as f64;
    // Flown with clarabel, whose path assembles the sparse form every cycle (`data()`); the
    // stage form of each QP is kept beside it. The flight is the same with either solver to
    // their tolerance.
    let mut scenario = scenario.clone();
    scenario.mpc.qp_solver = QpSolver::Clarabel;
    let (mut qps, mut stages) = (Vec::new(), Vec::new());
    formation_run::run_prepared(
        &scenario,
        duration_s,
        |mpc| mpc.keep_stage_forms(),
        |mpc| {
            for qp in mpc.qps() {
                qps.push(qp.data());
                stages.extend(qp.stage_data().cloned());
            }
        },
    )
    .map_err(|source| QpBenchError::Flight {
        case: case.label(),
        source,
    })?;
    if stages.len() != qps.len() {
        return Err(QpBenchError::Solver {
            solver: "stage-riccati".into(),
            case: case.label(),
            reason: format!("{} stage forms kept for {} QPs", stages.len(), qps.len()),
        });
    }
    Ok(RecordedQps { case, qps, stages })
}

/// How one solver did on one case's QPs.
#[derive(Debug, Clone, Serialize)]
pub struct SolverRun {
    /// The solver: `clarabel-qdldl`, `clarabel-faer` or `osqp`.
    pub solver: String,
    /// Wall time per solve (us), updates excluded.
    pub solve_us: Percentiles,
    /// Wall time of the data update per cycle (us): q, A and b replaced in place.
    pub update_us: Percentiles,
    /// Median iterations per solve.
    pub iterations_p50: u64,
    /// Most iterations of one solve.
    pub iterations_max: u64,
    /// Solves that did not end solved.
    pub failed: usize,
    /// Objective of every solve (1/2 x'Px + q'x), for comparing solvers.
    #[serde(skip)]
    pub objectives: Vec<f64>,
    /// The first aircraft's first horizontal input (north, east; m/s^2) of every solve.
    #[serde(skip)]
    pub first_inputs: Vec<[f64; 2]>,
}

/// Solves every QP of `recorded` with clarabel and `method`, the solver set up on the first
/// one and updated in place for the rest.
pub fn solve_clarabel(
    recorded: &RecordedQps,
    method: LinearSolver,
) -> Result<SolverRun, QpBenchError> {
    let name = format!("clarabel-{}", clarabel_method(method));
    let err = |reason: String| QpBenchError::Solver {
        solver: name.clone(),
        case: recorded.case.label(),
        reason,
    };
    let first = recorded
        .qps
        .first()
        .ok_or_else(|| err("no QP recorded".into()))?;
    let cones = [
        SupportedConeT::ZeroConeT(first.equalities),
        SupportedConeT::NonnegativeConeT(first.a.m - first.equalities),
    ];
    let mut solver = DefaultSolver::new(
        &first.p,
        &first.q,
        &first.a,
        &first.b,
        &cones,
        solver_settings(method),
    )
    .map_err(|e| err(e.to_string()))?;
    let mut figures = SolverFigures::with_capacity(recorded.qps.len());
    for qp in &recorded.qps {
        let started = Instant::now();
        solver
            .update_q(&qp.q)
            .and_then(|_| solver.update_A(&qp.a.nzval))
            .and_then(|_| solver.update_b(&qp.b))
            .map_err(|e| err(format!("{e:?}")))?;
        let update_ns = started.elapsed().as_nanos() as u64;
        let started = Instant::now();
        solver.solve();
        let solve_ns = started.elapsed().as_nanos() as u64;
        let sol = &solver.solution;
        let solved = matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        );
        figures.push(
            qp,
            update_ns,
            solve_ns,
            solved,
            u64::from(sol.iterations),
            &sol.x,
        );
    }
    Ok(figures.finish(name))
}

/// Solves the stage form of every QP of `recorded` with the Riccati interior point, the solver
/// built on the first one and reused for the rest (its data is the stage form, rebuilt by the
/// MPC every cycle: no update time is counted). With `warm`, each solve starts from the last
/// one's solution, as the MPC solves (`stage-riccati-warm`); without, from a cold start.
pub fn solve_stage(recorded: &RecordedQps, warm: bool) -> Result<SolverRun, QpBenchError> {
    let name = if warm {
        "stage-riccati-warm"
    } else {
        "stage-riccati"
    }
    .to_string();
    let err = |reason: String| QpBenchError::Solver {
        solver: name.clone(),
        case: recorded.case.label(),
        reason,
    };
    // Decentralized, the QPs of a cycle are one per aircraft in turn, and each aircraft's MPC
    // has its own solver (a warm start comes from that aircraft's last QP).
    let slots = match recorded.case.mode {
        MpcMode::Decentralized => recorded.case.aircraft.max(1),
        MpcMode::Centralized => 1,
    };
    let mut solvers = Vec::with_capacity(slots);
    for qp in recorded.stages.iter().take(slots) {
        solvers.push(
            stage_qp::Solver::new(qp, stage_qp::Settings::default())
                .map_err(|e| err(e.to_string()))?,
        );
    }
    if solvers.is_empty() {
        return Err(err("no QP recorded".into()));
    }
    let mut figures = SolverFigures::with_capacity(recorded.stages.len());
    for (i, qp) in recorded.stages.iter().enumerate() {
        let solver = &mut solvers[i % slots];
        let started = Instant::now();
        let outcome = if warm {
            solver.solve_warm(qp)
        } else {
            solver.solve(qp)
        };
        let solve_ns = started.elapsed().as_nanos() as u64;
        let (solved, iterations, objective) = match outcome {
            Ok(s) => (true, u64::from(s.iterations), s.objective),
            Err(_) => (false, 0, f64::NAN),
        };
        let u = solver.stage_variables(0);
        // Stage 0's variables start with the first aircraft's (north, east) input.
        figures.push_answer(0, solve_ns, solved, iterations, objective, [u[0], u[1]]);
    }
    Ok(figures.finish(name))
}

/// One solver's figures, gathered QP by QP.
#[derive(Debug, Default)]
pub struct SolverFigures {
    solve_ns: Vec<u64>,
    update_ns: Vec<u64>,
    iterations: Vec<u64>,
    objectives: Vec<f64>,
    first_inputs: Vec<[f64; 2]>,
    failed: usize,
}

impl SolverFigures {
    /// Room for `n` QPs.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            solve_ns: Vec::with_capacity(n),
            update_ns: Vec::with_capacity(n),
            iterations: Vec::with_capacity(n),
            objectives: Vec::with_capacity(n),
            first_inputs: Vec::with_capacity(n),
            failed: 0,
        }
    }

    /// One QP's outcome: the update and solve times (ns), whether it ended solved, its
    /// iterations and its answer.
    pub fn push(
        &mut self,
        qp: &QpData,
        update_ns: u64,
        solve_ns: u64,
        solved: bool,
        iterations: u64,
        x: &[f64],
    ) {
        let k = qp.first_input_column;
        self.push_answer(
            update_ns,
            solve_ns,
            solved,
            iterations,
            objective(qp, x),
            [x[k], x[k + 1]],
        );
    }

    /// One QP's outcome, its objective and first input given.
    pub fn push_answer(
        &mut self,
        update_ns: u64,
        solve_ns: u64,
        solved: bool,
        iterations: u64,
        objective: f64,
        first_input: [f64; 2],
    ) {
        self.update_ns.push(update_ns);
        self.solve_ns.push(solve_ns);
        if !solved {
            self.failed += 1;
        }
        self.iterations.push(iterations);
        self.objectives.push(objective);
        self.first_inputs.push(first_input);
    }

    /// The summary, for the solver `name`.
    pub fn finish(self, name: String) -> SolverRun {
        SolverRun {
            solver: name,
            solve_us: summarize(&self.solve_ns),
            update_us: summarize(&self.update_ns),
            iterations_p50: median(&self.iterations),
            iterations_max: self.iterations.iter().copied().max().unwrap_or(0),
            failed: self.failed,
            objectives: self.objectives,
            first_inputs: self.first_inputs,
        }
    }
}

/// 1/2 x'Px + q'x with P stored as its upper triangle.
pub fn objective(qp: &QpData, x: &[f64]) -> f64 {
    let p: &CscMatrix<f64> = &qp.p;
    let mut quad = 0.0;
    for col in 0..p.n {
        for idx in p.colptr[col]..p.colptr[col + 1] {
            let row = p.rowval[idx];
            let v = p.nzval[idx] * x[row] * x[col];
            quad += if row == col { 0.5 * v } else { v };
        }
    }
    quad + qp.q.iter().zip(x).map(|(q, x)| q * x).sum::<f64>()
}

fn median(v: &[u64]) -> u64 {
    let mut s = v.to_vec();
    s.sort_unstable();
    s.get(s.len() / 2).copied().unwrap_or(0)
}

/// The KKT matrix [P A'; A -I] of `qp` (upper triangle): its dimension and the nonzeros of its
/// LDL' factor under QDLDL's AMD ordering, the size that sets the cost of each interior-point
/// iteration.
pub fn kkt_fill(qp: &QpData) -> (usize, usize) {
    use clarabel::qdldl::{QDLDLFactorisation, QDLDLSettingsBuilder};
    let (n, m) = (qp.p.n, qp.a.m);
    let mut rows_of_col: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n + m];
    for (col, rows) in rows_of_col.iter_mut().enumerate().take(n) {
        for i in qp.p.colptr[col]..qp.p.colptr[col + 1] {
            rows.push((qp.p.rowval[i], 1.0));
        }
    }
    for col in 0..n {
        for i in qp.a.colptr[col]..qp.a.colptr[col + 1] {
            rows_of_col[n + qp.a.rowval[i]].push((col, 1.0));
        }
    }
    for (j, rows) in rows_of_col.iter_mut().enumerate().skip(n) {
        rows.push((j, -1.0));
    }
    let mut colptr = vec![0];
    let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
    for c in rows_of_col.iter_mut() {
        c.sort_by_key(|e| e.0);
        for &(r, v) in c.iter() {
            rowval.push(r);
            nzval.push(v);
        }
        colptr.push(rowval.len());
    }
    let k = CscMatrix::new(n + m, n + m, colptr, rowval, nzval);
    let settings = QDLDLSettingsBuilder::default().logical(true).build();
    let nnz_l = settings
        .ok()
        .and_then(|s| QDLDLFactorisation::new(&k, Some(s)).ok())
        .map_or(0, |f| f.nnzL());
    (n + m, nnz_l)
}
