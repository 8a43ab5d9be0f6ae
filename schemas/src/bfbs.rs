//! The binary schemas of the wire messages: what flatc makes of `fbs/*.fbs` with
//! `--binary --schema` (a `reflection.Schema` FlatBuffer, file identifier `BFBS`), written
//! to `schemas/bfbs/` by `generate.sh` (and checked by `generate.sh --check`), embedded
//! here. An MCAP channel carrying a message type names its schema by the root table's full
//! name with these bytes as its data (schema encoding `flatbuffer`), so any MCAP tool can
//! decode the recorded FlatBuffers.

use crate::fb;

/// One message type's binary schema.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct WireSchema {
    /// The root table's fully qualified FlatBuffers name, e.g. `sightline.wire.DepthFrame`.
    pub name: &'static str,
    /// The message's four-character file identifier, e.g. `SLDF`.
    pub identifier: &'static str,
    /// The binary schema (`.bfbs`) of the message's `.fbs` file.
    pub bfbs: &'static [u8],
}

impl std::fmt::Debug for WireSchema {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WireSchema")
            .field("name", &self.name)
            .field("identifier", &self.identifier)
            .field("bfbs_len", &self.bfbs.len())
            .finish()
    }
}

pub const DEPTH_FRAME: WireSchema = WireSchema {
    name: "sightline.wire.DepthFrame",
    identifier: fb::DEPTH_FRAME_IDENTIFIER,
    bfbs: include_bytes!("../bfbs/depth_frame.bfbs"),
};

pub const MARKER_DETECTIONS: WireSchema = WireSchema {
    name: "sightline.wire.MarkerDetections",
    identifier: fb::MARKER_DETECTIONS_IDENTIFIER,
    bfbs: include_bytes!("../bfbs/marker_detections.bfbs"),
};

pub const CAMERA_INFO: WireSchema = WireSchema {
    name: "sightline.wire.CameraInfo",
    identifier: fb::CAMERA_INFO_IDENTIFIER,
    bfbs: include_bytes!("../bfbs/camera_info.bfbs"),
};

pub const JOINT_COMMAND: WireSchema = WireSchema {
    name: "sightline.wire.JointCommand",
    identifier: fb::JOINT_COMMAND_IDENTIFIER,
    bfbs: include_bytes!("../bfbs/joint_command.bfbs"),
};

pub const JOINT_STATE: WireSchema = WireSchema {
    name: "sightline.wire.JointState",
    identifier: fb::JOINT_STATE_IDENTIFIER,
    bfbs: include_bytes!("../bfbs/joint_state.bfbs"),
};

pub const PLANNER_STATUS: WireSchema = WireSchema {
    name: "sightline.wire.PlannerStatus",
    identifier: fb::PLANNER_STATUS_IDENTIFIER,
    bfbs: include_bytes!("../bfbs/planner_status.bfbs"),
};

pub const WORLD_STATE: WireSchema = WireSchema {
    name: "sightline.wire.WorldState",
    identifier: fb::WORLD_STATE_IDENTIFIER,
    bfbs: include_bytes!("../bfbs/world_state.bfbs"),
};

pub const OCCUPANCY_MAP: WireSchema = WireSchema {
    name: "sightline.wire.OccupancyMap",
    identifier: fb::OCCUPANCY_MAP_IDENTIFIER,
    bfbs: include_bytes!("../bfbs/occupancy_map.bfbs"),
};

/// Every message type's schema, in the order of [`AnyMessage`](crate::AnyMessage)'s
/// variants.
pub const ALL: &[WireSchema] = &[
    DEPTH_FRAME,
    MARKER_DETECTIONS,
    CAMERA_INFO,
    JOINT_COMMAND,
    JOINT_STATE,
    PLANNER_STATUS,
    WORLD_STATE,
    OCCUPANCY_MAP,
];

/// The schema of the message type whose file identifier is `id` (four bytes).
pub fn schema_for_identifier(id: &[u8]) -> Option<WireSchema> {
    ALL.iter().find(|s| s.identifier.as_bytes() == id).copied()
}

/// The schema of the message type a finished buffer claims to be, by its file identifier
/// (bytes 4..8). The buffer itself is not verified.
pub fn schema_for_buffer(buf: &[u8]) -> Option<WireSchema> {
    buf.get(4..8).and_then(schema_for_identifier)
}
