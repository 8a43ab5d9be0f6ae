//! Where frames come from: the [`FrameSource`] trait and its two sources, the simulator's
//! camera ([`SimSource`]) and a folder of recorded depth PNGs ([`RecordedSource`]).

mod recorded;
#[cfg(feature = "sim")]
mod sim;

pub use recorded::{CameraInfoFile, MountFile, RecordedSource, RecordingError};
#[cfg(feature = "sim")]
pub use sim::{SimSource, SimSourceError};

use sightline_perception::DepthImage;
use sightline_wire::{CameraDescription, MarkerReport};

use crate::inputs::SharedInputs;
pub use crate::skip::Skip;

/// One captured frame.
#[derive(Debug)]
pub struct Capture<'a> {
    /// Capture time, ns since the Unix epoch, before any clock offset. A simulated camera
    /// stamps the `WorldState` it rendered (the arm is interpolated to that instant); a
    /// recording stamps the wall clock at playback.
    pub stamp_ns: i64,
    pub image: &'a DepthImage,
    /// What the marker detector found, when the source detects.
    pub markers: Option<MarkerReport>,
    /// Time spent rendering or reading the image, and detecting (µs).
    pub capture_us: f64,
    pub detect_us: f64,
}

/// A source of depth frames (and, for some, marker detections).
pub trait FrameSource: Send {
    /// What the camera is: intrinsics, range, depth scale, mount, rate.
    fn description(&self) -> &CameraDescription;

    /// The model's joint names when the source renders from the simulator's world and the
    /// arm's joint state (it then needs those inputs); `None` when it needs none.
    fn joint_names(&self) -> Option<&[String]>;

    /// Captures the next frame at `now_ns`, or says why not.
    fn capture(&mut self, inputs: &SharedInputs, now_ns: i64) -> Result<Capture<'_>, Skip>;
}
