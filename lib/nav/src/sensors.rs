//! The sensors: each samples the aircraft's true state once an autopilot period (the GNSS and
//! the magnetometer at their own slower rates) and returns it with its noise and bias. Seeded:
//! aircraft `i` draws from stream `i` of the suite's seed, so its measurements are the same in
//! every run and every executor.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;
use shared::VehicleState;
use shared::route::wrap_pi;
use shared::sensors::{SensorSpec, whole_periods};
use std::collections::VecDeque;

/// What the sensors sample: the true state, and the specific force (what an accelerometer
/// measures: acceleration minus gravity, body axes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// The true state.
    pub state: VehicleState,
    /// Specific force, body axes (m/s^2): the aerodynamic and propulsive force over the mass.
    pub specific_force_body_mps2: Vector3<f64>,
}

/// A GNSS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssFix {
    /// When it was measured (s): its latency before now.
    pub measured_s: f64,
    /// Position north, east, down (m).
    pub position_ned_m: Vector3<f64>,
    /// Velocity north, east, down (m/s).
    pub velocity_ned_mps: Vector3<f64>,
}

/// One period's measurements.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurements {
    /// When (s).
    pub time_s: f64,
    /// Rate gyros, body axes (rad/s).
    pub gyro_rps: Vector3<f64>,
    /// Accelerometers: specific force, body axes (m/s^2).
    pub accel_mps2: Vector3<f64>,
    /// Airspeed from the pitot tube (m/s).
    pub airspeed_mps: f64,
    /// Barometric altitude (m, up).
    pub baro_altitude_m: f64,
    /// Magnetic heading, when one is due (rad).
    pub heading_rad: Option<f64>,
    /// The GNSS fix that arrives this period, if any.
    pub gnss: Option<GnssFix>,
}

/// One aircraft's sensors.
#[derive(Debug, Clone)]
pub struct Sensors {
    spec: SensorSpec,
    rng: Pcg64,
    gyro_bias_rps: Vector3<f64>,
    accel_bias_mps2: Vector3<f64>,
    baro_bias_m: f64,
    gnss_every: u64,
    gnss_delay: u64,
    mag_every: u64,
    /// The formation's shared GNSS error: the same stream on every aircraft.
    common_rng: Pcg64,
    common_bias_m: Vector3<f64>,
    /// Fixes measured and not yet arrived, oldest first: (period they arrive at, fix).
    pending: VecDeque<(u64, GnssFix)>,
    /// Periods sampled so far.
    period: u64,
    /// The sampling period (s).
    period_s: f64,
}

impl Sensors {
    /// Aircraft `vehicle`'s sensors of `spec`, sampled every `period_s` (a spec checked against
    /// that period; a rate that does not divide is taken to the nearest whole period).
    pub fn new(spec: &SensorSpec, vehicle: usize, period_s: f64) -> Self {
        let periods = |s: f64| {
            whole_periods(s, period_s).unwrap_or_else(|| (s / period_s).round().max(0.0) as u64)
        };
        let common_rng = Pcg64::seed_from_u64(spec.seed ^ 0x5eed_c0ff_ee00_0001);
        let mut sensors = Self {
            rng: Pcg64::seed_from_u64(spec.seed ^ (0x9e37_79b9_7f4a_7c15 * (vehicle as u64 + 1))),
            // The shared error starts at zero, as in Beard & McLain's simulation, and wanders
            // out to its stationary deviation over the correlation time.
            common_rng,
            common_bias_m: Vector3::zeros(),
            gnss_every: periods(1.0 / spec.gnss.rate_hz).max(1),
            gnss_delay: periods(spec.gnss.latency_s),
            mag_every: periods(1.0 / spec.magnetometer.rate_hz).max(1),
            spec: spec.clone(),
            gyro_bias_rps: Vector3::zeros(),
            accel_bias_mps2: Vector3::zeros(),
            baro_bias_m: 0.0,
            pending: VecDeque::new(),
            period: 0,
            period_s,
        };
        // The turn-on biases, the aircraft's stream's first draws.
        sensors.gyro_bias_rps = sensors.gauss3(spec.imu.gyro_bias_dps.to_radians());
        sensors.accel_bias_mps2 = sensors.gauss3(spec.imu.accel_bias_mps2);
        sensors.baro_bias_m = sensors.gauss(spec.air_data.baro_bias_m);
        sensors
    }

