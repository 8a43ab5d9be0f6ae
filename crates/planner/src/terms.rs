//! The four objective terms of Section IV-B, each with its value, the quantity it rescales
//! and its analytic gradient with respect to the camera pose.
//!
//! Every term is a function of a camera pose `world_from_camera` (camera optical frame:
//! z forward), the target position and the distance field; the optimiser evaluates them
//! at `apply_delta(current, Δ)`.

use nalgebra::{Isometry3, Point3, Vector3};
use serde::Serialize;
use sightline_robot::DistanceField;

use crate::config::{CollisionConfig, OcclusionConfig, Penetration, ReachConfig, TrackConfig};
use crate::pose::PoseGradient;
use crate::reach::ReachabilityScore;

/// Below this, a length counts as zero (metres).
const TINY_M: f64 = 1e-12;

/// A term's value, the measure it rescales, and the gradient of the value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TermEval {
    /// The term's contribution to U (0 when deactivated).
    pub value: f64,
    /// The measured quantity: a distance in metres, or the reachability score.
    pub measure: f64,
    /// Gradient of `value` with respect to the pose.
    pub gradient: PoseGradient,
}

/// F_track's two parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackEval {
    /// G_wd(|d_des − d|) + G_wθ(θ).
    pub value: f64,
    pub distance_value: f64,
    pub angle_value: f64,
    /// d, the camera–target distance, metres.
    pub distance_m: f64,
    /// θ ∈ [0, π], the angle between the optical axis and the ray to the target.
    pub angle_rad: f64,
    pub gradient: PoseGradient,
}

/// The field's value and gradient at `point`, with a non-finite answer (a broken field)
/// read as "far and flat", so no NaN reaches the optimiser.
fn field_at(field: &dyn DistanceField, point: &Point3<f64>) -> (f64, Vector3<f64>) {
    let (phi, gradient) = field.distance_and_gradient(point);
    if !phi.is_finite() {
        let far = field.max_range_m();
        return (if far.is_finite() { far } else { 1e3 }, Vector3::zeros());
    }
    if gradient.iter().all(|v| v.is_finite()) {
        (phi, gradient)
    } else {
        (phi, Vector3::zeros())
    }
}

/// F_track = G_wd(|d_des − d|) + G_wθ(θ) (eq. 4).
pub fn track(
    config: &TrackConfig,
    world_from_camera: &Isometry3<f64>,
    target_in_world: &Point3<f64>,
) -> TrackEval {
    let camera_in_world = Point3::from(world_from_camera.translation.vector);
    let to_target: Vector3<f64> = target_in_world - camera_in_world;
    let d = to_target.norm();
    let view_axis = world_from_camera.rotation * Vector3::z();

    let error = d - config.desired_distance_m;
    let distance_value = config.w_distance.value(error.abs());
    let mut gradient = PoseGradient::zeros();
    if d > TINY_M {
        // d|e|/dp = sign(e) · (−v/d)
        let slope = config.w_distance.derivative(error.abs()) * error.signum();
        gradient.position -= to_target * (slope / d);
    }

    let (angle_rad, angle_value) = if d > TINY_M {
        let u = to_target / d;
        let cross = view_axis.cross(&u);
        let s = cross.norm();
        let c = view_axis.dot(&u);
        let theta = s.atan2(c);
        let slope = config.w_angle.derivative(theta);
        if s > TINY_M {
            // ∂θ/∂p = (z − c u) / (s d); dθ = τ·δω with τ = −(z × u) / s (turning the
            // axis about z × u brings it towards u).
            gradient.position += (view_axis - u * c) * (slope / (s * d));
            gradient.rotation_in_world -= cross * (slope / s);
        } else if c < 0.0 {
            // Facing straight away (θ = π): any axis perpendicular to z turns the camera
            // round; pick one so the optimiser does not sit on the maximum.
            let perpendicular = view_axis.cross(&Vector3::x());
            let perpendicular = if perpendicular.norm() > 0.1 {
                perpendicular
            } else {
                view_axis.cross(&Vector3::y())
            };
            gradient.rotation_in_world -= perpendicular.normalize() * slope;
        }
        (theta, config.w_angle.value(theta))
    } else {
        (0.0, config.w_angle.value(0.0))
    };

    TrackEval {
        value: distance_value + angle_value,
        distance_value,
        angle_value,
        distance_m: d,
        angle_rad,
        gradient,
    }
}

