//! The world's solid shapes, their analytic ray intersections and their distances.
//!
//! Shapes follow the wire's `WorldState` convention: a sphere is its radius, a capsule is a
//! radius and half the length of its segment along the body's local z axis, a box is its
//! half extents. A [`Body`] places a shape in the world.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Capsule as ParryCapsule, Cuboid};
use serde::{Deserialize, Serialize};
use sightline_robot::Capsule;

/// A solid shape in its own frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    Sphere {
        radius_m: f64,
    },
    /// Segment from (0, 0, −half_length_m) to (0, 0, +half_length_m), swept by `radius_m`.
    Capsule {
        radius_m: f64,
        half_length_m: f64,
    },
    Box {
        half_extents_m: Vector3<f64>,
    },
}

/// A shape placed in the world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub shape: Shape,
    pub world_from_body: Isometry3<f64>,
}

impl Body {
    /// A world-frame capsule (as the robot model poses its links) as a body.
    pub fn from_capsule(capsule: &Capsule) -> Body {
        let axis = capsule.b - capsule.a;
        let length = axis.norm();
        let centre = nalgebra::center(&capsule.a, &capsule.b);
        let rotation = if length > 1e-12 {
            nalgebra::UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap_or_else(
                // Antiparallel to z: a half turn about x.
                || {
                    nalgebra::UnitQuaternion::from_axis_angle(
                        &Vector3::x_axis(),
                        std::f64::consts::PI,
                    )
                },
            )
        } else {
            nalgebra::UnitQuaternion::identity()
        };
        Body {
            shape: Shape::Capsule {
                radius_m: capsule.radius_m,
                half_length_m: 0.5 * length,
            },
            world_from_body: Isometry3::from_parts(centre.coords.into(), rotation),
        }
    }

    /// The body's end points and radius if it is a capsule or a sphere (a sphere is a capsule
    /// with a zero-length segment), in the world frame.
    pub fn as_world_capsule(&self) -> Option<Capsule> {
        match self.shape {
            Shape::Sphere { radius_m } => {
                let c = Point3::from(self.world_from_body.translation.vector);
                Some(Capsule {
                    a: c,
                    b: c,
                    radius_m,
                })
            }
            Shape::Capsule {
                radius_m,
                half_length_m,
            } => Some(Capsule {
                a: self.world_from_body * Point3::new(0.0, 0.0, -half_length_m),
                b: self.world_from_body * Point3::new(0.0, 0.0, half_length_m),
                radius_m,
            }),
            Shape::Box { .. } => None,
        }
    }

    /// A radius around the body's origin that contains it.
    pub fn bounding_radius_m(&self) -> f64 {
        match self.shape {
            Shape::Sphere { radius_m } => radius_m,
            Shape::Capsule {
                radius_m,
                half_length_m,
            } => radius_m + half_length_m,
            Shape::Box { half_extents_m } => half_extents_m.norm(),
        }
    }

    /// Distance between this body and a world-frame capsule (0 when they touch or overlap).
    pub fn distance_to_capsule_m(&self, capsule: &Capsule) -> f64 {
        let other = ParryCapsule::new(capsule.a, capsule.b, capsule.radius_m);
        let identity = Isometry3::identity();
        let result = match self.shape {
            Shape::Sphere { radius_m } => query::distance(
                &self.world_from_body,
                &Ball::new(radius_m),
                &identity,
                &other,
            ),
            Shape::Capsule {
                radius_m,
                half_length_m,
            } => query::distance(
                &self.world_from_body,
                &ParryCapsule::new_z(half_length_m, radius_m),
                &identity,
                &other,
            ),
            Shape::Box { half_extents_m } => query::distance(
                &self.world_from_body,
                &Cuboid::new(half_extents_m),
                &identity,
                &other,
            ),
        };
        // Every pair above is supported by parry; a failure would be a bug in this match.
        result.unwrap_or(0.0)
    }

