//! Camera model and depth images: pinhole intrinsics, a `u16` depth image with its scale,
//! range limits, and back-projection into the camera's optical frame (z forward, x right,
//! y down).

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::PerceptionError;

/// Pinhole intrinsics in pixels, for an image `width × height`. The pixel with index
/// `(u, v)` (column, row) sits at image coordinates `(u, v)`, so the ray through it is
/// `((u − cx) / fx, (v − cy) / fy, 1)` in the optical frame (the OpenCV/ROS convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinholeIntrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl PinholeIntrinsics {
    /// Intrinsics of an ideal camera with the given horizontal field of view (radians) and
    /// square pixels, principal point at the image centre.
    pub fn from_horizontal_fov(width: u32, height: u32, horizontal_fov_rad: f64) -> Self {
        let fx = f64::from(width) / 2.0 / (horizontal_fov_rad / 2.0).tan();
        Self {
            width,
            height,
            fx,
            fy: fx,
            cx: (f64::from(width) - 1.0) / 2.0,
            cy: (f64::from(height) - 1.0) / 2.0,
        }
    }

    /// Checks that the numbers describe a camera: finite, positive focal lengths, a
    /// non-empty image.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let finite = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite());
        if !finite || self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(PerceptionError::InvalidIntrinsics {
                reason: "focal lengths must be finite and positive, centre finite",
            });
        }
        if self.width == 0 || self.height == 0 {
            return Err(PerceptionError::InvalidIntrinsics {
                reason: "the image is empty",
            });
        }
        Ok(())
    }

    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// The ray through pixel `(u, v)` in the optical frame, scaled to unit depth (z = 1).
    pub fn ray_in_camera(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// The pixel coordinates `(u, v)` of a point in the optical frame, if it is in front
    /// of the camera.
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<(f64, f64)> {
        if point_in_camera.z <= 0.0 {
            return None;
        }
        Some((
            self.fx * point_in_camera.x / point_in_camera.z + self.cx,
            self.fy * point_in_camera.y / point_in_camera.z + self.cy,
        ))
    }
}

/// A depth image: row-major `u16` pixels, 0 meaning "no measurement", each unit worth
/// `depth_scale_m_per_unit` metres of depth along the optical axis (z, not ray length).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    width: u32,
    height: u32,
    depth_scale_m_per_unit: f64,
    pixels: Vec<u16>,
}

impl DepthImage {
    /// Wraps `pixels`; fails unless there are exactly `width × height` of them and the scale
    /// is finite and positive.
    pub fn new(
        width: u32,
        height: u32,
        depth_scale_m_per_unit: f64,
        pixels: Vec<u16>,
    ) -> Result<Self, PerceptionError> {
        let expected = width as usize * height as usize;
        if pixels.len() != expected {
            return Err(PerceptionError::SizeMismatch {
                what: "depth pixels",
                expected,
                actual: pixels.len(),
            });
        }
        if !(depth_scale_m_per_unit.is_finite() && depth_scale_m_per_unit > 0.0) {
            return Err(PerceptionError::InvalidDepthScale {
                depth_scale_m_per_unit,
            });
        }
        Ok(Self {
            width,
            height,
            depth_scale_m_per_unit,
            pixels,
        })
    }

    /// An all-invalid (zero) image.
    pub fn zeros(
        width: u32,
        height: u32,
        depth_scale_m_per_unit: f64,
    ) -> Result<Self, PerceptionError> {
        Self::new(
            width,
            height,
            depth_scale_m_per_unit,
            vec![0; width as usize * height as usize],
        )
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn depth_scale_m_per_unit(&self) -> f64 {
        self.depth_scale_m_per_unit
    }

    pub fn pixels(&self) -> &[u16] {
        &self.pixels
    }

    /// Mutable pixels (for decoding into, or rendering): the size cannot change.
    pub fn pixels_mut(&mut self) -> &mut [u16] {
        &mut self.pixels
    }

    pub fn into_pixels(self) -> Vec<u16> {
        self.pixels
    }

    /// Depth in metres at `(u, v)`, `None` where invalid or outside the image.
    pub fn depth_m(&self, u: u32, v: u32) -> Option<f64> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let raw = self.pixels[v as usize * self.width as usize + u as usize];
        (raw != 0).then(|| f64::from(raw) * self.depth_scale_m_per_unit)
    }

