//! A tag's pose from its four corners: the two solutions of the planar pose problem
//! (IPPE, Collins and Bartoli 2014), each refined by Levenberg–Marquardt on the
//! reprojection error, and a choice between them.

use nalgebra::{
    Isometry3, Matrix2, Matrix3, Matrix6, Point3, Rotation3, SMatrix, SVector, Translation3,
    UnitQuaternion, Vector2, Vector3, Vector6,
};
use serde::{Deserialize, Serialize};

use crate::{CameraIntrinsics, FiducialError};

/// How poses are chosen and refined.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseConfig {
    /// The two planar solutions count as ambiguous when the worse one's reprojection error
    /// is at most this many times the better one's (default 2.0). Only then does a prior
    /// pick between them.
    pub ambiguity_ratio: f64,
    /// The better error is taken as at least this, in pixels, in that ratio, so that two
    /// near-perfect fits count as ambiguous (default 0.3 px).
    pub ambiguity_floor_px: f64,
    /// Levenberg–Marquardt iterations at most (default 30).
    pub max_iterations: u32,
    /// In fusion, a tag whose corners reproject worse than this (RMS, pixels) under the
    /// fused pose is dropped (default 3.0 px).
    pub max_tag_error_px: f64,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            ambiguity_ratio: 2.0,
            ambiguity_floor_px: 0.3,
            max_iterations: 30,
            max_tag_error_px: 3.0,
        }
    }
}

impl PoseConfig {
    pub fn validate(&self) -> Result<(), FiducialError> {
        let bad = |field, value: f64, reason| FiducialError::BadValue {
            field,
            value,
            reason,
        };
        if !(self.ambiguity_ratio.is_finite() && self.ambiguity_ratio >= 1.0) {
            return Err(bad(
                "ambiguity_ratio",
                self.ambiguity_ratio,
                "must be at least 1",
            ));
        }
        if !(self.ambiguity_floor_px.is_finite() && self.ambiguity_floor_px >= 0.0) {
            return Err(bad(
                "ambiguity_floor_px",
                self.ambiguity_floor_px,
                "must be >= 0",
            ));
        }
        if !(self.max_tag_error_px.is_finite() && self.max_tag_error_px > 0.0) {
            return Err(bad(
                "max_tag_error_px",
                self.max_tag_error_px,
                "must be > 0",
            ));
        }
        if self.max_iterations == 0 || self.max_iterations > 1000 {
            return Err(bad(
                "max_iterations",
                f64::from(self.max_iterations),
                "must be 1 to 1000",
            ));
        }
        Ok(())
    }
}

/// One pose solution and how well it fits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseSolution {
    pub camera_from_tag: Isometry3<f64>,
    /// Root-mean-square distance between the detected and reprojected corners, in pixels.
    pub reprojection_error_px: f64,
}

/// A tag's estimated pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TagPose {
    /// The tag frame (origin at its centre, x right, y up as printed, z out of the face).
    pub camera_from_tag: Isometry3<f64>,
    /// RMS corner reprojection error of the chosen solution, in pixels.
    pub reprojection_error_px: f64,
    /// The other planar solution, when it is distinct and the tag faces the camera in it.
    pub alternative: Option<PoseSolution>,
    /// The two solutions fit about equally well (see [`PoseConfig::ambiguity_ratio`]).
    pub ambiguous: bool,
    /// The prior chose the solution (it was ambiguous and the prior was closer to it).
    pub chosen_by_prior: bool,
}

/// The tag's corners in its own frame, in the order of [`crate::TagDetection::corners_px`]:
/// top-left, top-right, bottom-right, bottom-left of the upright tag's black border.
pub fn tag_corners_in_tag(size_m: f64) -> [Point3<f64>; 4] {
    let h = 0.5 * size_m;
    [
        Point3::new(-h, h, 0.0),
        Point3::new(h, h, 0.0),
        Point3::new(h, -h, 0.0),
        Point3::new(-h, -h, 0.0),
    ]
}

