//! The fixed-layout samples the processes exchange over iceoryx2 shared memory: `#[repr(C)]`,
//! plain numbers and fixed-size arrays only (no pointer, no heap), each with an explicit
//! `#[type_name]` so that every binary names it the same, and a compile-time check of its size.
//!
//! Every sample starts with a [`Stamp`]: its sequence number, the simulated time it refers to,
//! when it was published (CLOCK_MONOTONIC), and the sequence number and publish time of the
//! input it was computed from, so that latency along a chain of samples is measured, not guessed.
//!
//! Conversions to and from the library types ([`VehicleState`], [`ActuatorCommand`],
//! [`GuidanceCommand`]) copy the numbers bit for bit, so a run across processes can match the
//! in-process run exactly. [`validate`](VehicleStateSample::validate) checks what a subscriber
//! receives: finite values and an aircraft index in range.

use crate::limits::{MAX_HORIZON, MAX_VEHICLES};
use crate::time::{MonoTime, SimTime};
use crate::{ActuatorCommand, GuidanceCommand, VehicleState};
use nalgebra::Vector3;
use thiserror::Error;

/// Why a received sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SampleError {
    /// A number is NaN or infinite.
    #[error("a field is not a finite number")]
    NotFinite,
    /// The aircraft index is not one of the run's.
    #[error("aircraft index {vehicle} is outside 0..{count}")]
    VehicleOutOfRange {
        /// The index carried.
        vehicle: u32,
        /// Aircraft in the run.
        count: usize,
    },
    /// A path claims more steps than it can hold, or none.
    #[error("a path of {steps} steps (capacity {capacity})")]
    BadLength {
        /// Steps claimed.
        steps: u32,
        /// Capacity of the sample.
        capacity: usize,
    },
    /// An enumeration field holds no known value.
    #[error("unknown {0} code")]
    UnknownCode(&'static str),
}

/// What every sample carries first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[repr(C)]
pub struct Stamp {
    /// Sequence number of this sample in its stream, from 0.
    pub seq: u64,
    /// Simulated time the sample refers to.
    #[serde(rename = "sim_time_ns")]
    pub sim_time: SimTime,
    /// When it was published.
    #[serde(rename = "publish_ns")]
    pub published: MonoTime,
    /// Sequence number of the input it was computed from ([`Stamp::NO_SOURCE`]: none).
    pub source_seq: u64,
    /// When that input was published ([`MonoTime::ZERO`]: none).
    #[serde(rename = "source_publish_ns")]
    pub source_published: MonoTime,
    /// When the publishing process joined the run, set by the transport that sends the sample:
    /// a restarted publisher has a later epoch, so its sequence numbers start afresh without
    /// being taken for old ones, and a sample from a dead incarnation (an older epoch) is
    /// refused.
    #[serde(rename = "epoch_ns")]
    pub epoch: MonoTime,
}

impl Stamp {
    /// No input: the value of `source_seq` for a sample computed from nothing.
    pub const NO_SOURCE: u64 = u64::MAX;
}

fn finite(values: &[f64]) -> Result<(), SampleError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SampleError::NotFinite)
    }
}

fn in_range(vehicle: u32, count: usize) -> Result<(), SampleError> {
    if (vehicle as usize) < count.min(MAX_VEHICLES) {
        Ok(())
    } else {
        Err(SampleError::VehicleOutOfRange { vehicle, count })
    }
}

/// One aircraft's state, as the sim publishes it every autopilot period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct VehicleStateSample {
    /// Stamp.
    pub stamp: Stamp,
    /// Aircraft index.
    pub vehicle: u32,
    /// Bit 0 ([`VehicleStateSample::UNTRUSTED`]): the state is a navigation estimate that
    /// cannot be flown on; the other bits are zero.
    pub flags: u32,
    /// [`VehicleState::time_s`].
    pub time_s: f64,
    /// [`VehicleState::position_ned_m`].
    pub position_ned_m: [f64; 3],
    /// [`VehicleState::velocity_ned_mps`].
    pub velocity_ned_mps: [f64; 3],
    /// [`VehicleState::omega_body_rps`].
    pub omega_body_rps: [f64; 3],
    /// Roll, pitch, yaw (rad).
    pub attitude_rad: [f64; 3],
    /// Airspeed, alpha, beta, course, flight-path angle, ground speed.
    pub air_data: [f64; 6],
}

impl VehicleStateSample {
    /// The flag of an untrustworthy navigation estimate.
    pub const UNTRUSTED: u32 = 1;

    /// The state is a navigation estimate its aircraft's fail-safe must not fly on.
    pub fn untrusted(&self) -> bool {
        self.flags & Self::UNTRUSTED != 0
    }

    /// The sample flagged untrustworthy when `untrusted`.
    pub fn trusted_if(mut self, trusted: bool) -> Self {
        if !trusted {
            self.flags |= Self::UNTRUSTED;
        }
        self
    }

