//! Colour pictures of the simulated world, for people: the floor (a checker), the pedestal,
//! the people, the tagged target cube (its AprilTag faces), the arm's collision capsules
//! and the wrist camera's view cone, from any viewpoint.
//!
//! The same analytic ray casting as the depth cameras ([`crate::render`]): each solid is
//! moved into the camera's frame once ([`LocalPrimitive`]), culled to the pixel rectangle
//! its bounds project to, and intersected for the pixels inside, keeping the nearest hit.
//! Then each pixel is shaded: its surface's colour (the checker cell, the tag's cell,
//! as [`sightline_fiducial::draw_target`] draws the target's tags), Lambert's cosine law
//! under one directional light plus an ambient term, no shadows; where nothing is hit, a
//! sky gradient. The view cone is translucent: its colour is blended in by the length of
//! the ray inside it, up to the nearest surface (the target itself is left untinted, so
//! that its tags keep their colours). Shading is done in linear light and
//! encoded as sRGB; supersampling (a box filter over `n × n` rays per pixel) smooths the
//! edges. Nothing is random: the same scene and viewpoint give the same image.

use nalgebra::{Isometry3, Point3, Vector3};
use sightline_fiducial::{
    CameraIntrinsics, Exposure, FiducialError, GrayImage, Lighting, RenderOptions, TargetLayout,
    draw_target,
};
use sightline_robot::Capsule;

use crate::render::{Intrinsics, frustum_half_angle, look_at, screen_rect};
use crate::scenario::ScenarioFile;
use crate::shapes::{Body, LocalPrimitive, Shape};
use crate::simulation::Simulation;

/// The largest image side, in pixels, before supersampling.
pub const MAX_SIDE_PX: u32 = 8192;
/// The most rays per pixel side.
pub const MAX_SUPERSAMPLING: u32 = 4;

/// Why a picture cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum ColourError {
    #[error("colour camera: {0}")]
    BadCamera(String),
    #[error("colour options: {0}")]
    BadOptions(String),
    #[error("the target's tags: {0}")]
    Tags(#[from] FiducialError),
}

/// An 8-bit sRGB image, row-major, three bytes a pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ColourImage {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl ColourImage {
    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Every pixel's red, green and blue, row by row.
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }

    /// One pixel, or `None` outside the image.
    pub fn pixel(&self, u: u32, v: u32) -> Option<[u8; 3]> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let i = 3 * (v as usize * self.width as usize + u as usize);
        Some([self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]])
    }
}

/// What a pixel sees (at its central ray).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    Sky,
    Floor,
    /// A static solid (the pedestal), by its index in [`ColourScene::statics`].
    Static(u32),
    /// A person, by index in [`ColourScene::people`].
    Person(u32),
    /// An arm capsule, by index in [`ColourScene::arm`].
    Arm(u32),
    Target,
}

/// The colours of everything drawn (sRGB).
#[derive(Debug, Clone, PartialEq)]
pub struct Palette {
    /// The sky straight up, and at the horizon.
    pub sky_zenith: [u8; 3],
    pub sky_horizon: [u8; 3],
    /// The floor's checker: the cell containing the world's origin's +x+y corner first.
    pub floor: [[u8; 3]; 2],
    pub checker_m: f64,
    pub statics: [u8; 3],
    /// People, in turn by index.
    pub people: Vec<[u8; 3]>,
    /// The arm's capsules, in turn by the index of the link they belong to.
    pub arm_links: Vec<[u8; 3]>,
    /// The target cube where no tag is drawn (and everywhere with tags off).
    pub target: [u8; 3],
    /// The tags' black and white cells.
    pub tag_black: [u8; 3],
    pub tag_white: [u8; 3],
    pub view_cone: [u8; 3],
    /// The view cone's opacity where a ray crosses much of it (0 to 1).
    pub view_cone_opacity: f64,
}

impl Default for Palette {
    fn default() -> Self {
        Palette {
            sky_zenith: [150, 182, 220],
            sky_horizon: [228, 233, 240],
            floor: [[214, 212, 206], [168, 170, 174]],
            checker_m: 0.5,
            statics: [96, 100, 110],
            people: vec![
                [52, 104, 196],
                [150, 78, 176],
                [30, 150, 136],
                [196, 64, 72],
            ],
            // KUKA orange and a light grey, link by link.
            arm_links: vec![[236, 118, 24], [208, 210, 214]],
            target: [56, 176, 84],
            tag_black: [22, 22, 24],
            tag_white: [246, 246, 242],
            view_cone: [255, 214, 40],
            view_cone_opacity: 0.5,
        }
    }
}

