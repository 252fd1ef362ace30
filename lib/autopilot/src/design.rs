//! Gain design by successive loop closure (Beard & McLain chapter 6): every gain follows from the
//! transfer functions at a design trim and a few design parameters (natural frequency, damping,
//! bandwidth separation), each documented in [`DesignParams`].

use aircraft_model::linear::{LinearModel, TransferFunctions, u as input, x as state};
use aircraft_model::trim::{Trim, TrimError, TrimRequest, trim};
use nalgebra::{Matrix4, Vector4};
use serde::{Deserialize, Serialize};
use shared::{AircraftParams, AltitudeLoopModel};
use thiserror::Error;

/// The choices a control engineer makes; the gains follow from them and the aircraft model.
/// Deserialisable, with every field defaulted, so that a scenario can override a few.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DesignParams {
    /// Airspeed of the design trim (m/s).
    pub design_airspeed_mps: f64,
    /// Roll loop natural frequency (rad/s). The open-loop roll pole of the Aerosonde sits near
    /// -22 rad/s at 25 m/s; 15 rad/s with the damping below keeps the aileron unsaturated for
    /// bank errors up to about 25 deg.
    pub roll_natural_frequency_rps: f64,
    /// Roll loop damping ratio.
    pub roll_damping: f64,
    /// Course loop bandwidth separation: omega_chi = omega_phi / this (Beard & McLain suggest 5..10
    /// or more; the course loop must be much slower than the roll loop it commands).
    pub course_bandwidth_separation: f64,
    /// Course loop damping ratio.
    pub course_damping: f64,
    /// Dutch-roll damping ratio the yaw damper aims for (open loop about 0.24), on the linear
    /// lateral model without the washout (which only acts below its corner frequency, well under
    /// the Dutch-roll frequency of about 4.8 rad/s).
    pub dutch_roll_damping: f64,
    /// Yaw-damper washout corner (rad/s): rates slower than this (steady turns) pass undamped.
    pub yaw_washout_rps: f64,
    /// Pitch loop natural frequency (rad/s).
    pub pitch_natural_frequency_rps: f64,
    /// Pitch loop damping ratio.
    pub pitch_damping: f64,
    /// Altitude loop bandwidth separation: omega_h = omega_theta / this.
    pub altitude_bandwidth_separation: f64,
    /// Altitude loop damping ratio.
    pub altitude_damping: f64,
    /// Airspeed-from-throttle loop natural frequency (rad/s).
    pub airspeed_natural_frequency_rps: f64,
    /// Airspeed loop damping ratio.
    pub airspeed_damping: f64,
    /// Bank command limit (rad).
    pub bank_limit_rad: f64,
    /// Pitch command limit (rad).
    pub pitch_limit_rad: f64,
    /// Sizes the altitude band, the half-width around the current altitude to which the altitude
    /// command is held: the band is the altitude error at which the proportional term asks for
    /// this much extra pitch (rad), `band = angle / altitude_kp`. Outside the band the altitude
    /// integrator waits, so a large altitude change becomes a climb at about this flight-path
    /// angle, not a pitch-up to the limit with a wound-up integrator.
    pub altitude_band_climb_angle_rad: f64,
}

impl Default for DesignParams {
    fn default() -> Self {
        Self {
            design_airspeed_mps: 25.0,
            roll_natural_frequency_rps: 15.0,
            roll_damping: 0.9,
            course_bandwidth_separation: 15.0,
            course_damping: 1.0,
            dutch_roll_damping: 0.5,
            yaw_washout_rps: 0.5,
            pitch_natural_frequency_rps: 15.0,
            pitch_damping: 0.707,
            altitude_bandwidth_separation: 20.0,
            altitude_damping: 1.0,
            airspeed_natural_frequency_rps: 1.0,
            airspeed_damping: 1.0,
            bank_limit_rad: 30f64.to_radians(),
            pitch_limit_rad: 30f64.to_radians(),
            altitude_band_climb_angle_rad: 8f64.to_radians(),
        }
    }
}