/// Estimates a tag's pose from its corners (in [`tag_corners_in_tag`] order), the camera and
/// the tag's size. Of the two planar solutions the one with the lower reprojection error is
/// chosen, unless they are ambiguous and `prior_camera_from_tag` is nearer the other.
pub fn estimate_tag_pose(
    camera: &CameraIntrinsics,
    corners_px: &[[f64; 2]; 4],
    size_m: f64,
    prior_camera_from_tag: Option<&Isometry3<f64>>,
    config: &PoseConfig,
) -> Result<TagPose, FiducialError> {
    camera.validate()?;
    config.validate()?;
    if !(size_m.is_finite() && size_m > 0.0) {
        return Err(FiducialError::BadValue {
            field: "size_m",
            value: size_m,
            reason: "tag size must be positive and finite",
        });
    }
    for corner in corners_px.iter().flatten() {
        if !corner.is_finite() {
            return Err(FiducialError::BadValue {
                field: "corners_px",
                value: *corner,
                reason: "corner not finite",
            });
        }
    }
    if let Some(prior) = prior_camera_from_tag {
        check_pose_finite(prior, "prior_camera_from_tag")?;
    }
    let model = tag_corners_in_tag(size_m);
    let pixels = corners_px.map(Vector2::from);
    let mut solutions: Vec<PoseSolution> = ippe(camera, &model, &pixels)?
        .into_iter()
        .filter_map(|initial| {
            refine_pose(camera, &model, &pixels, &initial, config.max_iterations).ok()
        })
        .filter(|(pose, _)| faces_camera(pose))
        .map(|(camera_from_tag, reprojection_error_px)| PoseSolution {
            camera_from_tag,
            reprojection_error_px,
        })
        .collect();
    solutions.sort_by(|a, b| a.reprojection_error_px.total_cmp(&b.reprojection_error_px));
    if solutions.len() == 2
        && solutions[0]
            .camera_from_tag
            .rotation
            .angle_to(&solutions[1].camera_from_tag.rotation)
            < 1e-4
    {
        solutions.pop();
    }
    let Some(&best) = solutions.first() else {
        return Err(FiducialError::NoPose {
            reason: "no solution has the tag in front of the camera facing it",
        });
    };
    let alternative = solutions.get(1).copied();
    let ambiguous = alternative.is_some_and(|alt| {
        alt.reprojection_error_px
            <= config.ambiguity_ratio * best.reprojection_error_px.max(config.ambiguity_floor_px)
    });
    let (chosen, other, chosen_by_prior) = match (prior_camera_from_tag, alternative) {
        (Some(prior), Some(alt))
            if ambiguous
                && alt.camera_from_tag.rotation.angle_to(&prior.rotation)
                    < best.camera_from_tag.rotation.angle_to(&prior.rotation) =>
        {
            (alt, Some(best), true)
        }
        _ => (best, alternative, false),
    };
    Ok(TagPose {
        camera_from_tag: chosen.camera_from_tag,
        reprojection_error_px: chosen.reprojection_error_px,
        alternative: other,
        ambiguous,
        chosen_by_prior,
    })
}

/// A pose for an object at `position_in_camera` whose z axis points back at the camera,
/// then tilted `off_axis_rad` away from the line of sight (about an axis across it at
/// `tilt_direction_rad` around the line of sight), and turned `in_plane_rad` about its own
/// z axis. Zero angles give an upright tag squarely facing the camera. For tests, benches
/// and simulations that place tags by viewing angle.
pub fn facing_camera(
    position_in_camera: &Vector3<f64>,
    off_axis_rad: f64,
    tilt_direction_rad: f64,
    in_plane_rad: f64,
) -> Isometry3<f64> {
    let line_of_sight = position_in_camera
        .try_normalize(1e-12)
        .unwrap_or_else(Vector3::z);
    // Upright and facing: z back along the line of sight, y as close to camera "up" (-y).
    let z = -line_of_sight;
    let up = -Vector3::y();
    let y = (up - z * up.dot(&z))
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::x);
    let x = y.cross(&z);
    let facing = UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]));
    let across = (x * tilt_direction_rad.cos() + y * tilt_direction_rad.sin()).normalize();
    let tilt =
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_unchecked(across), off_axis_rad);
    let spin = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), in_plane_rad);
    Isometry3::from_parts(
        Translation3::from(*position_in_camera),
        tilt * facing * spin,
    )
}

