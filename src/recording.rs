//! A run's recording as it streams in: the flight metrics, the trajectory digest, the MPC's
//! tally and the rows the figures draw, each updated as a row of states or an MPC cycle
//! arrives, in memory that does not grow with the length of the run. The in-process run, the
//! stack's launcher and a log read back all fill one by the same rules; what needs every
//! sample of a flight afterwards reads the log on disk.

use crate::exchange_record::ExchangeRecord;
use crate::metrics::{Metrics, Online, Series};
use hdrhistogram::Histogram;
use mpc::SolveRecord;
use sha2::{Digest, Sha256};
use shared::VehicleState;
use shared::scenario::{MpcMode, Scenario};

/// Interval of the rows the figures draw, while a run is short enough (s).
pub const SERIES_STEP_S: f64 = 0.1;

/// Most rows the figures' series hold: past it every other row goes and the interval doubles
/// (4096 rows at 0.1 s: the first 409.6 s of a flight at full detail).
pub const SERIES_ROWS: usize = 4096;

/// One MPC cycle as run.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcCycle {
    /// Simulated time of the cycle (s).
    pub time_s: f64,
    /// The QP solves of the cycle.
    pub solves: Vec<SolveRecord>,
    /// Wall time of the whole cycle (s).
    pub compute_s: f64,
}

/// An empty histogram of wall times: 1 ns to 60 s at 3 significant digits.
pub fn vehicle_period_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("static histogram bounds are valid")
}

fn microseconds_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 600_000_000, 3).expect("static histogram bounds are valid")
}

/// The MPC's cycles and solves, counted as they come.
#[derive(Debug, Clone)]
pub struct MpcTally {
    period_ns: u64,
    /// Cycles.
    pub cycles: usize,
    /// QP solves.
    pub solves: usize,
    /// Solves that failed.
    pub failures: usize,
    /// Solved QPs that used their collision slack beyond [`mpc::controller::SLACK_USED_M`].
    pub slack_used: usize,
    /// The largest slack of those (m).
    pub slack_max_m: f64,
    /// Interior-point iterations of each solved QP.
    pub iterations: Histogram<u64>,
    /// Solver time of each solved QP (us).
    pub solve_us: Histogram<u64>,
    /// Wall time of each cycle (us).
    pub cycle_us: Histogram<u64>,
    /// Wall time of each cycle (ns), for the loop-time figure.
    pub cycle_ns: Histogram<u64>,
    /// Cycles slower than the MPC period.
    pub over_period: u64,
    /// (simulated time s, wall time ms) of the cycles the figure draws: every cycle until
    /// [`SERIES_ROWS`], then thinned like the series.
    pub compute_ms: Vec<(f64, f64)>,
    compute_stride: usize,
}

impl MpcTally {
    /// Nothing counted yet, for cycles of `mpc_period_s`.
    pub fn new(mpc_period_s: f64) -> Self {
        Self {
            period_ns: (mpc_period_s * 1e9).round() as u64,
            cycles: 0,
            solves: 0,
            failures: 0,
            slack_used: 0,
            slack_max_m: 0.0,
            iterations: Histogram::new(3).expect("static histogram precision is valid"),
            solve_us: microseconds_histogram(),
            cycle_us: microseconds_histogram(),
            cycle_ns: vehicle_period_histogram(),
            over_period: 0,
            compute_ms: {
                let mut v = Vec::with_capacity(SERIES_ROWS + 1);
                v.resize(SERIES_ROWS + 1, (0.0, 0.0));
                v.clear();
                v
            },
            compute_stride: 1,
        }
    }

    /// Counts cycle `c`.
    pub fn push(&mut self, c: &MpcCycle) {
        let _ = self
            .cycle_us
            .record((c.compute_s * 1e6).round().max(1.0) as u64);
        let ns = (c.compute_s * 1e9) as u64;
        let _ = self.cycle_ns.record(ns.max(1));
        self.over_period += u64::from(ns > self.period_ns);
        for s in &c.solves {
            self.solves += 1;
            if s.solved {
                let _ = self.iterations.record(u64::from(s.iterations));
                let _ = self
                    .solve_us
                    .record((s.solver_time_s * 1e6).round().max(1.0) as u64);
                if s.max_slack_m > mpc::controller::SLACK_USED_M {
                    self.slack_used += 1;
                    self.slack_max_m = self.slack_max_m.max(s.max_slack_m);
                }
            } else {
                self.failures += 1;
            }
        }
        if self.cycles.is_multiple_of(self.compute_stride) {
            self.compute_ms.push((c.time_s, c.compute_s * 1e3));
            if self.compute_ms.len() > SERIES_ROWS {
                let mut k = 0;
                self.compute_ms.retain(|_| {
                    k += 1;
                    k % 2 == 1
                });
                self.compute_stride *= 2;
            }
        }
        self.cycles += 1;
    }
}

