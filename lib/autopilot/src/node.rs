//! The autopilot node: one aircraft's [`Autopilot`] with the rules of what guidance it flies.
//! Given the aircraft's state and, when one came, new guidance, it returns the actuator command;
//! it reads no clock and opens no port. The autopilot process and the in-process run both step
//! this.

use crate::autopilot::{Autopilot, AutopilotError};
use crate::design::DesignParams;
use shared::{ActuatorCommand, AircraftParams, GuidanceCommand, VehicleState};

/// What an autopilot is given each period besides its aircraft's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidanceInput {
    /// Guidance that came since the last period (it replaces the one in force).
    pub new: Option<GuidanceCommand>,
    /// Whether the guidance in force is stale (the executor's staleness watch says so): the
    /// autopilot then holds wings level at the altitude and airspeed it had when it went stale.
    pub stale: bool,
    /// Whether the state it is given is a navigation estimate that cannot be flown on: the
    /// same fail-safe as stale guidance.
    pub state_untrusted: bool,
}

impl GuidanceInput {
    /// Nothing new, nothing stale: fly on.
    pub const NONE: Self = Self {
        new: None,
        stale: false,
        state_untrusted: false,
    };

    /// New guidance.
    pub fn new(command: GuidanceCommand) -> Self {
        Self {
            new: Some(command),
            ..Self::NONE
        }
    }
}

/// One aircraft's autopilot node.
///
/// The first state it is given starts it: the loops are reset to that state and it holds the
/// state's airspeed, course and altitude until guidance comes.
///
/// ```
/// use autopilot::{AutopilotNode, GuidanceInput};
/// let scenario = shared::shipped::load("triangle").unwrap();
/// let mut node = AutopilotNode::design(&scenario.aircraft, 0.005).unwrap();
/// // Its aircraft trimmed straight and level at 25 m/s, at rest in still air.
/// let trim = aircraft_model::trim::trim(
///     &scenario.aircraft,
///     &aircraft_model::trim::TrimRequest::level(25.0),
/// )
/// .unwrap();
/// let still = aircraft_model::air_data::WindSample::default();
/// let state = aircraft_model::air_data::vehicle_state(0.0, &trim.state, &still);
/// let command = node.step(&state, GuidanceInput::NONE).unwrap();
/// // At its own trim point the autopilot commands the trim's throttle.
/// assert!((command.throttle - trim.command.throttle).abs() < 1e-6);
/// ```
#[derive(Debug, Clone)]
pub struct AutopilotNode {
    law: Autopilot,
    in_force: Option<GuidanceCommand>,
    failsafe: Option<GuidanceCommand>,
}

impl AutopilotNode {
    /// A node around a designed autopilot, started by the first state it is given.
    pub fn new(law: Autopilot) -> Self {
        Self {
            law,
            in_force: None,
            failsafe: None,
        }
    }

    /// The node of an aircraft with `params` at autopilot period `period_s`, its gains designed
    /// with the default [`DesignParams`]: what both executors fly.
    pub fn design(params: &AircraftParams, period_s: f64) -> Result<Self, AutopilotError> {
        Ok(Self::new(Autopilot::new(
            params,
            &DesignParams::default(),
            period_s,
        )?))
    }

    /// Starts the node at `state` (what its first step does): resets the loops and holds the
    /// state's airspeed, course and altitude.
    pub fn start(&mut self, state: &VehicleState) {
        self.law.reset(state);
        self.in_force = Some(hold(state));
    }

    /// One autopilot period: the actuator command for `state` under `guidance`. A state or
    /// command the law refuses is an error (nothing in the loops moved).
    pub fn step(
        &mut self,
        state: &VehicleState,
        guidance: GuidanceInput,
    ) -> Result<ActuatorCommand, AutopilotError> {
        if self.in_force.is_none() {
            self.start(state);
        }
        if let Some(g) = guidance.new {
            self.in_force = Some(g);
        }
        let in_force = if guidance.stale || guidance.state_untrusted {
            *self.failsafe.get_or_insert_with(|| hold(state))
        } else {
            self.failsafe = None;
            self.in_force.unwrap_or_else(|| hold(state))
        };
        self.law.step(&in_force, state)
    }

    /// The autopilot law.
    pub fn law(&self) -> &Autopilot {
        &self.law
    }
}

/// Holding `state`'s airspeed, course and altitude.
fn hold(state: &VehicleState) -> GuidanceCommand {
    GuidanceCommand::hold(state.airspeed_mps, state.course_rad, state.altitude_m())
}

#[cfg(test)]
mod tests {
    use super::*;
    use aircraft_model::air_data::{WindSample, vehicle_state};
    use aircraft_model::trim::{TrimRequest, trim};

    /// The trim state of the default aircraft at 25 m/s, moved `dh` metres up and `dchi` rad
    /// round in course.
    fn state(params: &AircraftParams, dh: f64, dchi: f64) -> VehicleState {
        let t = trim(params, &TrimRequest::level(25.0)).unwrap();
        let mut s = vehicle_state(0.0, &t.state, &WindSample::default());
        s.position_ned_m.z -= dh;
        s.course_rad += dchi;
        s
    }

    #[test]
    fn the_node_flies_the_guidance_its_rules_name_and_holds_the_state_it_went_stale_at() {
        let params = shared::shipped::load("triangle").unwrap().aircraft;
        let mut node = AutopilotNode::design(&params, 0.005).unwrap();
        // The bare law, fed by hand what the node's rules say is in force.
        let mut law = Autopilot::new(&params, &DesignParams::default(), 0.005).unwrap();
        let s: Vec<VehicleState> = (0..6)
            .map(|i| state(&params, i as f64, 0.01 * i as f64))
            .collect();
        let g = GuidanceCommand::hold(27.0, 0.3, 150.0);
        let stale = GuidanceInput {
            stale: true,
            ..GuidanceInput::NONE
        };
        let untrusted = GuidanceInput {
            state_untrusted: true,
            ..GuidanceInput::NONE
        };
        law.reset(&s[0]);
        // The first state starts it, holding that state.
        assert_eq!(
            node.step(&s[0], GuidanceInput::NONE),
            law.step(&hold(&s[0]), &s[0])
        );
        // New guidance is in force from the period it comes in, and stays.
        assert_eq!(node.step(&s[1], GuidanceInput::new(g)), law.step(&g, &s[1]));
        assert_eq!(node.step(&s[2], GuidanceInput::NONE), law.step(&g, &s[2]));
        // Stale: the hold of the state it went stale at, not of each later one.
        assert_eq!(node.step(&s[3], stale), law.step(&hold(&s[3]), &s[3]));
        assert_eq!(node.step(&s[4], stale), law.step(&hold(&s[3]), &s[4]));
        // Fresh again: back to the guidance in force.
        assert_eq!(node.step(&s[5], GuidanceInput::NONE), law.step(&g, &s[5]));
        // An untrustworthy state: the same fail-safe, holding the state it entered at.
        assert_eq!(node.step(&s[1], untrusted), law.step(&hold(&s[1]), &s[1]));
        assert_eq!(node.step(&s[2], untrusted), law.step(&hold(&s[1]), &s[2]));
        assert_eq!(node.step(&s[3], GuidanceInput::NONE), law.step(&g, &s[3]));
    }
}