/// The gains of every loop, and what they were derived from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gains {
    /// Roll: aileron = kp (phi_c - phi) - kd p.
    pub roll_kp: f64,
    /// Roll rate damping.
    pub roll_kd: f64,
    /// Roll-loop damping ratio achieved: the requested one, or more where the open loop already
    /// damps more than asked (the rate gain is never negative).
    pub roll_damping_achieved: f64,
    /// Course: phi_c = kp (chi_c - chi) + ki integral.
    pub course_kp: f64,
    /// Course integral gain.
    pub course_ki: f64,
    /// Yaw damper: rudder = -kr washout(r).
    pub yaw_damper_kr: f64,
    /// Pitch: elevator = kp (theta_c - theta) - kd q.
    pub pitch_kp: f64,
    /// Pitch rate damping.
    pub pitch_kd: f64,
    /// DC gain theta / theta_c of the closed pitch loop.
    pub pitch_dc_gain: f64,
    /// Altitude: theta_c = kp (h_c - h) + ki integral.
    pub altitude_kp: f64,
    /// Altitude integral gain.
    pub altitude_ki: f64,
    /// Half-width of the altitude band (m), from `altitude_band_climb_angle_rad`.
    pub altitude_band_m: f64,
    /// Airspeed: throttle = kp (Va_c - Va) + ki integral (plus trim throttle).
    pub airspeed_kp: f64,
    /// Airspeed integral gain.
    pub airspeed_ki: f64,
    /// Dutch-roll damping the yaw damper achieves on the linear model.
    pub dutch_roll_damping_achieved: f64,
    /// The transfer functions the design used.
    pub transfer_functions: TransferFunctions,
}

