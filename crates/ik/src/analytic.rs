//! Exact distance fields of simple shapes, for tests, benchmarks and the command-line
//! benchmark: spheres, capsules (a person-sized obstacle), half-spaces (a floor or a
//! wall), and a scene that is their union.

use nalgebra::{Point3, Vector3};
use sightline_robot::{Capsule, DistanceField};

/// Where the field is flat (at a shape's centre) the gradient is zero.
const TINY_M: f64 = 1e-12;

/// A solid ball.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub center: Point3<f64>,
    pub radius_m: f64,
}

/// The solid half-space behind a plane: points with `(x − point) · normal < 0` are inside.
/// `normal` must be a unit vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfSpace {
    pub point: Point3<f64>,
    pub normal: Vector3<f64>,
}

/// A solid capsule obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapsuleObstacle(pub Capsule);

/// One of the shapes a [`Scene`] is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Sphere(Sphere),
    Capsule(CapsuleObstacle),
    HalfSpace(HalfSpace),
}

/// A union of shapes, exact up to `max_range_m` and clamped there (as the map's field is).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub shapes: Vec<Shape>,
    pub max_range_m: f64,
}

impl Default for Scene {
    fn default() -> Self {
        Self {
            shapes: Vec::new(),
            max_range_m: 2.0,
        }
    }
}

fn away_from(point: &Point3<f64>, center: &Point3<f64>) -> (f64, Vector3<f64>) {
    let offset = point - center;
    let norm = offset.norm();
    if norm > TINY_M {
        (norm, offset / norm)
    } else {
        (0.0, Vector3::zeros())
    }
}

impl Shape {
    fn distance_and_gradient(&self, point: &Point3<f64>) -> (f64, Vector3<f64>) {
        match self {
            Shape::Sphere(s) => {
                let (d, g) = away_from(point, &s.center);
                (d - s.radius_m, g)
            }
            Shape::Capsule(CapsuleObstacle(c)) => {
                let (d, g) = away_from(point, &c.closest_on_segment(point));
                (d - c.radius_m, g)
            }
            Shape::HalfSpace(h) => ((point - h.point).dot(&h.normal), h.normal),
        }
    }
}

impl DistanceField for Scene {
    fn distance_m(&self, point_in_world: &Point3<f64>) -> f64 {
        self.distance_and_gradient(point_in_world).0
    }

    fn distance_and_gradient(&self, point_in_world: &Point3<f64>) -> (f64, Vector3<f64>) {
        let mut best = (self.max_range_m, Vector3::zeros());
        for shape in &self.shapes {
            let candidate = shape.distance_and_gradient(point_in_world);
            if candidate.0 < best.0 {
                best = candidate;
            }
        }
        best
    }

    fn max_range_m(&self) -> f64 {
        self.max_range_m
    }
}

macro_rules! single_shape_field {
    ($ty:ty, $variant:expr) => {
        impl DistanceField for $ty {
            fn distance_m(&self, point_in_world: &Point3<f64>) -> f64 {
                $variant(*self).distance_and_gradient(point_in_world).0
            }

            fn distance_and_gradient(&self, point_in_world: &Point3<f64>) -> (f64, Vector3<f64>) {
                $variant(*self).distance_and_gradient(point_in_world)
            }

            fn max_range_m(&self) -> f64 {
                f64::INFINITY
            }
        }
    };
}

single_shape_field!(Sphere, Shape::Sphere);
single_shape_field!(CapsuleObstacle, Shape::Capsule);
single_shape_field!(HalfSpace, Shape::HalfSpace);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_is_the_minimum_of_its_shapes_and_clamps_at_range() {
        let scene = Scene {
            shapes: vec![
                Shape::Sphere(Sphere {
                    center: Point3::new(1.0, 0.0, 0.0),
                    radius_m: 0.5,
                }),
                Shape::Capsule(CapsuleObstacle(Capsule {
                    a: Point3::new(0.0, 2.0, 0.0),
                    b: Point3::new(0.0, 2.0, 1.0),
                    radius_m: 0.2,
                })),
                Shape::HalfSpace(HalfSpace {
                    point: Point3::new(0.0, 0.0, -1.0),
                    normal: Vector3::z(),
                }),
            ],
            max_range_m: 0.45,
        };
        let (d, g) = scene.distance_and_gradient(&Point3::new(0.0, 0.0, 0.0));
        assert!((d - 0.45).abs() < 1e-12 && g == Vector3::zeros());
        let (d, g) = scene.distance_and_gradient(&Point3::new(1.0, 0.0, 0.3));
        assert!((d + 0.2).abs() < 1e-12);
        assert!((g - Vector3::z()).norm() < 1e-12);
        let (d, _) = scene.distance_and_gradient(&Point3::new(0.3, 2.0, 0.5));
        assert!((d - 0.1).abs() < 1e-12);
    }
}