/// The light: one directional light plus ambient, in linear units (1 = the albedo).
#[derive(Debug, Clone, PartialEq)]
pub struct Light {
    /// From a surface towards the light, in the world (need not be unit).
    pub towards_light_in_world: Vector3<f64>,
    pub ambient: f64,
    pub diffuse: f64,
    /// The floor fades into the horizon's colour over this distance from the camera
    /// (`exp(-d / fog)`); `None`: no fading.
    pub fog_distance_m: Option<f64>,
}

impl Default for Light {
    fn default() -> Self {
        Light {
            towards_light_in_world: Vector3::new(-0.35, -0.55, 1.0),
            ambient: 0.3,
            diffuse: 0.75,
            fog_distance_m: Some(18.0),
        }
    }
}

/// How pictures are made.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourOptions {
    pub palette: Palette,
    pub light: Light,
    /// Rays per pixel side (1 to [`MAX_SUPERSAMPLING`]).
    pub supersampling: u32,
    /// Draw the target's AprilTag cells on its faces (when the scene gives its layout).
    pub tag_textures: bool,
}

impl Default for ColourOptions {
    fn default() -> Self {
        ColourOptions {
            palette: Palette::default(),
            light: Light::default(),
            supersampling: 2,
            tag_textures: true,
        }
    }
}

impl ColourOptions {
    pub fn validate(&self) -> Result<(), ColourError> {
        let bad = |what: String| Err(ColourError::BadOptions(what));
        if !(1..=MAX_SUPERSAMPLING).contains(&self.supersampling) {
            return bad(format!(
                "supersampling {} outside 1..={MAX_SUPERSAMPLING}",
                self.supersampling
            ));
        }
        let p = &self.palette;
        if !(p.checker_m.is_finite() && p.checker_m > 0.0) {
            return bad(format!("checker_m {} must be positive", p.checker_m));
        }
        if p.people.is_empty() || p.arm_links.is_empty() {
            return bad("the palette needs at least one person and one arm colour".to_owned());
        }
        if !(0.0..=1.0).contains(&p.view_cone_opacity) {
            return bad(format!(
                "view_cone_opacity {} outside 0..=1",
                p.view_cone_opacity
            ));
        }
        let l = &self.light;
        let dir_ok = l.towards_light_in_world.iter().all(|v| v.is_finite())
            && l.towards_light_in_world.norm() > 1e-9;
        if !dir_ok {
            return bad("the light's direction must be finite and non-zero".to_owned());
        }
        for (what, v) in [("ambient", l.ambient), ("diffuse", l.diffuse)] {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                return bad(format!("light {what} {v} outside 0..=10"));
            }
        }
        if let Some(f) = l.fog_distance_m
            && !(f.is_finite() && f > 0.0)
        {
            return bad(format!("fog distance {f} must be positive"));
        }
        Ok(())
    }
}

/// The target cube and, for its faces' tags, its layout.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourTarget {
    pub world_from_target: Isometry3<f64>,
    pub edge_m: f64,
    pub layout: Option<TargetLayout>,
}

impl ColourTarget {
    pub fn body(&self) -> Body {
        Body {
            shape: Shape::Box {
                half_extents_m: Vector3::repeat(0.5 * self.edge_m),
            },
            world_from_body: self.world_from_target,
        }
    }
}

/// A translucent cone from `apex` (the camera) to a disk of `base_radius_m` around
/// `base_centre` (the target), square to the axis: the planner's view cone Λ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewCone {
    pub apex: Point3<f64>,
    pub base_centre: Point3<f64>,
    pub base_radius_m: f64,
}

/// Everything a picture shows, in the world.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ColourScene {
    pub floor_z_m: Option<f64>,
    pub statics: Vec<Body>,
    pub people: Vec<Body>,
    pub arm: Vec<Capsule>,
    /// The link index of each arm capsule (its colour); shorter than `arm`: link 0.
    pub arm_links: Vec<usize>,
    pub target: Option<ColourTarget>,
    pub view_cone: Option<ViewCone>,
}

impl ColourScene {
    /// The simulation's world now: floor, pedestal, people, the target (with the scenario's
    /// tag layout) and the arm's capsules where forward kinematics puts them; no view cone
    /// (see [`ViewCone`], [`Simulation::world_from_wrist_camera`]).
    pub fn from_simulation(sim: &Simulation) -> Result<ColourScene, ColourError> {
        let world = sim.world();
        let layout = sim
            .scenario()
            .detection
            .rendered
            .layout(world.target.edge_m)?;
        Ok(ColourScene {
            floor_z_m: Some(world.floor_z_m),
            statics: world.statics.clone(),
            people: world.obstacles.iter().map(|o| o.body).collect(),
            arm: sim.arm_capsules().to_vec(),
            arm_links: sim.model().capsules().iter().map(|c| c.link).collect(),
            target: Some(ColourTarget {
                world_from_target: world.target.world_from_target(),
                edge_m: world.target.edge_m,
                layout: Some(layout),
            }),
            view_cone: None,
        })
    }
}

