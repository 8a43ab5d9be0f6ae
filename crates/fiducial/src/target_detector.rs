//! Detection and pose together: what the edge camera and the simulator call per frame.

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::{
    CameraIntrinsics, Detector, DetectorConfig, FiducialError, GrayImage, PoseConfig, TagDetection,
    TagPose, TargetLayout, TargetPose, estimate_tag_pose, estimate_target_pose,
};

/// Everything a [`TargetDetector`] is configured with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetDetectorConfig {
    pub camera: CameraIntrinsics,
    pub layout: TargetLayout,
    #[serde(default)]
    pub detector: DetectorConfig,
    #[serde(default)]
    pub pose: PoseConfig,
}

/// One tag found in a frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObservedTag {
    pub detection: TagDetection,
    /// The tag's own pose, when it belongs to the layout (its size is known there) and a
    /// pose fits.
    pub pose: Option<TagPose>,
}

/// What one frame showed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetObservation {
    /// Every tag of the family found, on the target or not, sorted by id.
    pub tags: Vec<ObservedTag>,
    /// The target's fused pose, when at least one of its tags was found.
    pub target: Option<TargetPose>,
}

/// Finds a target's tags in a frame and estimates the target's pose.
#[derive(Debug)]
pub struct TargetDetector {
    config: TargetDetectorConfig,
    detector: Detector,
}

impl TargetDetector {
    pub fn new(config: TargetDetectorConfig) -> Result<Self, FiducialError> {
        config.camera.validate()?;
        config.layout.validate()?;
        config.pose.validate()?;
        if config.detector.family != config.layout.family {
            return Err(FiducialError::BadLayout {
                reason: format!(
                    "layout family {} differs from the detector's {}",
                    config.layout.family, config.detector.family
                ),
            });
        }
        let detector = Detector::new(config.detector.clone())?;
        Ok(Self { config, detector })
    }

    pub fn config(&self) -> &TargetDetectorConfig {
        &self.config
    }

    /// Runs `f` with this thread's detector for `config`, built on first use and kept for
    /// the thread (the C detector may not move between threads; building one costs tens of
    /// milliseconds for its quick-decode table). A thread sees few configurations (one per
    /// camera size): it keeps the last eight.
    pub fn with_thread_local<T>(
        config: &TargetDetectorConfig,
        f: impl FnOnce(&mut TargetDetector) -> T,
    ) -> Result<T, FiducialError> {
        thread_local! {
            static DETECTORS: std::cell::RefCell<Vec<TargetDetector>> =
                const { std::cell::RefCell::new(Vec::new()) };
        }
        DETECTORS.with(|cell| {
            let mut detectors = cell.borrow_mut();
            let index = match detectors.iter().position(|d| d.config() == config) {
                Some(index) => index,
                None => {
                    if detectors.len() >= 8 {
                        detectors.remove(0);
                    }
                    detectors.push(TargetDetector::new(config.clone())?);
                    detectors.len() - 1
                }
            };
            Ok(f(&mut detectors[index]))
        })
    }

    /// Detects the tags, estimates each layout tag's pose and the fused target pose.
    /// `prior_camera_from_target` (e.g. the planner's prediction) breaks planar ties.
    pub fn detect(
        &mut self,
        image: &GrayImage,
        prior_camera_from_target: Option<&Isometry3<f64>>,
    ) -> Result<TargetObservation, FiducialError> {
        let camera = &self.config.camera;
        camera.check_image_size(image.width(), image.height())?;
        if let Some(prior) = prior_camera_from_target {
            let finite = prior
                .translation
                .vector
                .iter()
                .chain(prior.rotation.coords.iter())
                .all(|v| v.is_finite());
            if !finite {
                return Err(FiducialError::BadValue {
                    field: "prior_camera_from_target",
                    value: f64::NAN,
                    reason: "pose not finite",
                });
            }
        }
        let detections = self.detector.detect(image)?;
        let layout = &self.config.layout;
        let mut tags = Vec::with_capacity(detections.len());
        for detection in &detections {
            let pose = match layout.placement(detection.id) {
                Some(placement) => {
                    let prior = match prior_camera_from_target {
                        Some(p) => Some(p * placement.target_from_tag()?),
                        None => None,
                    };
                    estimate_tag_pose(
                        camera,
                        &detection.corners_px,
                        placement.size_m,
                        prior.as_ref(),
                        &self.config.pose,
                    )
                    .ok()
                }
                None => None,
            };
            tags.push(ObservedTag {
                detection: detection.clone(),
                pose,
            });
        }
        let target = estimate_target_pose(
            camera,
            layout,
            &detections,
            prior_camera_from_target,
            &self.config.pose,
        )?;
        Ok(TargetObservation { tags, target })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Exposure, RenderOptions, facing_camera, render_target};

    #[test]
    fn render_then_detect_is_two_calls_and_a_nan_prior_is_an_error() {
        let camera = CameraIntrinsics::new(457.0, 462.0, 319.5, 239.5, 640, 480).unwrap();
        let layout = TargetLayout::cube(0.2, 0.16, [0, 1, 2, 3, 4, 5]).unwrap();
        let truth = facing_camera(&nalgebra::Vector3::new(0.0, 0.05, 0.9), 0.7, 2.0, 0.4);
        let image = render_target(
            &camera,
            &layout,
            &Exposure::still(truth),
            &RenderOptions::default(),
        )
        .unwrap();
        let mut detector = TargetDetector::new(TargetDetectorConfig {
            camera,
            layout,
            detector: DetectorConfig::default(),
            pose: PoseConfig::default(),
        })
        .unwrap();
        let seen = detector.detect(&image, Some(&truth)).unwrap();
        let target = seen.target.expect("target found");
        assert!(
            (target.camera_from_target.translation.vector - truth.translation.vector).norm()
                < 0.005
        );
        assert!(seen.tags.iter().all(|t| t.pose.is_some()));
        let nan = Isometry3::translation(f64::NAN, 0.0, 1.0);
        assert!(detector.detect(&image, Some(&nan)).is_err());
        let small = GrayImage::filled(320, 240, 0).unwrap();
        assert!(detector.detect(&small, None).is_err());
    }
}
