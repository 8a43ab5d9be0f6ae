//! Tag detection in 8-bit grayscale images, by the AprilTag 3 C library (the `apriltag`
//! crate, built from its bundled source).

use serde::{Deserialize, Serialize};

use crate::{FiducialError, GrayImage, TagFamily};

/// Detector settings. The defaults are AprilTag's own, on one thread.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// The family to look for (default `tag36h11`).
    pub family: TagFamily,
    /// Quads are searched in an image decimated by this factor (default 2.0); decoding
    /// and edge refinement use the full image. 1.0 finds smaller tags, slower.
    pub decimation: f32,
    /// Gaussian blur of the image quads are searched in, in pixels (default 0: none).
    pub blur_sigma_px: f32,
    /// Snap the quads' edges to the strongest gradients of the full image (default true).
    pub refine_edges: bool,
    /// Sharpening of the sampled cells before decoding (default 0.25).
    pub decode_sharpening: f64,
    /// Bit errors corrected when decoding (default 2; 36h11 has distance 11).
    pub max_bits_corrected: u8,
    /// Detections whose decision margin is below this are dropped (default 15).
    pub min_decision_margin: f32,
    /// Worker threads inside the C library (default 1).
    pub threads: u8,
    /// Image regions whose local grey range is below this are not searched for quads
    /// (AprilTag's `min_white_black_diff`; default 20, the library's 5). Sensor noise of a
    /// few grey levels otherwise makes thousands of false segments and costs tens of
    /// milliseconds; a tag's own black/white contrast is far above it.
    pub min_white_black_difference: u8,
    /// AprilTag's deglitching of the thresholded image, for very noisy images (default false).
    pub deglitch: bool,
    /// Rounds of Sightline's own sub-pixel corner refinement after the library's (default
    /// 2; 0 keeps the library's corners): each border edge is re-found along its normal in
    /// the full image and the fitted lines are intersected.
    pub corner_refinement_rounds: u32,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            family: TagFamily::Tag36h11,
            decimation: 2.0,
            blur_sigma_px: 0.0,
            refine_edges: true,
            decode_sharpening: 0.25,
            max_bits_corrected: 2,
            min_decision_margin: 15.0,
            threads: 1,
            min_white_black_difference: 20,
            deglitch: false,
            corner_refinement_rounds: 2,
        }
    }
}

impl DetectorConfig {
    pub fn validate(&self) -> Result<(), FiducialError> {
        let bad = |field, value: f64, reason| FiducialError::BadValue {
            field,
            value,
            reason,
        };
        if !(self.decimation.is_finite() && (1.0..=8.0).contains(&self.decimation)) {
            return Err(bad("decimation", self.decimation.into(), "must be 1 to 8"));
        }
        if !(self.blur_sigma_px.is_finite() && (0.0..=10.0).contains(&self.blur_sigma_px)) {
            return Err(bad(
                "blur_sigma_px",
                self.blur_sigma_px.into(),
                "must be 0 to 10",
            ));
        }
        if !(self.decode_sharpening.is_finite() && (0.0..=10.0).contains(&self.decode_sharpening)) {
            return Err(bad(
                "decode_sharpening",
                self.decode_sharpening,
                "must be 0 to 10",
            ));
        }
        if self.max_bits_corrected > 3 {
            return Err(bad(
                "max_bits_corrected",
                self.max_bits_corrected.into(),
                "must be 0 to 3 (the library's tables grow fast)",
            ));
        }
        if !self.min_decision_margin.is_finite() {
            return Err(bad(
                "min_decision_margin",
                self.min_decision_margin.into(),
                "not finite",
            ));
        }
        if self.corner_refinement_rounds > 10 {
            return Err(bad(
                "corner_refinement_rounds",
                self.corner_refinement_rounds.into(),
                "must be 0 to 10",
            ));
        }
        if self.threads == 0 {
            return Err(bad("threads", 0.0, "must be at least 1"));
        }
        Ok(())
    }
}

/// One detected tag.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TagDetection {
    pub family: TagFamily,
    pub id: u32,
    /// Bits corrected to decode it.
    pub hamming: u32,
    /// AprilTag's decision margin: the mean distance of the sampled cells from the
    /// black/white threshold; low values mean a doubtful read.
    pub decision_margin: f32,
    /// The black border's outer corners in pixels (pixel centres at integer coordinates),
    /// in the order top-left, top-right, bottom-right, bottom-left of the upright tag
    /// (see [`crate::tag_corners_in_tag`]).
    pub corners_px: [[f64; 2]; 4],
    /// The tag centre in pixels (the image of the tag's centre, not the corners' mean).
    pub centre_px: [f64; 2],
}

