//! Wind: a steady vector in NED plus Dryden gusts in body axes (Beard & McLain section 4.4,
//! MIL-F-8785C lengths and intensities at low altitude).
//!
//! Each gust component is white noise shaped by its Dryden transfer function
//!
//! ```text
//! H_u(s) = sigma_u sqrt(2 Va / (pi L_u)) / (s + Va/L_u)
//! H_v(s) = sigma_v sqrt(3 Va / (pi L_v)) (s + Va/(sqrt(3) L_v)) / (s + Va/L_v)^2      (H_w alike)
//! ```
//!
//! These are normalised to the one-sided spectrum: their stationary output variance is sigma^2/pi
//! per unit two-sided noise intensity (for H_u, K^2/(2a) = sigma^2/pi; for H_v, K^2/(3a) =
//! sigma^2/pi), so they are driven by white noise of intensity pi. Each filter is discretised
//! exactly for the step size (Van Loan's method: transition matrix and the covariance of the noise
//! it integrates over one step), so the gust's RMS equals sigma whatever the step. The filters use
//! the nominal airspeed given at construction, as Beard & McLain do.

use aircraft_model::air_data::WindSample;
use nalgebra::{Matrix2, Matrix4, RowVector2, SymmetricEigen, Vector2, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Turbulence intensities and scale lengths of the Dryden model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DrydenParams {
    /// RMS of the longitudinal, lateral and vertical gust (m/s).
    pub sigma_mps: [f64; 3],
    /// Scale lengths L_u, L_v, L_w (m).
    pub length_m: [f64; 3],
}

impl DrydenParams {
    /// No turbulence.
    pub const NONE: Self = Self {
        sigma_mps: [0.0; 3],
        length_m: [200.0, 200.0, 50.0],
    };
    /// Light turbulence at low altitude (MIL-F-8785C).
    pub const LIGHT: Self = Self {
        sigma_mps: [1.06, 1.06, 0.7],
        length_m: [200.0, 200.0, 50.0],
    };
    /// Moderate turbulence at low altitude (MIL-F-8785C).
    pub const MODERATE: Self = Self {
        sigma_mps: [2.12, 2.12, 1.4],
        length_m: [200.0, 200.0, 50.0],
    };
}

/// A wind model that cannot be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum WindError {
    /// Sigma negative or not finite.
    #[error("gust intensity must be a finite number >= 0, got {0}")]
    BadIntensity(f64),
    /// Scale length, nominal airspeed or step not positive and finite.
    #[error("{name} must be a finite number > 0, got {value}")]
    NotPositive {
        /// Which input.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// Steady wind not finite.
    #[error("steady wind must be finite")]
    SteadyNotFinite,
}

/// One exactly discretised shaping filter x' = Phi x + w, y = C x, with w ~ N(0, Qd).
#[derive(Debug, Clone)]
struct ShapingFilter {
    transition: Matrix2<f64>,
    noise_sqrt: Matrix2<f64>,
    output: RowVector2<f64>,
    x: Vector2<f64>,
}

impl ShapingFilter {
    /// From the continuous system x_dot = A x + B n (n of intensity `intensity`), y = C x.
    fn discretise(
        a: Matrix2<f64>,
        b: Vector2<f64>,
        c: RowVector2<f64>,
        intensity: f64,
        dt: f64,
    ) -> Self {
        // Van Loan (1978): exp([[-A, B q B^T], [0, A^T]] dt) = [[., G12], [0, G22]];
        // Phi = G22^T and Qd = Phi G12.
        let mut m = Matrix4::zeros();
        m.fixed_view_mut::<2, 2>(0, 0).copy_from(&(-a * dt));
        m.fixed_view_mut::<2, 2>(0, 2)
            .copy_from(&(b * b.transpose() * (intensity * dt)));
        m.fixed_view_mut::<2, 2>(2, 2)
            .copy_from(&(a.transpose() * dt));
        let e = m.exp();
        let transition: Matrix2<f64> = e.fixed_view::<2, 2>(2, 2).transpose();
        let g12: Matrix2<f64> = e.fixed_view::<2, 2>(0, 2).into_owned();
        let q = transition * g12;
        let q = (q + q.transpose()) * 0.5;
        // Symmetric square root: Qd may be singular (the first-order filter uses one state).
        let eig = SymmetricEigen::new(q);
        let sqrt_eig = eig.eigenvalues.map(|l| l.max(0.0).sqrt());
        let noise_sqrt =
            eig.eigenvectors * Matrix2::from_diagonal(&sqrt_eig) * eig.eigenvectors.transpose();
        Self {
            transition,
            noise_sqrt,
            output: c,
            x: Vector2::zeros(),
        }
    }

    fn step(&mut self, noise: Vector2<f64>) -> f64 {
        self.x = self.transition * self.x + self.noise_sqrt * noise;
        (self.output * self.x)[0]
    }
}

/// Seeded Dryden gust generator, stepped at a fixed rate.
#[derive(Debug, Clone)]
pub struct DrydenGust {
    filters: [ShapingFilter; 3],
    step_s: f64,
    rng: Pcg64,
    gust_body_mps: Vector3<f64>,
}

impl DrydenGust {
    /// A generator for `params`, at nominal airspeed `airspeed_mps`, stepped every `step_s`
    /// seconds, with random stream `seed`.
    pub fn new(
        params: &DrydenParams,
        airspeed_mps: f64,
        step_s: f64,
        seed: u64,
    ) -> Result<Self, WindError> {
        for s in params.sigma_mps {
            if !s.is_finite() || s < 0.0 {
                return Err(WindError::BadIntensity(s));
            }
        }
        let positive = [
            ("gust scale length L_u", params.length_m[0]),
            ("gust scale length L_v", params.length_m[1]),
            ("gust scale length L_w", params.length_m[2]),
            ("nominal airspeed", airspeed_mps),
            ("gust step", step_s),
        ];
        for (name, value) in positive {
            if !value.is_finite() || value <= 0.0 {
                return Err(WindError::NotPositive { name, value });
            }
        }
        let va = airspeed_mps;
        let intensity = std::f64::consts::PI;
        let first_order = |sigma: f64, l: f64| {
            let a = va / l;
            let k = sigma * (2.0 * va / (std::f64::consts::PI * l)).sqrt();
            ShapingFilter::discretise(
                Matrix2::new(-a, 0.0, 0.0, -a),
                Vector2::new(1.0, 0.0),
                RowVector2::new(k, 0.0),
                intensity,
                step_s,
            )
        };
        let second_order = |sigma: f64, l: f64| {
            let a = va / l;
            let k = sigma * (3.0 * va / (std::f64::consts::PI * l)).sqrt();
            let zero = a / 3f64.sqrt();
            // Controllable canonical form of K (s + zero) / (s^2 + 2 a s + a^2).
            ShapingFilter::discretise(
                Matrix2::new(0.0, 1.0, -a * a, -2.0 * a),
                Vector2::new(0.0, 1.0),
                RowVector2::new(k * zero, k),
                intensity,
                step_s,
            )
        };
        Ok(Self {
            filters: [
                first_order(params.sigma_mps[0], params.length_m[0]),
                second_order(params.sigma_mps[1], params.length_m[1]),
                second_order(params.sigma_mps[2], params.length_m[2]),
            ],
            step_s,
            rng: Pcg64::seed_from_u64(seed),
            gust_body_mps: Vector3::zeros(),
        })
    }

    /// Advances one step and returns the new gust (body axes, m/s).
    pub fn step(&mut self) -> Vector3<f64> {
        for (i, filter) in self.filters.iter_mut().enumerate() {
            let n0: f64 = StandardNormal.sample(&mut self.rng);
            let n1: f64 = StandardNormal.sample(&mut self.rng);
            self.gust_body_mps[i] = filter.step(Vector2::new(n0, n1));
        }
        self.gust_body_mps
    }

    /// The gust of the last step (body axes, m/s).
    pub fn gust_body_mps(&self) -> Vector3<f64> {
        self.gust_body_mps
    }

    /// The step the filters were discretised for (s).
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// What the next step depends on: each filter's state, the current gust and the random
    /// stream (state and stream).
    pub fn dynamic_state(&self) -> GustState {
        GustState {
            filters: self.filters.each_ref().map(|f| [f.x[0], f.x[1]]),
            gust_body_mps: self.gust_body_mps.into(),
            rng_state: self.rng.state(),
            rng_stream: self.rng.stream(),
        }
    }

    /// Puts the generator back where `state` says: the next steps are those it would have
    /// taken from there.
    pub fn restore(&mut self, state: &GustState) {
        for (f, x) in self.filters.iter_mut().zip(state.filters) {
            f.x = Vector2::from(x);
        }
        self.gust_body_mps = Vector3::from(state.gust_body_mps);
        self.rng = Pcg64::from_state(state.rng_state, state.rng_stream);
    }
}

/// A gust generator's dynamic state ([`DrydenGust::dynamic_state`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GustState {
    /// Each shaping filter's state (u, v, w).
    pub filters: [[f64; 2]; 3],
    /// The gust of the current step (body axes, m/s).
    pub gust_body_mps: [f64; 3],
    /// The random stream's state.
    pub rng_state: u128,
    /// The random stream's stream parameter.
    pub rng_stream: u128,
}

