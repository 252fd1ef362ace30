//! A Riccati-recursion interior-point solver for QPs with stage structure, the structure of a
//! model predictive controller's QP: stages 0..=N, each with inputs `u_k` and a state `x_k`,
//! coupled only by linear dynamics `x_{k+1} = F_k [u_k; x_k] + f_k`, each with its own convex
//! quadratic cost, inequality rows, and non-negative slacks that soften rows at a linear and
//! quadratic price.
//!
//! It owns the problem's form ([`StageQp`], checked by [`StageQp::check`]), the same problem as
//! one sparse QP for a general solver ([`StageQp::to_sparse`]), and the solver ([`Solver`]):
//! Mehrotra's predictor-corrector, each Newton step solved by a backward Riccati recursion whose
//! cost grows linearly with the number of stages, with the dynamics kept sparse. Pure: no
//! clock, no IO; a solver is built once for a problem's shape and every solve reuses its memory.
//! A controller solving one QP per cycle starts each from the last solution
//! ([`Solver::solve_warm`], which falls back to a cold start if that fails).
//!
//! ```
//! use stage_qp::{Entry, Row, Settings, Solver, Stage, StageQp};
//! // Drive a scalar integrator x' = x + u from 0 towards 1 in two steps, |u| <= 0.6.
//! let mut first = Stage::new(1, 0, 1);
//! first.hessian[(0, 0)] = 0.1; // input weight
//! first.dynamics.push(Entry { row: 0, col: 0, value: 1.0 });
//! first.rows.push(Row { coefs: vec![(0, 1.0)], bound: 0.6, slack: None });
//! let mut middle = Stage::new(1, 1, 1);
//! middle.hessian[(0, 0)] = 0.1;
//! middle.dynamics.extend([Entry { row: 0, col: 0, value: 1.0 }, Entry { row: 0, col: 1, value: 1.0 }]);
//! middle.rows.push(Row { coefs: vec![(0, 1.0)], bound: 0.6, slack: None });
//! let mut last = Stage::new(0, 1, 0);
//! last.hessian[(0, 0)] = 10.0; // (x - 1)^2 weight
//! last.gradient[0] = -10.0;
//! let qp = StageQp { stages: vec![first, middle, last] };
//! let mut solver = Solver::new(&qp, Settings::default())?;
//! let summary = solver.solve(&qp)?;
//! assert!(summary.iterations > 0);
//! let x_end = solver.stage_variables(2)[0];
//! assert!((x_end - 1.0).abs() < 0.05, "{x_end}");
//! assert!(solver.stage_variables(0)[0] <= 0.6 + 1e-9);
//! # Ok::<(), stage_qp::SolveError>(())
//! ```

mod dense;
pub mod problem;
pub mod solver;

pub use problem::{Entry, Row, ShapeError, Slack, SparseQp, Stage, StageQp};
pub use solver::{Settings, SettingsError, SolveError, Solver, Summary};