/// Centred pinhole intrinsics with square pixels: `hfov_deg` across the width.
pub fn square_pixel_intrinsics(width: u32, height: u32, hfov_deg: f64) -> Intrinsics {
    let w = f64::from(width);
    let h = f64::from(height);
    let f = 0.5 * w / (0.5 * hfov_deg.to_radians()).tan();
    Intrinsics {
        width,
        height,
        fx: f,
        fy: f,
        cx: 0.5 * (w - 1.0),
        cy: 0.5 * (h - 1.0),
    }
}

/// The horizontal field of view of [`overview_pose`], degrees.
pub const OVERVIEW_HFOV_DEG: f64 = 48.0;

/// A third-person viewpoint (optical frame) that sees the arm, the people's crossing band
/// and the target: from above and behind the arm's left (world −x, −y), looking at the
/// middle of the line from the arm's base to the centre of the target's box, so that the
/// line of sight runs across the picture above the people's heads.
pub fn overview_pose(file: &ScenarioFile) -> Isometry3<f64> {
    let base = file.base_in_world();
    let (lo, hi) = file.target_box();
    let target = Point3::from(0.5 * (lo + hi));
    let look = nalgebra::center(&base, &target);
    let eye = look + Vector3::new(-2.6, -1.65, 2.7);
    look_at(&eye, &look)
}

