//! The shipped robot: the KUKA LBR iiwa 14 R820 with a flange camera
//! (`robots/iiwa14/`, described in its README).
//!
//! The URDF and its configuration are compiled in, so [`model`] works from any working
//! directory; [`urdf_path`] names the file in the source tree for tools that want a path.

use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::config::RobotConfig;
use crate::error::RobotError;
use crate::model::RobotModel;
use crate::urdf::LoadOptions;

/// The URDF text of `robots/iiwa14/iiwa14.urdf`.
pub const URDF: &str = include_str!("../../../robots/iiwa14/iiwa14.urdf");
/// The source-tree path the shipped URDF is named by in settings and scenario files.
pub const URDF_PATH: &str = "robots/iiwa14/iiwa14.urdf";
/// The configuration text of `robots/iiwa14/iiwa14.toml` (accelerations, ignored pairs).
pub const CONFIG: &str = include_str!("../../../robots/iiwa14/iiwa14.toml");

/// The base link.
pub const BASE_LINK: &str = "iiwa_link_0";
/// The flange.
pub const FLANGE_LINK: &str = "iiwa_link_ee";
/// The camera body on the flange.
pub const CAMERA_LINK: &str = "camera_link";
/// The camera's optical frame: z forward, x right, y down. The planner's and IK's tip.
pub const CAMERA_OPTICAL_FRAME: &str = "camera_optical_frame";
/// The number of joints.
pub const DOF: usize = 7;

/// The path of the shipped URDF in the source tree.
pub fn urdf_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../robots/iiwa14/iiwa14.urdf")
}

/// The path of the shipped configuration in the source tree.
pub fn config_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../robots/iiwa14/iiwa14.toml")
}

/// Where the scenarios stand the base: world (−1.0, 0.5, 0.8), axes aligned with the world.
pub fn scenario_world_from_base() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(-1.0, 0.5, 0.8),
        UnitQuaternion::identity(),
    )
}

/// The shipped configuration.
pub fn config() -> Result<RobotConfig, RobotError> {
    RobotConfig::from_toml_str(CONFIG, "robots/iiwa14/iiwa14.toml")
}

/// The iiwa from `iiwa_link_0` to `camera_optical_frame`, base at the world origin.
pub fn model() -> Result<RobotModel, RobotError> {
    let options = LoadOptions {
        config: config()?,
        ..LoadOptions::chain(BASE_LINK, CAMERA_OPTICAL_FRAME)
    };
    RobotModel::from_urdf_str(URDF, URDF_PATH, None, &options)
}

/// The iiwa as the scenarios place it (base at world (−1.0, 0.5, 0.8)).
pub fn scenario_model() -> Result<RobotModel, RobotError> {
    let mut model = model()?;
    model.set_world_from_base(scenario_world_from_base());
    Ok(model)
}

/// The convention of every settings file: an empty `urdf` means the shipped arm. Loads the
/// chain `options` names from the URDF file at `urdf`, or from the shipped URDF (compiled
/// in, so it works from any directory) when `urdf` is empty.
pub fn load_or_shipped(
    urdf: &std::path::Path,
    options: &crate::LoadOptions,
) -> Result<crate::RobotModel, RobotError> {
    if urdf.as_os_str().is_empty() {
        crate::RobotModel::from_urdf_str(URDF, URDF_PATH, None, options)
    } else {
        crate::RobotModel::load(urdf, options)
    }
}

/// The text of the URDF [`load_or_shipped`] reads (part of a reachability map's chain
/// identity).
pub fn urdf_text_or_shipped(urdf: &std::path::Path) -> std::io::Result<String> {
    if urdf.as_os_str().is_empty() {
        Ok(URDF.to_owned())
    } else {
        std::fs::read_to_string(urdf)
    }
}
