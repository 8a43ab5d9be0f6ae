//! Where frames come from: the [`FrameSource`] trait and its sources, the simulator's
//! camera ([`SimSource`]), a folder of recorded depth PNGs ([`RecordedSource`]) and a ROS 2
//! camera driver ([`Ros2Source`]).

mod recorded;
mod ros2;
#[cfg(feature = "sim")]
mod sim;

pub use recorded::{CameraInfoFile, MountFile, RecordedSource, RecordingError};
pub use ros2::{
    CameraFallback, MarkerSetup, PAIR_WAIT, Ros2Counters, Ros2Feed, Ros2Source, Ros2SourceError,
    Ros2Subscriptions, Wake, marker_report,
};
#[cfg(feature = "sim")]
pub use sim::{SimSource, SimSourceError, scenario_camera, scenario_markers};

use sightline_perception::DepthImage;
use sightline_wire::{CameraDescription, MarkerReport};

use crate::inputs::SharedInputs;
pub use crate::skip::Skip;

/// One captured frame.
#[derive(Debug)]
pub struct Capture<'a> {
    /// Capture time, ns since the Unix epoch, before any clock offset. A simulated camera
    /// stamps the `WorldState` it rendered (the arm is interpolated to that instant); a
    /// recording stamps the wall clock at playback; a ROS 2 source the image's header.
    pub stamp_ns: i64,
    pub image: &'a DepthImage,
    /// What the marker detector found, when the source detects.
    pub markers: Option<MarkerReport>,
    /// The capture time of the picture the markers were read in, when it is not the depth
    /// image's (a ROS 2 camera's colour image); `None`: `stamp_ns`.
    pub markers_stamp_ns: Option<i64>,
    /// Time spent rendering, reading or converting the image, and detecting (µs).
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

    /// A source that is handed its frames over the network (a ROS 2 driver's topics): the
    /// agent subscribes the feed once its session is open, and captures when a frame
    /// arrives rather than on its own clock. `None` (the default): captured on the clock.
    fn feed(&self) -> Option<&Ros2Feed> {
        None
    }
}
