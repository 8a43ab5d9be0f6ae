//! The obstacles' motion, from the distance field itself: a field predicted ahead in time.
//!
//! Where an obstacle moves rigidly at velocity v, its signed distance field obeys the
//! level-set relation ∂φ/∂t = −v·∇φ; two fields `age` apart give ∂φ/∂t at every point
//! without segmenting or tracking the obstacles, and φ + τ·∂φ/∂t is the field τ ahead.
//! With `prediction_horizon_s` above 0, F_occl reads it, so that the view is kept clear of
//! where a person will be rather than where the last frames put them (not in the paper,
//! whose terms read the current map). F_col and the IK keep the current field: clearances
//! are checked against what is there now.

use nalgebra::{Point3, Vector3};
use sightline_robot::DistanceField;

/// `now` extrapolated `gain = τ / age` of its change since `before`.
pub struct PredictedField<'a> {
    pub now: &'a dyn DistanceField,
    pub before: &'a dyn DistanceField,
    pub gain: f64,
}

impl DistanceField for PredictedField<'_> {
    fn distance_m(&self, p: &Point3<f64>) -> f64 {
        self.distance_and_gradient(p).0
    }

    fn distance_and_gradient(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let (d1, g1) = self.now.distance_and_gradient(p);
        let (d0, g0) = self.before.distance_and_gradient(p);
        let max = self.now.max_range_m();
        let d = d1 + self.gain * (d1 - d0);
        if !d.is_finite() {
            return (d1, g1);
        }
        if d >= max {
            return (max, Vector3::zeros());
        }
        (d, g1 + (g1 - g0) * self.gain)
    }

    fn max_range_m(&self) -> f64 {
        self.now.max_range_m()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sightline_ik::analytic::Sphere;

    /// A sphere moving at 1 m/s along x, seen 0.1 s apart, predicted 0.2 s ahead: the
    /// predicted field is the sphere's field 0.2 m further on, near its surface.
    #[test]
    fn a_moving_sphere_is_predicted_where_it_will_be() {
        let before = Sphere {
            center: Point3::new(-0.1, 0.0, 0.0),
            radius_m: 0.3,
        };
        let now = Sphere {
            center: Point3::new(0.0, 0.0, 0.0),
            radius_m: 0.3,
        };
        let later = Sphere {
            center: Point3::new(0.2, 0.0, 0.0),
            radius_m: 0.3,
        };
        let predicted = PredictedField {
            now: &now,
            before: &before,
            gain: 0.2 / 0.1,
        };
        for p in [
            Point3::new(0.6, 0.0, 0.0),
            Point3::new(-0.5, 0.0, 0.0),
            Point3::new(0.4, 0.1, 0.0),
        ] {
            let (d, _) = predicted.distance_and_gradient(&p);
            let truth = later.distance_m(&p);
            assert!(
                (d - truth).abs() < 0.02,
                "at {p}: predicted {d}, truth {truth}"
            );
        }
        // A still obstacle is predicted where it is.
        let still = PredictedField {
            now: &now,
            before: &now,
            gain: 5.0,
        };
        let p = Point3::new(0.7, 0.2, 0.1);
        assert_eq!(still.distance_m(&p), now.distance_m(&p));
    }
}
