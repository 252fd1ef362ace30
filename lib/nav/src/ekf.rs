//! The navigation filter: an extended Kalman filter in the style of Beard & McLain's full-state
//! filter (chapter 8, "Small Unmanned Aircraft"), 15 states:
//!
//! `x = [p_ned (3), v_ned (3), roll pitch yaw (3), gyro bias (3), accelerometer bias (3)]`.
//!
//! It is propagated every autopilot period by the IMU (strapdown: the attitude by the Euler-angle
//! kinematics of the bias-corrected rates, the velocity by the bias-corrected specific force
//! turned to NED plus gravity), and corrected by whatever else arrived: barometric altitude,
//! magnetic heading, and GNSS position and velocity. A GNSS fix is `latency` old when it comes;
//! its innovation is taken against the estimate of the time it was measured (kept for a second),
//! the correction applied now. The Jacobian of the propagation is taken by central differences,
//! so the model and its linearisation cannot disagree. Covariance updates use Joseph's form.

use crate::sensors::{GnssFix, Measurements};
use nalgebra::{SMatrix, SVector, Vector3};
use shared::route::wrap_pi;
use shared::sensors::SensorSpec;
use std::collections::VecDeque;

/// The number of states.
pub const N: usize = 15;
type State = SVector<f64, N>;
type Cov = SMatrix<f64, N, N>;

/// Indices of the state's parts.
const P: usize = 0;
const V: usize = 3;
const ATT: usize = 6;
const BG: usize = 9;
const BA: usize = 12;

/// A noise deviation the filter never goes below, so that a perfect sensor still gives an
/// invertible innovation covariance.
const SIGMA_FLOOR: f64 = 1e-4;

/// Gyro and accelerometer bias random walks (per sqrt(s)): slow, so that the biases are learnt
/// and then held.
const GYRO_BIAS_WALK: f64 = 1e-5;
const ACCEL_BIAS_WALK: f64 = 1e-4;

/// How long the filter keeps its past estimates for late fixes (periods).
const HISTORY: usize = 256;

/// A GNSS fix is refused when its normalised innovation squared exceeds this: the chi-square
/// 99.99 % point with 6 degrees of freedom.
pub const GNSS_GATE: f64 = 27.86;

/// After this many fixes in a row refused by the gate the filter stops trusting its own
/// prediction: it resets its position and velocity to the fix (the prediction has drifted, or
/// the fixes moved, past what its covariance allows).
pub const GATE_RESET: u32 = 5;

/// The filter.
#[derive(Debug, Clone)]
pub struct NavEkf {
    x: State,
    p: Cov,
    /// Past estimates, newest last: (time, position, velocity).
    history: VecDeque<(f64, Vector3<f64>, Vector3<f64>)>,
    gravity_mps2: f64,
    sigma_gyro: f64,
    sigma_accel: f64,
    sigma_baro: f64,
    sigma_heading: f64,
    sigma_gnss: [f64; 3],
    sigma_gnss_velocity: f64,
    /// The last fix's normalised innovation squared.
    last_nis: Option<f64>,
    /// Fixes refused by the gate.
    refused: u64,
    /// Fixes refused in a row.
    refused_in_row: u32,
    /// Resets to a fix.
    resets: u64,
}

/// Rotation body -> NED of Euler angles (roll, pitch, yaw).
fn body_to_ned(att: &Vector3<f64>) -> SMatrix<f64, 3, 3> {
    let (sf, cf) = att.x.sin_cos();
    let (st, ct) = att.y.sin_cos();
    let (sp, cp) = att.z.sin_cos();
    SMatrix::<f64, 3, 3>::new(
        ct * cp,
        sf * st * cp - cf * sp,
        cf * st * cp + sf * sp,
        ct * sp,
        sf * st * sp + cf * cp,
        cf * st * sp - sf * cp,
        -st,
        sf * ct,
        cf * ct,
    )
}

/// Euler-angle rates of body rates `w` at attitude `att`.
fn euler_rates(att: &Vector3<f64>, w: &Vector3<f64>) -> Vector3<f64> {
    let (sf, cf) = att.x.sin_cos();
    let tt = att.y.tan();
    let ct = att.y.cos();
    Vector3::new(
        w.x + (sf * w.y + cf * w.z) * tt,
        cf * w.y - sf * w.z,
        (sf * w.y + cf * w.z) / ct,
    )
}

