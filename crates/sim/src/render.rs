//! Simulated depth cameras: analytic ray casting of the whole world, the arm included.
//!
//! Each primitive is moved into the camera's frame once per frame and culled to the pixel
//! rectangle its bounds project to, then intersected analytically for the pixels inside
//! (a z-buffer over primitives, not a search over primitives per pixel). Depth is the
//! optical-axis distance z, as a depth sensor reports it. The renderer owns its buffers: a
//! frame allocates nothing.

use nalgebra::{Isometry3, Vector3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use sightline_robot::Capsule;

pub use sightline_perception::{DepthImage, PinholeIntrinsics as Intrinsics};

use crate::scenario::CameraSpec;
use crate::shapes::{Body, LocalPrimitive};

/// Centred pinhole intrinsics from an image size and full fields of view (degrees).
pub fn intrinsics_from_fov(width: u32, height: u32, hfov_deg: f64, vfov_deg: f64) -> Intrinsics {
    let w = f64::from(width);
    let h = f64::from(height);
    Intrinsics {
        width,
        height,
        fx: 0.5 * w / (0.5 * hfov_deg.to_radians()).tan(),
        fy: 0.5 * h / (0.5 * vfov_deg.to_radians()).tan(),
        cx: 0.5 * (w - 1.0),
        cy: 0.5 * (h - 1.0),
    }
}

/// A depth camera's sensor model.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthSensor {
    pub intrinsics: Intrinsics,
    pub min_range_m: f64,
    pub max_range_m: f64,
    pub depth_scale_m: f64,
    pub noise_a_m: f64,
    pub noise_b_per_m: f64,
    /// Cosine of the most oblique incidence that still returns.
    pub min_incidence_cos: f64,
}

impl DepthSensor {
    pub fn from_spec(spec: &CameraSpec) -> Self {
        DepthSensor {
            intrinsics: intrinsics_from_fov(
                spec.width_px,
                spec.height_px,
                spec.hfov_deg,
                spec.vfov_deg,
            ),
            min_range_m: spec.min_range_m,
            max_range_m: spec.max_range_m,
            depth_scale_m: spec.depth_scale_m,
            noise_a_m: spec.noise_a_m,
            noise_b_per_m: spec.noise_b_per_m,
            min_incidence_cos: spec.grazing_max_deg.to_radians().cos(),
        }
    }
}

/// What a frame sees: the floor, solid bodies and the arm's capsules, all in the world.
#[derive(Debug, Clone, Copy)]
pub struct SceneView<'a> {
    pub floor_z_m: Option<f64>,
    pub bodies: &'a [Body],
    pub capsules: &'a [Capsule],
}

/// Per-frame work counters, for benchmarks and tuning.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RenderStats {
    pub primitives: u32,
    pub culled: u32,
    pub pixel_tests: u64,
}

/// A depth renderer with reusable buffers for one image size.
#[derive(Debug, Clone)]
pub struct Renderer {
    sensor: DepthSensor,
    /// Ray direction per column (x/z) and per row (y/z).
    ray_x: Vec<f64>,
    ray_y: Vec<f64>,
    /// Nearest hit's z per pixel, and the cosine of its incidence.
    depth: Vec<f32>,
    incidence: Vec<f32>,
    primitives: Vec<LocalPrimitive>,
    /// The z-buffer before the overlay bodies were drawn (see
    /// [`Renderer::render_with_overlay`]): every surface but those, metres.
    under_overlay: Vec<f32>,
    has_under_overlay: bool,
    image: DepthImage,
    stats: RenderStats,
}

impl Renderer {
    pub fn new(sensor: DepthSensor) -> Self {
        let k = sensor.intrinsics;
        let n = (k.width * k.height) as usize;
        Renderer {
            ray_x: (0..k.width).map(|u| (f64::from(u) - k.cx) / k.fx).collect(),
            ray_y: (0..k.height)
                .map(|v| (f64::from(v) - k.cy) / k.fy)
                .collect(),
            depth: vec![f32::INFINITY; n],
            incidence: vec![1.0; n],
            primitives: Vec::with_capacity(64),
            under_overlay: Vec::new(),
            has_under_overlay: false,
            image: DepthImage::zeros(k.width, k.height, sensor.depth_scale_m)
                .expect("validated sensor: non-empty image, positive depth scale"),
            sensor,
            stats: RenderStats::default(),
        }
    }

