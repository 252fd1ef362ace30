//! One aircraft's navigation unit: its [`Sensors`] and its [`NavEkf`], run once an autopilot
//! period, turning the true state into the estimate the autopilot and the MPC fly on, with the
//! estimate's health.

use crate::ekf::{N, NavEkf};
use crate::sensors::{Sensors, Truth};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;
use shared::VehicleState;
use shared::route::wrap_pi;
use shared::sensors::SensorSpec;

/// Whether the estimate can be flown on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavHealth {
    /// The filter's horizontal position deviation is within the suite's trust bound.
    Trusted,
    /// It is past the bound (and has not yet come back below half of it): the aircraft's
    /// fail-safe flies it on its attitude, heading, airspeed and barometric altitude.
    Untrusted,
}

/// The time constant of the airspeed's low-pass filter (s): the pitot's noise is white, the
/// airspeed loop's bandwidth far below 1 / this.
const AIRSPEED_TAU_S: f64 = 0.05;

/// One aircraft's sensors and navigation filter.
///
/// ```
/// use nav::{Navigator, Truth};
/// use shared::sensors::SensorSpec;
/// // A state in straight and level flight at 25 m/s north, 100 m up.
/// let mut truth = shared::VehicleState {
///     pitch_rad: 0.05,
///     alpha_rad: 0.05,
///     ..shared::VehicleState::straight_and_level(
///         0.0,
///         nalgebra::Vector3::new(0.0, 0.0, -100.0),
///         0.0,
///         25.0,
///     )
/// };
/// let (g, dt) = (9.81, 0.005);
/// let mut nav = Navigator::new(&SensorSpec::default(), 0, &truth, g, dt);
/// // Level flight: the accelerometers feel gravity's reaction, tilted by the pitch.
/// let f = nalgebra::Vector3::new(g * 0.05f64.sin(), 0.0, -g * 0.05f64.cos());
/// for k in 1..=2000 {
///     truth.time_s = k as f64 * dt;
///     truth.position_ned_m.x = 25.0 * truth.time_s;
///     let estimate = nav.step(&Truth { state: truth, specific_force_body_mps2: f });
///     if k == 2000 {
///         // Ten seconds on, the estimate is within a metre and a half-metre per second.
///         assert!((estimate.position_ned_m - truth.position_ned_m).norm() < 1.0);
///         assert!((estimate.velocity_ned_mps - truth.velocity_ned_mps).norm() < 0.5);
///     }
/// }
/// assert_eq!(nav.health(), nav::NavHealth::Trusted);
/// ```
#[derive(Debug, Clone)]
pub struct Navigator {
    sensors: Sensors,
    ekf: NavEkf,
    period_s: f64,
    trust_m: f64,
    airspeed_mps: Option<f64>,
    health: NavHealth,
    /// The estimate after the last step (at the start, the alignment).
    estimate: VehicleState,
}

