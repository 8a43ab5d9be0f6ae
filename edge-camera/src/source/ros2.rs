//! A ROS 2 camera driver as the source, over rmw_zenoh: its depth image (`sensor_msgs/Image`,
//! `16UC1` millimetres or `32FC1` metres), the `CameraInfo` that gives its intrinsics, and
//! optionally an image registered to the depth image (`mono8`, `rgb8`, `bgr8`: the same size
//! and intrinsics, as a RealSense's aligned depth and colour are) on which the AprilTag
//! detector finds the target.
//!
//! Two halves share one state. The [`Ros2Feed`] is what the network fills: the agent
//! subscribes it ([`Ros2Feed::subscribe`]) once its session is open; each callback checks
//! and converts its message (a depth image to millimetres, a colour image to grey) and keeps
//! the newest, or counts it as a drop by reason and says so in a throttled log line. The
//! [`Ros2Source`] is what the capture loop holds: each capture hands over the newest depth
//! image not yet published, stamped with its header's stamp, and the markers read in the
//! newest image not yet read (stamped with that image's header). The agent captures when a
//! depth image arrives ([`Ros2Feed::wait`]), not on a clock; a depth image waits up to
//! [`PAIR_WAIT`] for the image of its instant.
//!
//! What the driver does not say comes from the settings, or from the scenario when the
//! camera is built with the simulator: where the camera is (its mount), the depth range, and
//! which target's tags the image shows. A capture before the first valid `CameraInfo` skips
//! with [`Skip::NoCameraInfo`]; a depth topic silent for `silent_after_ms` is reported
//! ([`Skip::DepthSilent`]) and the camera keeps running.

use std::path::Path;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use sightline_fiducial::{
    CameraIntrinsics, DetectorConfig, FiducialError, GrayImage, PoseConfig, TargetDetector,
    TargetDetectorConfig, TargetLayout, TargetObservation,
};
use sightline_perception::{DepthImage, PinholeIntrinsics, RangeLimits};
use sightline_robot::CameraMount;
use sightline_schemas::{CameraInfo as WireCameraInfo, Intrinsics, Marker, MarkerFamily};
use sightline_transport::process::Throttle;
use sightline_transport::ros2::{
    Qos, Received, Ros2Error, Ros2Node, Ros2Settings, Ros2Subscriber, SampleError,
};
use sightline_transport::zenoh::Session;
use sightline_wire::ros2::depth::{
    ImageError, MM_PER_UNIT, depth_from_ros, grey_from_ros, intrinsics_from_ros,
};
use sightline_wire::ros2::msg;
use sightline_wire::{CameraDescription, MarkerReport};
use tracing::warn;

use super::{Capture, FrameSource, Skip};
use crate::inputs::SharedInputs;
use crate::settings::{DEFAULT_ROS2_RANGE_M, Settings, SettingsError};

/// How long a depth image waits for the image of its instant (stamped at or after it)
/// before it is handed over without markers, when an image topic is set and not silent.
pub const PAIR_WAIT: Duration = Duration::from_millis(15);

/// A distortion model name longer than this is refused (Sightline's `CameraInfo` carries
/// it as text).
const MAX_MODEL_NAME: usize = 64;

/// How often each kind of drop is said (the ones in between are counted and summed up).
const DROP_LOG_PERIOD: Duration = Duration::from_secs(2);

/// Marker detection on a ROS 2 camera's image: the target's tags and how they are read.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerSetup {
    pub layout: TargetLayout,
    pub detector: DetectorConfig,
    pub pose: PoseConfig,
    /// A pose found this recent (s, by image stamps) is the prior that settles a single
    /// tag's planar ambiguity; 0: no prior.
    pub prior_max_age_s: f64,
}

impl MarkerSetup {
    /// Sightline's detector settings for `layout`: quads searched at full resolution (a
    /// target's tags are small in the image), the pose defaults, a 0.5 s prior — the
    /// simulator's rendered detection's defaults.
    pub fn for_layout(layout: TargetLayout) -> Self {
        MarkerSetup {
            layout,
            detector: DetectorConfig {
                decimation: 1.0,
                ..DetectorConfig::default()
            },
            pose: PoseConfig::default(),
            prior_max_age_s: 0.5,
        }
    }

    fn validate(&self) -> Result<(), FiducialError> {
        self.layout.validate()?;
        self.detector.validate()?;
        self.pose.validate()?;
        if !(self.prior_max_age_s.is_finite() && self.prior_max_age_s >= 0.0) {
            return Err(FiducialError::BadValue {
                field: "prior_max_age_s",
                value: self.prior_max_age_s,
                reason: "must be finite and not negative",
            });
        }
        Ok(())
    }
}

/// What a scenario gives a ROS 2 camera whose settings leave it out (an edge camera built
/// with the simulator; see `scenario_camera` and `scenario_markers`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraFallback {
    /// The scenario camera's mount and depth range, used when the settings give no mount.
    pub camera: Option<(CameraMount, RangeLimits)>,
    /// The scenario's target and its rendered detection's detector, used when the
    /// settings name no target layout.
    pub markers: Option<MarkerSetup>,
}