    pub fn sensor(&self) -> &DepthSensor {
        &self.sensor
    }

    /// The last rendered image.
    pub fn image(&self) -> &DepthImage {
        &self.image
    }

    pub fn stats(&self) -> RenderStats {
        self.stats
    }

    /// Renders the scene from `world_from_camera` (optical frame). `noise` draws the depth
    /// noise; `None` renders exact depth (still quantised to the depth unit).
    pub fn render<R: Rng>(
        &mut self,
        world_from_camera: &Isometry3<f64>,
        scene: &SceneView<'_>,
        noise: Option<&mut R>,
    ) -> &DepthImage {
        self.trace(world_from_camera, scene);
        self.has_under_overlay = false;
        self.finish(noise);
        &self.image
    }

    /// Renders `scene` and then `overlay` on top (one z-buffer: the image is the one
    /// [`Renderer::render`] makes of both), keeping the exact depth of the scene without
    /// the overlay for [`Renderer::depth_under_overlay_m`]. The simulator draws the target
    /// as the overlay: what remains is what can hide it.
    pub fn render_with_overlay<R: Rng>(
        &mut self,
        world_from_camera: &Isometry3<f64>,
        scene: &SceneView<'_>,
        overlay: &[Body],
        noise: Option<&mut R>,
    ) -> &DepthImage {
        self.trace(world_from_camera, scene);
        self.under_overlay.clear();
        self.under_overlay.extend_from_slice(&self.depth);
        self.has_under_overlay = true;
        let camera_from_world = world_from_camera.inverse();
        let first = self.primitives.len();
        for body in overlay {
            self.primitives
                .push(LocalPrimitive::from_body(body, &camera_from_world));
        }
        self.raster_from(first);
        self.finish(noise);
        &self.image
    }

    /// After [`Renderer::render_with_overlay`]: each pixel's exact optical-axis depth (m)
    /// of the nearest surface other than the overlay bodies, row-major; infinite where the
    /// ray meets nothing. `None` after a plain [`Renderer::render`].
    pub fn depth_under_overlay_m(&self) -> Option<&[f32]> {
        self.has_under_overlay
            .then_some(self.under_overlay.as_slice())
    }

    /// Casts every pixel's ray and keeps the nearest hit's z and incidence.
    fn trace(&mut self, world_from_camera: &Isometry3<f64>, scene: &SceneView<'_>) {
        let camera_from_world = world_from_camera.inverse();
        self.primitives.clear();
        if let Some(z) = scene.floor_z_m {
            self.primitives
                .push(LocalPrimitive::floor(z, &camera_from_world));
        }
        for body in scene.bodies {
            self.primitives
                .push(LocalPrimitive::from_body(body, &camera_from_world));
        }
        for capsule in scene.capsules {
            self.primitives
                .push(LocalPrimitive::from_capsule(capsule, &camera_from_world));
        }
        self.depth.fill(f32::INFINITY);
        self.incidence.fill(1.0);
        self.stats = RenderStats::default();
        self.raster_from(0);
    }

    /// Rasterises `primitives[first..]` into the z-buffer, counting them in the stats.
    fn raster_from(&mut self, first: usize) {
        let k = self.sensor.intrinsics;
        let frustum_half_angle = frustum_half_angle(&k);
        let max_range = self.sensor.max_range_m;
        let mut target = Target {
            depth: &mut self.depth,
            incidence: &mut self.incidence,
            ray_x: &self.ray_x,
            ray_y: &self.ray_y,
            width: k.width as usize,
        };
        for primitive in &self.primitives[first..] {
            self.stats.primitives += 1;
            let Some(rect) = screen_rect(primitive, &k, max_range, frustum_half_angle) else {
                self.stats.culled += 1;
                continue;
            };
            self.stats.pixel_tests += ((rect.1 - rect.0) * (rect.3 - rect.2)) as u64;
            raster_primitive(&mut target, rect, primitive);
        }
    }

