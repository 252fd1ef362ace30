//! What an airframe can fly, found by trimming it: the edges of its level flight, its steepest
//! steady climb, and whether it flies the corners of a planning envelope (the MPC's bounds).
//! Pure: each answer is a handful of trims.

use crate::trim::{TrimError, TrimRequest, trim};
use shared::AircraftParams;

/// The speeds the search looks between (m/s): below a small aircraft's stall and above what
/// its motor can reach.
const SEARCH_MPS: (f64, f64) = (1.0, 120.0);

/// How close a searched edge is found (m/s, or m/s of climb).
const RESOLUTION: f64 = 0.01;

/// The edges of an airframe's steady flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Slowest straight and level flight the wing holds (m/s).
    pub stall_speed_mps: f64,
    /// Fastest straight and level flight at full throttle (m/s).
    pub max_level_speed_mps: f64,
    /// The airspeed the climb is measured at (m/s).
    pub climb_airspeed_mps: f64,
    /// Steepest steady climb at `climb_airspeed_mps` (m/s of height).
    pub max_climb_rate_mps: f64,
}

/// Why an envelope could not be found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvelopeError {
    /// The airframe does not fly level at the speed the search starts from.
    #[error("it does not fly level at {airspeed_mps} m/s: {source}")]
    NoLevelFlight {
        /// The speed tried (m/s).
        airspeed_mps: f64,
        /// Why.
        #[source]
        source: TrimError,
    },
}

/// The envelope of `params`, searched outwards from level flight at `cruise_mps` (which it
/// must fly); the climb is measured there.
pub fn envelope(params: &AircraftParams, cruise_mps: f64) -> Result<Envelope, EnvelopeError> {
    trim(params, &TrimRequest::level(cruise_mps)).map_err(|source| {
        EnvelopeError::NoLevelFlight {
            airspeed_mps: cruise_mps,
            source,
        }
    })?;
    let level = |v: f64| trim(params, &TrimRequest::level(v)).is_ok();
    let climbs = |rate: f64| {
        let request = TrimRequest {
            airspeed_mps: cruise_mps,
            flight_path_rad: (rate / cruise_mps).asin(),
            turn_radius_m: None,
        };
        trim(params, &request).is_ok()
    };
    Ok(Envelope {
        stall_speed_mps: edge(cruise_mps, SEARCH_MPS.0, level),
        max_level_speed_mps: edge(cruise_mps, SEARCH_MPS.1, level),
        climb_airspeed_mps: cruise_mps,
        // Below the speed itself: a climb rate of Va is a vertical climb.
        max_climb_rate_mps: edge(0.0, cruise_mps * 0.99, climbs),
    })
}

/// The last value from `inside` (which `flies`) towards `outside` that still flies, by
/// bisection; `outside` itself if it flies.
fn edge(inside: f64, outside: f64, flies: impl Fn(f64) -> bool) -> f64 {
    if flies(outside) {
        return outside;
    }
    let (mut good, mut bad) = (inside, outside);
    while (bad - good).abs() > RESOLUTION {
        let mid = 0.5 * (good + bad);
        if flies(mid) {
            good = mid;
        } else {
            bad = mid;
        }
    }
    good
}

/// A corner of a planning envelope that an airframe cannot fly.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CornerError {
    /// Level flight at the fastest airspeed a plan may ask for.
    #[error("it cannot fly level at {airspeed_mps} m/s: {source}")]
    Fastest {
        /// The speed (m/s).
        airspeed_mps: f64,
        /// Why.
        #[source]
        source: TrimError,
    },
    /// The tightest turn a plan may ask for at the slowest airspeed.
    #[error("it cannot turn at {bank_deg:.1} deg of bank at {airspeed_mps} m/s: {source}")]
    SlowestTurn {
        /// The speed (m/s).
        airspeed_mps: f64,
        /// The bank (deg).
        bank_deg: f64,
        /// Why.
        #[source]
        source: TrimError,
    },
    /// The steepest climb a plan may ask for, at the airspeed it flies.
    #[error("it cannot climb {climb_rate_mps} m/s at {airspeed_mps} m/s: {source}")]
    Climb {
        /// The climb rate (m/s).
        climb_rate_mps: f64,
        /// The speed (m/s).
        airspeed_mps: f64,
        /// Why.
        #[source]
        source: TrimError,
    },
}

