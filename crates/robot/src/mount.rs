//! Where a camera is: a frame fixed in the world, or on one of the robot's links.

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

/// A camera's mount. A world-fixed camera's pose is constant; an eye-in-hand camera's pose
/// at a stamp is forward kinematics of the joints at that stamp, then `link_from_camera`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CameraMount {
    /// Fixed in the world.
    World { world_from_camera: Isometry3<f64> },
    /// On a robot link.
    RobotLink {
        link: String,
        link_from_camera: Isometry3<f64>,
    },
}

impl CameraMount {
    /// The link the camera rides on, `None` for a world-fixed camera.
    pub fn link(&self) -> Option<&str> {
        match self {
            CameraMount::World { .. } => None,
            CameraMount::RobotLink { link, .. } => Some(link),
        }
    }
}

impl CameraMount {
    /// The camera's pose in the world, from the world poses of the model's links
    /// (`world_from_links`, as forward kinematics gives them) and the index there of the
    /// link it rides on. `None` for a robot-mounted camera whose link index is missing or
    /// out of range.
    pub fn world_from_camera(
        &self,
        link_index: Option<usize>,
        world_from_links: &[Isometry3<f64>],
    ) -> Option<Isometry3<f64>> {
        match self {
            CameraMount::World { world_from_camera } => Some(*world_from_camera),
            CameraMount::RobotLink {
                link_from_camera, ..
            } => link_index
                .and_then(|i| world_from_links.get(i))
                .map(|world_from_link| world_from_link * link_from_camera),
        }
    }
}
