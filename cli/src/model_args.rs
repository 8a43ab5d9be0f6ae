//! Which robot and chain a command works on: the flags every `robot` and `reach`
//! subcommand shares.

use std::path::PathBuf;

use sightline_robot::{CollisionRequirement, LoadOptions, RobotConfig, RobotModel};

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