fn check_pose_finite(pose: &Isometry3<f64>, field: &'static str) -> Result<(), FiducialError> {
    let values = pose
        .translation
        .vector
        .iter()
        .chain(pose.rotation.coords.iter());
    for &value in values {
        if !value.is_finite() {
            return Err(FiducialError::BadValue {
                field,
                value,
                reason: "pose not finite",
            });
        }
    }
    Ok(())
}

/// The printed face is turned towards the camera (its z axis points back at the camera).
fn faces_camera(camera_from_tag: &Isometry3<f64>) -> bool {
    let normal = camera_from_tag.rotation * Vector3::z();
    let t = camera_from_tag.translation.vector;
    t.z > 0.0 && normal.dot(&t) < 0.0
}

/// The two IPPE solutions for a planar square centred on the origin of its `z = 0` plane.
fn ippe(
    camera: &CameraIntrinsics,
    model: &[Point3<f64>; 4],
    pixels: &[Vector2<f64>; 4],
) -> Result<Vec<Isometry3<f64>>, FiducialError> {
    let degenerate = FiducialError::NoPose {
        reason: "degenerate corners (no homography)",
    };
    let normalised = pixels.map(|p| camera.normalize(&p));
    // Homography from the model plane to normalised image coordinates, h33 = 1.
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut rhs = SVector::<f64, 8>::zeros();
    for (i, (m, x)) in model.iter().zip(&normalised).enumerate() {
        let (u, v) = (m.x, m.y);
        a.set_row(
            2 * i,
            &nalgebra::RowSVector::<f64, 8>::from_row_slice(&[
                u,
                v,
                1.0,
                0.0,
                0.0,
                0.0,
                -x.x * u,
                -x.x * v,
            ]),
        );
        a.set_row(
            2 * i + 1,
            &nalgebra::RowSVector::<f64, 8>::from_row_slice(&[
                0.0,
                0.0,
                0.0,
                u,
                v,
                1.0,
                -x.y * u,
                -x.y * v,
            ]),
        );
        rhs[2 * i] = x.x;
        rhs[2 * i + 1] = x.y;
    }
    let h = a.lu().solve(&rhs).ok_or(degenerate)?;
    if !h.iter().all(|x| x.is_finite()) {
        return Err(FiducialError::NoPose {
            reason: "degenerate corners (no homography)",
        });
    }
    // The image of the model origin and the homography's Jacobian there.
    let v = Vector2::new(h[2], h[5]);
    let jacobian = Matrix2::new(
        h[0] - h[2] * h[6],
        h[1] - h[2] * h[7],
        h[3] - h[5] * h[6],
        h[4] - h[5] * h[7],
    );
    let ray = Vector3::new(v.x, v.y, 1.0).normalize();
    let rv = Rotation3::rotation_between(&Vector3::z(), &ray).unwrap_or_else(Rotation3::identity);
    let m = rv.matrix();
    let b = (Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)])
        - v * nalgebra::RowVector2::new(m[(2, 0)], m[(2, 1)]))
        / ray.z;
    let a = b.try_inverse().ok_or(FiducialError::NoPose {
        reason: "degenerate view direction",
    })? * jacobian;
    let gamma = a.singular_values().max();
    if !(gamma.is_finite() && gamma > 0.0) {
        return Err(FiducialError::NoPose {
            reason: "degenerate corners (flat homography)",
        });
    }
    let r22 = a / gamma;
    let bb = Matrix2::identity() - r22.transpose() * r22;
    let b1 = bb[(0, 0)].max(0.0).sqrt();
    let b2 = bb[(0, 1)].signum() * bb[(1, 1)].max(0.0).sqrt();
    let mut out = Vec::with_capacity(2);
    for sign in [1.0, -1.0] {
        let c1 = Vector3::new(r22[(0, 0)], r22[(1, 0)], sign * b1);
        let c2 = Vector3::new(r22[(0, 1)], r22[(1, 1)], sign * b2);
        let c3 = c1.cross(&c2);
        let local = Matrix3::from_columns(&[c1, c2, c3]);
        let rotation = UnitQuaternion::from_matrix(&(m * local));
        let translation = translation_given_rotation(&rotation, model, &normalised).ok_or(
            FiducialError::NoPose {
                reason: "degenerate corners (no translation)",
            },
        )?;
        out.push(Isometry3::from_parts(
            Translation3::from(translation),
            rotation,
        ));
    }
    Ok(out)
}

