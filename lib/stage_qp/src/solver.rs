//! The interior point: Mehrotra's predictor-corrector on the primal-dual KKT conditions, each
//! Newton step solved by a Riccati recursion over the stages. Slacks are eliminated stage by
//! stage (a rank-one update of the stage's Hessian each), so the recursion only sees the stages'
//! own inputs and states.
//!
//! Per iteration: one backward pass of matrices (the factorisation) and two of vectors (the
//! predictor and the corrector), each stage costing a Cholesky factor of its input block and
//! products with its dynamics, which are kept sparse. A solve starts cold (CVXOPT's starting
//! point) or warm, from the last solution.

use crate::dense;
use crate::problem::{ShapeError, Stage, StageQp};
use nalgebra::DMatrix;
use thiserror::Error;

/// The solver's settings, checked by [`Settings::validated`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Relative tolerance on the primal and dual residuals and on the duality gap.
    pub tolerance: f64,
    /// Iterations before giving up.
    pub max_iterations: u32,
    /// Fraction of the step to the boundary taken (below 1).
    pub step_fraction: f64,
    /// The least value a warm start gives a row slack and a multiplier, relative to the
    /// problem's primal and dual scales (> 0): each row slack starts at least at
    /// `warm_floor * (1 + the largest bound)`, each multiplier at least at
    /// `warm_floor * (1 + the largest gradient entry or slack price)`.
    pub warm_floor: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            tolerance: 1e-9,
            max_iterations: 50,
            step_fraction: 0.99,
            warm_floor: 1e-3,
        }
    }
}

/// A setting out of its range.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("stage QP setting `{name}` = {value} is out of range ({range})")]
pub struct SettingsError {
    /// The setting.
    pub name: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must be.
    pub range: &'static str,
}

impl Settings {
    /// The settings, if every one is in range.
    pub fn validated(self) -> Result<Self, SettingsError> {
        let bad = |name, value, range| Err(SettingsError { name, value, range });
        if !(self.tolerance > 0.0 && self.tolerance < 1.0) {
            return bad("tolerance", self.tolerance, "0 < tolerance < 1");
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", 0.0, ">= 1");
        }
        if !(self.step_fraction > 0.0 && self.step_fraction < 1.0) {
            return bad("step_fraction", self.step_fraction, "0 < fraction < 1");
        }
        if !(self.warm_floor > 0.0 && self.warm_floor.is_finite()) {
            return bad("warm_floor", self.warm_floor, "a finite floor > 0");
        }
        Ok(self)
    }
}

/// Why a solve failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SolveError {
    /// The problem is not well formed.
    #[error(transparent)]
    Shape(#[from] ShapeError),
    /// A setting is out of range.
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// The problem's sizes differ from the one the solver was built for.
    #[error("the problem's sizes differ from the solver's (stage {0})")]
    Mismatch(usize),
    /// A stage's input block lost positive definiteness (the cost is not convex in its inputs).
    #[error("stage {0}'s reduced Hessian is not positive definite")]
    NotPositiveDefinite(usize),
    /// No solution within the iteration limit.
    #[error(
        "no solution in {iterations} iterations (primal residual {primal:.1e}, dual {dual:.1e}, gap {gap:.1e})"
    )]
    MaxIterations {
        /// Iterations run.
        iterations: u32,
        /// Last primal residual.
        primal: f64,
        /// Last dual residual.
        dual: f64,
        /// Last complementarity.
        gap: f64,
    },
    /// The iterates stopped being finite numbers.
    #[error("the iterates are not finite after {0} iterations")]
    NotFinite(u32),
}

/// What a successful solve reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Interior-point iterations.
    pub iterations: u32,
    /// The objective at the solution.
    pub objective: f64,
    /// Largest primal residual (rows and dynamics).
    pub primal_residual: f64,
    /// Largest dual residual.
    pub dual_residual: f64,
    /// Whether the answer came from a warm start ([`Solver::solve_warm`]).
    pub warm: bool,
}

/// A row without a slack, in [`Work::row_slack`].
const NO_SLACK: usize = usize::MAX;

