//! The arm's collision geometry as the IK sees it: which capsules move, how each is
//! sampled against a distance field, and the clearances of a posed arm.
//!
//! A distance field is only known at points, so a capsule's clearance is taken at `n`
//! evenly spaced points of its segment (spacing `h`). For a 1-Lipschitz field (an exact
//! Euclidean distance) no point of the segment is more than `h/2` from a sample, so
//! `min_j φ(x_j) − r − h/2` is a lower bound on the capsule's true distance to the
//! obstacles: the IK's collision check uses that bound, never the optimistic sample value.

use nalgebra::{Isometry3, Matrix6xX, Point3, Vector3};
use sightline_robot::geometry::closest_points_on_segments;
use sightline_robot::{Capsule, DistanceField, RobotModel};

/// Per-capsule data fixed by the model.
#[derive(Debug, Clone)]
pub struct ArmGeometry {
    /// Whether a movable joint lies between the base and the capsule's link (the IK can
    /// move it; static capsules are never checked against the field).
    pub movable: Vec<bool>,
    /// Number of samples along each capsule's segment (1 for a sphere).
    pub samples: Vec<usize>,
    /// Half the spacing between samples, metres (the Lipschitz allowance).
    pub half_spacing_m: Vec<f64>,
    /// The link each capsule belongs to.
    pub link: Vec<usize>,
}

impl ArmGeometry {
    pub fn new(model: &RobotModel, sample_spacing_m: f64) -> Self {
        let links = model.links();
        let mut link_moves = vec![false; links.len()];
        for (i, link) in links.iter().enumerate() {
            let own = link.joint.as_ref().is_some_and(|j| j.drive.is_some());
            let parent = link.parent.is_some_and(|p| p < i && link_moves[p]);
            link_moves[i] = own || parent;
        }
        let spacing = sample_spacing_m.max(1e-3);
        let mut geometry = ArmGeometry {
            movable: Vec::new(),
            samples: Vec::new(),
            half_spacing_m: Vec::new(),
            link: Vec::new(),
        };
        for lc in model.capsules() {
            let length = (lc.capsule_in_link.b - lc.capsule_in_link.a).norm();
            let n = if length < 1e-9 {
                1
            } else {
                (length / spacing).ceil() as usize + 1
            };
            geometry
                .movable
                .push(link_moves.get(lc.link).copied().unwrap_or(false));
            geometry.samples.push(n);
            geometry.half_spacing_m.push(if n > 1 {
                0.5 * length / (n - 1) as f64
            } else {
                0.0
            });
            geometry.link.push(lc.link);
        }
        geometry
    }
}

/// One capsule's clearance from the field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapsuleClearance {
    pub capsule: usize,
    /// The lower bound `min_j φ(x_j) − r − h/2`, metres.
    pub distance_m: f64,
    /// The sample point where the minimum is, in the world.
    pub point_in_world: Point3<f64>,
    /// ∇φ there.
    pub gradient: Vector3<f64>,
}

/// The clearance of every movable capsule, written into `out` (cleared first).
pub fn environment_clearances(
    geometry: &ArmGeometry,
    posed: &[Capsule],
    field: &dyn DistanceField,
    out: &mut Vec<CapsuleClearance>,
) {
    out.clear();
    for (k, capsule) in posed.iter().enumerate() {
        if !geometry.movable.get(k).copied().unwrap_or(false) {
            continue;
        }
        let n = geometry.samples[k];
        let mut best = CapsuleClearance {
            capsule: k,
            distance_m: f64::INFINITY,
            point_in_world: capsule.a,
            gradient: Vector3::zeros(),
        };
        for j in 0..n {
            let s = if n > 1 {
                j as f64 / (n - 1) as f64
            } else {
                0.0
            };
            let point = capsule.a + (capsule.b - capsule.a) * s;
            let (phi, gradient) = field.distance_and_gradient(&point);
            let phi = if phi.is_finite() {
                phi
            } else {
                f64::NEG_INFINITY
            };
            if phi < best.distance_m {
                best.distance_m = phi;
                best.point_in_world = point;
                best.gradient = if gradient.iter().all(|v| v.is_finite()) {
                    gradient
                } else {
                    Vector3::zeros()
                };
            }
        }
        best.distance_m -= capsule.radius_m + geometry.half_spacing_m[k];
        out.push(best);
    }
}

/// One self-collision pair's distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairClearance {
    pub capsules: [usize; 2],
    /// Exact signed distance between the two capsules, metres.
    pub distance_m: f64,
    pub point_a_in_world: Point3<f64>,
    pub point_b_in_world: Point3<f64>,
}

/// The distance of every self-collision pair closer than `within_m`, into `out`; returns
/// the smallest distance over all pairs (∞ when there are none).
pub fn self_clearances(
    model: &RobotModel,
    posed: &[Capsule],
    within_m: f64,
    out: &mut Vec<PairClearance>,
) -> f64 {
    out.clear();
    let mut smallest = f64::INFINITY;
    for &[i, j] in model.self_collision_pairs() {
        let (Some(a), Some(b)) = (posed.get(i), posed.get(j)) else {
            continue;
        };
        let (pa, pb) = closest_points_on_segments(&a.a, &a.b, &b.a, &b.b);
        let distance_m = (pa - pb).norm() - a.radius_m - b.radius_m;
        smallest = smallest.min(distance_m);
        if distance_m < within_m {
            out.push(PairClearance {
                capsules: [i, j],
                distance_m,
                point_a_in_world: pa,
                point_b_in_world: pb,
            });
        }
    }
    smallest
}

/// Row `∂(n · x)/∂q` for a point `x` fixed to a link, given that link's world Jacobian
/// (the linear velocity of `x` is `v_link + ω_link × (x − p_link)`).
pub fn point_direction_row(
    link_jacobian: &Matrix6xX<f64>,
    world_from_link: &Isometry3<f64>,
    point_in_world: &Point3<f64>,
    direction: &Vector3<f64>,
) -> Vec<f64> {
    let lever = point_in_world.coords - world_from_link.translation.vector;
    // n · (v + ω × r) = n · v + ω · (r × n)
    let r_cross_n = lever.cross(direction);
    link_jacobian
        .column_iter()
        .map(|c| {
            direction.x * c[0]
                + direction.y * c[1]
                + direction.z * c[2]
                + r_cross_n.x * c[3]
                + r_cross_n.y * c[4]
                + r_cross_n.z * c[5]
        })
        .collect()
}
