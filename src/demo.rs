//! The autopilot's flight demo: one Aerosonde under the autopilot, started at trim at 25 m/s,
//! flown through a course step, an altitude step, an airspeed step and a minute of light
//! turbulence. The tests assert on these same runs; `cargo run --release` prints their figures.

use crate::closed_loop::{ClosedLoop, LoopError, LoopRates, LoopSample};
use crate::step_response::{StepFigures, measure};
use aircraft_model::TrimError;
use aircraft_model::trim::{TrimRequest, trim};
use autopilot::{DesignParams, wrap_angle};
use nalgebra::Vector3;
use plant::wind::WindError;
use plant::{DrydenGust, DrydenParams, WindModel};
use shared::{AircraftParams, GuidanceCommand};
use thiserror::Error;

/// Airspeed of the starting trim (m/s).
pub const START_AIRSPEED_MPS: f64 = 25.0;
/// Altitude of the start (m).
pub const START_ALTITUDE_M: f64 = 100.0;
/// When each step is commanded (s): a second of steady trim first.
pub const STEP_TIME_S: f64 = 1.0;
/// How long each step run lasts after the step (s): long enough to see it stay settled.
pub const AFTER_STEP_S: f64 = 30.0;
/// Length of the turbulence run (s).
pub const TURBULENCE_S: f64 = 60.0;
/// Seed of the turbulence run's gusts.
pub const TURBULENCE_SEED: u64 = 2026;

/// Why the demo could not fly.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DemoError {
    /// No trim at the start condition.
    #[error("start trim: {0}")]
    Trim(#[from] TrimError),
    /// The loop could not be built.
    #[error(transparent)]
    Loop(#[from] LoopError),
    /// The wind model could not be built.
    #[error("wind: {0}")]
    Wind(#[from] WindError),
}

/// Which quantity a run steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Experiment {
    /// Course 0 -> 90 deg.
    CourseStep,
    /// Altitude +20 m.
    AltitudeStep,
    /// Airspeed 25 -> 30 m/s.
    AirspeedStep,
    /// 60 s straight and level in light Dryden turbulence.
    LightTurbulence,
}

impl Experiment {
    /// All four, in the order the demo flies them.
    pub const ALL: [Experiment; 4] = [
        Experiment::CourseStep,
        Experiment::AltitudeStep,
        Experiment::AirspeedStep,
        Experiment::LightTurbulence,
    ];

    /// A short name.
    pub fn name(self) -> &'static str {
        match self {
            Experiment::CourseStep => "course 0 -> 90 deg",
            Experiment::AltitudeStep => "altitude +20 m",
            Experiment::AirspeedStep => "airspeed 25 -> 30 m/s",
            Experiment::LightTurbulence => "60 s level, light turbulence",
        }
    }

    fn command(self, t: f64) -> GuidanceCommand {
        let hold = GuidanceCommand::hold(START_AIRSPEED_MPS, 0.0, START_ALTITUDE_M);
        if t < STEP_TIME_S {
            return hold;
        }
        match self {
            Experiment::CourseStep => GuidanceCommand {
                course_rad: 90f64.to_radians(),
                ..hold
            },
            Experiment::AltitudeStep => GuidanceCommand {
                altitude_m: START_ALTITUDE_M + 20.0,
                ..hold
            },
            Experiment::AirspeedStep => GuidanceCommand {
                airspeed_mps: 30.0,
                ..hold
            },
            Experiment::LightTurbulence => hold,
        }
    }
}

/// One flown experiment.
#[derive(Debug, Clone)]
pub struct Run {
    /// What was flown.
    pub experiment: Experiment,
    /// One sample per autopilot period.
    pub samples: Vec<LoopSample>,
    /// Actuator commands the plant refused as non-finite.
    pub refused_commands: u64,
}

/// The Aerosonde with the default autopilot design, at trim at 25 m/s and 100 m heading north,
/// in still air plus Dryden gusts of `gusts` (seed [`TURBULENCE_SEED`]).
pub fn trimmed_loop(gusts: &DrydenParams) -> Result<ClosedLoop, DemoError> {
    let params = AircraftParams::aerosonde();
    let rates = LoopRates::default();
    let t = trim(&params, &TrimRequest::level(START_AIRSPEED_MPS))?;
    let mut initial = t.state;
    initial.position_ned_m = Vector3::new(0.0, 0.0, -START_ALTITUDE_M);
    let wind = WindModel::new(
        Vector3::zeros(),
        DrydenGust::new(
            gusts,
            START_AIRSPEED_MPS,
            rates.physics_step_s,
            TURBULENCE_SEED,
        )?,
    )?;
    Ok(ClosedLoop::new(
        &params,
        &DesignParams::default(),
        initial,
        t.command,
        wind,
        rates,
    )?)
}

