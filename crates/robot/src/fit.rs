//! Bounding capsules: from URDF primitives and from mesh vertices.
//!
//! Every capsule returned here contains the whole shape it was made from (not an
//! approximation that may cut corners):
//! - a sphere and a capsule are exact;
//! - a cylinder of radius `r` and length `l` becomes the smallest-volume member of the
//!   family of capsules along its axis that contain both rims: radius `R` in
//!   `[r, sqrt(r² + l²/4)]` with half-segment `l/2 - sqrt(R² - r²)`, from a capsule with the
//!   cylinder's radius (long, flat ends bulge) to a sphere (a flat disc);
//! - a box becomes the capsule of the cylinder around it, along whichever of its three axes
//!   gives the smallest volume;
//! - mesh vertices: for each principal axis of the vertex cloud, the axis line is centred by
//!   an approximate minimal enclosing circle of the projected points, the radius is the
//!   largest distance of a vertex from that line, and the segment is the shortest one that
//!   keeps every vertex inside. The candidate of smallest volume wins. It contains every
//!   vertex, hence the convex hull, hence the mesh.

use nalgebra::{Matrix3, Point3, SymmetricEigen, Unit, Vector3};

use crate::geometry::Capsule;

/// Volume of a capsule.
pub fn capsule_volume(capsule: &Capsule) -> f64 {
    let r = capsule.radius_m;
    let length = (capsule.b - capsule.a).norm();
    std::f64::consts::PI * r * r * (length + 4.0 / 3.0 * r)
}

/// A sphere of radius `radius_m` centred at the origin.
pub fn sphere(radius_m: f64) -> Capsule {
    Capsule {
        a: Point3::origin(),
        b: Point3::origin(),
        radius_m,
    }
}

/// A URDF capsule: radius `radius_m`, cylinder part of length `length_m` along z, centred.
pub fn capsule_z(radius_m: f64, length_m: f64) -> Capsule {
    let h = 0.5 * length_m;
    Capsule {
        a: Point3::new(0.0, 0.0, -h),
        b: Point3::new(0.0, 0.0, h),
        radius_m,
    }
}

/// The smallest-volume bounding capsule along `axis` of a cylinder of radius `radius_m` and
/// length `length_m` centred at the origin.
fn cylinder_along(axis: &Vector3<f64>, radius_m: f64, length_m: f64) -> Capsule {
    let half = 0.5 * length_m;
    let r_max = (radius_m * radius_m + half * half).sqrt();
    let samples = 64;
    let mut best: Option<Capsule> = None;
    for i in 0..=samples {
        let big_r = radius_m + (r_max - radius_m) * f64::from(i) / f64::from(samples);
        let h = (half - (big_r * big_r - radius_m * radius_m).max(0.0).sqrt()).max(0.0);
        // Guard against rounding: make sure the rim is inside.
        let rim = (radius_m * radius_m + (half - h) * (half - h)).sqrt();
        let candidate = Capsule {
            a: Point3::from(-axis * h),
            b: Point3::from(axis * h),
            radius_m: big_r.max(rim),
        };
        if best
            .as_ref()
            .is_none_or(|b| capsule_volume(&candidate) < capsule_volume(b))
        {
            best = Some(candidate);
        }
    }
    best.unwrap_or_else(|| sphere(r_max))
}

/// Bounding capsule of a URDF cylinder (axis z, centred).
pub fn cylinder(radius_m: f64, length_m: f64) -> Capsule {
    cylinder_along(&Vector3::z(), radius_m, length_m)
}