/// Why a ROS 2 source cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum Ros2SourceError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error(
        "a ROS 2 camera needs its mount: [source.ros2.mount.world] or \
         [source.ros2.mount.robot_link] in the settings (an edge-camera built with the \
         simulator takes the scenario camera's)"
    )]
    NoMount,
    #[error("source.ros2.mount: {0}")]
    Mount(String),
    #[error(
        "source.ros2.image_topic is set but no target layout is known: give \
         source.ros2.target_layout (an edge-camera built with the simulator takes the \
         scenario's target)"
    )]
    NoLayout,
    #[error("target layout {path}: {reason}")]
    Layout { path: String, reason: String },
    #[error("marker detection: {0}")]
    Markers(#[from] FiducialError),
}

/// What the feed took and dropped, by topic and by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ros2Counters {
    /// Messages taken (checked and kept), by topic.
    pub depth_images: u64,
    pub camera_infos: u64,
    pub images: u64,
    /// Depth images (images) replaced by a newer one before a capture took them.
    pub depth_superseded: u64,
    pub images_superseded: u64,
    /// Dropped: an encoding that is not depth (or grey/colour on the image topic).
    pub bad_encoding: u64,
    /// Dropped: an empty or too large image (more than `MAX_PIXELS`), a step shorter than a
    /// row, data not `step × height` bytes.
    pub bad_size: u64,
    /// Dropped: an image whose size is not its camera info's.
    pub size_mismatch: u64,
    /// Dropped: a camera info whose intrinsics, size or distortion are unusable.
    pub bad_camera_info: u64,
    /// Dropped: a payload that is not the topic's message in CDR (truncated, garbage).
    pub bad_payload: u64,
    /// Dropped: a sample without rmw_zenoh's attachment, or with a malformed one.
    pub bad_attachment: u64,
    /// Images the marker detector could not run on.
    pub detector_failed: u64,
}

impl Ros2Counters {
    /// Every message dropped, whatever the reason.
    pub fn dropped(&self) -> u64 {
        self.bad_encoding
            + self.bad_size
            + self.size_mismatch
            + self.bad_camera_info
            + self.bad_payload
            + self.bad_attachment
            + self.detector_failed
    }

    fn count(&mut self, reason: DropReason) {
        let counter = match reason {
            DropReason::Encoding => &mut self.bad_encoding,
            DropReason::Size => &mut self.bad_size,
            DropReason::SizeMismatch => &mut self.size_mismatch,
            DropReason::CameraInfo => &mut self.bad_camera_info,
            DropReason::Payload => &mut self.bad_payload,
            DropReason::Attachment => &mut self.bad_attachment,
            DropReason::Detector => &mut self.detector_failed,
        };
        *counter += 1;
    }
}

impl std::fmt::Display for Ros2Counters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "depth {} / info {} / image {} taken ({} / {} superseded); dropped {}: {} bad \
             encoding, {} bad size, {} size mismatch, {} bad camera info, {} bad CDR, {} bad \
             attachment, {} detector failures",
            self.depth_images,
            self.camera_infos,
            self.images,
            self.depth_superseded,
            self.images_superseded,
            self.dropped(),
            self.bad_encoding,
            self.bad_size,
            self.size_mismatch,
            self.bad_camera_info,
            self.bad_payload,
            self.bad_attachment,
            self.detector_failed
        )
    }
}

/// Why a message was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DropReason {
    Encoding,
    Size,
    SizeMismatch,
    CameraInfo,
    Payload,
    Attachment,
    Detector,
}

impl DropReason {
    const ALL: [DropReason; 7] = [
        DropReason::Encoding,
        DropReason::Size,
        DropReason::SizeMismatch,
        DropReason::CameraInfo,
        DropReason::Payload,
        DropReason::Attachment,
        DropReason::Detector,
    ];

    fn kind(self) -> &'static str {
        match self {
            DropReason::Encoding => "bad-encoding",
            DropReason::Size => "bad-size",
            DropReason::SizeMismatch => "size-mismatch",
            DropReason::CameraInfo => "bad-camera-info",
            DropReason::Payload => "bad-payload",
            DropReason::Attachment => "bad-attachment",
            DropReason::Detector => "detector-failed",
        }
    }

    fn of_image(e: &ImageError) -> Self {
        match e {
            ImageError::DepthEncoding(_) | ImageError::GreyEncoding(_) => DropReason::Encoding,
            ImageError::Size { .. } | ImageError::Step { .. } | ImageError::DataLength { .. } => {
                DropReason::Size
            }
            ImageError::InfoMismatch { .. } => DropReason::SizeMismatch,
            ImageError::Info(_) => DropReason::CameraInfo,
        }
    }

    fn of_sample(e: &SampleError) -> Self {
        match e {
            SampleError::Attachment { .. } => DropReason::Attachment,
            SampleError::Payload { .. } => DropReason::Payload,
        }
    }
}

/// The newest valid camera info.
#[derive(Debug, Clone, PartialEq)]
struct InfoHeld {
    intrinsics: PinholeIntrinsics,
    distortion_model: String,
    distortion: Vec<f64>,
}

