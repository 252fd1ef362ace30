//! The scenario's aircraft as plants: each trimmed straight and level at its start airspeed,
//! placed at its start position and course, riding the steady wind, with its own Dryden gusts
//! (seeded by the scenario's seed plus its index). The in-process run and the sim process build
//! their plants here, so both fly the same aircraft from the same start.

use crate::aircraft::{Aircraft, Checkpoint, PlantError};
use crate::wind::{DrydenGust, DrydenParams, GustState, WindError, WindModel};
use aircraft_model::state::{EulerAngles, RigidBodyState};
use aircraft_model::trim::{TrimError, TrimRequest, trim};
use nalgebra::{Quaternion, Vector3};
use nav::{NavHealth, Navigator, Truth};
use shared::samples::{PlantCheckpointSample, Stamp};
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
    /// A fleet with sensors cannot resume from plant checkpoints: its navigation filters are
    /// not in them.
    #[error(
        "vehicle {0}: a plant with [sensors] cannot be resumed from its checkpoint (the \
         navigation filter's state is not in it)"
    )]
    NavigationNotCheckpointed(usize),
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
    let airframe = scenario
        .airframes
        .get(vehicle)
        .ok_or(FleetError::NoSuchVehicle(vehicle))?;
    // The plant starts trimmed for what it is, not for what its controllers think it is.
    let t = trim(&airframe.plant, &TrimRequest::level(start.airspeed_mps))
        .map_err(|source| FleetError::Trim { vehicle, source })?;
    let mut initial = t.state;
    initial.position_ned_m = start.position_ned_m;
    initial.attitude = EulerAngles {
        roll_rad: t.euler.roll_rad,
        pitch_rad: t.euler.pitch_rad,
        yaw_rad: start.heading_rad,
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
        airframe.plant.clone(),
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
    /// One navigation unit per aircraft with `[sensors]`; empty without: the controllers read
    /// the truth.
    navigators: Vec<Navigator>,
    steps_per_period: u64,
    refused: u64,
}

