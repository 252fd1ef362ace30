//! A run's log (`--log FILE.mcap`): every sample of the run in an MCAP file that Foxglove opens,
//! and that `formation report FILE.mcap` reads back to make the report again.
//!
//! Messages are JSON, each channel with a JSON Schema. Channels (i is the aircraft):
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/run/info` | `formation.RunInfo` | once, first: the scenario's text, mode, clock, duration |
//! | `/aircraft/i/state` | `formation.VehicleState` | every state the sim published (200 Hz) |
//! | `/aircraft/i/actuators` | `formation.ActuatorCommand` | every autopilot command |
//! | `/aircraft/i/guidance` | `formation.GuidanceCommand` | every MPC command |
//! | `/aircraft/i/plan` | `formation.PredictedPath` | every plan over the horizon |
//! | `/mpc/cycles` | `formation.MpcCycle` | every MPC cycle: compute time and QP solves |
//! | `/loops` | `formation.LoopStats` | every loop heartbeat: deadline accounting |
//! | `/tf` | `foxglove.FrameTransform` | each aircraft's pose, frame `aircraft_i` in `world` |
//! | `/scene` | `foxglove.SceneUpdate` | 2 Hz: route, obstacles, aircraft, plans in 3-D |
//! | `/run/end` | `formation.RunEnd` | once, last: what the run's end adds |
//!
//! Frame `world` is east-north-up (x east, y north, z up, metres from the scenario's origin);
//! each `aircraft_i` frame is forward-left-up. Log times are simulated time (ns).
//!
//! The stack's launcher writes as the samples arrive; the in-process run passes the same samples
//! ([`Recorder`]). A write error does not stop the flight: it is kept and returned at the end.

use crate::faults::FaultRecord;
use crate::formation_run::{MpcCycle, Recording};
pub use crate::recorder::{NoRecorder, Recorder};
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
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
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
    /// The stack: every fault.
    pub faults: Option<Vec<FaultRecord>>,
    /// The run was a `formation soak` (its report lists the faults even when there were none).
    #[serde(default)]
    pub soak: bool,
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
struct LoopStatsMessage {
    process: String,
    stats: LoopStatsSample,
}

/// Scene updates per second of simulated time.
const SCENE_HZ: u64 = 2;

/// The aircraft body drawn in the scene: the Aerosonde's span, its length about half of it (m).
const BODY_SIZE_M: (f64, f64, f64) = (1.5, 2.9, 0.3);

struct Channels {
    info: u16,
    state: Vec<u16>,
    actuators: Vec<u16>,
    guidance: Vec<u16>,
    plan: Vec<u16>,
    mpc: u16,
    loops: u16,
    tf: u16,
    scene: u16,
    end: u16,
}

/// The log's writer: what the writing thread owns.
struct LogWriter {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: Channels,
    sequence: u32,
    error: Option<String>,
    scenario: Scenario,
    messages: u64,
    next_scene_ns: u64,
    /// The route's points (ENU, one a second over the run or a lap), for the scene.
    route_enu: Vec<Value>,
    /// Each aircraft's latest plan (ENU points), for the scene.
    plans: Vec<Vec<Value>>,
}

impl std::fmt::Debug for LogWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunLog")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish()
    }
}

fn object(title: &str, properties: Value) -> Vec<u8> {
    json!({"title": title, "type": "object", "properties": properties})
        .to_string()
        .into_bytes()
}

fn number() -> Value {
    json!({"type": "number"})
}

fn time_schema() -> Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}})
}

fn vector3_schema() -> Value {
    json!({"type": "object", "properties": {"x": number(), "y": number(), "z": number()}})
}

fn pose_schema() -> Value {
    json!({"type": "object", "properties": {
        "position": vector3_schema(),
        "orientation": {"type": "object", "properties": {
            "x": number(), "y": number(), "z": number(), "w": number()}}}})
}

fn color_schema() -> Value {
    json!({"type": "object", "properties": {"r": number(), "g": number(), "b": number(), "a": number()}})
}

fn stamp_schema() -> Value {
    json!({"type": "object", "properties": {
        "seq": {"type": "integer"}, "sim_time_ns": {"type": "integer"},
        "publish_ns": {"type": "integer"}, "source_seq": {"type": "integer"},
        "source_publish_ns": {"type": "integer"}, "epoch_ns": {"type": "integer"}}})
}

/// foxglove.FrameTransform, as in Foxglove's JSON schemas.
fn frame_transform_schema() -> Vec<u8> {
    object(
        "foxglove.FrameTransform",
        json!({
            "timestamp": time_schema(),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": vector3_schema(),
            "rotation": {"type": "object", "properties": {
                "x": number(), "y": number(), "z": number(), "w": number()}}
        }),
    )
}

/// foxglove.SceneUpdate, the parts used here (cubes, cylinders, lines), as in Foxglove's JSON
/// schemas.
fn scene_update_schema() -> Vec<u8> {
    let cube = json!({"type": "object", "properties": {
        "pose": pose_schema(), "size": vector3_schema(), "color": color_schema()}});
    let cylinder = json!({"type": "object", "properties": {
        "pose": pose_schema(), "size": vector3_schema(), "bottom_scale": number(),
        "top_scale": number(), "color": color_schema()}});
    let line = json!({"type": "object", "properties": {
        "type": {"type": "integer"}, "pose": pose_schema(), "thickness": number(),
        "scale_invariant": {"type": "boolean"},
        "points": {"type": "array", "items": vector3_schema()},
        "color": color_schema(),
        "colors": {"type": "array", "items": color_schema()},
        "indices": {"type": "array", "items": {"type": "integer"}}}});
    let entity = json!({"type": "object", "properties": {
        "timestamp": time_schema(), "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": time_schema(), "frame_locked": {"type": "boolean"},
        "metadata": {"type": "array", "items": {"type": "object", "properties": {
            "key": {"type": "string"}, "value": {"type": "string"}}}},
        "arrows": {"type": "array"}, "cubes": {"type": "array", "items": cube},
        "spheres": {"type": "array"}, "cylinders": {"type": "array", "items": cylinder},
        "lines": {"type": "array", "items": line}, "triangles": {"type": "array"},
        "texts": {"type": "array"}, "models": {"type": "array"}}});
    object(
        "foxglove.SceneUpdate",
        json!({"deletions": {"type": "array"}, "entities": {"type": "array", "items": entity}}),
    )
}

fn vehicle_state_schema() -> Vec<u8> {
    let v3 = json!({"type": "array", "items": number(), "minItems": 3, "maxItems": 3});
    object(
        "formation.VehicleState",
        json!({
            "stamp": stamp_schema(), "vehicle": {"type": "integer"},
            "state": {"type": "object", "properties": {
                "time_s": number(), "position_ned_m": v3, "velocity_ned_mps": v3,
                "roll_rad": number(), "pitch_rad": number(), "yaw_rad": number(),
                "omega_body_rps": v3, "airspeed_mps": number(), "alpha_rad": number(),
                "beta_rad": number(), "course_rad": number(), "flight_path_rad": number(),
                "ground_speed_mps": number()}}
        }),
    )
}

fn time_of(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn enu(p_ned: &Vector3<f64>) -> Value {
    json!({"x": p_ned.y, "y": p_ned.x, "z": -p_ned.z})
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

fn quaternion(q: &UnitQuaternion<f64>) -> Value {
    json!({"x": q.i, "y": q.j, "z": q.k, "w": q.w})
}

fn color(i: usize, alpha: f64) -> Value {
    // The plots' colours.
    let (r, g, b) = crate::plots::TAB10[i % crate::plots::TAB10.len()];
    json!({"r": f64::from(r) / 255.0, "g": f64::from(g) / 255.0, "b": f64::from(b) / 255.0, "a": alpha})
}

fn identity_pose(position: Value) -> Value {
    json!({"position": position, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
}

fn entity(ns: u64, frame: &str, id: &str, frame_locked: bool, parts: Value) -> Value {
    let mut e = json!({
        "timestamp": time_of(ns), "frame_id": frame, "id": id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_locked, "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
        "triangles": [], "texts": [], "models": []
    });
    if let (Some(e), Some(p)) = (e.as_object_mut(), parts.as_object()) {
        for (k, v) in p {
            e.insert(k.clone(), v.clone());
        }
    }
    e
}

fn line(points: Vec<Value>, thickness: f64, c: Value) -> Value {
    json!({
        "type": 0, "pose": identity_pose(json!({"x": 0.0, "y": 0.0, "z": 0.0})),
        "thickness": thickness, "scale_invariant": true, "points": points, "color": c,
        "colors": [], "indices": []
    })
}

impl LogWriter {
    /// Creates the log at `path` and writes `/run/info`.
    fn create(path: &Path, scenario: &Scenario, info: &RunInfo) -> Result<Self, LogError> {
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
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let none = BTreeMap::new();
        let channel = |w: &mut mcap::Writer<BufWriter<File>>,
                       schema: u16,
                       topic: &str|
         -> Result<u16, LogError> {
            w.add_channel(schema, topic, "json", &none)
                .map_err(mcap_err)
        };
        let schema = |w: &mut mcap::Writer<BufWriter<File>>,
                      name: &str,
                      data: Vec<u8>|
         -> Result<u16, LogError> {
            w.add_schema(name, "jsonschema", &data).map_err(mcap_err)
        };
        let s_info = schema(
            &mut w,
            "formation.RunInfo",
            object(
                "formation.RunInfo",
                json!({"scenario_text": {"type": "string"}, "scenario_file": {"type": "string"},
                       "mode": {"type": "string"}, "architecture": {"type": "string"},
                       "clock": {"type": "string"}, "duration_s": number()}),
            ),
        )?;
        let s_state = schema(&mut w, "formation.VehicleState", vehicle_state_schema())?;
        let s_act = schema(
            &mut w,
            "formation.ActuatorCommand",
            object(
                "formation.ActuatorCommand",
                json!({"stamp": stamp_schema(), "vehicle": {"type": "integer"},
                       "elevator_rad": number(), "aileron_rad": number(),
                       "rudder_rad": number(), "throttle": number()}),
            ),
        )?;
        let s_guid = schema(
            &mut w,
            "formation.GuidanceCommand",
            object(
                "formation.GuidanceCommand",
                json!({"stamp": stamp_schema(), "vehicle": {"type": "integer"},
                       "effective_s": number(), "airspeed_mps": number(),
                       "course_rad": number(), "altitude_m": number(),
                       "climb_rate_mps": {"type": ["number", "null"]},
                       "roll_feedforward_rad": {"type": ["number", "null"]}}),
            ),
        )?;
        let s_plan = schema(
            &mut w,
            "formation.PredictedPath",
            object(
                "formation.PredictedPath",
                json!({"stamp": stamp_schema(), "vehicle": {"type": "integer"},
                       "start_time_s": number(), "step_s": number(),
                       "positions_ned_m": {"type": "array", "items": {"type": "array", "items": number()}}}),
            ),
        )?;
        let s_mpc = schema(
            &mut w,
            "formation.MpcCycle",
            object(
                "formation.MpcCycle",
                json!({"time_s": number(), "compute_s": number(),
                       "solves": {"type": "array", "items": {"type": "object", "properties": {
                           "solved": {"type": "boolean"}, "iterations": {"type": "integer"},
                           "max_slack_m": number(), "solver_time_s": number()}}}}),
            ),
        )?;
        let s_loops = schema(
            &mut w,
            "formation.LoopStats",
            object(
                "formation.LoopStats",
                json!({"process": {"type": "string"}, "stats": {"type": "object"}}),
            ),
        )?;
        let s_tf = schema(&mut w, "foxglove.FrameTransform", frame_transform_schema())?;
        let s_scene = schema(&mut w, "foxglove.SceneUpdate", scene_update_schema())?;
        let s_end = schema(
            &mut w,
            "formation.RunEnd",
            object(
                "formation.RunEnd",
                json!({"sim_time_s": number(), "interrupted": {"type": "boolean"},
                       "launcher_ipc": {"type": ["array", "null"]},
                       "vehicle_period_ns": {"type": "array"},
                       "faults": {"type": ["array", "null"]}, "soak": {"type": "boolean"}}),
            ),
        )?;
        let n = scenario.vehicles.len();
        let per = |w: &mut mcap::Writer<BufWriter<File>>,
                   schema: u16,
                   what: &str|
         -> Result<Vec<u16>, LogError> {
            (0..n)
                .map(|i| channel(w, schema, &format!("/aircraft/{i}/{what}")))
                .collect()
        };
        let channels = Channels {
            info: channel(&mut w, s_info, "/run/info")?,
            state: per(&mut w, s_state, "state")?,
            actuators: per(&mut w, s_act, "actuators")?,
            guidance: per(&mut w, s_guid, "guidance")?,
            plan: per(&mut w, s_plan, "plan")?,
            mpc: channel(&mut w, s_mpc, "/mpc/cycles")?,
            loops: channel(&mut w, s_loops, "/loops")?,
            tf: channel(&mut w, s_tf, "/tf")?,
            scene: channel(&mut w, s_scene, "/scene")?,
            end: channel(&mut w, s_end, "/run/end")?,
        };
        let mut log = Self {
            path: path.to_path_buf(),
            writer: Some(w),
            channels,
            sequence: 0,
            error: None,
            scenario: scenario.clone(),
            messages: 0,
            next_scene_ns: 0,
            route_enu: {
                let end = scenario.route.lap_duration_s().max(scenario.duration_s);
                (0..=end.ceil() as usize)
                    .map(|k| enu(&scenario.route.at_time(k as f64).position_ned_m))
                    .collect()
            },
            plans: vec![Vec::new(); n],
        };
        let info_channel = log.channels.info;
        log.write(info_channel, 0, &json!(info));
        match log.error.take() {
            Some(detail) => Err(LogError::Mcap { path: name, detail }),
            None => Ok(log),
        }
    }

    fn write(&mut self, channel: u16, log_time_ns: u64, value: &Value) {
        if self.error.is_some() {
            return;
        }
        let Some(w) = self.writer.as_mut() else {
            return;
        };
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        match w.write_to_known_channel(&header, value.to_string().as_bytes()) {
            Ok(()) => self.messages += 1,
            Err(e) => self.error = Some(e.to_string()),
        }
    }

    fn scene(&mut self, ns: u64) {
        let t = ns as f64 * 1e-9;
        let mut entities = Vec::new();
        entities.push(entity(
            ns,
            "world",
            "route",
            false,
            json!({"lines": [line(self.route_enu.clone(), 2.0, json!({"r": 0.2, "g": 0.2, "b": 0.2, "a": 0.8}))]}),
        ));
        for (k, o) in self.scenario.obstacles.iter().enumerate() {
            let c = o.center_at(t);
            let top = o
                .top_altitude_m
                .unwrap_or(self.scenario.mpc.bounds.altitude_max_m + 50.0);
            let d = 2.0 * o.radius_m;
            entities.push(entity(
                ns,
                "world",
                &format!("obstacle_{k}"),
                false,
                json!({"cylinders": [{
                    "pose": identity_pose(json!({"x": c.y, "y": c.x, "z": 0.5 * top})),
                    "size": {"x": d, "y": d, "z": top}, "bottom_scale": 1.0, "top_scale": 1.0,
                    "color": {"r": 0.5, "g": 0.5, "b": 0.5, "a": 0.6}}]}),
            ));
        }
        for (i, plan) in self.plans.iter().enumerate() {
            let (x, y, z) = BODY_SIZE_M;
            entities.push(entity(
                ns,
                &format!("aircraft_{i}"),
                &format!("aircraft_{i}"),
                true,
                json!({"cubes": [{
                    "pose": identity_pose(json!({"x": 0.0, "y": 0.0, "z": 0.0})),
                    "size": {"x": x, "y": y, "z": z}, "color": color(i, 1.0)}]}),
            ));
            if !plan.is_empty() {
                entities.push(entity(
                    ns,
                    "world",
                    &format!("plan_{i}"),
                    false,
                    json!({"lines": [line(plan.clone(), 1.5, color(i, 0.7))]}),
                ));
            }
        }
        let scene = self.channels.scene;
        self.write(scene, ns, &json!({"deletions": [], "entities": entities}));
    }

    /// The MPC cycles of a run.
    fn mpc_cycles(&mut self, cycles: &[MpcCycle]) {
        let channel = self.channels.mpc;
        for c in cycles {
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
            self.write(
                channel,
                shared::SimTime::from_secs(c.time_s).nanos(),
                &json!(m),
            );
        }
    }

    /// Writes `/run/end` and closes the file; returns the messages written, or the first error.
    fn finish(mut self, end: &RunEnd) -> Result<u64, LogError> {
        let ns = shared::SimTime::from_secs(end.sim_time_s).nanos();
        let channel = self.channels.end;
        self.write(channel, ns, &json!(end));
        let name = self.path.display().to_string();
        if let Some(detail) = self.error.take() {
            return Err(LogError::Mcap { path: name, detail });
        }
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(|e| LogError::Mcap {
                path: name,
                detail: e.to_string(),
            })?;
        }
        Ok(self.messages)
    }
}

impl LogWriter {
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
        self.write(channel, ns, &json!(message));
        let q = orientation_enu(state.roll_rad, state.pitch_rad, state.yaw_rad);
        let tf = self.channels.tf;
        self.write(
            tf,
            ns,
            &json!({
                "timestamp": time_of(ns), "parent_frame_id": "world",
                "child_frame_id": format!("aircraft_{i}"),
                "translation": enu(&state.position_ned_m), "rotation": quaternion(&q)
            }),
        );
        // The scene once every aircraft's state of the tick is in (the last aircraft's).
        if i + 1 == self.plans.len() && ns >= self.next_scene_ns {
            self.next_scene_ns = ns + 1_000_000_000 / SCENE_HZ;
            self.scene(ns);
        }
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
        self.write(channel, sample.stamp.sim_time.nanos(), &value);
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
        self.write(channel, sample.stamp.sim_time.nanos(), &value);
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
            "positions_ned_m": points
        });
        self.write(channel, sample.stamp.sim_time.nanos(), &value);
    }

    fn loop_stats(&mut self, process: &str, sample: &LoopStatsSample) {
        let channel = self.channels.loops;
        let message = LoopStatsMessage {
            process: process.to_string(),
            stats: *sample,
        };
        self.write(channel, sample.stamp.sim_time.nanos(), &json!(message));
    }
}

/// What the run hands the writing thread.
enum Entry {
    State(shared::samples::VehicleStateSample),
    Actuator(ActuatorSample),
    Guidance(GuidanceSample),
    Path(Box<PredictedPathSample>),
    LoopStats(String, Box<LoopStatsSample>),
    Cycles(Vec<MpcCycle>),
}

/// The log of a run being flown. Samples go to a writing thread in SCHED_IDLE, which encodes,
/// compresses and writes them only when no loop of the stack wants the CPU: a run's loops never
/// wait for its log (the samples queue in memory meanwhile).
pub struct RunLog {
    path: PathBuf,
    to_writer: Option<std::sync::mpsc::Sender<Entry>>,
    /// The writing thread, which hands the writer back when the channel closes.
    writing: Option<std::thread::JoinHandle<LogWriter>>,
}

impl std::fmt::Debug for RunLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunLog").field("path", &self.path).finish()
    }
}

impl RunLog {
    /// Creates the log at `path`, writes `/run/info` and starts the writing thread.
    pub fn create(path: &Path, scenario: &Scenario, info: &RunInfo) -> Result<Self, LogError> {
        let mut writer = LogWriter::create(path, scenario, info)?;
        let (to_writer, entries) = std::sync::mpsc::channel::<Entry>();
        let writing = std::thread::Builder::new()
            .name("run log".into())
            .spawn(move || {
                // Refused, the thread writes at normal priority: nothing to report.
                let _ = runtime::process::set_scheduler(runtime::process::Policy::Idle);
                for entry in entries {
                    match entry {
                        Entry::State(s) => writer.state(&s),
                        Entry::Actuator(s) => writer.actuator(&s),
                        Entry::Guidance(s) => writer.guidance(&s),
                        Entry::Path(s) => writer.path(&s),
                        Entry::LoopStats(p, s) => writer.loop_stats(&p, &s),
                        Entry::Cycles(c) => writer.mpc_cycles(&c),
                    }
                }
                writer
            })
            .map_err(|source| LogError::Io {
                path: path.display().to_string(),
                source,
            })?;
        Ok(Self {
            path: path.to_path_buf(),
            to_writer: Some(to_writer),
            writing: Some(writing),
        })
    }

    fn send(&mut self, entry: Entry) {
        // The thread only ends when the channel closes, in `finish`.
        if let Some(tx) = &self.to_writer {
            let _ = tx.send(entry);
        }
    }

    /// The MPC cycles of a run (logged once it is over: the stack assembles them then).
    pub fn mpc_cycles(&mut self, cycles: &[MpcCycle]) {
        self.send(Entry::Cycles(cycles.to_vec()));
    }

    /// Waits for everything queued to be written, writes `/run/end` and closes the file;
    /// returns the messages written, or the first error.
    pub fn finish(mut self, end: &RunEnd) -> Result<u64, LogError> {
        drop(self.to_writer.take());
        let writer = self
            .writing
            .take()
            .map(std::thread::JoinHandle::join)
            .and_then(Result::ok)
            .ok_or_else(|| LogError::Mcap {
                path: self.path.display().to_string(),
                detail: "the writing thread failed".into(),
            })?;
        writer.finish(end)
    }
}

impl Recorder for RunLog {
    fn state(&mut self, sample: &shared::samples::VehicleStateSample) {
        self.send(Entry::State(*sample));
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

    fn loop_stats(&mut self, process: &str, sample: &LoopStatsSample) {
        self.send(Entry::LoopStats(process.to_string(), Box::new(*sample)));
    }
}

/// A log read back.
#[derive(Debug, Clone)]
pub struct LogContents {
    /// `/run/info`.
    pub info: RunInfo,
    /// The recording: states by tick, MPC cycles, the in-process aircraft-period histogram.
    pub recording: Recording,
    /// Each process's last heartbeat (by its name in the deadline table), in the order the
    /// processes first reported: for the stack, what its report's loop table is made of.
    pub loops: Vec<(String, LoopStatsSample)>,
    /// `/run/end`.
    pub end: RunEnd,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
}

/// Reads the log at `path`.
pub fn read(path: &Path) -> Result<LogContents, LogError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| LogError::Io {
        path: name.clone(),
        source,
    })?;
    let bad = |detail: String| LogError::NotALog {
        path: name.clone(),
        detail,
    };
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| LogError::Mcap {
        path: name.clone(),
        detail: e.to_string(),
    })?;
    let mut info: Option<RunInfo> = None;
    // The scenario's aircraft, known from /run/info (written first).
    let mut vehicles = 0usize;
    let mut end: Option<RunEnd> = None;
    let mut rows: BTreeMap<u64, Vec<Option<VehicleState>>> = BTreeMap::new();
    let mut cycles = Vec::new();
    let mut loops: Vec<(String, LoopStatsSample)> = Vec::new();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    for message in stream {
        let message = message.map_err(|e| LogError::Mcap {
            path: name.clone(),
            detail: e.to_string(),
        })?;
        let topic = message.channel.topic.as_str();
        *counts.entry(topic.to_string()).or_default() += 1;
        let parse = |what: &str| {
            let text =
                std::str::from_utf8(&message.data).map_err(|e| bad(format!("{topic}: {e}")))?;
            serde_json::from_str::<Value>(text).map_err(|e| bad(format!("{what} on {topic}: {e}")))
        };
        match topic {
            "/run/info" => {
                let i: RunInfo = serde_json::from_value(parse("run info")?)
                    .map_err(|e| bad(format!("/run/info: {e}")))?;
                vehicles = i
                    .scenario()
                    .map_err(|e| bad(format!("its scenario: {e}")))?
                    .vehicles
                    .len();
                info = Some(i);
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
                cycles.push(MpcCycle {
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
            t if t.starts_with("/aircraft/") && t.ends_with("/state") => {
                let m: StateMessage = serde_json::from_value(parse("a state")?)
                    .map_err(|e| bad(format!("{topic}: {e}")))?;
                let row = rows
                    .entry(m.stamp.seq)
                    .or_insert_with(|| vec![None; vehicles]);
                match row.get_mut(m.vehicle as usize) {
                    Some(slot) => *slot = Some(m.state),
                    None => return Err(bad(format!("{topic}: aircraft {}", m.vehicle))),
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
    let info = info.ok_or_else(|| bad("no /run/info".into()))?;
    let end = end.ok_or_else(|| bad("no /run/end (the run did not finish writing)".into()))?;
    let scenario = info
        .scenario()
        .map_err(|e| bad(format!("its scenario: {e}")))?;
    let mut states = Vec::with_capacity(rows.len());
    for (k, (tick, row)) in rows.into_iter().enumerate() {
        if tick != k as u64 || row.iter().any(Option::is_none) {
            return Err(bad(format!("tick {k}: a state is missing")));
        }
        states.push(row.into_iter().flatten().collect());
    }
    let mut vehicle_period_ns = crate::formation_run::vehicle_period_histogram();
    for &(value, count) in &end.vehicle_period_ns {
        vehicle_period_ns
            .record_n(value, count)
            .map_err(|e| bad(format!("/run/end: vehicle period {value}: {e}")))?;
    }
    Ok(LogContents {
        recording: Recording {
            sample_period_s: scenario.rates.autopilot_period_s,
            states,
            mpc_cycles: cycles,
            vehicle_period_ns,
            // The log does not carry what the MPCs knew of each other yet.
            exchange: None,
        },
        info,
        loops,
        end,
        counts,
    })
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
