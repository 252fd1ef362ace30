//! The interior point: Mehrotra's predictor-corrector on the primal-dual KKT conditions, each
//! Newton step solved by a Riccati recursion over the stages. Slacks are eliminated stage by
//! stage (a rank-one update of the stage's Hessian each), so the recursion only sees the stages'
//! own inputs and states.
//!
//! Per iteration: one backward pass of matrices (the factorisation) and two of vectors (the
//! predictor and the corrector), each stage costing a Cholesky factor of its input block and
//! products with its dynamics, which are kept sparse.

use crate::dense;
use crate::problem::{ShapeError, StageQp};
use nalgebra::{DMatrix, DVector};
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
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            tolerance: 1e-9,
            max_iterations: 50,
            step_fraction: 0.99,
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
}

/// One stage's iterate, step and factorisation.
#[derive(Debug, Clone)]
struct Work {
    nu: usize,
    nx: usize,
    /// Rows of the problem; the slacks' bound rows follow them in the row arrays.
    rows: usize,
    v: DVector<f64>,
    dv: DVector<f64>,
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
    rc: Vec<f64>,
    rp: Vec<f64>,
    rho: Vec<f64>,
    rd: DVector<f64>,
    rsig: Vec<f64>,
    rdyn: Vec<f64>,
    /// The Riccati matrix M; its leading input block holds the Cholesky factor.
    m: DMatrix<f64>,
    k: DMatrix<f64>,
    p: DMatrix<f64>,
    pvec: DVector<f64>,
    pf: DMatrix<f64>,
    gt: DVector<f64>,
    kv: Vec<f64>,
    xnext: Vec<f64>,
    delta: Vec<f64>,
    beta: Vec<f64>,
    /// Each slack's sparse coupling vector (index, value), and the rows it softens.
    slack_v: Vec<Vec<(usize, f64)>>,
    rows_of_slack: Vec<Vec<usize>>,
    scratch: DVector<f64>,
    /// The dynamics' coefficients, by parts, copied once per solve (compact for the hottest
    /// loop).
    dyn_row: Vec<usize>,
    dyn_col: Vec<usize>,
    dyn_val: Vec<f64>,
}

