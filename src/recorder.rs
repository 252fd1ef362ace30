//! Where a run's samples go as it flies: the [`Recorder`] the in-process run and the stack's
//! launcher hand every state, command, plan and heartbeat to (the MCAP log is one), and the
//! [`NoRecorder`] that keeps nothing.

use shared::samples::{ActuatorSample, GuidanceSample, LoopStatsSample, PredictedPathSample};

/// Whatever takes a run's samples as they happen: the log, or nothing.
pub trait Recorder {
    /// False for a recorder that keeps nothing: the run need not build samples for it.
    fn enabled(&self) -> bool {
        true
    }
    /// A state the sim published.
    fn state(&mut self, _sample: &shared::samples::VehicleStateSample) {}
    /// A navigation estimate the controllers read (runs with `[sensors]`).
    fn estimate(&mut self, _sample: &shared::samples::VehicleStateSample) {}
    /// An autopilot's command.
    fn actuator(&mut self, _sample: &ActuatorSample) {}
    /// An MPC command.
    fn guidance(&mut self, _sample: &GuidanceSample) {}
    /// An MPC plan.
    fn path(&mut self, _sample: &PredictedPathSample) {}
    /// An MPC cycle, once every process that ran it has reported it.
    fn mpc_cycle(&mut self, _cycle: &crate::recording::MpcCycle) {}
    /// A loop's heartbeat, from process `process` (its name in the deadline table).
    fn loop_stats(&mut self, _process: &str, _sample: &LoopStatsSample) {}
}

/// The recorder that keeps nothing.
#[derive(Debug, Default)]
pub struct NoRecorder;

impl Recorder for NoRecorder {
    fn enabled(&self) -> bool {
        false
    }
}
