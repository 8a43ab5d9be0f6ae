//! Small geometric primitives shared by the collision model, the map's robot filter and
//! the simulator.

use nalgebra::{Isometry3, Point3, Vector3};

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

    /// The capsule moved by `to_from_here` (e.g. `world_from_link`).
    #[inline]
    pub fn transformed(&self, to_from_here: &Isometry3<f64>) -> Capsule {
        Capsule {
            a: to_from_here * self.a,
            b: to_from_here * self.b,
            radius_m: self.radius_m,
        }
    }

    /// Signed distance between the two capsules' surfaces (negative when they overlap: minus
    /// the penetration depth along the segments' closest points).
    #[inline]
    pub fn distance_to_capsule(&self, other: &Capsule) -> f64 {
        let (p, q) = closest_points_on_segments(&self.a, &self.b, &other.a, &other.b);
        (p - q).norm() - self.radius_m - other.radius_m
    }
}

/// The closest points between segments `p1 p2` and `q1 q2` (Ericson, Real-Time Collision
/// Detection, 5.1.9). Degenerate segments (points) are handled; never NaN for finite input.
pub fn closest_points_on_segments(
    p1: &Point3<f64>,
    p2: &Point3<f64>,
    q1: &Point3<f64>,
    q2: &Point3<f64>,
) -> (Point3<f64>, Point3<f64>) {
    let d1 = p2 - p1;
    let d2 = q2 - q1;
    let r = p1 - q1;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    let eps = f64::EPSILON;
    let (s, t) = if a <= eps && e <= eps {
        (0.0, 0.0)
    } else if a <= eps {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= eps {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let mut s = if denom > eps * a * e {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    (p1 + d1 * s, q1 + d2 * t)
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

    #[test]
    fn segment_distance_is_never_above_a_dense_sampling_and_close_to_it() {
        let mut seed = 17u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..30 {
            let mut p = || Point3::new(next(), next(), next());
            let (p1, p2, q1, q2) = (p(), p(), p(), p());
            let (a, b) = closest_points_on_segments(&p1, &p2, &q1, &q2);
            let exact = (a - b).norm();
            let n = 300;
            let mut sampled = f64::INFINITY;
            for i in 0..=n {
                let x = p1 + (p2 - p1) * (f64::from(i) / f64::from(n));
                for j in 0..=n {
                    let y = q1 + (q2 - q1) * (f64::from(j) / f64::from(n));
                    sampled = sampled.min((x - y).norm());
                }
            }
            assert!(
                exact <= sampled + 1e-12,
                "exact {exact} above sampled {sampled}"
            );
            assert!(
                sampled - exact < 2.0 / f64::from(n),
                "exact {exact}, sampled {sampled}"
            );
        }
    }

    #[test]
    fn capsule_distances_cover_parallel_crossing_and_point_cases() {
        let z = Capsule {
            a: Point3::new(0.0, 0.0, 0.0),
            b: Point3::new(0.0, 0.0, 1.0),
            radius_m: 0.1,
        };
        let parallel = Capsule {
            a: Point3::new(1.0, 0.0, 0.2),
            b: Point3::new(1.0, 0.0, 0.8),
            radius_m: 0.2,
        };
        assert!((z.distance_to_capsule(&parallel) - 0.7).abs() < 1e-12);
        let crossing = Capsule {
            a: Point3::new(-1.0, 0.05, 0.5),
            b: Point3::new(1.0, 0.05, 0.5),
            radius_m: 0.1,
        };
        assert!((z.distance_to_capsule(&crossing) + 0.15).abs() < 1e-12);
        let sphere = Capsule {
            a: Point3::new(0.0, 0.0, 2.0),
            b: Point3::new(0.0, 0.0, 2.0),
            radius_m: 0.5,
        };
        assert!((z.distance_to_capsule(&sphere) - 0.4).abs() < 1e-12);
        assert!((sphere.distance_to_capsule(&sphere) + 1.0).abs() < 1e-12);
    }
}
