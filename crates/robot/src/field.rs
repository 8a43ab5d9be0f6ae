//! The distance-field interface that collision checks query.
//!
//! The perception map's signed distance field implements it, and so does the simulator's
//! ground truth. The IK and the planner's objective terms only see this trait.

use nalgebra::{Point3, Vector3};

/// A signed distance to the nearest obstacle, in metres: positive outside every obstacle,
/// negative inside one (the penetration depth).
///
/// Implementations never return NaN. Beyond the field's range they return a finite value of
/// at least [`DistanceField::max_range_m`], with a zero gradient.
pub trait DistanceField: Sync {
    /// Signed distance from `point_in_world` to the nearest obstacle.
    fn distance_m(&self, point_in_world: &Point3<f64>) -> f64;

    /// Signed distance and its gradient with respect to the point (unit length where the
    /// field is smooth, zero where it is flat or out of range).
    fn distance_and_gradient(&self, point_in_world: &Point3<f64>) -> (f64, Vector3<f64>);

    /// The distance up to which the field is exact; past it, values are only a lower bound.
    fn max_range_m(&self) -> f64;
}

/// An empty world: every point is `max_range_m` away from any obstacle.
#[derive(Debug, Clone, Copy)]
pub struct NoObstacles {
    pub max_range_m: f64,
}

impl Default for NoObstacles {
    fn default() -> Self {
        Self { max_range_m: 10.0 }
    }
}

impl DistanceField for NoObstacles {
    fn distance_m(&self, _point_in_world: &Point3<f64>) -> f64 {
        self.max_range_m
    }

    fn distance_and_gradient(&self, _point_in_world: &Point3<f64>) -> (f64, Vector3<f64>) {
        (self.max_range_m, Vector3::zeros())
    }

    fn max_range_m(&self) -> f64 {
        self.max_range_m
    }
}