/// Flies `experiment` with the Aerosonde and the default design.
pub fn fly(experiment: Experiment) -> Result<Run, DemoError> {
    let gusts = match experiment {
        Experiment::LightTurbulence => DrydenParams::LIGHT,
        _ => DrydenParams::NONE,
    };
    let mut lp = trimmed_loop(&gusts)?;
    let duration = match experiment {
        Experiment::LightTurbulence => TURBULENCE_S,
        _ => STEP_TIME_S + AFTER_STEP_S,
    };
    let samples = lp.fly(duration, |time| experiment.command(time))?;
    Ok(Run {
        experiment,
        samples,
        refused_commands: lp.refused_commands(),
    })
}

/// Figures of a run, and the limits it kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunFigures {
    /// Step figures of the stepped quantity (deg for course, m, m/s); `None` for the turbulence run.
    pub step: Option<StepFigures>,
    /// Largest |bank| (deg).
    pub max_abs_bank_deg: f64,
    /// Largest |altitude - 100 m| (m) after the step, for the runs that should hold it.
    pub max_altitude_deviation_m: f64,
    /// Largest |course error| (deg).
    pub max_course_deviation_deg: f64,
    /// Throttle range commanded.
    pub throttle_range: (f64, f64),
    /// Largest |elevator|, |aileron|, |rudder| the plant applied (deg).
    pub max_surface_deg: [f64; 3],
    /// Time the autopilot's elevator, aileron, rudder and throttle commands spent at a limit (s).
    pub saturated_s: [f64; 4],
    /// Every state and command sample finite.
    pub all_finite: bool,
}

impl Run {
    fn saturated_s(&self) -> [f64; 4] {
        let limits = AircraftParams::aerosonde().limits;
        let period = crate::closed_loop::LoopRates::default().control_period_s();
        let at = |v: f64, max: f64| v.abs() >= max;
        let mut out = [0.0; 4];
        for s in &self.samples {
            let a = &s.actuators;
            let hits = [
                at(a.elevator_rad, limits.elevator_max_rad),
                at(a.aileron_rad, limits.aileron_max_rad),
                at(a.rudder_rad, limits.rudder_max_rad),
                a.throttle <= 0.0 || a.throttle >= 1.0,
            ];
            for (t, hit) in out.iter_mut().zip(hits) {
                if hit {
                    *t += period;
                }
            }
        }
        out
    }

    /// `(t, y)` pairs of one quantity.
    pub fn series(&self, f: impl Fn(&LoopSample) -> f64) -> Vec<(f64, f64)> {
        self.samples
            .iter()
            .map(|s| (s.state.time_s, f(s)))
            .collect()
    }

