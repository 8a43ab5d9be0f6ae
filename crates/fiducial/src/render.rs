//! Renders tags, or a whole tagged target, into 8-bit grayscale images: the real bit
//! pattern, antialiased, lit, blurred, moving and noisy, so that a detector fails on them
//! for real reasons (distance, angle, motion, occlusion).
//!
//! Work is limited to the projected bounding box of the visible faces (plus the blur's
//! reach); only sensor noise, when asked for, touches the whole image.

use std::sync::OnceLock;

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::family::TagCells;
use crate::{CameraIntrinsics, FiducialError, GrayImage, TagFamily, TargetLayout};

/// How a rendered image looks. Every field has a default (documented on it); a config
/// file may give any subset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderOptions {
    /// The grey level of the background when a new image is made (default 110).
    pub background_level: u8,
    /// Reflectance of the black cells, 0 to 1 (default 0.06).
    pub black_reflectance: f64,
    /// Reflectance of the white cells and of the panel around the tag (default 0.85).
    pub white_reflectance: f64,
    pub lighting: Lighting,
    /// Optical blur: Gaussian sigma in pixels (default 0.6; below 0.25 none).
    pub blur_sigma_px: f64,
    /// Sensor noise: Gaussian sigma in grey levels (default 2.0).
    pub noise_sigma_levels: f64,
    /// Add the noise to the whole image (default true) or only to the rendered region.
    pub noise_whole_image: bool,
    /// Pixels that one cell edge crosses get their exact area split; pixels holding a
    /// cell corner are sampled this many times per side on a sheared grid (default 8).
    pub supersampling: u32,
    /// Poses sampled over the exposure when the target moves (default 8).
    pub motion_samples: u32,
    /// Seed of the noise (default 0). The same seed gives the same image.
    pub seed: u64,
}

/// The light on the tags: ambient plus one directional light, and an optional gradient
/// across the image (uneven lighting, vignetting).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lighting {
    /// Light reaching every face (default 0.45).
    pub ambient: f64,
    /// Strength of the directional light on a face square to it (default 0.55).
    pub directional: f64,
    /// The direction the directional light travels, in the camera frame (default from
    /// above-left behind the camera: [0.3, 0.5, 1.0]; need not be unit).
    pub direction_in_camera: [f64; 3],
    /// Brightness gain, multiplying everything (default 1.0).
    pub exposure: f64,
    /// Relative brightness change from the image's left edge to its right (default 0.0;
    /// 0.5 makes the right edge 50 % brighter than the left, about the centre).
    pub gradient_across_image: f64,
}

impl Default for Lighting {
    fn default() -> Self {
        Self {
            ambient: 0.45,
            directional: 0.55,
            direction_in_camera: [0.3, 0.5, 1.0],
            exposure: 1.0,
            gradient_across_image: 0.0,
        }
    }
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            background_level: 110,
            black_reflectance: 0.06,
            white_reflectance: 0.85,
            lighting: Lighting::default(),
            blur_sigma_px: 0.6,
            noise_sigma_levels: 2.0,
            noise_whole_image: true,
            supersampling: 8,
            motion_samples: 8,
            seed: 0,
        }
    }
}

impl RenderOptions {
    /// No blur and no noise: the ideal image (still antialiased).
    pub fn clean() -> Self {
        Self {
            blur_sigma_px: 0.0,
            noise_sigma_levels: 0.0,
            ..Self::default()
        }
    }

    pub fn validate(&self) -> Result<(), FiducialError> {
        let bad = |field, value: f64, reason| FiducialError::BadValue {
            field,
            value,
            reason,
        };
        let unit = |field, value: f64| {
            if value.is_finite() && (0.0..=1.0).contains(&value) {
                Ok(())
            } else {
                Err(bad(field, value, "must be 0 to 1"))
            }
        };
        unit("black_reflectance", self.black_reflectance)?;
        unit("white_reflectance", self.white_reflectance)?;
        let l = &self.lighting;
        for (field, value, max) in [
            ("lighting.ambient", l.ambient, 10.0),
            ("lighting.directional", l.directional, 10.0),
            ("lighting.exposure", l.exposure, 100.0),
            ("blur_sigma_px", self.blur_sigma_px, 20.0),
            ("noise_sigma_levels", self.noise_sigma_levels, 255.0),
        ] {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return Err(bad(field, value, "out of range (or not finite)"));
            }
        }
        if !(l.gradient_across_image.is_finite() && l.gradient_across_image.abs() <= 1.9) {
            return Err(bad(
                "lighting.gradient_across_image",
                l.gradient_across_image,
                "must be within ±1.9",
            ));
        }
        let d = Vector3::from(l.direction_in_camera);
        if !(d.iter().all(|v| v.is_finite()) && d.norm() > 1e-9) {
            return Err(bad(
                "lighting.direction_in_camera",
                d.norm(),
                "must be non-zero",
            ));
        }
        if !(1..=16).contains(&self.supersampling) {
            return Err(bad(
                "supersampling",
                self.supersampling.into(),
                "must be 1 to 16",
            ));
        }
        if !(1..=64).contains(&self.motion_samples) {
            return Err(bad(
                "motion_samples",
                self.motion_samples.into(),
                "must be 1 to 64",
            ));
        }
        Ok(())
    }
}

