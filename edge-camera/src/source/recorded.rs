//! A folder of recorded 16-bit depth PNGs and its camera info file, played in file-name
//! order. Every file's header is checked when the source opens, so a wrong folder fails at
//! start; a frame that cannot be read later is skipped and reported.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use sightline_perception::{DepthImage, PinholeIntrinsics, RangeLimits};
use sightline_robot::CameraMount;
use sightline_wire::{CameraDescription, WORLD_FRAME};

use super::{Capture, FrameSource, Skip};
use crate::inputs::SharedInputs;
use crate::settings::AtEnd;

/// Why a recording cannot be played.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("recording folder {path}: {source}")]
    Folder {
        path: String,
        source: std::io::Error,
    },
    #[error("recording folder {path} holds no .png frames")]
    Empty { path: String },
    #[error("camera info file {path}: {reason}")]
    CameraInfo { path: String, reason: String },
    #[error("frame {path}: {reason}")]
    Frame { path: String, reason: String },
}

/// Where a recorded camera was.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum MountFile {
    /// Fixed in the world: `world_from_camera`.
    World {
        translation_m: [f64; 3],
        rotation_xyzw: [f64; 4],
    },
    /// On a robot link: `link_from_camera`.
    RobotLink {
        link: String,
        translation_m: [f64; 3],
        rotation_xyzw: [f64; 4],
    },
}

