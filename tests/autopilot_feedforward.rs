//! The optional feed-forward terms of the guidance interface do what the MPC will rely on them
//! for: a planner that knows its own climb rate and bank tracks a moving reference more closely.

use formation::demo::{START_AIRSPEED_MPS, START_ALTITUDE_M, trimmed_loop};
use plant::DrydenParams;
use shared::GuidanceCommand;

const CLIMB_RATE_MPS: f64 = 2.0;
const RAMP_START_S: f64 = 1.0;
const RAMP_END_S: f64 = 16.0;

/// RMS altitude error from the start of the ramp to its end while the altitude command climbs
/// at 2 m/s.
fn climb_ramp_rms_error_m(with_feedforward: bool) -> f64 {
    let mut lp = trimmed_loop(&DrydenParams::NONE).unwrap();
    let reference = |t: f64| {
        START_ALTITUDE_M + CLIMB_RATE_MPS * (t.clamp(RAMP_START_S, RAMP_END_S) - RAMP_START_S)
    };
    let samples = lp
        .fly(RAMP_END_S, |t| {
            let climbing = (RAMP_START_S..RAMP_END_S).contains(&t);
            GuidanceCommand {
                climb_rate_mps: (with_feedforward && climbing).then_some(CLIMB_RATE_MPS),
                ..GuidanceCommand::hold(START_AIRSPEED_MPS, 0.0, reference(t))
            }
        })
        .unwrap();
    let errors: Vec<f64> = samples
        .iter()
        .filter(|s| s.state.time_s >= RAMP_START_S)
        .map(|s| s.state.altitude_m() - reference(s.state.time_s))
        .collect();
    (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt()
}

/// The ramp starts with a step in climb rate, which no causal loop follows without a transient;
/// the PI altitude loop alone follows a ramp with no steady error. What the feed-forward buys is a
/// smaller transient: measured 0.174 m RMS with it against 0.306 m without.
#[test]
fn climb_rate_feedforward_cuts_the_altitude_error_on_a_ramp_by_a_third() {
    let without = climb_ramp_rms_error_m(false);
    let with = climb_ramp_rms_error_m(true);
    println!("climb ramp RMS altitude error: with {with:.4} m, without {without:.4} m");
    assert!(
        with < (2.0 / 3.0) * without,
        "with {with} m, without {without} m"
    );
}

const TURN_RADIUS_M: f64 = 200.0;

/// RMS course error from the start of the turn to t = 30 s while the course command turns at
/// Va / R.
fn steady_turn_rms_course_error_rad(with_feedforward: bool) -> f64 {
    let mut lp = trimmed_loop(&DrydenParams::NONE).unwrap();
    let rate = START_AIRSPEED_MPS / TURN_RADIUS_M;
    let bank = (START_AIRSPEED_MPS * START_AIRSPEED_MPS / (9.81 * TURN_RADIUS_M)).atan();
    let reference = |t: f64| rate * (t - 1.0).max(0.0);
    let samples = lp
        .fly(30.0, |t| GuidanceCommand {
            roll_feedforward_rad: (with_feedforward && t >= 1.0).then_some(bank),
            ..GuidanceCommand::hold(START_AIRSPEED_MPS, reference(t), START_ALTITUDE_M)
        })
        .unwrap();
    let errors: Vec<f64> = samples
        .iter()
        .filter(|s| s.state.time_s >= 1.0)
        .map(|s| autopilot::wrap_angle(s.state.course_rad - reference(s.state.time_s)))
        .collect();
    (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt()
}

#[test]
fn roll_feedforward_halves_the_course_lag_in_a_steady_turn() {
    let without = steady_turn_rms_course_error_rad(false);
    let with = steady_turn_rms_course_error_rad(true);
    println!("steady turn RMS course error: with {with:.5} rad, without {without:.5} rad");
    assert!(
        with < 0.5 * without,
        "with {with} rad, without {without} rad"
    );
}
