//! The streams of a run and the sample types they carry: [`Stream`] names a stream, [`Topic`]
//! ties it to its payload type, and [`Sample`] is what every payload type tells a transport
//! (its wire name, its stamp, its checks). Pure: no transport lives here.

use crate::samples::{
    ActuatorSample, ControlSample, GuidanceSample, LoopKind, LoopStatsSample, MpcCycleSample,
    PlantCheckpointSample, PredictedPathSample, SampleError, Stamp, StatusSample,
    VehicleStateSample,
};
use std::fmt::Debug;
use std::marker::PhantomData;

/// Every stream of a run, untyped: what flows, and from which publisher. Every stream has one
/// publishing process, so that sequence numbers per stream are meaningful. Ports are opened with
/// a [`Topic`], which ties a stream to its payload type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// [`VehicleStateSample`]s of one aircraft, from the sim: what its controllers read (with
    /// sensors, its navigation estimate).
    State(u32),
    /// [`VehicleStateSample`]s of one aircraft's true state, from the sim to the launcher (only
    /// with sensors: without, [`Stream::State`] is the truth).
    Truth(u32),
    /// [`PlantCheckpointSample`]s of one aircraft, from the sim to the launcher.
    Checkpoint(u32),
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
            Stream::State(i)
            | Stream::Truth(i)
            | Stream::Checkpoint(i)
            | Stream::Actuator(i)
            | Stream::Guidance(i)
            | Stream::Path(i) => Some(i),
            _ => None,
        }
    }

    /// The service name: the same on every transport.
    pub fn service_name(&self) -> String {
        match self {
            Stream::State(i) => format!("formation/vehicle/{i}/state"),
            Stream::Truth(i) => format!("formation/vehicle/{i}/truth"),
            Stream::Checkpoint(i) => format!("formation/vehicle/{i}/checkpoint"),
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

impl Topic<VehicleStateSample> {
    /// One aircraft's true states, from the sim to the launcher, in a run with sensors.
    pub const fn truth(vehicle: u32) -> Self {
        Self::of(Stream::Truth(vehicle))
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

/// A sample type that crosses processes: its names, its stamp and its validation. Every sample
/// type is `#[repr(C)]` of plain numbers and fixed-size arrays (no pointer, no heap), so its bytes
/// mean the same in every process; the transports rely on that.
///
/// Sealed: only the fixed-layout samples of [`crate::samples`] implement it (the `streams!`
/// table below), each `#[repr(C)]` of `u32`, `u64` and `f64` with no padding (their size
/// asserts), so that a transport may carry one as its bytes ([`Sample::as_bytes`],
/// [`Sample::from_bytes`]).
pub trait Sample: sealed::Sealed + Debug + Copy + Send + 'static {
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

    /// The sample's bytes as it lies in memory: its wire form between hosts (both ends are
    /// builds of the same layout, which the wire name checks; x86-64 and aarch64 are both
    /// little-endian).
    fn as_bytes(&self) -> &[u8] {
        let size = std::mem::size_of::<Self>();
        // SAFETY: `Self` is one of the sealed fixed-layout samples: `#[repr(C)]` plain numbers
        // with no padding, so every one of its `size` bytes is initialised.
        unsafe { std::slice::from_raw_parts((self as *const Self).cast::<u8>(), size) }
    }

    /// A sample from its wire form; `None` unless `bytes` is exactly one sample long. The
    /// value is not checked: a receiver checks it as it checks any ([`Sample::validate`]).
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        (bytes.len() == std::mem::size_of::<Self>()).then(|| {
            // SAFETY: the length is the sample's; every bit pattern is a valid value of a
            // sample (plain u32, u64 and f64 fields); the read does not need alignment.
            unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<Self>()) }
        })
    }
}

mod sealed {
    /// Implemented by the fixed-layout samples only.
    pub trait Sealed {}
}