/// The view cone Λ's signed distance to the map, d_Λ, with its gradient with respect to
/// the camera position (the cone does not depend on the camera's orientation).
///
/// Λ has its apex at the camera and its base, a disk of radius R, at the target. It is the
/// union of the spheres inscribed in it along its axis: at fraction `s` of the way from
/// apex to base the sphere is centred at `c(s) = p + s (t − p)` with radius
/// `ρ(s) = s R cos α` (α the half-angle, `cos α = L / √(L² + R²)`). For an exact
/// Euclidean distance field φ the distance from that sphere to the obstacles is
/// `φ(c) − ρ`; d_Λ is the minimum over `samples` evenly spaced `s ∈ [0, 1]`.
///
/// Where some spheres are cut (`φ(c) < ρ`), d_Λ < 0 is the penetration depth, which
/// [`Penetration`] chooses: the field's own value there (`Field`), or (`Lateral`, the
/// default) minus the smallest sideways translation of the camera that clears every cut
/// sphere. Moving the camera by δ moves the sphere at `s` by (1 − s) δ, so a sphere that must
/// move e sideways along u asks e / (1 − s) of the camera; the cone needs the largest of
/// these along u, and d_Λ = −min over u of it, with gradient u.
pub fn cone_distance(
    config: &OcclusionConfig,
    camera_in_world: &Point3<f64>,
    target_in_world: &Point3<f64>,
    field: &dyn DistanceField,
) -> (f64, Vector3<f64>) {
    let axis: Vector3<f64> = target_in_world - camera_in_world;
    let length = axis.norm();
    let radius = config.cone_base_radius_m;
    let hyp2 = length * length + radius * radius;
    let cos_alpha = if hyp2 > TINY_M {
        length / hyp2.sqrt()
    } else {
        1.0
    };
    // d cos α / dL = R² / (L² + R²)^{3/2}
    let dcos_dlength = if hyp2 > TINY_M {
        radius * radius / (hyp2 * hyp2.sqrt())
    } else {
        0.0
    };
    let dlength_dp = if length > TINY_M {
        -axis / length
    } else {
        Vector3::zeros()
    };

    let n = config.samples.max(2);
    let lateral = config.penetration == Penetration::Lateral && length > TINY_M;
    let mut best = (f64::INFINITY, Vector3::zeros());
    let mut near_target = best;
    let mut cut: Vec<CutSphere> = Vec::new();
    for i in 0..n {
        let s = i as f64 / (n - 1) as f64;
        let center = camera_in_world + axis * s;
        let (phi, grad_phi) = field_at(field, &center);
        let rho = s * radius * cos_alpha;
        let value = phi - rho;
        // ∂c/∂p = (1 − s) I; ∂ρ/∂p = s R (d cos α/dL) ∂L/∂p
        let gradient = || grad_phi * (1.0 - s) - dlength_dp * (s * radius * dcos_dlength);
        // The spheres next to the target hardly move with the camera: no sideways move of
        // it clears them, so they keep the field's value.
        if lateral && value < 0.0 && s < 1.0 - MIN_LEVER {
            cut.push(CutSphere { s, center, rho });
        } else if value < near_target.0 {
            near_target = (value, gradient());
        }
        if value < best.0 {
            best = (value, gradient());
        }
    }
    if cut.is_empty() {
        return best;
    }
    let directions = perpendicular_directions(&(axis / length), config.lateral_directions.max(3));
    let (escape, u) = camera_escape(field, &cut, &directions, config.lateral_search_m.max(0.0));
    if near_target.0 < -escape {
        near_target
    } else {
        (-escape, u)
    }
}

/// Spheres closer to the target than this share of the axis are not moved sideways.
const MIN_LEVER: f64 = 0.05;

/// An inscribed sphere of the view cone that an obstacle cuts.
struct CutSphere {
    s: f64,
    center: Point3<f64>,
    rho: f64,
}

/// `count` unit vectors perpendicular to `axis` (a unit vector), evenly spread around it.
fn perpendicular_directions(axis: &Vector3<f64>, count: usize) -> Vec<Vector3<f64>> {
    let helper = if axis.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let e1 = axis.cross(&helper).normalize();
    let e2 = axis.cross(&e1);
    (0..count)
        .map(|k| {
            let angle = std::f64::consts::TAU * k as f64 / count as f64;
            e1 * angle.cos() + e2 * angle.sin()
        })
        .collect()
}