/// Least-squares translation for a known rotation, from normalised image points.
fn translation_given_rotation(
    rotation: &UnitQuaternion<f64>,
    model: &[Point3<f64>],
    normalised: &[Vector2<f64>],
) -> Option<Vector3<f64>> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (m, x) in model.iter().zip(normalised) {
        let p = rotation * m.coords;
        for (row, rhs) in [
            (Vector3::new(1.0, 0.0, -x.x), x.x * p.z - p.x),
            (Vector3::new(0.0, 1.0, -x.y), x.y * p.z - p.y),
        ] {
            ata += row * row.transpose();
            atb += row * rhs;
        }
    }
    ata.try_inverse().map(|inv| inv * atb)
}

/// Root-mean-square reprojection error in pixels; infinite if a point is behind the camera.
pub fn rms_error_px(
    camera: &CameraIntrinsics,
    points: &[Point3<f64>],
    pixels: &[Vector2<f64>],
    camera_from_object: &Isometry3<f64>,
) -> f64 {
    if points.is_empty() {
        return f64::INFINITY;
    }
    let mut sum = 0.0;
    for (p, px) in points.iter().zip(pixels) {
        match camera.project(&(camera_from_object * p)) {
            Some(q) => sum += (q - px).norm_squared(),
            None => return f64::INFINITY,
        }
    }
    (sum / points.len() as f64).sqrt()
}