/// Everything a run recorded, as it streams in: the input of the report and the figures.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Autopilot period (s): the recording's sample interval.
    pub sample_period_s: f64,
    scenario: Scenario,
    metrics: Online,
    digest: Sha256,
    last_row: Vec<VehicleState>,
    series: Series,
    series_stride: u64,
    /// The MPC cycles.
    pub mpc: MpcTally,
    /// Wall time of one aircraft's autopilot period: its autopilot step and the period's physics
    /// steps (ns; in process only).
    pub vehicle_period_ns: Histogram<u64>,
    /// Decentralized: what the MPCs knew of each other (the links, with a link model, and the
    /// neighbours each QP held).
    pub exchange: Option<ExchangeRecord>,
    /// With `[sensors]`: the navigation estimate against the truth.
    pub estimation: Option<crate::estimation::EstimationOnline>,
}

impl Recording {
    /// Nothing recorded yet of `scenario`, sampled every `sample_period_s`; decentralized, with
    /// an exchange record (its links too where `links`).
    pub fn new(scenario: &Scenario, sample_period_s: f64, links: bool) -> Self {
        let n = scenario.vehicles.len();
        Self {
            sample_period_s,
            scenario: scenario.clone(),
            metrics: Online::new(scenario, sample_period_s),
            digest: Sha256::new(),
            last_row: Vec::with_capacity(n),
            // One row over the bound: the row that triggers the thinning.
            series: Series::with_capacity(scenario, SERIES_ROWS + 1),
            series_stride: ((SERIES_STEP_S / sample_period_s).round() as u64).max(1),
            mpc: MpcTally::new(scenario.rates.mpc_period_s),
            vehicle_period_ns: vehicle_period_histogram(),
            exchange: (scenario.mpc.mode == MpcMode::Decentralized)
                .then(|| ExchangeRecord::new(n, links)),
            estimation: scenario
                .sensors
                .as_ref()
                .map(|_| crate::estimation::EstimationOnline::new(n, sample_period_s)),
        }
    }

    /// Takes a navigation estimate (a run with `[sensors]`; ignored without): it meets its
    /// tick's truth row, which may come before or after it.
    pub fn estimate(&mut self, sample: &shared::samples::VehicleStateSample) {
        if let Some(e) = self.estimation.as_mut() {
            e.estimate(
                sample.stamp.seq,
                sample.vehicle as usize,
                sample.state(),
                !sample.untrusted(),
            );
        }
    }

    /// Takes the next row of states: every aircraft's at time `ticks() * sample_period_s`.
    pub fn push_row(&mut self, row: &[VehicleState]) {
        let k = self.metrics.rows() as u64;
        let t = k as f64 * self.sample_period_s;
        self.metrics.push(row);
        for s in row {
            let numbers = [
                s.time_s,
                s.position_ned_m.x,
                s.position_ned_m.y,
                s.position_ned_m.z,
                s.velocity_ned_mps.x,
                s.velocity_ned_mps.y,
                s.velocity_ned_mps.z,
                s.roll_rad,
                s.pitch_rad,
                s.yaw_rad,
                s.omega_body_rps.x,
                s.omega_body_rps.y,
                s.omega_body_rps.z,
                s.airspeed_mps,
            ];
            for v in numbers {
                self.digest.update(v.to_le_bytes());
            }
        }
        self.last_row.clear();
        self.last_row.extend_from_slice(row);
        if let Some(e) = self.estimation.as_mut() {
            e.truth(k, row);
        }
        if k.is_multiple_of(self.series_stride) {
            self.series.push(&self.scenario, row, t);
            if self.series.len() > SERIES_ROWS {
                self.series.keep_every_other();
                self.series_stride *= 2;
            }
        }
    }

    /// Takes `ticks` ticks no state came for ([`Row::Unobserved`]): the time goes on, the
    /// figures have a hole there.
    pub fn skip(&mut self, ticks: u64) {
        self.metrics.skip(ticks);
        // The series keeps its stride from tick 0: the rows it would have held are missing.
    }

    /// Takes a row of [`RowAssembler::pop`].
    pub fn take_row(&mut self, row: &Row) {
        match row {
            Row::Whole(states) => self.push_row(states),
            Row::Unobserved(ticks) => self.skip(*ticks),
        }
    }

