//! After its first solve, a solver allocates nothing: cold or warm, the solve runs in the memory
//! it was built with. Counted by a global allocator, per thread (the test harness's own threads
//! allocate too).

use stage_qp::{Entry, Row, Settings, Slack, Solver, Stage, StageQp};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static CALLS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        CALLS.with(|c| c.set(c.get() + 1));
        // SAFETY: the caller's layout, passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: a block this allocator (the system's) handed out.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        CALLS.with(|c| c.set(c.get() + 1));
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn calls() -> u64 {
    CALLS.with(Cell::get)
}

/// A double integrator over 8 stages driven towards `target`, the input bounded, the position
/// softened into a band.
fn problem(target: f64) -> StageQp {
    let mut stages = Vec::new();
    for k in 0..8 {
        let (nu, nx) = (if k < 7 { 1 } else { 0 }, if k == 0 { 0 } else { 2 });
        let nx_next = if k < 7 { 2 } else { 0 };
        let mut s = Stage::new(nu, nx, nx_next);
        if nu > 0 {
            s.hessian[(0, 0)] = 0.1;
            s.rows.push(Row {
                coefs: vec![(0, 1.0)],
                bound: 1.0,
                slack: None,
            });
            s.rows.push(Row {
                coefs: vec![(0, -1.0)],
                bound: 1.0,
                slack: None,
            });
            s.dynamics.push(Entry {
                row: 1,
                col: 0,
                value: 0.1,
            });
        }
        if nx > 0 {
            s.hessian[(nu, nu)] = 1.0;
            s.gradient[nu] = -target;
            s.slacks.push(Slack {
                linear: 50.0,
                quadratic: 1e-6,
            });
            s.rows.push(Row {
                coefs: vec![(nu, 1.0)],
                bound: 0.8,
                slack: Some(0),
            });
            if nx_next > 0 {
                s.dynamics.extend([
                    Entry {
                        row: 0,
                        col: nu,
                        value: 1.0,
                    },
                    Entry {
                        row: 0,
                        col: nu + 1,
                        value: 0.1,
                    },
                    Entry {
                        row: 1,
                        col: nu + 1,
                        value: 1.0,
                    },
                ]);
            }
        }
        stages.push(s);
    }
    StageQp { stages }
}

#[test]
fn solves_after_the_first_allocate_nothing() {
    let qp = problem(1.0);
    let next = problem(1.1);
    let mut solver = Solver::new(&qp, Settings::default()).unwrap();
    solver.solve(&qp).unwrap();
    let before = calls();
    let cold = solver.solve(&next).unwrap();
    let warm = solver.solve_warm(&qp).unwrap();
    let again = solver.solve(&qp).unwrap();
    let after = calls();
    assert!(!cold.warm && warm.warm && !again.warm);
    assert_eq!(after - before, 0, "heap calls in three solves");
    // The warm and the cold start reach the same optimum.
    let rel = (warm.objective - again.objective).abs() / (1.0 + again.objective.abs());
    assert!(rel < 1e-8, "{} vs {}", warm.objective, again.objective);
}