/// What the camera sees during one exposure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exposure {
    /// The target's pose at the start of the exposure.
    pub camera_from_target: Isometry3<f64>,
    /// Its pose at the end, when it (or the camera) moves during the exposure: the image
    /// is the average over [`RenderOptions::motion_samples`] poses in between.
    pub camera_from_target_at_end: Option<Isometry3<f64>>,
}

impl Exposure {
    pub fn still(camera_from_target: Isometry3<f64>) -> Self {
        Self {
            camera_from_target,
            camera_from_target_at_end: None,
        }
    }
}

/// Scene depth that can hide the target: one value per pixel, row-major, the distance
/// along the optical axis (camera z) in metres to the nearest other surface. Zero,
/// negative or non-finite values mean nothing there.
#[derive(Debug, Clone, Copy)]
pub struct Occluders<'a> {
    pub depth_m: &'a [f32],
}

/// Renders the target into a new image of the camera's size, on a uniform background.
pub fn render_target(
    camera: &CameraIntrinsics,
    layout: &TargetLayout,
    exposure: &Exposure,
    options: &RenderOptions,
) -> Result<GrayImage, FiducialError> {
    let mut image = GrayImage::filled(camera.width_px, camera.height_px, options.background_level)?;
    draw_target(&mut image, camera, layout, exposure, options, None)?;
    Ok(image)
}

/// Renders one tag, centred on the target frame's origin facing its +z (see
/// [`TargetLayout::single`]), into a new image.
pub fn render_tag(
    camera: &CameraIntrinsics,
    family: TagFamily,
    id: u32,
    size_m: f64,
    camera_from_tag: &Isometry3<f64>,
    options: &RenderOptions,
) -> Result<GrayImage, FiducialError> {
    let layout = TargetLayout::single(family, id, size_m)?;
    render_target(camera, &layout, &Exposure::still(*camera_from_tag), options)
}

