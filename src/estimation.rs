//! How far the navigation estimate was from the truth, and when it could not be trusted: the
//! report's `estimation`, from the recorded truth and estimate rows of a run with `[sensors]`.
//! Pure: rows in, figures out.

use serde::Serialize;
use shared::VehicleState;
use std::collections::BTreeMap;

/// The rms and the largest of one error.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ErrorFigure {
    /// Root mean square over every aircraft and every recorded tick.
    pub rms: f64,
    /// The largest.
    pub max: f64,
}

/// When one aircraft's estimate was untrustworthy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Untrusted {
    /// The aircraft.
    pub vehicle: usize,
    /// When the estimate first became untrustworthy (s).
    pub first_s: f64,
    /// How long it was untrustworthy in all (s).
    pub total_s: f64,
}

/// The estimation figures of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimationReport {
    /// Ticks compared (each with every aircraft's estimate and truth).
    pub ticks: u64,
    /// Position, the distance between estimate and truth (m).
    pub position_m: ErrorFigure,
    /// Altitude (m).
    pub altitude_m: ErrorFigure,
    /// Velocity, the norm of the difference (m/s).
    pub velocity_mps: ErrorFigure,
    /// Roll (deg).
    pub roll_deg: ErrorFigure,
    /// Pitch (deg).
    pub pitch_deg: ErrorFigure,
    /// Yaw (deg).
    pub yaw_deg: ErrorFigure,
    /// Airspeed (m/s).
    pub airspeed_mps: ErrorFigure,
    /// The aircraft whose estimate was untrustworthy at some time, with when.
    pub untrusted: Vec<Untrusted>,
}

#[derive(Debug, Clone, Copy, Default)]
struct Sum {
    squares: f64,
    max: f64,
}

impl Sum {
    fn add(&mut self, e: f64) {
        let e = e.abs();
        self.squares += e * e;
        self.max = self.max.max(e);
    }

    fn figure(&self, n: u64) -> ErrorFigure {
        ErrorFigure {
            rms: if n > 0 {
                (self.squares / n as f64).sqrt()
            } else {
                0.0
            },
            max: self.max,
        }
    }
}