/// Levenberg–Marquardt on the pixel reprojection error of `points` (object frame) against
/// `pixels`, from `initial`. Returns the refined pose and its RMS error in pixels.
pub fn refine_pose(
    camera: &CameraIntrinsics,
    points: &[Point3<f64>],
    pixels: &[Vector2<f64>],
    initial: &Isometry3<f64>,
    max_iterations: u32,
) -> Result<(Isometry3<f64>, f64), FiducialError> {
    if points.len() < 3 || points.len() != pixels.len() {
        return Err(FiducialError::NoPose {
            reason: "too few correspondences",
        });
    }
    let mut pose = *initial;
    let mut cost = rms_error_px(camera, points, pixels, &pose);
    if !cost.is_finite() {
        return Err(FiducialError::NoPose {
            reason: "initial pose puts a point behind the camera",
        });
    }
    let mut lambda = 1e-3;
    for _ in 0..max_iterations {
        let mut jtj = Matrix6::zeros();
        let mut jtr = Vector6::zeros();
        for (m, px) in points.iter().zip(pixels) {
            let p = pose * m;
            let inv_z = 1.0 / p.z;
            let (fx, fy) = (camera.fx_px, camera.fy_px);
            let r = Vector2::new(
                fx * p.x * inv_z + camera.cx_px - px.x,
                fy * p.y * inv_z + camera.cy_px - px.y,
            );
            let d_proj = SMatrix::<f64, 2, 3>::new(
                fx * inv_z,
                0.0,
                -fx * p.x * inv_z * inv_z,
                0.0,
                fy * inv_z,
                -fy * p.y * inv_z * inv_z,
            );
            let mut d_point = SMatrix::<f64, 3, 6>::zeros();
            d_point
                .fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&Matrix3::identity());
            d_point
                .fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(-p.coords.cross_matrix()));
            let j = d_proj * d_point;
            jtj += j.transpose() * j;
            jtr += j.transpose() * r;
        }
        let mut improved = false;
        for _ in 0..8 {
            let mut damped = jtj;
            for k in 0..6 {
                damped[(k, k)] += lambda * jtj[(k, k)].max(1e-9);
            }
            let Some(delta) = damped.cholesky().map(|c| c.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let step = Isometry3::new(
                Vector3::new(delta[0], delta[1], delta[2]),
                Vector3::new(delta[3], delta[4], delta[5]),
            );
            let candidate = step * pose;
            let candidate_cost = rms_error_px(camera, points, pixels, &candidate);
            if candidate_cost.is_finite() && candidate_cost <= cost {
                // Converged when the step or the gain is negligible.
                let negligible =
                    delta.norm() < 1e-10 || cost - candidate_cost < 1e-9 * cost + 1e-12;
                pose = candidate;
                cost = candidate_cost;
                lambda = (lambda * 0.1).max(1e-9);
                improved = !negligible;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    Ok((pose, cost))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> CameraIntrinsics {
        CameraIntrinsics::new(457.0, 462.0, 319.5, 239.5, 640, 480).unwrap()
    }

    fn project_corners(camera_from_tag: &Isometry3<f64>, size_m: f64) -> [[f64; 2]; 4] {
        tag_corners_in_tag(size_m).map(|c| {
            let p = camera().project(&(camera_from_tag * c)).unwrap();
            [p.x, p.y]
        })
    }

    fn looking_at(t: Vector3<f64>, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
        // A tag facing the camera (z towards it), then turned.
        let facing = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw) * facing,
        )
    }

    #[test]
    fn exact_corners_give_the_exact_pose_and_the_mirror_as_alternative() {
        let truth = looking_at(Vector3::new(0.1, -0.05, 0.8), 0.3, -0.5, 0.2);
        let corners = project_corners(&truth, 0.16);
        let pose =
            estimate_tag_pose(&camera(), &corners, 0.16, None, &PoseConfig::default()).unwrap();
        assert!(
            pose.reprojection_error_px < 1e-6,
            "{}",
            pose.reprojection_error_px
        );
        assert!((pose.camera_from_tag.translation.vector - truth.translation.vector).norm() < 1e-6);
        assert!(pose.camera_from_tag.rotation.angle_to(&truth.rotation) < 1e-6);
        let alt = pose.alternative.expect("a second solution");
        assert!(alt.reprojection_error_px > 1e-3);
    }

    #[test]
    fn a_prior_picks_between_ambiguous_solutions() {
        // Small, far and nearly frontal: the two solutions fit about equally.
        let truth = looking_at(Vector3::new(0.0, 0.0, 3.0), 0.0, 0.15, 0.0);
        let mut corners = project_corners(&truth, 0.05);
        corners[0][0] += 0.05;
        let config = PoseConfig::default();
        let free = estimate_tag_pose(&camera(), &corners, 0.05, None, &config).unwrap();
        assert!(free.ambiguous);
        let alt = free.alternative.unwrap().camera_from_tag;
        let with_prior = estimate_tag_pose(&camera(), &corners, 0.05, Some(&alt), &config).unwrap();
        assert!(with_prior.chosen_by_prior);
        assert!(with_prior.camera_from_tag.rotation.angle_to(&alt.rotation) < 1e-9);
    }

    #[test]
    fn bad_corners_are_errors_not_panics() {
        let config = PoseConfig::default();
        let mut corners =
            project_corners(&looking_at(Vector3::new(0.0, 0.0, 1.0), 0.0, 0.0, 0.0), 0.1);
        corners[2][1] = f64::NAN;
        assert!(estimate_tag_pose(&camera(), &corners, 0.1, None, &config).is_err());
        let collapsed = [[100.0, 100.0]; 4];
        assert!(estimate_tag_pose(&camera(), &collapsed, 0.1, None, &config).is_err());
        let good = project_corners(&looking_at(Vector3::new(0.0, 0.0, 1.0), 0.0, 0.0, 0.0), 0.1);
        assert!(estimate_tag_pose(&camera(), &good, -0.1, None, &config).is_err());
        // Mirrored corners: the printed face would be turned away from the camera.
        let mirrored = [good[1], good[0], good[3], good[2]];
        assert!(estimate_tag_pose(&camera(), &mirrored, 0.1, None, &config).is_err());
    }
}