    /// The sample of `state` for aircraft `vehicle`.
    pub fn new(stamp: Stamp, vehicle: u32, state: &VehicleState) -> Self {
        Self {
            stamp,
            vehicle,
            flags: 0,
            time_s: state.time_s,
            position_ned_m: state.position_ned_m.into(),
            velocity_ned_mps: state.velocity_ned_mps.into(),
            omega_body_rps: state.omega_body_rps.into(),
            attitude_rad: [state.roll_rad, state.pitch_rad, state.yaw_rad],
            air_data: [
                state.airspeed_mps,
                state.alpha_rad,
                state.beta_rad,
                state.course_rad,
                state.flight_path_rad,
                state.ground_speed_mps,
            ],
        }
    }

    /// The state it carries.
    pub fn state(&self) -> VehicleState {
        let [roll_rad, pitch_rad, yaw_rad] = self.attitude_rad;
        let [
            airspeed_mps,
            alpha_rad,
            beta_rad,
            course_rad,
            flight_path_rad,
            ground_speed_mps,
        ] = self.air_data;
        VehicleState {
            time_s: self.time_s,
            position_ned_m: Vector3::from(self.position_ned_m),
            velocity_ned_mps: Vector3::from(self.velocity_ned_mps),
            roll_rad,
            pitch_rad,
            yaw_rad,
            omega_body_rps: Vector3::from(self.omega_body_rps),
            airspeed_mps,
            alpha_rad,
            beta_rad,
            course_rad,
            flight_path_rad,
            ground_speed_mps,
        }
    }

    /// Finite numbers and an aircraft of the run's `count`.
    pub fn validate(&self, count: usize) -> Result<(), SampleError> {
        in_range(self.vehicle, count)?;
        finite(&[self.time_s])?;
        finite(&self.position_ned_m)?;
        finite(&self.velocity_ned_mps)?;
        finite(&self.omega_body_rps)?;
        finite(&self.attitude_rad)?;
        finite(&self.air_data)
    }
}

/// Everything that makes one aircraft's next physics step, from the sim after each period:
/// what a restarted sim resumes the aircraft from. The launcher keeps the newest; the sim
/// reads it back on its restart. Its stamp's `seq` is the tick whose state it holds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct PlantCheckpointSample {
    /// Stamp; `seq` is the tick of the state it holds.
    pub stamp: Stamp,
    /// Aircraft index.
    pub vehicle: u32,
    /// Padding (zero).
    pub reserved: u32,
    /// Physics steps taken since the run's start.
    pub steps: u64,
    /// Position north, east, down (m).
    pub position_ned_m: [f64; 3],
    /// Inertial velocity in body axes (m/s).
    pub velocity_body_mps: [f64; 3],
    /// Attitude quaternion, scalar first.
    pub attitude: [f64; 4],
    /// Body rates (rad/s).
    pub omega_body_rps: [f64; 3],
    /// The controls in force: elevator, aileron, rudder (rad), throttle.
    pub command: [f64; 4],
    /// The Dryden shaping filters' states, u, v, w.
    pub gust_filters: [[f64; 2]; 3],
    /// The gust of the current step (body axes, m/s).
    pub gust_body_mps: [f64; 3],
    /// The gust generator's random stream: state and stream, low word first.
    pub rng: [u64; 4],
}

impl PlantCheckpointSample {
    /// Finite numbers, a non-zero attitude and an aircraft of the run's `count`.
    pub fn validate(&self, count: usize) -> Result<(), SampleError> {
        in_range(self.vehicle, count)?;
        finite(&self.position_ned_m)?;
        finite(&self.velocity_body_mps)?;
        finite(&self.attitude)?;
        finite(&self.omega_body_rps)?;
        finite(&self.command)?;
        finite(self.gust_filters.as_flattened())?;
        finite(&self.gust_body_mps)?;
        if self.attitude.iter().all(|q| *q == 0.0) {
            return Err(SampleError::NotFinite);
        }
        Ok(())
    }
}

/// One aircraft's surface and throttle command, from its autopilot to the sim.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct ActuatorSample {
    /// Stamp; its source is the state the command was computed from.
    pub stamp: Stamp,
    /// Aircraft index.
    pub vehicle: u32,
    /// Padding (zero).
    pub reserved: u32,
    /// Elevator, aileron, rudder (rad), throttle (0..1).
    pub command: [f64; 4],
}

impl ActuatorSample {
    /// The sample of `command` for aircraft `vehicle`.
    pub fn new(stamp: Stamp, vehicle: u32, command: &ActuatorCommand) -> Self {
        Self {
            stamp,
            vehicle,
            reserved: 0,
            command: [
                command.elevator_rad,
                command.aileron_rad,
                command.rudder_rad,
                command.throttle,
            ],
        }
    }