    /// Signed distance from a point to the body's surface (negative inside).
    pub fn signed_distance_to_point_m(&self, point_in_world: &Point3<f64>) -> f64 {
        let p = self.world_from_body.inverse_transform_point(point_in_world);
        match self.shape {
            Shape::Sphere { radius_m } => p.coords.norm() - radius_m,
            Shape::Capsule {
                radius_m,
                half_length_m,
            } => {
                let z = p.z.clamp(-half_length_m, half_length_m);
                (p - Point3::new(0.0, 0.0, z)).norm() - radius_m
            }
            Shape::Box { half_extents_m } => {
                let q = p.coords.abs() - half_extents_m;
                let outside = q.map(|v| v.max(0.0)).norm();
                let inside = q.x.max(q.y).max(q.z).min(0.0);
                outside + inside
            }
        }
    }
}

/// A ray hit: the ray parameter and the unit surface normal (in the ray's frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f64,
    pub normal: Vector3<f64>,
}

/// A shape moved into a ray caster's frame (a camera's), ready for many rays from the
/// frame's origin. Rays are `t * d` with any non-zero `d`; a hit is the first entry with
/// `t > 0`, so a ray that starts inside a shape does not see it.
#[derive(Debug, Clone, Copy)]
pub enum LocalPrimitive {
    Sphere {
        centre: Vector3<f64>,
        radius_m: f64,
    },
    Capsule {
        a: Vector3<f64>,
        b: Vector3<f64>,
        radius_m: f64,
    },
    /// `box_from_frame` rotation rows and the frame origin in box coordinates.
    Box {
        rotation_box_from_frame: nalgebra::Matrix3<f64>,
        origin_in_box: Vector3<f64>,
        half_extents_m: Vector3<f64>,
    },
    /// The half-space `normal · p <= offset` (normal pointing out of the solid).
    Plane {
        normal: Vector3<f64>,
        offset_m: f64,
    },
}

impl LocalPrimitive {
    /// `body` seen from the frame `frame_from_world`.
    pub fn from_body(body: &Body, frame_from_world: &Isometry3<f64>) -> LocalPrimitive {
        let frame_from_body = frame_from_world * body.world_from_body;
        match body.shape {
            Shape::Sphere { radius_m } => LocalPrimitive::Sphere {
                centre: frame_from_body.translation.vector,
                radius_m,
            },
            Shape::Capsule {
                radius_m,
                half_length_m,
            } => LocalPrimitive::Capsule {
                a: (frame_from_body * Point3::new(0.0, 0.0, -half_length_m)).coords,
                b: (frame_from_body * Point3::new(0.0, 0.0, half_length_m)).coords,
                radius_m,
            },
            Shape::Box { half_extents_m } => {
                let body_from_frame = frame_from_body.inverse();
                LocalPrimitive::Box {
                    rotation_box_from_frame: *body_from_frame
                        .rotation
                        .to_rotation_matrix()
                        .matrix(),
                    origin_in_box: body_from_frame.translation.vector,
                    half_extents_m,
                }
            }
        }
    }

    /// A world-frame capsule seen from `frame_from_world`.
    pub fn from_capsule(capsule: &Capsule, frame_from_world: &Isometry3<f64>) -> LocalPrimitive {
        LocalPrimitive::Capsule {
            a: (frame_from_world * capsule.a).coords,
            b: (frame_from_world * capsule.b).coords,
            radius_m: capsule.radius_m,
        }
    }

    /// The floor `z <= floor_z_m` of the world, seen from `frame_from_world`.
    pub fn floor(floor_z_m: f64, frame_from_world: &Isometry3<f64>) -> LocalPrimitive {
        let normal = frame_from_world.rotation * Vector3::z();
        let point = frame_from_world * Point3::new(0.0, 0.0, floor_z_m);
        LocalPrimitive::Plane {
            normal,
            offset_m: normal.dot(&point.coords),
        }
    }

