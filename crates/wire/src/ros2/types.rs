//! The message types by name: their type descriptions, their RIHS01 hashes (computed here as
//! REP-2011 defines them, from the same field lists the structs in [`msg`](super::msg)
//! declare), their DDS names as rmw_zenoh puts them in key expressions, and a JSON bridge
//! for tools (`sightline ros2 decode/encode`).

use std::fmt::Write as _;
use std::sync::OnceLock;

use serde::Serialize;
use serde::de::DeserializeOwned;
use sha2::{Digest, Sha256};

use super::cdr::{self, CdrError};
use super::msg;

/// A field's type in a type description (`type_description_interfaces/msg/FieldType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Field {
    /// A primitive, by its type id (INT32 = 6, UINT32 = 7, UINT8 = 3, BOOLEAN = 15,
    /// DOUBLE = 11, STRING = 17, …).
    Primitive(u8),
    /// A fixed-size array of a primitive.
    Array(u8, u64),
    /// An unbounded sequence of a primitive.
    Sequence(u8),
    /// A nested message.
    Nested(&'static str),
    /// An unbounded sequence of a nested message.
    NestedSequence(&'static str),
}

const UINT8: u8 = 3;
const INT32: u8 = 6;
const UINT32: u8 = 7;
const DOUBLE: u8 = 11;
const BOOLEAN: u8 = 15;
const STRING: u8 = 17;
const NESTED: u8 = 1;
/// REP-2011's offsets of a type id for an array, a bounded and an unbounded sequence.
const ARRAY_OFFSET: u8 = 48;
const UNBOUNDED_SEQUENCE_OFFSET: u8 = 144;

impl Field {
    fn type_id(self) -> u8 {
        match self {
            Field::Primitive(id) => id,
            Field::Array(id, _) => id + ARRAY_OFFSET,
            Field::Sequence(id) => id + UNBOUNDED_SEQUENCE_OFFSET,
            Field::Nested(_) => NESTED,
            Field::NestedSequence(_) => NESTED + UNBOUNDED_SEQUENCE_OFFSET,
        }
    }

    fn capacity(self) -> u64 {
        match self {
            Field::Array(_, n) => n,
            _ => 0,
        }
    }

    fn nested(self) -> Option<&'static str> {
        match self {
            Field::Nested(name) | Field::NestedSequence(name) => Some(name),
            _ => None,
        }
    }
}

/// A message type Sightline reads or writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageType {
    Time,
    Duration,
    Header,
    Image,
    RegionOfInterest,
    CameraInfo,
    JointState,
    JointTrajectoryPoint,
    JointTrajectory,
    Point,
    Quaternion,
    Pose,
    PoseStamped,
}

impl MessageType {
    pub const ALL: [MessageType; 13] = [
        MessageType::Time,
        MessageType::Duration,
        MessageType::Header,
        MessageType::Image,
        MessageType::RegionOfInterest,
        MessageType::CameraInfo,
        MessageType::JointState,
        MessageType::JointTrajectoryPoint,
        MessageType::JointTrajectory,
        MessageType::Point,
        MessageType::Quaternion,
        MessageType::Pose,
        MessageType::PoseStamped,
    ];