    /// The gyro biases drawn for this aircraft (rad/s): the truth the filter estimates.
    pub fn gyro_bias_rps(&self) -> Vector3<f64> {
        self.gyro_bias_rps
    }

    fn gauss(&mut self, sigma: f64) -> f64 {
        let z: f64 = StandardNormal.sample(&mut self.rng);
        sigma * z
    }

    fn gauss3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(self.gauss(sigma), self.gauss(sigma), self.gauss(sigma))
    }

    /// This period's measurements of `truth`. Every period draws the same numbers of samples
    /// whatever is due, so one sensor's rate never shifts another's noise.
    pub fn sample(&mut self, truth: &Truth) -> Measurements {
        let s = &truth.state;
        let t = s.time_s;
        let k = self.period;
        self.period += 1;
        let imu = self.spec.imu;
        let gyro_rps =
            s.omega_body_rps + self.gyro_bias_rps + self.gauss3(imu.gyro_noise_dps.to_radians());
        let accel_mps2 = truth.specific_force_body_mps2
            + self.accel_bias_mps2
            + self.gauss3(imu.accel_noise_mps2);
        let air = self.spec.air_data;
        let airspeed_mps = (s.airspeed_mps + self.gauss(air.airspeed_noise_mps)).max(0.0);
        let baro_altitude_m = s.altitude_m() + self.baro_bias_m + self.gauss(air.baro_noise_m);
        let heading_noise = self.gauss(self.spec.magnetometer.heading_noise_deg.to_radians());
        let heading_rad = k
            .is_multiple_of(self.mag_every)
            .then(|| wrap_pi(s.yaw_rad + heading_noise));
        let g = &self.spec.gnss;
        let (hn, vn_) = (g.position_noise_m, g.velocity_noise_mps);
        let alt_noise = g.altitude_noise_m;
        let stationary = Vector3::new(g.common_bias_m, g.common_bias_m, g.common_bias_vertical_m);
        let bias_time_s = g.bias_time_s;
        let out = g.outages.iter().any(|o| o.covers(t));
        let dp = Vector3::new(self.gauss(hn), self.gauss(hn), self.gauss(alt_noise));
        let dv = self.gauss3(vn_);
        let fix_due = k.is_multiple_of(self.gnss_every);
        if fix_due {
            // The shared error moves on at every fix time, outage or not, on every aircraft
            // alike: b' = phi b + sqrt(1 - phi^2) sigma w.
            let fix_s = self.gnss_every as f64 * self.period_s;
            let phi = (-fix_s / bias_time_s).exp();
            let spread = (1.0 - phi * phi).sqrt();
            let w = Vector3::new(
                StandardNormal.sample(&mut self.common_rng),
                StandardNormal.sample(&mut self.common_rng),
                StandardNormal.sample(&mut self.common_rng),
            );
            self.common_bias_m = self.common_bias_m * phi + stationary.component_mul(&w) * spread;
        }
        let dp = dp + self.common_bias_m;
        if fix_due && !out {
            self.pending.push_back((
                k + self.gnss_delay,
                GnssFix {
                    measured_s: t,
                    position_ned_m: s.position_ned_m + dp,
                    velocity_ned_mps: s.velocity_ned_mps + dv,
                },
            ));
        }
        let gnss = match self.pending.front() {
            Some(&(due, fix)) if due <= k => {
                self.pending.pop_front();
                Some(fix)
            }
            _ => None,
        };
        Measurements {
            time_s: t,
            gyro_rps,
            accel_mps2,
            airspeed_mps,
            baro_altitude_m,
            heading_rad,
            gnss,
        }
    }
}