/// A solver for problems of one shape, built once; every solve reuses its memory.
#[derive(Debug, Clone)]
pub struct Solver {
    settings: Settings,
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
                let n = s.n();
                let ns = s.slacks.len();
                let m = s.rows.len() + ns;
                let nx_next = if k + 1 < n_stages {
                    qp.stages[k + 1].nx
                } else {
                    0
                };
                let mut rows_of_slack = vec![Vec::new(); ns];
                let mut coefs_of_slack = vec![0usize; ns];
                for (i, r) in s.rows.iter().enumerate() {
                    if let Some(j) = r.slack {
                        rows_of_slack[j].push(i);
                        coefs_of_slack[j] += r.coefs.len();
                    }
                }
                Work {
                    nu: s.nu,
                    nx: s.nx,
                    rows: s.rows.len(),
                    v: DVector::zeros(n),
                    dv: DVector::zeros(n),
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
                    rc: vec![0.0; m],
                    rp: vec![0.0; m],
                    rho: vec![0.0; m],
                    rd: DVector::zeros(n),
                    rsig: vec![0.0; ns],
                    rdyn: vec![0.0; nx_next],
                    m: DMatrix::zeros(n, n),
                    k: DMatrix::zeros(s.nu, s.nx),
                    p: DMatrix::zeros(s.nx, s.nx),
                    pvec: DVector::zeros(s.nx),
                    pf: DMatrix::zeros(nx_next, n),
                    gt: DVector::zeros(n),
                    kv: vec![0.0; s.nu],
                    xnext: vec![0.0; nx_next],
                    delta: vec![0.0; ns],
                    beta: vec![0.0; ns],
                    slack_v: coefs_of_slack
                        .iter()
                        .map(|&c| Vec::with_capacity(c))
                        .collect(),
                    rows_of_slack,
                    scratch: DVector::zeros(n),
                    dyn_row: Vec::with_capacity(s.dynamics.len()),
                    dyn_col: Vec::with_capacity(s.dynamics.len()),
                    dyn_val: Vec::with_capacity(s.dynamics.len()),
                }
            })
            .collect();
        Ok(Self {
            settings: settings.validated()?,
            work,
        })
    }

    /// Stage `k`'s variables `[u; x]` at the last solution.
    pub fn stage_variables(&self, k: usize) -> &[f64] {
        self.work[k].v.as_slice()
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
        qp.check()?;
        self.matches(qp)?;
        let settings = self.settings;
        let m_total: usize = self.work.iter().map(|w| w.t.len()).sum();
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

        for (s, w) in qp.stages.iter().zip(&mut self.work) {
            w.dyn_row.clear();
            w.dyn_col.clear();
            w.dyn_val.clear();
            for e in &s.dynamics {
                w.dyn_row.push(e.row);
                w.dyn_col.push(e.col);
                w.dyn_val.push(e.value);
            }
        }
        self.initial_point(qp)?;
        let mut last = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
        for iteration in 0..settings.max_iterations {
            let (primal, dual, objective) = self.residuals(qp);
            let gap: f64 = self
                .work
                .iter()
                .flat_map(|w| w.t.iter().zip(&w.lam).map(|(t, l)| t * l))
                .sum();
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
                });
            }
            let mu = gap / m_total.max(1) as f64;
            for w in &mut self.work {
                for ((w, l), t) in w.w.iter_mut().zip(&w.lam).zip(&w.t) {
                    *w = l / t;
                }
            }
            self.factor(qp)?;
            // Predictor.
            for w in &mut self.work {
                for ((rc, t), l) in w.rc.iter_mut().zip(&w.t).zip(&w.lam) {
                    *rc = t * l;
                }
            }
            self.newton(qp);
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
            self.newton(qp);
            let alpha = (settings.step_fraction * self.step_to_boundary(f64::INFINITY)).min(1.0);
            for w in &mut self.work {
                w.v.axpy(alpha, &w.dv, 1.0);
                axpy(alpha, &w.dsig, &mut w.sig);
                axpy(alpha, &w.dpi, &mut w.pi);
                axpy(alpha, &w.dt, &mut w.t);
                axpy(alpha, &w.dlam, &mut w.lam);
            }
        }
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
            w.rc.fill(0.0);
        }
        self.factor(qp)?;
        self.newton(qp);
        let (mut min_t, mut min_l) = (f64::INFINITY, f64::INFINITY);
        for w in &mut self.work {
            w.v.copy_from(&w.dv);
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
            w.rd.gemv(1.0, &s.hessian, &w.v, 0.0);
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
            w.rd += &s.gradient;
            for (i, r) in s.rows.iter().enumerate() {
                for &(c, a) in &r.coefs {
                    w.rd[c] += a * w.lam[i];
                }
            }
            if let Some(next) = next {
                for e in &s.dynamics {
                    w.rd[e.col] += e.value * next.pi[e.row];
                }
            }
            for j in 0..w.nx {
                w.rd[w.nu + j] -= w.pi[j];
            }
            dual = dual.max(w.rd.amax());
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
                for e in &s.dynamics {
                    w.rdyn[e.row] += e.value * w.v[e.col];
                }
                for (r, x) in w.rdyn.iter_mut().zip(next.v.iter().skip(next.nu)) {
                    *r -= x;
                    primal = primal.max(r.abs());
                }
            }
            // Rows: a'v - s + t - h; bounds: -s + t.
            for (i, r) in s.rows.iter().enumerate() {
                let mut v: f64 = r.coefs.iter().map(|&(c, a)| a * w.v[c]).sum();
                if let Some(j) = r.slack {
                    v -= w.sig[j];
                }
                w.rp[i] = v + w.t[i] - r.bound;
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
            w.m.copy_from(&s.hessian);
            for (i, r) in s.rows.iter().enumerate() {
                let wi = w.w[i];
                for &(c1, a1) in &r.coefs {
                    for &(c2, a2) in &r.coefs {
                        w.m[(c1, c2)] += wi * a1 * a2;
                    }
                }
            }
            for (j, sl) in s.slacks.iter().enumerate() {
                let mut delta = sl.quadratic + w.w[w.rows + j];
                for &i in &w.rows_of_slack[j] {
                    delta += w.w[i];
                    for &(c, a) in &s.rows[i].coefs {
                        w.scratch[c] += w.w[i] * a;
                    }
                }
                w.delta[j] = delta;
                let v = &mut w.slack_v[j];
                v.clear();
                for &i in &w.rows_of_slack[j] {
                    for &(c, _) in &s.rows[i].coefs {
                        if w.scratch[c] != 0.0 {
                            v.push((c, w.scratch[c]));
                            w.scratch[c] = 0.0;
                        }
                    }
                }
                for &(c1, a1) in v.iter() {
                    for &(c2, a2) in v.iter() {
                        w.m[(c1, c2)] -= a1 * a2 / delta;
                    }
                }
            }
            if let Some(next) = tail.first() {
                // M += F' P_next F, with F sparse.
                w.pf.fill(0.0);
                let nxn = next.nx;
                for e in &s.dynamics {
                    let src = &next.p.as_slice()[e.row * nxn..(e.row + 1) * nxn];
                    let dst = &mut w.pf.as_mut_slice()[e.col * nxn..(e.col + 1) * nxn];
                    for (d, p) in dst.iter_mut().zip(src) {
                        *d += e.value * p;
                    }
                }
                let n = nu + nx;
                let (m, pf) = (w.m.as_mut_slice(), w.pf.as_slice());
                for c2 in 0..n {
                    let mcol = &mut m[c2 * n..(c2 + 1) * n];
                    let pcol = &pf[c2 * nxn..(c2 + 1) * nxn];
                    for ((&r, &c), &v) in w.dyn_row.iter().zip(&w.dyn_col).zip(&w.dyn_val) {
                        mcol[c] += v * pcol[r];
                    }
                }
            }
            if !dense::cholesky_leading(&mut w.m, nu) {
                return Err(SolveError::NotPositiveDefinite(k));
            }
            dense::gain(&w.m, nu, nx, &mut w.k);
            dense::schur(&w.m, nu, nx, &w.k, &mut w.p);
        }
        Ok(())
    }

    /// One Newton step for the complementarity target in `rc`, into the step arrays.
    fn newton(&mut self, qp: &StageQp) {
        let n_stages = qp.stages.len();
        // Right-hand sides, slacks eliminated.
        for (s, w) in qp.stages.iter().zip(&mut self.work) {
            for i in 0..w.t.len() {
                w.rho[i] = w.rp[i] - w.rc[i] / w.lam[i];
            }
            w.gt.copy_from(&w.rd);
            for (i, r) in s.rows.iter().enumerate() {
                let f = w.w[i] * w.rho[i];
                for &(c, a) in &r.coefs {
                    w.gt[c] += a * f;
                }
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
            let s = &qp.stages[k];
            let (head, tail) = self.work.split_at_mut(k + 1);
            let w = &mut head[k];
            if let Some(next) = tail.first() {
                dense::affine(&next.p, &w.rdyn, &next.pvec, &mut w.xnext);
                for e in &s.dynamics {
                    w.gt[e.col] += e.value * w.xnext[e.row];
                }
            }
            let nu = w.nu;
            w.kv.copy_from_slice(&w.gt.as_slice()[..nu]);
            dense::cholesky_solve(&w.m, nu, &mut w.kv);
            let (gu, gx) = w.gt.as_slice().split_at(nu);
            dense::gain_transpose_times(&w.k, gu, w.pvec.as_mut_slice());
            for (p, g) in w.pvec.iter_mut().zip(gx) {
                *p = g - *p;
            }
        }
        // Forward pass.
        for k in 0..n_stages {
            let s = &qp.stages[k];
            let (head, tail) = self.work.split_at_mut(k + 1);
            let w = &mut head[k];
            let nu = w.nu;
            {
                let (u, x) = w.dv.as_mut_slice().split_at_mut(nu);
                dense::gain_times(&w.k, x, u);
                for (ui, kv) in u.iter_mut().zip(&w.kv) {
                    *ui = -(*ui + kv);
                }
            }
            if let Some(next) = tail.first_mut() {
                let x = &mut next.dv.as_mut_slice()[next.nu..];
                x.copy_from_slice(&w.rdyn);
                for e in &s.dynamics {
                    x[e.row] += e.value * w.dv[e.col];
                }
                let x = &next.dv.as_slice()[next.nu..];
                dense::affine(&next.p, x, &next.pvec, &mut next.dpi);
            }
        }
        // Slacks, multipliers and row slacks.
        for (s, w) in qp.stages.iter().zip(&mut self.work) {
            for j in 0..w.sig.len() {
                let vd: f64 = w.slack_v[j].iter().map(|&(c, a)| a * w.dv[c]).sum();
                w.dsig[j] = (w.beta[j] + vd) / w.delta[j];
            }
            for (i, r) in s.rows.iter().enumerate() {
                let mut g: f64 = r.coefs.iter().map(|&(c, a)| a * w.dv[c]).sum();
                if let Some(j) = r.slack {
                    g -= w.dsig[j];
                }
                w.dlam[i] = w.w[i] * (g + w.rho[i]);
            }
            for j in 0..w.sig.len() {
                let i = w.rows + j;
                w.dlam[i] = w.w[i] * (-w.dsig[j] + w.rho[i]);
            }
            for i in 0..w.t.len() {
                w.dt[i] = (-w.rc[i] - w.t[i] * w.dlam[i]) / w.lam[i];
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

fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += alpha * x;
    }
}
