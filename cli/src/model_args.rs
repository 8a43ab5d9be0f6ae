//! Which robot and chain a command works on: the flags every `robot` and `reach`
//! subcommand shares.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, anyhow};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use sightline_robot::{CollisionRequirement, LoadOptions, RobotConfig, RobotModel, iiwa14};

use crate::exit::CliError;

/// Which robot and chain: shared by every `robot` subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// The URDF file.
    #[arg(long, value_name = "FILE")]
    pub urdf: PathBuf,
    /// The chain's base link (default: the URDF's root link).
    #[arg(long, value_name = "LINK")]
    pub base_link: Option<String>,
    /// The chain's tip link (default: the one link farthest down the tree from the base).
    #[arg(long, value_name = "LINK")]
    pub tip_link: Option<String>,
    /// A folder searched first for `package://NAME/...` meshes (repeatable). The URDF's
    /// folder and its parents and ROS_PACKAGE_PATH are searched after.
    #[arg(long = "package-path", value_name = "DIR")]
    pub package_path: Vec<PathBuf>,
    /// Robot configuration TOML (acceleration limits, collision overrides, ignored pairs).
    /// Default: the `.toml` file of the same name beside the URDF, if there is one.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

impl ModelArgs {
    /// The configuration file in use, if any.
    pub fn config_path(&self) -> Option<PathBuf> {
        self.config.clone().or_else(|| {
            let beside = self.urdf.with_extension("toml");
            beside.is_file().then_some(beside)
        })
    }

    /// Loads the model; every load error is bad input (exit 2).
    pub fn load(&self, collision: CollisionRequirement) -> Result<RobotModel, CliError> {
        let config = match self.config_path() {
            Some(path) => RobotConfig::from_file(&path).map_err(CliError::usage)?,
            None => RobotConfig::default(),
        };
        let options = LoadOptions {
            base_link: self.base_link.clone(),
            tip_link: self.tip_link.clone(),
            package_paths: self.package_path.clone(),
            config,
            collision,
            ..LoadOptions::default()
        };
        RobotModel::load(&self.urdf, &options).map_err(CliError::usage)
    }
}

/// The arm as a viewer draws it: which chain, and where its base stands in the world.
/// Shared by `sightline view` and `sightline record` (the channels for people).
#[derive(Debug, Clone, clap::Args)]
pub struct PlacedArmArgs {
    /// The arm's URDF [default: the shipped iiwa 14].
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// The chain's base link.
    #[arg(long, default_value = iiwa14::BASE_LINK)]
    pub base_link: String,
    /// The chain's tip link: the planner's camera (the view cone's apex).
    #[arg(long, default_value = iiwa14::CAMERA_OPTICAL_FRAME)]
    pub tip_link: String,
    /// A folder searched first for `package://NAME/...` meshes (repeatable).
    #[arg(long = "package-path", value_name = "DIR")]
    pub package_path: Vec<PathBuf>,
    /// Where the base stands in the world, x,y,z (m), as the planner's settings say.
    #[arg(
        long,
        value_name = "X,Y,Z",
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_values_t = [-1.0, 0.5, 0.8]
    )]
    pub world_from_base_xyz_m: Vec<f64>,
    /// The base's orientation in the world, roll,pitch,yaw (rad).
    #[arg(
        long,
        value_name = "R,P,Y",
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_values_t = [0.0, 0.0, 0.0]
    )]
    pub world_from_base_rpy_rad: Vec<f64>,
}

impl PlacedArmArgs {
    /// The base's pose in the world; bad numbers are bad input (exit 2).
    pub fn world_from_base(&self) -> Result<Isometry3<f64>, CliError> {
        let [x, y, z] = three("--world-from-base-xyz-m", &self.world_from_base_xyz_m)?;
        let [r, p, w] = three("--world-from-base-rpy-rad", &self.world_from_base_rpy_rad)?;
        Ok(Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(r, p, w),
        ))
    }

    /// Loads the arm and places it; a load error is bad input (exit 2).
    pub fn load(&self) -> Result<RobotModel, CliError> {
        load_placed_arm(
            self.urdf.as_deref(),
            &self.base_link,
            &self.tip_link,
            &self.package_path,
            self.world_from_base()?,
        )
    }
}

/// Loads a URDF's chain (the shipped iiwa 14 with `None`) and places its base in the world.
/// A viewer draws what it has: a mesh it cannot read leaves that link unshaped.
pub fn load_placed_arm(
    urdf: Option<&Path>,
    base_link: &str,
    tip_link: &str,
    package_paths: &[PathBuf],
    world_from_base: Isometry3<f64>,
) -> Result<RobotModel, CliError> {
    let config = match urdf {
        None => iiwa14::config().map_err(CliError::usage)?,
        Some(_) => RobotConfig::default(),
    };
    let options = LoadOptions {
        config,
        package_paths: package_paths.to_vec(),
        collision: CollisionRequirement::Optional,
        ..LoadOptions::chain(base_link, tip_link)
    };
    let mut model = iiwa14::load_or_shipped(urdf.unwrap_or(Path::new("")), &options)
        .with_context(|| match urdf {
            Some(path) => format!("loading the arm from {}", path.display()),
            None => "loading the shipped iiwa 14".to_owned(),
        })
        .map_err(CliError::usage)?;
    model.set_world_from_base(world_from_base);
    Ok(model)
}

fn three(what: &str, v: &[f64]) -> Result<[f64; 3], CliError> {
    match v {
        [a, b, c] if v.iter().all(|x| x.is_finite()) => Ok([*a, *b, *c]),
        _ => Err(CliError::usage(anyhow!(
            "{what} takes three finite numbers, got {v:?}"
        ))),
    }
}