/// The smallest sideways camera translation, along the best of `directions`, that clears
/// every cut sphere, capped at `limit`; and that direction (zero when nothing within the
/// limit clears the cone).
fn camera_escape(
    field: &dyn DistanceField,
    cut: &[CutSphere],
    directions: &[Vector3<f64>],
    limit: f64,
) -> (f64, Vector3<f64>) {
    let mut best = (limit, Vector3::zeros());
    'directions: for u in directions {
        let mut need: f64 = 0.0;
        for sphere in cut {
            let lever = 1.0 - sphere.s;
            // The sphere may move at most this far before the direction loses to `best`.
            let reach = best.0 * lever;
            match sideways_clearance(field, &sphere.center, sphere.rho, u, reach) {
                Some(t) => need = need.max(t / lever),
                None => continue 'directions,
            }
            if need >= best.0 {
                continue 'directions;
            }
        }
        best = (need, *u);
    }
    best
}

/// How far `center` must move along `u` before the field there reaches `rho`, if within
/// `reach`. Sphere tracing: the field changes by at most the distance moved, so a step of
/// `rho − φ` never passes the first point that clears; the crossing inside the last step
/// is interpolated.
fn sideways_clearance(
    field: &dyn DistanceField,
    center: &Point3<f64>,
    rho: f64,
    u: &Vector3<f64>,
    reach: f64,
) -> Option<f64> {
    const MIN_STEP_M: f64 = 0.005;
    let (mut t, mut phi) = (0.0, field_at(field, center).0);
    if phi >= rho {
        return Some(0.0);
    }
    while t < reach {
        let step = (rho - phi).max(MIN_STEP_M);
        let phi_next = field_at(field, &(center + u * (t + step))).0;
        if phi_next >= rho {
            return Some(t + step * (rho - phi) / (phi_next - phi));
        }
        (t, phi) = (t + step, phi_next);
    }
    None
}

/// F_occl = G_wocc(d_Λ) if d_Λ < u_occl, else 0 (eq. 5). Grows as the cone nears an
/// obstacle; d_Λ < 0 when an obstacle cuts the line of sight.
pub fn occlusion(
    config: &OcclusionConfig,
    world_from_camera: &Isometry3<f64>,
    target_in_world: &Point3<f64>,
    field: &dyn DistanceField,
) -> TermEval {
    let camera_in_world = Point3::from(world_from_camera.translation.vector);
    let (distance, gradient) = cone_distance(config, &camera_in_world, target_in_world, field);
    let mut eval = TermEval {
        value: 0.0,
        measure: distance,
        gradient: PoseGradient::zeros(),
    };
    if distance < config.deactivation_distance_m {
        eval.value = config.w.value(distance);
        eval.gradient.position = gradient * config.w.derivative(distance);
    }
    eval
}

/// The camera body's signed distance to the map, d_ee, and its pose gradient.
pub fn camera_body_distance(
    config: &CollisionConfig,
    world_from_camera: &Isometry3<f64>,
    field: &dyn DistanceField,
) -> (f64, PoseGradient) {
    let offset_in_world =
        world_from_camera.rotation * Vector3::from(config.body_center_in_camera_m);
    let center = Point3::from(world_from_camera.translation.vector + offset_in_world);
    let (phi, grad_phi) = field_at(field, &center);
    let gradient = PoseGradient {
        position: grad_phi,
        // d φ(p + R o) = ∇φ · (δp + δω × R o) = ∇φ·δp + ((R o) × ∇φ)·δω
        rotation_in_world: offset_in_world.cross(&grad_phi),
    };
    (phi - config.body_radius_m, gradient)
}

/// F_col = G_wcol(d_ee) if d_ee < u_col, else 0 (eq. 6). Grows as the camera nears an
/// obstacle; d_ee < 0 when the camera body is inside one.
pub fn collision(
    config: &CollisionConfig,
    world_from_camera: &Isometry3<f64>,
    field: &dyn DistanceField,
) -> TermEval {
    let (distance, gradient) = camera_body_distance(config, world_from_camera, field);
    let mut eval = TermEval {
        value: 0.0,
        measure: distance,
        gradient: PoseGradient::zeros(),
    };
    if distance < config.deactivation_distance_m {
        eval.value = config.w.value(distance);
        eval.gradient = gradient.scaled(config.w.derivative(distance));
    }
    eval
}