    /// Checks that `intrinsics` describe an image of this size.
    pub fn check_matches(&self, intrinsics: &PinholeIntrinsics) -> Result<(), PerceptionError> {
        intrinsics.validate()?;
        if intrinsics.width != self.width || intrinsics.height != self.height {
            return Err(PerceptionError::SizeMismatch {
                what: "intrinsics size against depth image size (pixels)",
                expected: self.width as usize * self.height as usize,
                actual: intrinsics.pixel_count(),
            });
        }
        Ok(())
    }
}

/// The depths a camera measures reliably, in metres along the optical axis. Readings
/// below `min_m` carry no information and are skipped; readings beyond `max_m`, and
/// invalid (zero) pixels, clear free space up to `max_m` and add no obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeLimits {
    pub min_m: f64,
    pub max_m: f64,
}

impl Default for RangeLimits {
    /// 0.25–6 m, the design's RGB-D camera.
    fn default() -> Self {
        Self {
            min_m: 0.25,
            max_m: 6.0,
        }
    }
}

impl RangeLimits {
    pub fn validate(&self) -> Result<(), PerceptionError> {
        if !(self.min_m.is_finite() && self.max_m.is_finite())
            || self.min_m < 0.0
            || self.max_m <= self.min_m
        {
            return Err(PerceptionError::InvalidConfig {
                field: "range",
                reason: format!(
                    "need 0 <= min_m < max_m, finite; got {} .. {}",
                    self.min_m, self.max_m
                ),
            });
        }
        Ok(())
    }
}

/// Back-projects every valid pixel within `range` into the optical frame, appending to
/// `out` (not cleared). Mostly for tests and tools; fusion does this itself, in place.
pub fn back_project(
    depth: &DepthImage,
    intrinsics: &PinholeIntrinsics,
    range: &RangeLimits,
    out: &mut Vec<Point3<f64>>,
) -> Result<(), PerceptionError> {
    depth.check_matches(intrinsics)?;
    let width = depth.width as usize;
    for (index, &raw) in depth.pixels.iter().enumerate() {
        if raw == 0 {
            continue;
        }
        let z = f64::from(raw) * depth.depth_scale_m_per_unit;
        if z < range.min_m || z > range.max_m {
            continue;
        }
        let (u, v) = ((index % width) as f64, (index / width) as f64);
        out.push(Point3::from(intrinsics.ray_in_camera(u, v) * z));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn back_projection_inverts_projection() {
        let k = PinholeIntrinsics::from_horizontal_fov(64, 48, 70f64.to_radians());
        let mut pixels = vec![0u16; 64 * 48];
        pixels[10 * 64 + 20] = 1500;
        let depth = DepthImage::new(64, 48, 0.001, pixels).unwrap();
        let mut points = Vec::new();
        back_project(&depth, &k, &RangeLimits::default(), &mut points).unwrap();
        assert_eq!(points.len(), 1);
        assert!((points[0].z - 1.5).abs() < 1e-12);
        let (u, v) = k.project(&points[0]).unwrap();
        assert!((u - 20.0).abs() < 1e-9 && (v - 10.0).abs() < 1e-9);
    }

    #[test]
    fn sizes_and_scales_are_checked() {
        assert!(DepthImage::new(4, 4, 0.001, vec![0; 15]).is_err());
        assert!(DepthImage::new(4, 4, 0.0, vec![0; 16]).is_err());
        assert!(DepthImage::new(4, 4, f64::NAN, vec![0; 16]).is_err());
        let depth = DepthImage::zeros(4, 4, 0.001).unwrap();
        let k = PinholeIntrinsics::from_horizontal_fov(5, 4, 1.0);
        assert!(depth.check_matches(&k).is_err());
    }
}