    /// Takes an MPC cycle.
    pub fn push_cycle(&mut self, cycle: &MpcCycle) {
        self.mpc.push(cycle);
    }

    /// Rows recorded.
    pub fn ticks(&self) -> usize {
        self.metrics.rows()
    }

    /// The newest row, if any.
    pub fn last_row(&self) -> Option<&[VehicleState]> {
        (self.ticks() > 0).then_some(self.last_row.as_slice())
    }

    /// The flight metrics of the rows so far.
    pub fn metrics(&self) -> Metrics {
        self.metrics.metrics()
    }

    /// Where and when the flight came closest, to another aircraft and to each obstacle.
    pub fn encounters(&self) -> &crate::metrics::Encounters {
        self.metrics.encounters()
    }

    /// SHA-256 over every recorded state's numbers, in order (hex).
    pub fn trajectory_digest(&self) -> String {
        self.digest
            .clone()
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }

    /// The rows the figures draw: one every [`SERIES_STEP_S`], or fewer past [`SERIES_ROWS`].
    pub fn series(&self) -> &Series {
        &self.series
    }
}

/// What [`RowAssembler::pop`] hands on.
#[derive(Debug, Clone, PartialEq)]
pub enum Row {
    /// Every aircraft's state of the next tick.
    Whole(Vec<VehicleState>),
    /// Ticks no state will come for: the sim died and its restart flew the aircraft on from
    /// their checkpoints without publishing them.
    Unobserved(u64),
}

/// Puts the states of a run together tick by tick, from samples that come aircraft by
/// aircraft: a tick is whole once every aircraft's state of it is in. One rule for the
/// launcher and a log read back. A sample of a newer epoch is a restarted sim: the dead one's
/// ticks still partial never complete (dropped), and the ticks it skipped while it flew the
/// aircraft on are [`Row::Unobserved`]; a sample of an older epoch, or of a tick already past,
/// is a dead incarnation's and is refused.
#[derive(Debug, Clone)]
pub struct RowAssembler {
    vehicles: usize,
    pending: std::collections::BTreeMap<u64, Vec<Option<VehicleState>>>,
    epoch: Option<shared::time::MonoTime>,
    /// The tick of the next row to hand on.
    next: u64,
    /// A restarted sim's first tick, once its first sample came.
    resumed_at: Option<u64>,
    rows_dropped: u64,
}

impl RowAssembler {
    /// Nothing yet, for `vehicles` aircraft.
    pub fn new(vehicles: usize) -> Self {
        Self {
            vehicles,
            pending: std::collections::BTreeMap::new(),
            epoch: None,
            next: 0,
            resumed_at: None,
            rows_dropped: 0,
        }
    }

    /// Takes sample `s`; false if it is refused (an older epoch, a tick already handed on, or
    /// an aircraft out of range).
    pub fn push(&mut self, s: &shared::samples::VehicleStateSample) -> bool {
        let epoch = s.stamp.epoch;
        match self.epoch {
            Some(e) if epoch < e => return false,
            Some(e) if epoch > e => {
                // A restarted sim: the dead one's partial ticks will not complete.
                self.rows_dropped += self.pending.len() as u64;
                self.pending.clear();
                self.epoch = Some(epoch);
                self.resumed_at = Some(s.stamp.seq.max(self.next));
            }
            Some(_) => {}
            None => self.epoch = Some(epoch),
        }
        let i = s.vehicle as usize;
        if s.stamp.seq < self.next || i >= self.vehicles {
            return false;
        }
        let vehicles = self.vehicles;
        self.pending
            .entry(s.stamp.seq)
            .or_insert_with(|| vec![None; vehicles])[i] = Some(s.state());
        true
    }

    /// The next row, if it is ready: whole ticks in order, and after a restart the ticks it
    /// skipped.
    pub fn pop(&mut self) -> Option<Row> {
        if let Some(first) = self.resumed_at.take()
            && first > self.next
        {
            let skipped = first - self.next;
            self.next = first;
            return Some(Row::Unobserved(skipped));
        }
        let entry = self.pending.first_entry()?;
        if *entry.key() != self.next || entry.get().iter().any(Option::is_none) {
            return None;
        }
        self.next += 1;
        Some(Row::Whole(entry.remove().into_iter().flatten().collect()))
    }

    /// Ticks waiting for a state.
    pub fn waiting(&self) -> usize {
        self.pending.len()
    }

    /// The oldest tick waiting, if any.
    pub fn first_waiting(&self) -> Option<u64> {
        self.pending.keys().next().copied()
    }

