//! The scenario's aircraft as plants: each trimmed straight and level at its start airspeed,
//! placed at its start position and course, riding the steady wind, with its own Dryden gusts
//! (seeded by the scenario's seed plus its index). The in-process run and the sim process build
//! their plants here, so both fly the same aircraft from the same start.

use crate::aircraft::{Aircraft, PlantError};
use crate::wind::{DrydenGust, DrydenParams, WindError, WindModel};
use aircraft_model::state::EulerAngles;
use aircraft_model::trim::{TrimError, TrimRequest, trim};
use shared::scenario::{GustLevel, Scenario};
use shared::{ActuatorCommand, VehicleState};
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
    /// The plant refused its start, or diverged in flight.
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

/// What an aircraft flies over one autopilot period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Controls {
    /// Its autopilot's command (refused and counted if not finite; the previous one is held).
    Command(ActuatorCommand),
    /// No command came in time: the previous one is held.
    Hold,
    /// No fresh command for too long: its start trim (the sim's fail-safe).
    Trim,
}

/// The plant node: every aircraft of a scenario, advanced one autopilot period at a time. Given
/// each aircraft's controls for the period, it returns nothing but its new states; it reads no
/// clock and opens no port. The sim process and the in-process run both fly this.
///
/// ```
/// use plant::fleet::{Controls, Fleet};
/// let scenario = shared::shipped::load("triangle").unwrap();
/// let mut fleet = Fleet::start(&scenario).unwrap();
/// let before = fleet.state(0);
/// fleet.fly_period(0, Controls::Trim).unwrap();
/// assert!(fleet.state(0).position_ned_m != before.position_ned_m);
/// ```
#[derive(Debug, Clone)]
pub struct Fleet {
    aircraft: Vec<Aircraft>,
    trims: Vec<ActuatorCommand>,
    steps_per_period: u64,
    refused: u64,
}

impl Fleet {
    /// Every aircraft of `scenario` at its start ([`start_plant`]).
    pub fn start(scenario: &Scenario) -> Result<Self, FleetError> {
        let (aircraft, trims) = (0..scenario.vehicles.len())
            .map(|i| start_plant(scenario, i))
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .unzip();
        Ok(Self {
            aircraft,
            trims,
            steps_per_period: scenario.rates.physics_steps_per_autopilot_period(),
            refused: 0,
        })
    }

    /// The number of aircraft.
    pub fn len(&self) -> usize {
        self.aircraft.len()
    }

    /// Whether the fleet has no aircraft (a validated scenario has at least one).
    pub fn is_empty(&self) -> bool {
        self.aircraft.is_empty()
    }

    /// Aircraft `i`'s state as its autopilot and the MPC see it.
    pub fn state(&self, i: usize) -> VehicleState {
        self.aircraft[i].vehicle_state()
    }

    /// Flies aircraft `i` one autopilot period under `controls`.
    pub fn fly_period(&mut self, i: usize, controls: Controls) -> Result<(), FleetError> {
        let command = match controls {
            Controls::Command(c) => Some(c),
            Controls::Hold => None,
            Controls::Trim => Some(self.trims[i]),
        };
        let applied = self.aircraft[i]
            .fly_period(command.as_ref(), self.steps_per_period)
            .map_err(|source| FleetError::Plant { vehicle: i, source })?;
        // A non-finite command cannot pass a sample's validation; one the plant still refuses
        // is counted and the previous one held.
        if command.is_some() && !applied {
            self.refused += 1;
        }
        Ok(())
    }

    /// Commands the plant refused so far.
    pub fn refused_commands(&self) -> u64 {
        self.refused
    }
}