/// A depth image waiting for a capture.
#[derive(Debug)]
struct DepthHeld {
    image: DepthImage,
    stamp_ns: i64,
    arrived: Instant,
    /// Time its conversion to millimetres took (µs).
    convert_us: f64,
}

/// A grey image waiting for the detector.
#[derive(Debug)]
struct ImageHeld {
    width: u32,
    height: u32,
    grey: Vec<u8>,
    stamp_ns: i64,
}

#[derive(Debug)]
struct FeedState {
    info: Option<InfoHeld>,
    depth: Option<DepthHeld>,
    image: Option<ImageHeld>,
    last_depth_at: Option<Instant>,
    last_image_at: Option<Instant>,
    counters: Ros2Counters,
    /// One throttle per drop reason, in [`DropReason::ALL`]'s order.
    throttles: Vec<Throttle>,
    interrupted: bool,
}

#[derive(Debug)]
struct FeedConfig {
    camera_id: String,
    ros2: Ros2Settings,
    node_name: String,
    depth_topic: String,
    info_topic: String,
    image_topic: Option<String>,
    silent_after: Duration,
    started: Instant,
}

#[derive(Debug)]
struct FeedShared {
    config: FeedConfig,
    state: Mutex<FeedState>,
    arrived: Condvar,
}

/// What the capture loop's wait ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// A depth image is ready to capture.
    Ready,
    /// Nothing arrived within the silence period: capture anyway (it reports the silence).
    Timeout,
    /// [`Ros2Feed::interrupt`] was called: stop.
    Stop,
}

/// The network half of a ROS 2 source: the newest checked messages, the counters, and
/// the wait the capture loop blocks in. Cheap to clone (one shared state).
#[derive(Debug, Clone)]
pub struct Ros2Feed {
    shared: Arc<FeedShared>,
}

/// The live subscriptions of a feed (and its node's liveliness token); dropping this
/// undeclares them.
pub struct Ros2Subscriptions {
    _subscribers: Vec<Ros2Subscriber>,
    _node: Ros2Node,
}

impl std::fmt::Debug for Ros2Subscriptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Subscriptions")
            .field("subscribers", &self._subscribers.len())
            .finish_non_exhaustive()
    }
}

impl Ros2Feed {
    fn new(config: FeedConfig) -> Self {
        Ros2Feed {
            shared: Arc::new(FeedShared {
                config,
                state: Mutex::new(FeedState {
                    info: None,
                    depth: None,
                    image: None,
                    last_depth_at: None,
                    last_image_at: None,
                    counters: Ros2Counters::default(),
                    throttles: DropReason::ALL
                        .iter()
                        .map(|_| Throttle::new(DROP_LOG_PERIOD))
                        .collect(),
                    interrupted: false,
                }),
                arrived: Condvar::new(),
            }),
        }
    }

    /// The state, locked. Every update is a few assignments that leave it consistent, so a
    /// lock poisoned by a panicking holder is taken over.
    fn lock(&self) -> MutexGuard<'_, FeedState> {
        self.shared
            .state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The fully-qualified depth, camera info and image topics.
    pub fn topics(&self) -> (&str, &str, Option<&str>) {
        let c = &self.shared.config;
        (&c.depth_topic, &c.info_topic, c.image_topic.as_deref())
    }

    pub fn counters(&self) -> Ros2Counters {
        self.lock().counters
    }

    /// Declares the camera's ROS 2 node and its subscriptions on `session`.
    pub async fn subscribe(&self, session: &Session) -> Result<Ros2Subscriptions, Ros2Error> {
        let c = &self.shared.config;
        let node = Ros2Node::new(session, &c.ros2, &c.node_name).await?;
        let mut subscribers = Vec::with_capacity(3);
        // Subscribed first: a driver publishes its camera info beside every image.
        let feed = self.clone();
        subscribers.push(
            node.subscriber::<msg::CameraInfo, _>(&c.info_topic, Qos::SENSOR_DATA, move |r| {
                feed.on_camera_info(r);
            })
            .await?,
        );
        if let Some(topic) = &c.image_topic {
            let feed = self.clone();
            subscribers.push(
                node.subscriber::<msg::Image, _>(topic, Qos::SENSOR_DATA, move |r| {
                    feed.on_image(r);
                })
                .await?,
            );
        }
        let feed = self.clone();
        subscribers.push(
            node.subscriber::<msg::Image, _>(&c.depth_topic, Qos::SENSOR_DATA, move |r| {
                feed.on_depth(r);
            })
            .await?,
        );
        Ok(Ros2Subscriptions {
            _subscribers: subscribers,
            _node: node,
        })
    }

    /// Counts a drop and says so, at most once per [`DROP_LOG_PERIOD`] for each reason.
    fn dropped(&self, reason: DropReason, what: &str, topic: &str, detail: &dyn std::fmt::Display) {
        let held = {
            let mut state = self.lock();
            state.counters.count(reason);
            let index = DropReason::ALL
                .iter()
                .position(|r| *r == reason)
                .unwrap_or(0);
            state
                .throttles
                .get_mut(index)
                .and_then(|t| t.allow(reason.kind(), Instant::now()))
        };
        if let Some(held) = held {
            let more = if held > 0 {
                format!(" ({held} more of this kind since the last report)")
            } else {
                String::new()
            };
            warn!(
                "camera {}: dropped {what} on {topic}: {detail}{more}",
                self.shared.config.camera_id
            );
        }
    }