    /// The ROS name, `package/msg/Name`.
    pub fn name(self) -> &'static str {
        match self {
            MessageType::Time => "builtin_interfaces/msg/Time",
            MessageType::Duration => "builtin_interfaces/msg/Duration",
            MessageType::Header => "std_msgs/msg/Header",
            MessageType::Image => "sensor_msgs/msg/Image",
            MessageType::RegionOfInterest => "sensor_msgs/msg/RegionOfInterest",
            MessageType::CameraInfo => "sensor_msgs/msg/CameraInfo",
            MessageType::JointState => "sensor_msgs/msg/JointState",
            MessageType::JointTrajectoryPoint => "trajectory_msgs/msg/JointTrajectoryPoint",
            MessageType::JointTrajectory => "trajectory_msgs/msg/JointTrajectory",
            MessageType::Point => "geometry_msgs/msg/Point",
            MessageType::Quaternion => "geometry_msgs/msg/Quaternion",
            MessageType::Pose => "geometry_msgs/msg/Pose",
            MessageType::PoseStamped => "geometry_msgs/msg/PoseStamped",
        }
    }

    /// The type named `package/msg/Name`.
    pub fn from_name(name: &str) -> Result<Self, UnknownType> {
        MessageType::ALL
            .into_iter()
            .find(|t| t.name() == name)
            .ok_or_else(|| UnknownType(name.to_owned()))
    }

    /// The name as rmw_zenoh writes it in key expressions and liveliness tokens:
    /// `package::msg::dds_::Name_`.
    pub fn dds_name(self) -> String {
        let (package, rest) = self.name().split_once("/msg/").unwrap_or(("", self.name()));
        format!("{package}::msg::dds_::{rest}_")
    }

    /// The fields, in declaration order.
    fn fields(self) -> &'static [(&'static str, Field)] {
        use Field::*;
        match self {
            MessageType::Time | MessageType::Duration => {
                &[("sec", Primitive(INT32)), ("nanosec", Primitive(UINT32))]
            }
            MessageType::Header => &[
                ("stamp", Nested("builtin_interfaces/msg/Time")),
                ("frame_id", Primitive(STRING)),
            ],
            MessageType::Image => &[
                ("header", Nested("std_msgs/msg/Header")),
                ("height", Primitive(UINT32)),
                ("width", Primitive(UINT32)),
                ("encoding", Primitive(STRING)),
                ("is_bigendian", Primitive(UINT8)),
                ("step", Primitive(UINT32)),
                ("data", Sequence(UINT8)),
            ],
            MessageType::RegionOfInterest => &[
                ("x_offset", Primitive(UINT32)),
                ("y_offset", Primitive(UINT32)),
                ("height", Primitive(UINT32)),
                ("width", Primitive(UINT32)),
                ("do_rectify", Primitive(BOOLEAN)),
            ],
            MessageType::CameraInfo => &[
                ("header", Nested("std_msgs/msg/Header")),
                ("height", Primitive(UINT32)),
                ("width", Primitive(UINT32)),
                ("distortion_model", Primitive(STRING)),
                ("d", Sequence(DOUBLE)),
                ("k", Array(DOUBLE, 9)),
                ("r", Array(DOUBLE, 9)),
                ("p", Array(DOUBLE, 12)),
                ("binning_x", Primitive(UINT32)),
                ("binning_y", Primitive(UINT32)),
                ("roi", Nested("sensor_msgs/msg/RegionOfInterest")),
            ],
            MessageType::JointState => &[
                ("header", Nested("std_msgs/msg/Header")),
                ("name", Sequence(STRING)),
                ("position", Sequence(DOUBLE)),
                ("velocity", Sequence(DOUBLE)),
                ("effort", Sequence(DOUBLE)),
            ],
            MessageType::JointTrajectoryPoint => &[
                ("positions", Sequence(DOUBLE)),
                ("velocities", Sequence(DOUBLE)),
                ("accelerations", Sequence(DOUBLE)),
                ("effort", Sequence(DOUBLE)),
                ("time_from_start", Nested("builtin_interfaces/msg/Duration")),
            ],
            MessageType::JointTrajectory => &[
                ("header", Nested("std_msgs/msg/Header")),
                ("joint_names", Sequence(STRING)),
                (
                    "points",
                    NestedSequence("trajectory_msgs/msg/JointTrajectoryPoint"),
                ),
            ],
            MessageType::Point => &[
                ("x", Primitive(DOUBLE)),
                ("y", Primitive(DOUBLE)),
                ("z", Primitive(DOUBLE)),
            ],
            MessageType::Quaternion => &[
                ("x", Primitive(DOUBLE)),
                ("y", Primitive(DOUBLE)),
                ("z", Primitive(DOUBLE)),
                ("w", Primitive(DOUBLE)),
            ],
            MessageType::Pose => &[
                ("position", Nested("geometry_msgs/msg/Point")),
                ("orientation", Nested("geometry_msgs/msg/Quaternion")),
            ],
            MessageType::PoseStamped => &[
                ("header", Nested("std_msgs/msg/Header")),
                ("pose", Nested("geometry_msgs/msg/Pose")),
            ],
        }
    }

    /// REP-2011's hashed form of the type description: the JSON of `TypeDescription`
    /// (the type and every type it refers to, sorted by name, default values left out),
    /// written as Python's `json.dumps` writes it (`", "` and `": "`).
    pub fn hashed_description(self) -> String {
        let mut referenced = Vec::new();
        let mut pending = vec![self];
        while let Some(t) = pending.pop() {
            for (_, field) in t.fields() {
                if let Some(name) = field.nested() {
                    let nested = MessageType::from_name(name)
                        .unwrap_or_else(|e| unreachable!("a nested type is listed: {e}"));
                    if nested != self && !referenced.contains(&nested) {
                        referenced.push(nested);
                        pending.push(nested);
                    }
                }
            }
        }
        referenced.sort_by_key(|t| t.name());
        let mut out = String::from("{\"type_description\": ");
        self.write_description(&mut out);
        out.push_str(", \"referenced_type_descriptions\": [");
        for (i, t) in referenced.iter().enumerate() {
            if i > 0 {
                out.push_str(", ");
            }
            t.write_description(&mut out);
        }
        out.push_str("]}");
        out
    }

    fn write_description(self, out: &mut String) {
        // Names are ASCII identifiers, so no JSON escaping is needed.
        let _ = write!(out, "{{\"type_name\": \"{}\", \"fields\": [", self.name());
        for (i, (name, field)) in self.fields().iter().enumerate() {
            if i > 0 {
                out.push_str(", ");
            }
            let _ = write!(
                out,
                "{{\"name\": \"{name}\", \"type\": {{\"type_id\": {}, \"capacity\": {}, \
                 \"string_capacity\": 0, \"nested_type_name\": \"{}\"}}}}",
                field.type_id(),
                field.capacity(),
                field.nested().unwrap_or("")
            );
        }
        out.push_str("]}");
    }

    /// The type hash, `RIHS01_` and the SHA-256 of [`hashed_description`](Self::hashed_description)
    /// in lowercase hex.
    pub fn hash(self) -> &'static str {
        static HASHES: OnceLock<Vec<String>> = OnceLock::new();
        let hashes = HASHES.get_or_init(|| {
            MessageType::ALL
                .iter()
                .map(|t| {
                    let digest = Sha256::digest(t.hashed_description().as_bytes());
                    let mut s = String::from("RIHS01_");
                    for byte in digest {
                        let _ = write!(s, "{byte:02x}");
                    }
                    s
                })
                .collect()
        });
        let index = MessageType::ALL
            .iter()
            .position(|t| *t == self)
            .unwrap_or_else(|| unreachable!("every type is in ALL"));
        &hashes[index]
    }

    /// Runs `visitor` with this type as a Rust type: the one place that turns a run-time
    /// type into a static one.
    pub fn visit<V: TypeVisitor>(self, visitor: V) -> V::Output {
        match self {
            MessageType::Time => visitor.visit::<msg::Time>(),
            MessageType::Duration => visitor.visit::<msg::Duration>(),
            MessageType::Header => visitor.visit::<msg::Header>(),
            MessageType::Image => visitor.visit::<msg::Image>(),
            MessageType::RegionOfInterest => visitor.visit::<msg::RegionOfInterest>(),
            MessageType::CameraInfo => visitor.visit::<msg::CameraInfo>(),
            MessageType::JointState => visitor.visit::<msg::JointState>(),
            MessageType::JointTrajectoryPoint => visitor.visit::<msg::JointTrajectoryPoint>(),
            MessageType::JointTrajectory => visitor.visit::<msg::JointTrajectory>(),
            MessageType::Point => visitor.visit::<msg::Point>(),
            MessageType::Quaternion => visitor.visit::<msg::Quaternion>(),
            MessageType::Pose => visitor.visit::<msg::Pose>(),
            MessageType::PoseStamped => visitor.visit::<msg::PoseStamped>(),
        }
    }

    /// A CDR payload of this type as JSON.
    pub fn cdr_to_json(self, payload: &[u8]) -> Result<serde_json::Value, JsonError> {
        struct ToJson<'a>(&'a [u8]);
        impl TypeVisitor for ToJson<'_> {
            type Output = Result<serde_json::Value, JsonError>;
            fn visit<T: RosMessage>(self) -> Self::Output {
                let message: T = cdr::decode(self.0)?;
                serde_json::to_value(&message).map_err(JsonError::Json)
            }
        }
        self.visit(ToJson(payload))
    }

    /// JSON of this type (every field named, no others) as a CDR payload.
    pub fn json_to_cdr(self, json: serde_json::Value) -> Result<Vec<u8>, JsonError> {
        struct ToCdr(serde_json::Value);
        impl TypeVisitor for ToCdr {
            type Output = Result<Vec<u8>, JsonError>;
            fn visit<T: RosMessage>(self) -> Self::Output {
                let message: T = serde_json::from_value(self.0).map_err(JsonError::Json)?;
                Ok(cdr::encode(&message))
            }
        }
        self.visit(ToCdr(json))
    }
}

