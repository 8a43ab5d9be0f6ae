//! The bridge's settings: `config/default.toml`, compiled in, with a `--settings FILE` laid
//! over it key by key.
//!
//! The embedded file is the only place the defaults are written. A user file is first walked
//! against it, so that an unknown key is reported with its full dotted path and the file's
//! name; the merged table is then deserialised into [`Settings`] (`deny_unknown_fields`
//! throughout) and checked by [`Settings::validate`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use sightline_transport::ros2::{Distro, fully_qualified};

/// The documented default settings file, compiled in.
pub const DEFAULT_SETTINGS: &str = include_str!("../config/default.toml");

/// Where the defaults live in the source tree (for messages).
pub const DEFAULT_SETTINGS_PATH: &str = "robot-bridge/config/default.toml";

/// Why the settings cannot be used. Every variant names the file and, where it can, the key.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    #[error("settings file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("settings file {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("settings file {origin}: unknown key `{key}`{hint}")]
    UnknownKey {
        origin: String,
        key: String,
        hint: String,
    },
    #[error("settings {origin}: `{key}` {reason}")]
    Invalid {
        origin: String,
        key: String,
        reason: String,
    },
}

/// Which controller sits behind the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum BackendKind {
    /// The robot crate's kinematic [`sightline_robot::SimulatedArm`].
    Simulated,
    /// A ros2_control `joint_trajectory_controller` over rmw_zenoh ([`crate::ros2`]).
    Ros2,
}

impl BackendKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Simulated => "simulated",
            Self::Ros2 => "ros2",
        }
    }
}