    /// The size the newest camera info gives, if one arrived.
    fn info_size(&self) -> Option<(u32, u32)> {
        self.lock()
            .info
            .as_ref()
            .map(|i| (i.intrinsics.width, i.intrinsics.height))
    }

    /// Takes a depth image sample (the subscription's callback).
    pub fn on_depth(&self, sample: Result<Received<msg::Image>, SampleError>) {
        let topic = &self.shared.config.depth_topic;
        let image = match sample {
            Ok(r) => r.message,
            Err(e) => return self.dropped(DropReason::of_sample(&e), "a depth image", topic, &e),
        };
        let started = Instant::now();
        let depth = match depth_from_ros(&image).and_then(|d| self.check_size(&image).map(|()| d)) {
            Ok(depth) => depth,
            Err(e) => return self.dropped(DropReason::of_image(&e), "a depth image", topic, &e),
        };
        let now = Instant::now();
        {
            let mut state = self.lock();
            if state.depth.is_some() {
                state.counters.depth_superseded += 1;
            }
            state.depth = Some(DepthHeld {
                image: depth,
                stamp_ns: image.header.stamp.to_ns(),
                arrived: now,
                convert_us: (now - started).as_secs_f64() * 1e6,
            });
            state.last_depth_at = Some(now);
            state.counters.depth_images += 1;
        }
        self.shared.arrived.notify_all();
    }

    /// Takes an image sample for the marker detector (the subscription's callback).
    pub fn on_image(&self, sample: Result<Received<msg::Image>, SampleError>) {
        let Some(topic) = &self.shared.config.image_topic else {
            return;
        };
        let image = match sample {
            Ok(r) => r.message,
            Err(e) => return self.dropped(DropReason::of_sample(&e), "an image", topic, &e),
        };
        let (width, height, grey) =
            match grey_from_ros(&image).and_then(|g| self.check_size(&image).map(|()| g)) {
                Ok(grey) => grey,
                Err(e) => return self.dropped(DropReason::of_image(&e), "an image", topic, &e),
            };
        {
            let mut state = self.lock();
            if state.image.is_some() {
                state.counters.images_superseded += 1;
            }
            state.image = Some(ImageHeld {
                width,
                height,
                grey,
                stamp_ns: image.header.stamp.to_ns(),
            });
            state.last_image_at = Some(Instant::now());
            state.counters.images += 1;
        }
        // A depth image may be waiting for this one.
        self.shared.arrived.notify_all();
    }

    /// Takes a camera info sample (the subscription's callback).
    pub fn on_camera_info(&self, sample: Result<Received<msg::CameraInfo>, SampleError>) {
        let topic = &self.shared.config.info_topic;
        let info = match sample {
            Ok(r) => r.message,
            Err(e) => return self.dropped(DropReason::of_sample(&e), "a camera info", topic, &e),
        };
        match checked_info(&info) {
            Ok(held) => {
                let mut state = self.lock();
                state.info = Some(held);
                state.counters.camera_infos += 1;
            }
            Err(e) => self.dropped(DropReason::of_image(&e), "a camera info", topic, &e),
        }
    }

    /// An image whose size is not the camera info's (when one arrived) is refused (after
    /// its own checks, so that an absurd size is said as such).
    fn check_size(&self, image: &msg::Image) -> Result<(), ImageError> {
        match self.info_size() {
            Some((width, height)) if (image.width, image.height) != (width, height) => {
                Err(ImageError::InfoMismatch {
                    image_width: image.width,
                    image_height: image.height,
                    info_width: width,
                    info_height: height,
                })
            }
            _ => Ok(()),
        }
    }

    /// Blocks until a depth image is ready to capture (no sooner than `not_before`), the
    /// silence period passes with none, or [`Ros2Feed::interrupt`] is called. A depth
    /// image is ready when it arrived and, if an image topic is set and has not gone
    /// silent, the image of its instant is there too or [`PAIR_WAIT`] has passed.
    pub fn wait(&self, not_before: Option<Instant>) -> Wake {
        let config = &self.shared.config;
        let start = Instant::now();
        let end = start
            + config
                .silent_after
                .max(not_before.map_or(Duration::ZERO, |t| t.saturating_duration_since(start)));
        let mut state = self.lock();
        loop {
            if state.interrupted {
                return Wake::Stop;
            }
            let now = Instant::now();
            let mut until = end;
            if let Some(depth) = &state.depth {
                let image_silent = state
                    .last_image_at
                    .is_none_or(|t| now.duration_since(t) >= config.silent_after);
                let paired = config.image_topic.is_none()
                    || image_silent
                    || state
                        .image
                        .as_ref()
                        .is_some_and(|i| i.stamp_ns >= depth.stamp_ns);
                let mut at = if paired {
                    depth.arrived
                } else {
                    depth.arrived + PAIR_WAIT
                };
                if let Some(t) = not_before {
                    at = at.max(t);
                }
                if now >= at {
                    return Wake::Ready;
                }
                until = until.min(at);
            }
            if now >= end {
                return Wake::Timeout;
            }
            state = self
                .shared
                .arrived
                .wait_timeout(state, until - now)
                .map(|(guard, _)| guard)
                .unwrap_or_else(|poisoned| poisoned.into_inner().0);
        }
    }

