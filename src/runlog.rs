//! A run's log (`--log FILE.mcap`) and live view (`--live`): every sample of the run in an MCAP
//! file that Foxglove opens, and that `formation report FILE.mcap` reads back to make the report
//! again; the same messages served to Foxglove as the run flies ([`crate::live`]).
//!
//! The samples are protobuf: the project's own by `proto/formation.proto`, whose compiled
//! descriptors each channel carries as its schema, and Foxglove's own for the 3-D view. The two
//! documents, `/run/info` and `/run/end`, are JSON. Channels (i is the aircraft):
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/run/info` | `formation.RunInfo` (JSON) | once, first: the scenario's text, mode, clock, duration, the log's format |
//! | `/aircraft/i/state` | `formation.VehicleState` | every state the sim published (200 Hz) |
//! | `/aircraft/i/actuators` | `formation.ActuatorCommand` | every autopilot command |
//! | `/aircraft/i/guidance` | `formation.GuidanceCommand` | every MPC command |
//! | `/aircraft/i/plan` | `formation.PredictedPath` | every plan over the horizon |
//! | `/mpc/cycles` | `formation.MpcCycle` | every MPC cycle: compute time and QP solves |
//! | `/loops` | `formation.LoopStats` | every loop heartbeat: deadline accounting |
//! | `/tf` | `foxglove.FrameTransform` | 50 Hz: each aircraft's pose, frame `aircraft_i` in `world` |
//! | `/scene` | `foxglove.SceneUpdate` | 2 Hz: route, obstacles, aircraft, plans in 3-D |
//! | `/run/end` | `formation.RunEnd` (JSON) | once, last: what the run's end adds |
//!
//! Frame `world` is east-north-up (x east, y north, z up, metres from the scenario's origin);
//! each `aircraft_i` frame is forward-left-up. Log times are simulated time (ns).
//!
//! The stack's launcher writes as the samples arrive; the in-process run passes the same samples
//! ([`Recorder`]). A write error does not stop the flight: it is kept and returned at the end.
//! A log of format 1 (every message JSON, before the live view) still reads back.

use crate::faults::FaultRecord;
use crate::live::{ChannelSpec, LiveError, LiveServer, LiveWaiter};
use crate::log_codec::{FORMATION_DESCRIPTORS, LOG_FORMAT, Own, ProtoSchema, encode_foxglove};
pub use crate::recorder::{NoRecorder, Recorder};
use crate::recording::{MpcCycle, Recording, Row, RowAssembler};
use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, LinePrimitive, Point3, Pose,
    Quaternion, SceneEntity, SceneUpdate, Timestamp,
};
use hdrhistogram::Histogram;
use mpc::SolveRecord;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use shared::VehicleState;
use shared::samples::{
    ActuatorSample, GuidanceSample, IpcCounts, LoopStatsSample, PredictedPathSample, Stamp,
};
use shared::scenario::Scenario;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a log could not be written or read.
#[derive(Debug, Error)]
pub enum LogError {
    /// The file could not be created, written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP layer refused.
    #[error("{path}: MCAP: {detail}")]
    Mcap {
        /// The file.
        path: String,
        /// Why.
        detail: String,
    },
    /// Writing failed part way (a full disk, say): the log ends at its last whole chunk, and
    /// nothing after the error was written.
    #[error(
        "{path}: the log ended early, after {messages} messages (up to {up_to_s:.2} s of \
         simulated time; {not_written} later samples not written): {detail}; it reads back up \
         to its last whole chunk"
    )]
    Ended {
        /// The file.
        path: String,
        /// The first write error.
        detail: String,
        /// Messages handed to the MCAP writer before it.
        messages: u64,
        /// Log time of the newest of them (s).
        up_to_s: f64,
        /// Samples that came after it.
        not_written: u64,
    },
    /// The live view could not start.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// A log of a format newer than this program reads.
    #[error(
        "{path}: written by {written_by} in log format {format}; this formation reads formats \
         1 to {LOG_FORMAT}: read it with a version as new as the one that wrote it"
    )]
    NewerFormat {
        /// The file.
        path: String,
        /// Its format.
        format: u32,
        /// The program that wrote it.
        written_by: String,
    },
    /// The file is MCAP but not a log of this program, or a part of it is missing or bad.
    #[error("{path}: not a formation run log: {detail}")]
    NotALog {
        /// The file.
        path: String,
        /// What is wrong.
        detail: String,
    },
}

/// `/run/info`: what was flown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// The scenario file's text.
    pub scenario_text: String,
    /// The file name it was loaded as (`scenarios/triangle.toml` for a shipped one).
    pub scenario_file: String,
    /// The MPC mode flown (after any override).
    pub mode: shared::scenario::MpcMode,
    /// The formation architecture flown (after any override).
    pub architecture: shared::Architecture,
    /// `inprocess`, `lockstep` or `realtime`.
    pub clock: String,
    /// Simulated seconds asked for.
    pub duration_s: f64,
    /// The log's format ([`LOG_FORMAT`] when this program writes it; 1 in a log from before
    /// the field).
    #[serde(default = "format_1")]
    pub log_format: u32,
    /// The program and version that wrote the log (empty in a log of format 1).
    #[serde(default)]
    pub written_by: String,
}

fn format_1() -> u32 {
    1
}

impl RunInfo {
    /// The scenario as flown: its text loaded again, with the mode and architecture of the run.
    pub fn scenario(&self) -> Result<Scenario, shared::ScenarioError> {
        let mut s = Scenario::from_toml_str(&self.scenario_text, &self.scenario_file)?;
        s.mpc.mode = self.mode;
        s.formation.architecture = self.architecture;
        Ok(s)
    }
}

/// `/run/end`: what only the end of a run knows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RunEnd {
    /// Simulated seconds recorded.
    pub sim_time_s: f64,
    /// Cut short by a signal.
    pub interrupted: bool,
    /// The stack's launcher's own receiving per sample kind; `None` in process.
    pub launcher_ipc: Option<[IpcCounts; 4]>,
    /// In process: the aircraft-period wall times (ns) as (value, count) pairs of the histogram.
    pub vehicle_period_ns: Vec<(u64, u64)>,
    /// The stack: the newest faults in full (every one of a run with at most
    /// [`crate::faults::FAULTS_KEPT`]).
    pub faults: Option<Vec<FaultRecord>>,
    /// The stack: every fault, tallied by kind of target and fault (absent in a log from
    /// before the tallies: its `faults` are every fault).
    #[serde(default)]
    pub fault_tallies: Option<Vec<crate::faults::FaultTally>>,
    /// The run was a `formation soak` (its report lists the faults even when there were none).
    #[serde(default)]
    pub soak: bool,
    /// Samples the log dropped because its queue was full (a realtime run never waits for its
    /// log).
    #[serde(default)]
    pub log_dropped: u64,
    /// The stack: every process incarnation's memory and descriptors.
    #[serde(default)]
    pub resources: Option<Vec<crate::soak::ResourceReport>>,
}

/// One QP solve as logged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct SolveMessage {
    solved: bool,
    iterations: u32,
    max_slack_m: f64,
    solver_time_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct MpcCycleMessage {
    time_s: f64,
    compute_s: f64,
    solves: Vec<SolveMessage>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct StateMessage {
    stamp: Stamp,
    vehicle: u32,
    state: VehicleState,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct EstimateMessage {
    stamp: Stamp,
    vehicle: u32,
    state: VehicleState,
    untrusted: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct LoopStatsMessage {
    process: String,
    stats: LoopStatsSample,
}

/// Scene updates per second of simulated time.
const SCENE_HZ: u64 = 2;

/// Transforms per second of simulated time and aircraft: the 3-D view's frame rate. Every state
/// is in `/aircraft/i/state`; `/tf` only moves the aircraft in the view (at 200 Hz it was 7 MB
/// of the default run's 48).
pub const TF_HZ: u64 = 50;

/// The aircraft body drawn in the scene: the Aerosonde's span, its length about half of it (m).
const BODY_SIZE_M: (f64, f64, f64) = (1.5, 2.9, 0.3);

/// The log's channels: each one's index in the list [`channel_specs`] makes, which is the order
/// of their ids in the file and on the live view.
struct Channels {
    info: usize,
    state: Vec<usize>,
    actuators: Vec<usize>,
    guidance: Vec<usize>,
    plan: Vec<usize>,
    mpc: usize,
    loops: usize,
    tf: usize,
    scene: usize,
    end: usize,
    /// With sensors: each aircraft's navigation estimates (after every other channel, so that
    /// a run without sensors has the channels it always had).
    estimate: Vec<usize>,
}

fn object(title: &str, properties: Value) -> Vec<u8> {
    json!({"title": title, "type": "object", "properties": properties})
        .to_string()
        .into_bytes()
}

fn number() -> Value {
    json!({"type": "number"})
}

/// Every channel of a log of `n` aircraft, their estimates too if `sensors`.
fn channel_specs(n: usize, sensors: bool) -> (Vec<ChannelSpec>, Channels) {
    let mut specs = Vec::new();
    let mut add = |topic: String, spec: &dyn Fn(String) -> ChannelSpec| {
        specs.push(spec(topic));
        specs.len() - 1
    };
    let json_doc = |name: &'static str, properties: Value| {
        move |topic: String| ChannelSpec {
            topic,
            schema_name: name.to_string(),
            schema_encoding: "jsonschema",
            schema_data: object(name, properties.clone()),
            message_encoding: "json",
        }
    };
    let own = |own: Own| {
        move |topic: String| ChannelSpec {
            topic,
            schema_name: own.schema_name().to_string(),
            schema_encoding: "protobuf",
            schema_data: FORMATION_DESCRIPTORS.to_vec(),
            message_encoding: "protobuf",
        }
    };
    fn foxglove_spec<T: foxglove::Encode>(topic: String) -> ChannelSpec {
        // Every message type of the foxglove crate has its schema.
        let schema = T::get_schema().unwrap_or_else(|| panic!("{topic}: a schema"));
        ChannelSpec {
            topic,
            schema_name: schema.name,
            schema_encoding: "protobuf",
            schema_data: schema.data.into_owned(),
            message_encoding: "protobuf",
        }
    }
    let info = add(
        "/run/info".into(),
        &json_doc(
            "formation.RunInfo",
            json!({"scenario_text": {"type": "string"}, "scenario_file": {"type": "string"},
                   "mode": {"type": "string"}, "architecture": {"type": "string"},
                   "clock": {"type": "string"}, "duration_s": number(),
                   "log_format": {"type": "integer"}, "written_by": {"type": "string"}}),
        ),
    );
    let mut per = |what: &str, kind: Own| -> Vec<usize> {
        (0..n)
            .map(|i| add(format!("/aircraft/{i}/{what}"), &own(kind)))
            .collect()
    };
    let state = per("state", Own::VehicleState);
    let actuators = per("actuators", Own::ActuatorCommand);
    let guidance = per("guidance", Own::GuidanceCommand);
    let plan = per("plan", Own::PredictedPath);
    let mut channels = Channels {
        info,
        state,
        actuators,
        guidance,
        plan,
        mpc: add("/mpc/cycles".into(), &own(Own::MpcCycle)),
        loops: add("/loops".into(), &own(Own::LoopStats)),
        tf: add("/tf".into(), &foxglove_spec::<FrameTransform>),
        scene: add("/scene".into(), &foxglove_spec::<SceneUpdate>),
        estimate: Vec::new(),
        end: add(
            "/run/end".into(),
            &json_doc(
                "formation.RunEnd",
                json!({"sim_time_s": number(), "interrupted": {"type": "boolean"},
                       "launcher_ipc": {"type": ["array", "null"]},
                       "vehicle_period_ns": {"type": "array"},
                       "faults": {"type": ["array", "null"]},
                       "fault_tallies": {"type": ["array", "null"]}, "soak": {"type": "boolean"},
                       "log_dropped": {"type": "integer"},
                       "resources": {"type": ["array", "null"]}}),
            ),
        ),
    };
    if sensors {
        channels.estimate = (0..n)
            .map(|i| {
                add(
                    format!("/aircraft/{i}/estimate"),
                    &own(Own::VehicleEstimate),
                )
            })
            .collect();
    }
    (specs, channels)
}

/// The project's own schemas, found once.
struct OwnSchemas {
    state: ProtoSchema,
    estimate: ProtoSchema,
    actuator: ProtoSchema,
    guidance: ProtoSchema,
    plan: ProtoSchema,
    mpc: ProtoSchema,
    loops: ProtoSchema,
}

impl OwnSchemas {
    fn new() -> Self {
        Self {
            state: ProtoSchema::own(Own::VehicleState),
            estimate: ProtoSchema::own(Own::VehicleEstimate),
            actuator: ProtoSchema::own(Own::ActuatorCommand),
            guidance: ProtoSchema::own(Own::GuidanceCommand),
            plan: ProtoSchema::own(Own::PredictedPath),
            mpc: ProtoSchema::own(Own::MpcCycle),
            loops: ProtoSchema::own(Own::LoopStats),
        }
    }
}

/// The MCAP file a log writes.
struct LogFile {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// Each channel's id in the file, by its index.
    ids: Vec<u16>,
    sequence: u32,
}

impl LogFile {
    /// Creates the file with every channel of `specs`.
    fn create(path: &Path, specs: &[ChannelSpec]) -> Result<Self, LogError> {
        let name = path.display().to_string();
        let mcap_err = |e: mcap::McapError| LogError::Mcap {
            path: name.clone(),
            detail: e.to_string(),
        };
        let file = File::create(path).map_err(|source| LogError::Io {
            path: name.clone(),
            source,
        })?;
        // Compressed (zstd) in the writing thread: no compression workers beside the stack.
        let mut w = mcap::WriteOptions::new()
            .compression_threads(0)
            .library(written_by())
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let none = BTreeMap::new();
        let mut schemas: Vec<(String, u16)> = Vec::new();
        let mut ids = Vec::with_capacity(specs.len());
        for s in specs {
            let schema = match schemas.iter().find(|(n, _)| *n == s.schema_name) {
                Some(&(_, id)) => id,
                None => {
                    let id = w
                        .add_schema(&s.schema_name, s.schema_encoding, &s.schema_data)
                        .map_err(mcap_err)?;
                    schemas.push((s.schema_name.clone(), id));
                    id
                }
            };
            ids.push(
                w.add_channel(schema, &s.topic, s.message_encoding, &none)
                    .map_err(mcap_err)?,
            );
        }
        Ok(Self {
            path: path.to_path_buf(),
            writer: Some(w),
            ids,
            sequence: 0,
        })
    }

    fn write(&mut self, channel: usize, log_time_ns: u64, bytes: &[u8]) -> Result<(), String> {
        let (Some(w), Some(&id)) = (self.writer.as_mut(), self.ids.get(channel)) else {
            return Ok(());
        };
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        w.write_to_known_channel(&header, bytes)
            .map_err(|e| runtime::process::error_line(&e))
    }

    fn finish(&mut self) -> Result<(), String> {
        match self.writer.take() {
            Some(mut w) => w
                .finish()
                .map(|_| ())
                .map_err(|e| runtime::process::error_line(&e)),
            None => Ok(()),
        }
    }
}

/// What a log's writing thread owns: the encoding of every message, and where they go.
struct LogWriter {
    file: Option<LogFile>,
    live: Option<LiveServer>,
    channels: Channels,
    schemas: OwnSchemas,
    /// The file's first write error (or a message that would not encode).
    error: Option<String>,
    /// Messages written to the file (or, without one, handed to the live view).
    messages: u64,
    /// Log time of the newest of them (ns).
    last_ns: u64,
    /// Entries that came after a write error, not written.
    after_error: u64,
    scenario: Scenario,
    next_scene_ns: u64,
    /// Each aircraft's next transform (ns).
    next_tf_ns: Vec<u64>,
    /// The route's points (ENU, one a second over the run or a lap), for the scene.
    route_enu: Vec<Point3>,
    /// Each aircraft's latest plan (ENU points), for the scene.
    plans: Vec<Vec<Point3>>,
}

impl std::fmt::Debug for LogWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogWriter")
            .field("path", &self.file.as_ref().map(|f| &f.path))
            .field("messages", &self.messages)
            .finish()
    }
}

/// Who wrote a log: this program and its version.
fn written_by() -> String {
    format!("formation {}", env!("CARGO_PKG_VERSION"))
}

fn time_of(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

fn enu(p_ned: &Vector3<f64>) -> Point3 {
    Point3 {
        x: p_ned.y,
        y: p_ned.x,
        z: -p_ned.z,
    }
}

fn vector(p: Point3) -> foxglove::messages::Vector3 {
    foxglove::messages::Vector3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

/// The orientation of an aircraft's forward-left-up body frame in the east-north-up world, from
/// its roll, pitch and yaw (the NED/FRD Euler angles).
pub fn orientation_enu(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> UnitQuaternion<f64> {
    let ned_frd = Rotation3::from_euler_angles(roll_rad, pitch_rad, yaw_rad);
    // NED to ENU swaps north and east and turns down to up; FRD to FLU turns right and down.
    let enu_ned = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
    let frd_flu = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
    let m = enu_ned * ned_frd.matrix() * frd_flu;
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

fn color(i: usize, alpha: f64) -> Color {
    // The plots' colours.
    let (r, g, b) = crate::plots::TAB10[i % crate::plots::TAB10.len()];
    Color {
        r: f64::from(r) / 255.0,
        g: f64::from(g) / 255.0,
        b: f64::from(b) / 255.0,
        a: alpha,
    }
}

fn identity_pose(position: Point3) -> Pose {
    Pose {
        position: Some(vector(position)),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

fn origin() -> Point3 {
    Point3 {
        x: 0.0,
        y: 0.0,
        z: 0.0,
    }
}

fn entity(ns: u64, frame: &str, id: &str, frame_locked: bool) -> SceneEntity {
    SceneEntity {
        timestamp: Some(time_of(ns)),
        frame_id: frame.to_string(),
        id: id.to_string(),
        lifetime: Some(foxglove::messages::Duration::new(0, 0)),
        frame_locked,
        ..SceneEntity::default()
    }
}

fn line(points: Vec<Point3>, thickness: f64, c: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
        pose: Some(identity_pose(origin())),
        thickness,
        scale_invariant: true,
        points,
        color: Some(c),
        ..LinePrimitive::default()
    }
}

impl LogWriter {
    /// Creates the log's file (if any) and live view (if any) and writes `/run/info`.
    fn create(targets: &LogTargets, scenario: &Scenario, info: &RunInfo) -> Result<Self, LogError> {
        let n = scenario.vehicles.len();
        let (specs, channels) = channel_specs(n, scenario.sensors.is_some());
        let file = match &targets.file {
            Some(path) => Some(LogFile::create(path, &specs)?),
            None => None,
        };
        let live = match targets.live {
            Some(addr) => Some(LiveServer::start(addr, &specs)?),
            None => None,
        };
        let mut log = Self {
            file,
            live,
            channels,
            schemas: OwnSchemas::new(),
            error: None,
            messages: 0,
            last_ns: 0,
            after_error: 0,
            scenario: scenario.clone(),
            next_scene_ns: 0,
            next_tf_ns: vec![0; n],
            route_enu: {
                let end = scenario.route.lap_duration_s().max(scenario.duration_s);
                (0..=end.ceil() as usize)
                    .map(|k| enu(&scenario.route.at_time(k as f64).position_ned_m))
                    .collect()
            },
            plans: vec![Vec::new(); n],
        };
        let info = RunInfo {
            log_format: LOG_FORMAT,
            written_by: written_by(),
            ..info.clone()
        };
        let info_channel = log.channels.info;
        log.put(info_channel, 0, json!(info).to_string().as_bytes());
        match log.error.take() {
            Some(detail) => Err(LogError::Mcap {
                path: targets.file_name(),
                detail,
            }),
            None => Ok(log),
        }
    }

    /// Hands a message to the live view and writes it to the file.
    fn put(&mut self, channel: usize, log_time_ns: u64, bytes: &[u8]) {
        if let Some(live) = self.live.as_mut() {
            live.publish(channel, log_time_ns, bytes);
        }
        if self.error.is_some() {
            return;
        }
        if let Some(file) = self.file.as_mut()
            && let Err(e) = file.write(channel, log_time_ns, bytes)
        {
            self.error = Some(e);
            return;
        }
        self.messages += 1;
        self.last_ns = self.last_ns.max(log_time_ns);
    }

    /// Encodes one of the project's own messages with `schema` and puts it.
    fn put_own(
        &mut self,
        which: fn(&OwnSchemas) -> &ProtoSchema,
        channel: usize,
        ns: u64,
        value: &Value,
    ) {
        match which(&self.schemas).encode(value) {
            Ok(bytes) => self.put(channel, ns, &bytes),
            // A message of this program that its own schema refuses: the log ends, saying so.
            Err(e) => {
                if self.error.is_none() {
                    self.error = Some(e.to_string());
                }
            }
        }
    }

    fn scene(&mut self, ns: u64) {
        let t = ns as f64 * 1e-9;
        let mut entities = Vec::new();
        let grey = Color {
            r: 0.2,
            g: 0.2,
            b: 0.2,
            a: 0.8,
        };
        entities.push(SceneEntity {
            lines: vec![line(self.route_enu.clone(), 2.0, grey)],
            ..entity(ns, "world", "route", false)
        });
        for (k, o) in self.scenario.obstacles.iter().enumerate() {
            let c = o.center_at(t);
            let top = o
                .top_altitude_m
                .unwrap_or(self.scenario.mpc.bounds.altitude_max_m + 50.0);
            let d = 2.0 * o.radius_m;
            entities.push(SceneEntity {
                cylinders: vec![CylinderPrimitive {
                    pose: Some(identity_pose(Point3 {
                        x: c.y,
                        y: c.x,
                        z: 0.5 * top,
                    })),
                    size: Some(foxglove::messages::Vector3 { x: d, y: d, z: top }),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: Some(Color {
                        r: 0.5,
                        g: 0.5,
                        b: 0.5,
                        a: 0.6,
                    }),
                }],
                ..entity(ns, "world", &format!("obstacle_{k}"), false)
            });
        }
        for (i, plan) in self.plans.iter().enumerate() {
            let (x, y, z) = BODY_SIZE_M;
            let frame = format!("aircraft_{i}");
            entities.push(SceneEntity {
                cubes: vec![CubePrimitive {
                    pose: Some(identity_pose(origin())),
                    size: Some(foxglove::messages::Vector3 { x, y, z }),
                    color: Some(color(i, 1.0)),
                }],
                ..entity(ns, &frame, &frame, true)
            });
            if !plan.is_empty() {
                entities.push(SceneEntity {
                    lines: vec![line(plan.clone(), 1.5, color(i, 0.7))],
                    ..entity(ns, "world", &format!("plan_{i}"), false)
                });
            }
        }
        let scene = self.channels.scene;
        let bytes = encode_foxglove(&SceneUpdate {
            deletions: Vec::new(),
            entities,
        });
        self.put(scene, ns, &bytes);
    }

    /// An MPC cycle.
    fn mpc_cycle(&mut self, c: &MpcCycle) {
        let m = MpcCycleMessage {
            time_s: c.time_s,
            compute_s: c.compute_s,
            solves: c
                .solves
                .iter()
                .map(|s| SolveMessage {
                    solved: s.solved,
                    iterations: s.iterations,
                    max_slack_m: s.max_slack_m,
                    solver_time_s: s.solver_time_s,
                })
                .collect(),
        };
        let ns = shared::SimTime::from_secs(c.time_s).nanos();
        self.put_own(|s| &s.mpc, self.channels.mpc, ns, &json!(m));
    }

    /// Writes `/run/end` and closes the file and the live view; returns the messages written,
    /// or how far the log got before its first write error.
    fn finish(mut self, end: &RunEnd) -> Result<u64, LogError> {
        let ns = shared::SimTime::from_secs(end.sim_time_s).nanos();
        let channel = self.channels.end;
        self.put(channel, ns, json!(end).to_string().as_bytes());
        if let Some(live) = self.live.take() {
            live.stop();
        }
        let name = self
            .file
            .as_ref()
            .map(|f| f.path.display().to_string())
            .unwrap_or_default();
        if self.error.is_none()
            && let Some(file) = self.file.as_mut()
            && let Err(e) = file.finish()
        {
            self.error = Some(e);
        }
        match self.error.take() {
            None => Ok(self.messages),
            Some(detail) => Err(LogError::Ended {
                path: name,
                detail,
                messages: self.messages,
                up_to_s: self.last_ns as f64 * 1e-9,
                not_written: self.after_error,
            }),
        }
    }

    fn state(&mut self, sample: &shared::samples::VehicleStateSample) {
        let i = sample.vehicle as usize;
        let Some(&channel) = self.channels.state.get(i) else {
            return;
        };
        let state = sample.state();
        let ns = sample.stamp.sim_time.nanos();
        let message = StateMessage {
            stamp: sample.stamp,
            vehicle: sample.vehicle,
            state,
        };
        self.put_own(|s| &s.state, channel, ns, &json!(message));
        if let Some(next) = self.next_tf_ns.get_mut(i)
            && ns >= *next
        {
            let period = 1_000_000_000 / TF_HZ;
            *next = ns - ns % period + period;
            self.transform(i, ns, &state);
        }
        // The scene once every aircraft's state of the tick is in (the last aircraft's).
        if i + 1 == self.plans.len() && ns >= self.next_scene_ns {
            self.next_scene_ns = ns + 1_000_000_000 / SCENE_HZ;
            self.scene(ns);
        }
    }

    fn estimate(&mut self, sample: &shared::samples::VehicleStateSample) {
        let Some(&channel) = self.channels.estimate.get(sample.vehicle as usize) else {
            return;
        };
        let message = EstimateMessage {
            stamp: sample.stamp,
            vehicle: sample.vehicle,
            state: sample.state(),
            untrusted: sample.untrusted(),
        };
        let ns = sample.stamp.sim_time.nanos();
        self.put_own(|s| &s.estimate, channel, ns, &json!(message));
    }

    /// Aircraft `i`'s pose in the world at `ns`, on `/tf`.
    fn transform(&mut self, i: usize, ns: u64, state: &VehicleState) {
        let q = orientation_enu(state.roll_rad, state.pitch_rad, state.yaw_rad);
        let tf = FrameTransform {
            timestamp: Some(time_of(ns)),
            parent_frame_id: "world".into(),
            child_frame_id: format!("aircraft_{i}"),
            translation: Some(vector(enu(&state.position_ned_m))),
            rotation: Some(Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            }),
        };
        let tf_channel = self.channels.tf;
        self.put(tf_channel, ns, &encode_foxglove(&tf));
    }

    fn actuator(&mut self, sample: &ActuatorSample) {
        let Some(&channel) = self.channels.actuators.get(sample.vehicle as usize) else {
            return;
        };
        let c = sample.command();
        let value = json!({
            "stamp": sample.stamp, "vehicle": sample.vehicle,
            "elevator_rad": c.elevator_rad, "aileron_rad": c.aileron_rad,
            "rudder_rad": c.rudder_rad, "throttle": c.throttle
        });
        self.put_own(
            |s| &s.actuator,
            channel,
            sample.stamp.sim_time.nanos(),
            &value,
        );
    }

    fn guidance(&mut self, sample: &GuidanceSample) {
        let Some(&channel) = self.channels.guidance.get(sample.vehicle as usize) else {
            return;
        };
        let c = sample.command();
        let value = json!({
            "stamp": sample.stamp, "vehicle": sample.vehicle,
            "effective_s": sample.effective.secs(),
            "airspeed_mps": c.airspeed_mps, "course_rad": c.course_rad,
            "altitude_m": c.altitude_m, "climb_rate_mps": c.climb_rate_mps,
            "roll_feedforward_rad": c.roll_feedforward_rad
        });
        self.put_own(
            |s| &s.guidance,
            channel,
            sample.stamp.sim_time.nanos(),
            &value,
        );
    }

    fn path(&mut self, sample: &PredictedPathSample) {
        let i = sample.vehicle as usize;
        let Some(&channel) = self.channels.plan.get(i) else {
            return;
        };
        let steps = (sample.steps as usize + 1).min(sample.positions_ned_m.len());
        let points = if sample.steps == 0 {
            &[][..]
        } else {
            &sample.positions_ned_m[..steps]
        };
        if let Some(plan) = self.plans.get_mut(i) {
            *plan = points.iter().map(|p| enu(&Vector3::from(*p))).collect();
        }
        let value = json!({
            "stamp": sample.stamp, "vehicle": sample.vehicle,
            "start_time_s": sample.start_time_s, "step_s": sample.step_s,
            "positions_ned_m": points.iter().map(|p| json!({
                "north_m": p[0], "east_m": p[1], "down_m": p[2]})).collect::<Vec<_>>()
        });
        self.put_own(|s| &s.plan, channel, sample.stamp.sim_time.nanos(), &value);
    }

    fn loop_stats(&mut self, process: &str, sample: &LoopStatsSample) {
        let message = LoopStatsMessage {
            process: process.to_string(),
            stats: *sample,
        };
        let ns = sample.stamp.sim_time.nanos();
        self.put_own(|s| &s.loops, self.channels.loops, ns, &json!(message));
    }
}

/// What the run hands the writing thread.
enum Entry {
    State(shared::samples::VehicleStateSample),
    Estimate(shared::samples::VehicleStateSample),
    Actuator(ActuatorSample),
    Guidance(GuidanceSample),
    Path(Box<PredictedPathSample>),
    LoopStats(String, Box<LoopStatsSample>),
    Cycle(MpcCycle),
}

/// Entries the log's queue holds: about 4 s of a triangle's samples (3 aircraft: 600 states,
/// 600 commands a second, the plans and heartbeats), 4 MB at most.
pub const LOG_QUEUE_ENTRIES: usize = 16_384;

/// What the run does when the log's queue is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WhenFull {
    /// Drop the sample and count it: a realtime run never waits for its log.
    Drop,
    /// Wait for the writing thread: a run on simulated time (lockstep, in process) has no
    /// deadline to miss, and its log stays whole.
    Wait,
}

/// What a finished log holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogWritten {
    /// Messages written.
    pub messages: u64,
    /// Samples dropped because the queue was full ([`WhenFull::Drop`]).
    pub dropped: u64,
}

/// Where a run's samples go: a log file, a live view, or both.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LogTargets {
    /// The MCAP file (`--log`).
    pub file: Option<PathBuf>,
    /// The live view's address (`--live`).
    pub live: Option<SocketAddr>,
}

impl LogTargets {
    /// Neither a file nor a live view: nothing to record.
    pub fn is_empty(&self) -> bool {
        self.file.is_none() && self.live.is_none()
    }

    fn file_name(&self) -> String {
        self.file
            .as_ref()
            .map_or_else(|| "live view".to_string(), |p| p.display().to_string())
    }
}

/// The log of a run being flown. Samples go through a bounded queue to a writing thread in
/// SCHED_IDLE, which encodes each once, hands it to the live view and compresses and writes it
/// to the file, only when no loop of the stack wants the CPU. The queue's bound is the log's
/// whole memory: when it is full the sample is dropped and counted, or the run waits, as
/// [`WhenFull`] says. A write error (a full disk) ends the log at its last whole chunk; the run
/// and the live view go on, and [`RunLog::finish`] says how far the file got.
pub struct RunLog {
    name: String,
    to_writer: Option<std::sync::mpsc::SyncSender<Entry>>,
    when_full: WhenFull,
    dropped: u64,
    /// The live view's address and its first subscription, if it has one.
    live: Option<(SocketAddr, LiveWaiter)>,
    /// The writing thread, which hands the writer back when the channel closes.
    writing: Option<std::thread::JoinHandle<LogWriter>>,
}

impl std::fmt::Debug for RunLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunLog").field("name", &self.name).finish()
    }
}

impl RunLog {
    /// Creates the log's file and live view (as `targets` has them), writes `/run/info` and
    /// starts the writing thread.
    pub fn create(
        targets: &LogTargets,
        scenario: &Scenario,
        info: &RunInfo,
        when_full: WhenFull,
    ) -> Result<Self, LogError> {
        let mut writer = LogWriter::create(targets, scenario, info)?;
        let live = writer.live.as_ref().map(|l| (l.addr(), l.waiter()));
        let (to_writer, entries) = std::sync::mpsc::sync_channel::<Entry>(LOG_QUEUE_ENTRIES);
        let writing = std::thread::Builder::new()
            .name("run log".into())
            .spawn(move || {
                // Refused, the thread writes at normal priority: nothing to report.
                let _ = runtime::process::set_scheduler(runtime::process::Policy::Idle);
                for entry in entries {
                    // After a write error the queue is still emptied (a waiting run goes on)
                    // and the live view still served; the file takes nothing more.
                    if writer.error.is_some() {
                        writer.after_error += 1;
                    }
                    match entry {
                        Entry::State(s) => writer.state(&s),
                        Entry::Estimate(s) => writer.estimate(&s),
                        Entry::Actuator(s) => writer.actuator(&s),
                        Entry::Guidance(s) => writer.guidance(&s),
                        Entry::Path(s) => writer.path(&s),
                        Entry::LoopStats(p, s) => writer.loop_stats(&p, &s),
                        Entry::Cycle(c) => writer.mpc_cycle(&c),
                    }
                }
                writer
            })
            .map_err(|source| LogError::Io {
                path: targets.file_name(),
                source,
            })?;
        Ok(Self {
            name: targets.file_name(),
            to_writer: Some(to_writer),
            when_full,
            dropped: 0,
            live,
            writing: Some(writing),
        })
    }

    /// The live view's address, if the log has one.
    pub fn live_addr(&self) -> Option<SocketAddr> {
        self.live.as_ref().map(|(a, _)| *a)
    }

    /// Blocks until a client has subscribed to a channel of the live view (at once without
    /// one).
    pub fn wait_for_live_client(&self) {
        if let Some((_, waiter)) = &self.live {
            waiter.wait();
        }
    }

    fn send(&mut self, entry: Entry) {
        use std::sync::mpsc::TrySendError;
        // The thread only ends when the channel closes, in `finish`.
        let Some(tx) = &self.to_writer else { return };
        match self.when_full {
            WhenFull::Wait => {
                let _ = tx.send(entry);
            }
            WhenFull::Drop => match tx.try_send(entry) {
                Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                Err(TrySendError::Full(_)) => self.dropped += 1,
            },
        }
    }

    /// Samples dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Waits for everything queued to be written, writes `/run/end` (with the count of samples
    /// dropped) and closes the file. An error says how far the log got: it still reads back up
    /// to there.
    pub fn finish(mut self, end: &RunEnd) -> Result<LogWritten, LogError> {
        drop(self.to_writer.take());
        let writer = self
            .writing
            .take()
            .map(std::thread::JoinHandle::join)
            .and_then(Result::ok)
            .ok_or_else(|| LogError::Mcap {
                path: self.name.clone(),
                detail: "the writing thread failed".into(),
            })?;
        let end = RunEnd {
            log_dropped: self.dropped,
            ..end.clone()
        };
        writer.finish(&end).map(|messages| LogWritten {
            messages,
            dropped: self.dropped,
        })
    }
}

impl Recorder for RunLog {
    fn state(&mut self, sample: &shared::samples::VehicleStateSample) {
        self.send(Entry::State(*sample));
    }

    fn estimate(&mut self, sample: &shared::samples::VehicleStateSample) {
        self.send(Entry::Estimate(*sample));
    }

    fn actuator(&mut self, sample: &ActuatorSample) {
        self.send(Entry::Actuator(*sample));
    }

    fn guidance(&mut self, sample: &GuidanceSample) {
        self.send(Entry::Guidance(*sample));
    }

    fn path(&mut self, sample: &PredictedPathSample) {
        self.send(Entry::Path(Box::new(*sample)));
    }

    fn mpc_cycle(&mut self, cycle: &MpcCycle) {
        self.send(Entry::Cycle(cycle.clone()));
    }

    fn loop_stats(&mut self, process: &str, sample: &LoopStatsSample) {
        self.send(Entry::LoopStats(process.to_string(), Box::new(*sample)));
    }
}

/// Where a log that did not end properly stops: SIGKILL, a crash or a full disk leave the chunk
/// being written incomplete and no summary; everything before it reads back.
#[derive(Debug, Clone, PartialEq)]
pub struct LogCut {
    /// Messages read before the cut.
    pub messages: u64,
    /// Simulated time the whole ticks read reach (s).
    pub sim_time_s: f64,
    /// Bytes of the file.
    pub file_bytes: u64,
    /// What stopped the reading.
    pub detail: String,
}

impl std::fmt::Display for LogCut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the log is cut off after {} messages, at {:.2} s of simulated time, in a {} byte \
             file ({}): the run did not finish writing it; what follows covers the flight up \
             to the cut",
            self.messages, self.sim_time_s, self.file_bytes, self.detail
        )
    }
}

/// A log read back.
#[derive(Debug, Clone)]
pub struct LogContents {
    /// `/run/info`.
    pub info: RunInfo,
    /// The recording, fed the log's ticks and MPC cycles as they were read.
    pub recording: Recording,
    /// Each process's last heartbeat (by its name in the deadline table), in the order the
    /// processes first reported: for the stack, what its report's loop table is made of.
    pub loops: Vec<(String, LoopStatsSample)>,
    /// `/run/end`; for a cut-off log, what the ticks read say (the rest unknown).
    pub end: RunEnd,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Where the log is cut off, if it is.
    pub cut: Option<LogCut>,
}

/// Ticks that may wait for a missing aircraft's state while later ones complete: a launcher
/// hands the log each aircraft's queued states in turn (up to its subscriber buffer).
const ROWS_IN_FLIGHT: usize = 4096;

/// The largest record a log of this program holds, well above its chunks (1 MiB): a cut chunk's
/// placeholder length is refused instead of read.
const RECORD_LIMIT_BYTES: usize = 64 << 20;

/// Reads the log at `path`, streaming: its memory does not grow with the log's length.
pub fn read(path: &Path) -> Result<LogContents, LogError> {
    read_visiting(path, |_, _| {})
}

/// [`read`], handing `on_row` every whole tick's time (s) and states as it is read: how a
/// check over every sample of a flight reads it without holding it.
pub fn read_visiting(
    path: &Path,
    mut on_row: impl FnMut(f64, &[VehicleState]),
) -> Result<LogContents, LogError> {
    let name = path.display().to_string();
    let file = File::open(path).map_err(|source| LogError::Io {
        path: name.clone(),
        source,
    })?;
    let file_bytes = file.metadata().map_or(0, |m| m.len());
    let bad = |detail: String| LogError::NotALog {
        path: name.clone(),
        detail,
    };
    let options =
        mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(RECORD_LIMIT_BYTES);
    let stream = mcap::io::MessageReader::new_with_options(std::io::BufReader::new(file), options);
    let mut info: Option<(RunInfo, Scenario)> = None;
    let mut recording: Option<Recording> = None;
    let mut end: Option<RunEnd> = None;
    let mut rows = RowAssembler::new(0);
    let mut loops: Vec<(String, LoopStatsSample)> = Vec::new();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut messages = 0u64;
    let mut cut = None;
    let mut decoders: HashMap<u16, ProtoSchema> = HashMap::new();
    for message in stream {
        let message = match message {
            Ok(m) => m,
            // Before /run/info it is not a log of this program at all.
            Err(e) if info.is_none() => {
                return Err(LogError::Mcap {
                    path: name.clone(),
                    detail: e.to_string(),
                });
            }
            Err(e) => {
                cut = Some(e.to_string());
                break;
            }
        };
        messages += 1;
        let topic = message.channel.topic.as_str();
        *counts.entry(topic.to_string()).or_default() += 1;
        let mut parse = |what: &str| {
            message_value(&message, &mut decoders)
                .map_err(|e| bad(format!("{what} on {topic}: {e}")))
        };
        match topic {
            "/run/info" => {
                let i: RunInfo = serde_json::from_value(parse("run info")?)
                    .map_err(|e| bad(format!("/run/info: {e}")))?;
                if i.log_format > LOG_FORMAT {
                    return Err(LogError::NewerFormat {
                        path: name.clone(),
                        format: i.log_format,
                        written_by: i.written_by,
                    });
                }
                let scenario = i
                    .scenario()
                    .map_err(|e| bad(format!("its scenario: {e}")))?;
                rows = RowAssembler::new(scenario.vehicles.len());
                recording = Some(Recording::new(
                    &scenario,
                    scenario.rates.autopilot_period_s,
                    scenario.links.is_some(),
                ));
                info = Some((i, scenario));
            }
            "/run/end" => {
                end = Some(
                    serde_json::from_value(parse("run end")?)
                        .map_err(|e| bad(format!("/run/end: {e}")))?,
                )
            }
            "/mpc/cycles" => {
                let c: MpcCycleMessage = serde_json::from_value(parse("an MPC cycle")?)
                    .map_err(|e| bad(format!("/mpc/cycles: {e}")))?;
                let r = recording
                    .as_mut()
                    .ok_or_else(|| bad("/mpc/cycles before /run/info".into()))?;
                r.push_cycle(&MpcCycle {
                    time_s: c.time_s,
                    compute_s: c.compute_s,
                    solves: c
                        .solves
                        .iter()
                        .map(|s| SolveRecord {
                            solved: s.solved,
                            failure: None,
                            iterations: s.iterations,
                            max_slack_m: s.max_slack_m,
                            solver_time_s: s.solver_time_s,
                        })
                        .collect(),
                });
            }
            "/loops" => {
                let m: LoopStatsMessage = serde_json::from_value(parse("loop stats")?)
                    .map_err(|e| bad(format!("/loops: {e}")))?;
                match loops.iter_mut().find(|(p, _)| *p == m.process) {
                    Some(slot) => slot.1 = m.stats,
                    None => loops.push((m.process, m.stats)),
                }
            }
            t if t.starts_with("/aircraft/") && t.ends_with("/estimate") => {
                let m: EstimateMessage = serde_json::from_value(parse("an estimate")?)
                    .map_err(|e| bad(format!("{topic}: {e}")))?;
                let (Some(r), Some((_, scenario))) = (recording.as_mut(), info.as_ref()) else {
                    return Err(bad(format!("{topic} before /run/info")));
                };
                if m.vehicle as usize >= scenario.vehicles.len() {
                    return Err(bad(format!("{topic}: aircraft {}", m.vehicle)));
                }
                r.estimate(
                    &shared::samples::VehicleStateSample::new(m.stamp, m.vehicle, &m.state)
                        .trusted_if(!m.untrusted),
                );
            }
            t if t.starts_with("/aircraft/") && t.ends_with("/state") => {
                let m: StateMessage = serde_json::from_value(parse("a state")?)
                    .map_err(|e| bad(format!("{topic}: {e}")))?;
                let (Some(r), Some((_, scenario))) = (recording.as_mut(), info.as_ref()) else {
                    return Err(bad(format!("{topic} before /run/info")));
                };
                let sample = shared::samples::VehicleStateSample::new(m.stamp, m.vehicle, &m.state);
                if m.vehicle as usize >= scenario.vehicles.len() {
                    return Err(bad(format!("{topic}: aircraft {}", m.vehicle)));
                }
                if !rows.push(&sample) {
                    return Err(bad(format!("{topic}: tick {} again", m.stamp.seq)));
                }
                // Whole ticks go to the recording in order.
                while let Some(row) = rows.pop() {
                    if let Row::Whole(states) = &row {
                        on_row(r.ticks() as f64 * r.sample_period_s, states);
                    }
                    r.take_row(&row);
                }
                if rows.waiting() > ROWS_IN_FLIGHT {
                    return Err(bad(format!("tick {}: a state is missing", r.ticks())));
                }
            }
            _ => {}
        }
    }
    // The launcher's order: by kind (sim, autopilots, MPCs), then instance; a process's earlier
    // incarnations first, as they reported first.
    loops.sort_by_key(|(_, s)| (s.kind, s.instance));
    // An incarnation followed by another of the same process died and was restarted: the
    // launcher's deadline table says so.
    for k in 1..loops.len() {
        let same =
            |a: &LoopStatsSample, b: &LoopStatsSample| (a.kind, a.instance) == (b.kind, b.instance);
        if same(&loops[k - 1].1, &loops[k].1) {
            loops[k - 1].0.push_str(" (died)");
        }
    }
    let (Some((info, _)), Some(mut recording)) = (info, recording) else {
        return Err(bad("no /run/info".into()));
    };
    let sim_time_s = recording.ticks() as f64 * recording.sample_period_s;
    // Without its footer the file ends where the run stopped writing: a cut, even when it
    // stops between two chunks.
    let cut = match (cut, &end) {
        (Some(detail), _) => Some(detail),
        (None, None) => Some("no /run/end".to_string()),
        (None, Some(_)) => None,
    }
    .map(|detail| LogCut {
        messages,
        sim_time_s,
        file_bytes,
        detail,
    });
    // A whole log has every tick whole; a cut one may end in a tick half read.
    if cut.is_none()
        && let Some(tick) = rows.first_waiting()
    {
        return Err(bad(format!("tick {tick}: a state is missing")));
    }
    let end = match end {
        Some(end) => end,
        None => RunEnd {
            sim_time_s,
            ..RunEnd::default()
        },
    };
    for &(value, count) in &end.vehicle_period_ns {
        recording
            .vehicle_period_ns
            .record_n(value, count)
            .map_err(|e| bad(format!("/run/end: vehicle period {value}: {e}")))?;
    }
    // The log does not carry what the MPCs knew of each other yet.
    recording.exchange = None;
    Ok(LogContents {
        recording,
        info,
        loops,
        end,
        counts,
        cut,
    })
}

/// A message's value as JSON: a JSON message as it is, a protobuf one decoded by its channel's
/// schema (the decoder made once per schema).
fn message_value(
    message: &mcap::Message<'_>,
    decoders: &mut HashMap<u16, ProtoSchema>,
) -> Result<Value, String> {
    match message.channel.message_encoding.as_str() {
        "json" => {
            let text = std::str::from_utf8(&message.data).map_err(|e| e.to_string())?;
            serde_json::from_str::<Value>(text).map_err(|e| e.to_string())
        }
        "protobuf" => {
            let schema = message
                .channel
                .schema
                .as_ref()
                .ok_or("a protobuf channel without a schema")?;
            let decoder = match decoders.entry(schema.id) {
                std::collections::hash_map::Entry::Occupied(d) => d.into_mut(),
                std::collections::hash_map::Entry::Vacant(v) => v.insert(
                    ProtoSchema::from_descriptors(&schema.name, &schema.data)
                        .map_err(|e| e.to_string())?,
                ),
            };
            decoder.decode(&message.data).map_err(|e| e.to_string())
        }
        other => Err(format!("message encoding {other:?}, not json or protobuf")),
    }
}

/// The (value, count) pairs of a histogram: how `/run/end` carries one.
pub fn histogram_pairs(h: &Histogram<u64>) -> Vec<(u64, u64)> {
    h.iter_recorded()
        .map(|v| (v.value_iterated_to(), v.count_at_value()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes `ticks` ticks of the triangle's states through a log that `when_full` says what
    /// to do when full; returns (states in the file, samples the log says it dropped).
    fn states_through(when_full: WhenFull, ticks: u64, name: &str) -> (u64, u64) {
        let scenario = crate::scenario_files::load("triangle").unwrap();
        let (text, file) = crate::scenario_files::load_text("triangle").unwrap();
        let info = RunInfo {
            scenario_text: text,
            scenario_file: file,
            mode: scenario.mpc.mode,
            architecture: scenario.formation.architecture,
            clock: "realtime".into(),
            duration_s: 1.0,
            log_format: LOG_FORMAT,
            written_by: String::new(),
        };
        let path = std::env::temp_dir().join(format!("{name}-{}.mcap", std::process::id()));
        let targets = LogTargets {
            file: Some(path.clone()),
            live: None,
        };
        let mut log = RunLog::create(&targets, &scenario, &info, when_full).unwrap();
        let fleet = plant::Fleet::start(&scenario).unwrap();
        for k in 0..ticks {
            let stamp =
                runtime::process::untraced_stamp(k, shared::SimTime::from_nanos(k * 5_000_000));
            for i in 0..3 {
                log.state(&shared::samples::VehicleStateSample::new(
                    stamp,
                    i,
                    &fleet.state(i as usize),
                ));
            }
        }
        let written = log.finish(&RunEnd::default()).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let states = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(Result::unwrap)
            .filter(|m| m.channel.topic.ends_with("/state"))
            .count() as u64;
        (states, written.dropped)
    }

    #[test]
    fn a_full_queue_drops_and_counts_or_waits_and_loses_nothing() {
        // Ten queues' worth, sent as fast as the loop goes.
        let ticks = LOG_QUEUE_ENTRIES as u64 * 10 / 3;
        let (states, dropped) = states_through(WhenFull::Drop, ticks, "drop");
        // Every sample is in the file or counted as dropped.
        assert_eq!(
            states + dropped,
            ticks * 3,
            "{states} written, {dropped} dropped"
        );
        let (states, dropped) = states_through(WhenFull::Wait, ticks, "wait");
        assert_eq!((states, dropped), (ticks * 3, 0));
    }

    fn close(a: &UnitQuaternion<f64>, v: Vector3<f64>, expected: Vector3<f64>) {
        let got = a * v;
        assert!((got - expected).norm() < 1e-12, "{got} vs {expected}");
    }

    #[test]
    fn the_body_frame_turns_into_east_north_up() {
        // Level, heading north: forward is north (+y), left is west (-x), up is up.
        let q = orientation_enu(0.0, 0.0, 0.0);
        close(&q, Vector3::x(), Vector3::y());
        close(&q, Vector3::y(), -Vector3::x());
        close(&q, Vector3::z(), Vector3::z());
        // Heading east (yaw 90 deg): forward is east (+x).
        let q = orientation_enu(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        close(&q, Vector3::x(), Vector3::x());
        // Nose up 30 deg heading north: forward climbs.
        let p = 30f64.to_radians();
        let q = orientation_enu(0.0, p, 0.0);
        close(&q, Vector3::x(), Vector3::new(0.0, p.cos(), p.sin()));
        // Right wing down 20 deg (roll right): the left wing (+y body) rises.
        let r = 20f64.to_radians();
        let q = orientation_enu(r, 0.0, 0.0);
        close(&q, Vector3::y(), Vector3::new(-r.cos(), 0.0, r.sin()));
    }
}