/// F_reach = G_wreach(V) if V < u_reach, else 0 (eq. 7). Grows as reachability falls.
pub fn reach(
    config: &ReachConfig,
    world_from_camera: &Isometry3<f64>,
    score: &dyn ReachabilityScore,
) -> TermEval {
    let (v, gradient) = score.score_and_gradient(world_from_camera);
    let v = if v.is_finite() { v } else { 0.0 };
    let mut eval = TermEval {
        value: 0.0,
        measure: v,
        gradient: PoseGradient::zeros(),
    };
    if v < config.deactivation_score {
        eval.value = config.w.value(v);
        if gradient.is_finite() {
            eval.gradient = gradient.scaled(config.w.derivative(v));
        }
    }
    eval
}

/// Each term's value at one pose, and the quantities they rescale. Disabled terms are 0
/// and their measures `None`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TermValues {
    /// U, the sum of the enabled terms.
    pub total: f64,
    pub track: f64,
    /// G_wd(|d_des − d|), part of `track`.
    pub track_distance: f64,
    /// G_wθ(θ), part of `track`.
    pub track_angle: f64,
    pub occlusion: f64,
    pub collision: f64,
    pub reach: f64,
    /// d, camera to target, metres.
    pub distance_to_target_m: f64,
    /// θ, radians.
    pub view_angle_rad: f64,
    /// d_Λ, metres (negative: the line of sight is cut).
    pub occlusion_distance_m: Option<f64>,
    /// d_ee, metres (negative: the camera body is inside an obstacle).
    pub collision_distance_m: Option<f64>,
    /// V(x_ee).
    pub reach_score: Option<f64>,
}

