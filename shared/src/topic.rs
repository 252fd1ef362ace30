//! The streams of a run and the sample types they carry: [`Stream`] names a stream, [`Topic`]
//! ties it to its payload type, and [`Sample`] is what every payload type tells a transport
//! (its wire name, its stamp, its checks). Pure: no transport lives here.

use crate::samples::{
    ActuatorSample, ControlSample, GuidanceSample, LoopKind, LoopStatsSample, MpcCycleSample,
    PredictedPathSample, SampleError, Stamp, StatusSample, VehicleStateSample,
};
use std::fmt::Debug;
use std::marker::PhantomData;

/// Every stream of a run, untyped: what flows, and from which publisher. Every stream has one
/// publishing process, so that sequence numbers per stream are meaningful. Ports are opened with
/// a [`Topic`], which ties a stream to its payload type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// [`VehicleStateSample`]s of one aircraft, from the sim.
    State(u32),
    /// [`ActuatorSample`]s of one aircraft, from its autopilot.
    Actuator(u32),
    /// [`GuidanceSample`]s of one aircraft, from the MPC.
    Guidance(u32),
    /// [`PredictedPathSample`]s of one aircraft, from the MPC.
    Path(u32),
    /// [`LoopStatsSample`]s of one process's loop (kind, instance).
    LoopStats(LoopKind, u32),
    /// [`MpcCycleSample`]s of one MPC process (its instance).
    MpcCycles(u32),
    /// [`ControlSample`]s from the launcher to every process.
    Control,
    /// [`StatusSample`]s of one process (kind, instance).
    Status(LoopKind, u32),
}

impl Stream {
    /// The aircraft whose samples the topic carries, for one aircraft's topics.
    pub fn vehicle(&self) -> Option<u32> {
        match *self {
            Stream::State(i) | Stream::Actuator(i) | Stream::Guidance(i) | Stream::Path(i) => {
                Some(i)
            }
            _ => None,
        }
    }

    /// The service name: the same on every transport.
    pub fn service_name(&self) -> String {
        match self {
            Stream::State(i) => format!("formation/vehicle/{i}/state"),
            Stream::Actuator(i) => format!("formation/vehicle/{i}/actuator"),
            Stream::Guidance(i) => format!("formation/vehicle/{i}/guidance"),
            Stream::Path(i) => format!("formation/vehicle/{i}/path"),
            Stream::LoopStats(kind, i) => format!("formation/{}/{i}/loop_stats", kind.name()),
            Stream::MpcCycles(i) => format!("formation/mpc/{i}/cycles"),
            Stream::Control => "formation/control".to_string(),
            Stream::Status(kind, i) => format!("formation/{}/{i}/status", kind.name()),
        }
    }
}

/// A stream tied to its payload type: a port opened on a `Topic<T>` carries `T`, so opening one
/// with the wrong sample type does not compile.
///
/// ```
/// use shared::samples::VehicleStateSample;
/// use shared::topic::Topic;
/// let state: Topic<VehicleStateSample> = Topic::state(1);
/// assert_eq!(state.service_name(), "formation/vehicle/1/state");
/// assert_eq!(state.vehicle(), Some(1));
/// ```
pub struct Topic<T> {
    stream: Stream,
    payload: PhantomData<fn() -> T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Topic<T> {}

impl<T> PartialEq for Topic<T> {
    fn eq(&self, other: &Self) -> bool {
        self.stream == other.stream
    }
}

impl<T> Eq for Topic<T> {}

impl<T> Debug for Topic<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Topic({:?})", self.stream)
    }
}

impl<T> Topic<T> {
    const fn of(stream: Stream) -> Self {
        Self {
            stream,
            payload: PhantomData,
        }
    }

    /// The untyped stream.
    pub fn stream(&self) -> Stream {
        self.stream
    }

    /// The aircraft whose samples the topic carries, for one aircraft's topics.
    pub fn vehicle(&self) -> Option<u32> {
        self.stream.vehicle()
    }

    /// The service name.
    pub fn service_name(&self) -> String {
        self.stream.service_name()
    }
}

impl Topic<VehicleStateSample> {
    /// One aircraft's states, from the sim.
    pub const fn state(vehicle: u32) -> Self {
        Self::of(Stream::State(vehicle))
    }
}

impl Topic<ActuatorSample> {
    /// One aircraft's actuator commands, from its autopilot.
    pub const fn actuator(vehicle: u32) -> Self {
        Self::of(Stream::Actuator(vehicle))
    }
}

impl Topic<GuidanceSample> {
    /// One aircraft's guidance commands, from the MPC.
    pub const fn guidance(vehicle: u32) -> Self {
        Self::of(Stream::Guidance(vehicle))
    }
}

impl Topic<PredictedPathSample> {
    /// One aircraft's predicted path, from the MPC.
    pub const fn path(vehicle: u32) -> Self {
        Self::of(Stream::Path(vehicle))
    }
}

impl Topic<LoopStatsSample> {
    /// The heartbeats of one process's loop.
    pub const fn loop_stats(kind: LoopKind, instance: u32) -> Self {
        Self::of(Stream::LoopStats(kind, instance))
    }
}

impl Topic<MpcCycleSample> {
    /// The cycle records of one MPC process.
    pub const fn mpc_cycles(instance: u32) -> Self {
        Self::of(Stream::MpcCycles(instance))
    }
}

impl Topic<ControlSample> {
    /// The launcher's control stream to every process.
    pub const fn control() -> Self {
        Self::of(Stream::Control)
    }
}