/// The corners of a planning envelope, each one a steady flight the airframe must hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corners {
    /// Lowest airspeed a plan may ask for (m/s).
    pub airspeed_min_mps: f64,
    /// Highest airspeed a plan may ask for (m/s).
    pub airspeed_max_mps: f64,
    /// Steepest bank a plan may ask for (rad).
    pub bank_max_rad: f64,
    /// Fastest climb a plan may ask for (m/s).
    pub climb_rate_max_mps: f64,
    /// The airspeed the aircraft flies its route at (m/s), where the climb is checked.
    pub cruise_mps: f64,
}

/// Whether `params` flies every corner of `corners`: level at the fastest airspeed, the
/// steepest bank at the slowest, and the fastest climb at cruise.
pub fn check_corners(params: &AircraftParams, corners: &Corners) -> Result<(), CornerError> {
    let c = corners;
    trim(params, &TrimRequest::level(c.airspeed_max_mps)).map_err(|source| {
        CornerError::Fastest {
            airspeed_mps: c.airspeed_max_mps,
            source,
        }
    })?;
    let v = c.airspeed_min_mps;
    let radius_m = v * v / (params.gravity_mps2 * c.bank_max_rad.tan());
    let turn = TrimRequest {
        airspeed_mps: v,
        flight_path_rad: 0.0,
        turn_radius_m: Some(radius_m),
    };
    trim(params, &turn).map_err(|source| CornerError::SlowestTurn {
        airspeed_mps: v,
        bank_deg: c.bank_max_rad.to_degrees(),
        source,
    })?;
    let climb = TrimRequest {
        airspeed_mps: c.cruise_mps,
        flight_path_rad: (c.climb_rate_max_mps / c.cruise_mps)
            .clamp(-1.0, 1.0)
            .asin(),
        turn_radius_m: None,
    };
    trim(params, &climb).map_err(|source| CornerError::Climb {
        climb_rate_mps: c.climb_rate_max_mps,
        airspeed_mps: c.cruise_mps,
        source,
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_aerosonde_envelope_brackets_the_band_it_was_checked_over() {
        let e = envelope(&AircraftParams::aerosonde(), 25.0).unwrap();
        // Level at 35 m/s takes 0.94 throttle; the motor gives a little more.
        assert!(
            e.max_level_speed_mps > 35.0 && e.max_level_speed_mps < 45.0,
            "{e:?}"
        );
        assert!(e.stall_speed_mps < 18.0 && e.stall_speed_mps > 5.0, "{e:?}");
        assert!(e.max_climb_rate_mps > 5.0, "{e:?}");
        // Each edge is an edge: a step past it does not fly.
        let p = AircraftParams::aerosonde();
        assert!(
            trim(
                &p,
                &TrimRequest::level(e.max_level_speed_mps + 2.0 * RESOLUTION)
            )
            .is_err()
        );
        assert!(
            trim(
                &p,
                &TrimRequest::level(e.stall_speed_mps - 2.0 * RESOLUTION)
            )
            .is_err()
        );
    }

    #[test]
    fn a_weaker_motor_fails_the_fastest_corner_and_says_so() {
        let corners = Corners {
            airspeed_min_mps: 18.0,
            airspeed_max_mps: 35.0,
            bank_max_rad: 30f64.to_radians(),
            climb_rate_max_mps: 5.0,
            cruise_mps: 25.0,
        };
        assert_eq!(
            check_corners(&AircraftParams::aerosonde(), &corners),
            Ok(())
        );
        let mut weak = AircraftParams::aerosonde();
        weak.propulsion.max_voltage_v *= 0.8;
        let e = check_corners(&weak, &corners).unwrap_err();
        assert!(matches!(e, CornerError::Fastest { .. }), "{e}");
        assert!(e.to_string().contains("throttle"), "{e}");
        let slower = envelope(&weak, 25.0).unwrap();
        assert!(slower.max_level_speed_mps < 35.0, "{slower:?}");
    }
}