fn pose(translation: &[f64; 3], xyzw: &[f64; 4]) -> Result<Isometry3<f64>, String> {
    if !translation.iter().chain(xyzw.iter()).all(|v| v.is_finite()) {
        return Err("non-finite pose".into());
    }
    let q = Quaternion::new(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
    if q.norm() < 1e-6 {
        return Err("rotation_xyzw is (near) zero, not a rotation".into());
    }
    Ok(Isometry3::from_parts(
        Translation3::new(translation[0], translation[1], translation[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

impl MountFile {
    pub fn to_mount(&self) -> Result<CameraMount, String> {
        match self {
            MountFile::World {
                translation_m,
                rotation_xyzw,
            } => Ok(CameraMount::World {
                world_from_camera: pose(translation_m, rotation_xyzw)?,
            }),
            MountFile::RobotLink {
                link,
                translation_m,
                rotation_xyzw,
            } => {
                if link.is_empty() || link == WORLD_FRAME {
                    return Err(format!("robot_link.link {link:?} names no robot link"));
                }
                Ok(CameraMount::RobotLink {
                    link: link.clone(),
                    link_from_camera: pose(translation_m, rotation_xyzw)?,
                })
            }
        }
    }
}

/// The camera info file of a recording (see `config/recorded_camera_info.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraInfoFile {
    pub rate_hz: f64,
    pub depth_scale_m: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    pub distortion_model: String,
    pub distortion: Vec<f64>,
    pub intrinsics: PinholeIntrinsics,
    pub mount: MountFile,
}

impl CameraInfoFile {
    /// Parses and checks a camera info file's text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, RecordingError> {
        let error = |reason: String| RecordingError::CameraInfo {
            path: origin.to_owned(),
            reason,
        };
        let file: CameraInfoFile = toml::from_str(text).map_err(|e| error(e.to_string()))?;
        file.intrinsics
            .validate()
            .map_err(|e| error(e.to_string()))?;
        let max_side = sightline_schemas::Intrinsics::MAX_SIDE_PX;
        if file.intrinsics.width > max_side || file.intrinsics.height > max_side {
            return Err(error(format!("image sides must be at most {max_side} px")));
        }
        if !(file.rate_hz.is_finite() && file.rate_hz > 0.0 && file.rate_hz <= 1000.0) {
            return Err(error(format!(
                "rate_hz = {} is not in (0, 1000]",
                file.rate_hz
            )));
        }
        if !(file.depth_scale_m.is_finite() && file.depth_scale_m > 0.0) {
            return Err(error(format!(
                "depth_scale_m = {} is not finite and positive",
                file.depth_scale_m
            )));
        }
        file.range().validate().map_err(|e| error(e.to_string()))?;
        if file.distortion.len() > sightline_schemas::CameraInfo::MAX_DISTORTION
            || !file.distortion.iter().all(|d| d.is_finite())
        {
            return Err(error(format!(
                "distortion needs at most {} finite coefficients",
                sightline_schemas::CameraInfo::MAX_DISTORTION
            )));
        }
        file.mount.to_mount().map_err(error)?;
        Ok(file)
    }

    pub fn range(&self) -> RangeLimits {
        RangeLimits {
            min_m: self.min_range_m,
            max_m: self.max_range_m,
        }
    }
}

fn open_png(path: &Path, k: &PinholeIntrinsics) -> Result<png::Reader<BufReader<File>>, String> {
    let file = File::open(path).map_err(|e| e.to_string())?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let reader = decoder.read_info().map_err(|e| e.to_string())?;
    let info = reader.info();
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
        return Err(format!(
            "is {:?} {:?}, not 16-bit greyscale",
            info.color_type, info.bit_depth
        ));
    }
    if (info.width, info.height) != (k.width, k.height) {
        return Err(format!(
            "is {}x{}, the camera info says {}x{}",
            info.width, info.height, k.width, k.height
        ));
    }
    Ok(reader)
}

/// Reads one 16-bit greyscale PNG of the camera's size into `pixels`.
fn read_png(
    path: &Path,
    k: &PinholeIntrinsics,
    bytes: &mut Vec<u8>,
    pixels: &mut [u16],
) -> Result<(), String> {
    let mut reader = open_png(path, k)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| "image too large".to_string())?;
    bytes.resize(size, 0);
    let frame = reader.next_frame(bytes).map_err(|e| e.to_string())?;
    let data = bytes
        .get(..frame.buffer_size())
        .filter(|d| d.len() == 2 * pixels.len())
        .ok_or_else(|| {
            format!(
                "holds {} bytes, not {}",
                frame.buffer_size(),
                2 * pixels.len()
            )
        })?;
    // PNG stores 16-bit samples big-endian.
    for (pixel, pair) in pixels.iter_mut().zip(data.chunks_exact(2)) {
        *pixel = u16::from_be_bytes([pair[0], pair[1]]);
    }
    Ok(())
}

/// A folder of recorded depth frames.
#[derive(Debug)]
pub struct RecordedSource {
    description: CameraDescription,
    frames: Vec<PathBuf>,
    next: usize,
    at_end: AtEnd,
    image: DepthImage,
    bytes: Vec<u8>,
    /// Frames played (a loop counts every pass).
    played: u64,
}

impl RecordedSource {
    /// Opens `dir`, reads `camera_info` (relative to `dir` unless absolute) and checks
    /// every frame's header. `rate_hz` (> 0) overrides the recording's own rate.
    pub fn open(
        dir: &Path,
        camera_info: &Path,
        at_end: AtEnd,
        rate_hz: Option<f64>,
    ) -> Result<Self, RecordingError> {
        let info_path = if camera_info.is_absolute() {
            camera_info.to_path_buf()
        } else {
            dir.join(camera_info)
        };
        let text = std::fs::read_to_string(&info_path).map_err(|e| RecordingError::CameraInfo {
            path: info_path.display().to_string(),
            reason: e.to_string(),
        })?;
        let info = CameraInfoFile::from_toml(&text, &info_path.display().to_string())?;
        let folder_error = |source| RecordingError::Folder {
            path: dir.display().to_string(),
            source,
        };
        let mut frames: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(folder_error)?
            .filter_map(|entry| entry.ok().map(|e| e.path()))
            .filter(|p| {
                p.is_file()
                    && p.extension()
                        .is_some_and(|ext| ext.eq_ignore_ascii_case("png"))
            })
            .collect();
        frames.sort();
        if frames.is_empty() {
            return Err(RecordingError::Empty {
                path: dir.display().to_string(),
            });
        }
        for frame in &frames {
            open_png(frame, &info.intrinsics)
                .map(drop)
                .map_err(|reason| RecordingError::Frame {
                    path: frame.display().to_string(),
                    reason,
                })?;
        }
        let k = info.intrinsics;
        let image = DepthImage::zeros(k.width, k.height, info.depth_scale_m).map_err(|e| {
            RecordingError::CameraInfo {
                path: info_path.display().to_string(),
                reason: e.to_string(),
            }
        })?;
        let mount = info
            .mount
            .to_mount()
            .map_err(|reason| RecordingError::CameraInfo {
                path: info_path.display().to_string(),
                reason,
            })?;
        Ok(RecordedSource {
            description: CameraDescription {
                intrinsics: k,
                depth_scale_m: info.depth_scale_m,
                range: info.range(),
                mount,
                distortion_model: info.distortion_model.clone(),
                distortion: info.distortion.clone(),
                rate_hz: rate_hz.filter(|r| *r > 0.0).unwrap_or(info.rate_hz),
            },
            frames,
            next: 0,
            at_end,
            image,
            bytes: Vec::new(),
            played: 0,
        })
    }

    /// The frames, in playing order.
    pub fn frames(&self) -> &[PathBuf] {
        &self.frames
    }

    /// Frames played so far.
    pub fn played(&self) -> u64 {
        self.played
    }
}

impl FrameSource for RecordedSource {
    fn description(&self) -> &CameraDescription {
        &self.description
    }

    fn joint_names(&self) -> Option<&[String]> {
        None
    }

    fn capture(&mut self, _inputs: &SharedInputs, now_ns: i64) -> Result<Capture<'_>, Skip> {
        if self.next >= self.frames.len() {
            match self.at_end {
                AtEnd::Loop => self.next = 0,
                AtEnd::Stop => return Err(Skip::EndOfRecording),
            }
        }
        let started = Instant::now();
        let path = &self.frames[self.next];
        self.next += 1;
        read_png(
            path,
            &self.description.intrinsics,
            &mut self.bytes,
            self.image.pixels_mut(),
        )
        .map_err(|reason| Skip::FrameUnreadable {
            reason: format!("{}: {reason}", path.display()),
        })?;
        self.played += 1;
        Ok(Capture {
            stamp_ns: now_ns,
            image: &self.image,
            markers: None,
            markers_stamp_ns: None,
            capture_us: started.elapsed().as_secs_f64() * 1e6,
            detect_us: 0.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(feature = "sim")]
    #[test]
    fn the_example_camera_info_file_is_the_scenario_external_camera() {
        use nalgebra::Point3;
        use sightline_sim::render::look_at;

        let text = include_str!("../../config/recorded_camera_info.toml");
        let info = CameraInfoFile::from_toml(text, "example").unwrap();
        let file = sightline_sim::ScenarioFile::paper();
        let sightline_sim::scenario::MountSpec::World {
            position_m,
            look_at_m,
        } = file.external_camera.mount
        else {
            panic!("the external camera is fixed in the world");
        };
        let expected = look_at(&Point3::from(position_m), &Point3::from(look_at_m));
        let CameraMount::World { world_from_camera } = info.mount.to_mount().unwrap() else {
            panic!("a world mount");
        };
        assert!((world_from_camera.translation.vector - expected.translation.vector).norm() < 1e-9);
        assert!(
            world_from_camera.rotation.angle_to(&expected.rotation) < 1e-3,
            "example rotation should be {:?}",
            expected.rotation.coords
        );
        let sensor = sightline_sim::DepthSensor::from_spec(&file.external_camera);
        let k = info.intrinsics;
        assert_eq!((k.width, k.height), (640, 480));
        assert!(
            (k.fx - sensor.intrinsics.fx).abs() < 0.1,
            "fx {}",
            sensor.intrinsics.fx
        );
        assert!(
            (k.fy - sensor.intrinsics.fy).abs() < 0.1,
            "fy {}",
            sensor.intrinsics.fy
        );
    }

    #[test]
    fn bad_camera_info_files_name_the_problem() {
        let good = include_str!("../../config/recorded_camera_info.toml");
        for (bad, needle) in [
            (good.replace("rate_hz = 20.0", "rate_hz = -1.0"), "rate_hz"),
            (good.replace("fx = 457.01", "fx = 0.0"), "focal"),
            (
                good.replace("max_range_m = 6.0", "max_range_m = 0.1"),
                "range",
            ),
            (format!("{good}\nsurprise = 1\n"), "surprise"),
            (
                good.replace("[0.6198, 0.5823, -0.3602, -0.3834]", "[0.0, 0.0, 0.0, 0.0]"),
                "rotation",
            ),
        ] {
            let error = CameraInfoFile::from_toml(&bad, "x")
                .unwrap_err()
                .to_string();
            assert!(error.contains(needle), "{needle}: {error}");
        }
    }
}
