//! The control step and the physics step allocate nothing: a counting global allocator watches
//! 10 s of closed-loop flight after a warm-up.

use aircraft_model::{TrimRequest, trim};
use autopilot::{Autopilot, DesignParams};
use plant::{Aircraft, WindModel};
use plant::{DrydenGust, DrydenParams};
use shared::{AircraftParams, GuidanceCommand};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn autopilot_and_plant_steps_do_not_allocate() {
    let params = AircraftParams::aerosonde();
    let t = trim(&params, &TrimRequest::level(25.0)).unwrap();
    let gust = DrydenGust::new(&DrydenParams::LIGHT, 25.0, 0.001, 1).unwrap();
    let wind = WindModel::new(nalgebra::Vector3::new(2.0, -1.0, 0.0), gust).unwrap();
    let mut plant = Aircraft::new(params.clone(), t.state, t.command, wind, 0.001).unwrap();
    let mut autopilot = Autopilot::new(&params, &DesignParams::default(), 0.005).unwrap();
    let cmd = GuidanceCommand {
        climb_rate_mps: Some(1.0),
        roll_feedforward_rad: Some(0.1),
        ..GuidanceCommand::hold(27.0, 0.5, 110.0)
    };
    let mut fly = |periods: usize| {
        for _ in 0..periods {
            let state = plant.vehicle_state();
            let out = autopilot.step(&cmd, &state).unwrap();
            plant.set_command(&out).unwrap();
            for _ in 0..5 {
                plant.step().unwrap();
            }
        }
    };
    fly(200);
    COUNTING.store(true, Ordering::SeqCst);
    fly(2_000);
    COUNTING.store(false, Ordering::SeqCst);
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0);
}