/// Level flight north at 25 m/s, 100 m up, in still air: the truth at `t` (for the tests).
#[cfg(test)]
pub(crate) fn level_north(t: f64) -> Truth {
    Truth {
        state: VehicleState::straight_and_level(t, Vector3::new(25.0 * t, 0.0, -100.0), 0.0, 25.0),
        specific_force_body_mps2: Vector3::new(0.0, 0.0, -9.81),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::sensors::Outage;

    fn fly(spec: &SensorSpec, vehicle: usize, periods: usize) -> Vec<Measurements> {
        let mut s = Sensors::new(spec, vehicle, 0.005);
        (0..periods)
            .map(|k| s.sample(&level_north(k as f64 * 0.005)))
            .collect()
    }

    #[test]
    fn the_same_seed_measures_the_same_and_each_aircraft_has_its_own_noise() {
        let spec = SensorSpec::default();
        assert_eq!(fly(&spec, 1, 500), fly(&spec, 1, 500));
        let (a, b) = (fly(&spec, 0, 500), fly(&spec, 1, 500));
        assert_ne!(a[10].gyro_rps, b[10].gyro_rps);
        // The shared GNSS error is the same on every aircraft. Made large and fast (50 m,
        // 1 s), it takes each aircraft's fixes metres off the truth while the two aircraft's
        // fixes still differ by their own noise only (0.21 m an axis).
        let mut shared = spec.clone();
        shared.gnss.common_bias_m = 50.0;
        shared.gnss.bias_time_s = 1.0;
        let (a, b) = (fly(&shared, 0, 2000), fly(&shared, 1, 2000));
        let fixes =
            |m: &[Measurements]| -> Vec<GnssFix> { m.iter().filter_map(|x| x.gnss).collect() };
        let (fa, fb) = (fixes(&a), fixes(&b));
        assert_eq!(fa.len(), fb.len());
        let off_truth = fa
            .iter()
            .map(|f| {
                (f.position_ned_m - level_north(f.measured_s).state.position_ned_m)
                    .xy()
                    .norm()
            })
            .fold(0.0, f64::max);
        assert!(off_truth > 20.0, "the shared error shows: {off_truth} m");
        for (p, q) in fa.iter().zip(&fb) {
            assert!((p.position_ned_m - q.position_ned_m).xy().norm() < 6.0 * 0.21);
        }
    }

    #[test]
    fn rates_latency_noise_and_outages_are_as_specified() {
        let mut spec = SensorSpec::default();
        spec.gnss.outages = vec![Outage {
            at_s: 2.0,
            duration_s: 1.0,
        }];
        let m = fly(&spec, 0, 2000);
        // 5 Hz, each fix 0.1 s old when it comes, none measured in [2, 3) s.
        let fixes: Vec<(f64, GnssFix)> = m
            .iter()
            .filter_map(|x| x.gnss.map(|g| (x.time_s, g)))
            .collect();
        assert_eq!(fixes.len(), 50 - 5);
        for (arrived, fix) in &fixes {
            assert!((arrived - fix.measured_s - 0.1).abs() < 1e-9);
            assert!(!(2.0..3.0).contains(&fix.measured_s));
        }
        // 50 Hz headings.
        assert_eq!(m.iter().filter(|x| x.heading_rad.is_some()).count(), 500);
        // Gyro noise about its bias: the sample deviation is the spec's within 10 %.
        let mean = m.iter().map(|x| x.gyro_rps.x).sum::<f64>() / m.len() as f64;
        let var = m.iter().map(|x| (x.gyro_rps.x - mean).powi(2)).sum::<f64>() / m.len() as f64;
        let sigma = spec.imu.gyro_noise_dps.to_radians();
        assert!(
            (var.sqrt() / sigma - 1.0).abs() < 0.1,
            "{} vs {sigma}",
            var.sqrt()
        );
        let s = Sensors::new(&spec, 0, 0.005);
        assert!((mean - s.gyro_bias_rps().x).abs() < 4.0 * sigma / (m.len() as f64).sqrt());
    }
}
