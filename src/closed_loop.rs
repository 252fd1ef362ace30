//! One aircraft and its autopilot stepped together in one process, on simulated time: the
//! deterministic reference against which the multi-process stack will be compared.
//!
//! Each control period the autopilot reads the plant's state, computes its command, and the plant
//! then advances the period's physics steps with that command held (zero computation delay: the
//! in-process loop models an autopilot released by the state sample and answering at once).

use aircraft_model::RigidBodyState;
use autopilot::{
    Autopilot, AutopilotError, AutopilotNode, DesignParams, GuidanceInput, InnerTargets,
};
use plant::{Aircraft, PlantError, WindModel};
use shared::{ActuatorCommand, AircraftParams, GuidanceCommand, VehicleState};
use thiserror::Error;

/// Rates of the closed loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopRates {
    /// Physics step (s).
    pub physics_step_s: f64,
    /// Physics steps per autopilot period (5 at 1 ms gives 200 Hz).
    pub physics_steps_per_control: u32,
}

impl Default for LoopRates {
    /// 1 kHz physics, 200 Hz autopilot (`docs/ARCHITECTURE.md`, "Data flow and rates").
    fn default() -> Self {
        Self {
            physics_step_s: plant::DEFAULT_PHYSICS_STEP_S,
            physics_steps_per_control: 5,
        }
    }
}

impl LoopRates {
    /// The autopilot period (s).
    pub fn control_period_s(&self) -> f64 {
        self.physics_step_s * f64::from(self.physics_steps_per_control)
    }
}

/// Why a closed loop could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LoopError {
    /// The plant rejected its configuration.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The autopilot could not be designed.
    #[error("autopilot: {0}")]
    Autopilot(#[from] AutopilotError),
    /// Zero physics steps per control period.
    #[error("there must be at least one physics step per control period")]
    NoPhysicsSteps,
}

/// What one control period saw and did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopSample {
    /// The state the autopilot read.
    pub state: VehicleState,
    /// The guidance command in force.
    pub guidance: GuidanceCommand,
    /// The actuator command the autopilot produced (before the plant's saturation).
    pub actuators: ActuatorCommand,
    /// The command the plant applied over the period (after its saturation).
    pub applied: ActuatorCommand,
    /// The autopilot's inner set-points.
    pub targets: InnerTargets,
}

/// Plant plus autopilot.
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    plant: Aircraft,
    autopilot: AutopilotNode,
    rates: LoopRates,
    refused_commands: u64,
}

impl ClosedLoop {
    /// A loop flying `params` from `initial` with controls `initial_command`, through `wind`.
    pub fn new(
        params: &AircraftParams,
        design: &DesignParams,
        initial: RigidBodyState,
        initial_command: ActuatorCommand,
        wind: WindModel,
        rates: LoopRates,
    ) -> Result<Self, LoopError> {
        if rates.physics_steps_per_control == 0 {
            return Err(LoopError::NoPhysicsSteps);
        }
        let plant = Aircraft::new(
            params.clone(),
            initial,
            initial_command,
            wind,
            rates.physics_step_s,
        )?;
        Self::from_plant(plant, params, design, rates)
    }

    /// A loop around a built `plant`: its autopilot designed from `model` (the plant's own
    /// parameters, unless the plant is off from what its autopilot knows) and reset to the
    /// plant's current state (as an autopilot process resets to the first state it gets).
    pub fn from_plant(
        plant: Aircraft,
        model: &AircraftParams,
        design: &DesignParams,
        rates: LoopRates,
    ) -> Result<Self, LoopError> {
        if rates.physics_steps_per_control == 0 {
            return Err(LoopError::NoPhysicsSteps);
        }
        let mut autopilot =
            AutopilotNode::new(Autopilot::new(model, design, rates.control_period_s())?);
        autopilot.start(&plant.vehicle_state());
        Ok(Self {
            plant,
            autopilot,
            rates,
            refused_commands: 0,
        })
    }

    /// One control period under `guidance`. An autopilot that refuses its input, or a plant
    /// that diverges, ends the flight with the error.
    pub fn step(&mut self, guidance: &GuidanceCommand) -> Result<LoopSample, LoopError> {
        let state = self.plant.vehicle_state();
        let actuators = self.autopilot.step(&state, GuidanceInput::new(*guidance))?;
        // A non-finite command is refused by the plant, which keeps its previous one; counted.
        if !self.plant.fly_period(
            Some(&actuators),
            self.rates.physics_steps_per_control as u64,
        )? {
            self.refused_commands += 1;
        }
        Ok(LoopSample {
            state,
            guidance: *guidance,
            actuators,
            applied: *self.plant.command(),
            targets: *self.autopilot.law().targets(),
        })
    }

    /// Flies for `duration_s` with the guidance `schedule(t)` gives at each period's start,
    /// returning one sample per control period.
    pub fn fly(
        &mut self,
        duration_s: f64,
        mut schedule: impl FnMut(f64) -> GuidanceCommand,
    ) -> Result<Vec<LoopSample>, LoopError> {
        let periods = (duration_s / self.rates.control_period_s()).round() as usize;
        let mut out = Vec::with_capacity(periods);
        for _ in 0..periods {
            let cmd = schedule(self.plant.time_s());
            out.push(self.step(&cmd)?);
        }
        Ok(out)
    }

    /// Actuator commands the plant refused as non-finite so far.
    pub fn refused_commands(&self) -> u64 {
        self.refused_commands
    }

    /// The plant.
    pub fn plant(&self) -> &Aircraft {
        &self.plant
    }

    /// The autopilot.
    pub fn autopilot(&self) -> &Autopilot {
        self.autopilot.law()
    }
}