/// Bounding capsule of a URDF box with full side lengths `size_m`, centred.
pub fn cuboid(size_m: [f64; 3]) -> Capsule {
    let [x, y, z] = size_m.map(|s| 0.5 * s);
    let candidates = [
        cylinder_along(&Vector3::x(), (y * y + z * z).sqrt(), 2.0 * x),
        cylinder_along(&Vector3::y(), (x * x + z * z).sqrt(), 2.0 * y),
        cylinder_along(&Vector3::z(), (x * x + y * y).sqrt(), 2.0 * z),
    ];
    let mut best = candidates[0];
    for c in &candidates[1..] {
        if capsule_volume(c) < capsule_volume(&best) {
            best = *c;
        }
    }
    best
}

/// Two unit vectors that make a right-handed orthonormal basis `(e1, e2, u)` with the unit
/// vector `u`: `e1 = u × x̂` (or `u × ŷ` when `u` is within about 26° of x̂), `e2 = u × e1`.
pub fn perpendicular_basis(u: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if u.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = u.cross(&helper).normalize();
    let e2 = u.cross(&e1);
    (e1, e2)
}

/// The smallest bounding capsule with the given axis direction: the axis line is centred by
/// an approximate minimal enclosing circle of the points projected on the plane normal to
/// it. Returns `None` for an empty point set.
pub fn capsule_along_axis(points: &[Point3<f64>], axis: &Unit<Vector3<f64>>) -> Option<Capsule> {
    let first = points.first()?;
    let u = axis.into_inner();
    let (e1, e2) = perpendicular_basis(&u);
    let project = |p: &Point3<f64>| (p.coords.dot(&e1), p.coords.dot(&e2), p.coords.dot(&u));

    // Start at the centre of the projected bounding rectangle.
    let (x0, y0, _) = project(first);
    let (mut min_x, mut max_x, mut min_y, mut max_y) = (x0, x0, y0, y0);
    for p in points {
        let (x, y, _) = project(p);
        min_x = min_x.min(x);
        max_x = max_x.max(x);
        min_y = min_y.min(y);
        max_y = max_y.max(y);
    }
    let mut centre = (0.5 * (min_x + max_x), 0.5 * (min_y + max_y));
    let farthest = |c: (f64, f64)| {
        let mut best = (0.0_f64, c);
        for p in points {
            let (x, y, _) = project(p);
            let d2 = (x - c.0).powi(2) + (y - c.1).powi(2);
            if d2 > best.0 {
                best = (d2, (x, y));
            }
        }
        best
    };
    // Badoiu-Clarkson: step towards the farthest point with shrinking steps; keep the best.
    let (mut best_r2, _) = farthest(centre);
    let mut best_centre = centre;
    for k in 1..=64 {
        let (r2, far) = farthest(centre);
        if r2 < best_r2 {
            best_r2 = r2;
            best_centre = centre;
        }
        let step = 1.0 / (f64::from(k) + 1.0);
        centre = (
            centre.0 + (far.0 - centre.0) * step,
            centre.1 + (far.1 - centre.1) * step,
        );
    }
    let (r2, _) = farthest(best_centre);
    let radius = r2.sqrt();
    let centre = best_centre;

    // Shortest segment keeping every point inside: t must lie in [lo - s, hi + s].
    let mut lo_bound = f64::INFINITY; // lo <= min(t + s)
    let mut hi_bound = f64::NEG_INFINITY; // hi >= max(t - s)
    for p in points {
        let (x, y, t) = project(p);
        let d2 = (x - centre.0).powi(2) + (y - centre.1).powi(2);
        let s = (radius * radius - d2).max(0.0).sqrt();
        lo_bound = lo_bound.min(t + s);
        hi_bound = hi_bound.max(t - s);
    }
    let (t_a, t_b) = if hi_bound <= lo_bound {
        let mid = 0.5 * (lo_bound + hi_bound);
        (mid, mid)
    } else {
        (lo_bound, hi_bound)
    };
    let on_axis = e1 * centre.0 + e2 * centre.1;
    // A relative margin absorbs the rounding of the projections above.
    let margin = 1e-9 * (1.0 + radius + t_a.abs().max(t_b.abs()));
    Some(Capsule {
        a: Point3::from(on_axis + u * t_a),
        b: Point3::from(on_axis + u * t_b),
        radius_m: radius + margin,
    })
}