/// Which of the C library's corners (counter-clockwise from the tag's bottom-left in
/// its own y-down convention) is ours: top-left, top-right, bottom-right, bottom-left.
const C_CORNER_FOR_OURS: [usize; 4] = [3, 2, 1, 0];

/// The C library puts pixel centres at half-integer coordinates; ours are at integers.
const C_PIXEL_OFFSET: f64 = -0.5;

/// An AprilTag detector. It keeps its image buffer between frames. It is not `Send`
/// (the C detector is not): build one in the thread that uses it.
pub struct Detector {
    config: DetectorConfig,
    inner: apriltag::Detector,
    buffer: Option<apriltag::Image>,
}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector")
            .field("config", &self.config)
            .finish()
    }
}

impl Detector {
    pub fn new(config: DetectorConfig) -> Result<Self, FiducialError> {
        config.validate()?;
        let family = match config.family {
            TagFamily::Tag36h11 => apriltag::Family::tag_36h11(),
        };
        let mut inner = apriltag::Detector::builder()
            .add_family_bits(family, usize::from(config.max_bits_corrected))
            .build()
            .map_err(|error| FiducialError::Detector {
                reason: error.to_string(),
            })?;
        inner.set_thread_number(config.threads);
        inner.set_decimation(config.decimation);
        inner.set_sigma(config.blur_sigma_px);
        inner.set_refine_edges(config.refine_edges);
        inner.set_shapening(config.decode_sharpening);
        // The library's defaults, but for the grey-range threshold and deglitching.
        inner.set_thresholds(apriltag::detector::QuadThresholds {
            min_cluster_pixels: 5,
            max_maxima_number: 10,
            min_angle: measurements::Angle::from_degrees(10.0),
            // apriltag 0.4 passes this value through as the *cosine* of the critical angle
            // (`cos_critical_rad`), so it is given as cos(10°).
            min_opposite_angle: measurements::Angle::from_radians(10f64.to_radians().cos()),
            max_mse: noisy_float::types::R32::new(10.0),
            min_white_black_diff: config.min_white_black_difference,
            deglitch: config.deglitch,
        });
        Ok(Self {
            config,
            inner,
            buffer: None,
        })
    }

    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// Finds every tag of the configured family in the image, sorted by id.
    pub fn detect(&mut self, image: &GrayImage) -> Result<Vec<TagDetection>, FiducialError> {
        let (width, height) = (image.width() as usize, image.height() as usize);
        let reuse = self
            .buffer
            .as_ref()
            .is_some_and(|b| b.width() == width && b.height() == height);
        if !reuse {
            let fresh = apriltag::Image::zeros_with_alignment(
                width,
                height,
                apriltag::image_buf::DEFAULT_ALIGNMENT_U8,
            )
            .map_err(|error| FiducialError::Detector {
                reason: error.to_string(),
            })?;
            self.buffer = Some(fresh);
        }
        let Some(buffer) = self.buffer.as_mut() else {
            return Err(FiducialError::Detector {
                reason: "no image buffer".to_owned(),
            });
        };
        let stride = buffer.stride();
        let dst = buffer.as_slice_mut();
        for (row, src) in image.pixels().chunks_exact(width).enumerate() {
            dst[row * stride..row * stride + width].copy_from_slice(src);
        }
        let mut out: Vec<TagDetection> = self
            .inner
            .detect(buffer)
            .into_iter()
            .filter(|d| d.decision_margin() >= self.config.min_decision_margin)
            .filter_map(|d| {
                let c = d.corners();
                let mut corners_px =
                    C_CORNER_FOR_OURS.map(|k| [c[k][0] + C_PIXEL_OFFSET, c[k][1] + C_PIXEL_OFFSET]);
                crate::refine::refine_corners(
                    image,
                    &mut corners_px,
                    self.config.corner_refinement_rounds,
                );
                let centre = d.center();
                let all_finite = corners_px
                    .iter()
                    .flatten()
                    .chain(centre.iter())
                    .all(|v| v.is_finite());
                all_finite.then(|| TagDetection {
                    family: self.config.family,
                    id: d.id() as u32,
                    hamming: d.hamming() as u32,
                    decision_margin: d.decision_margin(),
                    corners_px,
                    centre_px: [centre[0] + C_PIXEL_OFFSET, centre[1] + C_PIXEL_OFFSET],
                })
            })
            .collect();
        out.sort_by_key(|d| d.id);
        Ok(out)
    }
}
