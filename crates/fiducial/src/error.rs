//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in detection, pose estimation and rendering.
#[derive(Debug, thiserror::Error)]
pub enum FiducialError {
    /// A file could not be read.
    #[error("cannot read {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The bytes are not a readable PNG.
    #[error("not a readable PNG ({context}): {message}")]
    Png { context: String, message: String },
    /// The PNG decodes, but to a pixel format the detector does not take.
    #[error(
        "unsupported PNG pixel format: {color} at {bits_per_sample} bits per sample \
         (want 8-bit grayscale, RGB or RGBA)"
    )]
    UnsupportedPixelFormat { color: String, bits_per_sample: u8 },
    /// Width or height is zero, or the pixel buffer does not match them.
    #[error("bad image size {width}x{height} with {pixels} pixels: {reason}")]
    BadImageSize {
        width: u32,
        height: u32,
        pixels: usize,
        reason: &'static str,
    },
    /// An image does not have the size the camera intrinsics describe.
    #[error("image is {width}x{height} px but the camera is {camera_width}x{camera_height} px")]
    ImageSizeMismatch {
        width: u32,
        height: u32,
        camera_width: u32,
        camera_height: u32,
    },
    /// A camera intrinsic is not finite, not positive or not plausible.
    #[error("bad camera intrinsic {field} = {value}: {reason}")]
    BadIntrinsics {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
    /// A number in the input (a pose, a size, a corner, a render option) is unusable.
    #[error("bad value {field} = {value}: {reason}")]
    BadValue {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
    /// The family has no tag with this id.
    #[error("{family} has no tag id {id} (ids 0..{count})")]
    UnknownTagId {
        family: &'static str,
        id: u32,
        count: u32,
    },
    /// The target's tag layout is unusable.
    #[error("bad tag layout: {reason}")]
    BadLayout { reason: String },
    /// The AprilTag library refused to set up a detector or an image.
    #[error("AprilTag library: {reason}")]
    Detector { reason: String },
    /// No pose fits the corners (degenerate corners, a tag behind the camera).
    #[error("no pose fits the corners: {reason}")]
    NoPose { reason: &'static str },
}
