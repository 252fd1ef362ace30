//! How a run's messages are encoded, in its log and on its live view: the project's own
//! messages in protobuf, by the schema `proto/formation.proto` (compiled into the binary and
//! carried in every log), and Foxglove's own (`foxglove.FrameTransform`, `foxglove.SceneUpdate`)
//! from the `foxglove` crate. The two documents of a run, `/run/info` and `/run/end`, stay JSON.
//!
//! Reading goes by the schema in the file, field by field by name, into the same JSON values a
//! log of format 1 (all JSON) holds: a log of either format reads back through one path.

use prost::Message;
use prost_reflect::{
    DescriptorPool, DeserializeOptions, DynamicMessage, MessageDescriptor, SerializeOptions,
};
use serde_json::Value;
use thiserror::Error;

/// The log format this program writes: 1 was every message in JSON; 2 has the samples in
/// protobuf.
pub const LOG_FORMAT: u32 = 2;

/// `proto/formation.proto`, compiled: a protobuf `FileDescriptorSet`.
pub const FORMATION_DESCRIPTORS: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/formation_descriptors.bin"));

/// The project's own messages, each the schema of its channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Own {
    /// `/aircraft/i/state`.
    VehicleState,
    /// `/aircraft/i/estimate`.
    VehicleEstimate,
    /// `/aircraft/i/actuators`.
    ActuatorCommand,
    /// `/aircraft/i/guidance`.
    GuidanceCommand,
    /// `/aircraft/i/plan`.
    PredictedPath,
    /// `/mpc/cycles`.
    MpcCycle,
    /// `/loops`.
    LoopStats,
}

impl Own {
    /// Every one.
    pub const ALL: [Own; 7] = [
        Own::VehicleState,
        Own::VehicleEstimate,
        Own::ActuatorCommand,
        Own::GuidanceCommand,
        Own::PredictedPath,
        Own::MpcCycle,
        Own::LoopStats,
    ];

    /// Its schema's name, as in `proto/formation.proto`.
    pub fn schema_name(self) -> &'static str {
        match self {
            Own::VehicleState => "formation.VehicleState",
            Own::VehicleEstimate => "formation.VehicleEstimate",
            Own::ActuatorCommand => "formation.ActuatorCommand",
            Own::GuidanceCommand => "formation.GuidanceCommand",
            Own::PredictedPath => "formation.PredictedPath",
            Own::MpcCycle => "formation.MpcCycle",
            Own::LoopStats => "formation.LoopStats",
        }
    }
}

/// Why a message could not be encoded or decoded.
#[derive(Debug, Error)]
pub enum CodecError {
    /// A schema in the file is not a protobuf `FileDescriptorSet`.
    #[error("schema {schema}: not protobuf descriptors: {source}")]
    Descriptors {
        /// The schema's name.
        schema: String,
        /// Why.
        source: prost_reflect::DescriptorError,
    },
    /// The descriptors hold no message of the schema's name.
    #[error("schema {schema}: its descriptors have no message of that name")]
    NoSuchMessage {
        /// The schema's name.
        schema: String,
    },
    /// A value that does not fit its schema (a field it does not have, a wrong type).
    #[error("{schema}: {detail}")]
    Mismatch {
        /// The schema's name.
        schema: String,
        /// What did not fit.
        detail: String,
    },
    /// Bytes that are not a message of the schema.
    #[error("{schema}: {source}")]
    Decode {
        /// The schema's name.
        schema: String,
        /// Why.
        source: prost::DecodeError,
    },
}

/// A protobuf schema found by name in a `FileDescriptorSet`.
#[derive(Debug, Clone)]
pub struct ProtoSchema {
    message: MessageDescriptor,
}

impl ProtoSchema {
    /// The message `name` of `descriptors` (a serialized `FileDescriptorSet`, as an MCAP
    /// protobuf schema holds it).
    pub fn from_descriptors(name: &str, descriptors: &[u8]) -> Result<Self, CodecError> {
        let pool =
            DescriptorPool::decode(descriptors).map_err(|source| CodecError::Descriptors {
                schema: name.to_string(),
                source,
            })?;
        let message = pool
            .get_message_by_name(name)
            .ok_or_else(|| CodecError::NoSuchMessage {
                schema: name.to_string(),
            })?;
        Ok(Self { message })
    }

    /// The project's own schema `own`.
    pub fn own(own: Own) -> Self {
        // The descriptors are compiled from proto/formation.proto by the build, and the tests
        // find every one of `Own` in them.
        Self::from_descriptors(own.schema_name(), FORMATION_DESCRIPTORS)
            .unwrap_or_else(|e| panic!("the build's own descriptors: {e}"))
    }

    /// The schema's full name.
    pub fn name(&self) -> &str {
        self.message.full_name()
    }

    /// Encodes `value` (the message as JSON, field names as in the schema; an absent or null
    /// field is unset).
    pub fn encode(&self, value: &Value) -> Result<Vec<u8>, CodecError> {
        let options = DeserializeOptions::new().deny_unknown_fields(true);
        DynamicMessage::deserialize_with_options(self.message.clone(), value, &options)
            .map(|m| m.encode_to_vec())
            .map_err(|e| CodecError::Mismatch {
                schema: self.name().to_string(),
                detail: e.to_string(),
            })
    }

