//! A target carrying several tags (the cube: one per face), its layout from configuration,
//! and the fusion of all seen tags into one target pose.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::detect::TagDetection;
use crate::pose::{PoseConfig, estimate_tag_pose, refine_pose, rms_error_px, tag_corners_in_tag};
use crate::{CameraIntrinsics, FiducialError, TagFamily};

/// Where the tags sit on a target. Loaded from configuration; check it with
/// [`TargetLayout::validate`] (the constructors here do).
///
/// ```toml
/// family = "tag36h11"
/// [[tags]]
/// id = 0
/// size_m = 0.064
/// centre_m = [0.04, 0.0, 0.0]   # the tag's centre in the target frame
/// normal = [1.0, 0.0, 0.0]      # out of the tag's printed face (the tag frame's z)
/// up = [0.0, 0.0, 1.0]          # the upright tag's up (the tag frame's y)
/// panel_m = 0.08                # optional: the white square it is printed on
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetLayout {
    /// The family of every tag on the target (default `tag36h11`).
    #[serde(default)]
    pub family: TagFamily,
    pub tags: Vec<TagPlacement>,
}

/// One tag on the target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagPlacement {
    pub id: u32,
    /// The edge of the tag's black border, in metres (AprilTag's tag size).
    pub size_m: f64,
    /// The tag's centre in the target frame.
    pub centre_m: [f64; 3],
    /// Out of the printed face: the tag frame's z axis, in the target frame.
    pub normal: [f64; 3],
    /// The upright tag's up: the tag frame's y axis (made orthogonal to `normal`).
    pub up: [f64; 3],
    /// The side of the white square the tag is printed on, centred on it; at least the
    /// tag with its quiet zone (`size_m * 10 / 8` for 36h11), which is the default.
    /// Only the renderer uses it.
    #[serde(default)]
    pub panel_m: Option<f64>,
}

impl TagPlacement {
    /// The tag's pose in the target frame: x right, y up (as printed), z out of the face.
    pub fn target_from_tag(&self) -> Result<Isometry3<f64>, FiducialError> {
        let z = unit(self.normal, "normal")?;
        let up = Vector3::from(self.up);
        let y = up - z * up.dot(&z);
        let y_norm = y.norm();
        if y_norm.is_nan() || y_norm <= 1e-6 * up.norm().max(1e-300) || !y_norm.is_finite() {
            return Err(FiducialError::BadLayout {
                reason: format!(
                    "tag {}: `up` is zero, not finite or along `normal`",
                    self.id
                ),
            });
        }
        let y = y / y_norm;
        let x = y.cross(&z);
        let rotation = Rotation3::from_basis_unchecked(&[x, y, z]);
        let centre = Vector3::from(self.centre_m);
        if !centre.iter().all(|c| c.is_finite()) {
            return Err(FiducialError::BadLayout {
                reason: format!("tag {}: centre_m is not finite", self.id),
            });
        }
        Ok(Isometry3::from_parts(
            Translation3::from(centre),
            UnitQuaternion::from_rotation_matrix(&rotation),
        ))
    }

    /// The printed panel's side, the default applied.
    pub fn panel_side_m(&self, family: TagFamily) -> f64 {
        let quiet =
            self.size_m * f64::from(family.total_cells()) / f64::from(family.border_cells());
        self.panel_m.unwrap_or(quiet).max(quiet)
    }
}

fn unit(v: [f64; 3], what: &str) -> Result<Vector3<f64>, FiducialError> {
    let v = Vector3::from(v);
    let n = v.norm();
    if !(n.is_finite() && n > 1e-12) {
        return Err(FiducialError::BadLayout {
            reason: format!("`{what}` must be a finite, non-zero vector"),
        });
    }
    Ok(v / n)
}