    /// Applies holes, noise, range limits and quantisation.
    fn finish<R: Rng>(&mut self, noise: Option<&mut R>) {
        let s = &self.sensor;
        let min_cos = s.min_incidence_cos as f32;
        let scale = 1.0 / s.depth_scale_m;
        let noisy = s.noise_a_m > 0.0 || s.noise_b_per_m > 0.0;
        // A fast generator for the per-pixel draws, seeded from the caller's stream.
        let mut fast = match noise {
            Some(rng) if noisy => Some(SmallRng::from_rng(rng)),
            _ => None,
        };
        for ((out, &z), &cos) in self
            .image
            .pixels_mut()
            .iter_mut()
            .zip(self.depth.iter())
            .zip(self.incidence.iter())
        {
            if !z.is_finite() || cos < min_cos {
                *out = 0;
                continue;
            }
            let mut z = f64::from(z);
            if let Some(rng) = fast.as_mut() {
                let sigma = s.noise_a_m + s.noise_b_per_m * z * z;
                let n: f64 = rng.sample(StandardNormal);
                z += sigma * n;
            }
            *out = if z < s.min_range_m || z > s.max_range_m {
                0
            } else {
                (z * scale).round().min(f64::from(u16::MAX)) as u16
            };
        }
    }
}

/// The pixel rectangle `[u0, u1) × [v0, v1)` a primitive can cover, or `None` when it is
/// entirely behind the camera, beyond range or outside the image.
pub(crate) fn screen_rect(
    primitive: &LocalPrimitive,
    k: &Intrinsics,
    max_range_m: f64,
    frustum_half_angle_rad: f64,
) -> Option<(usize, usize, usize, usize)> {
    let full = Some((0, k.width as usize, 0, k.height as usize));
    // A convex solid around the camera is never entered by its rays.
    if primitive.contains_origin() {
        return None;
    }
    let Some((lo, hi)) = primitive.bounds() else {
        return full;
    };
    // The cone of directions towards the bounding sphere misses the frustum's cone.
    let centre = 0.5 * (lo + hi);
    let radius = 0.5 * (hi - lo).norm();
    let distance = centre.norm();
    if distance > radius {
        let off_axis = (centre.z / distance).clamp(-1.0, 1.0).acos();
        let spread = (radius / distance).asin();
        if off_axis - spread > frustum_half_angle_rad {
            return None;
        }
    }
    // Wholly behind the camera, or every point beyond range (its z exceeds it).
    if hi.z <= 0.0 || lo.z > max_range_m {
        return None;
    }
    // Straddling the camera plane: no finite projection; test every pixel.
    const NEAR: f64 = 1e-3;
    if lo.z < NEAR {
        return full;
    }
    // The box is convex and in front, so its projection lies within its corners'.
    let mut umin = f64::INFINITY;
    let mut umax = f64::NEG_INFINITY;
    let mut vmin = f64::INFINITY;
    let mut vmax = f64::NEG_INFINITY;
    for &x in &[lo.x, hi.x] {
        for &z in &[lo.z, hi.z] {
            let u = k.fx * x / z + k.cx;
            umin = umin.min(u);
            umax = umax.max(u);
        }
    }
    for &y in &[lo.y, hi.y] {
        for &z in &[lo.z, hi.z] {
            let v = k.fy * y / z + k.cy;
            vmin = vmin.min(v);
            vmax = vmax.max(v);
        }
    }
    let w = f64::from(k.width);
    let h = f64::from(k.height);
    if umax < 0.0 || vmax < 0.0 || umin > w - 1.0 || vmin > h - 1.0 {
        return None;
    }
    let u0 = umin.floor().max(0.0) as usize;
    let u1 = (umax.ceil() + 1.0).min(w) as usize;
    let v0 = vmin.floor().max(0.0) as usize;
    let v1 = (vmax.ceil() + 1.0).min(h) as usize;
    (u0 < u1 && v0 < v1).then_some((u0, u1, v0, v1))
}

/// The largest angle between the optical axis and a pixel's ray (at the image corners).
pub(crate) fn frustum_half_angle(k: &Intrinsics) -> f64 {
    let corners = [
        (0.0, 0.0),
        (f64::from(k.width) - 1.0, 0.0),
        (0.0, f64::from(k.height) - 1.0),
        (f64::from(k.width) - 1.0, f64::from(k.height) - 1.0),
    ];
    corners
        .iter()
        .map(|&(u, v)| {
            let x = (u - k.cx) / k.fx;
            let y = (v - k.cy) / k.fy;
            (x * x + y * y).sqrt().atan()
        })
        .fold(0.0, f64::max)
        // Half a pixel of slack for the corner pixels' own extent.
        + 0.5 / k.fx.min(k.fy)
}