impl Navigator {
    /// Aircraft `vehicle`'s navigation unit of `spec`, run every `period_s`, aligned at `start`
    /// with an initial error drawn (from the vehicle's own stream of the seed): 1 m of position,
    /// 0.2 m/s of velocity, 1 deg of roll and pitch, 3 deg
    /// of heading; the filter's initial deviations are these, the position's widened by the
    /// GNSS's shared error, and the biases unknown.
    pub fn new(
        spec: &SensorSpec,
        vehicle: usize,
        start: &VehicleState,
        gravity_mps2: f64,
        period_s: f64,
    ) -> Self {
        let mut sigma = [0.0; N];
        // Aligned to 1 m, to within the GNSS's shared error, which the first fix may show.
        let g = &spec.gnss;
        sigma[..2].fill(1f64.hypot(g.common_bias_m));
        sigma[2] = 1f64.hypot(g.common_bias_vertical_m);
        sigma[3..6].fill(0.2);
        sigma[6..8].fill(1f64.to_radians());
        sigma[8] = 3f64.to_radians();
        sigma[9..12].fill(spec.imu.gyro_bias_dps.to_radians().max(1e-4));
        sigma[12..15].fill(spec.imu.accel_bias_mps2.max(1e-3));
        let mut rng = Pcg64::seed_from_u64(spec.seed.rotate_left(17) ^ (vehicle as u64 + 1));
        let mut draw = |s: f64| {
            let z: f64 = StandardNormal.sample(&mut rng);
            s * z
        };
        let position = start.position_ned_m + Vector3::new(draw(1.0), draw(1.0), draw(1.0));
        let velocity = start.velocity_ned_mps + Vector3::new(draw(0.2), draw(0.2), draw(0.2));
        let attitude = Vector3::new(
            start.roll_rad + draw(sigma[6]),
            start.pitch_rad + draw(sigma[7]),
            wrap_pi(start.yaw_rad + draw(sigma[8])),
        );
        let estimate = estimate_of(*start, position, velocity, attitude);
        Self {
            estimate,
            sensors: Sensors::new(spec, vehicle, period_s),
            ekf: NavEkf::new(position, velocity, attitude, &sigma, spec, gravity_mps2),
            period_s,
            trust_m: spec.trust.position_std_max_m,
            airspeed_mps: None,
            health: NavHealth::Trusted,
        }
    }

    /// One period: the sensors sample `truth`, the filter takes their measurements, and the
    /// estimate comes out as the state the controllers read ([`estimate_of`]).
    pub fn step(&mut self, truth: &Truth) -> VehicleState {
        let m = self.sensors.sample(truth);
        self.ekf.step(&m, self.period_s);
        let a = (self.period_s / AIRSPEED_TAU_S).min(1.0);
        let airspeed = match self.airspeed_mps {
            None => m.airspeed_mps,
            Some(prev) => prev + a * (m.airspeed_mps - prev),
        };
        self.airspeed_mps = Some(airspeed);
        let std = self.ekf.horizontal_std_m();
        self.health = match self.health {
            _ if !self.ekf.is_finite() => NavHealth::Untrusted,
            NavHealth::Trusted if std > self.trust_m => NavHealth::Untrusted,
            NavHealth::Untrusted if std < 0.5 * self.trust_m => NavHealth::Trusted,
            h => h,
        };
        self.estimate = estimate_of(
            VehicleState {
                time_s: m.time_s,
                omega_body_rps: m.gyro_rps - self.ekf.gyro_bias_rps(),
                airspeed_mps: airspeed,
                ..self.estimate
            },
            self.ekf.position_ned_m(),
            self.ekf.velocity_ned_mps(),
            self.ekf.attitude_rad(),
        );
        self.estimate
    }

    /// The estimate after the last step; before the first, the alignment at the start.
    pub fn estimate(&self) -> VehicleState {
        self.estimate
    }

    /// The estimate's health after the last step.
    pub fn health(&self) -> NavHealth {
        self.health
    }

    /// The filter.
    pub fn filter(&self) -> &NavEkf {
        &self.ekf
    }

    /// The sensors.
    pub fn sensors(&self) -> &Sensors {
        &self.sensors
    }
}