/// One stage's iterate, step and factorisation. Vectors are plain slices' owners: every loop
/// runs over contiguous memory.
#[derive(Debug, Clone)]
struct Work {
    nu: usize,
    nx: usize,
    /// Rows of the problem; the slacks' bound rows follow them in the row arrays.
    rows: usize,
    v: Vec<f64>,
    dv: Vec<f64>,
    sig: Vec<f64>,
    dsig: Vec<f64>,
    /// Multiplier of this stage's state in the dynamics that produce it.
    pi: Vec<f64>,
    dpi: Vec<f64>,
    t: Vec<f64>,
    lam: Vec<f64>,
    dt: Vec<f64>,
    dlam: Vec<f64>,
    dt_aff: Vec<f64>,
    dlam_aff: Vec<f64>,
    w: Vec<f64>,
    /// `1 / lam`, once per iteration.
    inv_lam: Vec<f64>,
    rc: Vec<f64>,
    rp: Vec<f64>,
    rho: Vec<f64>,
    rd: Vec<f64>,
    rsig: Vec<f64>,
    rdyn: Vec<f64>,
    /// The Riccati matrix M; its leading input block holds the Cholesky factor.
    m: DMatrix<f64>,
    /// The gain's transpose `K'` (`nx x nu`).
    kt: DMatrix<f64>,
    p: DMatrix<f64>,
    pvec: Vec<f64>,
    /// `P_next F` and its transpose.
    pf: DMatrix<f64>,
    pft: DMatrix<f64>,
    gt: Vec<f64>,
    kv: Vec<f64>,
    xnext: Vec<f64>,
    delta: Vec<f64>,
    beta: Vec<f64>,
    /// Each slack's sparse coupling vector (index, value), and the rows it softens.
    slack_v: Vec<Vec<(usize, f64)>>,
    rows_of_slack: Vec<Vec<usize>>,
    scratch: Vec<f64>,
    /// The stage's data copied once per solve into flat arrays for the hot loops: the
    /// dynamics' coefficients, the Hessian's nonzeros, and the rows (compressed by row).
    dyn_row: Vec<usize>,
    dyn_col: Vec<usize>,
    dyn_val: Vec<f64>,
    hess_row: Vec<usize>,
    hess_col: Vec<usize>,
    hess_val: Vec<f64>,
    row_start: Vec<usize>,
    row_col: Vec<usize>,
    row_val: Vec<f64>,
    row_bound: Vec<f64>,
    row_slack: Vec<usize>,
}

impl Work {
    fn new(s: &Stage, nx_next: usize) -> Self {
        let n = s.n();
        let ns = s.slacks.len();
        let m = s.rows.len() + ns;
        let mut rows_of_slack = vec![Vec::new(); ns];
        let mut coefs_of_slack = vec![0usize; ns];
        for (i, r) in s.rows.iter().enumerate() {
            if let Some(j) = r.slack {
                rows_of_slack[j].push(i);
                coefs_of_slack[j] += r.coefs.len();
            }
        }
        let coefs: usize = s.rows.iter().map(|r| r.coefs.len()).sum();
        Self {
            nu: s.nu,
            nx: s.nx,
            rows: s.rows.len(),
            v: vec![0.0; n],
            dv: vec![0.0; n],
            sig: vec![0.0; ns],
            dsig: vec![0.0; ns],
            pi: vec![0.0; s.nx],
            dpi: vec![0.0; s.nx],
            t: vec![1.0; m],
            lam: vec![1.0; m],
            dt: vec![0.0; m],
            dlam: vec![0.0; m],
            dt_aff: vec![0.0; m],
            dlam_aff: vec![0.0; m],
            w: vec![1.0; m],
            inv_lam: vec![1.0; m],
            rc: vec![0.0; m],
            rp: vec![0.0; m],
            rho: vec![0.0; m],
            rd: vec![0.0; n],
            rsig: vec![0.0; ns],
            rdyn: vec![0.0; nx_next],
            m: DMatrix::zeros(n, n),
            kt: DMatrix::zeros(s.nx, s.nu),
            p: DMatrix::zeros(s.nx, s.nx),
            pvec: vec![0.0; s.nx],
            pf: DMatrix::zeros(nx_next, n),
            pft: DMatrix::zeros(n, nx_next),
            gt: vec![0.0; n],
            kv: vec![0.0; s.nu],
            xnext: vec![0.0; nx_next],
            delta: vec![0.0; ns],
            beta: vec![0.0; ns],
            slack_v: coefs_of_slack
                .iter()
                .map(|&c| Vec::with_capacity(c))
                .collect(),
            rows_of_slack,
            scratch: vec![0.0; n],
            dyn_row: Vec::with_capacity(s.dynamics.len()),
            dyn_col: Vec::with_capacity(s.dynamics.len()),
            dyn_val: Vec::with_capacity(s.dynamics.len()),
            hess_row: Vec::with_capacity(n * n),
            hess_col: Vec::with_capacity(n * n),
            hess_val: Vec::with_capacity(n * n),
            row_start: Vec::with_capacity(s.rows.len() + 1),
            row_col: Vec::with_capacity(coefs),
            row_val: Vec::with_capacity(coefs),
            row_bound: Vec::with_capacity(s.rows.len()),
            row_slack: Vec::with_capacity(s.rows.len()),
        }
    }