/// The z-buffer and the per-pixel ray table a primitive is rasterised into.
struct Target<'a> {
    depth: &'a mut [f32],
    incidence: &'a mut [f32],
    ray_x: &'a [f64],
    ray_y: &'a [f64],
    width: usize,
}

impl Target<'_> {
    /// Runs `kernel(x, y, nearest_so_far) -> Some((z, cos_incidence))` (only for nearer
    /// hits) over the rectangle. Monomorphised per primitive kind, so the inner loop has no
    /// dispatch.
    #[inline(always)]
    fn raster<F: Fn(f64, f64, f64) -> Option<(f64, f64)>>(
        &mut self,
        (u0, u1, v0, v1): (usize, usize, usize, usize),
        kernel: F,
    ) {
        for v in v0..v1 {
            let y = self.ray_y[v];
            let row = v * self.width;
            let depth = &mut self.depth[row + u0..row + u1];
            let incidence = &mut self.incidence[row + u0..row + u1];
            for ((x, z_out), cos_out) in self.ray_x[u0..u1]
                .iter()
                .zip(depth.iter_mut())
                .zip(incidence.iter_mut())
            {
                if let Some((z, cos)) = kernel(*x, y, f64::from(*z_out)) {
                    *z_out = z as f32;
                    *cos_out = cos as f32;
                }
            }
        }
    }
}

/// The cosine of incidence between the ray `d` (with `dd = d·d`) and a unit normal.
#[inline(always)]
fn incidence(n_dot_d: f64, dd: f64) -> f64 {
    n_dot_d.abs() / dd.sqrt()
}

/// Nearer entry of the ray (x, y, 1) into a sphere: constants `c` and `c·c − r²`.
#[inline(always)]
fn sphere_kernel(
    x: f64,
    y: f64,
    nearest: f64,
    c: &Vector3<f64>,
    cc_r2: f64,
    inv_r: f64,
) -> Option<(f64, f64)> {
    let dd = x * x + y * y + 1.0;
    let b = c.x * x + c.y * y + c.z;
    let h = b * b - dd * cc_r2;
    if h < 0.0 {
        return None;
    }
    let t = (b - h.sqrt()) / dd;
    if t <= 0.0 || t >= nearest {
        return None;
    }
    // n = (t d − c) / r; n·d = (t dd − b) / r.
    Some((t, incidence((t * dd - b) * inv_r, dd)))
}