    /// The command it carries.
    pub fn command(&self) -> ActuatorCommand {
        let [elevator_rad, aileron_rad, rudder_rad, throttle] = self.command;
        ActuatorCommand {
            elevator_rad,
            aileron_rad,
            rudder_rad,
            throttle,
        }
    }

    /// Finite numbers and an aircraft of the run's `count`.
    pub fn validate(&self, count: usize) -> Result<(), SampleError> {
        in_range(self.vehicle, count)?;
        finite(&self.command)
    }
}

/// One aircraft's guidance command, from the MPC to its autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct GuidanceSample {
    /// Stamp; its source is the state of this aircraft the MPC cycle started from.
    pub stamp: Stamp,
    /// Aircraft index.
    pub vehicle: u32,
    /// Which optional fields are present: bit 0 climb rate, bit 1 roll feed-forward.
    pub present: u32,
    /// Simulated time at which the command takes effect.
    pub effective: SimTime,
    /// Airspeed (m/s), course (rad), altitude (m), climb rate (m/s), roll feed-forward (rad).
    pub command: [f64; 5],
}

impl GuidanceSample {
    const CLIMB: u32 = 1;
    const ROLL: u32 = 2;

    /// The sample of `command` for aircraft `vehicle`, in force from `effective`.
    pub fn new(stamp: Stamp, vehicle: u32, effective: SimTime, command: &GuidanceCommand) -> Self {
        let present = command.climb_rate_mps.map_or(0, |_| Self::CLIMB)
            | command.roll_feedforward_rad.map_or(0, |_| Self::ROLL);
        Self {
            stamp,
            vehicle,
            present,
            effective,
            command: [
                command.airspeed_mps,
                command.course_rad,
                command.altitude_m,
                command.climb_rate_mps.unwrap_or(0.0),
                command.roll_feedforward_rad.unwrap_or(0.0),
            ],
        }
    }

    /// The command it carries.
    pub fn command(&self) -> GuidanceCommand {
        let [airspeed_mps, course_rad, altitude_m, climb, roll] = self.command;
        GuidanceCommand {
            airspeed_mps,
            course_rad,
            altitude_m,
            climb_rate_mps: (self.present & Self::CLIMB != 0).then_some(climb),
            roll_feedforward_rad: (self.present & Self::ROLL != 0).then_some(roll),
        }
    }

    /// Finite numbers, known flags and an aircraft of the run's `count`.
    pub fn validate(&self, count: usize) -> Result<(), SampleError> {
        in_range(self.vehicle, count)?;
        if self.present & !(Self::CLIMB | Self::ROLL) != 0 {
            return Err(SampleError::UnknownCode("guidance field flags"));
        }
        finite(&self.command)
    }
}

/// Steps a [`PredictedPathSample`] can hold: the longest horizon a scenario may ask for.
pub const PATH_CAPACITY: usize = MAX_HORIZON;

/// One aircraft's latest plan, from its MPC to the others (decentralized) and the launcher: the
/// guidance model's trajectory over the horizon.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct PredictedPathSample {
    /// Stamp; its source is the state of this aircraft the plan started from.
    pub stamp: Stamp,
    /// Aircraft index.
    pub vehicle: u32,
    /// Steps in the plan (Np); entries past it are zero.
    pub steps: u32,
    /// Simulated time of step 0 (s).
    pub start_time_s: f64,
    /// Prediction step (s).
    pub step_s: f64,
    /// Positions at steps 0..=Np, NED (m).
    pub positions_ned_m: [[f64; 3]; PATH_CAPACITY + 1],
    /// Velocities at steps 0..=Np, NED (m/s).
    pub velocities_ned_mps: [[f64; 3]; PATH_CAPACITY + 1],
    /// Accelerations over steps 0..Np-1, NED (m/s^2).
    pub accelerations_ned_mps2: [[f64; 3]; PATH_CAPACITY],
    /// Altitude commands over steps 0..Np-1 (m).
    pub altitude_commands_m: [f64; PATH_CAPACITY],
    /// The altitude loop's integral at steps 0..=Np (m s).
    pub altitude_loop_integrals: [f64; PATH_CAPACITY + 1],
}

impl PredictedPathSample {
    /// An empty path (zero steps) for aircraft `vehicle`: the start to fill in.
    pub fn empty(stamp: Stamp, vehicle: u32) -> Self {
        Self {
            stamp,
            vehicle,
            steps: 0,
            start_time_s: 0.0,
            step_s: 0.0,
            positions_ned_m: [[0.0; 3]; PATH_CAPACITY + 1],
            velocities_ned_mps: [[0.0; 3]; PATH_CAPACITY + 1],
            accelerations_ned_mps2: [[0.0; 3]; PATH_CAPACITY],
            altitude_commands_m: [0.0; PATH_CAPACITY],
            altitude_loop_integrals: [0.0; PATH_CAPACITY + 1],
        }
    }

