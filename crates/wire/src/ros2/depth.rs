//! A ROS 2 camera driver's messages as Sightline's camera types: `sensor_msgs/Image` in
//! `16UC1` (millimetres) or `32FC1` (metres) as a [`DepthImage`], a `mono8`/`rgb8`/`bgr8`
//! image as grey levels for the marker detector, `sensor_msgs/CameraInfo` as
//! [`PinholeIntrinsics`] — and back, for a driver that publishes Sightline's simulated frames.

use sightline_perception::{DepthImage, PinholeIntrinsics};

use super::msg::{CameraInfo, Header, Image, RegionOfInterest};

/// The scale of a `16UC1` depth image: millimetres (REP-118).
pub const MM_PER_UNIT: f64 = 0.001;

/// The largest image accepted (pixels): a 4K sensor. Larger ones are refused before any
/// allocation, so a forged header cannot make the camera allocate gigabytes.
pub const MAX_PIXELS: usize = 4096 * 3072;

/// Why an image or a camera info is not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageError {
    #[error(
        "image encoding {0:?} is not a depth encoding (16UC1 in millimetres or 32FC1 in metres)"
    )]
    DepthEncoding(String),
    #[error(
        "image encoding {0:?} is not a grey or colour encoding (mono8, rgb8, bgr8, rgba8, bgra8)"
    )]
    GreyEncoding(String),
    #[error("image is {width}x{height}: empty or larger than {MAX_PIXELS} pixels")]
    Size { width: u32, height: u32 },
    #[error("image step {step} is less than width {width} × {bytes_per_pixel} bytes per pixel")]
    Step {
        step: u32,
        width: u32,
        bytes_per_pixel: u32,
    },
    #[error("image data is {actual} bytes, expected step × height = {expected}")]
    DataLength { expected: usize, actual: usize },
    #[error(
        "image is {image_width}x{image_height} but its camera info says {info_width}x{info_height}"
    )]
    InfoMismatch {
        image_width: u32,
        image_height: u32,
        info_width: u32,
        info_height: u32,
    },
    #[error("camera info: {0}")]
    Info(String),
}

/// Checks the geometry shared by every encoding: a sane size, a step that holds a row, and
/// exactly `step × height` bytes. Returns the step in bytes.
fn check_layout(image: &Image, bytes_per_pixel: u32) -> Result<usize, ImageError> {
    let pixels = image.width as usize * image.height as usize;
    if pixels == 0 || pixels > MAX_PIXELS {
        return Err(ImageError::Size {
            width: image.width,
            height: image.height,
        });
    }
    if (image.step as usize) < image.width as usize * bytes_per_pixel as usize {
        return Err(ImageError::Step {
            step: image.step,
            width: image.width,
            bytes_per_pixel,
        });
    }
    let expected = image.step as usize * image.height as usize;
    if image.data.len() != expected {
        return Err(ImageError::DataLength {
            expected,
            actual: image.data.len(),
        });
    }
    Ok(image.step as usize)
}

/// A depth image as Sightline's, in millimetre units (0 = no return). `32FC1` metres are
/// rounded to the millimetre; NaN, infinities, non-positive depths and depths past 65.535 m
/// become 0, as a driver's "no return" does.
pub fn depth_from_ros(image: &Image) -> Result<DepthImage, ImageError> {
    let bytes_per_pixel = match image.encoding.as_str() {
        "16UC1" | "mono16" => 2,
        "32FC1" => 4,
        other => return Err(ImageError::DepthEncoding(other.to_owned())),
    };
    let step = check_layout(image, bytes_per_pixel)?;
    let width = image.width as usize;
    let mut pixels = Vec::with_capacity(width * image.height as usize);
    let big = image.is_bigendian != 0;
    for row in image.data.chunks_exact(step) {
        let row = &row[..width * bytes_per_pixel as usize];
        if bytes_per_pixel == 2 {
            pixels.extend(row.chunks_exact(2).map(|b| {
                let b = [b[0], b[1]];
                if big {
                    u16::from_be_bytes(b)
                } else {
                    u16::from_le_bytes(b)
                }
            }));
        } else {
            pixels.extend(row.chunks_exact(4).map(|b| {
                let b = [b[0], b[1], b[2], b[3]];
                let metres = if big {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                };
                let mm = f64::from(metres) / MM_PER_UNIT;
                if mm.is_finite() && (0.5..65535.5).contains(&mm) {
                    mm.round() as u16
                } else {
                    0
                }
            }));
        }
    }
    DepthImage::new(image.width, image.height, MM_PER_UNIT, pixels)
        .map_err(|e| ImageError::Info(e.to_string()))
}

