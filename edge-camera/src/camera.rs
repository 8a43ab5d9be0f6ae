//! The camera itself, without the network: each tick captures a frame from the source,
//! encodes its depth with the configured codec, and builds the `DepthFrame` and (when the
//! source detects) `MarkerDetections` buffers to publish. Plain and synchronous, so tests
//! drive it directly.

use std::time::Instant;

use sightline_perception::{DepthCodec, DepthEncoder};
use sightline_schemas::{CameraInfo, DepthFrame, Header, WireMessage};

use crate::inputs::SharedInputs;
use crate::settings::Settings;
use crate::source::{Capture, FrameSource, Ros2Feed, Skip};
use sightline_wire::{CameraDescription, codec_to_wire, intrinsics_to_wire};

/// Counts of what the camera did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CameraCounters {
    /// Depth frames built.
    pub frames: u64,
    /// Marker detection messages built, and how many of them found the target.
    pub detections: u64,
    pub target_found: u64,
    /// Ticks that produced nothing.
    pub skipped: u64,
}

/// Time one frame took, by stage (µs).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameTimings {
    /// Rendering (or reading the PNG).
    pub capture_us: f64,
    pub detect_us: f64,
    /// The depth codec.
    pub encode_us: f64,
    /// FlatBuffers serialisation of both messages.
    pub serialise_us: f64,
}

/// The buffers of one frame, ready to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameOutput {
    pub depth: Vec<u8>,
    pub markers: Option<Vec<u8>>,
    /// The depth frame's stamp (clock offset included); the markers carry it too unless
    /// they were read in a picture of another instant (a ROS 2 camera's image).
    pub stamp_ns: i64,
    pub seq: u64,
    pub timings: FrameTimings,
}

/// An edge camera: a source, an encoder and the message sequence.
pub struct Camera {
    camera_id: String,
    frame_id: String,
    codec: DepthCodec,
    clock_offset_ns: i64,
    source: Box<dyn FrameSource>,
    encoder: DepthEncoder,
    payload: Vec<u8>,
    seq: u64,
    counters: CameraCounters,
}

impl std::fmt::Debug for Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Camera")
            .field("camera_id", &self.camera_id)
            .field("codec", &self.codec)
            .field("seq", &self.seq)
            .finish_non_exhaustive()
    }
}

/// Why a camera cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error("depth encoder: {0}")]
    Codec(#[from] sightline_perception::CodecError),
}

impl Camera {
    /// A camera with `settings`' id, codec and clock offset over `source`.
    pub fn new(settings: &Settings, source: Box<dyn FrameSource>) -> Result<Self, CameraError> {
        Ok(Camera {
            frame_id: format!("{}_optical_frame", settings.camera_id),
            camera_id: settings.camera_id.clone(),
            codec: settings.codec,
            clock_offset_ns: settings.clock_offset_ms.saturating_mul(1_000_000),
            source,
            encoder: DepthEncoder::new(settings.zstd_level)?,
            payload: Vec::new(),
            seq: 0,
            counters: CameraCounters::default(),
        })
    }

    pub fn camera_id(&self) -> &str {
        &self.camera_id
    }

    /// The frame the messages' geometry is in: `<camera_id>_optical_frame`.
    pub fn frame_id(&self) -> &str {
        &self.frame_id
    }

    pub fn description(&self) -> &CameraDescription {
        self.source.description()
    }

    /// The source's network feed, when it is handed its frames (a ROS 2 driver).
    pub fn feed(&self) -> Option<&Ros2Feed> {
        self.source.feed()
    }

    /// The joint names the source needs, if it renders from the simulator's inputs.
    pub fn joint_names(&self) -> Option<Vec<String>> {
        self.source.joint_names().map(<[String]>::to_vec)
    }

    pub fn counters(&self) -> CameraCounters {
        self.counters
    }

    /// A stamp in this camera's clock: `ns` plus the configured offset.
    pub fn stamp(&self, ns: i64) -> i64 {
        ns.saturating_add(self.clock_offset_ns).max(0)
    }

    /// The camera's `CameraInfo`, stamped now.
    pub fn camera_info(&self, now_ns: i64, seq: u64) -> CameraInfo {
        self.description().camera_info(
            Header::new(self.stamp(now_ns), seq, self.frame_id.clone()),
            &self.camera_id,
        )
    }

    /// Captures, encodes and serialises one frame, or says why there is none.
    pub fn tick(&mut self, inputs: &SharedInputs, now_ns: i64) -> Result<FrameOutput, Skip> {
        let result = self.build(inputs, now_ns);
        if result.is_err() {
            self.counters.skipped += 1;
        }
        result
    }

    fn build(&mut self, inputs: &SharedInputs, now_ns: i64) -> Result<FrameOutput, Skip> {
        let Capture {
            stamp_ns,
            image,
            markers,
            markers_stamp_ns,
            capture_us,
            detect_us,
        } = self.source.capture(inputs, now_ns)?;
        // Not `self.stamp`: the image still borrows the source.
        let offset_ns = self.clock_offset_ns;
        let shifted = |ns: i64| ns.saturating_add(offset_ns).max(0);
        let markers_stamp_ns = shifted(markers_stamp_ns.unwrap_or(stamp_ns));
        let stamp_ns = shifted(stamp_ns);
        let mut timings = FrameTimings {
            capture_us,
            detect_us,
            ..FrameTimings::default()
        };
        let started = Instant::now();
        self.encoder
            .encode_into(self.codec, image.pixels(), &mut self.payload)
            .map_err(|e| Skip::EncodeFailed {
                reason: e.to_string(),
            })?;
        let encoded = Instant::now();
        timings.encode_us = (encoded - started).as_secs_f64() * 1e6;
        let header = Header::new(stamp_ns, self.seq, self.frame_id.clone());
        let description = self.source.description();
        let found = markers.as_ref().map(|m| m.camera_from_target.is_some());
        let markers_header = Header::new(markers_stamp_ns, self.seq, self.frame_id.clone());
        let markers = markers
            .as_ref()
            .map(|m| m.to_message(markers_header, &self.camera_id, detect_us as f32));
        let frame = DepthFrame {
            header,
            camera_id: self.camera_id.clone(),
            intrinsics: intrinsics_to_wire(&description.intrinsics),
            depth_scale_m: description.depth_scale_m,
            codec: codec_to_wire(self.codec),
            payload: std::mem::take(&mut self.payload),
            min_range_m: description.range.min_m as f32,
            max_range_m: description.range.max_m as f32,
        };
        let depth = frame.encode();
        // Keep the payload's allocation for the next frame.
        self.payload = frame.payload;
        let markers = markers.map(|m| m.encode());
        timings.serialise_us = encoded.elapsed().as_secs_f64() * 1e6;
        self.counters.frames += 1;
        if let Some(found) = found {
            self.counters.detections += 1;
            self.counters.target_found += u64::from(found);
        }
        let seq = self.seq;
        self.seq += 1;
        Ok(FrameOutput {
            depth,
            markers,
            stamp_ns,
            seq,
            timings,
        })
    }
}