/// Every setting of the bridge (see `config/default.toml` for what each means).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    pub robot_id: String,
    pub backend: BackendKind,
    pub robot: RobotSettings,
    pub controller: ControllerSettings,
    pub watchdog: WatchdogSettings,
    pub limits: LimitSettings,
    pub gate: GateSettings,
    pub simulated: SimulatedSettings,
    pub ros2: Ros2BackendSettings,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSettings {
    /// Empty: the shipped iiwa.
    pub urdf: PathBuf,
    /// Empty: the shipped iiwa14.toml with the shipped URDF, defaults otherwise.
    pub robot_config: PathBuf,
    pub base_link: String,
    pub tip_link: String,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSettings {
    pub rate_hz: f64,
    pub command_period_s: f64,
    pub max_extrapolation_s: f64,
    pub closing_time_s: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WatchdogSettings {
    pub timeout_s: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitSettings {
    pub position_margin_rad: f64,
    pub velocity_scale: f64,
    pub acceleration_scale: f64,
    pub acceleration_rad_per_s2: BTreeMap<String, f64>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GateSettings {
    pub max_future_stamp_s: f64,
    pub resume_tolerance_rad: f64,
    pub drop_log_interval_s: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatedSettings {
    pub initial_joints_rad: Vec<f64>,
}

/// The `ros2` backend: where the controller is on the ROS graph.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2BackendSettings {
    /// `ROS_DOMAIN_ID`.
    pub domain: u32,
    /// The bridge node's namespace; relative topic names resolve in it.
    pub namespace: String,
    pub distro: Distro,
    pub joint_states_topic: String,
    pub trajectory_topic: String,
    pub state_timeout_ms: u64,
}

impl Ros2BackendSettings {
    /// Checks the namespace, the topic names and the timeout; `Err((key, reason))`.
    pub fn check(&self, tick_s: f64) -> Result<(), (&'static str, String)> {
        if self.namespace != "/" {
            match fully_qualified("/", &self.namespace) {
                Ok(name) if name == self.namespace => {}
                Ok(_) => {
                    return Err((
                        "ros2.namespace",
                        format!("{:?} must be absolute (start with '/')", self.namespace),
                    ));
                }
                Err(e) => return Err(("ros2.namespace", e.to_string())),
            }
        }
        for (key, topic) in [
            ("ros2.joint_states_topic", &self.joint_states_topic),
            ("ros2.trajectory_topic", &self.trajectory_topic),
        ] {
            fully_qualified(&self.namespace, topic).map_err(|e| (key, e.to_string()))?;
        }
        let timeout_s = self.state_timeout_ms as f64 * 1e-3;
        if !(2.0 * tick_s..=60.0).contains(&timeout_s) {
            return Err((
                "ros2.state_timeout_ms",
                format!(
                    "is {} ms; it must be at least two controller ticks ({:.1} ms) and at most 60000",
                    self.state_timeout_ms,
                    2e3 * tick_s
                ),
            ));
        }
        Ok(())
    }
}

fn parse_table(text: &str, origin: &str) -> Result<toml::Table, SettingsError> {
    text.parse::<toml::Table>()
        .map_err(|e| SettingsError::Parse {
            origin: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })
}

/// Checks that every key of `user` exists in `defaults`. A table that is empty in the
/// defaults is a free map (per-joint overrides) and takes any key.
fn check_known_keys(
    user: &toml::Table,
    defaults: &toml::Table,
    path: &str,
    origin: &str,
) -> Result<(), SettingsError> {
    for (key, value) in user {
        let dotted = if path.is_empty() {
            key.clone()
        } else {
            format!("{path}.{key}")
        };
        match defaults.get(key) {
            None => {
                let known: Vec<&str> = defaults.keys().map(String::as_str).collect();
                return Err(SettingsError::UnknownKey {
                    origin: origin.to_owned(),
                    key: dotted,
                    hint: format!(
                        " (known keys{}: {})",
                        if path.is_empty() {
                            String::new()
                        } else {
                            format!(" in [{path}]")
                        },
                        known.join(", ")
                    ),
                });
            }
            Some(toml::Value::Table(sub)) if !sub.is_empty() => {
                if let toml::Value::Table(user_sub) = value {
                    check_known_keys(user_sub, sub, &dotted, origin)?;
                }
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// Lays `over` onto `base`: tables merge key by key, anything else replaces.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) if !b.is_empty() => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

impl Settings {
    /// The compiled-in defaults.
    pub fn defaults() -> Result<Self, SettingsError> {
        Self::from_toml_str("", "(defaults only)")
    }

    /// The defaults with `text` (a settings file's content) laid over them; `origin` names
    /// it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, SettingsError> {
        let mut table = parse_table(DEFAULT_SETTINGS, DEFAULT_SETTINGS_PATH)?;
        let user = parse_table(text, origin)?;
        check_known_keys(&user, &table, "", origin)?;
        merge(&mut table, user);
        let settings: Self =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| SettingsError::Parse {
                    origin: origin.to_owned(),
                    message: e.to_string().trim_end().to_owned(),
                })?;
        settings.validate(origin)?;
        Ok(settings)
    }

    /// Reads `path` and lays it over the defaults.
    pub fn from_file(path: &Path) -> Result<Self, SettingsError> {
        let text = std::fs::read_to_string(path).map_err(|source| SettingsError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Checks every number that does not depend on the robot model (those are checked by
    /// [`crate::bridge::BridgeConfig::from_settings`]).
    pub fn validate(&self, origin: &str) -> Result<(), SettingsError> {
        let bad = |key: &str, reason: String| SettingsError::Invalid {
            origin: origin.to_owned(),
            key: key.to_owned(),
            reason,
        };
        sightline_schemas::keys::check_id(&self.robot_id)
            .map_err(|reason| bad("robot_id", reason))?;
        let positive = |key: &str, value: f64, max: f64| {
            if value.is_finite() && value > 0.0 && value <= max {
                Ok(())
            } else {
                Err(bad(key, format!("must be in (0, {max}], got {value}")))
            }
        };
        let c = &self.controller;
        positive("controller.rate_hz", c.rate_hz, 10_000.0)?;
        positive("controller.command_period_s", c.command_period_s, 10.0)?;
        if !(c.max_extrapolation_s.is_finite() && (0.0..=10.0).contains(&c.max_extrapolation_s)) {
            return Err(bad(
                "controller.max_extrapolation_s",
                format!("must be in [0, 10], got {}", c.max_extrapolation_s),
            ));
        }
        if !(c.closing_time_s.is_finite() && (0.0..=1.0).contains(&c.closing_time_s)) {
            return Err(bad(
                "controller.closing_time_s",
                format!("must be in [0, 1], got {}", c.closing_time_s),
            ));
        }
        positive("watchdog.timeout_s", self.watchdog.timeout_s, 60.0)?;
        let tick_s = 1.0 / c.rate_hz;
        if self.watchdog.timeout_s < 2.0 * tick_s {
            return Err(bad(
                "watchdog.timeout_s",
                format!(
                    "is {} s, shorter than two controller ticks ({} s at controller.rate_hz = {})",
                    self.watchdog.timeout_s,
                    2.0 * tick_s,
                    c.rate_hz
                ),
            ));
        }
        let l = &self.limits;
        if !(l.position_margin_rad.is_finite() && l.position_margin_rad >= 0.0) {
            return Err(bad(
                "limits.position_margin_rad",
                format!("must be non-negative, got {}", l.position_margin_rad),
            ));
        }
        positive("limits.velocity_scale", l.velocity_scale, 1.0)?;
        positive("limits.acceleration_scale", l.acceleration_scale, 1.0)?;
        for (joint, value) in &l.acceleration_rad_per_s2 {
            positive(
                &format!("limits.acceleration_rad_per_s2.{joint}"),
                *value,
                1e6,
            )?;
        }
        let g = &self.gate;
        positive("gate.max_future_stamp_s", g.max_future_stamp_s, 3600.0)?;
        if !(g.resume_tolerance_rad.is_finite() && g.resume_tolerance_rad >= 0.0) {
            return Err(bad(
                "gate.resume_tolerance_rad",
                format!("must be non-negative, got {}", g.resume_tolerance_rad),
            ));
        }
        positive("gate.drop_log_interval_s", g.drop_log_interval_s, 3600.0)?;
        if let Some((i, v)) = self
            .simulated
            .initial_joints_rad
            .iter()
            .enumerate()
            .find(|(_, v)| !v.is_finite())
        {
            return Err(bad(
                &format!("simulated.initial_joints_rad[{i}]"),
                format!("is not finite ({v})"),
            ));
        }
        self.ros2
            .check(tick_s)
            .map_err(|(key, reason)| bad(key, reason))?;
        Ok(())
    }

    /// The controller's tick in seconds.
    pub fn tick_s(&self) -> f64 {
        1.0 / self.controller.rate_hz
    }
}

/// Parses `--initial-joints q1,q2,...` (radians, or metres).
pub fn parse_joint_list(text: &str) -> Result<Vec<f64>, String> {
    text.split(',')
        .enumerate()
        .map(|(i, s)| {
            let s = s.trim();
            let v: f64 = s
                .parse()
                .map_err(|_| format!("value {} ({s:?}) is not a number", i + 1))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("value {} ({s}) is not finite", i + 1))
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_file_is_complete_and_valid() {
        let s = Settings::defaults().unwrap();
        assert_eq!(s.robot_id, "iiwa");
        assert_eq!(s.backend, BackendKind::Simulated);
        assert_eq!(s.controller.rate_hz, 250.0);
        assert_eq!(s.watchdog.timeout_s, 0.1);
        assert_eq!(s.controller.command_period_s, 0.05);
        assert_eq!(s.simulated.initial_joints_rad.len(), 7);
        assert!(s.robot.urdf.as_os_str().is_empty());
    }

    #[test]
    fn a_partial_file_changes_only_its_keys() {
        let s = Settings::from_toml_str(
            "robot_id = \"left\"\n[watchdog]\ntimeout_s = 0.2\n[limits.acceleration_rad_per_s2]\niiwa_joint_1 = 5.0\n",
            "t.toml",
        )
        .unwrap();
        assert_eq!(s.robot_id, "left");
        assert_eq!(s.watchdog.timeout_s, 0.2);
        assert_eq!(s.controller.rate_hz, 250.0);
        assert_eq!(s.limits.acceleration_rad_per_s2["iiwa_joint_1"], 5.0);
    }

    #[test]
    fn unknown_keys_are_named_with_their_section_and_file() {
        let e = Settings::from_toml_str("[controller]\nrate_hzz = 100.0\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("my.toml"), "{e}");
        assert!(e.contains("controller.rate_hzz"), "{e}");
        assert!(e.contains("rate_hz"), "{e}");
        let e = Settings::from_toml_str("colour = 1\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`colour`"), "{e}");
    }

    #[test]
    fn bad_values_are_named() {
        for (text, key) in [
            ("[controller]\nrate_hz = 0.0\n", "controller.rate_hz"),
            ("[watchdog]\ntimeout_s = -1.0\n", "watchdog.timeout_s"),
            ("[watchdog]\ntimeout_s = 0.001\n", "watchdog.timeout_s"),
            ("[limits]\nvelocity_scale = 1.5\n", "limits.velocity_scale"),
            (
                "[limits.acceleration_rad_per_s2]\nj = 0.0\n",
                "limits.acceleration_rad_per_s2.j",
            ),
            ("robot_id = \"a/b\"\n", "robot_id"),
            (
                "[simulated]\ninitial_joints_rad = [nan]\n",
                "simulated.initial_joints_rad[0]",
            ),
            ("[ros2]\nstate_timeout_ms = 0\n", "ros2.state_timeout_ms"),
            ("[ros2]\nstate_timeout_ms = 5\n", "ros2.state_timeout_ms"),
            ("[ros2]\nnamespace = \"arm\"\n", "ros2.namespace"),
            ("[ros2]\nnamespace = \"/a//b\"\n", "ros2.namespace"),
            (
                "[ros2]\njoint_states_topic = \"~/joint_states\"\n",
                "ros2.joint_states_topic",
            ),
            (
                "[ros2]\ntrajectory_topic = \"a b\"\n",
                "ros2.trajectory_topic",
            ),
        ] {
            let e = Settings::from_toml_str(text, "t.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{text:?}: {e}");
        }
        let e = Settings::from_toml_str("[controller]\nrate_hz = \"fast\"\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.toml") && e.contains("rate_hz"), "{e}");
        let e = Settings::from_toml_str("backend = \"ros3\"\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("ros3"), "{e}");
    }

    #[test]
    fn the_ros2_backend_is_chosen_and_placed_by_its_section() {
        let s = Settings::defaults().unwrap();
        assert_eq!(s.ros2.domain, 0);
        assert_eq!(s.ros2.namespace, "/");
        assert_eq!(s.ros2.distro, Distro::Jazzy);
        assert_eq!(s.ros2.joint_states_topic, "/joint_states");
        assert_eq!(
            s.ros2.trajectory_topic,
            "/joint_trajectory_controller/joint_trajectory"
        );
        assert_eq!(s.ros2.state_timeout_ms, 100);
        let s = Settings::from_toml_str(
            "backend = \"ros2\"\n[ros2]\ndomain = 7\ndistro = \"kilted\"\nnamespace = \"/arm\"\njoint_states_topic = \"joint_states\"\n",
            "t.toml",
        )
        .unwrap();
        assert_eq!(s.backend, BackendKind::Ros2);
        assert_eq!((s.ros2.domain, s.ros2.distro), (7, Distro::Kilted));
        assert_eq!(
            s.ros2.trajectory_topic,
            "/joint_trajectory_controller/joint_trajectory"
        );
        let e = Settings::from_toml_str("[ros2]\ndomain_id = 3\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("my.toml") && e.contains("ros2.domain_id"), "{e}");
        assert!(e.contains("state_timeout_ms"), "{e}");
        let e = Settings::from_toml_str("[ros2]\ndistro = \"humble\"\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("humble"), "{e}");
    }

    #[test]
    fn joint_lists_parse_or_say_which_value_is_wrong() {
        assert_eq!(parse_joint_list("0, 1.5,-2").unwrap(), vec![0.0, 1.5, -2.0]);
        assert!(parse_joint_list("0,x").unwrap_err().contains("value 2"));
        assert!(parse_joint_list("0,inf").unwrap_err().contains("value 2"));
    }

    /// The simulated arm starts where the scenarios start it (`scenarios/paper.toml`).
    #[test]
    fn the_default_initial_joints_are_the_scenarios() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let table: toml::Table = text.parse().unwrap();
        let scenario: Vec<f64> = table["robot"]["initial_joints_rad"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect();
        assert_eq!(
            Settings::defaults().unwrap().simulated.initial_joints_rad,
            scenario
        );
    }
}
