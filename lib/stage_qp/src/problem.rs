//! The stage-structured QP: its stages, their dynamics, costs, rows and slacks, and the checks
//! that a problem is well formed.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// One coefficient of the dynamics: `x_{k+1}[row] += value * v_k[col]`, with `v_k = [u_k; x_k]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry {
    /// Index into the next stage's state.
    pub row: usize,
    /// Index into this stage's variables `[u; x]`.
    pub col: usize,
    /// The coefficient.
    pub value: f64,
}

/// One inequality row of a stage: `sum(coef * v[index]) - slack <= bound`.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Coefficients on this stage's variables `[u; x]`: (index, value).
    pub coefs: Vec<(usize, f64)>,
    /// The right-hand side.
    pub bound: f64,
    /// The stage's slack that softens this row, if any (several rows may share one).
    pub slack: Option<usize>,
}

/// A non-negative slack variable of a stage, with cost `linear * s + quadratic / 2 * s^2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slack {
    /// Cost per unit of slack (an exact penalty when large enough).
    pub linear: f64,
    /// Curvature (>= 0).
    pub quadratic: f64,
}

/// One stage k: inputs `u_k` (`nu`), state `x_k` (`nx`), the cost
/// `1/2 v' H v + g' v` over `v = [u; x]`, the dynamics to the next stage
/// `x_{k+1} = F v + offset` (none for the last stage), inequality rows and slacks.
#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    /// Inputs.
    pub nu: usize,
    /// States (0 for the first stage: the start state is folded into its data).
    pub nx: usize,
    /// The cost's Hessian over `[u; x]`, symmetric, both triangles stored.
    pub hessian: DMatrix<f64>,
    /// The cost's gradient over `[u; x]`.
    pub gradient: DVector<f64>,
    /// The coefficients of `F` (empty for the last stage).
    pub dynamics: Vec<Entry>,
    /// The dynamics' constant term (the next stage's `nx` long; empty for the last stage).
    pub offset: DVector<f64>,
    /// Inequality rows.
    pub rows: Vec<Row>,
    /// Slacks, each `>= 0`.
    pub slacks: Vec<Slack>,
}

impl Stage {
    /// A stage of `nu` inputs and `nx` states with zero cost, no rows and no slacks, whose
    /// dynamics lead to a next stage of `nx_next` states (0 for the last stage).
    pub fn new(nu: usize, nx: usize, nx_next: usize) -> Self {
        let n = nu + nx;
        Self {
            nu,
            nx,
            hessian: DMatrix::zeros(n, n),
            gradient: DVector::zeros(n),
            dynamics: Vec::new(),
            offset: DVector::zeros(nx_next),
            rows: Vec::new(),
            slacks: Vec::new(),
        }
    }

    /// Variables of the stage: `nu + nx`.
    pub fn n(&self) -> usize {
        self.nu + self.nx
    }
}

/// A QP over stages 0..=N coupled only by their dynamics.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StageQp {
    /// The stages, first to last.
    pub stages: Vec<Stage>,
}

/// Why a problem is not well formed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ShapeError {
    /// A problem needs at least one stage.
    #[error("a stage QP needs at least one stage")]
    NoStages,
    /// The first stage has states (the start state belongs in its data).
    #[error("the first stage has {0} states; fold the start state into its data")]
    FirstStageState(usize),
    /// A matrix or vector of stage `stage` has the wrong size.
    #[error("stage {stage}: {what} has the wrong size")]
    Size {
        /// The stage.
        stage: usize,
        /// Which part.
        what: &'static str,
    },
    /// An index of stage `stage` is out of range.
    #[error("stage {stage}: {what} index {index} out of range")]
    Index {
        /// The stage.
        stage: usize,
        /// Which part.
        what: &'static str,
        /// The index.
        index: usize,
    },
    /// A number is NaN or infinite, or a slack's curvature is negative.
    #[error("stage {stage}: {what} is not a finite number (or a negative slack curvature)")]
    NotFinite {
        /// The stage.
        stage: usize,
        /// Which part.
        what: &'static str,
    },
}

impl StageQp {
    /// Checks sizes, indices and numbers.
    pub fn check(&self) -> Result<(), ShapeError> {
        let first = self.stages.first().ok_or(ShapeError::NoStages)?;
        if first.nx != 0 {
            return Err(ShapeError::FirstStageState(first.nx));
        }
        let last = self.stages.len() - 1;
        for (k, s) in self.stages.iter().enumerate() {
            let n = s.n();
            let size = |what| ShapeError::Size { stage: k, what };
            let index = |what, index| ShapeError::Index {
                stage: k,
                what,
                index,
            };
            let not_finite = |what| ShapeError::NotFinite { stage: k, what };
            if s.hessian.shape() != (n, n) {
                return Err(size("the Hessian"));
            }
            if s.gradient.len() != n {
                return Err(size("the gradient"));
            }
            let nx_next = if k < last { self.stages[k + 1].nx } else { 0 };
            if s.offset.len() != nx_next {
                return Err(size("the dynamics offset"));
            }
            if k == last && !s.dynamics.is_empty() {
                return Err(size("the last stage's dynamics"));
            }
            for e in &s.dynamics {
                if e.row >= nx_next {
                    return Err(index("dynamics row", e.row));
                }
                if e.col >= n {
                    return Err(index("dynamics column", e.col));
                }
                if !e.value.is_finite() {
                    return Err(not_finite("a dynamics coefficient"));
                }
            }
            for r in &s.rows {
                for &(i, v) in &r.coefs {
                    if i >= n {
                        return Err(index("row coefficient", i));
                    }
                    if !v.is_finite() {
                        return Err(not_finite("a row coefficient"));
                    }
                }
                if let Some(j) = r.slack
                    && j >= s.slacks.len()
                {
                    return Err(index("row slack", j));
                }
                if !r.bound.is_finite() {
                    return Err(not_finite("a row bound"));
                }
            }
            if s.slacks.iter().any(|sl| {
                !sl.linear.is_finite()
                    || sl.quadratic.is_nan()
                    || sl.quadratic < 0.0
                    || !sl.quadratic.is_finite()
            }) {
                return Err(not_finite("a slack's cost"));
            }
            if !s
                .hessian
                .iter()
                .chain(s.gradient.iter())
                .chain(s.offset.iter())
                .all(|v| v.is_finite())
            {
                return Err(not_finite("the cost or the dynamics offset"));
            }
        }
        Ok(())
    }

