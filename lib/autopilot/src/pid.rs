//! PID building blocks for the inner loops: a PI(D) with the derivative taken from a measured
//! rate (a rate gyro, not a differentiated error), output saturation, and anti-windup by
//! conditional integration.

/// `u = ff + kp e + ki integral(e) - kd rate`, saturated to `[min, max]`.
///
/// The integral uses the trapezoidal rule over the fixed step. Anti-windup by clamping: the
/// integrator does not move on a step where the output is saturated and the error would push it
/// further into saturation, so after saturation the loop recovers without overshoot from a
/// wound-up integrator. A caller can also hold the integrator for a step (`integrate = false`),
/// as the altitude loop does while its command is clipped to the altitude band. A block with
/// `ki = 0` keeps no integral. A non-finite result never enters the integrator.
///
/// The step must be a positive finite number; [`crate::Autopilot::new`] checks it.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain (per second).
    pub ki: f64,
    /// Rate-damping gain (multiplies the measured rate).
    pub kd: f64,
    /// Lowest output.
    pub min: f64,
    /// Highest output.
    pub max: f64,
    step_s: f64,
    integrator: f64,
    /// The error of the previous step; `None` right after construction or reset, so that the
    /// first trapezoid does not average with a made-up zero.
    previous_error: Option<f64>,
}

impl Pid {
    /// A block with the given gains, output range and step (s).
    pub fn new(kp: f64, ki: f64, kd: f64, min: f64, max: f64, step_s: f64) -> Self {
        Self {
            kp,
            ki,
            kd,
            min,
            max,
            step_s,
            integrator: 0.0,
            previous_error: None,
        }
    }

    /// One step: error `e`, measured rate `rate` of the controlled quantity, feed-forward `ff`.
    pub fn update(&mut self, e: f64, rate: f64, ff: f64) -> f64 {
        self.update_with(e, rate, ff, true)
    }

    /// One step, integrating only if `integrate`.
    pub fn update_with(&mut self, e: f64, rate: f64, ff: f64, integrate: bool) -> f64 {
        let previous = self.previous_error.unwrap_or(e);
        self.previous_error = Some(e);
        let candidate = if self.ki != 0.0 && integrate {
            self.integrator + 0.5 * self.step_s * (e + previous)
        } else {
            self.integrator
        };
        let unsaturated = ff + self.kp * e + self.ki * candidate - self.kd * rate;
        let output = unsaturated.clamp(self.min, self.max);
        let pushing_further = (unsaturated > self.max && e * self.ki > 0.0)
            || (unsaturated < self.min && e * self.ki < 0.0);
        if !pushing_further && candidate.is_finite() {
            self.integrator = candidate;
        }
        output
    }

    /// The integral state.
    pub fn integrator(&self) -> f64 {
        self.integrator
    }

    /// Clears the integral and the remembered error.
    pub fn reset(&mut self) {
        self.integrator = 0.0;
        self.previous_error = None;
    }
}

/// First-order washout (high-pass) s / (s + a), discretised with the bilinear transform: it passes
/// rate changes and blocks a steady rate, so a yaw damper does not fight a steady turn.
#[derive(Debug, Clone, PartialEq)]
pub struct Washout {
    c_in: f64,
    c_out: f64,
    previous_input: f64,
    previous_output: f64,
}

impl Washout {
    /// A washout with corner `corner_rps` (rad/s) at step `step_s`.
    pub fn new(corner_rps: f64, step_s: f64) -> Self {
        let k = 2.0 / step_s;
        Self {
            c_in: k / (k + corner_rps),
            c_out: (k - corner_rps) / (k + corner_rps),
            previous_input: 0.0,
            previous_output: 0.0,
        }
    }

    /// Filters one sample.
    pub fn update(&mut self, x: f64) -> f64 {
        let y = self.c_in * (x - self.previous_input) + self.c_out * self.previous_output;
        self.previous_input = x;
        self.previous_output = y;
        y
    }

    /// Starts the filter from a steady input `x` (zero output).
    pub fn reset(&mut self, x: f64) {
        self.previous_input = x;
        self.previous_output = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_saturates_and_integrator_does_not_wind_up() {
        let mut pid = Pid::new(1.0, 1.0, 0.0, -1.0, 1.0, 0.01);
        for _ in 0..1000 {
            assert_eq!(pid.update(10.0, 0.0, 0.0), 1.0);
        }
        // Ten seconds saturated left the integrator where saturation began: a reversed error
        // leaves saturation at once.
        assert!(pid.integrator() < 0.2, "integrator {}", pid.integrator());
        assert!(pid.update(-0.5, 0.0, 0.0) < 0.0);
    }

    #[test]
    fn pi_integrates_and_rate_damps() {
        let mut pid = Pid::new(2.0, 0.5, 0.3, -10.0, 10.0, 0.1);
        let mut u = 0.0;
        for _ in 0..10 {
            u = pid.update(1.0, 0.0, 0.0);
        }
        // kp e + ki * (ten steps of 0.1 s at e = 1) = 2 + 0.5 * 1.0.
        assert!((u - 2.5).abs() < 1e-12, "{u}");
        // Trapezoid from e = 1 to e = 0 adds 0.05; the rate term takes 0.3 off.
        assert!((pid.update(0.0, 1.0, 0.0) - (0.5 * 1.05 - 0.3)).abs() < 1e-12);
    }

    #[test]
    fn held_integrator_and_non_finite_errors_leave_the_integral_alone() {
        let mut pid = Pid::new(1.0, 1.0, 0.0, -10.0, 10.0, 0.1);
        pid.update(1.0, 0.0, 0.0);
        let before = pid.integrator();
        pid.update_with(1.0, 0.0, 0.0, false);
        assert_eq!(pid.integrator(), before);
        assert!(pid.update(f64::NAN, 0.0, 0.0).is_nan());
        assert_eq!(pid.integrator(), before);
        // A proportional-only block keeps no integral.
        let mut p_only = Pid::new(1.0, 0.0, 0.0, -10.0, 10.0, 0.1);
        for _ in 0..100 {
            p_only.update(1.0, 0.0, 0.0);
        }
        assert_eq!(p_only.integrator(), 0.0);
    }

    #[test]
    fn washout_passes_steps_and_blocks_steady_input() {
        let mut w = Washout::new(0.5, 0.005);
        let first = w.update(1.0);
        assert!(first > 0.99);
        let mut y = first;
        for _ in 0..4000 {
            y = w.update(1.0);
        }
        assert!(y.abs() < 1e-3, "{y}");
    }
}
