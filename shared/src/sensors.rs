//! The sensor suite an aircraft navigates by, as a scenario's `[sensors]` table gives it: what
//! is measured, how often, how late and how badly. The sensors themselves and the filter that
//! fuses them are in the `nav` crate; this is only the validated description.
//!
//! Noise figures are standard deviations of one sample. The defaults are a typical small UAV's,
//! from Beard & McLain, "Small Unmanned Aircraft", chapter 7: rate gyros 0.13 deg/s, accelerometers
//! 0.0025 g, absolute pressure 0.01 kPa (0.8 m of altitude), differential pressure 0.002 kPa (0.06
//! m/s of airspeed at 25 m/s), GPS 0.21 m horizontally and 0.40 m vertically with 0.05 m/s of
//! ground-speed noise, on top of a Gauss-Markov error of 1100 s correlation time, magnetometer
//! heading 0.3 deg. The Gauss-Markov part is taken as shared by the formation's receivers, a
//! few tens of metres apart under the same sky (2 m horizontally, 4 m vertically here), so it
//! moves the formation, not its shape; it starts at zero, as in their simulation.

use serde::{Deserialize, Serialize};

/// A time without GNSS fixes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Outage {
    /// When it starts (s of simulated time).
    pub at_s: f64,
    /// How long it lasts (s).
    pub duration_s: f64,
}

impl Outage {
    /// Whether `t_s` falls inside it.
    pub fn covers(&self, t_s: f64) -> bool {
        t_s >= self.at_s && t_s < self.at_s + self.duration_s
    }
}

/// The inertial measurement unit, sampled every autopilot period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuSpec {
    /// Rate-gyro white noise, each axis (deg/s).
    pub gyro_noise_dps: f64,
    /// Rate-gyro bias: each axis's constant bias is drawn from a normal of this deviation
    /// (deg/s).
    pub gyro_bias_dps: f64,
    /// Accelerometer white noise, each axis (m/s^2).
    pub accel_noise_mps2: f64,
    /// Accelerometer bias, drawn like the gyro's (m/s^2).
    pub accel_bias_mps2: f64,
}

impl Default for ImuSpec {
    fn default() -> Self {
        Self {
            gyro_noise_dps: 0.13,
            gyro_bias_dps: 0.5,
            accel_noise_mps2: 0.0025 * 9.81,
            accel_bias_mps2: 0.02,
        }
    }
}

/// The satellite navigation receiver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GnssSpec {
    /// Fixes per second; the period must be a whole number of autopilot periods.
    pub rate_hz: f64,
    /// Age of a fix when it arrives (s); a whole number of autopilot periods.
    pub latency_s: f64,
    /// Horizontal position noise, each axis (m).
    pub position_noise_m: f64,
    /// Vertical position noise (m).
    pub altitude_noise_m: f64,
    /// Velocity noise, each axis (m/s).
    pub velocity_noise_mps: f64,
    /// The slowly wandering error every receiver of the formation shares (the same satellites,
    /// ephemeris and atmosphere), horizontal, each axis: the stationary deviation of a
    /// first-order Gauss-Markov process (m).
    pub common_bias_m: f64,
    /// Its vertical deviation (m).
    pub common_bias_vertical_m: f64,
    /// Its correlation time (s).
    pub bias_time_s: f64,
    /// Times without fixes.
    pub outages: Vec<Outage>,
}

impl Default for GnssSpec {
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            latency_s: 0.1,
            position_noise_m: 0.21,
            altitude_noise_m: 0.40,
            velocity_noise_mps: 0.05,
            common_bias_m: 2.0,
            common_bias_vertical_m: 4.0,
            bias_time_s: 1100.0,
            outages: Vec::new(),
        }
    }
}

/// Pitot-static air data, sampled every autopilot period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AirDataSpec {
    /// Airspeed noise (m/s).
    pub airspeed_noise_mps: f64,
    /// Barometric altitude noise (m).
    pub baro_noise_m: f64,
    /// Barometric altitude bias, drawn from a normal of this deviation (m).
    pub baro_bias_m: f64,
}

impl Default for AirDataSpec {
    fn default() -> Self {
        Self {
            airspeed_noise_mps: 0.06,
            baro_noise_m: 0.8,
            baro_bias_m: 0.0,
        }
    }
}

/// The magnetometer, as a heading source.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MagnetometerSpec {
    /// Headings per second; the period must be a whole number of autopilot periods.
    pub rate_hz: f64,
    /// Heading noise (deg).
    pub heading_noise_deg: f64,
}

impl Default for MagnetometerSpec {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            heading_noise_deg: 0.3,
        }
    }
}

/// When the navigation filter's estimate stops being trusted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrustSpec {
    /// The estimate is untrustworthy once the filter's own horizontal position standard
    /// deviation exceeds this (m), and trusted again below half of it.
    pub position_std_max_m: f64,
}

impl Default for TrustSpec {
    fn default() -> Self {
        Self {
            position_std_max_m: 5.0,
        }
    }
}