/// Steady wind plus Dryden gusts: what the plant flies through.
#[derive(Debug, Clone)]
pub struct WindModel {
    steady_ned_mps: Vector3<f64>,
    gust: DrydenGust,
}

impl WindModel {
    /// Steady wind `steady_ned_mps` plus gusts from `gust`.
    pub fn new(steady_ned_mps: Vector3<f64>, gust: DrydenGust) -> Result<Self, WindError> {
        if !steady_ned_mps.iter().all(|v| v.is_finite()) {
            return Err(WindError::SteadyNotFinite);
        }
        Ok(Self {
            steady_ned_mps,
            gust,
        })
    }

    /// Still air, for a plant stepped every `step_s` seconds.
    pub fn calm(step_s: f64) -> Result<Self, WindError> {
        Self::new(
            Vector3::zeros(),
            DrydenGust::new(&DrydenParams::NONE, 25.0, step_s, 0)?,
        )
    }

    /// Advances the gusts by one step and returns the wind of the new step.
    pub fn step(&mut self) -> WindSample {
        self.gust.step();
        self.sample()
    }

    /// The step the gusts were discretised for (s); the plant must step at the same rate.
    pub fn step_s(&self) -> f64 {
        self.gust.step_s()
    }

    /// The gust generator.
    pub fn gust(&self) -> &DrydenGust {
        &self.gust
    }

