//! Why a camera captured no frame this tick.

/// Why no frame was captured this tick. None of these is fatal.
#[derive(Debug, Clone, PartialEq)]
pub enum Skip {
    NoWorldState,
    NoJointState,
    WorldStale {
        age_ms: f64,
    },
    JointsStale {
        age_ms: f64,
    },
    /// The world state's stamp lies outside the joint history (by this much past its end
    /// when positive, before its start when negative).
    JointsDoNotCover {
        world_minus_newest_joint_ms: f64,
    },
    /// The joint state does not fit the robot model (FK failed).
    BadJoints {
        reason: String,
    },
    /// The recording's last frame was played and it does not loop.
    EndOfRecording,
    FrameUnreadable {
        reason: String,
    },
    EncodeFailed {
        reason: String,
    },
    /// A ROS 2 source has had no valid `CameraInfo` yet: it knows no intrinsics.
    NoCameraInfo {
        topic: String,
    },
    /// A ROS 2 source's depth topic is silent: nothing arrived for `age_ms` (since the
    /// newest image; since the start when `ever` is false).
    DepthSilent {
        topic: String,
        age_ms: f64,
        ever: bool,
    },
    /// A ROS 2 source has no depth image newer than the last one handed over.
    NoNewFrame,
}

impl Skip {
    /// A short name of the reason, to tell when it changes.
    pub fn kind(&self) -> &'static str {
        match self {
            Skip::NoWorldState => "no-world-state",
            Skip::NoJointState => "no-joint-state",
            Skip::WorldStale { .. } => "world-stale",
            Skip::JointsStale { .. } => "joints-stale",
            Skip::JointsDoNotCover { .. } => "joints-do-not-cover",
            Skip::BadJoints { .. } => "bad-joints",
            Skip::EndOfRecording => "end-of-recording",
            Skip::FrameUnreadable { .. } => "frame-unreadable",
            Skip::EncodeFailed { .. } => "encode-failed",
            Skip::NoCameraInfo { .. } => "no-camera-info",
            Skip::DepthSilent { .. } => "depth-silent",
            Skip::NoNewFrame => "no-new-frame",
        }
    }
}

impl std::fmt::Display for Skip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Skip::NoWorldState => {
                f.write_str("no world state yet (is `sightline sim-node` running?)")
            }
            Skip::NoJointState => f.write_str("no joint state yet (is the robot bridge running?)"),
            Skip::WorldStale { age_ms } => {
                write!(
                    f,
                    "world state stale: the newest arrived {age_ms:.0} ms ago"
                )
            }
            Skip::JointsStale { age_ms } => {
                write!(
                    f,
                    "joint state stale: the newest arrived {age_ms:.0} ms ago"
                )
            }
            Skip::JointsDoNotCover {
                world_minus_newest_joint_ms,
            } => write!(
                f,
                "the joint states do not cover the world state's time ({world_minus_newest_joint_ms:+.1} ms from the newest)"
            ),
            Skip::BadJoints { reason } => write!(f, "joint state unusable: {reason}"),
            Skip::EndOfRecording => f.write_str("end of the recording"),
            Skip::FrameUnreadable { reason } => write!(f, "frame unreadable: {reason}"),
            Skip::EncodeFailed { reason } => write!(f, "depth encoding failed: {reason}"),
            Skip::NoCameraInfo { topic } => write!(
                f,
                "no valid CameraInfo on {topic} yet: the intrinsics come from there (is the camera driver publishing it?)"
            ),
            Skip::DepthSilent {
                topic,
                age_ms,
                ever: true,
            } => write!(
                f,
                "depth topic {topic} silent: the newest image arrived {age_ms:.0} ms ago"
            ),
            Skip::DepthSilent {
                topic,
                age_ms,
                ever: false,
            } => write!(
                f,
                "no depth image on {topic} in {age_ms:.0} ms (is the camera driver running, on this ROS domain?)"
            ),
            Skip::NoNewFrame => f.write_str("no depth image newer than the last one published"),
        }
    }
}