/// The whole suite, the same on every aircraft; each aircraft's noise is its own stream of
/// `seed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorSpec {
    /// Seed of the noise and the biases.
    pub seed: u64,
    /// The IMU.
    pub imu: ImuSpec,
    /// The GNSS receiver.
    pub gnss: GnssSpec,
    /// Air data.
    pub air_data: AirDataSpec,
    /// The magnetometer.
    pub magnetometer: MagnetometerSpec,
    /// When the estimate is trusted.
    pub trust: TrustSpec,
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self {
            seed: 1,
            imu: ImuSpec::default(),
            gnss: GnssSpec::default(),
            air_data: AirDataSpec::default(),
            magnetometer: MagnetometerSpec::default(),
            trust: TrustSpec::default(),
        }
    }
}

/// What is wrong with one key of a [`SensorSpec`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorProblem {
    /// A noise, bias or time that must not be negative is, or is not a number.
    #[error("must be a finite number >= 0, got {0}")]
    Negative(f64),
    /// A rate that must be positive is not.
    #[error("must be a finite number > 0, got {0}")]
    NotPositive(f64),
    /// A period or latency that is not a whole number of autopilot periods.
    #[error(
        "gives {value_s} s, not a whole number of autopilot periods ({period_s} s): the sensors \
         are sampled once a period"
    )]
    NotWholePeriods {
        /// The period or latency (s).
        value_s: f64,
        /// The autopilot period (s).
        period_s: f64,
    },
}

/// Periods of `value_s` in `period_s`, if whole (to 1e-6 of a period).
pub fn whole_periods(value_s: f64, period_s: f64) -> Option<u64> {
    let r = value_s / period_s;
    (r.is_finite() && r >= 0.0 && (r - r.round()).abs() < 1e-6).then(|| r.round() as u64)
}

impl SensorSpec {
    /// Every key checked against an autopilot period of `period_s`; the first bad one is
    /// returned with its key below `[sensors]` (e.g. `gnss.rate_hz`).
    pub fn check(&self, period_s: f64) -> Result<(), (String, SensorProblem)> {
        let non_negative = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((key.to_string(), SensorProblem::Negative(v)))
            }
        };
        let i = &self.imu;
        non_negative("imu.gyro_noise_dps", i.gyro_noise_dps)?;
        non_negative("imu.gyro_bias_dps", i.gyro_bias_dps)?;
        non_negative("imu.accel_noise_mps2", i.accel_noise_mps2)?;
        non_negative("imu.accel_bias_mps2", i.accel_bias_mps2)?;
        let rate = |key: &str, hz: f64| {
            if !(hz.is_finite() && hz > 0.0) {
                return Err((key.to_string(), SensorProblem::NotPositive(hz)));
            }
            whole_periods(1.0 / hz, period_s)
                .filter(|&n| n >= 1)
                .map_or(
                    Err((
                        key.to_string(),
                        SensorProblem::NotWholePeriods {
                            value_s: 1.0 / hz,
                            period_s,
                        },
                    )),
                    |_| Ok(()),
                )
        };
        let g = &self.gnss;
        rate("gnss.rate_hz", g.rate_hz)?;
        non_negative("gnss.latency_s", g.latency_s)?;
        if whole_periods(g.latency_s, period_s).is_none() {
            return Err((
                "gnss.latency_s".into(),
                SensorProblem::NotWholePeriods {
                    value_s: g.latency_s,
                    period_s,
                },
            ));
        }
        non_negative("gnss.position_noise_m", g.position_noise_m)?;
        non_negative("gnss.altitude_noise_m", g.altitude_noise_m)?;
        non_negative("gnss.velocity_noise_mps", g.velocity_noise_mps)?;
        non_negative("gnss.common_bias_m", g.common_bias_m)?;
        non_negative("gnss.common_bias_vertical_m", g.common_bias_vertical_m)?;
        if !(g.bias_time_s.is_finite() && g.bias_time_s > 0.0) {
            return Err((
                "gnss.bias_time_s".into(),
                SensorProblem::NotPositive(g.bias_time_s),
            ));
        }
        for (k, o) in g.outages.iter().enumerate() {
            non_negative(&format!("gnss.outages[{k}].at_s"), o.at_s)?;
            non_negative(&format!("gnss.outages[{k}].duration_s"), o.duration_s)?;
        }
        let a = &self.air_data;
        non_negative("air_data.airspeed_noise_mps", a.airspeed_noise_mps)?;
        non_negative("air_data.baro_noise_m", a.baro_noise_m)?;
        non_negative("air_data.baro_bias_m", a.baro_bias_m)?;
        let m = &self.magnetometer;
        rate("magnetometer.rate_hz", m.rate_hz)?;
        non_negative("magnetometer.heading_noise_deg", m.heading_noise_deg)?;
        let t = self.trust.position_std_max_m;
        if !(t.is_finite() && t > 0.0) {
            return Err((
                "trust.position_std_max_m".into(),
                SensorProblem::NotPositive(t),
            ));
        }
        Ok(())
    }
}