    /// Finite numbers over the steps in use, at most the capacity (0: the aircraft has no plan
    /// yet), a positive step, and an aircraft of the run's `count`.
    pub fn validate(&self, count: usize) -> Result<(), SampleError> {
        in_range(self.vehicle, count)?;
        let n = self.steps as usize;
        if n > PATH_CAPACITY {
            return Err(SampleError::BadLength {
                steps: self.steps,
                capacity: PATH_CAPACITY,
            });
        }
        if n == 0 {
            return Ok(());
        }
        finite(&[self.start_time_s, self.step_s])?;
        if self.step_s <= 0.0 {
            return Err(SampleError::NotFinite);
        }
        for p in &self.positions_ned_m[..=n] {
            finite(p)?;
        }
        for v in &self.velocities_ned_mps[..=n] {
            finite(v)?;
        }
        for a in &self.accelerations_ned_mps2[..n] {
            finite(a)?;
        }
        finite(&self.altitude_commands_m[..n])?;
        finite(&self.altitude_loop_integrals[..=n])
    }
}

/// Which loop a [`LoopStatsSample`] describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum LoopKind {
    /// The sim's state-publishing loop.
    Sim = 0,
    /// An autopilot.
    Autopilot = 1,
    /// An MPC.
    Mpc = 2,
}

impl LoopKind {
    /// Its name in service names, reports and process names.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Autopilot => "autopilot",
            Self::Mpc => "mpc",
        }
    }

    /// The kind of a code carried in a sample.
    pub fn from_code(code: u32) -> Result<Self, SampleError> {
        match code {
            0 => Ok(Self::Sim),
            1 => Ok(Self::Autopilot),
            2 => Ok(Self::Mpc),
            _ => Err(SampleError::UnknownCode("loop kind")),
        }
    }
}

/// A distribution's summary in ns: min, p50, p90, p99, p99.9, max.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[repr(C)]
pub struct PercentilesNs {
    /// Smallest.
    pub min: u64,
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest.
    pub max: u64,
}

/// One sample kind's traffic as one process saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[repr(C)]
pub struct IpcCounts {
    /// Samples published.
    pub published: u64,
    /// Samples received and accepted.
    pub received: u64,
    /// Samples received and dropped as invalid.
    pub dropped_invalid: u64,
    /// Sequence numbers a subscriber never saw.
    pub lost: u64,
}

impl IpcCounts {
    /// The sum of two counts.
    pub fn plus(&self, other: &IpcCounts) -> IpcCounts {
        IpcCounts {
            published: self.published + other.published,
            received: self.received + other.received,
            dropped_invalid: self.dropped_invalid + other.dropped_invalid,
            lost: self.lost + other.lost,
        }
    }
}

/// Buckets of [`ExecutionBuckets`]: quarter octaves from 1.024 us, 20 octaves (to 1.07 s).
pub const EXECUTION_BUCKETS: usize = 80;

/// The smallest execution time (ns) of the second bucket: the first holds everything below.
const EXECUTION_BUCKETS_FROM_NS: u64 = 1 << 10;

/// A loop's execution times as a histogram of fixed buckets, small enough to travel in every
/// [`LoopStatsSample`] so that the launcher can draw it. Bucket `b` holds the times in
/// [`Self::bounds_ns`]`(b)`: four to an octave, each octave split into quarters of equal width,
/// from 1.024 us on; the first holds everything shorter, the last everything longer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[repr(C)]
pub struct ExecutionBuckets {
    /// Cycles per bucket.
    #[serde(with = "bucket_counts")]
    pub counts: [u64; EXECUTION_BUCKETS],
}

/// serde for the bucket counts (serde's own arrays stop at 32): a sequence of exactly
/// [`EXECUTION_BUCKETS`] numbers.
mod bucket_counts {
    use super::EXECUTION_BUCKETS;
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub fn serialize<S: Serializer>(
        counts: &[u64; EXECUTION_BUCKETS],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        s.collect_seq(counts.iter())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<[u64; EXECUTION_BUCKETS], D::Error> {
        let v = Vec::<u64>::deserialize(d)?;
        let n = v.len();
        v.try_into().map_err(|_| {
            D::Error::custom(format!("{n} bucket counts, expected {EXECUTION_BUCKETS}"))
        })
    }
}

impl Default for ExecutionBuckets {
    fn default() -> Self {
        Self {
            counts: [0; EXECUTION_BUCKETS],
        }
    }
}

impl ExecutionBuckets {
    /// The bucket of an execution time of `ns`.
    pub fn bucket(ns: u64) -> usize {
        if ns < EXECUTION_BUCKETS_FROM_NS {
            return 0;
        }
        let octave = 63 - ns.leading_zeros() as usize; // >= 10
        let quarter = ((ns >> (octave - 2)) & 3) as usize;
        (4 * (octave - 10) + quarter).min(EXECUTION_BUCKETS - 1)
    }