impl NavEkf {
    /// A filter started at `x0` (position, velocity, attitude; biases zero) with the
    /// deviations of its initial error, for the sensors of `spec` on a `gravity_mps2` world.
    pub fn new(
        position_ned_m: Vector3<f64>,
        velocity_ned_mps: Vector3<f64>,
        attitude_rad: Vector3<f64>,
        initial_sigma: &[f64; N],
        spec: &SensorSpec,
        gravity_mps2: f64,
    ) -> Self {
        let mut x = State::zeros();
        x.fixed_rows_mut::<3>(P).copy_from(&position_ned_m);
        x.fixed_rows_mut::<3>(V).copy_from(&velocity_ned_mps);
        x.fixed_rows_mut::<3>(ATT).copy_from(&attitude_rad);
        let p = Cov::from_diagonal(&State::from_iterator(initial_sigma.iter().map(|s| s * s)));
        let floor = |s: f64| s.max(SIGMA_FLOOR);
        Self {
            x,
            p,
            history: VecDeque::with_capacity(HISTORY),
            gravity_mps2,
            sigma_gyro: floor(spec.imu.gyro_noise_dps.to_radians()),
            // The accelerometer bias is a state; what is left of its noise is white.
            sigma_accel: floor(spec.imu.accel_noise_mps2),
            sigma_baro: floor(spec.air_data.baro_noise_m.hypot(spec.air_data.baro_bias_m)),
            sigma_heading: floor(spec.magnetometer.heading_noise_deg.to_radians()),
            // Vertically the barometer leads: the GNSS altitude is weighted with its wandering
            // error too, which the barometer does not share.
            sigma_gnss: [
                floor(spec.gnss.position_noise_m),
                floor(spec.gnss.position_noise_m),
                floor(
                    spec.gnss
                        .altitude_noise_m
                        .hypot(spec.gnss.common_bias_vertical_m),
                ),
            ],
            sigma_gnss_velocity: floor(spec.gnss.velocity_noise_mps),
            last_nis: None,
            refused: 0,
            refused_in_row: 0,
            resets: 0,
        }
    }

    /// The state `dt_s` on from `x` under the IMU's rates and specific force.
    fn propagate(&self, x: &State, gyro: &Vector3<f64>, accel: &Vector3<f64>, dt_s: f64) -> State {
        let att = x.fixed_rows::<3>(ATT).into_owned();
        let w = gyro - x.fixed_rows::<3>(BG);
        let f = accel - x.fixed_rows::<3>(BA);
        let a = body_to_ned(&att) * f + Vector3::new(0.0, 0.0, self.gravity_mps2);
        let v = x.fixed_rows::<3>(V).into_owned();
        let mut out = *x;
        out.fixed_rows_mut::<3>(P)
            .copy_from(&(x.fixed_rows::<3>(P) + v * dt_s + a * (0.5 * dt_s * dt_s)));
        out.fixed_rows_mut::<3>(V).copy_from(&(v + a * dt_s));
        let mut next = att + euler_rates(&att, &w) * dt_s;
        next.z = wrap_pi(next.z);
        out.fixed_rows_mut::<3>(ATT).copy_from(&next);
        out
    }

    /// One period `dt_s` with the period's measurements `m`: propagate by the IMU, then correct
    /// by the barometer, the heading and the GNSS fix that came.
    pub fn step(&mut self, m: &Measurements, dt_s: f64) {
        // Propagation and its Jacobian by central differences.
        let x0 = self.x;
        let mut f = Cov::zeros();
        for j in 0..N {
            let h = 1e-6 * x0[j].abs().max(1.0);
            let (mut up, mut down) = (x0, x0);
            up[j] += h;
            down[j] -= h;
            let mut d = self.propagate(&up, &m.gyro_rps, &m.accel_mps2, dt_s)
                - self.propagate(&down, &m.gyro_rps, &m.accel_mps2, dt_s);
            d[ATT + 2] = wrap_pi(d[ATT + 2]);
            f.set_column(j, &(d / (2.0 * h)));
        }
        self.x = self.propagate(&x0, &m.gyro_rps, &m.accel_mps2, dt_s);
        let mut q = State::zeros();
        let (sv, sa) = (self.sigma_accel * dt_s, self.sigma_gyro * dt_s);
        for i in 0..3 {
            q[P + i] = (0.5 * sv * dt_s).powi(2);
            q[V + i] = sv * sv;
            q[ATT + i] = sa * sa;
            q[BG + i] = GYRO_BIAS_WALK * GYRO_BIAS_WALK * dt_s;
            q[BA + i] = ACCEL_BIAS_WALK * ACCEL_BIAS_WALK * dt_s;
        }
        self.p = f * self.p * f.transpose() + Cov::from_diagonal(&q);

        // Barometric altitude: -p_down.
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[P + 2] = -1.0;
        self.update_scalar(&h, m.baro_altitude_m + self.x[P + 2], self.sigma_baro);
        if let Some(psi) = m.heading_rad {
            let mut h = SMatrix::<f64, 1, N>::zeros();
            h[ATT + 2] = 1.0;
            self.update_scalar(&h, wrap_pi(psi - self.x[ATT + 2]), self.sigma_heading);
        }
        if let Some(fix) = m.gnss {
            self.update_gnss(&fix);
        }
        self.x[ATT + 2] = wrap_pi(self.x[ATT + 2]);
        // Keep the covariance symmetric against rounding.
        self.p = (self.p + self.p.transpose()) * 0.5;
        if self.history.len() == HISTORY {
            self.history.pop_front();
        }
        self.history.push_back((
            m.time_s,
            self.x.fixed_rows::<3>(P).into_owned(),
            self.x.fixed_rows::<3>(V).into_owned(),
        ));
    }