    /// Axis-aligned bounds (in the frame) of the solid, or `None` for an unbounded plane.
    pub fn bounds(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        match *self {
            LocalPrimitive::Sphere { centre, radius_m } => {
                let r = Vector3::repeat(radius_m);
                Some((centre - r, centre + r))
            }
            LocalPrimitive::Capsule { a, b, radius_m } => {
                let r = Vector3::repeat(radius_m);
                Some((a.inf(&b) - r, a.sup(&b) + r))
            }
            LocalPrimitive::Box {
                rotation_box_from_frame,
                origin_in_box,
                half_extents_m,
            } => {
                // Centre in the frame and the frame-axis extents of the rotated box.
                let frame_from_box = rotation_box_from_frame.transpose();
                let centre = -(frame_from_box * origin_in_box);
                let extent = frame_from_box.abs() * half_extents_m;
                Some((centre - extent, centre + extent))
            }
            LocalPrimitive::Plane { .. } => None,
        }
    }

    /// True when the frame's origin is inside the solid (its rays then enter nothing).
    pub fn contains_origin(&self) -> bool {
        match *self {
            LocalPrimitive::Sphere { centre, radius_m } => centre.norm() < radius_m,
            LocalPrimitive::Capsule { a, b, radius_m } => {
                let ab = b - a;
                let len2 = ab.norm_squared();
                let t = if len2 > 0.0 {
                    (-a.dot(&ab) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (a + ab * t).norm() < radius_m
            }
            LocalPrimitive::Box {
                origin_in_box,
                half_extents_m,
                ..
            } => (0..3).all(|i| origin_in_box[i].abs() < half_extents_m[i]),
            LocalPrimitive::Plane { offset_m, .. } => offset_m >= 0.0,
        }
    }

    /// First entry of the ray `t * d` (t > 0) into the solid.
    #[inline]
    pub fn intersect(&self, d: &Vector3<f64>) -> Option<Hit> {
        match *self {
            LocalPrimitive::Sphere { centre, radius_m } => ray_sphere(d, &centre, radius_m),
            LocalPrimitive::Capsule { a, b, radius_m } => ray_capsule(d, &a, &b, radius_m),
            LocalPrimitive::Box {
                rotation_box_from_frame,
                origin_in_box,
                half_extents_m,
            } => {
                let d_box = rotation_box_from_frame * d;
                ray_box(&origin_in_box, &d_box, &half_extents_m).map(|(t, n_box)| Hit {
                    t,
                    normal: rotation_box_from_frame.transpose() * n_box,
                })
            }
            LocalPrimitive::Plane { normal, offset_m } => {
                let nd = normal.dot(d);
                // The origin must be outside the solid, looking towards its surface.
                if offset_m < 0.0 && nd < -1e-12 {
                    let t = offset_m / nd;
                    (t > 0.0).then_some(Hit { t, normal })
                } else {
                    None
                }
            }
        }
    }
}

#[inline]
fn ray_sphere(d: &Vector3<f64>, centre: &Vector3<f64>, radius_m: f64) -> Option<Hit> {
    // |t d − c|² = r²  →  dd t² − 2 (d·c) t + (c·c − r²) = 0.
    let dd = d.dot(d);
    let b = d.dot(centre);
    let c = centre.dot(centre) - radius_m * radius_m;
    let h = b * b - dd * c;
    if h < 0.0 {
        return None;
    }
    let t = (b - h.sqrt()) / dd;
    if t <= 0.0 {
        return None;
    }
    Some(Hit {
        t,
        normal: (d * t - centre) / radius_m,
    })
}

#[inline]
fn ray_capsule(d: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>, radius_m: f64) -> Option<Hit> {
    // The ray's origin is the frame's origin; `oa` is origin − a.
    let ba = b - a;
    let oa = -a;
    let baba = ba.dot(&ba);
    let bard = ba.dot(d);
    let baoa = ba.dot(&oa);
    let rdoa = d.dot(&oa);
    let oaoa = oa.dot(&oa);
    let dd = d.dot(d);
    let r2 = radius_m * radius_m;
    // Infinite cylinder around the segment's line.
    let qa = baba * dd - bard * bard;
    let qb = baba * rdoa - baoa * bard;
    let qc = baba * oaoa - baoa * baoa - r2 * baba;
    let mut y = -1.0;
    if qa > 1e-12 * baba * dd {
        let h = qb * qb - qa * qc;
        if h < 0.0 {
            return None;
        }
        let t = (-qb - h.sqrt()) / qa;
        y = baoa + t * bard;
        if y > 0.0 && y < baba {
            if t <= 0.0 {
                return None;
            }
            let p = d * t;
            let on_axis = a + ba * (y / baba);
            return Some(Hit {
                t,
                normal: (p - on_axis) / radius_m,
            });
        }
    }
    // The end caps: spheres at a and b.
    let centre = if y <= 0.0 { a } else { b };
    ray_sphere(d, centre, radius_m)
}

/// Slab test of the ray `o + t d` against the box `|p| <= half` (box frame): the entry t
/// (> 0) and the axis of the entry face.
#[inline(always)]
pub(crate) fn slab(
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    half: &Vector3<f64>,
) -> Option<(f64, usize)> {
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    let mut axis = 0;
    for i in 0..3 {
        if d[i].abs() < 1e-15 {
            if o[i].abs() > half[i] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[i];
        let t1 = (-half[i] - o[i]) * inv;
        let t2 = (half[i] - o[i]) * inv;
        let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
        if lo > t_near {
            t_near = lo;
            axis = i;
        }
        t_far = t_far.min(hi);
    }
    (t_near <= t_far && t_near > 0.0).then_some((t_near, axis))
}

/// Slab test in the box's frame; returns t and the box-frame normal.
#[inline]
fn ray_box(o: &Vector3<f64>, d: &Vector3<f64>, half: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
    let (t, axis) = slab(o, d, half)?;
    let mut normal = Vector3::zeros();
    normal[axis] = -d[axis].signum();
    Some((t, normal))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn rays_hit_each_shape_at_the_analytic_distance() {
        let d = Vector3::new(0.0, 0.0, 1.0);
        let sphere = LocalPrimitive::Sphere {
            centre: Vector3::new(0.0, 0.0, 3.0),
            radius_m: 0.5,
        };
        let hit = sphere.intersect(&d).expect("hits the sphere");
        assert!(close(hit.t, 2.5));
        assert!(close(hit.normal.z, -1.0));

        // A capsule across the ray: its side at z = 2 − 0.2.
        let capsule = LocalPrimitive::Capsule {
            a: Vector3::new(-1.0, 0.0, 2.0),
            b: Vector3::new(1.0, 0.0, 2.0),
            radius_m: 0.2,
        };
        assert!(close(capsule.intersect(&d).expect("side").t, 1.8));
        // A capsule along the ray: its near cap at z = 2 − 0.2.
        let along = LocalPrimitive::Capsule {
            a: Vector3::new(0.0, 0.0, 2.0),
            b: Vector3::new(0.0, 0.0, 4.0),
            radius_m: 0.2,
        };
        assert!(close(along.intersect(&d).expect("cap").t, 1.8));
        // A ray with a non-unit direction reports t in its own units (z = t here).
        let slanted = Vector3::new(0.1, 0.0, 1.0);
        let t = along.intersect(&slanted).expect("cap, slanted").t;
        let p = slanted * t;
        assert!(close((p - Vector3::new(0.0, 0.0, 2.0)).norm(), 0.2));

        let body = Body {
            shape: Shape::Box {
                half_extents_m: Vector3::new(0.5, 0.5, 0.5),
            },
            world_from_body: Isometry3::translation(0.0, 0.0, 3.0),
        };
        let cube = LocalPrimitive::from_body(&body, &Isometry3::identity());
        let hit = cube.intersect(&d).expect("hits the box");
        assert!(close(hit.t, 2.5));
        assert!(close(hit.normal.z, -1.0));

        let floor = LocalPrimitive::floor(0.0, &Isometry3::translation(0.0, 0.0, -2.0));
        let down = Vector3::new(0.0, 0.0, -1.0);
        assert!(close(floor.intersect(&down).expect("floor").t, 2.0));
        assert!(floor.intersect(&d).is_none());
    }

    #[test]
    fn a_ray_from_inside_does_not_see_the_shape() {
        let d = Vector3::new(0.3, -0.2, 1.0);
        let sphere = LocalPrimitive::Sphere {
            centre: Vector3::zeros(),
            radius_m: 0.5,
        };
        assert!(sphere.intersect(&d).is_none());
        let capsule = LocalPrimitive::Capsule {
            a: Vector3::new(0.0, -1.0, 0.0),
            b: Vector3::new(0.0, 1.0, 0.0),
            radius_m: 0.1,
        };
        assert!(capsule.intersect(&d).is_none());
        let behind = LocalPrimitive::Sphere {
            centre: Vector3::new(0.0, 0.0, -3.0),
            radius_m: 0.5,
        };
        assert!(behind.intersect(&d).is_none());
    }

    #[test]
    fn rotated_box_bounds_contain_its_corners() {
        let rotation = nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1);
        let body = Body {
            shape: Shape::Box {
                half_extents_m: Vector3::new(0.1, 0.2, 0.3),
            },
            world_from_body: Isometry3::from_parts(Vector3::new(1.0, 2.0, 3.0).into(), rotation),
        };
        let frame_from_world = Isometry3::from_parts(
            Vector3::new(-0.5, 0.2, 0.1).into(),
            nalgebra::UnitQuaternion::from_euler_angles(-0.2, 0.4, 0.0),
        );
        let local = LocalPrimitive::from_body(&body, &frame_from_world);
        let (lo, hi) = local.bounds().expect("bounded");
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    let corner = frame_from_world
                        * body.world_from_body
                        * Point3::new(0.1 * sx, 0.2 * sy, 0.3 * sz);
                    for i in 0..3 {
                        assert!(corner[i] >= lo[i] - 1e-9 && corner[i] <= hi[i] + 1e-9);
                    }
                }
            }
        }
    }

    #[test]
    fn distances_match_the_geometry() {
        let sphere = Body {
            shape: Shape::Sphere { radius_m: 0.2 },
            world_from_body: Isometry3::translation(1.0, 0.0, 0.0),
        };
        let link = Capsule {
            a: Point3::new(0.0, 0.0, -1.0),
            b: Point3::new(0.0, 0.0, 1.0),
            radius_m: 0.1,
        };
        assert!((sphere.distance_to_capsule_m(&link) - 0.7).abs() < 1e-9);
        let capsule = Body::from_capsule(&Capsule {
            a: Point3::new(0.05, -1.0, 0.5),
            b: Point3::new(0.05, 1.0, 0.5),
            radius_m: 0.1,
        });
        assert_eq!(capsule.distance_to_capsule_m(&link), 0.0);
        assert!(
            (capsule.signed_distance_to_point_m(&Point3::new(0.05, 0.3, 0.5)) + 0.1).abs() < 1e-9
        );
        let cube = Body {
            shape: Shape::Box {
                half_extents_m: Vector3::new(0.5, 0.5, 0.5),
            },
            world_from_body: Isometry3::translation(0.0, 2.0, 0.0),
        };
        assert!((cube.distance_to_capsule_m(&link) - 1.4).abs() < 1e-9);
        assert!((cube.signed_distance_to_point_m(&Point3::new(0.0, 2.0, 0.0)) + 0.5).abs() < 1e-12);
        // Round trip of a world capsule through a body.
        let back = capsule.as_world_capsule().expect("capsule");
        assert!((back.a - Point3::new(0.05, -1.0, 0.5)).norm() < 1e-12);
        assert!((back.b - Point3::new(0.05, 1.0, 0.5)).norm() < 1e-12);
    }
}