    /// Copies `s`'s data into the flat arrays.
    fn load(&mut self, s: &Stage) {
        self.dyn_row.clear();
        self.dyn_col.clear();
        self.dyn_val.clear();
        for e in &s.dynamics {
            self.dyn_row.push(e.row);
            self.dyn_col.push(e.col);
            self.dyn_val.push(e.value);
        }
        self.hess_row.clear();
        self.hess_col.clear();
        self.hess_val.clear();
        let n = s.n();
        for (i, &h) in s.hessian.as_slice().iter().enumerate() {
            if h != 0.0 {
                self.hess_row.push(i % n);
                self.hess_col.push(i / n);
                self.hess_val.push(h);
            }
        }
        self.row_start.clear();
        self.row_col.clear();
        self.row_val.clear();
        self.row_bound.clear();
        self.row_slack.clear();
        self.row_start.push(0);
        for r in &s.rows {
            for &(c, a) in &r.coefs {
                self.row_col.push(c);
                self.row_val.push(a);
            }
            self.row_start.push(self.row_col.len());
            self.row_bound.push(r.bound);
            self.row_slack.push(r.slack.unwrap_or(NO_SLACK));
        }
    }

    /// Row i's columns and coefficients.
    fn row(&self, i: usize) -> (&[usize], &[f64]) {
        let (a, b) = (self.row_start[i], self.row_start[i + 1]);
        (&self.row_col[a..b], &self.row_val[a..b])
    }

    /// Row i's value `a'x`.
    fn row_dot(&self, i: usize, x: &[f64]) -> f64 {
        let (cols, vals) = self.row(i);
        cols.iter().zip(vals).map(|(&c, a)| a * x[c]).sum()
    }

    /// `y += f a_i` for row i.
    fn row_axpy(
        row_start: &[usize],
        row_col: &[usize],
        row_val: &[f64],
        i: usize,
        f: f64,
        y: &mut [f64],
    ) {
        let (a, b) = (row_start[i], row_start[i + 1]);
        for (&c, &v) in row_col[a..b].iter().zip(&row_val[a..b]) {
            y[c] += v * f;
        }
    }
}

/// A solver for problems of one shape, built once; every solve reuses its memory.
#[derive(Debug, Clone)]
pub struct Solver {
    settings: Settings,
    /// Whether the iterate is the last solve's solution (a warm start's starting point).
    solved: bool,
    /// Iterations of the last attempt.
    spent: u32,
    work: Vec<Work>,
}