    /// The range of bucket `b` (ns): [low, high).
    pub fn bounds_ns(b: usize) -> (u64, u64) {
        let low = |b: usize| {
            let (octave, quarter) = (b / 4 + 10, (b % 4) as u64);
            (4 + quarter) << (octave - 2)
        };
        (low(b), low(b + 1))
    }

    /// Counts one cycle that took `ns`.
    pub fn record(&mut self, ns: u64) {
        self.counts[Self::bucket(ns)] += 1;
    }

    /// Adds another histogram's counts to this one.
    pub fn add(&mut self, other: &ExecutionBuckets) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }

    /// Cycles counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }
}

/// The data sample kinds counted in [`LoopStatsSample::ipc`], in this order.
pub const IPC_KINDS: [&str; 4] = [
    "vehicle_state",
    "actuator_command",
    "guidance_command",
    "predicted_path",
];

/// A periodic loop's deadline accounting (`docs/ARCHITECTURE.md`, "Deadlines"), published with
/// every heartbeat (10 Hz) and at exit.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[repr(C)]
pub struct LoopStatsSample {
    /// Stamp.
    pub stamp: Stamp,
    /// [`LoopKind`] code.
    pub kind: u32,
    /// Which instance of that kind: the aircraft index, or 0 for a loop of all aircraft.
    pub instance: u32,
    /// 1 in the last sample a loop publishes (at its exit), else 0.
    pub is_final: u32,
    /// Padding (zero).
    pub reserved: u32,
    /// The loop's period (ns).
    pub period_ns: u64,
    /// Its relative deadline (ns).
    pub deadline_ns: u64,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that finished after their deadline.
    pub deadline_misses: u64,
    /// Releases skipped because a cycle ran past them.
    pub skipped_releases: u64,
    /// Release jitter: start minus release.
    pub jitter: PercentilesNs,
    /// Execution time: finish minus start.
    pub execution: PercentilesNs,
    /// Age of the newest input when the cycle used it.
    pub input_age: PercentilesNs,
    /// Index of the cycle with the longest execution time.
    pub worst_cycle: u64,
    /// Its simulated time.
    #[serde(rename = "worst_cycle_sim_time_ns")]
    pub worst_cycle_sim_time: SimTime,
    /// Its execution time (ns).
    pub worst_cycle_ns: u64,
    /// MPC only: QP solves, failed solves, and the most interior-point iterations of one solve.
    pub solves: u64,
    /// MPC only: solves that failed.
    pub solve_failures: u64,
    /// MPC only: the most iterations of one solve.
    pub iterations_max: u64,
    /// End-to-end latency this loop measured on receipt: for the sim, state published to
    /// actuator command received; for an autopilot, state published to the guidance computed
    /// from it received; unused (zero) for the MPC.
    pub latency: PercentilesNs,
    /// This process's traffic per data sample kind ([`IPC_KINDS`] order).
    pub ipc: [IpcCounts; 4],
    /// Calls into the system heap the process made in its steady-state loop (after its first
    /// [`STEADY_STATE_AFTER`] cycles); `u64::MAX` if not counted.
    pub steady_state_allocations: u64,
    /// Small blocks the steady-state loop took from the process's fixed pool instead (the
    /// process runtime's `alloc_count`; iceoryx2 takes one per sample sent); `u64::MAX` if not
    /// counted.
    pub steady_state_pool_blocks: u64,
    /// The most pool blocks in use at once, over the whole run.
    pub pool_high_water_blocks: u64,
    /// Inputs that came too late for the cycle they were meant for, which ran on the previous
    /// one instead (the sim: actuator commands after their window, the previous command held).
    pub late_inputs: u64,
    /// Times the loop entered its fail-safe because an input went stale (`docs/ARCHITECTURE.md`,
    /// "Fail-safes"): an autopilot without fresh guidance holding wings level at its altitude and
    /// airspeed, the sim without fresh actuator commands holding an aircraft's trim, the MPC
    /// without fresh states not planning.
    pub failsafe_entries: u64,
    /// Cycles run in the fail-safe.
    pub failsafe_cycles: u64,
    /// When the latest fail-safe spell began; [`MonoTime::ZERO`] before any. With
    /// `failsafe_left` it tells the launcher of a spell shorter than a heartbeat too.
    #[serde(rename = "failsafe_entered_ns")]
    pub failsafe_entered: MonoTime,
    /// When that spell ended; [`MonoTime::ZERO`] while it lasts (or before any).
    #[serde(rename = "failsafe_left_ns")]
    pub failsafe_left: MonoTime,
    /// Execution times (the same cycles as `execution`) as a histogram.
    pub execution_buckets: ExecutionBuckets,
    /// How late each timed wake-up came after the time it asked for (a realtime loop that
    /// sleeps; empty in lockstep and for a loop that never slept).
    #[serde(default)]
    pub wake: PercentilesNs,
    /// How long each cycle that polled spent polling, for its release or its inputs.
    #[serde(default)]
    pub poll: PercentilesNs,
    /// All the loop's polling so far (ns): over the cycles' periods, its share of a core.
    #[serde(default)]
    pub polling_ns: u64,
    /// How long each cycle took to publish its outputs (part of its execution time).
    #[serde(default)]
    pub publish: PercentilesNs,
}