    /// Measures the run.
    pub fn figures(&self) -> RunFigures {
        let identity = |d: f64| d;
        let step = match self.experiment {
            Experiment::CourseStep => Some(measure(
                &self.series(|s| s.state.course_rad.to_degrees()),
                STEP_TIME_S,
                0.0,
                90.0,
                2.0,
                |d: f64| wrap_angle(d.to_radians()).to_degrees(),
            )),
            Experiment::AltitudeStep => Some(measure(
                &self.series(|s| s.state.altitude_m()),
                STEP_TIME_S,
                START_ALTITUDE_M,
                START_ALTITUDE_M + 20.0,
                1.0,
                identity,
            )),
            Experiment::AirspeedStep => Some(measure(
                &self.series(|s| s.state.airspeed_mps),
                STEP_TIME_S,
                START_AIRSPEED_MPS,
                30.0,
                0.5,
                identity,
            )),
            Experiment::LightTurbulence => None,
        };
        let fold_max =
            |f: &dyn Fn(&LoopSample) -> f64| self.samples.iter().map(f).fold(0.0, f64::max);
        let holds_altitude = !matches!(self.experiment, Experiment::AltitudeStep);
        let holds_course = !matches!(self.experiment, Experiment::CourseStep);
        RunFigures {
            step,
            max_abs_bank_deg: fold_max(&|s| s.state.roll_rad.abs().to_degrees()),
            max_altitude_deviation_m: if holds_altitude {
                fold_max(&|s| (s.state.altitude_m() - START_ALTITUDE_M).abs())
            } else {
                f64::NAN
            },
            max_course_deviation_deg: if holds_course {
                fold_max(&|s| wrap_angle(s.state.course_rad).abs().to_degrees())
            } else {
                f64::NAN
            },
            throttle_range: self
                .samples
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                    (lo.min(s.actuators.throttle), hi.max(s.actuators.throttle))
                }),
            max_surface_deg: [
                fold_max(&|s| s.applied.elevator_rad.abs().to_degrees()),
                fold_max(&|s| s.applied.aileron_rad.abs().to_degrees()),
                fold_max(&|s| s.applied.rudder_rad.abs().to_degrees()),
            ],
            saturated_s: self.saturated_s(),
            all_finite: self
                .samples
                .iter()
                .all(|s| s.state.is_finite() && s.actuators.is_finite() && s.applied.is_finite()),
        }
    }
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "never".to_string(), |v| format!("{v:.2} {unit}"))
}

/// One of the autopilot's promises checked against a run: what was promised, what was measured,
/// whether it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    /// The promise.
    pub promise: String,
    /// The measurement.
    pub measured: String,
    /// Whether the measurement keeps the promise.
    pub holds: bool,
}

fn check(promise: &str, measured: String, holds: bool) -> Check {
    Check {
        promise: promise.to_string(),
        measured,
        holds,
    }
}

impl Run {
    /// The autopilot's promises that this run speaks to.
    pub fn checks(&self) -> Vec<Check> {
        let f = self.figures();
        let settle = f.step.and_then(|s| s.settling_time_s);
        let within = |limit: f64| settle.is_some_and(|t| t <= limit);
        let mut out = match self.experiment {
            Experiment::CourseStep => vec![
                check(
                    "within 2 deg of 90 deg in <= 15 s",
                    opt(settle, "s"),
                    within(15.0),
                ),
                check(
                    "|bank| never above 31 deg",
                    format!("{:.2} deg", f.max_abs_bank_deg),
                    f.max_abs_bank_deg <= 31.0,
                ),
            ],
            Experiment::AltitudeStep => {
                let over = f.step.map_or(f64::NAN, |s| s.overshoot_pct);
                vec![
                    check(
                        "within 1 m of +20 m in <= 10 s",
                        opt(settle, "s"),
                        within(10.0),
                    ),
                    check("overshoot <= 20 %", format!("{over:.1} %"), over <= 20.0),
                ]
            }
            Experiment::AirspeedStep => vec![
                check(
                    "within 0.5 m/s of 30 m/s in <= 8 s",
                    opt(settle, "s"),
                    within(8.0),
                ),
                check(
                    "throttle stays in [0, 1]",
                    format!("{:.3}..{:.3}", f.throttle_range.0, f.throttle_range.1),
                    f.throttle_range.0 >= 0.0 && f.throttle_range.1 <= 1.0,
                ),
            ],
            Experiment::LightTurbulence => vec![
                check(
                    "altitude within +-5 m",
                    format!("{:.2} m", f.max_altitude_deviation_m),
                    f.max_altitude_deviation_m <= 5.0,
                ),
                check(
                    "course within +-5 deg",
                    format!("{:.2} deg", f.max_course_deviation_deg),
                    f.max_course_deviation_deg <= 5.0,
                ),
            ],
        };
        let limits = AircraftParams::aerosonde().limits;
        let surfaces_ok = f.max_surface_deg[0] <= limits.elevator_max_rad.to_degrees()
            && f.max_surface_deg[1] <= limits.aileron_max_rad.to_degrees()
            && f.max_surface_deg[2] <= limits.rudder_max_rad.to_degrees();
        out.push(check(
            "no NaN or infinity; surfaces within limits",
            format!(
                "finite: {}, max |de|,|da|,|dr| = {:.1}, {:.1}, {:.1} deg; at a limit for \
                 de {:.2} s, da {:.2} s, dr {:.2} s, throttle {:.2} s; {} commands refused",
                f.all_finite,
                f.max_surface_deg[0],
                f.max_surface_deg[1],
                f.max_surface_deg[2],
                f.saturated_s[0],
                f.saturated_s[1],
                f.saturated_s[2],
                f.saturated_s[3],
                self.refused_commands
            ),
            f.all_finite && surfaces_ok && self.refused_commands == 0,
        ));
        out
    }
}