impl Fleet {
    /// Every aircraft of `scenario` at its start ([`start_plant`]).
    pub fn start(scenario: &Scenario) -> Result<Self, FleetError> {
        let (aircraft, trims): (Vec<Aircraft>, Vec<ActuatorCommand>) = (0..scenario.vehicles.len())
            .map(|i| start_plant(scenario, i))
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .unzip();
        let navigators = match &scenario.sensors {
            None => Vec::new(),
            Some(spec) => aircraft
                .iter()
                .enumerate()
                .map(|(i, a)| {
                    Navigator::new(
                        spec,
                        i,
                        &a.vehicle_state(),
                        a.params().gravity_mps2,
                        scenario.rates.autopilot_period_s,
                    )
                })
                .collect(),
        };
        Ok(Self {
            aircraft,
            trims,
            navigators,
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

    /// Aircraft `i`'s state as its autopilot and the MPC see it: its navigation unit's
    /// estimate with `[sensors]`, else the truth.
    pub fn state(&self, i: usize) -> VehicleState {
        match self.navigators.get(i) {
            Some(nav) => nav.estimate(),
            None => self.aircraft[i].vehicle_state(),
        }
    }

    /// Aircraft `i`'s true state.
    pub fn truth(&self, i: usize) -> VehicleState {
        self.aircraft[i].vehicle_state()
    }

    /// Whether the aircraft navigate by sensors (`[sensors]`) rather than the truth.
    pub fn has_sensors(&self) -> bool {
        !self.navigators.is_empty()
    }

    /// Whether aircraft `i`'s estimate can be flown on (always, without sensors).
    pub fn nav_trusted(&self, i: usize) -> bool {
        self.navigators
            .get(i)
            .is_none_or(|n| n.health() == NavHealth::Trusted)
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
        if let Some(nav) = self.navigators.get_mut(i) {
            let a = &self.aircraft[i];
            let fm = a.forces_moments();
            let specific_force_body_mps2 =
                (fm.total.force_body_n - fm.gravity_body_n) / a.params().mass_kg;
            nav.step(&Truth {
                state: a.vehicle_state(),
                specific_force_body_mps2,
            });
        }
        Ok(())
    }

    /// Commands the plant refused so far.
    pub fn refused_commands(&self) -> u64 {
        self.refused
    }

    /// Aircraft `i`'s checkpoint as a sample stamped `stamp`: everything a restarted sim needs
    /// to fly it on exactly as this one would ([`Fleet::restore`]).
    pub fn checkpoint(&self, i: usize, stamp: Stamp) -> PlantCheckpointSample {
        let c = self.aircraft[i].checkpoint();
        let words = |v: u128| [v as u64, (v >> 64) as u64];
        let [s0, s1] = words(c.gust.rng_state);
        let [t0, t1] = words(c.gust.rng_stream);
        let q = c.state.attitude;
        PlantCheckpointSample {
            stamp,
            vehicle: i as u32,
            reserved: 0,
            steps: c.steps,
            position_ned_m: c.state.position_ned_m.into(),
            velocity_body_mps: c.state.velocity_body_mps.into(),
            attitude: [q.w, q.i, q.j, q.k],
            omega_body_rps: c.state.omega_body_rps.into(),
            command: [
                c.command.elevator_rad,
                c.command.aileron_rad,
                c.command.rudder_rad,
                c.command.throttle,
            ],
            gust_filters: c.gust.filters,
            gust_body_mps: c.gust.gust_body_mps,
            rng: [s0, s1, t0, t1],
        }
    }

    /// Puts the aircraft of `sample` where its checkpoint says (a fleet built from the same
    /// scenario then flies on exactly as the one that made it would have).
    pub fn restore(&mut self, sample: &PlantCheckpointSample) -> Result<(), FleetError> {
        let i = sample.vehicle as usize;
        if self.has_sensors() {
            return Err(FleetError::NavigationNotCheckpointed(i));
        }
        let plant = self
            .aircraft
            .get_mut(i)
            .ok_or(FleetError::NoSuchVehicle(i))?;
        let word = |lo: u64, hi: u64| u128::from(lo) | (u128::from(hi) << 64);
        let [w, x, y, z] = sample.attitude;
        let [elevator_rad, aileron_rad, rudder_rad, throttle] = sample.command;
        let checkpoint = Checkpoint {
            state: RigidBodyState {
                position_ned_m: Vector3::from(sample.position_ned_m),
                velocity_body_mps: Vector3::from(sample.velocity_body_mps),
                attitude: Quaternion::new(w, x, y, z),
                omega_body_rps: Vector3::from(sample.omega_body_rps),
            },
            command: ActuatorCommand {
                elevator_rad,
                aileron_rad,
                rudder_rad,
                throttle,
            },
            steps: sample.steps,
            gust: GustState {
                filters: sample.gust_filters,
                gust_body_mps: sample.gust_body_mps,
                rng_state: word(sample.rng[0], sample.rng[1]),
                rng_stream: word(sample.rng[2], sample.rng[3]),
            },
        };
        plant
            .restore(&checkpoint)
            .map_err(|source| FleetError::Plant { vehicle: i, source })
    }

    /// Flies aircraft `i` `periods` periods with no command coming: the controls in force for
    /// the first `hold_periods`, then its trim. This is the sim's own rule for an aircraft
    /// whose commands stop (its fail-safe): how a restarted sim flies the aircraft over the
    /// time it was down.
    pub fn coast(&mut self, i: usize, periods: u64, hold_periods: u64) -> Result<(), FleetError> {
        for p in 0..periods {
            let controls = if p < hold_periods {
                Controls::Hold
            } else {
                Controls::Trim
            };
            self.fly_period(i, controls)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::SimTime;

    fn stamp(k: u64) -> Stamp {
        Stamp {
            seq: k,
            sim_time: SimTime::from_nanos(k * 5_000_000),
            ..Stamp::default()
        }
    }

    #[test]
    fn a_fleet_restored_from_checkpoints_flies_on_bit_for_bit() {
        // Gusty air, so that the random stream and the filters matter too.
        let scenario = shared::shipped::load("gusts").unwrap();
        let mut flying = Fleet::start(&scenario).unwrap();
        let n = flying.len();
        let command = Controls::Command(ActuatorCommand {
            elevator_rad: -0.1,
            aileron_rad: 0.02,
            rudder_rad: 0.0,
            throttle: 0.6,
        });
        for _ in 0..300 {
            for i in 0..n {
                flying.fly_period(i, command).unwrap();
            }
        }
        let checkpoints: Vec<_> = (0..n).map(|i| flying.checkpoint(i, stamp(300))).collect();
        let mut resumed = Fleet::start(&scenario).unwrap();
        for c in &checkpoints {
            c.validate(n).unwrap();
            resumed.restore(c).unwrap();
        }
        for i in 0..n {
            assert_eq!(resumed.state(i), flying.state(i));
            flying.coast(i, 40, 2).unwrap();
            resumed.coast(i, 40, 2).unwrap();
            assert_eq!(
                resumed.state(i),
                flying.state(i),
                "aircraft {i} after coasting"
            );
        }
    }

    #[test]
    fn a_bad_checkpoint_is_refused_and_changes_nothing() {
        let scenario = shared::shipped::load("triangle").unwrap();
        let mut fleet = Fleet::start(&scenario).unwrap();
        let before = fleet.state(0);
        let mut c = fleet.checkpoint(0, stamp(0));
        c.position_ned_m[0] = f64::NAN;
        assert!(fleet.restore(&c).is_err());
        c.position_ned_m[0] = 0.0;
        c.attitude = [0.0; 4];
        assert!(fleet.restore(&c).is_err());
        c.vehicle = 7;
        assert_eq!(fleet.restore(&c), Err(FleetError::NoSuchVehicle(7)));
        assert_eq!(fleet.state(0), before);
    }
}