/// Sightline's depth image as a `16UC1` image in millimetres (rescaled when its unit is not
/// the millimetre, saturating at 65.535 m).
pub fn depth_to_ros(depth: &DepthImage, header: Header) -> Image {
    let scale = depth.depth_scale_m_per_unit() / MM_PER_UNIT;
    let mut data = Vec::with_capacity(depth.pixels().len() * 2);
    if (scale - 1.0).abs() < 1e-12 {
        for p in depth.pixels() {
            data.extend_from_slice(&p.to_le_bytes());
        }
    } else {
        for p in depth.pixels() {
            let mm = (f64::from(*p) * scale).round().min(65535.0) as u16;
            data.extend_from_slice(&mm.to_le_bytes());
        }
    }
    Image {
        header,
        height: depth.height(),
        width: depth.width(),
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: depth.width() * 2,
        data,
    }
}

/// A grey-level view of a `mono8`, `rgb8`, `bgr8`, `rgba8` or `bgra8` image for the marker
/// detector: `(width, height, pixels)`, row-major with no padding (ITU-R BT.601 luma for
/// colour).
pub fn grey_from_ros(image: &Image) -> Result<(u32, u32, Vec<u8>), ImageError> {
    let (bytes_per_pixel, red, blue) = match image.encoding.as_str() {
        "mono8" | "8UC1" => (1, 0, 0),
        "rgb8" => (3, 0, 2),
        "bgr8" => (3, 2, 0),
        "rgba8" => (4, 0, 2),
        "bgra8" => (4, 2, 0),
        other => return Err(ImageError::GreyEncoding(other.to_owned())),
    };
    let step = check_layout(image, bytes_per_pixel)?;
    let width = image.width as usize;
    let mut grey = Vec::with_capacity(width * image.height as usize);
    for row in image.data.chunks_exact(step) {
        let row = &row[..width * bytes_per_pixel as usize];
        if bytes_per_pixel == 1 {
            grey.extend_from_slice(row);
        } else {
            grey.extend(row.chunks_exact(bytes_per_pixel as usize).map(|p| {
                let luma =
                    299 * u32::from(p[red]) + 587 * u32::from(p[1]) + 114 * u32::from(p[blue]);
                ((luma + 500) / 1000) as u8
            }));
        }
    }
    Ok((image.width, image.height, grey))
}

/// A `mono8` image of grey levels (row-major, no padding).
pub fn grey_to_ros(width: u32, height: u32, grey: Vec<u8>, header: Header) -> Image {
    Image {
        header,
        height,
        width,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: width,
        data: grey,
    }
}

/// The pinhole intrinsics of a camera info (its `K`), checked.
pub fn intrinsics_from_ros(info: &CameraInfo) -> Result<PinholeIntrinsics, ImageError> {
    let k = &info.k;
    let intrinsics = PinholeIntrinsics {
        width: info.width,
        height: info.height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
    };
    if info.binning_x > 1 || info.binning_y > 1 {
        return Err(ImageError::Info(format!(
            "binning {}x{} is not supported",
            info.binning_x, info.binning_y
        )));
    }
    intrinsics
        .validate()
        .map_err(|e| ImageError::Info(format!("K = {k:?}: {e}")))?;
    Ok(intrinsics)
}

/// Checks that an image is the size its camera info describes.
pub fn check_matches(image: &Image, info: &CameraInfo) -> Result<(), ImageError> {
    if image.width != info.width || image.height != info.height {
        return Err(ImageError::InfoMismatch {
            image_width: image.width,
            image_height: image.height,
            info_width: info.width,
            info_height: info.height,
        });
    }
    Ok(())
}

