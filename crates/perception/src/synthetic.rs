//! A synthetic scene for tests, benchmarks and fixtures: the scenario's room (floor,
//! walls, the arm's pedestal, a table), person-sized obstacles that move, a posed
//! stand-in for the arm's capsules, and a ray-casting depth renderer with Kinect-like
//! noise and dropout. It is no simulator (that is `sightline-sim`); it only gives the map
//! realistic frames until the simulator's scenes exist.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use sightline_robot::Capsule;

use crate::camera::{DepthImage, PinholeIntrinsics};

/// An axis-aligned box in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: Point3<f64>,
    pub max: Point3<f64>,
}

impl Aabb {
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// What the renderer sees.
#[derive(Debug, Clone, Default)]
pub struct Scene {
    /// Solid boxes (walls, floor, furniture, box obstacles).
    pub boxes: Vec<Aabb>,
    /// Solid capsules (obstacles, and the robot when `robot_visible`).
    pub capsules: Vec<Capsule>,
    /// The robot's capsules, world frame.
    pub robot: Vec<Capsule>,
    /// Whether the renderer draws the robot.
    pub robot_visible: bool,
}

/// The base of the arm in the scenarios.
pub const ROBOT_BASE_IN_WORLD: [f64; 3] = [-1.0, 0.5, 0.8];

/// A stand-in for the posed arm: five capsules from the base up and towards the target.
pub fn robot_capsules() -> Vec<Capsule> {
    let [bx, by, bz] = ROBOT_BASE_IN_WORLD;
    let joints = [
        Point3::new(bx, by, bz + 0.15),
        Point3::new(bx, by, bz + 0.36),
        Point3::new(bx + 0.05, by + 0.25, bz + 0.70),
        Point3::new(bx + 0.15, by + 0.45, bz + 0.85),
        Point3::new(bx + 0.2, by + 0.6, bz + 0.85),
    ];
    let radii = [0.12, 0.1, 0.08, 0.06];
    joints
        .windows(2)
        .zip(radii)
        .map(|(w, r)| Capsule {
            a: w[0],
            b: w[1],
            radius_m: r,
        })
        .collect()
}

/// The scenario room at time `time_s`: walls and floor around the workspace box, the arm's
/// pedestal, a table behind the target, and two obstacles (a person-sized capsule and a
/// box) walking across the space between the arm and the target at about 1 m/s.
pub fn room(time_s: f64) -> Scene {
    let b = |min: [f64; 3], max: [f64; 3]| Aabb {
        min: Point3::from(min),
        max: Point3::from(max),
    };
    let mut boxes = vec![
        b([-3.0, -1.0, -0.2], [1.5, 4.0, 0.0]),    // floor
        b([-3.2, -1.0, 0.0], [-3.0, 4.0, 3.2]),    // wall at x = −3
        b([-3.0, 3.2, 0.0], [1.5, 3.4, 3.2]),      // wall at y = 3.2
        b([-3.0, -1.2, 0.0], [1.5, -1.0, 3.2]),    // wall at y = −1
        b([-1.15, 0.35, 0.0], [-0.85, 0.65, 0.8]), // pedestal
        b([-1.8, 2.6, 0.0], [-0.6, 3.1, 0.75]),    // table behind the target
        b([-2.4, 1.0, 0.0], [-2.0, 1.6, 1.2]),     // cabinet
    ];
    // A box carried across at 1 m/s, bouncing in x ∈ [−2.2, 0.0].
    let phase = (time_s * 1.0).rem_euclid(4.4);
    let x = if phase < 2.2 {
        -2.2 + phase
    } else {
        0.0 - (phase - 2.2)
    };
    boxes.push(b([x - 0.2, 1.2, 0.9], [x + 0.2, 1.5, 1.4]));
    // A person walking along y at 1 m/s between y ∈ [0.6, 2.6].
    let phase = (time_s * 1.0 + 0.7).rem_euclid(4.0);
    let y = if phase < 2.0 {
        0.6 + phase
    } else {
        2.6 - (phase - 2.0)
    };
    let person = Capsule {
        a: Point3::new(-0.6, y, 0.25),
        b: Point3::new(-0.6, y, 1.55),
        radius_m: 0.22,
    };
    Scene {
        boxes,
        capsules: vec![person],
        robot: robot_capsules(),
        robot_visible: true,
    }
}

/// `world_from_camera` for an optical frame (z forward, x right, y down) at `eye` looking
/// at `target`, with world z up.
pub fn look_at(eye: Point3<f64>, target: Point3<f64>) -> Isometry3<f64> {
    let forward = (target - eye).normalize();
    let mut right = forward.cross(&Vector3::z());
    if right.norm() < 1e-9 {
        right = Vector3::x();
    }
    let right = right.normalize();
    let down = forward.cross(&right);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// The design's RGB-D camera: 640×480, about 70° horizontal field of view.
pub fn camera_intrinsics() -> PinholeIntrinsics {
    PinholeIntrinsics::from_horizontal_fov(640, 480, 70f64.to_radians())
}

/// The two scenario cameras: the eye-in-hand camera at the stand-in arm's tip looking at
/// the target area, and the external camera at (0.6, 1.3, 2.0) watching the arm and the
/// space between it and the target.
pub fn scenario_cameras() -> [Isometry3<f64>; 2] {
    let tip = robot_capsules()
        .last()
        .map_or(Point3::new(-0.8, 1.1, 1.65), |c| c.b);
    let eye_in_hand = look_at(
        tip + Vector3::new(0.0, 0.08, 0.0),
        Point3::new(-1.0, 2.1, 1.5),
    );
    let external = look_at(Point3::new(0.6, 1.3, 2.0), Point3::new(-1.0, 1.2, 1.0));
    [eye_in_hand, external]
}

fn ray_box(origin: &Vector3<f64>, dir: &Vector3<f64>, b: &Aabb) -> Option<f64> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for i in 0..3 {
        let inv = 1.0 / dir[i];
        let (mut ta, mut tb) = ((b.min[i] - origin[i]) * inv, (b.max[i] - origin[i]) * inv);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
        if t0 > t1 {
            return None;
        }
    }
    (t0 > 0.0).then_some(t0)
}

fn ray_sphere(origin: &Vector3<f64>, dir: &Vector3<f64>, c: &Vector3<f64>, r: f64) -> Option<f64> {
    let oc = origin - c;
    let a = dir.norm_squared();
    let half_b = oc.dot(dir);
    let cc = oc.norm_squared() - r * r;
    let disc = half_b * half_b - a * cc;
    if disc < 0.0 {
        return None;
    }
    let t = (-half_b - disc.sqrt()) / a;
    (t > 0.0).then_some(t)
}

fn ray_capsule(origin: &Vector3<f64>, dir: &Vector3<f64>, cap: &Capsule) -> Option<f64> {
    let (a, b) = (cap.a.coords, cap.b.coords);
    let ab = b - a;
    let ab2 = ab.norm_squared();
    let mut best = f64::INFINITY;
    if ab2 > 1e-12 {
        // Infinite cylinder, then keep hits within the segment.
        let ao = origin - a;
        let d_perp = dir - ab * (dir.dot(&ab) / ab2);
        let o_perp = ao - ab * (ao.dot(&ab) / ab2);
        let qa = d_perp.norm_squared();
        let qb = 2.0 * d_perp.dot(&o_perp);
        let qc = o_perp.norm_squared() - cap.radius_m * cap.radius_m;
        let disc = qb * qb - 4.0 * qa * qc;
        if qa > 1e-12 && disc >= 0.0 {
            let t = (-qb - disc.sqrt()) / (2.0 * qa);
            let s = (ao + dir * t).dot(&ab) / ab2;
            if t > 0.0 && (0.0..=1.0).contains(&s) {
                best = t;
            }
        }
    }
    for c in [a, b] {
        if let Some(t) = ray_sphere(origin, dir, &c, cap.radius_m) {
            best = best.min(t);
        }
    }
    best.is_finite().then_some(best)
}

/// Rendering options. Noise follows a structured-light sensor: depth comes from a
/// disparity `d = focal_baseline / z` measured with noise and quantised in sub-pixel
/// steps, so that depth error grows as z² and neighbouring pixels share values, as on
/// Kinect-class data.
#[derive(Debug, Clone, Copy)]
pub struct RenderOptions {
    pub depth_scale_m_per_unit: f64,
    /// Depths beyond this read as invalid (0).
    pub max_depth_m: f64,
    /// Focal length times baseline, px·m. Default 43.5 (580 px, 7.5 cm).
    pub focal_baseline_px_m: f64,
    /// Disparity quantisation step, px (0 for none). Default 1/8.
    pub disparity_step_px: f64,
    /// Disparity noise standard deviation, px (0 for none). Default 0.05.
    pub disparity_noise_px: f64,
    /// Share of pixels that read invalid at random. Default 1 %.
    pub dropout: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            depth_scale_m_per_unit: 0.001,
            max_depth_m: 6.0,
            focal_baseline_px_m: 43.5,
            disparity_step_px: 0.125,
            disparity_noise_px: 0.05,
            dropout: 0.01,
            seed: 1,
        }
    }
}

