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