/// A camera info for pinhole intrinsics (rectified: `R` the identity, `P = [K | 0]`).
pub fn camera_info_to_ros(
    intrinsics: &PinholeIntrinsics,
    distortion_model: &str,
    distortion: &[f64],
    header: Header,
) -> CameraInfo {
    let PinholeIntrinsics {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
    } = *intrinsics;
    CameraInfo {
        header,
        height,
        width,
        distortion_model: if distortion_model.is_empty() {
            "plumb_bob".into()
        } else {
            distortion_model.to_owned()
        },
        d: if distortion.is_empty() {
            vec![0.0; 5]
        } else {
            distortion.to_vec()
        },
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn depth_image(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image {
            header: Header::default(),
            height,
            width,
            encoding: encoding.into(),
            is_bigendian: 0,
            step,
            data,
        }
    }

    #[test]
    fn sixteen_bit_millimetres_round_trip_with_row_padding_dropped() {
        let depth = DepthImage::new(3, 2, MM_PER_UNIT, vec![1, 2, 3, 1000, 0, 65535]).unwrap();
        let ros = depth_to_ros(&depth, Header::default());
        assert_eq!(depth_from_ros(&ros).unwrap(), depth);
        // The same rows with two bytes of padding each.
        let mut padded = Vec::new();
        for row in ros.data.chunks(6) {
            padded.extend_from_slice(row);
            padded.extend_from_slice(&[0xAA, 0xBB]);
        }
        let padded = depth_image("16UC1", 3, 2, 8, padded);
        assert_eq!(depth_from_ros(&padded).unwrap(), depth);
    }

    #[test]
    fn float_metres_become_millimetres_and_invalid_depths_no_return() {
        let metres = [1.2345_f32, f32::NAN, -1.0, 0.0, f32::INFINITY, 70.0];
        let data = metres.iter().flat_map(|m| m.to_le_bytes()).collect();
        let image = depth_image("32FC1", 6, 1, 24, data);
        let depth = depth_from_ros(&image).unwrap();
        assert_eq!(depth.pixels(), &[1235, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn wrong_encodings_and_sizes_are_errors() {
        let e = depth_from_ros(&depth_image("rgb8", 1, 1, 3, vec![0; 3])).unwrap_err();
        assert!(matches!(e, ImageError::DepthEncoding(_)), "{e}");
        let e = depth_from_ros(&depth_image("16UC1", 2, 2, 4, vec![0; 7])).unwrap_err();
        assert_eq!(
            e,
            ImageError::DataLength {
                expected: 8,
                actual: 7
            }
        );
        let e = depth_from_ros(&depth_image("16UC1", 2, 2, 3, vec![0; 6])).unwrap_err();
        assert!(matches!(e, ImageError::Step { .. }), "{e}");
        let e = depth_from_ros(&depth_image("16UC1", 8192, 8192, 16384, vec![])).unwrap_err();
        assert!(matches!(e, ImageError::Size { .. }), "{e}");
        let e = depth_from_ros(&depth_image("16UC1", 0, 4, 0, vec![])).unwrap_err();
        assert!(matches!(e, ImageError::Size { .. }), "{e}");
    }

    #[test]
    fn colour_becomes_grey_and_camera_info_gives_k() {
        let image = depth_image("bgr8", 2, 1, 6, vec![0, 0, 255, 255, 255, 255]);
        let (w, h, grey) = grey_from_ros(&image).unwrap();
        assert_eq!((w, h), (2, 1));
        assert_eq!(grey, vec![76, 255]);
        let intrinsics = PinholeIntrinsics::from_horizontal_fov(320, 240, 1.0);
        let info = camera_info_to_ros(&intrinsics, "", &[], Header::default());
        assert_eq!(intrinsics_from_ros(&info).unwrap(), intrinsics);
        let mut bad = info.clone();
        bad.k[0] = f64::NAN;
        assert!(intrinsics_from_ros(&bad).is_err());
        let e = check_matches(&depth_image("16UC1", 2, 1, 4, vec![0; 4]), &info).unwrap_err();
        assert!(matches!(e, ImageError::InfoMismatch { .. }), "{e}");
    }
}