/// Cycles a loop runs before its allocations are counted as steady state (start-up fills
/// buffers that then keep their capacity).
pub const STEADY_STATE_AFTER: u64 = 20;

impl LoopStatsSample {
    /// Known kind and flags.
    pub fn validate(&self) -> Result<(), SampleError> {
        LoopKind::from_code(self.kind)?;
        if self.is_final > 1 {
            return Err(SampleError::UnknownCode("final flag"));
        }
        Ok(())
    }
}

/// What the launcher tells every process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlCode {
    /// Start the run; `value` is the first release time (CLOCK_MONOTONIC, ns).
    Start = 1,
    /// Stop at the next chance and exit cleanly; to a process that has finished its loop, leave
    /// (the launcher sends it once every process is done).
    Stop = 2,
    /// Lockstep flow control: the launcher has recorded every state up to tick `value`.
    Recorded = 3,
}

/// A command from the launcher to the processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(C)]
pub struct ControlSample {
    /// Stamp.
    pub stamp: Stamp,
    /// [`ControlCode`].
    pub code: u32,
    /// Padding (zero).
    pub reserved: u32,
    /// The code's argument.
    pub value: u64,
}

impl ControlSample {
    /// The command it carries.
    pub fn code(&self) -> Result<ControlCode, SampleError> {
        match self.code {
            1 => Ok(ControlCode::Start),
            2 => Ok(ControlCode::Stop),
            3 => Ok(ControlCode::Recorded),
            _ => Err(SampleError::UnknownCode("control")),
        }
    }
}

/// Where a process is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ProcessState {
    /// Its ports are open: it can be started.
    Ready = 1,
    /// It has finished its last cycle and published its final statistics.
    Done = 2,
    /// It stopped on an error (its stderr says which).
    Failed = 3,
}

/// A process's report of its state to the launcher.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(C)]
pub struct StatusSample {
    /// Stamp.
    pub stamp: Stamp,
    /// [`LoopKind`] code of the process's loop.
    pub kind: u32,
    /// Its instance (aircraft index, or 0 for a process of all aircraft).
    pub instance: u32,
    /// [`ProcessState`] code.
    pub state: u32,
    /// Its process id.
    pub pid: u32,
}

impl StatusSample {
    /// The state it reports.
    pub fn state(&self) -> Result<ProcessState, SampleError> {
        match self.state {
            1 => Ok(ProcessState::Ready),
            2 => Ok(ProcessState::Done),
            3 => Ok(ProcessState::Failed),
            _ => Err(SampleError::UnknownCode("process state")),
        }
    }
}

/// QP solves one MPC cycle record can carry: one per aircraft of the largest run.
pub const MAX_SOLVES: usize = MAX_VEHICLES;

/// One MPC cycle, as the MPC process reports it for the run report: what each QP solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct MpcCycleSample {
    /// Stamp; its source is the state tick the cycle started from.
    pub stamp: Stamp,
    /// The MPC instance (aircraft index decentralized, 0 centralized).
    pub instance: u32,
    /// Solves in this cycle.
    pub solves: u32,
    /// Wall time of the whole cycle (ns).
    pub compute_ns: u64,
    /// Per solve: 1 if it gave a usable plan.
    pub solved: [u32; MAX_SOLVES],
    /// Per solve: interior-point iterations.
    pub iterations: [u32; MAX_SOLVES],
    /// Per solve: largest slack (m).
    pub max_slack_m: [f64; MAX_SOLVES],
    /// Per solve: clarabel's solve time (s).
    pub solver_time_s: [f64; MAX_SOLVES],
    /// Decentralized: what this aircraft knew of each other aircraft (index: the other
    /// aircraft) in this cycle.
    pub neighbours: [NeighbourRecord; MAX_VEHICLES],
}