/// `base` (its time, rates and airspeed) with the filter's position, velocity and attitude, and
/// what follows from them: course, ground speed, flight-path angle; alpha as the pitch less the
/// flight-path angle and beta zero, since no sensor measures them and no controller reads them.
fn estimate_of(
    base: VehicleState,
    position_ned_m: Vector3<f64>,
    velocity_ned_mps: Vector3<f64>,
    attitude_rad: Vector3<f64>,
) -> VehicleState {
    let v = velocity_ned_mps;
    let ground_speed_mps = v.xy().norm();
    let flight_path_rad = (-v.z).atan2(ground_speed_mps);
    VehicleState {
        position_ned_m,
        velocity_ned_mps,
        roll_rad: attitude_rad.x,
        pitch_rad: attitude_rad.y,
        yaw_rad: attitude_rad.z,
        alpha_rad: attitude_rad.y - flight_path_rad,
        beta_rad: 0.0,
        course_rad: v.y.atan2(v.x),
        flight_path_rad,
        ground_speed_mps,
        ..base
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::sensors::level_north as level;

    #[test]
    fn the_filter_learns_the_gyro_biases_and_holds_the_estimate() {
        let spec = SensorSpec::default();
        let mut nav = Navigator::new(&spec, 2, &level(0.0).state, 9.81, 0.005);
        let truth_bias = nav.sensors().gyro_bias_rps();
        for k in 1..=24_000 {
            let before = nav.filter().refused_fixes();
            nav.step(&level(k as f64 * 0.005));
            if nav.filter().refused_fixes() > before {
                println!(
                    "refused at {} nis {:?}",
                    k as f64 * 0.005,
                    nav.filter().last_nis()
                );
            }
        }
        let learnt = nav.filter().gyro_bias_rps();
        // Two minutes in, each axis's bias is known to a tenth of its size or 0.02 deg/s.
        for i in 0..3 {
            let err = (learnt[i] - truth_bias[i]).abs();
            assert!(
                err < (0.1 * truth_bias[i].abs()).max(0.02f64.to_radians()),
                "axis {i}: {learnt} vs {truth_bias}"
            );
        }
        let e = nav.estimate();
        let t = level(120.0).state;
        assert!((e.roll_rad - t.roll_rad).abs() < 0.2f64.to_radians());
        assert!((e.pitch_rad - t.pitch_rad).abs() < 0.2f64.to_radians());
        assert!((e.yaw_rad - t.yaw_rad).abs() < 0.5f64.to_radians());
        assert!(nav.filter().horizontal_std_m() < 1.0);
        assert_eq!(nav.health(), NavHealth::Trusted);
        assert_eq!(nav.filter().refused_fixes(), 0);
    }

    #[test]
    fn without_gnss_the_estimate_drifts_until_it_is_untrusted_and_recovers_after() {
        let mut spec = SensorSpec::default();
        spec.gnss.outages = vec![shared::sensors::Outage {
            at_s: 20.0,
            duration_s: 100.0,
        }];
        let mut nav = Navigator::new(&spec, 0, &level(0.0).state, 9.81, 0.005);
        let mut untrusted_at = None;
        for k in 1..=30_000 {
            let t = k as f64 * 0.005;
            nav.step(&level(t));
            if untrusted_at.is_none() && nav.health() == NavHealth::Untrusted {
                untrusted_at = Some(t);
            }
        }
        let at = untrusted_at.expect("the outage is caught");
        assert!(at > 20.0 && at < 120.0, "{at}");
        // Fixes again from 120 s: trusted again, within a metre.
        assert_eq!(nav.health(), NavHealth::Trusted);
        assert!((nav.estimate().position_ned_m - level(150.0).state.position_ned_m).norm() < 2.0);
    }

    #[test]
    fn fixes_that_jump_past_the_gate_are_refused_then_reset_to() {
        // At 30 s every fix is 100 m east of where the IMU says the aircraft went (a receiver
        // that jumped): refused by the gate, five in a row, then the filter resets to them.
        let spec = SensorSpec::default();
        let jumped = |t: f64| {
            let mut truth = level(t);
            if t >= 30.0 {
                truth.state.position_ned_m.y += 100.0;
            }
            truth
        };
        let mut nav = Navigator::new(&spec, 0, &level(0.0).state, 9.81, 0.005);
        for k in 1..=8_000 {
            nav.step(&jumped(k as f64 * 0.005));
        }
        let f = nav.filter();
        assert_eq!(f.resets(), 1);
        assert!(f.refused_fixes() >= u64::from(crate::ekf::GATE_RESET));
        let e = nav.estimate().position_ned_m - jumped(40.0).state.position_ned_m;
        assert!(e.norm() < 2.0, "{e}");
    }
}
