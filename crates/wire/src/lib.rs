//! Between the wire and the domain: every conversion of a wire message to Sightline's own
//! types (`sightline-robot`, `sightline-perception`, `sightline-ik`) and back happens here,
//! once.
//!
//! - [`fb`]: the FlatBuffers wire of `sightline-schemas` (camera mounts, intrinsics and
//!   codecs, a `DepthFrame` as the map's [`DepthInput`](sightline_perception::DepthInput),
//!   joint states in a model's joint order, the IK's verdict, marker reports, the planner's
//!   occupancy map as the viewers' `OccupancyMap`).
//! - [`sim`] (feature `sim`): the simulator's ground truth as a `WorldState` and back, and
//!   its detections as markers; used by the sim node and the simulated camera only, so a
//!   real camera's build pulls no simulator code.
//!
//! - [`ros2`]: ROS 2's messages in CDR, their type hashes, and (feature `fb`) a camera
//!   driver's images and camera info as Sightline's depth images and intrinsics.
//!
//! Feature `fb` (default) is Sightline's own wire; the robot bridge builds without it and
//! takes only [`ros2`], so it reaches no perception code.

#[cfg(feature = "fb")]
pub mod fb;
pub mod ros2;
#[cfg(feature = "sim")]
pub mod sim;

#[cfg(feature = "fb")]
pub use fb::{
    CameraDescription, JointMismatch, JointsInOrder, MapToWireError, MarkerReport,
    OccupancySnapshot, WORLD_FRAME, codec_from_wire, codec_to_wire, depth_input,
    ik_outcome_from_wire, ik_outcome_to_wire, intrinsics_from_wire, intrinsics_to_wire,
    joints_in_order, mount_from_wire, mount_to_wire, occupancy_map_to_wire,
};