/// What one decentralized MPC cycle knew of one other aircraft: whether its QP held it (and
/// its plan's age), the fate of the plan of it that came in this cycle, and the counts of the
/// link from it so far.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct NeighbourRecord {
    /// 1 if the QP held it.
    pub held: u32,
    /// 1 if `age_s` is known (a plan of it has come).
    pub aged: u32,
    /// Its plan's age at the plan's start (s).
    pub age_s: f64,
    /// The fate of the plan of it that came in this cycle: 0 none came, 1 delivered, 2
    /// dropped by loss, 3 by the burst chain, 4 out of range.
    pub fate: u32,
    /// Padding (zero).
    pub reserved: u32,
    /// That plan's send time (simulated s).
    pub fate_sent_s: f64,
    /// Delivered: its delay (s).
    pub fate_delay_s: f64,
    /// The link from it to here so far.
    pub count: links::LinkCount,
}

impl NeighbourRecord {
    /// Sets the fate of a plan sent at `sent_s`.
    pub fn set_fate(&mut self, fate: &links::Fate, sent_s: f64) {
        (self.fate, self.fate_delay_s) = match *fate {
            links::Fate::Delivered { delay_s } => (1, delay_s),
            links::Fate::Dropped(links::DropCause::Loss) => (2, 0.0),
            links::Fate::Dropped(links::DropCause::Burst) => (3, 0.0),
            links::Fate::Dropped(links::DropCause::OutOfRange) => (4, 0.0),
        };
        self.fate_sent_s = sent_s;
    }

    /// The fate of the plan that came in this cycle, if one did.
    pub fn fate(&self) -> Option<links::Fate> {
        Some(match self.fate {
            1 => links::Fate::Delivered {
                delay_s: self.fate_delay_s,
            },
            2 => links::Fate::Dropped(links::DropCause::Loss),
            3 => links::Fate::Dropped(links::DropCause::Burst),
            4 => links::Fate::Dropped(links::DropCause::OutOfRange),
            _ => return None,
        })
    }
}

impl MpcCycleSample {
    /// At most [`MAX_SOLVES`] solves, flags 0 or 1, finite numbers.
    pub fn validate(&self, count: usize) -> Result<(), SampleError> {
        in_range(self.instance, count)?;
        let n = self.solves as usize;
        if n > MAX_SOLVES {
            return Err(SampleError::BadLength {
                steps: self.solves,
                capacity: MAX_SOLVES,
            });
        }
        if self.solved[..n].iter().any(|&f| f > 1) {
            return Err(SampleError::UnknownCode("solved flag"));
        }
        finite(&self.max_slack_m[..n])?;
        finite(&self.solver_time_s[..n])?;
        for r in &self.neighbours {
            if r.held > 1 || r.aged > 1 || r.fate > 4 {
                return Err(SampleError::UnknownCode("neighbour record flag"));
            }
            finite(&[r.age_s, r.fate_sent_s, r.fate_delay_s])?;
        }
        Ok(())
    }
}