    /// Decodes `bytes` into the message as JSON: field names as in the schema, every field
    /// present (an unset one at its default, an unset optional one absent), 64-bit integers as
    /// numbers, enums by name.
    pub fn decode(&self, bytes: &[u8]) -> Result<Value, CodecError> {
        let m = DynamicMessage::decode(self.message.clone(), bytes).map_err(|source| {
            CodecError::Decode {
                schema: self.name().to_string(),
                source,
            }
        })?;
        let options = SerializeOptions::new()
            .stringify_64_bit_integers(false)
            .use_proto_field_name(true)
            .skip_default_fields(false);
        m.serialize_with_options(serde_json::value::Serializer, &options)
            .map_err(|e| CodecError::Mismatch {
                schema: self.name().to_string(),
                detail: e.to_string(),
            })
    }
}

/// Encodes one of Foxglove's own messages.
pub fn encode_foxglove<T: foxglove::Encode>(message: &T) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(message.encoded_len().unwrap_or(256));
    // Into a Vec, which grows: prost's encoding cannot run out of room.
    let _ = message.encode(&mut bytes);
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;
    use shared::samples::{LoopStatsSample, Stamp};

    #[test]
    fn every_own_message_is_in_the_descriptors() {
        for own in Own::ALL {
            assert_eq!(ProtoSchema::own(own).name(), own.schema_name());
        }
    }

    #[test]
    fn a_state_goes_through_bit_for_bit() {
        let stamp = Stamp {
            seq: 7,
            sim_time: shared::SimTime::from_nanos(35_000_000),
            published: shared::MonoTime::from_nanos(123),
            source_seq: Stamp::NO_SOURCE,
            source_published: shared::MonoTime::ZERO,
            epoch: shared::MonoTime::from_nanos(u64::MAX - 1),
        };
        let v = nalgebra::Vector3::new;
        let state = shared::VehicleState {
            time_s: 0.1 + 0.2,
            position_ned_m: v(1e-300, -0.0, f64::MAX),
            velocity_ned_mps: v(25.0, -1.0 / 3.0, 0.5),
            roll_rad: -0.2,
            pitch_rad: 0.05,
            yaw_rad: std::f64::consts::PI,
            omega_body_rps: v(0.01, -0.02, f64::MIN_POSITIVE),
            airspeed_mps: 25.000000000000004,
            alpha_rad: 0.04,
            beta_rad: 0.0,
            course_rad: -3.0,
            flight_path_rad: 1e-9,
            ground_speed_mps: 24.5,
        };
        let value = json!({"stamp": stamp, "vehicle": 2, "state": state});
        let schema = ProtoSchema::own(Own::VehicleState);
        let back = schema.decode(&schema.encode(&value).unwrap()).unwrap();
        let state_back: shared::VehicleState =
            serde_json::from_value(back["state"].clone()).unwrap();
        let stamp_back: Stamp = serde_json::from_value(back["stamp"].clone()).unwrap();
        assert_eq!(stamp_back, stamp);
        assert_eq!(
            format!("{state_back:?}"),
            format!("{state:?}"),
            "bit for bit"
        );
        assert_eq!(back["vehicle"], 2);
    }

    #[test]
    fn a_heartbeat_goes_through_whole() {
        let mut stats = LoopStatsSample {
            kind: 1,
            ..LoopStatsSample::default()
        };
        stats.cycles = 12_345;
        stats.steady_state_allocations = u64::MAX;
        stats.execution.p99 = 77;
        stats.ipc[3].lost = 5;
        stats.execution_buckets.counts[79] = 9;
        stats.failsafe_left = shared::MonoTime::from_nanos(42);
        let value = json!({"process": "autopilot_proc 1", "stats": stats});
        let schema = ProtoSchema::own(Own::LoopStats);
        let back = schema.decode(&schema.encode(&value).unwrap()).unwrap();
        let stats_back: LoopStatsSample = serde_json::from_value(back["stats"].clone()).unwrap();
        assert_eq!(stats_back, stats);
        assert_eq!(back["process"], "autopilot_proc 1");
    }

    #[test]
    fn a_value_that_does_not_fit_is_refused_by_name() {
        let schema = ProtoSchema::own(Own::ActuatorCommand);
        let e = schema
            .encode(&json!({"vehicle": 1, "flaps_rad": 0.1}))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("formation.ActuatorCommand") && e.contains("flaps_rad"),
            "{e}"
        );
        let e = schema.decode(&[0xff, 0xff]).unwrap_err().to_string();
        assert!(e.contains("formation.ActuatorCommand"), "{e}");
        let e = ProtoSchema::from_descriptors("formation.Nope", FORMATION_DESCRIPTORS)
            .unwrap_err()
            .to_string();
        assert!(e.contains("formation.Nope"), "{e}");
    }
}