    /// The offset of each stage's variables in the stacked vector of [`StageQp::to_sparse`],
    /// and the offset of each stage's slacks after all stage variables.
    pub fn layout(&self) -> (Vec<usize>, Vec<usize>) {
        let mut vars = Vec::with_capacity(self.stages.len());
        let mut at = 0;
        for s in &self.stages {
            vars.push(at);
            at += s.n();
        }
        let mut slacks = Vec::with_capacity(self.stages.len());
        for s in &self.stages {
            slacks.push(at);
            at += s.slacks.len();
        }
        (vars, slacks)
    }

    /// The same problem as one sparse QP, for a general solver:
    /// minimise `1/2 z'Pz + q'z` subject to `A_eq z = b_eq` and `A_in z <= b_in`, with `z` the
    /// stages' variables in order, then every stage's slacks. The slacks' `>= 0` are rows of
    /// `A_in` (the last ones).
    pub fn to_sparse(&self) -> SparseQp {
        let (vars, slack_at) = self.layout();
        let n = slack_at.last().copied().unwrap_or(0)
            + self.stages.last().map_or(0, |s| s.slacks.len());
        let mut qp = SparseQp {
            n,
            p_upper: Vec::new(),
            q: vec![0.0; n],
            a_eq: Vec::new(),
            b_eq: Vec::new(),
            a_in: Vec::new(),
            b_in: Vec::new(),
        };
        for (k, s) in self.stages.iter().enumerate() {
            let o = vars[k];
            for c in 0..s.n() {
                for r in 0..=c {
                    let v = s.hessian[(r, c)];
                    if v != 0.0 {
                        qp.p_upper.push((o + r, o + c, v));
                    }
                }
                qp.q[o + c] = s.gradient[c];
            }
            for (j, sl) in s.slacks.iter().enumerate() {
                let i = slack_at[k] + j;
                if sl.quadratic != 0.0 {
                    qp.p_upper.push((i, i, sl.quadratic));
                }
                qp.q[i] = sl.linear;
            }
            if k + 1 < self.stages.len() {
                let next = vars[k + 1] + self.stages[k + 1].nu;
                let base = qp.b_eq.len();
                for r in 0..s.offset.len() {
                    // F v - x_next = -offset.
                    qp.a_eq.push((base + r, next + r, -1.0));
                    qp.b_eq.push(-s.offset[r]);
                }
                for e in &s.dynamics {
                    qp.a_eq.push((base + e.row, o + e.col, e.value));
                }
            }
            for row in &s.rows {
                let r = qp.b_in.len();
                for &(i, v) in &row.coefs {
                    qp.a_in.push((r, o + i, v));
                }
                if let Some(j) = row.slack {
                    qp.a_in.push((r, slack_at[k] + j, -1.0));
                }
                qp.b_in.push(row.bound);
            }
        }
        for (k, s) in self.stages.iter().enumerate() {
            for j in 0..s.slacks.len() {
                let r = qp.b_in.len();
                qp.a_in.push((r, slack_at[k] + j, -1.0));
                qp.b_in.push(0.0);
            }
        }
        qp
    }
}

/// A QP in triplet form (see [`StageQp::to_sparse`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SparseQp {
    /// Variables.
    pub n: usize,
    /// The cost matrix's upper triangle: (row, column, value), row <= column.
    pub p_upper: Vec<(usize, usize, f64)>,
    /// The linear cost.
    pub q: Vec<f64>,
    /// Equality rows: (row, column, value).
    pub a_eq: Vec<(usize, usize, f64)>,
    /// Their right-hand side.
    pub b_eq: Vec<f64>,
    /// Inequality rows (`<=`): (row, column, value).
    pub a_in: Vec<(usize, usize, f64)>,
    /// Their right-hand side.
    pub b_in: Vec<f64>,
}

impl SparseQp {
    /// `1/2 z'Pz + q'z`.
    pub fn objective(&self, z: &[f64]) -> f64 {
        let quad: f64 = self
            .p_upper
            .iter()
            .map(|&(r, c, v)| {
                let t = v * z[r] * z[c];
                if r == c { 0.5 * t } else { t }
            })
            .sum();
        quad + self.q.iter().zip(z).map(|(q, z)| q * z).sum::<f64>()
    }
}
