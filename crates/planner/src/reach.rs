//! The reachability score V(x_ee) that F_reach reads, as a trait.
//!
//! The reachability map (crates/reach) implements it; tests use analytic ones. The
//! planner only needs the score of a camera pose and, ideally, its gradient.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use crate::pose::PoseGradient;

/// Step of the default central-difference gradient: translation, metres.
pub const FINITE_DIFFERENCE_STEP_M: f64 = 1e-3;
/// Step of the default central-difference gradient: rotation, radians.
pub const FINITE_DIFFERENCE_STEP_RAD: f64 = 1e-3;

/// How reachable a camera pose is: a score in [0, 1], the share of successful IK
/// attempts around that pose (Section IV-B-4), interpolated to be continuous.
pub trait ReachabilityScore: Sync {
    /// V(x_ee) for the camera pose `world_from_camera`. Never NaN.
    fn score(&self, world_from_camera: &Isometry3<f64>) -> f64;

    /// V(x_ee) and its gradient (see [`PoseGradient`] for the convention).
    ///
    /// The default takes central differences of [`ReachabilityScore::score`] (12 calls);
    /// implementations with an analytic gradient should override it.
    fn score_and_gradient(&self, world_from_camera: &Isometry3<f64>) -> (f64, PoseGradient) {
        let value = self.score(world_from_camera);
        let mut gradient = PoseGradient::zeros();
        for axis in 0..3 {
            let mut step = Vector3::zeros();
            step[axis] = FINITE_DIFFERENCE_STEP_M;
            let mut plus = *world_from_camera;
            plus.translation.vector += step;
            let mut minus = *world_from_camera;
            minus.translation.vector -= step;
            gradient.position[axis] =
                (self.score(&plus) - self.score(&minus)) / (2.0 * FINITE_DIFFERENCE_STEP_M);

            let mut rotation = Vector3::zeros();
            rotation[axis] = FINITE_DIFFERENCE_STEP_RAD;
            let mut plus = *world_from_camera;
            plus.rotation = UnitQuaternion::from_scaled_axis(rotation) * plus.rotation;
            let mut minus = *world_from_camera;
            minus.rotation = UnitQuaternion::from_scaled_axis(-rotation) * minus.rotation;
            gradient.rotation_in_world[axis] =
                (self.score(&plus) - self.score(&minus)) / (2.0 * FINITE_DIFFERENCE_STEP_RAD);
        }
        (value, gradient)
    }
}

/// The reachability map (crates/reach) as F_reach's score: `V(p)` (the paper's) or
/// `V(p, R)`, as the map's [`sightline_reach::ReachQueryConfig`] chose when it was placed,
/// with the map's analytic gradient. Both crates use the same conventions (world frame;
/// rotation per radian of a left-applied world-frame rotation vector), so the gradient
/// passes through unchanged.
impl ReachabilityScore for sightline_reach::PlacedMap {
    fn score(&self, world_from_camera: &Isometry3<f64>) -> f64 {
        sightline_reach::PlacedMap::score(self, world_from_camera)
    }

    fn score_and_gradient(&self, world_from_camera: &Isometry3<f64>) -> (f64, PoseGradient) {
        let g = sightline_reach::PlacedMap::score_and_gradient(self, world_from_camera);
        (
            g.value,
            PoseGradient {
                position: g.position,
                rotation_in_world: g.rotation,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use nalgebra::{Translation3, UnitQuaternion};
    use sightline_reach::test_support::synthetic_map;
    use sightline_reach::{PlacedMap, ReachMode, ReachQueryConfig};

    use super::*;

    fn placed(mode: ReachMode) -> PlacedMap {
        PlacedMap::new(
            Arc::new(synthetic_map(0.1, 64, 5)),
            Isometry3::from_parts(
                Translation3::new(-1.0, 0.5, 0.8),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
            ),
            &ReachQueryConfig {
                mode,
                kernel_radius_rad: None,
            },
        )
    }

    /// The adapter answers what the map answers, and its analytic gradient agrees with
    /// the trait's central differences, in both modes.
    #[test]
    fn the_placed_map_scores_camera_poses_with_its_own_gradient() {
        for mode in [ReachMode::Position, ReachMode::Pose] {
            let map = placed(mode);
            let mut checked = 0;
            for i in 0..40 {
                let t = f64::from(i) * 0.37;
                let pose = Isometry3::from_parts(
                    Translation3::new(
                        -1.0 + 0.5 * t.sin(),
                        0.5 + 0.5 * (1.3 * t).cos(),
                        1.2 + 0.3 * (0.7 * t).sin(),
                    ),
                    UnitQuaternion::from_euler_angles(t, 0.5 * t, -t),
                );
                let score: &dyn ReachabilityScore = &map;
                let (v, g) = score.score_and_gradient(&pose);
                assert_eq!(v, PlacedMap::score(&map, &pose));
                assert!((0.0..=1.0).contains(&v));
                // Finite differences straddle cell boundaries where V(p)'s gradient
                // jumps; compare where the score is smooth enough to tell.
                let fd = {
                    struct Fd<'a>(&'a PlacedMap);
                    impl ReachabilityScore for Fd<'_> {
                        fn score(&self, p: &Isometry3<f64>) -> f64 {
                            PlacedMap::score(self.0, p)
                        }
                    }
                    Fd(&map).score_and_gradient(&pose).1
                };
                let scale = 1.0 + fd.position.norm() + fd.rotation_in_world.norm();
                let close = (g.position - fd.position).norm() < 0.05 * scale
                    && (g.rotation_in_world - fd.rotation_in_world).norm() < 0.05 * scale;
                if close {
                    checked += 1;
                }
            }
            assert!(
                checked >= 30,
                "{mode:?}: only {checked} of 40 gradients agree"
            );
        }
    }
}