    /// Ends every [`Ros2Feed::wait`], now and later, with [`Wake::Stop`].
    pub fn interrupt(&self) {
        self.lock().interrupted = true;
        self.shared.arrived.notify_all();
    }
}

/// A camera info's intrinsics and distortion, checked as Sightline's `CameraInfo` and
/// `DepthFrame` will be.
fn checked_info(info: &msg::CameraInfo) -> Result<InfoHeld, ImageError> {
    let intrinsics = intrinsics_from_ros(info)?;
    let max_side = Intrinsics::MAX_SIDE_PX;
    if intrinsics.width > max_side || intrinsics.height > max_side {
        return Err(ImageError::Info(format!(
            "{}x{}: image sides must be at most {max_side} px",
            intrinsics.width, intrinsics.height
        )));
    }
    if info.d.len() > WireCameraInfo::MAX_DISTORTION || !info.d.iter().all(|d| d.is_finite()) {
        return Err(ImageError::Info(format!(
            "D = {:?}: at most {} finite coefficients",
            info.d,
            WireCameraInfo::MAX_DISTORTION
        )));
    }
    if info.distortion_model.len() > MAX_MODEL_NAME {
        return Err(ImageError::Info(format!(
            "distortion model name of {} bytes (at most {MAX_MODEL_NAME})",
            info.distortion_model.len()
        )));
    }
    Ok(InfoHeld {
        intrinsics,
        distortion_model: info.distortion_model.clone(),
        distortion: info.d.clone(),
    })
}

fn finite_pose(pose: &Isometry3<f64>) -> bool {
    pose.translation
        .vector
        .iter()
        .chain(pose.rotation.coords.iter())
        .all(|v| v.is_finite())
}

/// What the detector read in one image, as the wire's markers and the fused target pose —
/// as the simulator's rendered detection reports it: one `AprilTag36h11` marker for each
/// of the target's tags read, with its image corners (top-left, top-right, bottom-right,
/// bottom-left of the upright tag), its own pose (the target's pose times the tag's
/// placement when its own does not fit) and reprojection error; tags not on the target
/// are left out. The target not found: no markers, no pose.
pub fn marker_report(observation: &TargetObservation, layout: &TargetLayout) -> MarkerReport {
    let Some(target) = observation
        .target
        .as_ref()
        .filter(|t| finite_pose(&t.camera_from_target))
    else {
        return MarkerReport::default();
    };
    let mut markers = Vec::with_capacity(target.tag_ids.len());
    for id in &target.tag_ids {
        let Some(seen) = observation.tags.iter().find(|t| t.detection.id == *id) else {
            continue;
        };
        let placed = || {
            layout
                .placement(*id)
                .and_then(|p| p.target_from_tag().ok())
                .map(|target_from_tag| target.camera_from_target * target_from_tag)
        };
        let Some(camera_from_marker) = seen
            .pose
            .as_ref()
            .map(|p| p.camera_from_tag)
            .or_else(placed)
        else {
            continue;
        };
        let reprojection_error_px = seen
            .pose
            .as_ref()
            .map_or(target.reprojection_error_px, |p| p.reprojection_error_px);
        let finite = seen
            .detection
            .corners_px
            .iter()
            .flatten()
            .all(|v| v.is_finite())
            && reprojection_error_px.is_finite()
            && finite_pose(&camera_from_marker);
        if finite {
            markers.push(Marker {
                id: *id,
                family: MarkerFamily::AprilTag36h11,
                corners_px: seen.detection.corners_px,
                camera_from_marker,
                reprojection_error_px,
            });
        }
    }
    MarkerReport {
        markers,
        camera_from_target: Some(target.camera_from_target),
    }
}

/// A ROS 2 camera driver as a [`FrameSource`].
pub struct Ros2Source {
    feed: Ros2Feed,
    description: CameraDescription,
    /// The configured rate (0: the driver's, measured).
    rate_hz: f64,
    /// The depth image handed over last.
    depth: Option<DepthImage>,
    markers: Option<MarkerSetup>,
    /// The image stamp and pose of the last target found: the next image's prior.
    last_found: Option<(i64, Isometry3<f64>)>,
    last_stamp_ns: Option<i64>,
    /// Mean interval between the depth stamps handed over (s), smoothed.
    mean_period_s: Option<f64>,
}

impl std::fmt::Debug for Ros2Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Source")
            .field("topics", &self.feed.topics())
            .field("description", &self.description)
            .finish_non_exhaustive()
    }
}

