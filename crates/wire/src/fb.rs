//! The FlatBuffers wire (`sightline-schemas`) and the domain types.

use nalgebra::Isometry3;
use sightline_ik::IkOutcomeKind;
use sightline_perception::{DepthCodec as Codec, DepthInput, PinholeIntrinsics, RangeLimits};
use sightline_robot::CameraMount;
use sightline_schemas::{
    CameraInfo, CameraMount as WireMount, DepthCodec, DepthFrame, Header, IkOutcome, Intrinsics,
    JointState, Marker, MarkerDetections, MountKind,
};

/// The wire's name of the world frame.
pub const WORLD_FRAME: &str = "world";

/// A camera mount as the wire's.
pub fn mount_to_wire(mount: &CameraMount) -> WireMount {
    match mount {
        CameraMount::World { world_from_camera } => WireMount {
            kind: MountKind::World,
            parent_frame: WORLD_FRAME.to_owned(),
            parent_from_camera: *world_from_camera,
        },
        CameraMount::RobotLink {
            link,
            link_from_camera,
        } => WireMount {
            kind: MountKind::RobotLink,
            parent_frame: link.clone(),
            parent_from_camera: *link_from_camera,
        },
    }
}

/// The wire's mount as the domain's.
pub fn mount_from_wire(mount: &WireMount) -> CameraMount {
    match mount.kind {
        MountKind::World => CameraMount::World {
            world_from_camera: mount.parent_from_camera,
        },
        MountKind::RobotLink => CameraMount::RobotLink {
            link: mount.parent_frame.clone(),
            link_from_camera: mount.parent_from_camera,
        },
    }
}

pub fn codec_to_wire(codec: Codec) -> DepthCodec {
    match codec {
        Codec::Raw => DepthCodec::Raw,
        Codec::Rvl => DepthCodec::Rvl,
        Codec::Zstd => DepthCodec::Zstd,
        Codec::RvlZstd => DepthCodec::RvlZstd,
    }
}

pub fn codec_from_wire(codec: DepthCodec) -> Codec {
    match codec {
        DepthCodec::Raw => Codec::Raw,
        DepthCodec::Rvl => Codec::Rvl,
        DepthCodec::Zstd => Codec::Zstd,
        DepthCodec::RvlZstd => Codec::RvlZstd,
    }
}

pub fn intrinsics_to_wire(k: &PinholeIntrinsics) -> Intrinsics {
    Intrinsics {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    }
}

pub fn intrinsics_from_wire(k: &Intrinsics) -> PinholeIntrinsics {
    PinholeIntrinsics {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    }
}

/// A `DepthFrame` as the map takes it, stamped `stamp_ns` on the planner's clock (the
/// frame's own stamp, corrected for the camera's clock) and placed by `mount`.
pub fn depth_input<'a>(
    frame: &'a DepthFrame,
    stamp_ns: i64,
    mount: &'a CameraMount,
) -> DepthInput<'a> {
    DepthInput {
        camera_id: &frame.camera_id,
        stamp_ns,
        intrinsics: intrinsics_from_wire(&frame.intrinsics),
        depth_scale_m: frame.depth_scale_m,
        range: RangeLimits {
            min_m: f64::from(frame.min_range_m),
            max_m: f64::from(frame.max_range_m),
        },
        codec: codec_from_wire(frame.codec),
        payload: &frame.payload,
        mount,
    }
}

/// What a camera is: what its `CameraInfo` says, less the header.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraDescription {
    pub intrinsics: PinholeIntrinsics,
    pub depth_scale_m: f64,
    pub range: RangeLimits,
    pub mount: CameraMount,
    pub distortion_model: String,
    pub distortion: Vec<f64>,
    /// The rate the camera publishes at.
    pub rate_hz: f64,
}

impl CameraDescription {
    pub fn camera_info(&self, header: Header, camera_id: &str) -> CameraInfo {
        CameraInfo {
            header,
            camera_id: camera_id.to_owned(),
            intrinsics: intrinsics_to_wire(&self.intrinsics),
            distortion_model: self.distortion_model.clone(),
            distortion: self.distortion.clone(),
            depth_scale_m: self.depth_scale_m,
            min_range_m: self.range.min_m as f32,
            max_range_m: self.range.max_m as f32,
            rate_hz: self.rate_hz as f32,
            mount: mount_to_wire(&self.mount),
        }
    }
}

/// A step's IK verdict as the wire's.
pub fn ik_outcome_to_wire(kind: IkOutcomeKind) -> IkOutcome {
    match kind {
        IkOutcomeKind::Ok => IkOutcome::Ok,
        IkOutcomeKind::Unreachable => IkOutcome::Unreachable,
        IkOutcomeKind::Collision => IkOutcome::Collision,
        IkOutcomeKind::JointLimit => IkOutcome::JointLimit,
        IkOutcomeKind::DidNotConverge => IkOutcome::DidNotConverge,
        IkOutcomeKind::NotRun => IkOutcome::NotRun,
    }
}

