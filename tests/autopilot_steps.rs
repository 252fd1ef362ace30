//! The autopilot's closed-loop promises: the Aerosonde under the autopilot at 200 Hz (physics
//! 1 ms), from trim at 25 m/s, flown in process on simulated time.

use formation::demo::{Experiment, Run, STEP_TIME_S, fly};
use shared::AircraftParams;

fn figures(e: Experiment) -> (Run, formation::demo::RunFigures) {
    let run = fly(e).expect("demo run");
    let f = run.figures();
    (run, f)
}

fn assert_finite_and_within_limits(run: &Run) {
    let limits = AircraftParams::aerosonde().limits;
    assert_eq!(run.refused_commands, 0, "the plant refused commands");
    for s in &run.samples {
        assert!(
            s.state.is_finite(),
            "non-finite state at {}",
            s.state.time_s
        );
        assert!(
            s.actuators.is_finite(),
            "non-finite command at {}",
            s.state.time_s
        );
        // What the plant applied, and what the autopilot asked: the autopilot saturates its own
        // outputs, so the plant's saturation never has to act.
        for c in [&s.applied, &s.actuators] {
            assert!(c.elevator_rad.abs() <= limits.elevator_max_rad);
            assert!(c.aileron_rad.abs() <= limits.aileron_max_rad);
            assert!(c.rudder_rad.abs() <= limits.rudder_max_rad);
            assert!((0.0..=1.0).contains(&c.throttle));
        }
        assert_eq!(s.applied, s.actuators);
    }
}

#[test]
fn course_step_settles_within_2_deg_in_15_s_and_bank_stays_under_31_deg() {
    let (run, f) = figures(Experiment::CourseStep);
    let step = f.step.unwrap();
    let settle = step.settling_time_s.expect("course never settled");
    assert!(settle <= 15.0, "settled in {settle} s");
    assert!(step.final_error <= 2.0);
    assert!(
        f.max_abs_bank_deg <= 31.0,
        "bank reached {} deg",
        f.max_abs_bank_deg
    );
    // It really turned: the course reached 90 deg from 0.
    let last = run.samples.last().unwrap().state.course_rad.to_degrees();
    assert!((last - 90.0).abs() <= 2.0, "final course {last}");
    assert_finite_and_within_limits(&run);
}

#[test]
fn altitude_step_settles_within_1_m_in_10_s_with_overshoot_at_most_20_percent() {
    let (run, f) = figures(Experiment::AltitudeStep);
    let step = f.step.unwrap();
    let settle = step.settling_time_s.expect("altitude never settled");
    assert!(settle <= 10.0, "settled in {settle} s");
    assert!(
        step.overshoot_pct <= 20.0,
        "overshoot {} %",
        step.overshoot_pct
    );
    let last = run.samples.last().unwrap().state.altitude_m();
    assert!((last - 120.0).abs() <= 1.0, "final altitude {last}");
    assert_finite_and_within_limits(&run);
}

#[test]
fn airspeed_step_settles_within_half_mps_in_8_s_with_throttle_in_range() {
    let (run, f) = figures(Experiment::AirspeedStep);
    let step = f.step.unwrap();
    let settle = step.settling_time_s.expect("airspeed never settled");
    assert!(settle <= 8.0, "settled in {settle} s");
    assert!(f.throttle_range.0 >= 0.0 && f.throttle_range.1 <= 1.0);
    let last = run.samples.last().unwrap().state.airspeed_mps;
    assert!((last - 30.0).abs() <= 0.5, "final airspeed {last}");
    assert_finite_and_within_limits(&run);
}

#[test]
fn sixty_seconds_level_in_light_turbulence_hold_altitude_5_m_and_course_5_deg() {
    let (run, f) = figures(Experiment::LightTurbulence);
    assert!(
        f.max_altitude_deviation_m <= 5.0,
        "altitude off by {} m",
        f.max_altitude_deviation_m
    );
    assert!(
        f.max_course_deviation_deg <= 5.0,
        "course off by {} deg",
        f.max_course_deviation_deg
    );
    // The gusts were really there: the airspeed moved while the ground track held.
    let va: Vec<f64> = run.samples.iter().map(|s| s.state.airspeed_mps).collect();
    let spread =
        va.iter().cloned().fold(f64::MIN, f64::max) - va.iter().cloned().fold(f64::MAX, f64::min);
    assert!(
        spread > 1.0,
        "airspeed spread only {spread} m/s: no turbulence?"
    );
    assert_eq!(run.samples.len(), 12_000, "60 s at 200 Hz");
    assert_finite_and_within_limits(&run);
}

#[test]
fn trim_is_steady_before_the_step() {
    // The first second is flown at trim with the trim command: nothing may move.
    let run = fly(Experiment::AltitudeStep).unwrap();
    let start = run.samples[0].state;
    for s in run.samples.iter().filter(|s| s.state.time_s < STEP_TIME_S) {
        let h = s.state.altitude_m();
        assert!((h - 100.0).abs() < 1e-6, "altitude {h}");
        assert!((s.state.airspeed_mps - 25.0).abs() < 1e-6);
        assert!((s.state.pitch_rad - start.pitch_rad).abs() < 1e-6);
        // The straight trim banks 0.01 deg against the propeller torque, which turns the track
        // 8e-6 rad off north; the course loop takes that out with a bank change well under 1e-4.
        assert!((s.state.roll_rad - start.roll_rad).abs() < 1e-4);
        assert!(s.state.course_rad.abs() <= start.course_rad.abs() + 1e-9);
    }
}

#[test]
fn runs_are_deterministic() {
    let a = fly(Experiment::LightTurbulence).unwrap();
    let b = fly(Experiment::LightTurbulence).unwrap();
    assert_eq!(a.samples, b.samples);
}
