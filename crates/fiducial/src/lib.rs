//! Fiducial markers: detection, pose, multi-tag targets, and a renderer to test them on.
//!
//! - [`Detector`] finds AprilTag 36h11 tags in an 8-bit grayscale [`GrayImage`] (the
//!   AprilTag 3 C library, built from the `apriltag` crate's bundled source).
//! - [`estimate_tag_pose`] turns a tag's four corners into its pose from the camera
//!   intrinsics and the tag size, resolving the planar ambiguity (two IPPE solutions, each
//!   refined; the lower reprojection error wins, or a prior decides when they tie).
//! - [`TargetLayout`] says where tags sit on a target (the cube: one per face);
//!   [`estimate_target_pose`] fuses every seen tag into one target pose.
//! - [`render_target`] / [`draw_target`] render the target's real tag patterns with blur,
//!   noise, lighting, motion and occlusion, for tests and for the simulator.
//! - [`TargetDetector`] puts detection and fusion together: rendering a target and
//!   detecting it are two calls.
//!
//! Frames: the camera is the ROS optical frame (z forward, x right, y down); a tag's frame
//! has its origin at the tag centre, x right and y up as the tag is printed, z out of the
//! printed face. Pixel centres are at integer coordinates.

mod camera;
mod detect;
mod error;
mod family;
mod image;
mod pose;
mod refine;
mod render;
mod target;
mod target_detector;

pub use camera::{CameraIntrinsics, MAX_FOCAL_PX, MAX_IMAGE_SIDE_PX};
pub use detect::{Detector, DetectorConfig, TagDetection};
pub use error::FiducialError;
pub use family::{TagCells, TagFamily};
pub use image::GrayImage;
pub use pose::{
    PoseConfig, PoseSolution, TagPose, estimate_tag_pose, facing_camera, refine_pose, rms_error_px,
    tag_corners_in_tag,
};
pub use render::{
    Exposure, Lighting, Occluders, RenderOptions, draw_target, render_tag, render_target,
};
pub use target::{TagPlacement, TargetLayout, TargetPose, estimate_target_pose};
pub use target_detector::{ObservedTag, TargetDetector, TargetDetectorConfig, TargetObservation};