/// The wire's IK verdict as the domain's.
pub fn ik_outcome_from_wire(outcome: IkOutcome) -> IkOutcomeKind {
    match outcome {
        IkOutcome::Ok => IkOutcomeKind::Ok,
        IkOutcome::Unreachable => IkOutcomeKind::Unreachable,
        IkOutcome::Collision => IkOutcomeKind::Collision,
        IkOutcome::JointLimit => IkOutcomeKind::JointLimit,
        IkOutcome::DidNotConverge => IkOutcomeKind::DidNotConverge,
        IkOutcome::NotRun => IkOutcomeKind::NotRun,
    }
}

/// Why a joint state does not fit the model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JointMismatch {
    #[error("joint state of robot {robot:?} has no joint {joint:?}")]
    MissingJoint { robot: String, joint: String },
}

/// A joint state's values in a model's joint order.
#[derive(Debug, Clone, PartialEq)]
pub struct JointsInOrder {
    pub positions: Vec<f64>,
    /// Zero for a joint whose velocity the state does not carry.
    pub velocities: Vec<f64>,
}

/// A joint state's positions and velocities in `names`' order (the model's), or which joint
/// is missing. Joints the model does not name are ignored.
pub fn joints_in_order(
    state: &JointState,
    names: &[String],
) -> Result<JointsInOrder, JointMismatch> {
    let mut joints = JointsInOrder {
        positions: Vec::with_capacity(names.len()),
        velocities: Vec::with_capacity(names.len()),
    };
    for name in names {
        let i = state
            .joint_names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| JointMismatch::MissingJoint {
                robot: state.robot_id.clone(),
                joint: name.clone(),
            })?;
        joints.positions.push(state.positions[i]);
        joints
            .velocities
            .push(state.velocities.get(i).copied().unwrap_or(0.0));
    }
    Ok(joints)
}

/// What a camera's detector found in one frame, ready for the wire: the markers it read and
/// the target's pose fused from them (`None`: the target was not found).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerReport {
    pub markers: Vec<Marker>,
    pub camera_from_target: Option<Isometry3<f64>>,
}

impl MarkerReport {
    /// The report as a `MarkerDetections` message; `detect_us` is the detector's time (a
    /// non-finite or negative one is sent as 0).
    pub fn to_message(&self, header: Header, camera_id: &str, detect_us: f32) -> MarkerDetections {
        MarkerDetections {
            header,
            camera_id: camera_id.to_owned(),
            markers: self.markers.clone(),
            camera_from_target: self.camera_from_target,
            detect_us: if detect_us.is_finite() {
                detect_us.max(0.0)
            } else {
                0.0
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use sightline_schemas::BridgeMode;

    use super::*;

    #[test]
    fn joints_are_taken_by_name_in_the_model_order() {
        let state = JointState {
            header: Header::new(1, 1, "iiwa_link_0"),
            robot_id: "iiwa".into(),
            joint_names: vec!["b".into(), "a".into(), "extra".into()],
            positions: vec![2.0, 1.0, 9.0],
            velocities: vec![0.5],
            mode: BridgeMode::Running,
            fault_reason: String::new(),
            last_command_seq: 0,
            commands_accepted: 0,
            commands_dropped: 0,
        };
        let names = vec!["a".to_owned(), "b".to_owned()];
        assert_eq!(
            joints_in_order(&state, &names),
            Ok(JointsInOrder {
                positions: vec![1.0, 2.0],
                velocities: vec![0.0, 0.5],
            })
        );
        let missing = vec!["a".to_owned(), "c".to_owned()];
        assert!(matches!(
            joints_in_order(&state, &missing),
            Err(JointMismatch::MissingJoint { joint, .. }) if joint == "c"
        ));
    }

    #[test]
    fn mounts_codecs_intrinsics_and_ik_verdicts_round_trip() {
        for mount in [
            CameraMount::World {
                world_from_camera: Isometry3::translation(0.6, 1.3, 2.0),
            },
            CameraMount::RobotLink {
                link: "camera_optical_frame".into(),
                link_from_camera: Isometry3::translation(0.0, 0.0, 0.01),
            },
        ] {
            assert_eq!(mount_from_wire(&mount_to_wire(&mount)), mount);
        }
        for codec in [Codec::Raw, Codec::Rvl, Codec::Zstd, Codec::RvlZstd] {
            assert_eq!(codec_from_wire(codec_to_wire(codec)), codec);
        }
        let k = PinholeIntrinsics::from_horizontal_fov(640, 480, 70f64.to_radians());
        assert_eq!(intrinsics_from_wire(&intrinsics_to_wire(&k)), k);
        for kind in [
            IkOutcomeKind::Ok,
            IkOutcomeKind::Unreachable,
            IkOutcomeKind::Collision,
            IkOutcomeKind::JointLimit,
            IkOutcomeKind::DidNotConverge,
            IkOutcomeKind::NotRun,
        ] {
            assert_eq!(ik_outcome_from_wire(ik_outcome_to_wire(kind)), kind);
        }
    }
}
