//! The Riccati interior point against clarabel on the same problems: seeded random stage QPs
//! with hard and soft rows (slacks shared by several rows), objectives within 1e-6 relative and
//! the first input within 1e-5.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use stage_qp::{Entry, Row, Settings, Slack, SolveError, Solver, SparseQp, Stage, StageQp};

fn csc(m: usize, n: usize, mut t: Vec<(usize, usize, f64)>) -> CscMatrix<f64> {
    t.sort_by_key(|&(r, c, _)| (c, r));
    let mut colptr = vec![0usize; n + 1];
    let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
    let mut last: Option<(usize, usize)> = None;
    for (r, c, v) in t {
        if last == Some((r, c)) {
            *nzval.last_mut().unwrap() += v;
            continue;
        }
        last = Some((r, c));
        colptr[c + 1] += 1;
        rowval.push(r);
        nzval.push(v);
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

/// Clarabel's solution of the sparse form.
fn clarabel(qp: &SparseQp) -> (f64, Vec<f64>) {
    let (me, mi) = (qp.b_eq.len(), qp.b_in.len());
    let mut a = qp.a_eq.clone();
    a.extend(qp.a_in.iter().map(|&(r, c, v)| (r + me, c, v)));
    let mut b = qp.b_eq.clone();
    b.extend(&qp.b_in);
    let p = csc(qp.n, qp.n, qp.p_upper.clone());
    let a = csc(me + mi, qp.n, a);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .unwrap();
    let cones = [
        SupportedConeT::ZeroConeT(me),
        SupportedConeT::NonnegativeConeT(mi),
    ];
    let mut s = DefaultSolver::new(&p, &qp.q, &a, &b, &cones, settings).unwrap();
    s.solve();
    assert_eq!(s.solution.status, SolverStatus::Solved);
    (qp.objective(&s.solution.x), s.solution.x.clone())
}

/// A random stage QP of `stages` stages: double-integrator-like sparse dynamics, convex costs
/// with a dense coupling block, input bounds, state rows softened by shared slacks.
fn random_qp(rng: &mut Pcg64, stages: usize, nu: usize, nx: usize) -> StageQp {
    let mut qp = StageQp::default();
    for k in 0..stages {
        let (su, sx) = (
            if k + 1 < stages { nu } else { 0 },
            if k == 0 { 0 } else { nx },
        );
        let nx_next = if k + 1 < stages { nx } else { 0 };
        let mut s = Stage::new(su, sx, nx_next);
        let n = su + sx;
        // H = B'B + diag, B random sparse-ish.
        let b: Vec<Vec<f64>> = (0..n)
            .map(|_| {
                (0..n)
                    .map(|_| {
                        if rng.random::<f64>() < 0.3 {
                            rng.random_range(-1.0..1.0)
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        for i in 0..n {
            for j in 0..n {
                s.hessian[(i, j)] = (0..n).map(|l| b[l][i] * b[l][j]).sum::<f64>();
            }
            s.hessian[(i, i)] += if i < su { 0.1 } else { 0.01 };
            s.gradient[i] = rng.random_range(-2.0..2.0);
        }
        if nx_next > 0 {
            for r in 0..nx_next {
                // x_next[r] = x[r] + 0.1 x[(r+1) % nx] + input.
                if sx > 0 {
                    s.dynamics.push(Entry {
                        row: r,
                        col: su + r,
                        value: 1.0,
                    });
                    s.dynamics.push(Entry {
                        row: r,
                        col: su + (r + 1) % sx,
                        value: 0.1,
                    });
                }
                s.dynamics.push(Entry {
                    row: r,
                    col: r % su,
                    value: rng.random_range(0.2..1.0),
                });
                s.offset[r] = if k == 0 {
                    rng.random_range(-1.0..1.0)
                } else {
                    0.0
                };
            }
        }
        for i in 0..su {
            for sign in [1.0, -1.0] {
                s.rows.push(Row {
                    coefs: vec![(i, sign)],
                    bound: 0.5,
                    slack: None,
                });
            }
        }
        if sx > 0 {
            s.slacks.push(Slack {
                linear: 20.0,
                quadratic: 1e-6,
            });
            s.slacks.push(Slack {
                linear: 5.0,
                quadratic: 0.0,
            });
            for i in 0..sx {
                // Soft band on each state, two rows on the first slack, and a coupled row on
                // the second.
                for sign in [1.0, -1.0] {
                    s.rows.push(Row {
                        coefs: vec![(su + i, sign)],
                        bound: 0.8,
                        slack: Some(0),
                    });
                }
            }
            let coefs = (0..sx)
                .map(|i| (su + i, rng.random_range(-1.0..1.0)))
                .collect();
            s.rows.push(Row {
                coefs,
                bound: -0.2,
                slack: Some(1),
            });
        }
        qp.stages.push(s);
    }
    qp
}

#[test]
fn random_stage_qps_match_clarabel() {
    let mut rng = Pcg64::seed_from_u64(7);
    let mut worst = (0.0f64, 0.0f64);
    for case in 0..40 {
        let stages = 2 + case % 12;
        let (nu, nx) = (1 + case % 4, 2 + case % 5);
        let qp = random_qp(&mut rng, stages, nu, nx);
        let sparse = qp.to_sparse();
        let (f_ref, z_ref) = clarabel(&sparse);
        let mut solver = Solver::new(&qp, Settings::default()).unwrap();
        let summary = solver
            .solve(&qp)
            .unwrap_or_else(|e| panic!("case {case}: {e}"));
        let z = solver.stacked_solution();
        let f = sparse.objective(&z);
        assert!(
            (f - summary.objective).abs() <= 1e-9 * (1.0 + f.abs()),
            "case {case}"
        );
        let rel = (f - f_ref).abs() / (1.0 + f_ref.abs());
        let du = (0..nu).map(|i| (z[i] - z_ref[i]).abs()).fold(0.0, f64::max);
        worst = (worst.0.max(rel), worst.1.max(du));
        assert!(
            rel <= 1e-6,
            "case {case}: objective {f} vs clarabel {f_ref}"
        );
        assert!(du <= 1e-5, "case {case}: first input differs by {du}");
        // A second solve of the same problem from the same solver gives the same answer.
        solver.solve(&qp).unwrap();
        assert_eq!(solver.stacked_solution(), z, "case {case}");
    }
    eprintln!(
        "worst objective {:.1e}, first input {:.1e}",
        worst.0, worst.1
    );
}

#[test]
fn warm_starts_along_a_drifting_problem_match_clarabel_in_fewer_iterations() {
    // A controller's sequence: the same problem with its gradients and start drifting a little
    // each cycle. Every warm answer meets clarabel's as a cold one does, in fewer iterations.
    let mut rng = Pcg64::seed_from_u64(11);
    let mut qp = random_qp(&mut rng, 12, 3, 5);
    let mut warm = Solver::new(&qp, Settings::default()).unwrap();
    let mut cold = Solver::new(&qp, Settings::default()).unwrap();
    let (mut warm_iterations, mut cold_iterations) = (0, 0);
    for cycle in 0..30 {
        for s in &mut qp.stages {
            for g in s.gradient.iter_mut() {
                *g += rng.random_range(-0.05..0.05);
            }
        }
        qp.stages[0].offset[0] += 0.02;
        let sparse = qp.to_sparse();
        let (f_ref, z_ref) = clarabel(&sparse);
        let w = warm.solve_warm(&qp).unwrap();
        let c = cold.solve(&qp).unwrap();
        assert_eq!(w.warm, cycle > 0, "cycle {cycle}");
        assert!(!c.warm);
        let z = warm.stacked_solution();
        let rel = (sparse.objective(&z) - f_ref).abs() / (1.0 + f_ref.abs());
        let du = (0..3).map(|i| (z[i] - z_ref[i]).abs()).fold(0.0, f64::max);
        assert!(rel <= 1e-6, "cycle {cycle}: objective off by {rel:.1e}");
        assert!(du <= 1e-5, "cycle {cycle}: first input off by {du:.1e}");
        if cycle > 0 {
            warm_iterations += w.iterations;
            cold_iterations += c.iterations;
        }
    }
    eprintln!("warm {warm_iterations} iterations, cold {cold_iterations}");
    assert!(
        warm_iterations * 4 <= cold_iterations * 3,
        "warm {warm_iterations} vs cold {cold_iterations}"
    );
}

#[test]
fn a_failed_warm_start_falls_back_to_a_cold_one() {
    // With the iteration limit at what a cold start of `other` needs, a warm start from a far
    // problem's solution runs out, and the cold start behind it answers: clarabel's answer, the
    // iterations of both attempts counted.
    let mut rng = Pcg64::seed_from_u64(5);
    let qp = random_qp(&mut rng, 8, 2, 4);
    let mut other = qp.clone();
    for s in &mut other.stages {
        for g in s.gradient.iter_mut() {
            *g = -40.0 * *g + 3.0;
        }
    }
    let needed = Solver::new(&other, Settings::default())
        .unwrap()
        .solve(&other)
        .unwrap()
        .iterations;
    let limited = Settings {
        max_iterations: needed,
        ..Settings::default()
    };
    let mut solver = Solver::new(&qp, limited).unwrap();
    solver.solve(&qp).unwrap();
    let summary = solver.solve_warm(&other).unwrap();
    eprintln!(
        "cold needs {needed}; warm answered {} in {}",
        summary.warm, summary.iterations
    );
    assert!(
        !summary.warm,
        "the warm start answered in {}",
        summary.iterations
    );
    assert_eq!(summary.iterations, 2 * needed);
    let sparse = other.to_sparse();
    let (f_ref, _) = clarabel(&sparse);
    let f = sparse.objective(&solver.stacked_solution());
    assert!(
        (f - f_ref).abs() <= 1e-6 * (1.0 + f_ref.abs()),
        "{f} vs {f_ref}"
    );
    // After a failed solve there is no last solution: a warm solve starts cold.
    let mut failing = Solver::new(
        &qp,
        Settings {
            max_iterations: 1,
            ..Settings::default()
        },
    )
    .unwrap();
    assert!(failing.solve(&qp).is_err());
    assert!(matches!(
        failing.solve_warm(&qp),
        Err(SolveError::MaxIterations { iterations: 1, .. })
    ));
}

#[test]
fn a_problem_of_another_shape_is_refused() {
    let mut rng = Pcg64::seed_from_u64(1);
    let qp = random_qp(&mut rng, 5, 2, 3);
    let other = random_qp(&mut rng, 6, 2, 3);
    let mut solver = Solver::new(&qp, Settings::default()).unwrap();
    assert!(matches!(solver.solve(&other), Err(SolveError::Mismatch(_))));
    let mut bad = qp.clone();
    bad.stages[1].rows[0].coefs[0].0 = 99;
    assert!(matches!(solver.solve(&bad), Err(SolveError::Shape(_))));
    let bad_settings = Settings {
        tolerance: 0.0,
        ..Settings::default()
    };
    assert!(matches!(
        Solver::new(&qp, bad_settings),
        Err(SolveError::Settings(_))
    ));
}

#[test]
fn an_infeasible_hard_problem_ends_in_an_error_not_an_answer() {
    // u <= -1 and u >= 1 on a single stage.
    let mut s = Stage::new(1, 0, 0);
    s.hessian[(0, 0)] = 1.0;
    s.rows.push(Row {
        coefs: vec![(0, 1.0)],
        bound: -1.0,
        slack: None,
    });
    s.rows.push(Row {
        coefs: vec![(0, -1.0)],
        bound: -1.0,
        slack: None,
    });
    let qp = StageQp { stages: vec![s] };
    let mut solver = Solver::new(&qp, Settings::default()).unwrap();
    let e = solver.solve(&qp).unwrap_err();
    assert!(
        matches!(
            e,
            SolveError::MaxIterations { .. } | SolveError::NotFinite(_)
        ),
        "{e}"
    );
}