fn raster_primitive(
    target: &mut Target<'_>,
    rect: (usize, usize, usize, usize),
    primitive: &LocalPrimitive,
) {
    match *primitive {
        LocalPrimitive::Plane { normal, offset_m } => target.raster(rect, |x, y, nearest| {
            let nd = normal.x * x + normal.y * y + normal.z;
            if nd > -1e-12 {
                return None;
            }
            let t = offset_m / nd;
            if t <= 0.0 || t >= nearest {
                return None;
            }
            Some((t, incidence(nd, x * x + y * y + 1.0)))
        }),
        LocalPrimitive::Sphere { centre, radius_m } => {
            let cc_r2 = centre.norm_squared() - radius_m * radius_m;
            let inv_r = 1.0 / radius_m;
            target.raster(rect, |x, y, nearest| {
                sphere_kernel(x, y, nearest, &centre, cc_r2, inv_r)
            })
        }
        LocalPrimitive::Capsule { a, b, radius_m } => {
            let ba = b - a;
            let oa = -a;
            let baba = ba.norm_squared();
            let baoa = ba.dot(&oa);
            let oaoa = oa.norm_squared();
            let r2 = radius_m * radius_m;
            let qc = baba * oaoa - baoa * baoa - r2 * baba;
            let inv_r = 1.0 / radius_m;
            let cap_a = a.norm_squared() - r2;
            let cap_b = b.norm_squared() - r2;
            let degenerate = baba < 1e-18;
            target.raster(rect, |x, y, nearest| {
                if degenerate {
                    return sphere_kernel(x, y, nearest, &a, cap_a, inv_r);
                }
                let dd = x * x + y * y + 1.0;
                let bard = ba.x * x + ba.y * y + ba.z;
                let rdoa = oa.x * x + oa.y * y + oa.z;
                let qa = baba * dd - bard * bard;
                if qa > 1e-12 * baba * dd {
                    let qb = baba * rdoa - baoa * bard;
                    let h = qb * qb - qa * qc;
                    if h < 0.0 {
                        return None;
                    }
                    let t = (-qb - h.sqrt()) / qa;
                    let s = baoa + t * bard;
                    if s > 0.0 && s < baba {
                        if t <= 0.0 || t >= nearest {
                            return None;
                        }
                        // n = (t d − a − ba s/baba) / r; n·d = (t dd − a·d − bard s/baba) / r.
                        let ad = a.x * x + a.y * y + a.z;
                        let nd = (t * dd - ad - bard * s / baba) * inv_r;
                        return Some((t, incidence(nd, dd)));
                    }
                    return if s <= 0.0 {
                        sphere_kernel(x, y, nearest, &a, cap_a, inv_r)
                    } else {
                        sphere_kernel(x, y, nearest, &b, cap_b, inv_r)
                    };
                }
                // Along the axis: either cap may be the nearer.
                let hit_a = sphere_kernel(x, y, nearest, &a, cap_a, inv_r);
                let nearer = hit_a.map_or(nearest, |h| h.0);
                sphere_kernel(x, y, nearer, &b, cap_b, inv_r).or(hit_a)
            })
        }
        LocalPrimitive::Box {
            rotation_box_from_frame: r,
            origin_in_box: o,
            half_extents_m: half,
        } => {
            let c0 = r.column(0).into_owned();
            let c1 = r.column(1).into_owned();
            let c2 = r.column(2).into_owned();
            target.raster(rect, |x, y, nearest| {
                let d = c0 * x + c1 * y + c2;
                let (t_near, axis) = crate::shapes::slab(&o, &d, &half)?;
                if t_near >= nearest {
                    return None;
                }
                // The rotation keeps d·d and n·d, so the box frame serves.
                Some((t_near, incidence(d[axis], x * x + y * y + 1.0)))
            })
        }
    }
}