    /// Partial ticks dropped at a sim's restart.
    pub fn rows_dropped(&self) -> u64 {
        self.rows_dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario_files;

    #[test]
    fn the_series_thins_to_a_bound_and_keeps_whole_strides() {
        let scenario = scenario_files::load("triangle").unwrap();
        let dt = scenario.rates.autopilot_period_s;
        let mut r = Recording::new(&scenario, dt, false);
        let fleet = plant::Fleet::start(&scenario).unwrap();
        let row: Vec<VehicleState> = (0..3).map(|i| fleet.state(i)).collect();
        // 1000 s at 200 Hz: 10000 rows at 0.1 s would be due; halved twice to 2500 at 0.4 s.
        for _ in 0..200_000 {
            r.push_row(&row);
        }
        let s = r.series();
        assert!(s.len() <= SERIES_ROWS, "{}", s.len());
        assert_eq!(s.len(), 2500);
        assert!((s.time_s[1] - 0.4).abs() < 1e-9);
        assert!(
            s.time_s
                .windows(2)
                .all(|w| (w[1] - w[0] - 0.4).abs() < 1e-9)
        );
        assert_eq!(r.ticks(), 200_000);
    }

    #[test]
    fn rows_complete_in_order_and_a_restarted_sim_leaves_its_skipped_ticks_unobserved() {
        let scenario = scenario_files::load("triangle").unwrap();
        let fleet = plant::Fleet::start(&scenario).unwrap();
        let sample = |tick: u64, i: u32, epoch_ns: u64| {
            let mut stamp = runtime::process::untraced_stamp(
                tick,
                shared::SimTime::from_nanos(tick * 5_000_000),
            );
            stamp.epoch = shared::time::MonoTime::from_nanos(epoch_ns);
            shared::samples::VehicleStateSample::new(stamp, i, &fleet.state(i as usize))
        };
        let mut rows = RowAssembler::new(3);
        // Ticks 0 and 1 whole (aircraft by aircraft, out of order), tick 2 partial when the
        // sim dies.
        for (tick, i) in [(0, 1), (0, 0), (1, 0), (0, 2), (1, 1), (1, 2), (2, 0)] {
            assert!(rows.push(&sample(tick, i, 100)));
        }
        assert!(matches!(rows.pop(), Some(Row::Whole(r)) if r.len() == 3));
        assert!(matches!(rows.pop(), Some(Row::Whole(_))));
        assert_eq!(rows.pop(), None);
        // The restarted sim (a later epoch) publishes from tick 9: ticks 2..9 were flown
        // without being published; the dead sim's partial tick 2 is dropped.
        assert!(rows.push(&sample(9, 2, 200)));
        assert_eq!(rows.pop(), Some(Row::Unobserved(7)));
        assert_eq!(rows.rows_dropped(), 1);
        // A late state of the dead sim, and a repeat of a tick handed on, are refused.
        assert!(!rows.push(&sample(9, 0, 100)));
        assert!(!rows.push(&sample(1, 0, 200)));
        assert!(rows.push(&sample(9, 0, 200)));
        assert!(rows.push(&sample(9, 1, 200)));
        assert!(matches!(rows.pop(), Some(Row::Whole(_))));
        // The recording goes on in time across the hole.
        let mut r = Recording::new(&scenario, 0.005, false);
        r.take_row(&Row::Whole((0..3).map(|i| fleet.state(i)).collect()));
        r.take_row(&Row::Unobserved(7));
        assert_eq!(r.ticks(), 8);
        assert!((r.metrics().unobserved_s - 0.035).abs() < 1e-12);
    }

    #[test]
    fn the_tally_counts_every_cycle_and_bounds_its_figure() {
        let mut t = MpcTally::new(0.1);
        for k in 0..10_000 {
            t.push(&MpcCycle {
                time_s: k as f64 * 0.1,
                solves: vec![SolveRecord {
                    solved: k % 100 != 0,
                    failure: None,
                    iterations: 9,
                    max_slack_m: 0.0,
                    solver_time_s: 0.004,
                }],
                compute_s: if k % 10 == 0 { 0.2 } else { 0.005 },
            });
        }
        assert_eq!((t.cycles, t.solves, t.failures), (10_000, 10_000, 100));
        assert_eq!(t.over_period, 1000);
        assert_eq!(t.iterations.value_at_quantile(0.5), 9);
        assert!(t.compute_ms.len() <= SERIES_ROWS);
        assert_eq!(t.compute_ms.len(), 2500);
    }
}