/// sRGB (0–255) to linear light (0–1).
pub fn srgb_to_linear(c: u8) -> f64 {
    let c = f64::from(c) / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear light (clamped to 0–1) to sRGB (0–255), rounded.
pub fn linear_to_srgb(v: f64) -> u8 {
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let c = if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    (255.0 * c).round().clamp(0.0, 255.0) as u8
}

fn linear(c: [u8; 3]) -> Vector3<f64> {
    Vector3::new(
        srgb_to_linear(c[0]),
        srgb_to_linear(c[1]),
        srgb_to_linear(c[2]),
    )
}

/// No primitive hit.
const NONE: u32 = u32::MAX;

/// The view cone in the camera's frame.
#[derive(Debug, Clone, Copy)]
struct LocalCone {
    apex: Vector3<f64>,
    axis: Vector3<f64>,
    length_m: f64,
    cos2: f64,
}

impl LocalCone {
    fn new(cone: &ViewCone, camera_from_world: &Isometry3<f64>) -> Option<LocalCone> {
        let apex = (camera_from_world * cone.apex).coords;
        let base = (camera_from_world * cone.base_centre).coords;
        let along = base - apex;
        let length_m = along.norm();
        if !(length_m > 1e-9 && cone.base_radius_m.is_finite() && cone.base_radius_m > 0.0) {
            return None;
        }
        let r = cone.base_radius_m;
        Some(LocalCone {
            apex,
            axis: along / length_m,
            length_m,
            cos2: length_m * length_m / (length_m * length_m + r * r),
        })
    }

    /// Length (in units of `|d|`'s ray parameter times `|d|`: metres) of the ray `t d`,
    /// `0 < t < t_max`, inside the solid cone.
    fn path_length_m(&self, d: &Vector3<f64>, t_max: f64) -> f64 {
        // w = t d − apex; s = w·axis; inside: s >= 0, s <= length, s² >= cos² |w|².
        let dv = d.dot(&self.axis);
        let av = self.apex.dot(&self.axis);
        let dd = d.dot(d);
        let da = d.dot(&self.apex);
        let aa = self.apex.dot(&self.apex);
        let qa = dv * dv - self.cos2 * dd;
        let qb = -dv * av + self.cos2 * da; // half the linear coefficient
        let qc = av * av - self.cos2 * aa;
        let mut pieces = [(0.0, 0.0); 2];
        let mut n = 0;
        let eps = 1e-14 * dd.max(1e-300);
        if qa.abs() <= eps {
            if qb.abs() <= eps {
                return 0.0;
            }
            let root = -qc / (2.0 * qb);
            pieces[0] = if qb > 0.0 {
                (root, f64::INFINITY)
            } else {
                (f64::NEG_INFINITY, root)
            };
            n = 1;
        } else {
            let disc = qb * qb - qa * qc;
            if disc < 0.0 {
                if qa > 0.0 {
                    pieces[0] = (f64::NEG_INFINITY, f64::INFINITY);
                    n = 1;
                }
            } else {
                let h = disc.sqrt();
                let (r1, r2) = {
                    let a = (-qb - h) / qa;
                    let b = (-qb + h) / qa;
                    if a < b { (a, b) } else { (b, a) }
                };
                if qa > 0.0 {
                    pieces[0] = (f64::NEG_INFINITY, r1);
                    pieces[1] = (r2, f64::INFINITY);
                    n = 2;
                } else {
                    pieces[0] = (r1, r2);
                    n = 1;
                }
            }
        }
        // The slab 0 <= s <= length along the axis, and the ray's own span.
        let (mut lo, mut hi) = (0.0_f64, t_max);
        if dv.abs() <= 1e-15 {
            if -av < 0.0 || -av > self.length_m {
                return 0.0;
            }
        } else {
            let t0 = av / dv;
            let t1 = (self.length_m + av) / dv;
            let (a, b) = if t0 < t1 { (t0, t1) } else { (t1, t0) };
            lo = lo.max(a);
            hi = hi.min(b);
        }
        let mut length = 0.0;
        for &(a, b) in &pieces[..n] {
            let a = a.max(lo);
            let b = b.min(hi);
            if b > a {
                length += b - a;
            }
        }
        length * dd.sqrt()
    }
}

/// Makes colour pictures of one size, reusing its buffers.
#[derive(Debug)]
pub struct ColourRenderer {
    intrinsics: Intrinsics,
    options: ColourOptions,
    /// The supersampled camera.
    k: Intrinsics,
    ray_x: Vec<f64>,
    ray_y: Vec<f64>,
    depth: Vec<f64>,
    hit: Vec<u32>,
    primitives: Vec<(LocalPrimitive, Surface)>,
    linear: Vec<[f32; 3]>,
    tags: Option<GrayImage>,
    image: ColourImage,
}

impl ColourRenderer {
    /// A renderer for pictures of `intrinsics`' size (the camera's optical frame: z
    /// forward, x right, y down).
    pub fn new(intrinsics: Intrinsics, options: ColourOptions) -> Result<Self, ColourError> {
        options.validate()?;
        let k = intrinsics;
        if k.width == 0 || k.height == 0 || k.width > MAX_SIDE_PX || k.height > MAX_SIDE_PX {
            return Err(ColourError::BadCamera(format!(
                "image size {}x{} outside 1x1..{MAX_SIDE_PX}x{MAX_SIDE_PX}",
                k.width, k.height
            )));
        }
        let finite = [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite());
        if !(finite && k.fx > 0.0 && k.fy > 0.0) {
            return Err(ColourError::BadCamera(format!(
                "focal lengths must be positive and every value finite (fx {}, fy {}, cx {}, cy {})",
                k.fx, k.fy, k.cx, k.cy
            )));
        }
        let s = options.supersampling;
        let sf = f64::from(s);
        // Sub-pixel (i, j) of pixel (u, v) sits at u + (i + 0.5) / s − 0.5.
        let fine = Intrinsics {
            width: k.width * s,
            height: k.height * s,
            fx: k.fx * sf,
            fy: k.fy * sf,
            cx: (k.cx + 0.5) * sf - 0.5,
            cy: (k.cy + 0.5) * sf - 0.5,
        };
        let n = (fine.width * fine.height) as usize;
        Ok(ColourRenderer {
            intrinsics,
            ray_x: (0..fine.width)
                .map(|u| (f64::from(u) - fine.cx) / fine.fx)
                .collect(),
            ray_y: (0..fine.height)
                .map(|v| (f64::from(v) - fine.cy) / fine.fy)
                .collect(),
            depth: vec![f64::INFINITY; n],
            hit: vec![NONE; n],
            primitives: Vec::with_capacity(64),
            linear: vec![[0.0; 3]; n],
            tags: None,
            image: ColourImage {
                width: k.width,
                height: k.height,
                rgb: vec![0; 3 * (k.width * k.height) as usize],
            },
            k: fine,
            options,
        })
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    pub fn options(&self) -> &ColourOptions {
        &self.options
    }

    /// The last picture.
    pub fn image(&self) -> &ColourImage {
        &self.image
    }

    /// What the central ray of pixel (u, v) met in the last picture (`None` outside the
    /// image).
    pub fn surface_at(&self, u: u32, v: u32) -> Option<Surface> {
        if u >= self.intrinsics.width || v >= self.intrinsics.height {
            return None;
        }
        let s = self.options.supersampling;
        let (x, y) = (u * s + s / 2, v * s + s / 2);
        let i = (y * self.k.width + x) as usize;
        Some(match self.hit[i] {
            NONE => Surface::Sky,
            index => self.primitives[index as usize].1,
        })
    }

    /// Renders `scene` seen from `world_from_camera` (the optical frame).
    pub fn render(
        &mut self,
        world_from_camera: &Isometry3<f64>,
        scene: &ColourScene,
    ) -> Result<&ColourImage, ColourError> {
        let finite = world_from_camera
            .translation
            .vector
            .iter()
            .chain(world_from_camera.rotation.coords.iter())
            .all(|v| v.is_finite());
        if !finite {
            return Err(ColourError::BadCamera(
                "the camera pose is not finite".to_owned(),
            ));
        }
        let camera_from_world = world_from_camera.inverse();
        self.cast(&camera_from_world, scene);
        self.draw_tags(&camera_from_world, scene)?;
        self.shade(world_from_camera, &camera_from_world, scene);
        self.downsample();
        Ok(&self.image)
    }

    /// Every sub-pixel's nearest hit.
    fn cast(&mut self, camera_from_world: &Isometry3<f64>, scene: &ColourScene) {
        self.primitives.clear();
        if let Some(z) = scene.floor_z_m {
            self.primitives
                .push((LocalPrimitive::floor(z, camera_from_world), Surface::Floor));
        }
        for (i, body) in scene.statics.iter().enumerate() {
            self.primitives.push((
                LocalPrimitive::from_body(body, camera_from_world),
                Surface::Static(i as u32),
            ));
        }
        for (i, body) in scene.people.iter().enumerate() {
            self.primitives.push((
                LocalPrimitive::from_body(body, camera_from_world),
                Surface::Person(i as u32),
            ));
        }
        for (i, capsule) in scene.arm.iter().enumerate() {
            self.primitives.push((
                LocalPrimitive::from_capsule(capsule, camera_from_world),
                Surface::Arm(i as u32),
            ));
        }
        if let Some(target) = &scene.target {
            self.primitives.push((
                LocalPrimitive::from_body(&target.body(), camera_from_world),
                Surface::Target,
            ));
        }
        self.depth.fill(f64::INFINITY);
        self.hit.fill(NONE);
        let half_angle = frustum_half_angle(&self.k);
        let width = self.k.width as usize;
        for (index, (primitive, _)) in self.primitives.iter().enumerate() {
            let Some((u0, u1, v0, v1)) = screen_rect(primitive, &self.k, f64::INFINITY, half_angle)
            else {
                continue;
            };
            for v in v0..v1 {
                let y = self.ray_y[v];
                let row = v * width;
                for u in u0..u1 {
                    let d = Vector3::new(self.ray_x[u], y, 1.0);
                    if let Some(hit) = primitive.intersect(&d)
                        && hit.t < self.depth[row + u]
                    {
                        self.depth[row + u] = hit.t;
                        self.hit[row + u] = index as u32;
                    }
                }
            }
        }
    }

    /// The target's tags as reflectance (0 black, 255 white), where it is seen.
    fn draw_tags(
        &mut self,
        camera_from_world: &Isometry3<f64>,
        scene: &ColourScene,
    ) -> Result<(), ColourError> {
        let Some((target, layout)) = scene
            .target
            .as_ref()
            .and_then(|t| t.layout.as_ref().map(|l| (t, l)))
            .filter(|_| self.options.tag_textures)
        else {
            return Ok(());
        };
        let target_index = self
            .primitives
            .iter()
            .position(|(_, s)| *s == Surface::Target)
            .map(|i| i as u32);
        if !self.hit.iter().any(|&h| Some(h) == target_index) {
            return Ok(());
        }
        let k = &self.k;
        let camera = CameraIntrinsics::new(k.fx, k.fy, k.cx, k.cy, k.width, k.height)?;
        let mut image = match self.tags.take() {
            Some(mut image) if image.width() == k.width && image.height() == k.height => {
                image.pixels_mut().fill(255);
                image
            }
            _ => GrayImage::filled(k.width, k.height, 255)?,
        };
        let options = RenderOptions {
            background_level: 255,
            black_reflectance: 0.0,
            white_reflectance: 1.0,
            lighting: Lighting {
                ambient: 1.0,
                directional: 0.0,
                direction_in_camera: [0.0, 0.0, 1.0],
                exposure: 1.0,
                gradient_across_image: 0.0,
            },
            blur_sigma_px: 0.0,
            noise_sigma_levels: 0.0,
            noise_whole_image: false,
            supersampling: 4,
            motion_samples: 1,
            seed: 0,
        };
        let exposure = Exposure::still(camera_from_world * target.world_from_target);
        let drawn = draw_target(&mut image, &camera, layout, &exposure, &options, None);
        self.tags = Some(image);
        drawn.map_err(ColourError::from)
    }

    fn shade(
        &mut self,
        world_from_camera: &Isometry3<f64>,
        camera_from_world: &Isometry3<f64>,
        scene: &ColourScene,
    ) {
        let palette = &self.options.palette;
        let light = &self.options.light;
        let to_light = camera_from_world.rotation * light.towards_light_in_world.normalize();
        let sky_zenith = linear(palette.sky_zenith);
        let sky_horizon = linear(palette.sky_horizon);
        let floor = palette.floor.map(linear);
        let statics = linear(palette.statics);
        let people: Vec<Vector3<f64>> = palette.people.iter().copied().map(linear).collect();
        let arm: Vec<Vector3<f64>> = palette.arm_links.iter().copied().map(linear).collect();
        let target = linear(palette.target);
        let tag_black = linear(palette.tag_black);
        let tag_white = linear(palette.tag_white);
        let cone_colour = linear(palette.view_cone);
        let cone = scene
            .view_cone
            .as_ref()
            .and_then(|c| LocalCone::new(c, camera_from_world));
        let tags = self
            .tags
            .as_ref()
            .filter(|_| self.options.tag_textures && scene.target.is_some());
        let width = self.k.width as usize;
        for (v, &y) in self.ray_y.iter().enumerate() {
            for (u, &x) in self.ray_x.iter().enumerate() {
                let i = v * width + u;
                let d = Vector3::new(x, y, 1.0);
                let hit = self.hit[i];
                let mut colour = if hit == NONE {
                    let up = (world_from_camera.rotation * d).normalize().z;
                    let s = up.clamp(0.0, 1.0).sqrt();
                    sky_horizon * (1.0 - s) + sky_zenith * s
                } else {
                    let (primitive, surface) = &self.primitives[hit as usize];
                    let t = self.depth[i];
                    let normal = primitive
                        .intersect(&d)
                        .map_or_else(|| -d.normalize(), |h| h.normal);
                    let normal = if normal.dot(&d) > 0.0 {
                        -normal
                    } else {
                        normal
                    };
                    let albedo = match *surface {
                        Surface::Floor => {
                            let p = world_from_camera * Point3::from(d * t);
                            let cell = (p.x / palette.checker_m).floor()
                                + (p.y / palette.checker_m).floor();
                            floor[usize::from(cell.rem_euclid(2.0) >= 1.0)]
                        }
                        Surface::Static(_) => statics,
                        Surface::Person(p) => people[p as usize % people.len()],
                        Surface::Arm(c) => {
                            let link = scene.arm_links.get(c as usize).copied().unwrap_or(0);
                            arm[link % arm.len()]
                        }
                        Surface::Target => match tags {
                            Some(tags) => {
                                let g = f64::from(tags.pixels()[i]) / 255.0;
                                tag_black * (1.0 - g) + tag_white * g
                            }
                            None => target,
                        },
                        Surface::Sky => sky_horizon,
                    };
                    let lambert = normal.dot(&to_light).max(0.0);
                    let mut c = albedo * (light.ambient + light.diffuse * lambert);
                    if *surface == Surface::Floor
                        && let Some(fog) = light.fog_distance_m
                    {
                        let f = (-(d.norm() * t) / fog).exp();
                        c = c * f + sky_horizon * (1.0 - f);
                    }
                    c
                };
                // The cone ends in the target: the target itself keeps its colours.
                let on_target = hit != NONE && self.primitives[hit as usize].1 == Surface::Target;
                if let Some(cone) = cone.as_ref().filter(|_| !on_target) {
                    let length = cone.path_length_m(&d, self.depth[i]);
                    if length > 0.0 {
                        let alpha = palette.view_cone_opacity * (1.0 - (-length / 0.012).exp());
                        colour = colour * (1.0 - alpha) + cone_colour * alpha;
                    }
                }
                self.linear[i] = [colour.x as f32, colour.y as f32, colour.z as f32];
            }
        }
    }

    /// Averages each pixel's sub-pixels (in linear light) and encodes sRGB.
    fn downsample(&mut self) {
        let s = self.options.supersampling as usize;
        let fine_width = self.k.width as usize;
        let width = self.intrinsics.width as usize;
        let scale = 1.0 / (s * s) as f64;
        for (v, row) in self.image.rgb.chunks_exact_mut(3 * width).enumerate() {
            for (u, out) in row.chunks_exact_mut(3).enumerate() {
                let mut sum = [0.0f64; 3];
                for j in 0..s {
                    let base = (v * s + j) * fine_width + u * s;
                    for c in &self.linear[base..base + s] {
                        for (acc, value) in sum.iter_mut().zip(c) {
                            *acc += f64::from(*value);
                        }
                    }
                }
                for (o, acc) in out.iter_mut().zip(sum) {
                    *o = linear_to_srgb(acc * scale);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Case;
    use crate::simulation::SimOptions;

    fn options_plain() -> ColourOptions {
        ColourOptions {
            supersampling: 1,
            light: Light {
                fog_distance_m: None,
                ..Light::default()
            },
            ..ColourOptions::default()
        }
    }

    /// Floor at z = 0, a 0.2 m cube 0.9 m in front of a camera at 0.5 m height looking
    /// along +y.
    fn cube_scene(layout: Option<TargetLayout>) -> (ColourScene, Isometry3<f64>) {
        let scene = ColourScene {
            floor_z_m: Some(0.0),
            target: Some(ColourTarget {
                world_from_target: Isometry3::translation(0.0, 1.0, 0.5),
                edge_m: 0.2,
                layout,
            }),
            ..ColourScene::default()
        };
        let camera = look_at(&Point3::new(0.0, 0.0, 0.5), &Point3::new(0.0, 1.0, 0.5));
        (scene, camera)
    }

    fn shaded(albedo: [u8; 3], normal_in_world: Vector3<f64>, light: &Light) -> [u8; 3] {
        let lambert = normal_in_world
            .dot(&light.towards_light_in_world.normalize())
            .max(0.0);
        let k = light.ambient + light.diffuse * lambert;
        albedo.map(|c| linear_to_srgb(srgb_to_linear(c) * k))
    }

    fn close(got: [u8; 3], want: [u8; 3], tolerance: u8) -> bool {
        got.iter()
            .zip(want)
            .all(|(g, w)| g.abs_diff(w) <= tolerance)
    }

    fn project(k: &Intrinsics, camera: &Isometry3<f64>, p: Point3<f64>) -> (u32, u32) {
        let c = camera.inverse() * p;
        let u = k.fx * c.x / c.z + k.cx;
        let v = k.fy * c.y / c.z + k.cy;
        (u.round() as u32, v.round() as u32)
    }

    #[test]
    fn colour_of_the_target_and_of_the_floor_at_their_pixels() {
        let (scene, camera) = cube_scene(None);
        let k = square_pixel_intrinsics(160, 120, 60.0);
        let options = options_plain();
        let light = options.light.clone();
        let palette = options.palette.clone();
        let mut renderer = ColourRenderer::new(k, options).expect("valid");
        let image = renderer.render(&camera, &scene).expect("renders").clone();
        // The cube's −y face is square to the optical axis at the image centre.
        let (u, v) = project(&k, &camera, Point3::new(0.0, 0.9, 0.5));
        assert_eq!(renderer.surface_at(u, v), Some(Surface::Target));
        let want = shaded(palette.target, -Vector3::y(), &light);
        let got = image.pixel(u, v).expect("in the image");
        assert!(close(got, want, 1), "target {got:?}, expected {want:?}");
        // The bottom row's middle sees the floor: the checker cell of that point.
        let (u, v) = (80, 119);
        assert_eq!(renderer.surface_at(u, v), Some(Surface::Floor));
        let d = camera.rotation
            * Vector3::new(
                (f64::from(u) - k.cx) / k.fx,
                (f64::from(v) - k.cy) / k.fy,
                1.0,
            );
        let p = camera.translation.vector + d * (-0.5 / d.z);
        let cell = (p.x / 0.5).floor() + (p.y / 0.5).floor();
        let albedo = palette.floor[usize::from(cell.rem_euclid(2.0) >= 1.0)];
        let want = shaded(albedo, Vector3::z(), &light);
        let got = image.pixel(u, v).expect("in the image");
        assert!(close(got, want, 1), "floor {got:?}, expected {want:?}");
        // Above the horizon: the sky, bluer at the top than at the horizon.
        assert_eq!(renderer.surface_at(80, 0), Some(Surface::Sky));
        let top = image.pixel(80, 0).expect("in the image");
        assert!(top[2] > top[0]);
    }

    #[test]
    fn colour_tags_paint_the_faces_black_and_white() {
        let layout = TargetLayout::cube(0.2, 0.16, [0, 1, 2, 3, 4, 5]).expect("a cube");
        let (scene, camera) = cube_scene(Some(layout));
        let k = square_pixel_intrinsics(320, 240, 60.0);
        let options = options_plain();
        let light = options.light.clone();
        let palette = options.palette.clone();
        let mut renderer = ColourRenderer::new(k, options).expect("valid");
        let image = renderer.render(&camera, &scene).expect("renders").clone();
        // A 36h11 tag printed on the whole face: ten cells of 2 cm, the outer ring white
        // (quiet zone), the next one black (border).
        let black = shaded(palette.tag_black, -Vector3::y(), &light);
        let white = shaded(palette.tag_white, -Vector3::y(), &light);
        for sign in [-1.0, 1.0] {
            let (u, v) = project(&k, &camera, Point3::new(sign * 0.07, 0.9, 0.5));
            assert_eq!(renderer.surface_at(u, v), Some(Surface::Target));
            let got = image.pixel(u, v).expect("in the image");
            assert!(close(got, black, 2), "border {got:?}, expected {black:?}");
            let (u, v) = project(&k, &camera, Point3::new(sign * 0.09, 0.9, 0.5));
            let got = image.pixel(u, v).expect("in the image");
            assert!(
                close(got, white, 2),
                "quiet zone {got:?}, expected {white:?}"
            );
        }
    }

    #[test]
    fn colour_a_person_hides_the_target_and_the_cone_tints_the_air_before_it() {
        let (mut scene, camera) = cube_scene(None);
        let k = square_pixel_intrinsics(160, 120, 60.0);
        let mut renderer = ColourRenderer::new(k, options_plain()).expect("valid");
        // A side view of the line from the camera to the cube.
        let side = look_at(&Point3::new(2.0, 0.5, 0.6), &Point3::new(0.0, 0.5, 0.5));
        let bare = renderer.render(&side, &scene).expect("renders").clone();
        scene.view_cone = Some(ViewCone {
            apex: Point3::new(0.0, 0.0, 0.5),
            base_centre: Point3::new(0.0, 1.0, 0.5),
            base_radius_m: 0.1,
        });
        let coned = renderer.render(&side, &scene).expect("renders").clone();
        let (u, v) = project(&k, &side, Point3::new(0.0, 0.6, 0.5));
        let (a, b) = (
            bare.pixel(u, v).expect("in"),
            coned.pixel(u, v).expect("in"),
        );
        assert_ne!(a, b);
        // Yellower: more red and green than blue, relative to before.
        assert!(i32::from(b[0]) - i32::from(b[2]) > i32::from(a[0]) - i32::from(a[2]));
        // Far from the cone nothing changes.
        assert_eq!(bare.pixel(5, 5), coned.pixel(5, 5));
        // A person between the camera and the cube.
        scene.view_cone = None;
        scene.people.push(Body {
            shape: Shape::Capsule {
                radius_m: 0.15,
                half_length_m: 0.7,
            },
            world_from_body: Isometry3::translation(0.0, 0.5, 0.85),
        });
        renderer.render(&camera, &scene).expect("renders");
        let (u, v) = project(&k, &camera, Point3::new(0.0, 0.9, 0.5));
        assert_eq!(renderer.surface_at(u, v), Some(Surface::Person(0)));
    }

    #[test]
    fn colour_pictures_of_a_simulation_are_deterministic_and_show_everything() {
        let file = ScenarioFile::paper();
        let sim = Simulation::new(
            &file,
            Case::Scenario1 { obstacles: 2 },
            0,
            SimOptions::default(),
        )
        .expect("the paper's scenario");
        let mut scene = ColourScene::from_simulation(&sim).expect("a scene");
        scene.view_cone = Some(ViewCone {
            apex: Point3::from(sim.world_from_wrist_camera().translation.vector),
            base_centre: sim.world().target.position_in_world,
            base_radius_m: 0.05,
        });
        let k = square_pixel_intrinsics(240, 135, OVERVIEW_HFOV_DEG);
        let pose = overview_pose(&file);
        let mut one = ColourRenderer::new(k, ColourOptions::default()).expect("valid");
        let a = one.render(&pose, &scene).expect("renders").clone();
        let b = one.render(&pose, &scene).expect("renders").clone();
        let mut two = ColourRenderer::new(k, ColourOptions::default()).expect("valid");
        let c = two.render(&pose, &scene).expect("renders").clone();
        assert_eq!(a, b);
        assert_eq!(a, c);
        let mut seen = std::collections::BTreeSet::new();
        for v in 0..k.height {
            for u in 0..k.width {
                seen.insert(format!("{:?}", one.surface_at(u, v).expect("in")));
            }
        }
        for want in ["Floor", "Static(0)", "Target"] {
            assert!(seen.contains(want), "{want} not in view: {seen:?}");
        }
        assert!(seen.iter().any(|s| s.starts_with("Arm(")), "{seen:?}");
        let (u, v) = project(&k, &pose, sim.world().target.position_in_world);
        assert_eq!(one.surface_at(u, v), Some(Surface::Target));
    }

    #[test]
    fn colour_bad_cameras_and_options_are_errors() {
        let k = square_pixel_intrinsics(0, 10, 60.0);
        assert!(ColourRenderer::new(k, ColourOptions::default()).is_err());
        let k = square_pixel_intrinsics(10, 10, 60.0);
        let options = ColourOptions {
            supersampling: 9,
            ..ColourOptions::default()
        };
        assert!(ColourRenderer::new(k, options).is_err());
        let mut renderer = ColourRenderer::new(k, ColourOptions::default()).expect("valid");
        let mut pose = Isometry3::identity();
        pose.translation.vector.x = f64::NAN;
        assert!(renderer.render(&pose, &ColourScene::default()).is_err());
    }
}