impl std::fmt::Display for TermValues {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "U={:.4} track={:.4} (d={:.3} m, θ={:.3} rad) occl={:.4}",
            self.total, self.track, self.distance_to_target_m, self.view_angle_rad, self.occlusion
        )?;
        if let Some(d) = self.occlusion_distance_m {
            write!(f, " (d_Λ={d:.3} m)")?;
        }
        write!(f, " col={:.4}", self.collision)?;
        if let Some(d) = self.collision_distance_m {
            write!(f, " (d_ee={d:.3} m)")?;
        }
        write!(f, " reach={:.4}", self.reach)?;
        if let Some(v) = self.reach_score {
            write!(f, " (V={v:.3})")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, UnitQuaternion};

    use super::*;
    use sightline_ik::analytic::{HalfSpace, Sphere};

    fn camera_at(p: [f64; 3], looking: Vector3<f64>) -> Isometry3<f64> {
        // Optical z along `looking`; any roll.
        let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &looking).unwrap();
        Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rotation)
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn track_is_zero_on_target_at_desired_distance() {
        let cfg = TrackConfig::default();
        let e = track(
            &cfg,
            &camera_at([0.0, 0.0, 0.0], Vector3::x()),
            &Point3::new(1.0, 0.0, 0.0),
        );
        assert!(close(e.value, 0.0, 1e-15));
        assert!(e.gradient.position.norm() < 1e-12 && e.gradient.rotation_in_world.norm() < 1e-12);
    }

    #[test]
    fn track_matches_hand_computed_values() {
        // Camera at 1.5 m, optical axis 30° off the target.
        let cfg = TrackConfig::default();
        let theta = 30f64.to_radians();
        let looking = Vector3::new(theta.cos(), theta.sin(), 0.0);
        let e = track(
            &cfg,
            &camera_at([0.0, 0.0, 0.0], looking),
            &Point3::new(1.5, 0.0, 0.0),
        );
        // G_wd(0.5) = 0.5 (1.0 · 0.5)^3 = 0.0625
        assert!(close(e.distance_value, 0.0625, 1e-12));
        // G_wθ(π/6) = 7.5 (1.5 π/6)^3 = 7.5 (π/4)^3 = 3.6335...
        let expected = 7.5 * (std::f64::consts::FRAC_PI_4).powi(3);
        assert!(close(e.angle_value, expected, 1e-12), "{}", e.angle_value);
        assert!(close(e.angle_rad, theta, 1e-12));
        assert!(close(e.distance_m, 1.5, 1e-12));
        // Too far: moving towards the target (+x) lowers the distance part. d = 1.5 − x ⇒
        // ∂G_wd/∂x = −G'(0.5) = −1.5 · 0.5² = −0.375; the θ part adds (z − c u)_x G'/(s d) = 0.
        let slope_theta = 3.0 * 7.5 * 1.5 * (1.5 * theta).powi(2);
        let expected_x = -0.375 + (looking.x - theta.cos()) / (theta.sin() * 1.5) * slope_theta;
        assert!(
            close(e.gradient.position.x, expected_x, 1e-9),
            "{} vs {expected_x}",
            e.gradient.position.x
        );
        // The axis is 30° about +z from the target: rotating further about +z raises θ.
        assert!(
            close(e.gradient.rotation_in_world.z, slope_theta, 1e-9),
            "{}",
            e.gradient.rotation_in_world.z
        );
    }

    /// A finely sampled cone of base radius `radius_m`, and a camera at the origin looking
    /// along +x.
    fn fine_cone_along_x(radius_m: f64) -> (OcclusionConfig, Isometry3<f64>) {
        let cfg = OcclusionConfig {
            cone_base_radius_m: radius_m,
            samples: 101,
            ..OcclusionConfig::default()
        };
        (cfg, camera_at([0.0, 0.0, 0.0], Vector3::x()))
    }

    #[test]
    fn occlusion_matches_hand_computed_values_and_signs() {
        let (cfg, camera) = fine_cone_along_x(0.0);
        let target = Point3::new(1.0, 0.0, 0.0);
        // A sphere of radius 0.1 centred 0.2 m off the line of sight at x = 0.5: d_Λ = 0.1.
        let near = Sphere {
            center: Point3::new(0.5, 0.2, 0.0),
            radius_m: 0.1,
        };
        let e = occlusion(&cfg, &camera, &target, &near);
        assert!(close(e.measure, 0.1, 1e-9), "{}", e.measure);
        assert!(close(e.value, 1.0, 1e-8)); // −(5·0.1 − 1.5)^3 = 1
        // Moving the camera towards −y moves the cone away from the sphere: value drops.
        assert!(e.gradient.position.y > 0.0);
        // The sphere on the line of sight, centre on the axis: the field's penetration is
        // 0.1 ⇒ d_Λ = −0.1.
        let blocking = Sphere {
            center: Point3::new(0.5, 0.0, 0.0),
            radius_m: 0.1,
        };
        let field_cfg = OcclusionConfig {
            penetration: Penetration::Field,
            ..cfg.clone()
        };
        let e_block = occlusion(&field_cfg, &camera, &target, &blocking);
        assert!(close(e_block.measure, -0.1, 1e-9), "{}", e_block.measure);
        assert!(close(e_block.value, 8.0, 1e-8)); // −(−0.5 − 1.5)^3 = 8
        assert!(e_block.value > e.value);
        // Laterally: the axis point at x must move the half chord √(0.1² − (x − 0.5)²)
        // sideways, and it moves (1 − x) as far as the camera; the camera must move the
        // largest ratio, about 0.2 m (0.204 at x = 0.52, a little past the centre).
        let expected = (0..=100)
            .map(|i| f64::from(i) / 100.0)
            .filter(|x| (x - 0.5).abs() < 0.1)
            .map(|x| (0.01 - (x - 0.5) * (x - 0.5)).sqrt() / (1.0 - x))
            .fold(0.0, f64::max);
        let e_lateral = occlusion(&cfg, &camera, &target, &blocking);
        assert!(
            close(e_lateral.measure, -expected, 1e-6),
            "{} vs {expected}",
            e_lateral.measure
        );
        // |∂F/∂p| = |G'(d)| |u| = 15 (5d − 1.5)².
        let slope = 15.0 * (5.0 * e_lateral.measure - 1.5).powi(2);
        assert!(close(e_lateral.gradient.position.norm(), slope, 1e-6));
        // Far away: switched off, value and gradient zero.
        let far = Sphere {
            center: Point3::new(0.5, 0.5, 0.0),
            radius_m: 0.1,
        };
        let e_far = occlusion(&cfg, &camera, &target, &far);
        assert!(close(e_far.measure, 0.4, 1e-9));
        assert_eq!(e_far.value, 0.0);
        assert_eq!(e_far.gradient, PoseGradient::zeros());
    }

    /// A thin plate across the line of sight, as a depth camera maps a person's front: 2 cm
    /// thick at x = 0.5, from y = −0.4 to y = 0.1 and z = −1 to 1 (exact box distance).
    struct ThinPlate;

    impl ThinPlate {
        const CENTER: [f64; 3] = [0.5, -0.15, 0.0];
        const HALF: [f64; 3] = [0.01, 0.25, 1.0];
    }

    impl DistanceField for ThinPlate {
        fn distance_m(&self, p: &Point3<f64>) -> f64 {
            self.distance_and_gradient(p).0
        }

        fn distance_and_gradient(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
            let q = Vector3::from_fn(|i, _| (p[i] - Self::CENTER[i]).abs() - Self::HALF[i]);
            let sign = Vector3::from_fn(|i, _| (p[i] - Self::CENTER[i]).signum());
            let outside = q.map(|v| v.max(0.0));
            if outside.norm() > 0.0 {
                let g = outside.component_mul(&sign) / outside.norm();
                (outside.norm(), g)
            } else {
                let (i, inside) = q.argmax();
                let mut g = Vector3::zeros();
                g[i] = sign[i];
                (inside, g)
            }
        }

        fn max_range_m(&self) -> f64 {
            10.0
        }
    }

    #[test]
    fn a_thin_obstacle_across_the_line_of_sight_pushes_the_camera_round_its_nearer_edge() {
        let camera = Point3::origin();
        let target = Point3::new(1.0, 0.0, 0.0);
        let field_cfg = OcclusionConfig {
            penetration: Penetration::Field,
            ..OcclusionConfig::default()
        };
        let (d_field, g_field) = cone_distance(&field_cfg, &camera, &target, &ThinPlate);
        // The field alone says the cone is cut by no more than its own radius there (the
        // plate's half thickness is 1 cm), and moving the camera sideways (y) does not
        // change it.
        assert!(d_field > -0.03 && d_field < 0.0, "{d_field}");
        assert!(g_field.y.abs() < 1e-9, "{g_field}");

        let lateral = OcclusionConfig::default();
        let (d, g) = cone_distance(&lateral, &camera, &target, &ThinPlate);
        // The nearer edge is 0.1 m to +y of the axis; by the plate the inscribed spheres
        // have radius ρ ≈ 0.5 R = 0.025, so they must move about 0.125 m sideways, and they
        // move half as far as the camera: the camera must move about 0.25 m.
        assert!(d < -0.2 && d > -0.3, "{d}");
        // Moving the camera towards +y (round the nearer edge) raises d_Λ one for one.
        assert!(g.y > 0.99, "{g}");
        let e = occlusion(
            &lateral,
            &camera_at([0.0, 0.0, 0.0], Vector3::x()),
            &target,
            &ThinPlate,
        );
        // F_occl's gradient points away from that edge: descent moves the camera to +y.
        assert!(e.gradient.position.y < 0.0, "{:?}", e.gradient);
        // Round the edge, the lateral measure is the field's: the same clear distance.
        let beside = Point3::new(0.0, 0.5, 0.0);
        let beside_target = Point3::new(1.0, 0.5, 0.0);
        let (clear_field, _) = cone_distance(&field_cfg, &beside, &beside_target, &ThinPlate);
        let (clear, _) = cone_distance(&lateral, &beside, &beside_target, &ThinPlate);
        assert!(clear > 0.0 && (clear - clear_field).abs() < 1e-12);
    }

    #[test]
    fn occlusion_cone_radius_shrinks_the_distance() {
        let (cfg, camera) = fine_cone_along_x(0.1);
        // Obstacle beside the base: distance from the axis end 0.3, from the inscribed
        // sphere there R cos α = 0.1 / √1.01 less.
        let s = Sphere {
            center: Point3::new(1.0, 0.4, 0.0),
            radius_m: 0.1,
        };
        let (d, _) = cone_distance(&cfg, &Point3::origin(), &Point3::new(1.0, 0.0, 0.0), &s);
        let expected = 0.3 - 0.1 / 1.01f64.sqrt();
        assert!(close(d, expected, 1e-9), "{d} vs {expected}");
        let _ = camera;
    }

    #[test]
    fn collision_matches_hand_computed_values_and_signs() {
        let cfg = CollisionConfig {
            body_center_in_camera_m: [0.0, 0.0, 0.0],
            body_radius_m: 0.05,
            ..CollisionConfig::default()
        };
        let wall = HalfSpace {
            point: Point3::new(0.0, 0.0, 0.0),
            normal: Vector3::z(),
        };
        let at = |z: f64| camera_at([0.0, 0.0, z], Vector3::x());
        let e = collision(&cfg, &at(0.55), &wall);
        assert!(close(e.measure, 0.5, 1e-12));
        // −(1.5·0.5 − 1.5)^3 = 0.421875
        assert!(close(e.value, 0.421875, 1e-12));
        // Closer ⇒ larger; moving up (+z) lowers it.
        let closer = collision(&cfg, &at(0.25), &wall);
        assert!(closer.value > e.value);
        assert!(e.gradient.position.z < 0.0);
        // Penetration: body centre 0.02 m below the surface ⇒ d_ee = −0.07.
        let inside = collision(&cfg, &at(-0.02), &wall);
        assert!(close(inside.measure, -0.07, 1e-12));
        assert!(close(inside.value, -(1.5f64 * -0.07 - 1.5).powi(3), 1e-12));
        // Past u_col = 1 m: off.
        let off = collision(&cfg, &at(1.2), &wall);
        assert_eq!(off.value, 0.0);
    }

    #[test]
    fn collision_body_offset_gives_a_rotation_gradient() {
        let cfg = CollisionConfig {
            body_center_in_camera_m: [0.0, 0.0, -0.1],
            body_radius_m: 0.0,
            ..CollisionConfig::default()
        };
        let wall = HalfSpace {
            point: Point3::new(0.0, 0.0, 0.0),
            normal: Vector3::z(),
        };
        // Looking along +x: the body is 0.1 m behind, at −x. Rotating about +y swings the
        // body's −x offset up (ŷ × −x̂ = +ẑ), away from the floor, which lowers F_col:
        // ∂F/∂ω_y = G'(d) · ((R o) × ∇φ)_y = G'(0.5) · 0.1 < 0.
        let pose = camera_at([0.0, 0.0, 0.5], Vector3::x());
        let e = collision(&cfg, &pose, &wall);
        let expected = cfg.w.derivative(0.5) * 0.1;
        assert!(
            close(e.gradient.rotation_in_world.y, expected, 1e-12),
            "{}",
            e.gradient.rotation_in_world
        );
        assert!(e.gradient.rotation_in_world.y < 0.0);
    }

    struct Broken;
    impl DistanceField for Broken {
        fn distance_m(&self, _: &Point3<f64>) -> f64 {
            f64::NAN
        }
        fn distance_and_gradient(&self, _: &Point3<f64>) -> (f64, Vector3<f64>) {
            (f64::NAN, Vector3::new(f64::NAN, 0.0, 0.0))
        }
        fn max_range_m(&self) -> f64 {
            2.0
        }
    }

    #[test]
    fn a_broken_field_gives_no_nan() {
        let camera = camera_at([0.0, 0.0, 0.0], Vector3::x());
        let o = occlusion(
            &OcclusionConfig::default(),
            &camera,
            &Point3::new(1.0, 0.0, 0.0),
            &Broken,
        );
        let c = collision(&CollisionConfig::default(), &camera, &Broken);
        for e in [o, c] {
            assert!(
                e.value.is_finite() && e.measure.is_finite() && e.gradient.is_finite(),
                "{e:?}"
            );
        }
    }

    struct Linear;
    impl ReachabilityScore for Linear {
        fn score(&self, world_from_camera: &Isometry3<f64>) -> f64 {
            (0.2 + 0.5 * world_from_camera.translation.x).clamp(0.0, 1.0)
        }
    }

    #[test]
    fn reach_matches_hand_computed_values_and_signs() {
        let cfg = ReachConfig::default();
        let at = |x: f64| camera_at([x, 0.0, 0.0], Vector3::x());
        // V = 0.4: −5 (100·0.4 − 50)^3 = 5000
        let e = reach(&cfg, &at(0.4), &Linear);
        assert!(close(e.measure, 0.4, 1e-12));
        assert!(close(e.value, 5000.0, 1e-6));
        // G'(0.4) = 3·(−5)·100·(−10)^2 = −150000; dV/dx = 0.5 ⇒ −75000
        assert!(
            close(e.gradient.position.x, -75000.0, 1e-3),
            "{}",
            e.gradient.position.x
        );
        // V = 0.6 ≥ u_reach: off.
        assert_eq!(reach(&cfg, &at(0.8), &Linear).value, 0.0);
    }
}