/// The optical frame of a camera at `eye` looking at `look_at`, its image "up" (−y) as close
/// to world +z as possible.
pub fn look_at(eye: &nalgebra::Point3<f64>, look_at: &nalgebra::Point3<f64>) -> Isometry3<f64> {
    let z = (look_at - eye)
        .try_normalize(1e-12)
        .unwrap_or_else(Vector3::x);
    let up = if z.cross(&Vector3::z()).norm() < 1e-6 {
        Vector3::y()
    } else {
        Vector3::z()
    };
    // x right = z × up (pointing right in the image), y down = z × x.
    let x = z.cross(&up).normalize();
    let y = z.cross(&x);
    let rotation = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        eye.coords.into(),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

#[cfg(test)]
mod tests {
    use nalgebra::Point3;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::shapes::Shape;

    fn sensor(width: u32, height: u32) -> DepthSensor {
        DepthSensor {
            intrinsics: intrinsics_from_fov(width, height, 70.0, 55.0),
            min_range_m: 0.25,
            max_range_m: 6.0,
            depth_scale_m: 0.001,
            noise_a_m: 0.0,
            noise_b_per_m: 0.0,
            min_incidence_cos: 80f64.to_radians().cos(),
        }
    }

    fn px(image: &DepthImage, u: usize, v: usize) -> u16 {
        image.pixels()[v * image.width() as usize + u]
    }

    /// Brute-force reference: every primitive for every pixel, no culling.
    fn reference(
        renderer: &Renderer,
        world_from_camera: &Isometry3<f64>,
        scene: &SceneView<'_>,
    ) -> Vec<f32> {
        let cam = world_from_camera.inverse();
        let mut prims = Vec::new();
        if let Some(z) = scene.floor_z_m {
            prims.push(LocalPrimitive::floor(z, &cam));
        }
        prims.extend(
            scene
                .bodies
                .iter()
                .map(|b| LocalPrimitive::from_body(b, &cam)),
        );
        prims.extend(
            scene
                .capsules
                .iter()
                .map(|c| LocalPrimitive::from_capsule(c, &cam)),
        );
        let k = renderer.sensor.intrinsics;
        let mut out = vec![f32::INFINITY; (k.width * k.height) as usize];
        for v in 0..k.height as usize {
            for u in 0..k.width as usize {
                let d = Vector3::new(renderer.ray_x[u], renderer.ray_y[v], 1.0);
                for p in &prims {
                    if let Some(hit) = p.intersect(&d) {
                        let i = v * k.width as usize + u;
                        out[i] = out[i].min(hit.t as f32);
                    }
                }
            }
        }
        out
    }

    fn scene_bodies() -> (Vec<Body>, Vec<Capsule>) {
        let bodies = vec![
            Body {
                shape: Shape::Sphere { radius_m: 0.3 },
                world_from_body: Isometry3::translation(0.5, 0.2, 1.0),
            },
            Body {
                shape: Shape::Box {
                    half_extents_m: Vector3::new(0.2, 0.3, 0.4),
                },
                world_from_body: Isometry3::from_parts(
                    Vector3::new(-0.4, -0.3, 0.4).into(),
                    nalgebra::UnitQuaternion::from_euler_angles(0.2, 0.1, 0.7),
                ),
            },
            Body {
                shape: Shape::Capsule {
                    radius_m: 0.2,
                    half_length_m: 0.6,
                },
                world_from_body: Isometry3::translation(2.0, 0.0, 0.8),
            },
        ];
        let capsules = vec![Capsule {
            a: Point3::new(0.0, -0.5, 0.5),
            b: Point3::new(0.3, 0.8, 1.2),
            radius_m: 0.07,
        }];
        (bodies, capsules)
    }

    #[test]
    fn culled_rendering_equals_brute_force() {
        let (bodies, capsules) = scene_bodies();
        let scene = SceneView {
            floor_z_m: Some(0.0),
            bodies: &bodies,
            capsules: &capsules,
        };
        let mut renderer = Renderer::new(sensor(160, 120));
        for (eye, target) in [
            (Point3::new(-2.5, 0.3, 1.5), Point3::new(0.3, 0.0, 0.6)),
            (Point3::new(0.4, -2.0, 2.5), Point3::new(0.0, 0.3, 0.5)),
            // Inside the sphere's bounds: the straddling path.
            (Point3::new(0.5, 0.2, 1.45), Point3::new(0.5, 1.2, 1.45)),
        ] {
            let pose = look_at(&eye, &target);
            let expected = reference(&renderer, &pose, &scene);
            renderer.trace(&pose, &scene);
            let mut mismatched = 0;
            for (got, want) in renderer.depth.iter().zip(&expected) {
                match (got.is_finite(), want.is_finite()) {
                    (true, true) => {
                        assert!((got - want).abs() < 1e-5, "{got} vs {want} from {eye}")
                    }
                    (false, false) => {}
                    _ => mismatched += 1,
                }
            }
            // Hit or miss may differ only where a ray grazes a silhouette.
            assert!(mismatched <= 2, "{mismatched} pixels differ from {eye}");
            assert!(renderer.stats().pixel_tests < 160 * 120 * 5);
        }
    }

    /// A wall whose near face is 2 m along +y.
    fn wall_at_two_metres() -> Body {
        Body {
            shape: Shape::Box {
                half_extents_m: Vector3::new(5.0, 0.05, 5.0),
            },
            world_from_body: Isometry3::translation(0.0, 2.05, 0.0),
        }
    }

    #[test]
    fn a_wall_at_two_metres_reads_two_metres_and_the_floor_is_culled_at_range() {
        let wall = [wall_at_two_metres()];
        let scene = SceneView {
            floor_z_m: None,
            bodies: &wall,
            capsules: &[],
        };
        let mut renderer = Renderer::new(sensor(64, 48));
        let pose = look_at(&Point3::new(0.0, 0.0, 0.0), &Point3::new(0.0, 1.0, 0.0));
        let image = renderer.render::<ChaCha8Rng>(&pose, &scene, None).clone();
        // The centre pixel looks straight at the wall: z = 2.000 m.
        assert_eq!(px(&image, 32, 24), 2000);
        // Off-axis pixels still report z (not ray length): the wall is a plane z = 2.
        assert_eq!(px(&image, 0, 0), 2000);
        // Beyond range: nothing.
        let far = [Body {
            world_from_body: Isometry3::translation(0.0, 7.05, 0.0),
            ..wall[0]
        }];
        let scene = SceneView {
            bodies: &far,
            ..scene
        };
        let image = renderer.render::<ChaCha8Rng>(&pose, &scene, None);
        assert!(image.pixels().iter().all(|&p| p == 0));
        assert_eq!(renderer.stats().culled, 1);
    }

    #[test]
    fn grazing_surfaces_leave_holes_and_near_surfaces_read_zero() {
        // Looking along a floor 0.3 m below: far floor pixels are at grazing incidence.
        let scene = SceneView {
            floor_z_m: Some(-0.3),
            bodies: &[],
            capsules: &[],
        };
        let mut renderer = Renderer::new(sensor(64, 48));
        let pose = look_at(&Point3::new(0.0, 0.0, 0.0), &Point3::new(0.0, 1.0, 0.0));
        let image = renderer.render::<ChaCha8Rng>(&pose, &scene, None).clone();
        // The bottom row sees the floor at z = 0.3 / (y/z), steep enough to return.
        let k = renderer.sensor().intrinsics;
        let slope = |v: f64| (v - k.cy) / k.fy;
        let expected_mm = 300.0 / slope(47.0);
        assert!((f64::from(px(&image, 32, 47)) - expected_mm).abs() <= 1.0);
        // Row 28 sees the floor about 3 m away (in range) at about 5.6° incidence: a hole.
        assert!(0.3 / slope(28.0) < 6.0 && slope(28.0) < 80f64.to_radians().cos());
        assert_eq!(px(&image, 32, 28), 0);
        // Above the horizon: no floor.
        assert_eq!(px(&image, 32, 10), 0);
        // A sphere 0.2 m away is closer than the minimum range: zero.
        let near = [Body {
            shape: Shape::Sphere { radius_m: 0.05 },
            world_from_body: Isometry3::translation(0.0, 0.2, 0.0),
        }];
        let scene = SceneView {
            floor_z_m: None,
            bodies: &near,
            capsules: &[],
        };
        let image = renderer.render::<ChaCha8Rng>(&pose, &scene, None);
        assert_eq!(px(image, 32, 24), 0);
    }

    #[test]
    fn noise_has_the_configured_spread_and_follows_the_seed() {
        let wall = [wall_at_two_metres()];
        let scene = SceneView {
            floor_z_m: None,
            bodies: &wall,
            capsules: &[],
        };
        let mut s = sensor(64, 48);
        s.noise_a_m = 0.002;
        s.noise_b_per_m = 0.002; // sigma at 2 m = 0.002 + 0.008 = 0.010
        let mut renderer = Renderer::new(s);
        let pose = look_at(&Point3::new(0.0, 0.0, 0.0), &Point3::new(0.0, 1.0, 0.0));
        let a = renderer
            .render(&pose, &scene, Some(&mut ChaCha8Rng::seed_from_u64(1)))
            .clone();
        let b = renderer
            .render(&pose, &scene, Some(&mut ChaCha8Rng::seed_from_u64(1)))
            .clone();
        let c = renderer
            .render(&pose, &scene, Some(&mut ChaCha8Rng::seed_from_u64(2)))
            .clone();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let values: Vec<f64> = a.pixels().iter().map(|&p| f64::from(p) * 0.001).collect();
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!((mean - 2.0).abs() < 0.002, "mean {mean}");
        assert!((sd - 0.010).abs() < 0.0015, "sd {sd}");
    }

    #[test]
    fn look_at_points_the_optical_axis_and_keeps_up_up() {
        let pose = look_at(&Point3::new(0.6, 1.3, 2.0), &Point3::new(-1.0, 1.4, 1.2));
        let z = pose.rotation * Vector3::z();
        let expected = (Point3::new(-1.0, 1.4, 1.2) - Point3::new(0.6, 1.3, 2.0)).normalize();
        assert!((z - expected).norm() < 1e-12);
        // Image y (down) points downwards in the world.
        assert!((pose.rotation * Vector3::y()).z < 0.0);
        assert!((pose.rotation * Vector3::x()).z.abs() < 1e-12);
    }
}
