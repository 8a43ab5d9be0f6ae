//! Perception map: depth codecs, back-projection, multi-camera fusion into an occupancy map
//! with free-space clearing, and a signed distance field.
//!
//! - [`codec`]: lossless depth codecs (raw, RVL, zstd, RVL+zstd), total decoders.
//! - [`camera`]: pinhole intrinsics, depth images, range limits, back-projection.
//! - [`map`]: the occupancy map (hashed voxel blocks under a direct block index) and the
//!   fusion of depth frames into it, with free-space clearing and robot/target exclusion.
//! - [`sdf`]: the signed distance field over the map's occupied cells, implementing
//!   [`sightline_robot::DistanceField`], and the view-cone clearance the planner's F_occl
//!   needs.
//! - [`synthetic`]: a synthetic room with moving obstacles and a depth renderer, for tests,
//!   benchmarks and fixtures.
//! - [`history`]: a short joint-state history with interpolation at a frame's stamp.
//!
//! World frame z up, metres; `world_from_camera * point_in_camera`.
//!
//! One control step, as the planner runs it:
//!
//! ```
//! use sightline_perception::synthetic::{self, RenderOptions};
//! use sightline_perception::{
//!     CameraFrame, DepthCodec, DepthDecoder, DepthEncoder, DepthImage, Exclusion, MapConfig,
//!     OccupancyMap, RangeLimits, SdfConfig, SignedDistanceField, ViewCone,
//! };
//! use sightline_robot::DistanceField;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut map = OccupancyMap::new(MapConfig::default())?;
//! let mut sdf = SignedDistanceField::new(&map, SdfConfig::default())?;
//!
//! // The edge camera encodes, the planner decodes into a buffer it keeps.
//! let intrinsics = synthetic::camera_intrinsics();
//! let [eye_in_hand, _external] = synthetic::scenario_cameras();
//! let scene = synthetic::room(0.0);
//! let rendered = synthetic::render(&scene, &intrinsics, &eye_in_hand, &RenderOptions::default());
//! let mut payload = Vec::new();
//! DepthEncoder::new(1)?.encode_into(DepthCodec::Rvl, rendered.pixels(), &mut payload)?;
//! let mut depth = DepthImage::zeros(intrinsics.width, intrinsics.height, 0.001)?;
//! DepthDecoder::new()?.decode_into(DepthCodec::Rvl, &payload, depth.pixels_mut())?;
//!
//! // Fuse every camera's frame (poses at the frames' stamp), robot and target kept out.
//! let frames = [CameraFrame {
//!     depth: &depth,
//!     intrinsics: &intrinsics,
//!     world_from_camera: eye_in_hand,
//!     range: RangeLimits::default(),
//! }];
//! let exclusion = Exclusion {
//!     robot_capsules_in_world: &scene.robot,
//!     robot_margin_m: 0.05,
//!     target: None,
//! };
//! map.integrate(&frames, &exclusion)?;
//! sdf.update(&map)?;
//!
//! // F_col and the IK query the field; F_occl queries the view cone.
//! let camera = eye_in_hand.translation.vector.into();
//! let (distance_m, gradient) = sdf.distance_and_gradient(&camera);
//! let cone = ViewCone {
//!     apex_in_world: camera,
//!     base_center_in_world: nalgebra::Point3::new(-1.0, 2.1, 1.5),
//!     base_radius_m: 0.1,
//! };
//! let clearance = sdf.cone_clearance(&cone);
//! assert!(distance_m.is_finite() && gradient.iter().all(|g| g.is_finite()));
//! assert!(clearance.distance_m.is_finite());
//! # Ok(())
//! # }
//! ```

pub mod camera;
pub mod codec;
pub mod history;
pub mod input;
pub mod map;
pub mod sdf;
pub mod synthetic;

pub use camera::{DepthImage, PinholeIntrinsics, RangeLimits, back_project};
pub use codec::{CodecError, DepthCodec, DepthDecoder, DepthEncoder, decode, encode};
pub use history::JointHistory;
pub use input::DepthInput;
pub use map::{
    CameraFrame, Exclusion, IntegrationStats, MapConfig, Occupancy, OccupancyMap, Sphere, VoxelKey,
};
pub use sdf::{ConeClearance, SdfConfig, SignedDistanceField, ViewCone};

/// Errors from the map, the SDF and the camera model (codec errors are [`CodecError`]).
#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    #[error("{what}: expected {expected}, got {actual}")]
    SizeMismatch {
        what: &'static str,
        expected: usize,
        actual: usize,
    },
    #[error("invalid intrinsics: {reason}")]
    InvalidIntrinsics { reason: &'static str },
    #[error("invalid depth scale {depth_scale_m_per_unit} m/unit: must be finite and positive")]
    InvalidDepthScale { depth_scale_m_per_unit: f64 },
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error("non-finite camera pose (world_from_camera)")]
    NonFinitePose,
    #[error(transparent)]
    Codec(#[from] CodecError),
}