impl RenderOptions {
    /// Exact depths: no noise, no quantisation, no dropout.
    pub fn exact() -> Self {
        Self {
            disparity_step_px: 0.0,
            disparity_noise_px: 0.0,
            dropout: 0.0,
            ..Self::default()
        }
    }
}

/// A cheap deterministic hash to [0, 1).
fn hash01(mut x: u64) -> f64 {
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
    x ^= x >> 33;
    x = x.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
    x ^= x >> 33;
    (x >> 11) as f64 / (1u64 << 53) as f64
}

/// Renders the depth image that a camera with `intrinsics` at `world_from_camera` sees.
pub fn render(
    scene: &Scene,
    intrinsics: &PinholeIntrinsics,
    world_from_camera: &Isometry3<f64>,
    options: &RenderOptions,
) -> DepthImage {
    let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
    let rotation = world_from_camera.rotation.to_rotation_matrix();
    let origin = world_from_camera.translation.vector;
    let mut pixels = vec![0u16; w * h];
    let robot: &[Capsule] = if scene.robot_visible {
        &scene.robot
    } else {
        &[]
    };
    for v in 0..h {
        for u in 0..w {
            let index = v * w + u;
            let ray_cam = intrinsics.ray_in_camera(u as f64, v as f64);
            // Along `dir` the parameter t is the depth z (the ray has unit z in the camera).
            let dir = rotation * ray_cam;
            let mut t = f64::INFINITY;
            for b in &scene.boxes {
                if let Some(hit) = ray_box(&origin, &dir, b) {
                    t = t.min(hit);
                }
            }
            for c in scene.capsules.iter().chain(robot) {
                if let Some(hit) = ray_capsule(&origin, &dir, c) {
                    t = t.min(hit);
                }
            }
            if !t.is_finite() || t > options.max_depth_m {
                continue;
            }
            let seed = options.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ index as u64;
            if hash01(seed) < options.dropout {
                continue;
            }
            // Sum of two uniforms: a cheap bell-shaped noise of unit sigma.
            let n = (hash01(seed ^ 0xabcd) + hash01(seed ^ 0x1234) - 1.0) * 2.449_489_7;
            let fb = options.focal_baseline_px_m;
            let mut disparity = fb / t + n * options.disparity_noise_px;
            if options.disparity_step_px > 0.0 {
                disparity =
                    (disparity / options.disparity_step_px).round() * options.disparity_step_px;
            }
            if disparity <= 0.0 {
                continue;
            }
            let z = fb / disparity;
            let raw = (z / options.depth_scale_m_per_unit).round();
            if raw >= 1.0 && raw <= f64::from(u16::MAX) {
                pixels[index] = raw as u16;
            }
        }
    }
    DepthImage::new(
        intrinsics.width,
        intrinsics.height,
        options.depth_scale_m_per_unit,
        pixels,
    )
    .expect("the renderer makes width × height pixels with a positive scale")
}
