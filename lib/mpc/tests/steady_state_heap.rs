//! The MPC's steady-state cycle makes no system-heap call: a counting global allocator watches
//! cycles after a warm-up, on the shipped triangle (centralized) and on it decentralized; a
//! failure names each call site (the first frame in this workspace or clarabel) with its count.
//! With clarabel as the solver, the one call left is clarabel's own (its timers).

use mpc::{AltitudeLoopModel, FormationMpc, MpcOutput};
use shared::VehicleState;
use shared::scenario::{MpcMode, QpSolver, Scenario};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

struct Counting;

static ARMED: AtomicBool = AtomicBool::new(false);
static SITES: Mutex<BTreeMap<String, usize>> = Mutex::new(BTreeMap::new());

thread_local! {
    static INSIDE: Cell<bool> = const { Cell::new(false) };
}

/// Records the allocation's call site while armed (the capture's own allocations pass through).
fn note() {
    if !ARMED.load(Ordering::Relaxed) || INSIDE.with(Cell::get) {
        return;
    }
    INSIDE.with(|i| i.set(true));
    let bt = std::backtrace::Backtrace::force_capture().to_string();
    let site = bt
        .lines()
        .map(str::trim)
        .filter(|l| !l.starts_with("at "))
        .find(|l| {
            ["mpc::", "stage_qp::", "shared::", "clarabel::"]
                .iter()
                .any(|c| l.contains(c))
                && !l.contains("steady_state_heap")
        })
        .unwrap_or("(outside the workspace)")
        .to_string();
    *SITES.lock().unwrap().entry(site).or_default() += 1;
    INSIDE.with(|i| i.set(false));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn triangle(mode: MpcMode, solver: QpSolver) -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/triangle.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let mut s = Scenario::from_toml_str(&text, path).unwrap();
    s.mpc.mode = mode;
    s.mpc.qp_solver = solver;
    s
}

/// Every aircraft where its plan puts it at `t` (at its start before the first plan).
fn states_along_plans(mpc: &FormationMpc, scenario: &Scenario, t: f64) -> Vec<VehicleState> {
    scenario
        .vehicles
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let (s, c) = v.course_rad.sin_cos();
            let (p, vel) = match &mpc.plans()[i] {
                Some(plan) => (plan.position_at(t), plan.velocity_at(t)),
                None => (
                    v.position_ned_m,
                    nalgebra::Vector3::new(c, s, 0.0) * v.airspeed_mps,
                ),
            };
            let ground = vel.xy().norm();
            VehicleState {
                time_s: t,
                position_ned_m: p,
                velocity_ned_mps: vel,
                roll_rad: 0.0,
                pitch_rad: 0.05,
                yaw_rad: vel.y.atan2(vel.x),
                omega_body_rps: nalgebra::Vector3::zeros(),
                airspeed_mps: vel.norm(),
                alpha_rad: 0.05,
                beta_rad: 0.0,
                course_rad: vel.y.atan2(vel.x),
                flight_path_rad: (-vel.z).atan2(ground),
                ground_speed_mps: ground,
            }
        })
        .collect()
}

/// Heap calls of `cycles` MPC cycles after `warm_up` cycles, by call site.
fn steady_state_sites(
    mode: MpcMode,
    solver: QpSolver,
    warm_up: usize,
    cycles: usize,
) -> BTreeMap<String, usize> {
    let scenario = triangle(mode, solver);
    let altitude_loop = AltitudeLoopModel {
        natural_frequency_rps: 0.75,
        damping: 1.0,
        band_m: 1.3,
    };
    let mut mpc = FormationMpc::new(&scenario, altitude_loop).unwrap();
    let mut out = MpcOutput::default();
    let period = scenario.rates.mpc_period_s;
    let mut states = Vec::new();
    for c in 0..warm_up + cycles {
        let t = c as f64 * period;
        // The states are made outside the watched call (they are the process's samples).
        states.clone_from(&states_along_plans(&mpc, &scenario, t));
        ARMED.store(c >= warm_up, Ordering::SeqCst);
        mpc.step_into(t, &states, &mut out).unwrap();
        ARMED.store(false, Ordering::SeqCst);
        assert!(out.solves.iter().all(|s| s.solved), "cycle {c}: {out:?}");
    }
    std::mem::take(&mut *SITES.lock().unwrap())
}

// One test: the allocator and its tally are process-wide.
#[test]
fn an_mpc_cycle_calls_the_heap_nowhere_in_its_steady_state() {
    for mode in [MpcMode::Centralized, MpcMode::Decentralized] {
        let sites = steady_state_sites(mode, QpSolver::Riccati, 5, 20);
        assert!(sites.is_empty(), "{mode:?}: heap calls by site: {sites:#?}");
    }
    // Clarabel: one call per solve, in its timers (each solve clears the sub-timers of its
    // "solve" timer, so the "IP iteration" timer's map is made again).
    let sites = steady_state_sites(MpcMode::Centralized, QpSolver::Clarabel, 5, 20);
    assert_eq!(sites.values().sum::<usize>(), 20, "{sites:#?}");
    assert!(
        sites.keys().all(|s| s.contains("clarabel::timers")),
        "{sites:#?}"
    );
}
