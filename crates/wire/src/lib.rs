//! Between the wire and the domain: every conversion of a wire message to Sightline's own
//! types (`sightline-robot`, `sightline-perception`, `sightline-ik`) and back happens here,
//! once.
//!
//! - [`fb`]: the FlatBuffers wire of `sightline-schemas` (camera mounts, intrinsics and
//!   codecs, a `DepthFrame` as the map's [`DepthInput`](sightline_perception::DepthInput),
//!   joint states in a model's joint order, the IK's verdict, marker reports).
//! - [`sim`] (feature `sim`): the simulator's ground truth as a `WorldState` and back, and
//!   its detections as markers; used by the sim node and the simulated camera only, so a
//!   real camera's build pulls no simulator code.
//!
//! A second wire (ROS 2's CDR messages) is a sibling module of [`fb`] over the same domain
//! types.

pub mod fb;
#[cfg(feature = "sim")]
pub mod sim;

pub use fb::{
    CameraDescription, JointMismatch, JointsInOrder, MarkerReport, WORLD_FRAME, codec_from_wire,
    codec_to_wire, depth_input, ik_outcome_from_wire, ik_outcome_to_wire, intrinsics_from_wire,
    intrinsics_to_wire, joints_in_order, mount_from_wire, mount_to_wire,
};
