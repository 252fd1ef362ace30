//! The recorded QPs solved by OSQP (feature `osqp`): the usual alternative for MPC, an ADMM
//! solver, set up once and updated in place like clarabel, warm-started from its previous
//! answer as MPC codes run it.

use crate::qp::{QpBenchError, RecordedQps, SolverFigures, SolverRun};
use osqp::{CscMatrix, Problem, Settings, Status};
use std::borrow::Cow;
use std::time::Instant;

/// OSQP's absolute and relative tolerance: tighter than its default (1e-3), with polishing, so
/// that its answers can be compared with clarabel's (the report gives the difference).
pub const OSQP_TOLERANCE: f64 = 1e-6;

fn csc(m: &clarabel::algebra::CscMatrix<f64>) -> CscMatrix<'_> {
    CscMatrix {
        nrows: m.m,
        ncols: m.n,
        indptr: Cow::Borrowed(&m.colptr),
        indices: Cow::Borrowed(&m.rowval),
        data: Cow::Borrowed(&m.nzval),
    }
}

/// OSQP's bounds l <= Ax <= u for clarabel's Ax + s = b: equalities l = u = b, the rest
/// -inf <= Ax <= b.
fn bounds(qp: &mpc::QpData) -> (Vec<f64>, Vec<f64>) {
    let l = (0..qp.b.len())
        .map(|i| {
            if i < qp.equalities {
                qp.b[i]
            } else {
                f64::NEG_INFINITY
            }
        })
        .collect();
    (l, qp.b.clone())
}

/// Solves every QP of `recorded` with OSQP.
pub fn solve(recorded: &RecordedQps) -> Result<SolverRun, QpBenchError> {
    let first = recorded.qps.first().ok_or_else(|| QpBenchError::Solver {
        solver: "osqp".into(),
        case: recorded.case.label(),
        reason: "no QP recorded".into(),
    })?;
    let settings = Settings::default()
        .verbose(false)
        .eps_abs(OSQP_TOLERANCE)
        .eps_rel(OSQP_TOLERANCE)
        .polish(true)
        .warm_start(true)
        .max_iter(50_000);
    let (l, u) = bounds(first);
    let mut problem = Problem::new(csc(&first.p), &first.q, csc(&first.a), &l, &u, &settings)
        .map_err(|e| QpBenchError::Solver {
            solver: "osqp".into(),
            case: recorded.case.label(),
            reason: format!("{e:?}"),
        })?;
    let mut figures = SolverFigures::with_capacity(recorded.qps.len());
    for qp in &recorded.qps {
        let (l, u) = bounds(qp);
        let started = Instant::now();
        problem.update_lin_cost(&qp.q);
        problem.update_A(csc(&qp.a));
        problem.update_bounds(&l, &u);
        let update_ns = started.elapsed().as_nanos() as u64;
        let started = Instant::now();
        let status = problem.solve();
        let solve_ns = started.elapsed().as_nanos() as u64;
        let solved = matches!(status, Status::Solved(_));
        let x: Vec<f64> = status
            .x()
            .map_or_else(|| vec![0.0; qp.q.len()], <[f64]>::to_vec);
        figures.push(
            qp,
            update_ns,
            solve_ns,
            solved,
            u64::from(status.iter()),
            &x,
        );
    }
    Ok(figures.finish("osqp".into()))
}