/// The bounding capsule of a point set (mesh vertices): the best over the principal axes.
/// Returns `None` for an empty point set.
pub fn capsule_from_points(points: &[Point3<f64>]) -> Option<Capsule> {
    if points.is_empty() {
        return None;
    }
    let n = points.len() as f64;
    let mean = points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p.coords)
        / n;
    let mut covariance = Matrix3::zeros();
    for p in points {
        let d = p.coords - mean;
        covariance += d * d.transpose();
    }
    covariance /= n;
    let eigen = SymmetricEigen::new(covariance);
    let mut axes: Vec<Unit<Vector3<f64>>> = (0..3)
        .filter_map(|i| Unit::try_new(eigen.eigenvectors.column(i).into_owned(), 1e-12))
        .collect();
    axes.extend([Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()]);
    axes.iter()
        .filter_map(|axis| capsule_along_axis(points, axis))
        .min_by(|a, b| capsule_volume(a).total_cmp(&capsule_volume(b)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contains(capsule: &Capsule, p: &Point3<f64>) -> bool {
        capsule.distance_to_point(p) <= 1e-9
    }

    fn cylinder_rim(radius: f64, length: f64) -> Vec<Point3<f64>> {
        let mut points = Vec::new();
        for i in 0..360 {
            let a = f64::from(i).to_radians();
            for z in [-0.5 * length, 0.5 * length] {
                points.push(Point3::new(radius * a.cos(), radius * a.sin(), z));
            }
        }
        points
    }

    #[test]
    fn long_cylinder_keeps_its_radius() {
        let c = cylinder(0.05, 0.4);
        assert!((c.radius_m - 0.05).abs() < 1e-3, "{c:?}");
        for p in cylinder_rim(0.05, 0.4) {
            assert!(contains(&c, &p));
        }
    }

    #[test]
    fn flat_disc_becomes_nearly_a_sphere() {
        let c = cylinder(0.1, 0.01);
        assert!((c.b - c.a).norm() < 0.02, "{c:?}");
        for p in cylinder_rim(0.1, 0.01) {
            assert!(contains(&c, &p));
        }
    }

    #[test]
    fn box_corners_are_inside_and_the_long_axis_is_chosen() {
        let size = [0.025, 0.09, 0.025];
        let c = cuboid(size);
        assert!((c.b - c.a).y.abs() > 0.05, "{c:?}");
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    let p = Point3::new(sx * size[0] / 2.0, sy * size[1] / 2.0, sz * size[2] / 2.0);
                    assert!(contains(&c, &p), "{p} outside {c:?}");
                }
            }
        }
    }

    #[test]
    fn points_of_a_tilted_capsule_give_back_a_tight_capsule() {
        // Points on the surface of a capsule along (1, 1, 0) / sqrt 2 of radius 0.05, length 0.3.
        let axis = Vector3::new(1.0, 1.0, 0.0).normalize();
        let e1 = Vector3::z();
        let e2 = axis.cross(&e1);
        let mut points = Vec::new();
        for i in 0..=30 {
            let t = -0.15 + 0.01 * f64::from(i);
            for k in 0..36 {
                let a = f64::from(k * 10).to_radians();
                points.push(Point3::from(
                    axis * t + (e1 * a.cos() + e2 * a.sin()) * 0.05,
                ));
            }
        }
        let c = capsule_from_points(&points).unwrap();
        for p in &points {
            assert!(contains(&c, p));
        }
        assert!((c.radius_m - 0.05).abs() < 2e-3, "{c:?}");
        assert!(((c.b - c.a).norm() - 0.3).abs() < 5e-3, "{c:?}");
    }

    #[test]
    fn empty_points_have_no_capsule() {
        assert!(capsule_from_points(&[]).is_none());
    }
}