    /// The gust generator, to restore it.
    pub fn gust_mut(&mut self) -> &mut DrydenGust {
        &mut self.gust
    }

    /// The wind of the current step.
    pub fn sample(&self) -> WindSample {
        WindSample {
            steady_ned_mps: self.steady_ned_mps,
            gust_body_mps: self.gust.gust_body_mps(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rms_of_each_component(gust: &mut DrydenGust, steps: usize) -> [f64; 3] {
        let mut sum_sq = [0.0; 3];
        for _ in 0..steps {
            let g = gust.step();
            for i in 0..3 {
                sum_sq[i] += g[i] * g[i];
            }
        }
        sum_sq.map(|s| (s / steps as f64).sqrt())
    }

    fn assert_rms_within_10_percent(params: DrydenParams, step_s: f64, duration_s: f64, seed: u64) {
        let mut gust = DrydenGust::new(&params, 25.0, step_s, seed).unwrap();
        let rms = rms_of_each_component(&mut gust, (duration_s / step_s) as usize);
        for (i, (rms, sigma)) in rms.iter().zip(params.sigma_mps).enumerate() {
            assert!(
                (rms / sigma - 1.0).abs() < 0.10,
                "component {i}: rms {rms} vs sigma {sigma} at step {step_s} s"
            );
        }
    }

    #[test]
    fn light_gust_rms_matches_sigma_at_1_ms_and_10_ms_steps() {
        assert_rms_within_10_percent(DrydenParams::LIGHT, 0.001, 5_000.0, 7);
        assert_rms_within_10_percent(DrydenParams::LIGHT, 0.01, 50_000.0, 8);
    }

    #[test]
    fn moderate_gust_rms_matches_sigma() {
        assert_rms_within_10_percent(DrydenParams::MODERATE, 0.005, 20_000.0, 9);
    }

    /// RMS alone cannot see a wrong scale length (the exact discretisation makes the variance
    /// independent of the bandwidth); the correlation one scale length downwind can. Dryden:
    /// R_u(L_u/Va) = e^-1 = 0.368, R_v(L_v/Va) = R_w(L_w/Va) = (1 - 1/2) e^-1 = 0.184, normalised.
    #[test]
    fn gust_correlation_one_scale_length_downwind_matches_dryden() {
        let params = DrydenParams::LIGHT;
        let (va, step_s) = (25.0, 0.01);
        let mut gust = DrydenGust::new(&params, va, step_s, 11).unwrap();
        let lags = params.length_m.map(|l| (l / va / step_s).round() as usize);
        let depth = lags.iter().copied().max().unwrap() + 1;
        let mut history = vec![Vector3::zeros(); depth];
        let (mut product, mut square) = ([0.0; 3], [0.0; 3]);
        let steps = 5_000_000;
        for k in 0..steps {
            let g = gust.step();
            history[k % depth] = g;
            if k >= depth {
                for i in 0..3 {
                    product[i] += g[i] * history[(k + depth - lags[i]) % depth][i];
                    square[i] += g[i] * g[i];
                }
            }
        }
        let expected = [(-1f64).exp(), 0.5 * (-1f64).exp(), 0.5 * (-1f64).exp()];
        for i in 0..3 {
            let rho = product[i] / square[i];
            assert!(
                (rho - expected[i]).abs() < 0.04,
                "component {i}: correlation {rho} at lag {} s, Dryden {}",
                lags[i] as f64 * step_s,
                expected[i]
            );
        }
    }

    #[test]
    fn zero_intensity_gives_zero_gust() {
        let mut gust = DrydenGust::new(&DrydenParams::NONE, 25.0, 0.001, 3).unwrap();
        for _ in 0..10_000 {
            assert_eq!(gust.step(), Vector3::zeros());
        }
    }

    #[test]
    fn same_seed_same_gusts_other_seed_other_gusts() {
        let mut a = DrydenGust::new(&DrydenParams::LIGHT, 25.0, 0.001, 42).unwrap();
        let mut b = DrydenGust::new(&DrydenParams::LIGHT, 25.0, 0.001, 42).unwrap();
        let mut c = DrydenGust::new(&DrydenParams::LIGHT, 25.0, 0.001, 43).unwrap();
        let mut differ = false;
        for _ in 0..1000 {
            let (ga, gb, gc) = (a.step(), b.step(), c.step());
            assert_eq!(ga, gb);
            differ |= ga != gc;
        }
        assert!(differ);
    }

    #[test]
    fn bad_inputs_are_rejected() {
        let mut p = DrydenParams::LIGHT;
        p.sigma_mps[1] = -1.0;
        assert_eq!(
            DrydenGust::new(&p, 25.0, 0.001, 0).unwrap_err(),
            WindError::BadIntensity(-1.0)
        );
        assert!(DrydenGust::new(&DrydenParams::LIGHT, 0.0, 0.001, 0).is_err());
        assert!(DrydenGust::new(&DrydenParams::LIGHT, 25.0, f64::NAN, 0).is_err());
    }
}