/// Each sample type's stream constructor and its [`Sample`] impl, from one line each: its
/// counter name, whether it is about one aircraft, the topic constructor and the check on
/// receipt. The wire name is `formation::` and the type's name.
macro_rules! streams {
    ($(
        $(#[$doc:meta])*
        $sample:ident: $kind:literal, $scope:ident,
        fn $ctor:ident($($arg:ident: $ty:ty),*) = $stream:expr,
        validate |$s:ident, $n:ident| $check:expr;
    )*) => {$(
        impl Topic<$sample> {
            $(#[$doc])*
            pub const fn $ctor($($arg: $ty),*) -> Self {
                Self::of($stream)
            }
        }

        impl sealed::Sealed for $sample {}

        impl Sample for $sample {
            const KIND: &'static str = $kind;
            const TYPE_NAME: &'static str = concat!("formation::", stringify!($sample));
            fn stamp(&self) -> &Stamp {
                &self.stamp
            }
            fn stamp_mut(&mut self) -> &mut Stamp {
                &mut self.stamp
            }
            streams!(@vehicle $scope);
            fn validate(&self, vehicle_count: usize) -> Result<(), SampleError> {
                let ($s, $n) = (self, vehicle_count);
                $check
            }
        }
    )*};
    (@vehicle per_vehicle) => {
        fn vehicle(&self) -> Option<u32> {
            Some(self.vehicle)
        }
    };
    (@vehicle run_wide) => {};
}

streams! {
    /// One aircraft's states, from the sim.
    VehicleStateSample: "vehicle_state", per_vehicle,
    fn state(vehicle: u32) = Stream::State(vehicle),
    validate |s, n| s.validate(n);

    /// One aircraft's plant checkpoints, from the sim to the launcher.
    PlantCheckpointSample: "plant_checkpoint", per_vehicle,
    fn checkpoint(vehicle: u32) = Stream::Checkpoint(vehicle),
    validate |s, n| s.validate(n);

    /// One aircraft's actuator commands, from its autopilot.
    ActuatorSample: "actuator_command", per_vehicle,
    fn actuator(vehicle: u32) = Stream::Actuator(vehicle),
    validate |s, n| s.validate(n);

    /// One aircraft's guidance commands, from the MPC.
    GuidanceSample: "guidance_command", per_vehicle,
    fn guidance(vehicle: u32) = Stream::Guidance(vehicle),
    validate |s, n| s.validate(n);

    /// One aircraft's predicted path, from the MPC.
    PredictedPathSample: "predicted_path", per_vehicle,
    fn path(vehicle: u32) = Stream::Path(vehicle),
    validate |s, n| s.validate(n);

    /// The heartbeats of one process's loop.
    LoopStatsSample: "loop_stats", run_wide,
    fn loop_stats(kind: LoopKind, instance: u32) = Stream::LoopStats(kind, instance),
    validate |s, _n| s.validate();

    /// The cycle records of one MPC process.
    MpcCycleSample: "mpc_cycle", run_wide,
    fn mpc_cycles(instance: u32) = Stream::MpcCycles(instance),
    validate |s, n| s.validate(n);

    /// The launcher's control stream to every process.
    ControlSample: "control", run_wide,
    fn control() = Stream::Control,
    validate |s, _n| s.code().map(|_| ());

    /// The status stream of one process.
    StatusSample: "status", run_wide,
    fn status(kind: LoopKind, instance: u32) = Stream::Status(kind, instance),
    validate |s, _n| {
        LoopKind::from_code(s.kind)?;
        s.state().map(|_| ())
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_sample_keeps_its_wire_name_and_counter_name() {
        assert_eq!(
            VehicleStateSample::TYPE_NAME,
            "formation::VehicleStateSample"
        );
        assert_eq!(StatusSample::TYPE_NAME, "formation::StatusSample");
        assert_eq!(ActuatorSample::KIND, "actuator_command");
        assert_eq!(
            Topic::loop_stats(LoopKind::Mpc, 2).service_name(),
            "formation/mpc/2/loop_stats"
        );
        assert_eq!(Topic::control().vehicle(), None);
        assert_eq!(Topic::guidance(4).vehicle(), Some(4));
    }
}