fn load_layout(path: &Path) -> Result<TargetLayout, Ros2SourceError> {
    let error = |reason: String| Ros2SourceError::Layout {
        path: path.display().to_string(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| error(e.to_string()))?;
    let layout: TargetLayout = toml::from_str(&text).map_err(|e| error(e.to_string()))?;
    layout.validate().map_err(|e| error(e.to_string()))?;
    Ok(layout)
}

impl Ros2Source {
    /// The source `settings.source.ros2` describes; what they leave out comes from
    /// `fallback` (the scenario's camera and target), else the mount is an error, the
    /// range [`DEFAULT_ROS2_RANGE_M`], and marker detection needs a layout.
    pub fn new(settings: &Settings, fallback: CameraFallback) -> Result<Self, Ros2SourceError> {
        let r = &settings.source.ros2;
        let topics = settings.ros2_topics()?;
        let (mount, fallback_range) = match (&r.mount, fallback.camera) {
            (Some(mount), _) => (mount.to_mount().map_err(Ros2SourceError::Mount)?, None),
            (None, Some((mount, range))) => (mount, Some(range)),
            (None, None) => return Err(Ros2SourceError::NoMount),
        };
        let [min_m, max_m] = DEFAULT_ROS2_RANGE_M;
        let range = r
            .range()
            .or(fallback_range)
            .unwrap_or(RangeLimits { min_m, max_m });
        let markers = match &topics.image {
            None => None,
            Some(_) if !r.target_layout.as_os_str().is_empty() => {
                Some(MarkerSetup::for_layout(load_layout(&r.target_layout)?))
            }
            Some(_) => Some(fallback.markers.ok_or(Ros2SourceError::NoLayout)?),
        };
        if let Some(markers) = &markers {
            markers.validate()?;
        }
        let placeholder = PinholeIntrinsics {
            width: 0,
            height: 0,
            fx: 0.0,
            fy: 0.0,
            cx: 0.0,
            cy: 0.0,
        };
        let feed = Ros2Feed::new(FeedConfig {
            camera_id: settings.camera_id.clone(),
            ros2: r.ros2(),
            node_name: settings.ros2_node_name(),
            depth_topic: topics.depth,
            info_topic: topics.info,
            image_topic: topics.image,
            silent_after: Duration::from_millis(r.silent_after_ms),
            started: Instant::now(),
        });
        Ok(Ros2Source {
            feed,
            description: CameraDescription {
                intrinsics: placeholder,
                depth_scale_m: MM_PER_UNIT,
                range,
                mount,
                distortion_model: String::new(),
                distortion: Vec::new(),
                rate_hz: settings.rate_hz,
            },
            rate_hz: settings.rate_hz,
            depth: None,
            markers,
            last_found: None,
            last_stamp_ns: None,
            mean_period_s: None,
        })
    }

    /// The network half, for the agent to subscribe and tests to feed and read.
    pub fn ros2_feed(&self) -> &Ros2Feed {
        &self.feed
    }

    /// True when the source reads markers in an image topic.
    pub fn detects(&self) -> bool {
        self.markers.is_some()
    }

    fn apply_info(&mut self, info: &InfoHeld) {
        let d = &mut self.description;
        d.intrinsics = info.intrinsics;
        if d.distortion_model != info.distortion_model {
            d.distortion_model.clone_from(&info.distortion_model);
        }
        if d.distortion != info.distortion {
            d.distortion.clone_from(&info.distortion);
        }
    }

    /// Smooths the interval between handed-over stamps into the described rate (to 0.1
    /// Hz), unless a rate is configured.
    fn note_stamp(&mut self, stamp_ns: i64) {
        if let Some(last) = self.last_stamp_ns
            && stamp_ns > last
        {
            let period_s = (stamp_ns - last) as f64 * 1e-9;
            let mean = self
                .mean_period_s
                .map_or(period_s, |m| 0.9 * m + 0.1 * period_s);
            self.mean_period_s = Some(mean);
            if self.rate_hz <= 0.0 && mean > 0.0 {
                self.description.rate_hz = (10.0 / mean).round() / 10.0;
            }
        }
        self.last_stamp_ns = Some(stamp_ns);
    }

    /// Reads the markers in `image`, or `None` when the detector could not run (counted).
    fn detect(&mut self, image: ImageHeld, info: &InfoHeld) -> Option<MarkerReport> {
        let setup = self.markers.as_ref()?;
        let topic = self.feed.shared.config.image_topic.as_deref().unwrap_or("");
        let k = info.intrinsics;
        if (image.width, image.height) != (k.width, k.height) {
            let e = ImageError::InfoMismatch {
                image_width: image.width,
                image_height: image.height,
                info_width: k.width,
                info_height: k.height,
            };
            self.feed
                .dropped(DropReason::SizeMismatch, "an image", topic, &e);
            return None;
        }
        let config =
            CameraIntrinsics::new(k.fx, k.fy, k.cx, k.cy, k.width, k.height).map(|camera| {
                TargetDetectorConfig {
                    camera,
                    layout: setup.layout.clone(),
                    detector: setup.detector.clone(),
                    pose: setup.pose.clone(),
                }
            });
        let prior = self
            .last_found
            .filter(|(t, _)| {
                setup.prior_max_age_s > 0.0
                    && image.stamp_ns >= *t
                    && (image.stamp_ns - t) as f64 * 1e-9 <= setup.prior_max_age_s
            })
            .map(|(_, pose)| pose);
        let stamp_ns = image.stamp_ns;
        let observed = config.and_then(|config| {
            let grey = GrayImage::from_pixels(image.width, image.height, image.grey)?;
            TargetDetector::with_thread_local(&config, |d| d.detect(&grey, prior.as_ref()))?
        });
        match observed {
            Ok(observation) => {
                let report = marker_report(&observation, &setup.layout);
                if let Some(pose) = report.camera_from_target {
                    self.last_found = Some((stamp_ns, pose));
                }
                Some(report)
            }
            Err(e) => {
                self.feed
                    .dropped(DropReason::Detector, "an image", topic, &e);
                None
            }
        }
    }
}

impl FrameSource for Ros2Source {
    fn description(&self) -> &CameraDescription {
        &self.description
    }

    fn joint_names(&self) -> Option<&[String]> {
        None
    }

    fn feed(&self) -> Option<&Ros2Feed> {
        Some(&self.feed)
    }

    fn capture(&mut self, _inputs: &SharedInputs, _now_ns: i64) -> Result<Capture<'_>, Skip> {
        let started = Instant::now();
        let config = &self.feed.shared.config;
        let (depth, image, info, last_depth_at) = {
            let mut state = self.feed.lock();
            let depth = state.depth.take();
            // The image goes with a depth image (its markers are published with it).
            let image = if depth.is_some() {
                state.image.take()
            } else {
                None
            };
            (depth, image, state.info.clone(), state.last_depth_at)
        };
        let Some(depth) = depth else {
            let (since, ever) = match last_depth_at {
                Some(t) => (t, true),
                None => (config.started, false),
            };
            let age = started.saturating_duration_since(since);
            return Err(if age >= config.silent_after {
                Skip::DepthSilent {
                    topic: config.depth_topic.clone(),
                    age_ms: age.as_secs_f64() * 1e3,
                    ever,
                }
            } else {
                Skip::NoNewFrame
            });
        };
        let Some(info) = info else {
            return Err(Skip::NoCameraInfo {
                topic: config.info_topic.clone(),
            });
        };
        let k = info.intrinsics;
        if (depth.image.width(), depth.image.height()) != (k.width, k.height) {
            // It arrived before the camera info that says otherwise.
            let e = ImageError::InfoMismatch {
                image_width: depth.image.width(),
                image_height: depth.image.height(),
                info_width: k.width,
                info_height: k.height,
            };
            let topic = config.depth_topic.clone();
            self.feed
                .dropped(DropReason::SizeMismatch, "a depth image", &topic, &e);
            return Err(Skip::FrameUnreadable {
                reason: format!("depth image on {topic}: {e}"),
            });
        }
        self.apply_info(&info);
        self.note_stamp(depth.stamp_ns);
        let capture_us = depth.convert_us + started.elapsed().as_secs_f64() * 1e6;
        let detect_started = Instant::now();
        let (markers, markers_stamp_ns) = match image {
            Some(image) => {
                let stamp_ns = image.stamp_ns;
                let report = self.detect(image, &info);
                let stamp = report.is_some().then_some(stamp_ns);
                (report, stamp)
            }
            None => (None, None),
        };
        let detect_us = if markers.is_some() {
            detect_started.elapsed().as_secs_f64() * 1e6
        } else {
            0.0
        };
        Ok(Capture {
            stamp_ns: depth.stamp_ns,
            image: self.depth.insert(depth.image),
            markers,
            markers_stamp_ns,
            capture_us,
            detect_us,
        })
    }
}