/// The response table: rise time, overshoot, settling time of each step, and what the other
/// channels did meanwhile.
pub fn table(runs: &[Run]) -> String {
    let mut out = format!(
        "{:<30} {:>8} {:>10} {:>18} {:>11} {:>13} {:>16}\n",
        "experiment",
        "rise",
        "overshoot",
        "settling (band)",
        "max |bank|",
        "throttle",
        "other channels"
    );
    for run in runs {
        let f = run.figures();
        let (rise, over, settle) = match f.step {
            Some(s) => (
                opt(s.rise_time_s, "s"),
                format!("{:.1} %", s.overshoot_pct),
                format!("{} (+-{})", opt(s.settling_time_s, "s"), s.band),
            ),
            None => ("-".into(), "-".into(), "-".into()),
        };
        let other = match run.experiment {
            Experiment::CourseStep => format!("h {:.2} m", f.max_altitude_deviation_m),
            Experiment::AltitudeStep => format!("chi {:.2} deg", f.max_course_deviation_deg),
            Experiment::AirspeedStep | Experiment::LightTurbulence => format!(
                "h {:.2} m, chi {:.2} deg",
                f.max_altitude_deviation_m, f.max_course_deviation_deg
            ),
        };
        out.push_str(&format!(
            "{:<30} {:>8} {:>10} {:>18} {:>7.2} deg {:>13} {:>16}\n",
            run.experiment.name(),
            rise,
            over,
            settle,
            f.max_abs_bank_deg,
            format!("{:.3}..{:.3}", f.throttle_range.0, f.throttle_range.1),
            other,
        ));
    }
    out
}

/// The whole printed demo: the start trim, the designed gains, the response table and the checks.
pub fn report(runs: &[Run]) -> String {
    let params = AircraftParams::aerosonde();
    let mut out = String::new();
    if let Ok(t) = trim(&params, &TrimRequest::level(START_AIRSPEED_MPS)) {
        out.push_str(&format!(
            "Start trim: alpha {:.3} deg, theta {:.3} deg, elevator {:.3} deg, aileron {:.4} deg, \
             rudder {:.4} deg, throttle {:.4} (residual {:.1e})\n",
            t.alpha_rad.to_degrees(),
            t.euler.pitch_rad.to_degrees(),
            t.command.elevator_rad.to_degrees(),
            t.command.aileron_rad.to_degrees(),
            t.command.rudder_rad.to_degrees(),
            t.command.throttle,
            t.residual
        ));
    }
    if let Ok((g, _)) = autopilot::design(&params, &DesignParams::default()) {
        out.push_str(&format!(
            "Gains from the trim's transfer functions: roll kp {:.3} kd {:.4} | course kp {:.3} \
             ki {:.3} | yaw damper kr {:.4} (Dutch roll zeta {:.2})\n  pitch kp {:.3} kd {:.4} \
             (DC gain {:.3}) | altitude kp {:.4} ki {:.4} band +-{:.2} m | airspeed kp {:.4} ki {:.4}\n\n",
            g.roll_kp,
            g.roll_kd,
            g.course_kp,
            g.course_ki,
            g.yaw_damper_kr,
            g.dutch_roll_damping_achieved,
            g.pitch_kp,
            g.pitch_kd,
            g.pitch_dc_gain,
            g.altitude_kp,
            g.altitude_ki,
            g.altitude_band_m,
            g.airspeed_kp,
            g.airspeed_ki
        ));
    }
    out.push_str(&table(runs));
    out.push_str("\nThe autopilot's promises, measured on these runs:\n");
    for run in runs {
        for c in run.checks() {
            out.push_str(&format!(
                "  [{}] {:<28} {:<44} {}\n",
                if c.holds { "ok" } else { "NOT MET" },
                run.experiment.name(),
                c.promise,
                c.measured
            ));
        }
    }
    out
}
