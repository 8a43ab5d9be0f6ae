//! One encoded depth frame as it reaches the map: what the wire's `DepthFrame` carries, with
//! the camera's mount.

use sightline_robot::CameraMount;

use crate::camera::{PinholeIntrinsics, RangeLimits};
use crate::codec::DepthCodec;

/// One encoded depth frame, borrowed from wherever it arrived (a wire message, the
/// lock-step simulator).
#[derive(Debug, Clone, Copy)]
pub struct DepthInput<'a> {
    pub camera_id: &'a str,
    /// Capture time on the planner's clock, ns.
    pub stamp_ns: i64,
    pub intrinsics: PinholeIntrinsics,
    pub depth_scale_m: f64,
    pub range: RangeLimits,
    pub codec: DepthCodec,
    pub payload: &'a [u8],
    pub mount: &'a CameraMount,
}
