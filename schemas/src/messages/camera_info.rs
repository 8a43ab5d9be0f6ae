use flatbuffers::FlatBufferBuilder;
use nalgebra::Isometry3;

use super::{WireMessage, wire_enum};
use crate::error::WireError;
use crate::fb;
use crate::types::{Header, Intrinsics};
use crate::validate::{self, Check, pose_to_fb};

wire_enum! {
    /// What a camera is mounted on.
    MountKind => fb::MountKind {
        /// Fixed in the world.
        World,
        /// Attached to a robot link.
        RobotLink,
    }
}

/// Where a camera is mounted: `parent_from_camera` places its optical frame in `parent_frame`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraMount {
    pub kind: MountKind,
    /// The world frame's name, or the robot link's.
    pub parent_frame: String,
    pub parent_from_camera: Isometry3<f64>,
}

/// A camera's calibration and mounting.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub camera_id: String,
    pub intrinsics: Intrinsics,
    pub distortion_model: String,
    pub distortion: Vec<f64>,
    pub depth_scale_m: f64,
    pub min_range_m: f32,
    pub max_range_m: f32,
    pub rate_hz: f32,
    pub mount: CameraMount,
}

impl CameraInfo {
    /// Most distortion coefficients accepted (OpenCV's rational model with thin prism and tilt has 14).
    pub const MAX_DISTORTION: usize = 16;
}

impl WireMessage for CameraInfo {
    const NAME: &'static str = "CameraInfo";
    const IDENTIFIER: &'static str = fb::CAMERA_INFO_IDENTIFIER;
    const MAX_BYTES: usize = 64 << 10;

    fn write(&self, fbb: &mut FlatBufferBuilder<'_>) {
        let header = self.header.write(fbb);
        let camera_id = fbb.create_string(&self.camera_id);
        let model = fbb.create_string(&self.distortion_model);
        let distortion = fbb.create_vector(&self.distortion);
        let parent_frame = fbb.create_string(&self.mount.parent_frame);
        let pose = pose_to_fb(&self.mount.parent_from_camera);
        let mount = fb::CameraMount::create(
            fbb,
            &fb::CameraMountArgs {
                kind: self.mount.kind.to_fb(),
                parent_frame: Some(parent_frame),
                parent_from_camera: Some(&pose),
            },
        );
        let intrinsics = self.intrinsics.to_fb();
        let root = fb::CameraInfo::create(
            fbb,
            &fb::CameraInfoArgs {
                header: Some(header),
                camera_id: Some(camera_id),
                intrinsics: Some(&intrinsics),
                distortion_model: Some(model),
                distortion: Some(distortion),
                depth_scale_m: self.depth_scale_m,
                min_range_m: self.min_range_m,
                max_range_m: self.max_range_m,
                rate_hz: self.rate_hz,
                mount: Some(mount),
            },
        );
        fb::finish_camera_info_buffer(fbb, root);
    }

    fn decode(buf: &[u8]) -> Result<Self, WireError> {
        let check = Check {
            message: Self::NAME,
        };
        let m =
            validate::root::<fb::CameraInfo>(Self::NAME, Self::IDENTIFIER, Self::MAX_BYTES, buf)?;
        let distortion = match m.distortion() {
            Some(d) => {
                check.max_len("distortion", d.len(), Self::MAX_DISTORTION)?;
                check.finite_slice("distortion", d.iter())?
            }
            None => Vec::new(),
        };
        let mount = check.required("mount", m.mount())?;
        let kind = MountKind::from_fb(check, "mount.kind", mount.kind())?;
        let parent_frame = check.text("mount.parent_frame", mount.parent_frame())?;
        if parent_frame.is_empty() {
            return Err(check.invalid("mount.parent_frame", "is empty"));
        }
        let parent_from_camera = check.pose(
            "mount.parent_from_camera",
            check.required("mount.parent_from_camera", mount.parent_from_camera())?,
        )?;
        let (min_range_m, max_range_m) = check.range(m.min_range_m(), m.max_range_m())?;
        Ok(Self {
            header: Header::read(check, m.header())?,
            camera_id: check.id("camera_id", m.camera_id())?,
            intrinsics: Intrinsics::read(
                check,
                "intrinsics",
                check.required("intrinsics", m.intrinsics())?,
            )?,
            distortion_model: check.text("distortion_model", m.distortion_model())?,
            distortion,
            depth_scale_m: check.positive("depth_scale_m", m.depth_scale_m())?,
            min_range_m,
            max_range_m,
            rate_hz: check.non_negative_f32("rate_hz", m.rate_hz())?,
            mount: CameraMount {
                kind,
                parent_frame,
                parent_from_camera,
            },
        })
    }
}