/// Draws the target's visible tags (and the panels they are printed on) into an existing
/// image, such as a simulator's intensity image of the rest of the scene, hidden where
/// `occluders` are nearer; then applies blur (to the drawn region) and noise.
pub fn draw_target(
    image: &mut GrayImage,
    camera: &CameraIntrinsics,
    layout: &TargetLayout,
    exposure: &Exposure,
    options: &RenderOptions,
    occluders: Option<&Occluders<'_>>,
) -> Result<(), FiducialError> {
    camera.validate()?;
    options.validate()?;
    layout.validate()?;
    camera.check_image_size(image.width(), image.height())?;
    let n_pixels = image.pixels().len();
    if let Some(o) = occluders
        && o.depth_m.len() != n_pixels
    {
        return Err(FiducialError::BadImageSize {
            width: image.width(),
            height: image.height(),
            pixels: o.depth_m.len(),
            reason: "occluder depth has a different size from the image",
        });
    }
    for pose in
        std::iter::once(&exposure.camera_from_target).chain(&exposure.camera_from_target_at_end)
    {
        let finite = pose
            .translation
            .vector
            .iter()
            .chain(pose.rotation.coords.iter())
            .all(|v| v.is_finite());
        if !finite {
            return Err(FiducialError::BadValue {
                field: "camera_from_target",
                value: f64::NAN,
                reason: "pose not finite",
            });
        }
    }
    let samples = match exposure.camera_from_target_at_end {
        Some(_) => options.motion_samples,
        None => 1,
    };
    let mut poses = Vec::with_capacity(samples as usize);
    for k in 0..samples {
        let s = (f64::from(k) + 0.5) / f64::from(samples);
        let pose = match &exposure.camera_from_target_at_end {
            Some(end) => exposure.camera_from_target.lerp_slerp(end, s),
            None => exposure.camera_from_target,
        };
        poses.push(pose);
    }
    // Faces of every pose sample.
    let mut faces_per_sample = Vec::with_capacity(poses.len());
    let mut region: Option<Region> = None;
    for pose in &poses {
        let mut faces = Vec::new();
        for placement in &layout.tags {
            let camera_from_tag = pose * placement.target_from_tag()?;
            if let Some(face) =
                Face::new(camera, layout.family, placement, &camera_from_tag, options)?
            {
                region = Some(match region {
                    Some(r) => r.union(&face.bounds),
                    None => face.bounds,
                });
                faces.push(face);
            }
        }
        faces_per_sample.push(faces);
    }
    let mut noise = Noise::new(options.seed);
    let Some(bounds) = region else {
        // Nothing of the target is in view: only the noise.
        if options.noise_sigma_levels > 0.0 && options.noise_whole_image {
            noise.add_to_u8(image.pixels_mut(), options.noise_sigma_levels);
        }
        return Ok(());
    };
    let margin = (3.0 * options.blur_sigma_px).ceil() as i64 + 1;
    let region = bounds
        .expand(margin)
        .clip(camera.width_px, camera.height_px);
    let Some(region) = region else {
        return Ok(());
    };
    let width = image.width() as usize;
    let (rw, rh) = (region.width(), region.height());
    let mut background = vec![0f32; rw * rh];
    for y in 0..rh {
        let src = (region.y0 as usize + y) * width + region.x0 as usize;
        for x in 0..rw {
            background[y * rw + x] = f32::from(image.pixels()[src + x]);
        }
    }
    let mut accumulated = vec![0f32; rw * rh];
    let mut layer = background.clone();
    for faces in &faces_per_sample {
        layer.copy_from_slice(&background);
        for face in faces {
            face.draw(&mut layer, &region, camera, options, occluders, width);
        }
        for (a, l) in accumulated.iter_mut().zip(&layer) {
            *a += l;
        }
    }
    let scale = 1.0 / samples as f32;
    for a in &mut accumulated {
        *a *= scale;
    }
    if options.blur_sigma_px >= 0.25 {
        gaussian_blur(&mut accumulated, rw, rh, options.blur_sigma_px);
    }
    if options.noise_sigma_levels > 0.0 {
        noise.add_to_f32(&mut accumulated, options.noise_sigma_levels as f32);
    }
    let pixels = image.pixels_mut();
    for y in 0..rh {
        let dst = (region.y0 as usize + y) * width + region.x0 as usize;
        for x in 0..rw {
            pixels[dst + x] = (accumulated[y * rw + x] + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    if options.noise_sigma_levels > 0.0 && options.noise_whole_image {
        // The rest of the image, row by row around the region.
        let height = image.height() as usize;
        let pixels = image.pixels_mut();
        for y in 0..height {
            let row = &mut pixels[y * width..(y + 1) * width];
            if y >= region.y0 as usize && y < region.y1 as usize {
                noise.add_to_u8(&mut row[..region.x0 as usize], options.noise_sigma_levels);
                noise.add_to_u8(&mut row[region.x1 as usize..], options.noise_sigma_levels);
            } else {
                noise.add_to_u8(row, options.noise_sigma_levels);
            }
        }
    }
    Ok(())
}

/// A pixel rectangle, `x0..x1` by `y0..y1` (ends exclusive).
#[derive(Debug, Clone, Copy)]
struct Region {
    x0: i64,
    y0: i64,
    x1: i64,
    y1: i64,
}

impl Region {
    fn union(&self, other: &Region) -> Region {
        Region {
            x0: self.x0.min(other.x0),
            y0: self.y0.min(other.y0),
            x1: self.x1.max(other.x1),
            y1: self.y1.max(other.y1),
        }
    }

    fn expand(&self, by: i64) -> Region {
        Region {
            x0: self.x0 - by,
            y0: self.y0 - by,
            x1: self.x1 + by,
            y1: self.y1 + by,
        }
    }

    fn clip(&self, width: u32, height: u32) -> Option<Region> {
        let r = Region {
            x0: self.x0.max(0),
            y0: self.y0.max(0),
            x1: self.x1.min(i64::from(width)),
            y1: self.y1.min(i64::from(height)),
        };
        (r.x0 < r.x1 && r.y0 < r.y1).then_some(r)
    }

    fn width(&self) -> usize {
        (self.x1 - self.x0) as usize
    }

    fn height(&self) -> usize {
        (self.y1 - self.y0) as usize
    }
}

/// Nearest distance in front of the camera a face may have, in metres.
const NEAR_M: f64 = 1e-3;

/// One visible tag on its panel, ready to draw.
struct Face {
    cells: TagCells,
    /// Pixel (homogeneous, integer-centre) to tag-plane coordinates in cells, with the
    /// printed tag's top-left corner at (0, 0), columns right and rows down.
    plane_from_pixel: Matrix3<f64>,
    /// The panel's extent in cells, around the printed tag: `-pad..cells+pad`.
    pad_cells: f64,
    /// The grey level of each label (see [`Face::label`]), before the image gradient.
    levels: Vec<f64>,
    /// Depth along z of the tag plane: `1 / z` is affine in the pixel, these coefficients.
    inv_depth: Vector3<f64>,
    bounds: Region,
    /// Projected panel corners: pixels holding one are always supersampled.
    corner_pixels: [(i64, i64); 4],
}

impl Face {
    fn new(
        camera: &CameraIntrinsics,
        family: TagFamily,
        placement: &crate::TagPlacement,
        camera_from_tag: &Isometry3<f64>,
        options: &RenderOptions,
    ) -> Result<Option<Face>, FiducialError> {
        let normal = camera_from_tag.rotation * Vector3::z();
        let origin = camera_from_tag.translation.vector;
        if normal.dot(&origin) >= 0.0 {
            return Ok(None); // turned away
        }
        let total_cells = f64::from(family.total_cells());
        let cell_m = placement.size_m / f64::from(family.border_cells());
        let half_panel = 0.5 * placement.panel_side_m(family);
        let pad_cells = (half_panel / cell_m - 0.5 * total_cells).max(0.0);
        let mut corners = [(0.0, 0.0); 4];
        for (k, (sx, sy)) in [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
            .iter()
            .enumerate()
        {
            let p = camera_from_tag * Point3::new(sx * half_panel, sy * half_panel, 0.0);
            if p.z < NEAR_M {
                return Ok(None); // crosses the camera plane: not drawn
            }
            let Some(px) = camera.project(&p) else {
                return Ok(None);
            };
            corners[k] = (px.x, px.y);
        }
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for &(x, y) in &corners {
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
        let limit = 4.0 * f64::from(camera.width_px.max(camera.height_px));
        if x1 < -0.5
            || y1 < -0.5
            || x0 > f64::from(camera.width_px)
            || y0 > f64::from(camera.height_px)
        {
            return Ok(None); // out of view
        }
        let bounds = Region {
            x0: (x0.max(-limit) + 0.5).floor() as i64,
            y0: (y0.max(-limit) + 0.5).floor() as i64,
            x1: (x1.min(limit) + 0.5).floor() as i64 + 1,
            y1: (y1.min(limit) + 0.5).floor() as i64 + 1,
        };
        // Tag plane point (cells from the top-left, rows down) to camera:
        // p = t + R * [(c - n/2) * cell, (n/2 - r) * cell, 0].
        let r = camera_from_tag.rotation.to_rotation_matrix();
        let rm = r.matrix();
        let half = 0.5 * total_cells;
        let ex = rm.column(0) * cell_m;
        let ey = -rm.column(1) * cell_m;
        let o = origin - ex * half - ey * half;
        let plane_to_camera = Matrix3::from_columns(&[ex, ey, o]);
        let k = Matrix3::new(
            camera.fx_px,
            0.0,
            camera.cx_px,
            0.0,
            camera.fy_px,
            camera.cy_px,
            0.0,
            0.0,
            1.0,
        );
        let pixel_from_plane = k * plane_to_camera;
        let Some(plane_from_pixel) = pixel_from_plane.try_inverse() else {
            return Ok(None); // seen edge-on
        };
        // 1/z along a pixel ray: z = n·o / n·d with d = K^-1 [u v 1]; so 1/z = (n·d)/(n·o).
        let n_dot_o = normal.dot(&origin);
        let k_inv_t = Matrix3::new(
            1.0 / camera.fx_px,
            0.0,
            0.0,
            0.0,
            1.0 / camera.fy_px,
            0.0,
            -camera.cx_px / camera.fx_px,
            -camera.cy_px / camera.fy_px,
            1.0,
        );
        let inv_depth = k_inv_t * normal / n_dot_o;
        let light = Vector3::from(options.lighting.direction_in_camera).normalize();
        let lambert = (-normal.dot(&light)).max(0.0);
        let illumination = (options.lighting.ambient + options.lighting.directional * lambert)
            * options.lighting.exposure;
        let corner_pixels =
            corners.map(|(x, y)| ((x + 0.5).floor() as i64, (y + 0.5).floor() as i64));
        let cells = family.cells(placement.id)?;
        let white_level = 255.0 * options.white_reflectance * illumination;
        let black_level = 255.0 * options.black_reflectance * illumination;
        let side = cells.side();
        let mut levels = vec![white_level; 1 + side * side];
        for row in 0..side {
            for col in 0..side {
                if cells.is_white(row, col) == Some(false) {
                    levels[1 + row * side + col] = black_level;
                }
            }
        }
        Ok(Some(Face {
            cells,
            plane_from_pixel,
            pad_cells,
            levels,
            inv_depth,
            bounds,
            corner_pixels,
        }))
    }

    /// Tag-plane coordinates (column, row, in cells) of a pixel-space point.
    #[inline]
    fn plane_at(&self, u: f64, v: f64) -> Option<(f64, f64, f64)> {
        let h = &self.plane_from_pixel;
        let w = h[(2, 0)] * u + h[(2, 1)] * v + h[(2, 2)];
        if w.abs() < 1e-300 {
            return None;
        }
        let c = (h[(0, 0)] * u + h[(0, 1)] * v + h[(0, 2)]) / w;
        let r = (h[(1, 0)] * u + h[(1, 1)] * v + h[(1, 2)]) / w;
        Some((c, r, w))
    }

    /// Which cell a pixel-space point falls in: `None` off the panel, `Some(0)` on the
    /// panel outside the printed tag, else `1 + row * side + col`.
    #[inline]
    fn label(&self, u: f64, v: f64) -> Option<u32> {
        let (c, r, _) = self.plane_at(u, v)?;
        self.label_in_plane(c, r)
    }

    #[inline]
    fn label_in_plane(&self, c: f64, r: f64) -> Option<u32> {
        let side = self.cells.side() as f64;
        if !(c >= -self.pad_cells
            && r >= -self.pad_cells
            && c < side + self.pad_cells
            && r < side + self.pad_cells)
        {
            return None;
        }
        if c < 0.0 || r < 0.0 || c >= side || r >= side {
            return Some(0);
        }
        Some(1 + r as u32 * self.cells.side() as u32 + c as u32)
    }

    #[inline]
    fn level_of(&self, label: u32) -> f64 {
        self.levels[label as usize]
    }

    fn draw(
        &self,
        layer: &mut [f32],
        region: &Region,
        camera: &CameraIntrinsics,
        options: &RenderOptions,
        occluders: Option<&Occluders<'_>>,
        image_width: usize,
    ) {
        let Some(area) = (Region {
            x0: self.bounds.x0.max(region.x0),
            y0: self.bounds.y0.max(region.y0),
            x1: self.bounds.x1.min(region.x1),
            y1: self.bounds.y1.min(region.y1),
        })
        .clip(camera.width_px, camera.height_px) else {
            return;
        };
        let (aw, ah) = (area.width(), area.height());
        // Labels at the pixel corners (half-integer positions), shared by neighbours.
        let mut corner_labels = vec![None; (aw + 1) * (ah + 1)];
        for j in 0..=ah {
            let v = (area.y0 + j as i64) as f64 - 0.5;
            for i in 0..=aw {
                let u = (area.x0 + i as i64) as f64 - 0.5;
                corner_labels[j * (aw + 1) + i] = self.label(u, v);
            }
        }
        let s = options.supersampling as usize;
        let inv_s = 1.0 / s as f64;
        let gradient = options.lighting.gradient_across_image / f64::from(camera.width_px);
        let rw = region.width();
        for j in 0..ah {
            let y = area.y0 + j as i64;
            for i in 0..aw {
                let x = area.x0 + i as i64;
                let (u, v) = (x as f64, y as f64);
                if let Some(o) = occluders {
                    let d = o.depth_m[y as usize * image_width + x as usize];
                    if d.is_finite() && d > 0.0 {
                        let inv_z = self.inv_depth.dot(&Vector3::new(u, v, 1.0));
                        // The face is hidden where the other surface is nearer.
                        if inv_z <= 0.0 || 1.0 / inv_z > f64::from(d) {
                            continue;
                        }
                    }
                }
                let l00 = corner_labels[j * (aw + 1) + i];
                let l10 = corner_labels[j * (aw + 1) + i + 1];
                let l01 = corner_labels[(j + 1) * (aw + 1) + i];
                let l11 = corner_labels[(j + 1) * (aw + 1) + i + 1];
                let holds_corner = self.corner_pixels.contains(&(x, y));
                let gain = 1.0 + gradient * (u - camera.cx_px);
                let index = (y - region.y0) as usize * rw + (x - region.x0) as usize;
                if l00 == l10 && l00 == l01 && l00 == l11 && !holds_corner {
                    if let Some(label) = l00 {
                        layer[index] = (self.level_of(label) * gain) as f32;
                    }
                    continue;
                }
                let old = f64::from(layer[index]);
                let mut sum = 0.0;
                // Within one pixel the homography is affine to well below 1e-3 px: the
                // samples step through the plane by its Jacobian at the pixel centre.
                let Some((c0, r0, w)) = self.plane_at(u, v) else {
                    continue;
                };
                let h = &self.plane_from_pixel;
                let dc_du = (h[(0, 0)] - c0 * h[(2, 0)]) / w;
                let dc_dv = (h[(0, 1)] - c0 * h[(2, 1)]) / w;
                let dr_du = (h[(1, 0)] - r0 * h[(2, 0)]) / w;
                let dr_dv = (h[(1, 1)] - r0 * h[(2, 1)]) / w;
                let c_half = 0.5 * (dc_du.abs() + dc_dv.abs());
                let r_half = 0.5 * (dr_du.abs() + dr_dv.abs());
                let side = self.cells.side() as f64;
                let (c_count, c_line) = crossings(c0 - c_half, c0 + c_half, side, self.pad_cells);
                let (r_count, r_line) = crossings(r0 - r_half, r0 + r_half, side, self.pad_cells);
                let level = |label: Option<u32>| label.map_or(old, |l| self.level_of(l) * gain);
                if c_count + r_count == 1 {
                    // One straight boundary crosses the pixel: its exact area split.
                    let (line, centre, a, b) = if c_count == 1 {
                        (c_line, c0, dc_du, dc_dv)
                    } else {
                        (r_line, r0, dr_du, dr_dv)
                    };
                    let below = coverage_below(line - centre, a.abs(), b.abs());
                    let (lo, hi) = if c_count == 1 {
                        (
                            self.label_in_plane(0.5 * (c0 - c_half + line), r0),
                            self.label_in_plane(0.5 * (line + c0 + c_half), r0),
                        )
                    } else {
                        (
                            self.label_in_plane(c0, 0.5 * (r0 - r_half + line)),
                            self.label_in_plane(c0, 0.5 * (line + r0 + r_half)),
                        )
                    };
                    layer[index] = (below * level(lo) + (1.0 - below) * level(hi)) as f32;
                    continue;
                }
                // Near a cell corner: a sheared grid of samples. Every sample has its own
                // column and row, so an edge along a pixel axis is placed to 1/s² px.
                for sj in 0..s {
                    for si in 0..s {
                        let du = (si as f64 + (sj as f64 + 0.5) * inv_s) * inv_s - 0.5;
                        let dv = (sj as f64 + (si as f64 + 0.5) * inv_s) * inv_s - 0.5;
                        let c = c0 + dc_du * du + dc_dv * dv;
                        let r = r0 + dr_du * du + dr_dv * dv;
                        sum += level(self.label_in_plane(c, r));
                    }
                }
                layer[index] = (sum * inv_s * inv_s) as f32;
            }
        }
    }
}

/// How many label boundaries (cell lines `0..=side`, and the panel's edges at `-pad` and
/// `side + pad`) lie strictly between `lo` and `hi`, and the first of them.
fn crossings(lo: f64, hi: f64, side: f64, pad: f64) -> (u32, f64) {
    let mut count = 0;
    let mut first = 0.0;
    let mut note = |b: f64, count: &mut u32| {
        if b > lo && b < hi {
            if *count == 0 {
                first = b;
            }
            *count += 1;
        }
    };
    if pad > 0.0 {
        note(-pad, &mut count);
    }
    let k1 = hi.floor().min(side);
    let mut k = lo.ceil().max(0.0);
    while k <= k1 && count < 2 {
        note(k, &mut count);
        k += 1.0;
    }
    if pad > 0.0 {
        note(side + pad, &mut count);
    }
    (count, first)
}

/// The fraction of the unit pixel square (offsets `du, dv` in ±0.5) where
/// `a·du + b·dv < t`, for `a, b >= 0`: the distribution function of the sum of two
/// uniform variables, a trapezoid.
fn coverage_below(t: f64, a: f64, b: f64) -> f64 {
    let (a, b) = if a >= b { (a, b) } else { (b, a) };
    let outer = 0.5 * (a + b);
    if t <= -outer {
        return 0.0;
    }
    if t >= outer {
        return 1.0;
    }
    if b < 1e-12 * a.max(1e-300) {
        return (t / a + 0.5).clamp(0.0, 1.0);
    }
    let inner = 0.5 * (a - b);
    if t < -inner {
        (t + outer).powi(2) / (2.0 * a * b)
    } else if t <= inner {
        0.5 + t / a
    } else {
        1.0 - (outer - t).powi(2) / (2.0 * a * b)
    }
}

/// Separable Gaussian blur in place, edges clamped.
fn gaussian_blur(data: &mut [f32], width: usize, height: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as usize;
    let mut kernel: Vec<f32> = (0..=2 * radius)
        .map(|k| {
            let x = k as f64 - radius as f64;
            (-0.5 * x * x / (sigma * sigma)).exp() as f32
        })
        .collect();
    let total: f32 = kernel.iter().sum();
    for k in &mut kernel {
        *k /= total;
    }
    let mut line = vec![0f32; width.max(height) + 2 * radius];
    let mut pass =
        |data: &mut [f32], n: usize, count: usize, at: &dyn Fn(usize, usize) -> usize| {
            for c in 0..count {
                for (k, slot) in line.iter_mut().enumerate().take(n + 2 * radius) {
                    let src = k.saturating_sub(radius).min(n - 1);
                    *slot = data[at(c, src)];
                }
                for k in 0..n {
                    let mut acc = 0.0;
                    for (t, w) in kernel.iter().enumerate() {
                        acc += line[k + t] * w;
                    }
                    data[at(c, k)] = acc;
                }
            }
        };
    pass(data, width, height, &|row, x| row * width + x);
    pass(data, height, width, &|col, y| y * width + col);
}

/// Fast, seeded Gaussian noise: a table of normal deviates indexed by SplitMix64.
struct Noise {
    state: u64,
}

const NOISE_TABLE_BITS: u32 = 12;

fn noise_table() -> &'static [f32] {
    static TABLE: OnceLock<Vec<f32>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let n = 1usize << NOISE_TABLE_BITS;
        // Deterministic quantiles of the standard normal (midpoints), then shuffled by
        // index: exact moments, no random generator needed.
        let mut values: Vec<f32> = (0..n)
            .map(|k| inverse_normal_cdf((k as f64 + 0.5) / n as f64) as f32)
            .collect();
        let mut state = 0x5eed_u64;
        for k in (1..n).rev() {
            let j = (splitmix(&mut state) % (k as u64 + 1)) as usize;
            values.swap(k, j);
        }
        values
    })
}

fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Acklam's rational approximation of the standard normal quantile (|error| < 1.2e-9).
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let low = 0.02425;
    if p < low {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -inverse_normal_cdf(1.0 - p)
    }
}

impl Noise {
    fn new(seed: u64) -> Self {
        Self {
            state: seed ^ 0x6a09_e667_f3bc_c908,
        }
    }

    /// Four deviates per draw.
    #[inline]
    fn next4(&mut self) -> [f32; 4] {
        let table = noise_table();
        let bits = splitmix(&mut self.state);
        let mask = (1u64 << NOISE_TABLE_BITS) - 1;
        [0, 16, 32, 48].map(|shift| table[((bits >> shift) & mask) as usize])
    }

    fn add_to_f32(&mut self, data: &mut [f32], sigma: f32) {
        for chunk in data.chunks_mut(4) {
            let n = self.next4();
            for (d, z) in chunk.iter_mut().zip(n) {
                *d += sigma * z;
            }
        }
    }

    fn add_to_u8(&mut self, data: &mut [u8], sigma: f64) {
        let sigma = sigma as f32;
        for chunk in data.chunks_mut(4) {
            let n = self.next4();
            for (d, z) in chunk.iter_mut().zip(n) {
                // +0.5 then truncation rounds (no libm call on baseline x86_64).
                *d = (f32::from(*d) + sigma * z + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn camera() -> CameraIntrinsics {
        CameraIntrinsics::new(457.0, 462.0, 319.5, 239.5, 640, 480).unwrap()
    }

    fn frontal(z: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, z),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        )
    }

    #[test]
    fn a_frontal_tag_shows_its_published_cells() {
        // Tag 0 at 1 m, 0.2 m: 91 px across the black border; cells about 11 px.
        let image = render_tag(
            &camera(),
            TagFamily::Tag36h11,
            0,
            0.2,
            &frontal(1.0),
            &RenderOptions::clean(),
        )
        .unwrap();
        let cells = TagFamily::Tag36h11.cells(0).unwrap();
        let cell_px = 457.0 * 0.2 / 8.0;
        for row in 0..10 {
            for col in 0..10 {
                let u = 319.5 + (col as f64 - 4.5) * cell_px;
                let v = 239.5 + (row as f64 - 4.5) * cell_px * 462.0 / 457.0;
                let level = image.get(u.round() as u32, v.round() as u32).unwrap();
                let white = cells.is_white(row, col).unwrap();
                assert_eq!(level > 100, white, "cell {row},{col} level {level}");
            }
        }
        // The background stays as it was far from the tag.
        assert_eq!(image.get(5, 5), Some(110));
    }

    #[test]
    fn noise_has_the_asked_spread_and_a_seed_repeats_it() {
        let options = RenderOptions {
            noise_sigma_levels: 5.0,
            ..RenderOptions::default()
        };
        let layout = TargetLayout::single(TagFamily::Tag36h11, 1, 0.1).unwrap();
        let away = Exposure::still(Isometry3::translation(0.0, 0.0, -1.0));
        let a = render_target(&camera(), &layout, &away, &options).unwrap();
        let b = render_target(&camera(), &layout, &away, &options).unwrap();
        assert_eq!(a, b);
        let n = a.pixels().len() as f64;
        let mean = a.pixels().iter().map(|&p| f64::from(p)).sum::<f64>() / n;
        let var = a
            .pixels()
            .iter()
            .map(|&p| (f64::from(p) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!((mean - 110.0).abs() < 0.1, "{mean}");
        assert!((var.sqrt() - 5.0).abs() < 0.15, "{}", var.sqrt());
    }

    #[test]
    fn occluders_hide_the_tag_and_bad_inputs_are_errors() {
        let layout = TargetLayout::single(TagFamily::Tag36h11, 2, 0.2).unwrap();
        let camera = camera();
        let mut image = GrayImage::filled(640, 480, 30).unwrap();
        let options = RenderOptions::clean();
        // The tag 1 m ahead, behind an occluder at 0.5 m, then in front of one at 2 m.
        for (occluder_m, hidden) in [(0.5f32, true), (2.0, false)] {
            let depth = vec![occluder_m; 640 * 480];
            draw_target(
                &mut image,
                &camera,
                &layout,
                &Exposure::still(frontal(1.0)),
                &options,
                Some(&Occluders { depth_m: &depth }),
            )
            .unwrap();
            assert_eq!(image.pixels().iter().all(|&p| p == 30), hidden);
        }

        let mut small = GrayImage::filled(10, 10, 0).unwrap();
        assert!(
            draw_target(
                &mut small,
                &camera,
                &layout,
                &Exposure::still(frontal(1.0)),
                &options,
                None
            )
            .is_err()
        );
        let nan = Isometry3::translation(f64::NAN, 0.0, 1.0);
        assert!(render_target(&camera, &layout, &Exposure::still(nan), &options).is_err());
        let bad = RenderOptions {
            blur_sigma_px: f64::NAN,
            ..RenderOptions::default()
        };
        assert!(render_target(&camera, &layout, &Exposure::still(frontal(1.0)), &bad).is_err());
    }

    #[test]
    fn edge_coverage_is_the_area_under_the_line() {
        // Brute force over a fine grid.
        for &(t, a, b) in &[
            (0.1, 1.0, 0.0),
            (-0.2, 0.8, 0.3),
            (0.35, 0.5, 0.5),
            (0.0, 0.2, 0.9),
        ] {
            let n = 400;
            let mut inside = 0;
            for i in 0..n {
                for j in 0..n {
                    let du = (i as f64 + 0.5) / n as f64 - 0.5;
                    let dv = (j as f64 + 0.5) / n as f64 - 0.5;
                    if a * du + b * dv < t {
                        inside += 1;
                    }
                }
            }
            let expected = inside as f64 / (n * n) as f64;
            assert!(
                (coverage_below(t, a, b) - expected).abs() < 4e-3,
                "{t} {a} {b}"
            );
        }
        assert_eq!(crossings(2.3, 3.7, 10.0, 0.0), (1, 3.0));
        assert_eq!(crossings(2.3, 4.7, 10.0, 0.0).0, 2);
        assert_eq!(crossings(10.2, 10.9, 10.0, 0.5), (1, 10.5));
    }

    #[test]
    fn inverse_normal_cdf_is_accurate() {
        assert!(inverse_normal_cdf(0.5).abs() < 1e-12);
        assert!((inverse_normal_cdf(0.975) - 1.959_963_984_540_054).abs() < 1e-8);
        assert!((inverse_normal_cdf(0.001) + 3.090_232_306_167_813).abs() < 1e-8);
    }
}