/// The cube faces' outward normals and tag ups, in the order +x, −x, +y, −y, +z, −z.
const CUBE_FACES: [([f64; 3], [f64; 3]); 6] = [
    ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
    ([-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
    ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
    ([0.0, -1.0, 0.0], [0.0, 0.0, 1.0]),
    ([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
    ([0.0, 0.0, -1.0], [0.0, 1.0, 0.0]),
];

impl TargetLayout {
    /// A cube of side `edge_m` centred on the target frame's origin, one tag of
    /// `tag_size_m` centred on each face, faces in the order +x, −x, +y, −y, +z, −z with
    /// `ids` in that order. The side faces' tags stand upright (+z up); the top and bottom
    /// tags have +y up. Each tag is printed on the whole face.
    pub fn cube(edge_m: f64, tag_size_m: f64, ids: [u32; 6]) -> Result<Self, FiducialError> {
        let half = 0.5 * edge_m;
        let layout = Self {
            family: TagFamily::Tag36h11,
            tags: CUBE_FACES
                .iter()
                .zip(ids)
                .map(|((normal, up), id)| TagPlacement {
                    id,
                    size_m: tag_size_m,
                    centre_m: [normal[0] * half, normal[1] * half, normal[2] * half],
                    normal: *normal,
                    up: *up,
                    panel_m: Some(edge_m),
                })
                .collect(),
        };
        layout.validate()?;
        Ok(layout)
    }

    /// One tag at the target frame's origin, facing +z, upright along +y.
    pub fn single(family: TagFamily, id: u32, size_m: f64) -> Result<Self, FiducialError> {
        let layout = Self {
            family,
            tags: vec![TagPlacement {
                id,
                size_m,
                centre_m: [0.0; 3],
                normal: [0.0, 0.0, 1.0],
                up: [0.0, 1.0, 0.0],
                panel_m: None,
            }],
        };
        layout.validate()?;
        Ok(layout)
    }

    /// Checks the layout: at least one tag, ids known and distinct, sizes positive and
    /// finite, directions usable.
    pub fn validate(&self) -> Result<(), FiducialError> {
        if self.tags.is_empty() {
            return Err(FiducialError::BadLayout {
                reason: "no tags".to_owned(),
            });
        }
        for (i, tag) in self.tags.iter().enumerate() {
            self.family.code(tag.id)?;
            if self.tags[..i].iter().any(|other| other.id == tag.id) {
                return Err(FiducialError::BadLayout {
                    reason: format!("tag id {} appears twice", tag.id),
                });
            }
            if !(tag.size_m.is_finite() && tag.size_m > 0.0 && tag.size_m < 100.0) {
                return Err(FiducialError::BadLayout {
                    reason: format!("tag {}: size_m {} is not in (0, 100) m", tag.id, tag.size_m),
                });
            }
            if let Some(panel) = tag.panel_m
                && !(panel.is_finite() && panel > 0.0)
            {
                return Err(FiducialError::BadLayout {
                    reason: format!("tag {}: panel_m {panel} is not positive", tag.id),
                });
            }
            tag.target_from_tag()?;
        }
        Ok(())
    }

    /// The placement of a tag id, if the target carries it.
    pub fn placement(&self, id: u32) -> Option<&TagPlacement> {
        self.tags.iter().find(|tag| tag.id == id)
    }
}

/// The fused pose of the target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetPose {
    pub camera_from_target: Isometry3<f64>,
    /// Root-mean-square reprojection error over every corner used, in pixels.
    pub reprojection_error_px: f64,
    /// The largest single corner's reprojection error, in pixels.
    pub max_corner_error_px: f64,
    /// The tag ids whose corners were used.
    pub tag_ids: Vec<u32>,
    /// Only one tag was used and its two pose solutions fit about equally well.
    pub ambiguous: bool,
}

/// Fuses every detection of a tag on the target into one target pose: candidate poses from
/// each tag's two planar solutions, then least squares over all corners of all tags. A tag
/// whose corners do not fit the others (worse than `config.max_tag_error_px`) is dropped.
/// `Ok(None)` when no detection belongs to the layout.
pub fn estimate_target_pose(
    camera: &CameraIntrinsics,
    layout: &TargetLayout,
    detections: &[TagDetection],
    prior_camera_from_target: Option<&Isometry3<f64>>,
    config: &PoseConfig,
) -> Result<Option<TargetPose>, FiducialError> {
    camera.validate()?;
    config.validate()?;
    layout.validate()?;
    struct Seen {
        id: u32,
        target_from_tag: Isometry3<f64>,
        corners_in_target: [Point3<f64>; 4],
        corners_px: [Vector2<f64>; 4],
        size_m: f64,
    }
    let mut seen = Vec::new();
    for detection in detections {
        if detection.family != layout.family {
            continue;
        }
        let Some(placement) = layout.placement(detection.id) else {
            continue;
        };
        if seen.iter().any(|s: &Seen| s.id == detection.id) {
            // The same id twice in one image: something else carries it. Use neither.
            seen.retain(|s| s.id != detection.id);
            continue;
        }
        let target_from_tag = placement.target_from_tag()?;
        let corners_in_tag = tag_corners_in_tag(placement.size_m);
        seen.push(Seen {
            id: detection.id,
            target_from_tag,
            corners_in_target: corners_in_tag.map(|c| target_from_tag * c),
            corners_px: detection.corners_px.map(Vector2::from),
            size_m: placement.size_m,
        });
    }
    let mut ambiguous = false;
    loop {
        if seen.is_empty() {
            return Ok(None);
        }
        let points: Vec<Point3<f64>> = seen.iter().flat_map(|s| s.corners_in_target).collect();
        let pixels: Vec<Vector2<f64>> = seen.iter().flat_map(|s| s.corners_px).collect();
        // Candidates: both planar solutions of every tag, expressed for the target.
        let mut candidates = Vec::new();
        for s in &seen {
            let corners: [[f64; 2]; 4] = s.corners_px.map(|c| [c.x, c.y]);
            let Ok(tag_pose) = estimate_tag_pose(camera, &corners, s.size_m, None, config) else {
                continue;
            };
            let tag_from_target = s.target_from_tag.inverse();
            if seen.len() == 1 {
                ambiguous = tag_pose.ambiguous;
            }
            candidates.push(tag_pose.camera_from_tag * tag_from_target);
            if let Some(alt) = &tag_pose.alternative {
                candidates.push(alt.camera_from_tag * tag_from_target);
            }
        }
        if candidates.is_empty() {
            return Ok(None);
        }
        // Score every candidate on all corners; refine the best few.
        let mut scored: Vec<(f64, Isometry3<f64>)> = candidates
            .into_iter()
            .map(|pose| (rms_error_px(camera, &points, &pixels, &pose), pose))
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut refined: Vec<(f64, Isometry3<f64>)> = scored
            .iter()
            .take(4)
            .filter_map(|(_, pose)| {
                refine_pose(camera, &points, &pixels, pose, config.max_iterations)
                    .ok()
                    .map(|(p, e)| (e, p))
            })
            .collect();
        refined.sort_by(|a, b| a.0.total_cmp(&b.0));
        let Some(&(best_error, best_pose)) = refined.first() else {
            return Ok(None);
        };
        let mut chosen = (best_error, best_pose);
        if seen.len() == 1
            && let (Some(prior), Some(second)) = (prior_camera_from_target, refined.get(1))
        {
            let distinct = second.1.rotation.angle_to(&best_pose.rotation) > 1e-3;
            if distinct
                && second.0 <= config.ambiguity_ratio * best_error.max(config.ambiguity_floor_px)
                && second.1.rotation.angle_to(&prior.rotation)
                    < best_pose.rotation.angle_to(&prior.rotation)
            {
                chosen = (second.0, second.1);
            }
        }
        // Per-tag fit: drop the worst tag if it does not agree with the rest.
        let per_tag: Vec<f64> = seen
            .iter()
            .map(|s| rms_error_px(camera, &s.corners_in_target, &s.corners_px, &chosen.1))
            .collect();
        let (worst, worst_error) = per_tag
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        if seen.len() > 1 && worst_error > config.max_tag_error_px {
            seen.remove(worst);
            continue;
        }
        let max_corner_error_px = points
            .iter()
            .zip(&pixels)
            .map(|(p, px)| {
                camera
                    .project(&(chosen.1 * p))
                    .map_or(f64::INFINITY, |q| (q - px).norm())
            })
            .fold(0.0, f64::max);
        if !chosen.0.is_finite() || !max_corner_error_px.is_finite() {
            return Ok(None);
        }
        return Ok(Some(TargetPose {
            camera_from_target: chosen.1,
            reprojection_error_px: chosen.0,
            max_corner_error_px,
            tag_ids: seen.iter().map(|s| s.id).collect(),
            ambiguous: seen.len() == 1 && ambiguous,
        }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_layout_puts_each_tag_on_its_face_facing_out() {
        let layout = TargetLayout::cube(0.2, 0.16, [0, 1, 2, 3, 4, 5]).unwrap();
        for tag in &layout.tags {
            let target_from_tag = tag.target_from_tag().unwrap();
            let normal = target_from_tag.rotation * Vector3::z();
            let centre = target_from_tag.translation.vector;
            assert!((centre.norm() - 0.1).abs() < 1e-12);
            assert!((normal - centre / 0.1).norm() < 1e-12);
        }
    }

    #[test]
    fn layout_config_rejects_unknown_keys_and_bad_values() {
        let text = r#"
            family = "tag36h11"
            [[tags]]
            id = 3
            size_m = 0.1
            centre_m = [0.0, 0.0, 0.05]
            normal = [0.0, 0.0, 1.0]
            up = [0.0, 1.0, 0.0]
        "#;
        let layout: TargetLayout = toml::from_str(text).unwrap();
        layout.validate().unwrap();
        assert!(
            toml::from_str::<TargetLayout>(&text.replace("id = 3", "id = 3\ncolour = 1")).is_err()
        );
        let mut bad = layout.clone();
        bad.tags[0].up = [0.0, 0.0, 2.0];
        assert!(bad.validate().is_err());
        let mut bad = layout.clone();
        bad.tags[0].size_m = f64::NAN;
        assert!(bad.validate().is_err());
        let mut bad = layout.clone();
        bad.tags[0].id = 600;
        assert!(bad.validate().is_err());
        let mut bad = layout;
        bad.tags.push(bad.tags[0].clone());
        assert!(bad.validate().is_err());
    }
}