// The layouts are part of the protocol between separately built binaries: any change must be
// deliberate.
const _: () = assert!(size_of::<ControlSample>() == 48 + 16);
const _: () = assert!(size_of::<StatusSample>() == 48 + 16);
const _: () = assert!(size_of::<links::LinkCount>() == 7 * 8);
const _: () = assert!(size_of::<NeighbourRecord>() == 4 + 4 + 8 + 4 + 4 + 8 + 8 + 7 * 8);
const _: () = assert!(
    size_of::<MpcCycleSample>()
        == 48 + 16 + MAX_SOLVES * (4 + 4 + 8 + 8) + MAX_VEHICLES * size_of::<NeighbourRecord>()
);
const _: () = assert!(size_of::<Stamp>() == 48);
const _: () = assert!(size_of::<VehicleStateSample>() == 48 + 8 + 8 + 8 * 18);
const _: () = assert!(size_of::<ActuatorSample>() == 48 + 8 + 32);
const _: () = assert!(size_of::<PlantCheckpointSample>() == 48 + 8 + 8 + 8 * 26 + 4 * 8);
const _: () = assert!(size_of::<GuidanceSample>() == 48 + 8 + 8 + 40);
const _: () = assert!(
    size_of::<PredictedPathSample>()
        == 48
            + 8
            + 16
            + 8 * (3 * (PATH_CAPACITY + 1) * 2 + 3 * PATH_CAPACITY + PATH_CAPACITY)
            + 8 * (PATH_CAPACITY + 1)
);
const _: () = assert!(size_of::<PercentilesNs>() == 48);
const _: () = assert!(size_of::<IpcCounts>() == 32);
const _: () = assert!(
    size_of::<LoopStatsSample>()
        == 48
            + 16
            + 5 * 8
            + 3 * 48
            + 6 * 8
            + 48
            + 4 * 32
            + 8 * 8
            + EXECUTION_BUCKETS * 8
            + 2 * 48
            + 8
            + 48
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn execution_buckets_tile_the_range_in_quarter_octaves() {
        assert_eq!(ExecutionBuckets::bucket(0), 0);
        assert_eq!(ExecutionBuckets::bucket(1023), 0);
        assert_eq!(ExecutionBuckets::bounds_ns(0), (1024, 1280));
        // Every bucket's range starts where the previous one's ends, and its bounds map to it.
        for b in 1..EXECUTION_BUCKETS {
            let (low, high) = ExecutionBuckets::bounds_ns(b);
            assert_eq!(low, ExecutionBuckets::bounds_ns(b - 1).1);
            assert_eq!(ExecutionBuckets::bucket(low), b);
            if b < EXECUTION_BUCKETS - 1 {
                assert_eq!(ExecutionBuckets::bucket(high - 1), b);
            }
        }
        // 5 ms falls in [4.194, 5.243) ms; a minute in the last bucket.
        let b = ExecutionBuckets::bucket(5_000_000);
        assert_eq!(ExecutionBuckets::bounds_ns(b), (4_194_304, 5_242_880));
        assert_eq!(
            ExecutionBuckets::bucket(60_000_000_000),
            EXECUTION_BUCKETS - 1
        );
        let mut h = ExecutionBuckets::default();
        h.record(5_000_000);
        h.record(10);
        let mut sum = h;
        sum.add(&h);
        assert_eq!((h.total(), sum.total(), sum.counts[b]), (2, 4, 2));
    }

    fn state() -> VehicleState {
        VehicleState {
            time_s: 12.345,
            position_ned_m: Vector3::new(1.0, -2.0, -100.0),
            velocity_ned_mps: Vector3::new(24.0, 1.0, -0.5),
            roll_rad: 0.1,
            pitch_rad: 0.05,
            yaw_rad: -3.0,
            omega_body_rps: Vector3::new(0.01, -0.02, 0.03),
            airspeed_mps: 25.1,
            alpha_rad: 0.04,
            beta_rad: -0.001,
            course_rad: 0.0416,
            flight_path_rad: 0.02,
            ground_speed_mps: 24.02,
        }
    }

    #[test]
    fn samples_carry_the_library_types_bit_for_bit() {
        let s = state();
        let sample = VehicleStateSample::new(Stamp::default(), 2, &s);
        assert_eq!(sample.state(), s);
        assert_eq!(sample.validate(3), Ok(()));

        let a = ActuatorCommand {
            elevator_rad: -0.125,
            aileron_rad: 0.003,
            rudder_rad: -0.0003,
            throttle: 0.6768,
        };
        assert_eq!(ActuatorSample::new(Stamp::default(), 0, &a).command(), a);

        for (climb, roll) in [(None, None), (Some(1.5), None), (None, Some(-0.2))] {
            let g = GuidanceCommand {
                airspeed_mps: 26.0,
                course_rad: 1.2,
                altitude_m: 120.0,
                climb_rate_mps: climb,
                roll_feedforward_rad: roll,
            };
            let sample =
                GuidanceSample::new(Stamp::default(), 1, SimTime::from_nanos(5_000_000), &g);
            assert_eq!(sample.command(), g);
            assert_eq!(sample.validate(3), Ok(()));
        }
    }

    #[test]
    fn validation_refuses_non_finite_numbers_and_foreign_aircraft() {
        let mut sample = VehicleStateSample::new(Stamp::default(), 1, &state());
        assert_eq!(
            sample.validate(1),
            Err(SampleError::VehicleOutOfRange {
                vehicle: 1,
                count: 1
            })
        );
        sample.air_data[3] = f64::NAN;
        assert_eq!(sample.validate(3), Err(SampleError::NotFinite));

        let mut g = GuidanceSample::new(
            Stamp::default(),
            0,
            SimTime::ZERO,
            &GuidanceCommand::hold(25.0, 0.0, 100.0),
        );
        g.present = 4;
        assert_eq!(
            g.validate(3),
            Err(SampleError::UnknownCode("guidance field flags"))
        );

        let mut path = PredictedPathSample::empty(Stamp::default(), 0);
        assert_eq!(path.validate(3), Ok(()));
        path.steps = PATH_CAPACITY as u32 + 1;
        assert!(matches!(
            path.validate(3),
            Err(SampleError::BadLength { .. })
        ));
        path.steps = 2;
        path.step_s = 0.5;
        assert_eq!(path.validate(3), Ok(()));
        path.altitude_commands_m[1] = f64::INFINITY;
        assert_eq!(path.validate(3), Err(SampleError::NotFinite));
        // Past the steps in use nothing is read.
        path.altitude_commands_m[1] = 0.0;
        path.altitude_commands_m[5] = f64::NAN;
        assert_eq!(path.validate(3), Ok(()));

        let mut stats = LoopStatsSample::default();
        assert_eq!(stats.validate(), Ok(()));
        stats.kind = 7;
        assert_eq!(stats.validate(), Err(SampleError::UnknownCode("loop kind")));
    }
}