impl Topic<StatusSample> {
    /// The status stream of one process.
    pub const fn status(kind: LoopKind, instance: u32) -> Self {
        Self::of(Stream::Status(kind, instance))
    }
}

/// A sample type that crosses processes: its names, its stamp and its validation. Every sample
/// type is `#[repr(C)]` of plain numbers and fixed-size arrays (no pointer, no heap), so its bytes
/// mean the same in every process; the transports rely on that.
pub trait Sample: Debug + Copy + Send + 'static {
    /// A short name for counters and messages.
    const KIND: &'static str;
    /// The name every binary gives the type on the wire (a transport checks it when it opens a
    /// service, so that two binaries built from different layouts cannot exchange samples).
    const TYPE_NAME: &'static str;
    /// Its stamp.
    fn stamp(&self) -> &Stamp;
    /// Its stamp, for the outbox to set the epoch.
    fn stamp_mut(&mut self) -> &mut Stamp;
    /// The aircraft it is about, for samples of one aircraft's topic.
    fn vehicle(&self) -> Option<u32> {
        None
    }
    /// Checks a received sample for a run of `vehicle_count` aircraft.
    fn validate(&self, vehicle_count: usize) -> Result<(), SampleError>;
}

impl Sample for VehicleStateSample {
    const TYPE_NAME: &'static str = "formation::VehicleStateSample";
    const KIND: &'static str = "vehicle_state";
    fn stamp(&self) -> &Stamp {
        &self.stamp
    }
    fn stamp_mut(&mut self) -> &mut Stamp {
        &mut self.stamp
    }
    fn vehicle(&self) -> Option<u32> {
        Some(self.vehicle)
    }
    fn validate(&self, vehicle_count: usize) -> Result<(), SampleError> {
        VehicleStateSample::validate(self, vehicle_count)
    }
}

impl Sample for ActuatorSample {
    const TYPE_NAME: &'static str = "formation::ActuatorSample";
    const KIND: &'static str = "actuator_command";
    fn stamp(&self) -> &Stamp {
        &self.stamp
    }
    fn stamp_mut(&mut self) -> &mut Stamp {
        &mut self.stamp
    }
    fn vehicle(&self) -> Option<u32> {
        Some(self.vehicle)
    }
    fn validate(&self, vehicle_count: usize) -> Result<(), SampleError> {
        ActuatorSample::validate(self, vehicle_count)
    }
}

impl Sample for GuidanceSample {
    const TYPE_NAME: &'static str = "formation::GuidanceSample";
    const KIND: &'static str = "guidance_command";
    fn stamp(&self) -> &Stamp {
        &self.stamp
    }
    fn stamp_mut(&mut self) -> &mut Stamp {
        &mut self.stamp
    }
    fn vehicle(&self) -> Option<u32> {
        Some(self.vehicle)
    }
    fn validate(&self, vehicle_count: usize) -> Result<(), SampleError> {
        GuidanceSample::validate(self, vehicle_count)
    }
}

impl Sample for PredictedPathSample {
    const TYPE_NAME: &'static str = "formation::PredictedPathSample";
    const KIND: &'static str = "predicted_path";
    fn stamp(&self) -> &Stamp {
        &self.stamp
    }
    fn stamp_mut(&mut self) -> &mut Stamp {
        &mut self.stamp
    }
    fn vehicle(&self) -> Option<u32> {
        Some(self.vehicle)
    }
    fn validate(&self, vehicle_count: usize) -> Result<(), SampleError> {
        PredictedPathSample::validate(self, vehicle_count)
    }
}

impl Sample for LoopStatsSample {
    const TYPE_NAME: &'static str = "formation::LoopStatsSample";
    const KIND: &'static str = "loop_stats";
    fn stamp(&self) -> &Stamp {
        &self.stamp
    }
    fn stamp_mut(&mut self) -> &mut Stamp {
        &mut self.stamp
    }
    fn validate(&self, _vehicle_count: usize) -> Result<(), SampleError> {
        LoopStatsSample::validate(self)
    }
}

impl Sample for MpcCycleSample {
    const TYPE_NAME: &'static str = "formation::MpcCycleSample";
    const KIND: &'static str = "mpc_cycle";
    fn stamp(&self) -> &Stamp {
        &self.stamp
    }
    fn stamp_mut(&mut self) -> &mut Stamp {
        &mut self.stamp
    }
    fn validate(&self, vehicle_count: usize) -> Result<(), SampleError> {
        MpcCycleSample::validate(self, vehicle_count)
    }
}

impl Sample for ControlSample {
    const TYPE_NAME: &'static str = "formation::ControlSample";
    const KIND: &'static str = "control";
    fn stamp(&self) -> &Stamp {
        &self.stamp
    }
    fn stamp_mut(&mut self) -> &mut Stamp {
        &mut self.stamp
    }
    fn validate(&self, _vehicle_count: usize) -> Result<(), SampleError> {
        self.code().map(|_| ())
    }
}

impl Sample for StatusSample {
    const TYPE_NAME: &'static str = "formation::StatusSample";
    const KIND: &'static str = "status";
    fn stamp(&self) -> &Stamp {
        &self.stamp
    }
    fn stamp_mut(&mut self) -> &mut Stamp {
        &mut self.stamp
    }
    fn validate(&self, _vehicle_count: usize) -> Result<(), SampleError> {
        LoopKind::from_code(self.kind)?;
        self.state().map(|_| ())
    }
}
