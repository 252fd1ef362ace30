//! Step-response figures of a recorded signal: rise time, overshoot and settling time, measured
//! from the samples (nothing is fitted or assumed about the loop's order).

use serde::Serialize;

/// Figures of one step from `initial` to `target` commanded at `step_time_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepFigures {
    /// 10 % to 90 % rise time (s); `None` if the signal never reached 90 % of the step.
    pub rise_time_s: Option<f64>,
    /// Peak excursion past the target, as a percentage of the step size (0 if none).
    pub overshoot_pct: f64,
    /// Time from the step until the signal last entered the band `target +- band` and stayed in it
    /// to the end of the record (s); `None` if it is outside the band at the end.
    pub settling_time_s: Option<f64>,
    /// The band used for settling.
    pub band: f64,
    /// Largest |signal - target| over the last second of the record.
    pub final_error: f64,
}

/// Measures a step in `(time, value)` samples. `wrap` maps a difference to its shortest form (for
/// angles; identity otherwise).
pub fn measure(
    samples: &[(f64, f64)],
    step_time_s: f64,
    initial: f64,
    target: f64,
    band: f64,
    wrap: impl Fn(f64) -> f64,
) -> StepFigures {
    let size = wrap(target - initial);
    let after: Vec<(f64, f64)> = samples
        .iter()
        .filter(|(t, _)| *t >= step_time_s)
        .map(|&(t, y)| (t - step_time_s, wrap(y - initial) / size))
        .collect();
    let first_at = |level: f64| after.iter().find(|(_, f)| *f >= level).map(|(t, _)| *t);
    let rise_time_s = match (first_at(0.1), first_at(0.9)) {
        (Some(t10), Some(t90)) => Some(t90 - t10),
        _ => None,
    };
    let peak = after
        .iter()
        .map(|(_, f)| *f)
        .fold(f64::NEG_INFINITY, f64::max);
    let overshoot_pct = ((peak - 1.0) * 100.0).max(0.0);
    let error = |y: f64| wrap(y - target).abs();
    let last_outside = samples
        .iter()
        .filter(|(t, _)| *t >= step_time_s)
        .rev()
        .find(|(_, y)| error(*y) > band)
        .map(|(t, _)| *t);
    let end = samples.last().map_or(step_time_s, |s| s.0);
    let settling_time_s = match last_outside {
        None => Some(0.0),
        Some(t) if t >= end => None,
        Some(t) => Some(t - step_time_s),
    };
    let final_error = samples
        .iter()
        .filter(|(t, _)| *t >= end - 1.0)
        .map(|(_, y)| error(*y))
        .fold(0.0, f64::max);
    StepFigures {
        rise_time_s,
        overshoot_pct,
        settling_time_s,
        band,
        final_error,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_step_figures() {
        // y = 1 - exp(-t/tau): rise time tau ln 9, no overshoot, 2 % settling at tau ln 50.
        let tau = 2.0;
        let samples: Vec<(f64, f64)> = (0..20_001)
            .map(|i| {
                let t = i as f64 * 0.001;
                (t, 1.0 - (-t / tau).exp())
            })
            .collect();
        let f = measure(&samples, 0.0, 0.0, 1.0, 0.02, |d| d);
        assert!((f.rise_time_s.unwrap() - tau * 9f64.ln()).abs() < 2e-3);
        assert_eq!(f.overshoot_pct, 0.0);
        assert!((f.settling_time_s.unwrap() - tau * 50f64.ln()).abs() < 2e-3);
    }

    #[test]
    fn overshoot_of_a_damped_oscillation() {
        // Second order, zeta = 0.5: overshoot exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 %.
        let (z, w) = (0.5f64, 2.0f64);
        let wd = w * (1.0 - z * z).sqrt();
        let samples: Vec<(f64, f64)> = (0..30_001)
            .map(|i| {
                let t = i as f64 * 0.001;
                let y = 1.0 - (-z * w * t).exp() * ((wd * t).cos() + z * w / wd * (wd * t).sin());
                (t, 10.0 + 5.0 * y)
            })
            .collect();
        let f = measure(&samples, 0.0, 10.0, 15.0, 0.1, |d| d);
        let expected = 100.0 * (-std::f64::consts::PI * z / (1.0 - z * z).sqrt()).exp();
        assert!(
            (f.overshoot_pct - expected).abs() < 0.05,
            "{}",
            f.overshoot_pct
        );
    }
}