/// Work on a message type chosen at run time ([`MessageType::visit`]).
pub trait TypeVisitor {
    type Output;
    fn visit<T: RosMessage>(self) -> Self::Output;
}

/// A type name Sightline does not speak.
#[derive(Debug, Clone, thiserror::Error)]
#[error(
    "unknown ROS 2 message type {0:?}: expected one of {known}",
    known = MessageType::ALL.map(|t| t.name()).join(", ")
)]
pub struct UnknownType(pub String);

/// Why a payload or a JSON document is not the message.
#[derive(Debug, thiserror::Error)]
pub enum JsonError {
    #[error(transparent)]
    Cdr(#[from] CdrError),
    #[error("JSON: {0}")]
    Json(serde_json::Error),
}

/// The message types Rust code names statically.
pub trait RosMessage: Serialize + DeserializeOwned {
    const TYPE: MessageType;
}

macro_rules! ros_message {
    ($($t:ident),*) => {
        $(impl RosMessage for msg::$t {
            const TYPE: MessageType = MessageType::$t;
        })*
    };
}
ros_message!(
    Time,
    Duration,
    Header,
    Image,
    RegionOfInterest,
    CameraInfo,
    JointState,
    JointTrajectoryPoint,
    JointTrajectory,
    Point,
    Quaternion,
    Pose,
    PoseStamped
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_say_what_is_known() {
        for t in MessageType::ALL {
            assert_eq!(MessageType::from_name(t.name()).unwrap(), t);
        }
        let e = MessageType::from_name("sensor_msgs/JointState").unwrap_err();
        assert!(e.to_string().contains("sensor_msgs/msg/JointState"), "{e}");
    }

    #[test]
    fn dds_names_are_rmw_zenohs() {
        assert_eq!(
            MessageType::JointState.dds_name(),
            "sensor_msgs::msg::dds_::JointState_"
        );
    }

    #[test]
    fn time_hash_is_the_published_one() {
        // builtin_interfaces/msg/Time, as `ros2 interface show --all` and every rmw print it.
        assert_eq!(
            MessageType::Time.hash(),
            "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"
        );
    }
}