    /// A scalar measurement with row `h`, innovation `y` and deviation `sigma`.
    fn update_scalar(&mut self, h: &SMatrix<f64, 1, N>, y: f64, sigma: f64) {
        let ph = self.p * h.transpose();
        let s = (h * ph)[0] + sigma * sigma;
        let k = ph / s;
        self.x += k * y;
        let ikh = Cov::identity() - k * h;
        self.p = ikh * self.p * ikh.transpose() + k * k.transpose() * (sigma * sigma);
    }

    fn update_gnss(&mut self, fix: &GnssFix) {
        // The estimate of when it was measured; a fix older than the history is taken as now's.
        let then = self
            .history
            .iter()
            .rev()
            .find(|(t, _, _)| *t <= fix.measured_s + 1e-9)
            .map(|&(_, p, v)| (p, v))
            .unwrap_or_else(|| {
                (
                    self.x.fixed_rows::<3>(P).into_owned(),
                    self.x.fixed_rows::<3>(V).into_owned(),
                )
            });
        let mut y = SVector::<f64, 6>::zeros();
        y.fixed_rows_mut::<3>(0)
            .copy_from(&(fix.position_ned_m - then.0));
        y.fixed_rows_mut::<3>(3)
            .copy_from(&(fix.velocity_ned_mps - then.1));
        let mut h = SMatrix::<f64, 6, N>::zeros();
        let mut r = SVector::<f64, 6>::zeros();
        for i in 0..3 {
            h[(i, P + i)] = 1.0;
            h[(3 + i, V + i)] = 1.0;
            r[i] = self.sigma_gnss[i].powi(2);
            r[3 + i] = self.sigma_gnss_velocity.powi(2);
        }
        let r = SMatrix::<f64, 6, 6>::from_diagonal(&r);
        let ph = self.p * h.transpose();
        let s = h * ph + r;
        let Some(s_inv) = s.try_inverse() else {
            self.refused += 1;
            return;
        };
        let nis = (y.transpose() * s_inv * y)[0];
        self.last_nis = Some(nis);
        // A NaN innovation is refused too.
        if nis.is_nan() || nis > GNSS_GATE {
            self.refused += 1;
            self.refused_in_row += 1;
            if self.refused_in_row >= GATE_RESET {
                self.reset_to(&y, &r);
            }
            return;
        }
        self.refused_in_row = 0;
        let k = ph * s_inv;
        self.x += k * y;
        let ikh = Cov::identity() - k * h;
        self.p = ikh * self.p * ikh.transpose() + k * r * k.transpose();
    }

    /// Moves position and velocity by the fix's innovation `y` and forgets what the filter
    /// knew of them: their covariance becomes the fix's, uncorrelated with the rest.
    fn reset_to(&mut self, y: &SVector<f64, 6>, r: &SMatrix<f64, 6, 6>) {
        for i in 0..3 {
            self.x[P + i] += y[i];
            self.x[V + i] += y[3 + i];
        }
        for i in 0..6 {
            for j in 0..N {
                self.p[(i, j)] = 0.0;
                self.p[(j, i)] = 0.0;
            }
        }
        for i in 0..6 {
            self.p[(i, i)] = r[(i, i)];
        }
        self.refused_in_row = 0;
        self.resets += 1;
    }

    /// Times the filter reset its position and velocity to a fix after [`GATE_RESET`]
    /// refusals in a row.
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// Estimated position NED (m).
    pub fn position_ned_m(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(P).into_owned()
    }

    /// Estimated velocity NED (m/s).
    pub fn velocity_ned_mps(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(V).into_owned()
    }

    /// Estimated roll, pitch, yaw (rad).
    pub fn attitude_rad(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(ATT).into_owned()
    }

    /// Estimated gyro biases (rad/s).
    pub fn gyro_bias_rps(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(BG).into_owned()
    }

    /// The filter's own horizontal position standard deviation (m).
    pub fn horizontal_std_m(&self) -> f64 {
        (self.p[(P, P)] + self.p[(P + 1, P + 1)]).max(0.0).sqrt()
    }

    /// The last GNSS fix's normalised innovation squared.
    pub fn last_nis(&self) -> Option<f64> {
        self.last_nis
    }

    /// GNSS fixes refused by the innovation gate.
    pub fn refused_fixes(&self) -> u64 {
        self.refused
    }

    /// Whether every state and covariance entry is a finite number.
    pub fn is_finite(&self) -> bool {
        self.x.iter().all(|v| v.is_finite()) && self.p.iter().all(|v| v.is_finite())
    }
}
