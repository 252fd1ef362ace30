//! The scenario's aircraft as plants: each trimmed straight and level at its start airspeed,
//! placed at its start position and course, riding the steady wind, with its own Dryden gusts
//! (seeded by the scenario's seed plus its index). The in-process run and the sim process build
//! their plants here, so both fly the same aircraft from the same start.

use crate::aircraft::{Aircraft, PlantError};
use crate::wind::{DrydenGust, DrydenParams, WindError, WindModel};
use aircraft_model::state::EulerAngles;
use aircraft_model::trim::{TrimError, TrimRequest, trim};
use shared::ActuatorCommand;
use shared::scenario::{GustLevel, Scenario};
use thiserror::Error;

/// Why an aircraft of the scenario could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FleetError {
    /// No trim for its start condition.
    #[error("vehicle {vehicle}: start trim: {source}")]
    Trim {
        /// The aircraft.
        vehicle: usize,
        /// Why.
        source: TrimError,
    },
    /// Its wind model could not be built.
    #[error("vehicle {vehicle}: wind: {source}")]
    Wind {
        /// The aircraft.
        vehicle: usize,
        /// Why.
        source: WindError,
    },
    /// The plant refused its start.
    #[error("vehicle {vehicle}: plant: {source}")]
    Plant {
        /// The aircraft.
        vehicle: usize,
        /// Why.
        source: PlantError,
    },
    /// No such aircraft in the scenario.
    #[error("vehicle {0} is not in the scenario")]
    NoSuchVehicle(usize),
}

/// The Dryden intensities of a scenario's gust level.
pub fn gust_params(level: GustLevel) -> DrydenParams {
    match level {
        GustLevel::None => DrydenParams::NONE,
        GustLevel::Light => DrydenParams::LIGHT,
        GustLevel::Moderate => DrydenParams::MODERATE,
    }
}

/// Aircraft `vehicle` of `scenario` at its start, and the trim controls it starts with.
pub fn start_plant(
    scenario: &Scenario,
    vehicle: usize,
) -> Result<(Aircraft, ActuatorCommand), FleetError> {
    let start = scenario
        .vehicles
        .get(vehicle)
        .ok_or(FleetError::NoSuchVehicle(vehicle))?;
    let t = trim(&scenario.aircraft, &TrimRequest::level(start.airspeed_mps))
        .map_err(|source| FleetError::Trim { vehicle, source })?;
    let mut initial = t.state;
    initial.position_ned_m = start.position_ned_m;
    initial.attitude = EulerAngles {
        roll_rad: t.euler.roll_rad,
        pitch_rad: t.euler.pitch_rad,
        yaw_rad: start.course_rad,
    }
    .to_quaternion();
    // In steady wind the trim's air-relative velocity rides on the wind.
    let wind_body = initial.unit_attitude().inverse() * scenario.wind.steady_ned_mps;
    initial.velocity_body_mps += wind_body;
    // The gust filters are set for the aircraft's start airspeed (Dryden's lengths over V).
    let gust = DrydenGust::new(
        &gust_params(scenario.wind.gusts),
        start.airspeed_mps,
        scenario.rates.physics_step_s,
        scenario.wind.seed.wrapping_add(vehicle as u64),
    )
    .map_err(|source| FleetError::Wind { vehicle, source })?;
    let wind = WindModel::new(scenario.wind.steady_ned_mps, gust)
        .map_err(|source| FleetError::Wind { vehicle, source })?;
    let plant = Aircraft::new(
        scenario.aircraft.clone(),
        initial,
        t.command,
        wind,
        scenario.rates.physics_step_s,
    )
    .map_err(|source| FleetError::Plant { vehicle, source })?;
    Ok((plant, t.command))
}