#[cfg(test)]
mod tests {
    use sightline_transport::ros2::Attachment;
    use sightline_wire::ros2::depth::{camera_info_to_ros, depth_to_ros};

    use super::*;
    use crate::settings::SourceKind;
    use crate::source::MountFile;

    fn settings() -> Settings {
        let mut s = Settings::default();
        s.source.kind = SourceKind::Ros2;
        s.source.ros2.silent_after_ms = 50;
        s.source.ros2.mount = Some(MountFile::World {
            translation_m: [0.0, 0.0, 1.0],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        });
        s
    }

    fn received<T>(message: T) -> Result<Received<T>, SampleError> {
        Ok(Received {
            message,
            attachment: Attachment {
                sequence_number: 1,
                source_timestamp_ns: 0,
                source_gid: [0; 16],
            },
            received_ns: 0,
        })
    }

    fn header(stamp_ns: i64) -> msg::Header {
        msg::Header {
            stamp: msg::Time::from_ns(stamp_ns),
            frame_id: "wrist_optical_frame".into(),
        }
    }

    fn depth(stamp_ns: i64, value_mm: u16) -> msg::Image {
        let image = DepthImage::new(4, 3, MM_PER_UNIT, vec![value_mm; 12]).unwrap();
        depth_to_ros(&image, header(stamp_ns))
    }

