//! The typed messages. Encoding takes these values; decoding verifies and validates a
//! buffer and gives them back.

use flatbuffers::FlatBufferBuilder;

use crate::error::WireError;

mod camera_info;
mod depth_frame;
mod joint_command;
mod joint_state;
mod marker_detections;
mod occupancy_map;
mod planner_status;
mod world_state;

pub use camera_info::{CameraInfo, CameraMount, MountKind};
pub use depth_frame::{DepthCodec, DepthFrame};
pub use joint_command::JointCommand;
pub use joint_state::{BridgeMode, JointState};
pub use marker_detections::{Marker, MarkerDetections, MarkerFamily};
pub use occupancy_map::{OccupancyMap, Voxel};
pub use planner_status::{IkOutcome, ObjectiveTerms, PlannerStatus, StageTimings};
pub use world_state::{Obstacle, ShapeKind, WorldState};

/// A message of the wire contract.
pub trait WireMessage: Sized {
    /// The root type's name, used in every error.
    const NAME: &'static str;
    /// The four-byte FlatBuffers file identifier.
    const IDENTIFIER: &'static str;
    /// The largest buffer of this type that is accepted.
    const MAX_BYTES: usize;

    /// Builds the message into `fbb` and finishes the buffer with its identifier.
    fn write(&self, fbb: &mut FlatBufferBuilder<'_>);

    /// Verifies and validates `buf`.
    fn decode(buf: &[u8]) -> Result<Self, WireError>;

    /// The finished buffer, ready to publish.
    fn encode(&self) -> Vec<u8> {
        let mut fbb = FlatBufferBuilder::with_capacity(256);
        self.write(&mut fbb);
        fbb.finished_data().to_vec()
    }

    /// Builds into a reused builder (reset first) and returns the finished bytes.
    fn encode_with<'b>(&self, fbb: &'b mut FlatBufferBuilder<'_>) -> &'b [u8] {
        fbb.reset();
        self.write(fbb);
        fbb.finished_data()
    }
}

/// Defines a Rust enum mirroring a FlatBuffers enum, with checked conversion.
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        $name:ident => $fb:path { $($(#[$vmeta:meta])* $variant:ident),+ $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vmeta])* $variant),+
        }

        impl $name {
            /// Every value, in wire order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The value's name as in the schema.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => stringify!($variant)),+
                }
            }

            #[allow(dead_code)]
            pub(crate) fn to_fb(self) -> $fb {
                match self {
                    $($name::$variant => <$fb>::$variant),+
                }
            }

            #[allow(dead_code)]
            pub(crate) fn from_fb(
                check: $crate::validate::Check,
                field: &str,
                value: $fb,
            ) -> Result<Self, $crate::WireError> {
                $(if value == <$fb>::$variant {
                    return Ok($name::$variant);
                })+
                Err(check.invalid(field, format!("has unknown value {}", value.0)))
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}
pub(crate) use wire_enum;

/// Any Sightline message, told apart by its file identifier.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyMessage {
    DepthFrame(DepthFrame),
    MarkerDetections(MarkerDetections),
    CameraInfo(CameraInfo),
    JointCommand(JointCommand),
    JointState(JointState),
    PlannerStatus(PlannerStatus),
    WorldState(WorldState),
    OccupancyMap(OccupancyMap),
}

impl AnyMessage {
    /// Decodes a buffer of any Sightline message type.
    pub fn decode(buf: &[u8]) -> Result<Self, WireError> {
        let id = buf.get(4..8).unwrap_or_default();
        let is = |identifier: &str| id == identifier.as_bytes();
        if is(DepthFrame::IDENTIFIER) {
            DepthFrame::decode(buf).map(Self::DepthFrame)
        } else if is(MarkerDetections::IDENTIFIER) {
            MarkerDetections::decode(buf).map(Self::MarkerDetections)
        } else if is(CameraInfo::IDENTIFIER) {
            CameraInfo::decode(buf).map(Self::CameraInfo)
        } else if is(JointCommand::IDENTIFIER) {
            JointCommand::decode(buf).map(Self::JointCommand)
        } else if is(JointState::IDENTIFIER) {
            JointState::decode(buf).map(Self::JointState)
        } else if is(PlannerStatus::IDENTIFIER) {
            PlannerStatus::decode(buf).map(Self::PlannerStatus)
        } else if is(WorldState::IDENTIFIER) {
            WorldState::decode(buf).map(Self::WorldState)
        } else if is(OccupancyMap::IDENTIFIER) {
            OccupancyMap::decode(buf).map(Self::OccupancyMap)
        } else {
            Err(WireError::WrongIdentifier {
                message: "any Sightline message",
                expected: "SLDF, SLMD, SLCI, SLJC, SLJS, SLPS, SLWS or SLOM",
                found: String::from_utf8_lossy(id).into_owned(),
            })
        }
    }

    /// The message type's name.
    pub fn type_name(&self) -> &'static str {
        match self {
            Self::DepthFrame(_) => DepthFrame::NAME,
            Self::MarkerDetections(_) => MarkerDetections::NAME,
            Self::CameraInfo(_) => CameraInfo::NAME,
            Self::JointCommand(_) => JointCommand::NAME,
            Self::JointState(_) => JointState::NAME,
            Self::PlannerStatus(_) => PlannerStatus::NAME,
            Self::WorldState(_) => WorldState::NAME,
            Self::OccupancyMap(_) => OccupancyMap::NAME,
        }
    }
}
