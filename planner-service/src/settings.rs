//! The planner service's settings: `config/default.toml` compiled in, overlaid by the file
//! given with `--settings`. Unknown keys are errors that name the key.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::Deserialize;
pub use sightline_planner::Trigger;
use sightline_planner::{PlannerConfig, RealTimeConfig, UConfiguration};
use sightline_reach::ReachQueryConfig;
use sightline_schemas::OccupancyMap;
use sightline_transport::ros2::{Distro, Ros2Settings, fully_qualified};

/// The documented defaults.
pub const DEFAULT_SETTINGS: &str = include_str!("../config/default.toml");

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSettings {
    pub urdf: String,
    pub base_link: String,
    pub tip_link: String,
    pub world_from_base_xyz_m: [f64; 3],
    pub world_from_base_rpy_rad: [f64; 3],
    pub package_paths: Vec<PathBuf>,
}

impl RobotSettings {
    pub fn world_from_base(&self) -> Isometry3<f64> {
        let [x, y, z] = self.world_from_base_xyz_m;
        let [r, p, w] = self.world_from_base_rpy_rad;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(r, p, w),
        )
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachabilitySettings {
    pub map: String,
    /// How F_reach reads the map: `mode = "position"` (V(p), the paper's) or `"pose"`
    /// (V(p, R)).
    #[serde(default)]
    pub query: ReachQueryConfig,
}

/// What the planner shows on the ROS 2 graph (rmw_zenoh keys on the same Zenoh network):
/// its camera goal and the target's position as `geometry_msgs/msg/PoseStamped` in the
/// `world` frame, for RViz.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Output {
    /// Publish them at all.
    pub enabled: bool,
    /// `ROS_DOMAIN_ID`.
    pub domain: u32,
    /// The node's namespace (`/` for the root); relative topic names resolve in it.
    pub namespace: String,
    pub distro: Distro,
    /// The camera pose each step's command reaches.
    pub camera_goal_topic: String,
    /// The target position the step tracked (identity orientation: the planner estimates
    /// the target's position only).
    pub target_pose_topic: String,
}

impl Ros2Output {
    /// The node's place on the graph.
    pub fn node_settings(&self) -> Ros2Settings {
        Ros2Settings {
            domain: self.domain,
            namespace: self.namespace.clone(),
            distro: self.distro,
        }
    }
}

/// What the planner publishes for viewers and recorders: its map's occupied voxels.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSettings {
    /// Map messages a second (0: none), at most [`ViewSettings::MAX_MAP_RATE_HZ`].
    pub map_rate_hz: f64,
    /// Most voxels one map message lists, 1 to [`OccupancyMap::MAX_VOXELS`].
    pub map_max_voxels: usize,
}

impl ViewSettings {
    pub const MAX_MAP_RATE_HZ: f64 = 50.0;

    /// The time between map messages, `None` when they are off.
    pub fn map_period(&self) -> Option<std::time::Duration> {
        (self.map_rate_hz > 0.0).then(|| std::time::Duration::from_secs_f64(1.0 / self.map_rate_hz))
    }

    fn validate(&self) -> Result<(), SettingsError> {
        if !(self.map_rate_hz.is_finite()
            && (0.0..=Self::MAX_MAP_RATE_HZ).contains(&self.map_rate_hz))
        {
            return Err(SettingsError::Invalid {
                key: "view.map_rate_hz",
                reason: format!(
                    "must be within 0 (off) ..= {} messages a second, not {}",
                    Self::MAX_MAP_RATE_HZ,
                    self.map_rate_hz
                ),
            });
        }
        if !(1..=OccupancyMap::MAX_VOXELS).contains(&self.map_max_voxels) {
            return Err(SettingsError::Invalid {
                key: "view.map_max_voxels",
                reason: format!(
                    "must be within 1 ..= {}, not {}",
                    OccupancyMap::MAX_VOXELS,
                    self.map_max_voxels
                ),
            });
        }
        Ok(())
    }
}

/// Everything the planner service reads.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    pub planner_id: String,
    pub robot_id: String,
    pub rate_hz: f64,
    pub trigger: Trigger,
    pub max_frame_age_ms: f64,
    pub max_joint_state_age_ms: f64,
    pub command_validity_ms: f64,
    pub max_clock_ahead_ms: f64,
    pub u: UConfiguration,
    pub robot: RobotSettings,
    pub reachability: ReachabilitySettings,
    pub planner: PlannerConfig,
    pub ros2: Ros2Output,
    pub view: ViewSettings,
}

/// Why settings could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    #[error("settings file {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("settings {source_name}: {reason}")]
    Parse { source_name: String, reason: String },
    #[error("settings: `{key}` {reason}")]
    Invalid { key: &'static str, reason: String },
}