    fn info(width: u32, height: u32) -> msg::CameraInfo {
        let k = PinholeIntrinsics::from_horizontal_fov(width, height, 1.2);
        camera_info_to_ros(&k, "plumb_bob", &[0.0; 5], header(0))
    }

    #[test]
    fn frames_wait_for_camera_info_then_go_out_once_each_with_their_stamp() {
        let mut source = Ros2Source::new(&settings(), CameraFallback::default()).unwrap();
        let inputs = SharedInputs::new(crate::inputs::Inputs::new(Vec::new()));
        let feed = source.ros2_feed().clone();
        feed.on_depth(received(depth(10, 800)));
        assert!(matches!(
            source.capture(&inputs, 0),
            Err(Skip::NoCameraInfo { topic }) if topic == "/wrist/depth/camera_info"
        ));
        feed.on_camera_info(received(info(4, 3)));
        feed.on_depth(received(depth(20, 900)));
        let frame = source.capture(&inputs, 0).unwrap();
        assert_eq!(frame.stamp_ns, 20);
        assert_eq!(frame.image.pixels(), &[900; 12]);
        assert!(frame.markers.is_none());
        assert_eq!(source.description().intrinsics.width, 4);
        assert_eq!(source.description().distortion_model, "plumb_bob");
        // Nothing new: a skip, and after the silence period a report of it.
        assert_eq!(source.capture(&inputs, 0).unwrap_err(), Skip::NoNewFrame);
        std::thread::sleep(Duration::from_millis(60));
        assert!(matches!(
            source.capture(&inputs, 0),
            Err(Skip::DepthSilent { ever: true, .. })
        ));
        // Two before a capture: the newest goes out, the other is counted superseded.
        feed.on_depth(received(depth(30, 1)));
        feed.on_depth(received(depth(40, 2)));
        assert_eq!(source.capture(&inputs, 0).unwrap().stamp_ns, 40);
        let c = feed.counters();
        assert_eq!(
            (c.depth_images, c.depth_superseded, c.camera_infos),
            (4, 1, 1)
        );
        assert_eq!(c.dropped(), 0);
    }

    #[test]
    fn bad_messages_are_counted_by_reason() {
        let source = Ros2Source::new(&settings(), CameraFallback::default()).unwrap();
        let feed = source.ros2_feed().clone();
        let mut wrong = depth(1, 1);
        wrong.encoding = "rgb8".into();
        feed.on_depth(received(wrong));
        let mut short = depth(1, 1);
        short.data.pop();
        feed.on_depth(received(short));
        let mut nan = info(4, 3);
        nan.k[0] = f64::NAN;
        feed.on_camera_info(received(nan));
        let mut long = info(4, 3);
        long.d = vec![0.0; 40];
        feed.on_camera_info(received(long));
        feed.on_camera_info(received(info(8, 6)));
        feed.on_depth(received(depth(1, 1)));
        let c = feed.counters();
        assert_eq!(
            (
                c.bad_encoding,
                c.bad_size,
                c.bad_camera_info,
                c.size_mismatch
            ),
            (1, 1, 2, 1)
        );
        assert_eq!((c.depth_images, c.camera_infos), (0, 1));
    }

    #[test]
    fn the_wait_ends_on_a_frame_on_silence_and_on_interrupt() {
        let source = Ros2Source::new(&settings(), CameraFallback::default()).unwrap();
        let feed = source.ros2_feed().clone();
        let started = Instant::now();
        assert_eq!(feed.wait(None), Wake::Timeout);
        assert!(started.elapsed() >= Duration::from_millis(50));
        feed.on_depth(received(depth(1, 1)));
        assert_eq!(feed.wait(None), Wake::Ready);
        // Not before the rate allows.
        let not_before = Instant::now() + Duration::from_millis(20);
        assert_eq!(feed.wait(Some(not_before)), Wake::Ready);
        assert!(Instant::now() >= not_before);
        let waiter = {
            let feed = feed.clone();
            std::thread::spawn(move || {
                let mut wakes = Vec::new();
                loop {
                    let wake = feed.wait(Some(Instant::now() + Duration::from_secs(30)));
                    wakes.push(wake);
                    if wake == Wake::Stop {
                        return wakes;
                    }
                }
            })
        };
        feed.interrupt();
        assert_eq!(waiter.join().unwrap().last(), Some(&Wake::Stop));
    }

    #[test]
    fn without_a_mount_or_a_layout_the_source_says_what_is_missing() {
        let mut s = settings();
        s.source.ros2.mount = None;
        let e = Ros2Source::new(&s, CameraFallback::default()).unwrap_err();
        assert!(e.to_string().contains("[source.ros2.mount.world]"), "{e}");
        let mut s = settings();
        s.source.ros2.image_topic = "/wrist/color/image_raw".into();
        let e = Ros2Source::new(&s, CameraFallback::default()).unwrap_err();
        assert!(e.to_string().contains("target_layout"), "{e}");
        s.source.ros2.target_layout = "/nonexistent/layout.toml".into();
        let e = Ros2Source::new(&s, CameraFallback::default()).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/layout.toml"), "{e}");
    }
}