/// Why a design failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DesignError {
    /// The design trim could not be found.
    #[error("design trim: {0}")]
    Trim(#[from] TrimError),
    /// A design parameter is not a positive finite number.
    #[error("design parameter `{name}` must be a finite number > 0, got {value}")]
    BadParameter {
        /// Which parameter.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A limit is out of its physical range.
    #[error("design parameter `{name}` must be below {max}, got {value}")]
    TooLarge {
        /// Which parameter.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Its upper bound.
        max: f64,
    },
    /// A control has (next to) no effect on the quantity its loop controls, so no gain can
    /// close the loop.
    #[error("the {0} has no authority in the aircraft model (transfer-function gain {1:e})")]
    NoAuthority(&'static str, f64),
    /// The design produced a gain that is not a finite number.
    #[error("gain `{0}` came out non-finite")]
    NonFiniteGain(&'static str),
    /// The yaw damper cannot reach the requested Dutch-roll damping.
    #[error("yaw damper cannot reach Dutch-roll damping {wanted}; best {best}")]
    DutchRollUnreachable {
        /// Requested damping.
        wanted: f64,
        /// Best found.
        best: f64,
    },
}

/// Damping ratio of the lightly damped oscillatory pair (the Dutch roll) of the lateral
/// (v, p, r, phi) block closed with rudder = -k r.
fn dutch_roll_damping(a: &Matrix4<f64>, b_rudder: &Vector4<f64>, k: f64) -> Option<f64> {
    let mut closed = *a;
    // Column of r (index 2 in (v, p, r, phi)).
    for i in 0..4 {
        closed[(i, 2)] -= b_rudder[i] * k;
    }
    closed
        .complex_eigenvalues()
        .iter()
        .filter(|e| e.im.abs() > 1e-6)
        .map(|e| -e.re / e.norm())
        .reduce(f64::min)
}

/// Refuses a model in which the aileron, the elevator or the throttle has no effect on what its
/// loop controls: every gain divides by that effect. (Usually the trim fails first; this catches
/// the aircraft that trims without the control.)
fn check_authority(tf: &TransferFunctions) -> Result<(), DesignError> {
    // Effectiveness below this (1/s^2 per rad, m/s^2 per throttle) is none: the Aerosonde's are
    // 8 to 131.
    const MIN_AUTHORITY: f64 = 1e-6;
    for (control, gain) in [
        ("aileron (roll)", tf.a_phi2),
        ("elevator (pitch)", tf.a_theta3),
        ("throttle (airspeed)", tf.a_v2),
    ] {
        if gain.is_nan() || gain.abs() < MIN_AUTHORITY {
            return Err(DesignError::NoAuthority(control, gain));
        }
    }
    Ok(())
}

/// Designs every gain at the trim for `design`.
pub fn design(
    params: &AircraftParams,
    design: &DesignParams,
) -> Result<(Gains, Trim), DesignError> {
    let checks = [
        ("design_airspeed_mps", design.design_airspeed_mps),
        (
            "roll_natural_frequency_rps",
            design.roll_natural_frequency_rps,
        ),
        ("roll_damping", design.roll_damping),
        (
            "course_bandwidth_separation",
            design.course_bandwidth_separation,
        ),
        ("course_damping", design.course_damping),
        ("dutch_roll_damping", design.dutch_roll_damping),
        ("yaw_washout_rps", design.yaw_washout_rps),
        (
            "pitch_natural_frequency_rps",
            design.pitch_natural_frequency_rps,
        ),
        ("pitch_damping", design.pitch_damping),
        (
            "altitude_bandwidth_separation",
            design.altitude_bandwidth_separation,
        ),
        ("altitude_damping", design.altitude_damping),
        (
            "airspeed_natural_frequency_rps",
            design.airspeed_natural_frequency_rps,
        ),
        ("airspeed_damping", design.airspeed_damping),
        ("bank_limit_rad", design.bank_limit_rad),
        ("pitch_limit_rad", design.pitch_limit_rad),
        (
            "altitude_band_climb_angle_rad",
            design.altitude_band_climb_angle_rad,
        ),
    ];
    for (name, value) in checks {
        if !value.is_finite() || value <= 0.0 {
            return Err(DesignError::BadParameter { name, value });
        }
    }
    let half_pi = std::f64::consts::FRAC_PI_2;
    let upper = [
        ("roll_damping", design.roll_damping, 10.0),
        ("course_damping", design.course_damping, 10.0),
        ("dutch_roll_damping", design.dutch_roll_damping, 1.0),
        ("pitch_damping", design.pitch_damping, 10.0),
        ("altitude_damping", design.altitude_damping, 10.0),
        ("airspeed_damping", design.airspeed_damping, 10.0),
        ("bank_limit_rad", design.bank_limit_rad, half_pi),
        ("pitch_limit_rad", design.pitch_limit_rad, half_pi),
        (
            "altitude_band_climb_angle_rad",
            design.altitude_band_climb_angle_rad,
            design.pitch_limit_rad,
        ),
    ];
    for (name, value, max) in upper {
        if value >= max {
            return Err(DesignError::TooLarge { name, value, max });
        }
    }
    let t = trim(params, &TrimRequest::level(design.design_airspeed_mps))?;
    let tf = TransferFunctions::at(params, &t);
    let va = design.design_airspeed_mps;
    let g = params.gravity_mps2;
    check_authority(&tf)?;

    // Roll: phi/delta_a = a_phi2 / (s (s + a_phi1)); closing delta_a = kp e - kd p gives
    // s^2 + (a_phi1 + a_phi2 kd) s + a_phi2 kp. Where the open loop already damps more than asked,
    // no rate feedback is added (kd is never negative).
    let (w_phi, z_phi) = (design.roll_natural_frequency_rps, design.roll_damping);
    let roll_kp = w_phi * w_phi / tf.a_phi2;
    let roll_kd = ((2.0 * z_phi * w_phi - tf.a_phi1) / tf.a_phi2).max(0.0);
    let roll_damping_achieved = (tf.a_phi1 + tf.a_phi2 * roll_kd) / (2.0 * w_phi);

    // Course: chi/phi = (g/Va)/s with the roll loop taken as unity; PI gives
    // s^2 + (g/Va) kp s + (g/Va) ki.
    let w_chi = w_phi / design.course_bandwidth_separation;
    let course_kp = 2.0 * design.course_damping * w_chi * va / g;
    let course_ki = w_chi * w_chi * va / g;

    // Yaw damper: the rudder gain that gives the Dutch roll the requested damping on the
    // linearised lateral model (v, p, r, phi), found by bisection. The sign follows the rudder's
    // yaw effectiveness so that the feedback always opposes the yaw rate.
    let lin = LinearModel::at(params, &t);
    let lat_idx = [state::V, state::P, state::R, state::PHI];
    let a_lat = Matrix4::from_fn(|i, j| lin.a[(lat_idx[i], lat_idx[j])]);
    let b_rudder = Vector4::from_fn(|i, _| lin.b[(lat_idx[i], input::RUDDER)]);
    // rudder = -k r puts -b k into the r column; it damps where b_r k > 0.
    let direction = b_rudder[2].signum();
    let wanted = design.dutch_roll_damping;
    // Past critical damping the pair turns real: reported as damping 1.
    let zeta_at = |k: f64| dutch_roll_damping(&a_lat, &b_rudder, direction * k).unwrap_or(1.0);
    // Scan out from zero for the first gain that reaches the damping, then bisect that bracket:
    // the smallest such gain, since more rudder feedback than needed only slows the spiral mode.
    let scan_step = 0.01;
    let mut best = zeta_at(0.0);
    let mut bracket = None;
    if best >= wanted {
        bracket = Some((0.0, 0.0));
    } else {
        for i in 1..=500 {
            let k = i as f64 * scan_step;
            let z = zeta_at(k);
            best = best.max(z);
            if z >= wanted {
                bracket = Some((k - scan_step, k));
                break;
            }
        }
    }
    let Some((mut lo, mut hi)) = bracket else {
        return Err(DesignError::DutchRollUnreachable { wanted, best });
    };
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if zeta_at(mid) < wanted {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let yaw_damper_kr = direction * hi;
    let dutch_roll_damping_achieved = zeta_at(hi);

    // Pitch: theta/delta_e = a_theta3 / (s^2 + a_theta1 s + a_theta2); delta_e = kp e - kd q
    // gives s^2 + (a_theta1 + a_theta3 kd) s + (a_theta2 + a_theta3 kp).
    let (w_th, z_th) = (design.pitch_natural_frequency_rps, design.pitch_damping);
    let pitch_kp = (w_th * w_th - tf.a_theta2) / tf.a_theta3;
    let pitch_kd = (2.0 * z_th * w_th - tf.a_theta1) / tf.a_theta3;
    let pitch_dc_gain = pitch_kp * tf.a_theta3 / (tf.a_theta2 + pitch_kp * tf.a_theta3);

    // Altitude: h/theta_c = K_dc Va / s; PI gives s^2 + K Va kp s + K Va ki.
    let w_h = w_th / design.altitude_bandwidth_separation;
    let altitude_kp = 2.0 * design.altitude_damping * w_h / (pitch_dc_gain * va);
    let altitude_ki = w_h * w_h / (pitch_dc_gain * va);
    let altitude_band_m = design.altitude_band_climb_angle_rad / altitude_kp;

    // Airspeed: Va/delta_t = a_V2 / (s + a_V1); PI gives s^2 + (a_V1 + a_V2 kp) s + a_V2 ki.
    let (w_v, z_v) = (
        design.airspeed_natural_frequency_rps,
        design.airspeed_damping,
    );
    let airspeed_kp = (2.0 * z_v * w_v - tf.a_v1) / tf.a_v2;
    let airspeed_ki = w_v * w_v / tf.a_v2;

    let gains = [
        ("roll_kp", roll_kp),
        ("roll_kd", roll_kd),
        ("course_kp", course_kp),
        ("course_ki", course_ki),
        ("yaw_damper_kr", yaw_damper_kr),
        ("pitch_kp", pitch_kp),
        ("pitch_kd", pitch_kd),
        ("pitch_dc_gain", pitch_dc_gain),
        ("altitude_kp", altitude_kp),
        ("altitude_ki", altitude_ki),
        ("altitude_band_m", altitude_band_m),
        ("airspeed_kp", airspeed_kp),
        ("airspeed_ki", airspeed_ki),
    ];
    if let Some((name, _)) = gains.iter().find(|(_, g)| !g.is_finite()) {
        return Err(DesignError::NonFiniteGain(name));
    }
    Ok((
        Gains {
            roll_kp,
            roll_kd,
            roll_damping_achieved,
            course_kp,
            course_ki,
            yaw_damper_kr,
            pitch_kp,
            pitch_kd,
            pitch_dc_gain,
            altitude_kp,
            altitude_ki,
            altitude_band_m,
            airspeed_kp,
            airspeed_ki,
            dutch_roll_damping_achieved,
            transfer_functions: tf,
        },
        t,
    ))
}

/// The autopilot's closed altitude loop as the MPC's guidance model takes it: natural frequency
/// omega_theta / separation, its damping, and the band of the design for `params`. The launcher
/// computes it once and hands it to the MPC as data.
pub fn altitude_loop_model(
    params: &AircraftParams,
    design_params: &DesignParams,
) -> Result<AltitudeLoopModel, DesignError> {
    let (gains, _) = design(params, design_params)?;
    Ok(AltitudeLoopModel {
        natural_frequency_rps: design_params.pitch_natural_frequency_rps
            / design_params.altitude_bandwidth_separation,
        damping: design_params.altitude_damping,
        band_m: gains.altitude_band_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_loop_poles_land_where_designed() {
        let p = AircraftParams::aerosonde();
        let d = DesignParams::default();
        let (g, _) = design(&p, &d).unwrap();
        let tf = g.transfer_functions;
        // Roll: a_phi2 kp = omega^2.
        let w = d.roll_natural_frequency_rps;
        assert!((tf.a_phi2 * g.roll_kp - w * w).abs() < 1e-9);
        // Pitch: a_theta2 + a_theta3 kp = omega^2 and a_theta1 + a_theta3 kd = 2 zeta omega.
        let w = d.pitch_natural_frequency_rps;
        assert!((tf.a_theta2 + tf.a_theta3 * g.pitch_kp - w * w).abs() < 1e-9);
        assert!((tf.a_theta1 + tf.a_theta3 * g.pitch_kd - 2.0 * d.pitch_damping * w).abs() < 1e-9);
        // Signs: nose-up needs negative elevator on this aircraft.
        assert!(g.pitch_kp < 0.0 && g.roll_kp > 0.0);
        assert!(g.pitch_dc_gain > 0.0 && g.pitch_dc_gain < 1.0);
        assert!((g.dutch_roll_damping_achieved - d.dutch_roll_damping).abs() < 1e-6);
        assert!(g.roll_damping_achieved >= d.roll_damping - 1e-12);
        // The band: the P term at its edge asks for the design climb angle.
        assert!(
            (g.altitude_kp * g.altitude_band_m - d.altitude_band_climb_angle_rad).abs() < 1e-12
        );
        assert!(g.airspeed_kp > 0.0 && g.airspeed_ki > 0.0);
    }

    #[test]
    fn bad_design_parameters_are_refused() {
        let p = AircraftParams::aerosonde();
        let d = DesignParams {
            pitch_damping: -1.0,
            ..DesignParams::default()
        };
        assert_eq!(
            design(&p, &d).unwrap_err(),
            DesignError::BadParameter {
                name: "pitch_damping",
                value: -1.0
            }
        );
        let d = DesignParams {
            bank_limit_rad: 3.0,
            ..DesignParams::default()
        };
        assert!(matches!(
            design(&p, &d),
            Err(DesignError::TooLarge {
                name: "bank_limit_rad",
                ..
            })
        ));
        // A control without effect: refused before any gain divides by it.
        let (_, t) = design(&p, &DesignParams::default()).unwrap();
        let mut tf = TransferFunctions::at(&p, &t);
        assert_eq!(check_authority(&tf), Ok(()));
        tf.a_phi2 = 0.0;
        assert_eq!(
            check_authority(&tf),
            Err(DesignError::NoAuthority("aileron (roll)", 0.0))
        );
        tf.a_phi2 = f64::NAN;
        assert!(check_authority(&tf).is_err());
    }
}