/// Merges `overlay` into `base`, table by table (an overlay value replaces the base's).
fn merge(base: &mut toml::Table, overlay: toml::Table) {
    for (key, value) in overlay {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

fn parse_table(text: &str, source_name: &str) -> Result<toml::Table, SettingsError> {
    text.parse::<toml::Table>()
        .map_err(|e| SettingsError::Parse {
            source_name: source_name.into(),
            reason: e.to_string(),
        })
}

impl Settings {
    /// The defaults, overlaid by `text` (a TOML document named `source_name` in errors).
    pub fn from_overlay(text: &str, source_name: &str) -> Result<Self, SettingsError> {
        let mut table = parse_table(DEFAULT_SETTINGS, "config/default.toml")?;
        merge(&mut table, parse_table(text, source_name)?);
        let settings: Settings =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| SettingsError::Parse {
                    source_name: source_name.into(),
                    reason: e.to_string(),
                })?;
        settings.validated()
    }

    /// The defaults alone.
    pub fn defaults() -> Result<Self, SettingsError> {
        Self::from_overlay("", "config/default.toml")
    }

    /// The defaults, overlaid by the file at `path` if one is given.
    pub fn load(path: Option<&Path>) -> Result<Self, SettingsError> {
        match path {
            None => Self::defaults(),
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| SettingsError::Read {
                    path: path.display().to_string(),
                    reason: e.to_string(),
                })?;
                Self::from_overlay(&text, &path.display().to_string())
            }
        }
    }

    fn validated(mut self) -> Result<Self, SettingsError> {
        let positive = |key: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(SettingsError::Invalid {
                    key,
                    reason: format!("must be a positive number, not {value}"),
                })
            }
        };
        positive("rate_hz", self.rate_hz)?;
        positive("max_frame_age_ms", self.max_frame_age_ms)?;
        positive("max_joint_state_age_ms", self.max_joint_state_age_ms)?;
        positive("command_validity_ms", self.command_validity_ms)?;
        positive("max_clock_ahead_ms", self.max_clock_ahead_ms)?;
        for (key, id) in [
            ("planner_id", &self.planner_id),
            ("robot_id", &self.robot_id),
        ] {
            sightline_schemas::keys::check_id(id)
                .map_err(|reason| SettingsError::Invalid { key, reason })?;
        }
        for (key, v) in [
            (
                "robot.world_from_base_xyz_m",
                self.robot.world_from_base_xyz_m,
            ),
            (
                "robot.world_from_base_rpy_rad",
                self.robot.world_from_base_rpy_rad,
            ),
        ] {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(SettingsError::Invalid {
                    key,
                    reason: "must be finite".into(),
                });
            }
        }
        if self.ros2.namespace != "/" {
            if !self.ros2.namespace.starts_with('/') {
                return Err(SettingsError::Invalid {
                    key: "ros2.namespace",
                    reason: format!(
                        "{:?} must be absolute (start with '/')",
                        self.ros2.namespace
                    ),
                });
            }
            fully_qualified("/", &self.ros2.namespace).map_err(|e| SettingsError::Invalid {
                key: "ros2.namespace",
                reason: e.to_string(),
            })?;
        }
        for (key, topic) in [
            ("ros2.camera_goal_topic", &self.ros2.camera_goal_topic),
            ("ros2.target_pose_topic", &self.ros2.target_pose_topic),
        ] {
            fully_qualified(&self.ros2.namespace, topic).map_err(|e| SettingsError::Invalid {
                key,
                reason: e.to_string(),
            })?;
        }
        self.view.validate()?;
        // The step is the control period, and the terms follow `u`.
        self.planner.step_s = 1.0 / self.rate_hz;
        self.planner.optimizer.set_configuration(self.u);
        Ok(self)
    }

    /// The real-time policy's limits.
    pub fn real_time(&self) -> RealTimeConfig {
        RealTimeConfig {
            period: std::time::Duration::from_secs_f64(1.0 / self.rate_hz),
            trigger: self.trigger,
            max_frame_age_ms: self.max_frame_age_ms,
            max_joint_state_age_ms: self.max_joint_state_age_ms,
            max_clock_ahead_ms: self.max_clock_ahead_ms,
            command_validity_ms: self.command_validity_ms,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The real-time policy's own defaults are the shipped settings'.
    #[test]
    fn the_real_time_defaults_are_the_shipped_settings() {
        let settings = Settings::from_overlay("", "t").unwrap();
        assert_eq!(
            settings.real_time(),
            RealTimeConfig::defaults(settings.planner.step_s)
        );
    }

    #[test]
    fn the_defaults_load_and_are_the_papers() {
        let settings = Settings::defaults().unwrap();
        assert_eq!(settings.rate_hz, 20.0);
        assert!((settings.planner.step_s - 0.05).abs() < 1e-12);
        assert_eq!(settings.u, UConfiguration::All);
        assert!(settings.planner.optimizer.collision.enabled);
        assert!(settings.planner.optimizer.reach.enabled);
        assert_eq!(settings.planner.target_hold_s, Some(2.0));
    }

    #[test]
    fn an_overlay_replaces_only_what_it_names() {
        let settings = Settings::from_overlay(
            "rate_hz = 10.0\nu = \"track_occl\"\n[planner.optimizer.track]\ndesired_distance_m = 0.8\n",
            "test",
        )
        .unwrap();
        assert!((settings.planner.step_s - 0.1).abs() < 1e-12);
        assert!(!settings.planner.optimizer.collision.enabled);
        assert!((settings.planner.optimizer.track.desired_distance_m - 0.8).abs() < 1e-12);
        assert_eq!(settings.robot.base_link, "iiwa_link_0");
    }

    #[test]
    fn unknown_keys_are_errors_that_name_them() {
        let error = Settings::from_overlay("rate_hx = 10.0\n", "mine.toml")
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("rate_hx") && error.contains("mine.toml"),
            "{error}"
        );
        let error = Settings::from_overlay("[planner.map]\nresolutoin_m = 0.02\n", "mine.toml")
            .unwrap_err()
            .to_string();
        assert!(error.contains("resolutoin_m"), "{error}");
    }

    #[test]
    fn bad_values_are_errors() {
        assert!(Settings::from_overlay("rate_hz = -1.0\n", "t").is_err());
        assert!(Settings::from_overlay("robot_id = \"a/b\"\n", "t").is_err());
        assert!(Settings::from_overlay("u = \"everything\"\n", "t").is_err());
    }

    #[test]
    fn the_view_section_bounds_the_map_messages_and_refuses_bad_values_and_keys() {
        let view = Settings::defaults().unwrap().view;
        assert_eq!(view.map_rate_hz, 2.0);
        assert_eq!(view.map_max_voxels, 20_000);
        assert_eq!(
            view.map_period(),
            Some(std::time::Duration::from_millis(500))
        );
        let view = Settings::from_overlay("[view]\nmap_rate_hz = 0.0\n", "t")
            .unwrap()
            .view;
        assert_eq!(view.map_period(), None);
        assert_eq!(view.map_max_voxels, 20_000);
        let view =
            Settings::from_overlay("[view]\nmap_rate_hz = 50.0\nmap_max_voxels = 65536\n", "t")
                .unwrap()
                .view;
        assert_eq!((view.map_rate_hz, view.map_max_voxels), (50.0, 65_536));
        for (overlay, needle) in [
            ("[view]\nmap_rate_hz = -1.0\n", "view.map_rate_hz"),
            ("[view]\nmap_rate_hz = 50.5\n", "view.map_rate_hz"),
            ("[view]\nmap_rate_hz = nan\n", "view.map_rate_hz"),
            ("[view]\nmap_rate_hz = inf\n", "view.map_rate_hz"),
            ("[view]\nmap_max_voxels = 0\n", "view.map_max_voxels"),
            ("[view]\nmap_max_voxels = 65537\n", "view.map_max_voxels"),
            ("[view]\nmap_max_voxels = -3\n", "map_max_voxels"),
            ("[view]\nmap_max_voxels = 2.5\n", "map_max_voxels"),
            ("[view]\nmap_rate = 2.0\n", "map_rate"),
        ] {
            let error = Settings::from_overlay(overlay, "t")
                .unwrap_err()
                .to_string();
            assert!(error.contains(needle), "{overlay}: {error}");
        }
    }

    #[test]
    fn the_ros2_section_has_rviz_defaults_and_refuses_bad_names_and_keys() {
        let ros2 = Settings::defaults().unwrap().ros2;
        assert!(ros2.enabled);
        assert_eq!(ros2.node_settings(), Ros2Settings::default());
        assert_eq!(ros2.camera_goal_topic, "/sightline/camera_goal");
        assert_eq!(ros2.target_pose_topic, "/sightline/target_pose");
        let ros2 = Settings::from_overlay(
            "[ros2]\ndomain = 3\nnamespace = \"/arm\"\ndistro = \"kilted\"\n",
            "t",
        )
        .unwrap()
        .ros2;
        assert_eq!((ros2.domain, ros2.distro), (3, Distro::Kilted));
        for (overlay, needle) in [
            (
                "[ros2]\ncamera_goal_topic = \"a b\"\n",
                "ros2.camera_goal_topic",
            ),
            (
                "[ros2]\ntarget_pose_topic = \"\"\n",
                "ros2.target_pose_topic",
            ),
            ("[ros2]\nnamespace = \"/arm//x\"\n", "ros2.namespace"),
            ("[ros2]\nnamespace = \"arm\"\n", "ros2.namespace"),
            ("[ros2]\ndistro = \"humble\"\n", "humble"),
            ("[ros2]\ndomian = 3\n", "domian"),
        ] {
            let error = Settings::from_overlay(overlay, "t")
                .unwrap_err()
                .to_string();
            assert!(error.contains(needle), "{overlay}: {error}");
        }
    }
}
