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

pub mod camera;
pub mod codec;
pub mod history;
pub mod map;
pub mod sdf;
pub mod synthetic;

pub use camera::{DepthImage, PinholeIntrinsics, RangeLimits, back_project};
pub use codec::{CodecError, DepthCodec, DepthDecoder, DepthEncoder, decode, encode};
pub use history::JointHistory;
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