impl Solver {
    /// A solver for problems shaped like `qp`.
    pub fn new(qp: &StageQp, settings: Settings) -> Result<Self, SolveError> {
        qp.check()?;
        let n_stages = qp.stages.len();
        let work = qp
            .stages
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let nx_next = if k + 1 < n_stages {
                    qp.stages[k + 1].nx
                } else {
                    0
                };
                Work::new(s, nx_next)
            })
            .collect();
        Ok(Self {
            solved: false,
            spent: 0,
            settings: settings.validated()?,
            work,
        })
    }

    /// Stage `k`'s variables `[u; x]` at the last solution.
    pub fn stage_variables(&self, k: usize) -> &[f64] {
        &self.work[k].v
    }

    /// Stage `k`'s slacks at the last solution.
    pub fn stage_slacks(&self, k: usize) -> &[f64] {
        &self.work[k].sig
    }

    /// The last solution stacked as [`StageQp::to_sparse`] orders it.
    pub fn stacked_solution(&self) -> Vec<f64> {
        let mut z: Vec<f64> = self.work.iter().flat_map(|w| w.v.iter().copied()).collect();
        z.extend(self.work.iter().flat_map(|w| w.sig.iter().copied()));
        z
    }

    fn matches(&self, qp: &StageQp) -> Result<(), SolveError> {
        if qp.stages.len() != self.work.len() {
            return Err(SolveError::Mismatch(qp.stages.len().min(self.work.len())));
        }
        for (k, (s, w)) in qp.stages.iter().zip(&self.work).enumerate() {
            if s.nu != w.nu
                || s.nx != w.nx
                || s.rows.len() != w.rows
                || s.slacks.len() != w.sig.len()
            {
                return Err(SolveError::Mismatch(k));
            }
            for (j, rows) in w.rows_of_slack.iter().enumerate() {
                if rows.iter().any(|&i| s.rows[i].slack != Some(j)) {
                    return Err(SolveError::Mismatch(k));
                }
            }
            let softened = s.rows.iter().filter(|r| r.slack.is_some()).count();
            if softened != w.rows_of_slack.iter().map(Vec::len).sum::<usize>() {
                return Err(SolveError::Mismatch(k));
            }
        }
        Ok(())
    }

    /// Solves `qp` (of the solver's shape) from a cold start. Makes no heap allocation unless a
    /// row's coefficient count grew since the solver was built.
    pub fn solve(&mut self, qp: &StageQp) -> Result<Summary, SolveError> {
        let scales = self.prepare(qp)?;
        self.cold(qp, scales)
    }

    /// Solves `qp` starting from the last solution, as a controller solving a QP every cycle
    /// wants: the last solve's variables and multipliers, every row slack and multiplier raised
    /// to at least its floor ([`Settings::warm_floor`], relative to the problem's scales).
    /// Falls back to a cold start if there is no last solution or the warm start fails;
    /// [`Summary::warm`] says which answered, and [`Summary::iterations`] counts both attempts.
    pub fn solve_warm(&mut self, qp: &StageQp) -> Result<Summary, SolveError> {
        if !self.solved {
            return self.solve(qp);
        }
        let (scale_p, scale_d) = self.prepare(qp)?;
        let (floor_t, floor_l) = (
            self.settings.warm_floor * scale_p,
            self.settings.warm_floor * scale_d,
        );
        for w in &mut self.work {
            w.t.iter_mut().for_each(|t| *t = t.max(floor_t));
            w.lam.iter_mut().for_each(|l| *l = l.max(floor_l));
        }
        match self.iterate(qp, (scale_p, scale_d), true) {
            Ok(summary) => Ok(summary),
            Err(_) => {
                let spent = self.spent;
                let mut summary = self.cold(qp, (scale_p, scale_d))?;
                summary.iterations += spent;
                Ok(summary)
            }
        }
    }

    /// Checks `qp` against the solver's shape, loads its data, and returns its primal and dual
    /// scales.
    fn prepare(&mut self, qp: &StageQp) -> Result<(f64, f64), SolveError> {
        qp.check()?;
        self.matches(qp)?;
        for (s, w) in qp.stages.iter().zip(&mut self.work) {
            w.load(s);
        }
        Ok(scales(qp))
    }

    /// A cold start and its iterations, on loaded data.
    fn cold(&mut self, qp: &StageQp, scales: (f64, f64)) -> Result<Summary, SolveError> {
        self.solved = false;
        self.initial_point(qp)?;
        let summary = self.iterate(qp, scales, false)?;
        self.solved = true;
        Ok(summary)
    }

    /// Mehrotra's iterations from the current iterate to a solution.
    fn iterate(
        &mut self,
        qp: &StageQp,
        (scale_p, scale_d): (f64, f64),
        warm: bool,
    ) -> Result<Summary, SolveError> {
        let settings = self.settings;
        let m_total: usize = self.work.iter().map(|w| w.t.len()).sum();
        let mut last = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
        for iteration in 0..=settings.max_iterations {
            let (primal, dual, objective) = self.residuals(qp);
            let gap: f64 = self
                .work
                .iter()
                .flat_map(|w| w.t.iter().zip(&w.lam).map(|(t, l)| t * l))
                .sum();
            self.spent = iteration;
            if !(primal.is_finite() && dual.is_finite() && gap.is_finite()) {
                return Err(SolveError::NotFinite(iteration));
            }
            last = (primal, dual, gap);
            if primal <= settings.tolerance * scale_p
                && dual <= settings.tolerance * scale_d
                && gap <= settings.tolerance * (1.0 + objective.abs())
            {
                return Ok(Summary {
                    iterations: iteration,
                    objective,
                    primal_residual: primal,
                    dual_residual: dual,
                    warm,
                });
            }
            if iteration == settings.max_iterations {
                break;
            }
            let mu = gap / m_total.max(1) as f64;
            for w in &mut self.work {
                for i in 0..w.t.len() {
                    w.inv_lam[i] = 1.0 / w.lam[i];
                    w.w[i] = w.lam[i] / w.t[i];
                }
            }
            self.factor(qp)?;
            // Predictor.
            for w in &mut self.work {
                for ((rc, t), l) in w.rc.iter_mut().zip(&w.t).zip(&w.lam) {
                    *rc = t * l;
                }
            }
            self.newton();
            let alpha_aff = self.step_to_boundary(1.0);
            let mut gap_aff = 0.0;
            for w in &mut self.work {
                for i in 0..w.t.len() {
                    gap_aff += (w.t[i] + alpha_aff * w.dt[i]) * (w.lam[i] + alpha_aff * w.dlam[i]);
                }
                w.dt_aff.copy_from_slice(&w.dt);
                w.dlam_aff.copy_from_slice(&w.dlam);
            }
            let centering = (gap_aff / gap).powi(3).clamp(0.0, 1.0);
            // Corrector.
            for w in &mut self.work {
                for i in 0..w.t.len() {
                    w.rc[i] = w.t[i] * w.lam[i] + w.dt_aff[i] * w.dlam_aff[i] - centering * mu;
                }
            }
            self.newton();
            let alpha = (settings.step_fraction * self.step_to_boundary(f64::INFINITY)).min(1.0);
            for w in &mut self.work {
                dense::axpy(alpha, &w.dv, &mut w.v);
                dense::axpy(alpha, &w.dsig, &mut w.sig);
                dense::axpy(alpha, &w.dpi, &mut w.pi);
                dense::axpy(alpha, &w.dt, &mut w.t);
                dense::axpy(alpha, &w.dlam, &mut w.lam);
            }
        }
        self.spent = settings.max_iterations;
        Err(SolveError::MaxIterations {
            iterations: settings.max_iterations,
            primal: last.0,
            dual: last.1,
            gap: last.2,
        })
    }

    /// A starting point: the Newton step from zero with unit weights, its row slacks and
    /// multipliers shifted into the positive orthant (as CVXOPT starts).
    fn initial_point(&mut self, qp: &StageQp) -> Result<(), SolveError> {
        for w in &mut self.work {
            w.v.fill(0.0);
            w.sig.fill(0.0);
            w.pi.fill(0.0);
            w.t.fill(0.0);
            w.lam.fill(0.0);
        }
        self.residuals(qp);
        for w in &mut self.work {
            w.t.fill(1.0);
            w.lam.fill(1.0);
            w.w.fill(1.0);
            w.inv_lam.fill(1.0);
            w.rc.fill(0.0);
        }
        self.factor(qp)?;
        self.newton();
        let (mut min_t, mut min_l) = (f64::INFINITY, f64::INFINITY);
        for w in &mut self.work {
            w.v.copy_from_slice(&w.dv);
            w.sig.copy_from_slice(&w.dsig);
            w.pi.copy_from_slice(&w.dpi);
            for i in 0..w.t.len() {
                w.t[i] = -w.dlam[i];
                w.lam[i] = w.dlam[i];
                min_t = min_t.min(w.t[i]);
                min_l = min_l.min(w.lam[i]);
            }
        }
        // Shifted by 1 past the most negative (CVXOPT's rule), or not at all if all positive.
        let shift = |m: f64| if m < 1e-8 { 1.0 - m.min(0.0) } else { 0.0 };
        let (st, sl) = (shift(min_t), shift(min_l));
        for w in &mut self.work {
            w.t.iter_mut().for_each(|t| *t += st);
            w.lam.iter_mut().for_each(|l| *l += sl);
        }
        Ok(())
    }

    /// Fills every residual at the current iterate; returns the largest primal and dual ones,
    /// and the objective.
    fn residuals(&mut self, qp: &StageQp) -> (f64, f64, f64) {
        let n_stages = qp.stages.len();
        let (mut primal, mut dual, mut objective) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..n_stages {
            let s = &qp.stages[k];
            let (head, tail) = self.work.split_at_mut(k + 1);
            let w = &mut head[k];
            let next = tail.first();
            // Dual: H v + g + sum a lambda + F' pi_next - [0; pi].
            w.rd.fill(0.0);
            for ((&r, &c), &h) in w.hess_row.iter().zip(&w.hess_col).zip(&w.hess_val) {
                w.rd[r] += h * w.v[c];
            }
            objective +=
                w.v.iter()
                    .zip(w.rd.iter().zip(s.gradient.iter()))
                    .map(|(v, (hv, g))| v * (0.5 * hv + g))
                    .sum::<f64>();
            objective += s
                .slacks
                .iter()
                .zip(&w.sig)
                .map(|(sl, x)| x * (sl.linear + 0.5 * sl.quadratic * x))
                .sum::<f64>();
            for (r, g) in w.rd.iter_mut().zip(s.gradient.iter()) {
                *r += g;
            }
            for i in 0..w.rows {
                Work::row_axpy(&w.row_start, &w.row_col, &w.row_val, i, w.lam[i], &mut w.rd);
            }
            if let Some(next) = next {
                for ((&r, &c), &v) in w.dyn_row.iter().zip(&w.dyn_col).zip(&w.dyn_val) {
                    w.rd[c] += v * next.pi[r];
                }
            }
            for (r, pi) in w.rd[w.nu..].iter_mut().zip(&w.pi) {
                *r -= pi;
            }
            dual = dual.max(amax(&w.rd));
            // Slacks: eps s + rho - sum of their rows' multipliers (bound row included).
            for (j, sl) in s.slacks.iter().enumerate() {
                let mut r = sl.quadratic * w.sig[j] + sl.linear - w.lam[w.rows + j];
                for &i in &w.rows_of_slack[j] {
                    r -= w.lam[i];
                }
                w.rsig[j] = r;
                dual = dual.max(r.abs());
            }
            // Dynamics: F v + offset - x_next.
            if let Some(next) = next {
                w.rdyn.copy_from_slice(s.offset.as_slice());
                for ((&r, &c), &v) in w.dyn_row.iter().zip(&w.dyn_col).zip(&w.dyn_val) {
                    w.rdyn[r] += v * w.v[c];
                }
                for (r, x) in w.rdyn.iter_mut().zip(&next.v[next.nu..]) {
                    *r -= x;
                    primal = primal.max(r.abs());
                }
            }
            // Rows: a'v - s + t - h; bounds: -s + t.
            for i in 0..w.rows {
                let mut v = w.row_dot(i, &w.v);
                if w.row_slack[i] != NO_SLACK {
                    v -= w.sig[w.row_slack[i]];
                }
                w.rp[i] = v + w.t[i] - w.row_bound[i];
                primal = primal.max(w.rp[i].abs());
            }
            for j in 0..w.sig.len() {
                let i = w.rows + j;
                w.rp[i] = -w.sig[j] + w.t[i];
                primal = primal.max(w.rp[i].abs());
            }
        }
        (primal, dual, objective)
    }

    /// The backward pass of matrices for the current weights.
    fn factor(&mut self, qp: &StageQp) -> Result<(), SolveError> {
        let n_stages = qp.stages.len();
        for k in (0..n_stages).rev() {
            let s = &qp.stages[k];
            let (head, tail) = self.work.split_at_mut(k + 1);
            let w = &mut head[k];
            let (nu, nx) = (w.nu, w.nx);
            let n = nu + nx;
            w.m.as_mut_slice().copy_from_slice(s.hessian.as_slice());
            {
                let m = w.m.as_mut_slice();
                for i in 0..w.rows {
                    let wi = w.w[i];
                    let (a, b) = (w.row_start[i], w.row_start[i + 1]);
                    let (cols, vals) = (&w.row_col[a..b], &w.row_val[a..b]);
                    for (&c2, &a2) in cols.iter().zip(vals) {
                        let f = wi * a2;
                        let mcol = &mut m[c2 * n..(c2 + 1) * n];
                        for (&c1, &a1) in cols.iter().zip(vals) {
                            mcol[c1] += f * a1;
                        }
                    }
                }
            }
            for j in 0..w.sig.len() {
                let mut delta = s.slacks[j].quadratic + w.w[w.rows + j];
                for &i in &w.rows_of_slack[j] {
                    delta += w.w[i];
                    Work::row_axpy(
                        &w.row_start,
                        &w.row_col,
                        &w.row_val,
                        i,
                        w.w[i],
                        &mut w.scratch,
                    );
                }
                w.delta[j] = delta;
                let v = &mut w.slack_v[j];
                v.clear();
                for &i in &w.rows_of_slack[j] {
                    for &c in &w.row_col[w.row_start[i]..w.row_start[i + 1]] {
                        if w.scratch[c] != 0.0 {
                            v.push((c, w.scratch[c]));
                            w.scratch[c] = 0.0;
                        }
                    }
                }
                let m = w.m.as_mut_slice();
                for &(c2, a2) in v.iter() {
                    let f = a2 / delta;
                    let mcol = &mut m[c2 * n..(c2 + 1) * n];
                    for &(c1, a1) in v.iter() {
                        mcol[c1] -= a1 * f;
                    }
                }
            }
            if let Some(next) = tail.first() {
                // M += F' P_next F, with F sparse: PF = P_next F by columns, transposed, then
                // M's column c gains v times (PF)' column r for each coefficient (r, c, v).
                let nxn = next.nx;
                let (pf, p) = (w.pf.as_mut_slice(), next.p.as_slice());
                pf.fill(0.0);
                for ((&r, &c), &v) in w.dyn_row.iter().zip(&w.dyn_col).zip(&w.dyn_val) {
                    dense::axpy(
                        v,
                        &p[r * nxn..(r + 1) * nxn],
                        &mut pf[c * nxn..(c + 1) * nxn],
                    );
                }
                dense::transpose(pf, nxn, n, w.pft.as_mut_slice());
                let (m, pft) = (w.m.as_mut_slice(), w.pft.as_slice());
                for ((&r, &c), &v) in w.dyn_row.iter().zip(&w.dyn_col).zip(&w.dyn_val) {
                    dense::axpy(v, &pft[r * n..(r + 1) * n], &mut m[c * n..(c + 1) * n]);
                }
            }
            if !dense::cholesky_leading(&mut w.m, nu) {
                return Err(SolveError::NotPositiveDefinite(k));
            }
            dense::gain_and_cost_to_go(&w.m, nu, nx, &mut w.kt, &mut w.p);
        }
        Ok(())
    }

    /// One Newton step for the complementarity target in `rc`, into the step arrays.
    fn newton(&mut self) {
        let n_stages = self.work.len();
        // Right-hand sides, slacks eliminated.
        for w in &mut self.work {
            for i in 0..w.t.len() {
                w.rho[i] = w.rp[i] - w.rc[i] * w.inv_lam[i];
            }
            w.gt.copy_from_slice(&w.rd);
            for i in 0..w.rows {
                let f = w.w[i] * w.rho[i];
                Work::row_axpy(&w.row_start, &w.row_col, &w.row_val, i, f, &mut w.gt);
            }
            for j in 0..w.sig.len() {
                let b = w.w[w.rows + j] * w.rho[w.rows + j] - w.rsig[j]
                    + w.rows_of_slack[j]
                        .iter()
                        .map(|&i| w.w[i] * w.rho[i])
                        .sum::<f64>();
                w.beta[j] = b;
                let f = b / w.delta[j];
                for &(c, a) in &w.slack_v[j] {
                    w.gt[c] -= a * f;
                }
            }
        }
        // Backward pass of vectors.
        for k in (0..n_stages).rev() {
            let (head, tail) = self.work.split_at_mut(k + 1);
            let w = &mut head[k];
            if let Some(next) = tail.first() {
                dense::affine(&next.p, &w.rdyn, &next.pvec, &mut w.xnext);
                for ((&r, &c), &v) in w.dyn_row.iter().zip(&w.dyn_col).zip(&w.dyn_val) {
                    w.gt[c] += v * w.xnext[r];
                }
            }
            let nu = w.nu;
            w.kv.copy_from_slice(&w.gt[..nu]);
            dense::cholesky_solve(&w.m, nu, &mut w.kv);
            let (gu, gx) = w.gt.split_at(nu);
            dense::gain_transpose_times(&w.kt, gu, &mut w.pvec);
            for (p, g) in w.pvec.iter_mut().zip(gx) {
                *p = g - *p;
            }
        }
        // Forward pass.
        for k in 0..n_stages {
            let (head, tail) = self.work.split_at_mut(k + 1);
            let w = &mut head[k];
            let nu = w.nu;
            {
                let (u, x) = w.dv.split_at_mut(nu);
                dense::gain_times(&w.kt, x, u);
                for (ui, kv) in u.iter_mut().zip(&w.kv) {
                    *ui = -(*ui + kv);
                }
            }
            if let Some(next) = tail.first_mut() {
                let x = &mut next.dv[next.nu..];
                x.copy_from_slice(&w.rdyn);
                for ((&r, &c), &v) in w.dyn_row.iter().zip(&w.dyn_col).zip(&w.dyn_val) {
                    x[r] += v * w.dv[c];
                }
                dense::affine(&next.p, &next.dv[next.nu..], &next.pvec, &mut next.dpi);
            }
        }
        // Slacks, multipliers and row slacks.
        for w in &mut self.work {
            for j in 0..w.sig.len() {
                let vd: f64 = w.slack_v[j].iter().map(|&(c, a)| a * w.dv[c]).sum();
                w.dsig[j] = (w.beta[j] + vd) / w.delta[j];
            }
            for i in 0..w.rows {
                let mut g = w.row_dot(i, &w.dv);
                if w.row_slack[i] != NO_SLACK {
                    g -= w.dsig[w.row_slack[i]];
                }
                w.dlam[i] = w.w[i] * (g + w.rho[i]);
            }
            for j in 0..w.sig.len() {
                let i = w.rows + j;
                w.dlam[i] = w.w[i] * (-w.dsig[j] + w.rho[i]);
            }
            for i in 0..w.t.len() {
                w.dt[i] = (-w.rc[i] - w.t[i] * w.dlam[i]) * w.inv_lam[i];
            }
        }
    }

    /// The largest step in (0, `cap`] that keeps every row slack and multiplier positive.
    fn step_to_boundary(&self, cap: f64) -> f64 {
        let mut alpha = cap;
        for w in &self.work {
            for i in 0..w.t.len() {
                if w.dt[i] < 0.0 {
                    alpha = alpha.min(-w.t[i] / w.dt[i]);
                }
                if w.dlam[i] < 0.0 {
                    alpha = alpha.min(-w.lam[i] / w.dlam[i]);
                }
            }
        }
        alpha
    }
}

/// The largest magnitude in `x` (0 for none).
fn amax(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// The problem's primal and dual scales: 1 + the largest bound or dynamics offset, and 1 + the
/// largest gradient entry or slack price. Tolerances and the warm start's floors are relative
/// to them.
fn scales(qp: &StageQp) -> (f64, f64) {
    let scale_p = 1.0
        + qp.stages
            .iter()
            .flat_map(|s| {
                s.rows
                    .iter()
                    .map(|r| r.bound.abs())
                    .chain(s.offset.iter().map(|v| v.abs()))
            })
            .fold(0.0, f64::max);
    let scale_d = 1.0
        + qp.stages
            .iter()
            .flat_map(|s| {
                s.gradient
                    .iter()
                    .map(|v| v.abs())
                    .chain(s.slacks.iter().map(|sl| sl.linear.abs()))
            })
            .fold(0.0, f64::max);
    (scale_p, scale_d)
}
