//! Pinhole camera intrinsics (no distortion: rectified images).

use nalgebra::{Point3, Vector2};
use serde::{Deserialize, Serialize};

use crate::FiducialError;

/// The largest focal length accepted, in pixels (about a 0.1° field of view on 640 px).
pub const MAX_FOCAL_PX: f64 = 1.0e6;
/// The largest image side accepted, in pixels.
pub const MAX_IMAGE_SIDE_PX: u32 = 1 << 15;

/// Pinhole intrinsics of a rectified camera, ROS optical frame (z forward, x right, y down).
///
/// Pixel centres are at integer coordinates: the top-left pixel covers
/// `[-0.5, 0.5) x [-0.5, 0.5)`. Build it with [`CameraIntrinsics::new`], which validates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub width_px: u32,
    pub height_px: u32,
}

impl CameraIntrinsics {
    /// Validated intrinsics: focal lengths finite, positive and at most [`MAX_FOCAL_PX`];
    /// the principal point finite and within one image size of the image; sides 1 to
    /// [`MAX_IMAGE_SIDE_PX`].
    pub fn new(
        fx_px: f64,
        fy_px: f64,
        cx_px: f64,
        cy_px: f64,
        width_px: u32,
        height_px: u32,
    ) -> Result<Self, FiducialError> {
        let camera = Self {
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            width_px,
            height_px,
        };
        camera.validate()?;
        Ok(camera)
    }

    /// Intrinsics from a field of view, the principal point at the image centre.
    pub fn from_fov(
        width_px: u32,
        height_px: u32,
        horizontal_fov_rad: f64,
        vertical_fov_rad: f64,
    ) -> Result<Self, FiducialError> {
        for (field, value) in [
            ("horizontal_fov_rad", horizontal_fov_rad),
            ("vertical_fov_rad", vertical_fov_rad),
        ] {
            if !(value > 0.0 && value < std::f64::consts::PI) {
                return Err(FiducialError::BadIntrinsics {
                    field,
                    value,
                    reason: "a field of view must be in (0, pi)",
                });
            }
        }
        let w = f64::from(width_px);
        let h = f64::from(height_px);
        Self::new(
            0.5 * w / (0.5 * horizontal_fov_rad).tan(),
            0.5 * h / (0.5 * vertical_fov_rad).tan(),
            0.5 * (w - 1.0),
            0.5 * (h - 1.0),
            width_px,
            height_px,
        )
    }

    /// Checks every field (deserialised intrinsics are not checked until this is called).
    pub fn validate(&self) -> Result<(), FiducialError> {
        let bad = |field, value, reason| FiducialError::BadIntrinsics {
            field,
            value,
            reason,
        };
        for (field, side) in [("width_px", self.width_px), ("height_px", self.height_px)] {
            if side == 0 || side > MAX_IMAGE_SIDE_PX {
                return Err(bad(
                    field,
                    f64::from(side),
                    "image side must be 1 to 32768 px",
                ));
            }
        }
        for (field, value) in [("fx_px", self.fx_px), ("fy_px", self.fy_px)] {
            if !value.is_finite() {
                return Err(bad(field, value, "must be finite"));
            }
            if value <= 0.0 {
                return Err(bad(field, value, "must be positive"));
            }
            if value > MAX_FOCAL_PX {
                return Err(bad(field, value, "implausibly long focal length"));
            }
        }
        for (field, value, side) in [
            ("cx_px", self.cx_px, self.width_px),
            ("cy_px", self.cy_px, self.height_px),
        ] {
            if !value.is_finite() {
                return Err(bad(field, value, "must be finite"));
            }
            let side = f64::from(side);
            if value < -side || value > 2.0 * side {
                return Err(bad(field, value, "principal point far outside the image"));
            }
        }
        Ok(())
    }

    /// Checks that an image has this camera's size.
    pub fn check_image_size(&self, width_px: u32, height_px: u32) -> Result<(), FiducialError> {
        if width_px != self.width_px || height_px != self.height_px {
            return Err(FiducialError::ImageSizeMismatch {
                width: width_px,
                height: height_px,
                camera_width: self.width_px,
                camera_height: self.height_px,
            });
        }
        Ok(())
    }

    /// The pixel a camera-frame point projects to, or `None` behind (or at) the camera.
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<Vector2<f64>> {
        if point_in_camera.z <= 0.0 || !point_in_camera.z.is_finite() {
            return None;
        }
        let inv_z = 1.0 / point_in_camera.z;
        Some(Vector2::new(
            self.fx_px * point_in_camera.x * inv_z + self.cx_px,
            self.fy_px * point_in_camera.y * inv_z + self.cy_px,
        ))
    }

    /// The normalised image coordinates (`z = 1` plane) of a pixel.
    pub fn normalize(&self, pixel: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(
            (pixel.x - self.cx_px) / self.fx_px,
            (pixel.y - self.cy_px) / self.fy_px,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absurd_intrinsics_are_rejected() {
        assert!(CameraIntrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).is_ok());
        for (fx, fy, cx, cy) in [
            (f64::NAN, 500.0, 320.0, 240.0),
            (500.0, -1.0, 320.0, 240.0),
            (0.0, 500.0, 320.0, 240.0),
            (1e9, 500.0, 320.0, 240.0),
            (500.0, 500.0, f64::INFINITY, 240.0),
            (500.0, 500.0, 320.0, 1e7),
        ] {
            let error = CameraIntrinsics::new(fx, fy, cx, cy, 640, 480).unwrap_err();
            assert!(
                matches!(error, FiducialError::BadIntrinsics { .. }),
                "{error}"
            );
        }
        assert!(CameraIntrinsics::new(500.0, 500.0, 320.0, 240.0, 0, 480).is_err());
    }

    #[test]
    fn projection_round_trips_through_normalisation() {
        let camera =
            CameraIntrinsics::from_fov(640, 480, 70f64.to_radians(), 55f64.to_radians()).unwrap();
        let p = Point3::new(0.1, -0.05, 1.3);
        let pixel = camera.project(&p).unwrap();
        let n = camera.normalize(&pixel);
        assert!((n.x - p.x / p.z).abs() < 1e-12 && (n.y - p.y / p.z).abs() < 1e-12);
        assert!(camera.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }
}
