//! Small geometric primitives shared by the collision model, the map's robot filter and
//! the simulator.

use nalgebra::{Point3, Vector3};

/// A capsule: every point within `radius_m` of the segment from `a` to `b`.
/// The frame is the caller's (a link frame in the model, the world frame once posed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    pub a: Point3<f64>,
    pub b: Point3<f64>,
    pub radius_m: f64,
}

impl Capsule {
    /// The point on the capsule's segment closest to `point`.
    pub fn closest_on_segment(&self, point: &Point3<f64>) -> Point3<f64> {
        let ab: Vector3<f64> = self.b - self.a;
        let len2 = ab.norm_squared();
        if len2 <= f64::EPSILON {
            return self.a;
        }
        let t = ((point - self.a).dot(&ab) / len2).clamp(0.0, 1.0);
        self.a + ab * t
    }

    /// Signed distance from `point` to the capsule's surface (negative inside).
    pub fn distance_to_point(&self, point: &Point3<f64>) -> f64 {
        (point - self.closest_on_segment(point)).norm() - self.radius_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_point_is_signed() {
        let c = Capsule {
            a: Point3::new(0.0, 0.0, 0.0),
            b: Point3::new(0.0, 0.0, 1.0),
            radius_m: 0.1,
        };
        assert!((c.distance_to_point(&Point3::new(0.5, 0.0, 0.5)) - 0.4).abs() < 1e-12);
        assert!((c.distance_to_point(&Point3::new(0.0, 0.0, 0.5)) + 0.1).abs() < 1e-12);
        assert!((c.distance_to_point(&Point3::new(0.0, 0.0, 1.5)) - 0.4).abs() < 1e-12);
    }
}