fn angle_error(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

/// Ticks a truth row or an estimate may wait for its other half (a lost sample) before it is
/// let go: 2 s at 200 Hz.
const MATCH_WINDOW: u64 = 400;

/// The figures, accumulated tick by tick. A tick's truth row and its estimates may come apart
/// and in either order (the stack's recorder, a log read back): each waits here for the other.
#[derive(Debug, Clone)]
pub struct EstimationOnline {
    sample_period_s: f64,
    vehicles: usize,
    rows: u64,
    samples: u64,
    sums: [Sum; 7],
    untrusted: Vec<Option<(f64, u64)>>,
    truths: BTreeMap<u64, Vec<VehicleState>>,
    estimates: BTreeMap<u64, Vec<Option<(VehicleState, bool)>>>,
}

impl EstimationOnline {
    /// Nothing yet, for `vehicles` aircraft recorded every `sample_period_s`.
    pub fn new(vehicles: usize, sample_period_s: f64) -> Self {
        Self {
            sample_period_s,
            vehicles,
            rows: 0,
            samples: 0,
            sums: [Sum::default(); 7],
            untrusted: vec![None; vehicles],
            truths: BTreeMap::new(),
            estimates: BTreeMap::new(),
        }
    }

    /// Tick `tick`'s true states, every aircraft's.
    pub fn truth(&mut self, tick: u64, row: &[VehicleState]) {
        self.truths.insert(tick, row.to_vec());
        self.settle(tick);
    }

    /// Aircraft `vehicle`'s estimate of tick `tick`, and whether it was trusted.
    pub fn estimate(&mut self, tick: u64, vehicle: usize, state: VehicleState, trusted: bool) {
        if vehicle >= self.vehicles {
            return;
        }
        let n = self.vehicles;
        self.estimates.entry(tick).or_insert_with(|| vec![None; n])[vehicle] =
            Some((state, trusted));
        self.settle(tick);
    }

    /// Tick `tick` into the figures once its truth and all its estimates are in; what is far
    /// behind it will never be whole and is let go.
    fn settle(&mut self, tick: u64) {
        let whole = self
            .estimates
            .get(&tick)
            .is_some_and(|row| row.iter().all(Option::is_some));
        if whole && let Some(truth) = self.truths.remove(&tick) {
            let row = self.estimates.remove(&tick).unwrap_or_default();
            let (states, trusted): (Vec<VehicleState>, Vec<bool>) =
                row.into_iter().flatten().unzip();
            self.push(tick, &truth, &states, &trusted);
        }
        let horizon = tick.saturating_sub(MATCH_WINDOW);
        while self
            .truths
            .first_key_value()
            .is_some_and(|(&t, _)| t < horizon)
        {
            self.truths.pop_first();
        }
        while self
            .estimates
            .first_key_value()
            .is_some_and(|(&t, _)| t < horizon)
        {
            self.estimates.pop_first();
        }
    }

    /// Tick `tick`: every aircraft's truth, estimate, and whether the estimate was trusted.
    fn push(
        &mut self,
        tick: u64,
        truth: &[VehicleState],
        estimate: &[VehicleState],
        trusted: &[bool],
    ) {
        let t = tick as f64 * self.sample_period_s;
        self.rows += 1;
        for (i, (x, e)) in truth.iter().zip(estimate).enumerate() {
            self.samples += 1;
            let s = &mut self.sums;
            s[0].add((e.position_ned_m - x.position_ned_m).norm());
            s[1].add(e.altitude_m() - x.altitude_m());
            s[2].add((e.velocity_ned_mps - x.velocity_ned_mps).norm());
            s[3].add(angle_error(e.roll_rad, x.roll_rad).to_degrees());
            s[4].add(angle_error(e.pitch_rad, x.pitch_rad).to_degrees());
            s[5].add(angle_error(e.yaw_rad, x.yaw_rad).to_degrees());
            s[6].add(e.airspeed_mps - x.airspeed_mps);
            if !trusted.get(i).copied().unwrap_or(true)
                && let Some(slot) = self.untrusted.get_mut(i)
            {
                let (first, periods) = slot.get_or_insert((t, 0));
                *first = first.min(t);
                *periods += 1;
            }
        }
    }

    /// The figures so far.
    pub fn report(&self) -> EstimationReport {
        let f = |k: usize| self.sums[k].figure(self.samples);
        EstimationReport {
            ticks: self.rows,
            position_m: f(0),
            altitude_m: f(1),
            velocity_mps: f(2),
            roll_deg: f(3),
            pitch_deg: f(4),
            yaw_deg: f(5),
            airspeed_mps: f(6),
            untrusted: self
                .untrusted
                .iter()
                .enumerate()
                .filter_map(|(vehicle, u)| {
                    u.map(|(first_s, periods)| Untrusted {
                        vehicle,
                        first_s,
                        total_s: periods as f64 * self.sample_period_s,
                    })
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn state(north_m: f64, yaw_rad: f64) -> VehicleState {
        VehicleState {
            yaw_rad,
            ..VehicleState::straight_and_level(0.0, Vector3::new(north_m, 0.0, -100.0), 0.0, 25.0)
        }
    }

    #[test]
    fn truths_and_estimates_meet_by_tick_in_either_order() {
        let mut e = EstimationOnline::new(2, 0.005);
        e.estimate(0, 0, state(1.0, 0.0), true);
        e.truth(0, &[state(0.0, 0.0), state(0.0, 0.0)]);
        assert_eq!(
            e.report().ticks,
            0,
            "aircraft 1's estimate of tick 0 is still to come"
        );
        e.estimate(0, 1, state(0.0, 0.0), true);
        assert_eq!(e.report().ticks, 1);
        e.truth(1, &[state(0.0, 0.0), state(0.0, 0.0)]);
        e.estimate(1, 1, state(0.0, 0.0), true);
        e.estimate(1, 0, state(3.0, 0.0), false);
        let r = e.report();
        assert_eq!(r.ticks, 2);
        assert_eq!(r.position_m.max, 3.0);
        assert_eq!(r.untrusted.len(), 1);
        // A tick that never gets its other half is let go, not kept.
        e.truth(2, &[state(0.0, 0.0), state(0.0, 0.0)]);
        e.truth(2 + MATCH_WINDOW + 1, &[state(0.0, 0.0), state(0.0, 0.0)]);
        assert!(e.truths.len() == 1 && e.estimates.is_empty());
    }

    #[test]
    fn errors_are_rms_and_max_over_every_sample_and_spells_are_timed() {
        let mut e = EstimationOnline::new(2, 0.5);
        let pi = std::f64::consts::PI;
        // Aircraft 0 off by 3 m then 4 m; aircraft 1 exact, its yaw across the +-pi seam.
        e.push(
            0,
            &[state(0.0, pi - 0.01), state(0.0, pi - 0.01)],
            &[state(3.0, pi - 0.01), state(0.0, -pi + 0.01)],
            &[true, true],
        );
        e.push(
            1,
            &[state(0.0, 0.0), state(0.0, 0.0)],
            &[state(4.0, 0.0), state(0.0, 0.0)],
            &[true, false],
        );
        e.push(
            2,
            &[state(0.0, 0.0), state(0.0, 0.0)],
            &[state(0.0, 0.0), state(0.0, 0.0)],
            &[true, false],
        );
        let r = e.report();
        assert!((r.position_m.rms - (25.0f64 / 6.0).sqrt()).abs() < 1e-12);
        assert_eq!(r.position_m.max, 4.0);
        assert!((r.yaw_deg.max - 0.02f64.to_degrees()).abs() < 1e-9);
        assert_eq!(
            r.untrusted,
            vec![Untrusted {
                vehicle: 1,
                first_s: 0.5,
                total_s: 1.0
            }]
        );
    }
}
