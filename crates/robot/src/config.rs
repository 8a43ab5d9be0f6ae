//! Robot configuration beside the URDF: acceleration limits, collision-shape overrides and
//! self-collision pairs to ignore. Read from TOML; unknown keys are rejected.
//!
//! ```toml
//! [limits]
//! default_acceleration_rad_per_s2 = 10.0   # revolute and continuous joints
//! default_acceleration_m_per_s2 = 2.0      # prismatic joints
//! default_velocity_rad_per_s = 1.0         # used when the URDF gives velocity="0"
//! default_velocity_m_per_s = 0.5
//! acceleration = { iiwa_joint_1 = 8.0 }    # per joint, rad/s² or m/s²
//!
//! [collision]
//! skip_adjacent = true     # skip pairs of rigid bodies joined by one joint
//! padding_m = 0.0          # added to every capsule's radius
//! ignore_pairs = [["iiwa_link_5", "iiwa_link_7"]]
//!
//! [[collision.links]]      # replaces the URDF's collision geometry of one link
//! link = "gripper"
//! capsules = [{ a = [0.0, 0.0, 0.0], b = [0.0, 0.0, 0.1], radius_m = 0.05 }]
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use crate::error::RobotError;

/// The whole configuration file. Every section and key is optional.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    #[serde(default)]
    pub limits: LimitsConfig,
    #[serde(default)]
    pub collision: CollisionConfig,
}

/// Limits the URDF does not carry.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Acceleration limit of revolute and continuous joints. Default 10 rad/s².
    #[serde(default = "default_acceleration_rad_per_s2")]
    pub default_acceleration_rad_per_s2: f64,
    /// Acceleration limit of prismatic joints. Default 2 m/s².
    #[serde(default = "default_acceleration_m_per_s2")]
    pub default_acceleration_m_per_s2: f64,
    /// Velocity limit of a revolute joint whose URDF velocity is 0 or missing. Default 1 rad/s.
    #[serde(default = "default_velocity_rad_per_s")]
    pub default_velocity_rad_per_s: f64,
    /// Velocity limit of a prismatic joint whose URDF velocity is 0 or missing. Default 0.5 m/s.
    #[serde(default = "default_velocity_m_per_s")]
    pub default_velocity_m_per_s: f64,
    /// Per-joint acceleration limits (rad/s² or m/s²), by joint name. They win over the
    /// URDF 1.2 `acceleration` attribute, which wins over the defaults.
    #[serde(default)]
    pub acceleration: BTreeMap<String, f64>,
}

fn default_acceleration_rad_per_s2() -> f64 {
    10.0
}
fn default_acceleration_m_per_s2() -> f64 {
    2.0
}
fn default_velocity_rad_per_s() -> f64 {
    1.0
}
fn default_velocity_m_per_s() -> f64 {
    0.5
}

impl Default for LimitsConfig {
    fn default() -> Self {
        Self {
            default_acceleration_rad_per_s2: default_acceleration_rad_per_s2(),
            default_acceleration_m_per_s2: default_acceleration_m_per_s2(),
            default_velocity_rad_per_s: default_velocity_rad_per_s(),
            default_velocity_m_per_s: default_velocity_m_per_s(),
            acceleration: BTreeMap::new(),
        }
    }
}

/// The collision model's configuration.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollisionConfig {
    /// Skip self-collision pairs between rigid bodies joined by a single joint. Default true.
    /// Shapes on the same rigid body (links joined by fixed joints) are always skipped.
    #[serde(default = "default_true")]
    pub skip_adjacent: bool,
    /// Added to every capsule radius, in metres. Default 0.
    #[serde(default)]
    pub padding_m: f64,
    /// Link pairs never checked against each other.
    #[serde(default)]
    pub ignore_pairs: Vec<[String; 2]>,
    /// Per-link shapes that replace the URDF's collision geometry.
    #[serde(default)]
    pub links: Vec<LinkShapeOverride>,
}

fn default_true() -> bool {
    true
}

impl Default for CollisionConfig {
    fn default() -> Self {
        Self {
            skip_adjacent: true,
            padding_m: 0.0,
            ignore_pairs: Vec::new(),
            links: Vec::new(),
        }
    }
}

/// Capsules for one link, in the link's frame. An empty list means "no collision geometry".
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkShapeOverride {
    pub link: String,
    pub capsules: Vec<CapsuleSpec>,
}

/// A capsule in a link's frame: the segment from `a` to `b`, inflated by `radius_m`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CapsuleSpec {
    pub a: [f64; 3],
    pub b: [f64; 3],
    pub radius_m: f64,
}

impl RobotConfig {
    /// Parses a configuration from TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, RobotError> {
        let config: Self = toml::from_str(text).map_err(|e| RobotError::Config {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Reads and parses a configuration file.
    pub fn from_file(path: &Path) -> Result<Self, RobotError> {
        let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Checks the numbers: positive finite limits, non-negative padding, sane capsules.
    pub fn validate(&self, origin: &str) -> Result<(), RobotError> {
        let bad = |message: String| RobotError::Config {
            origin: origin.to_owned(),
            message,
        };
        let l = &self.limits;
        for (name, value) in [
            (
                "default_acceleration_rad_per_s2",
                l.default_acceleration_rad_per_s2,
            ),
            (
                "default_acceleration_m_per_s2",
                l.default_acceleration_m_per_s2,
            ),
            ("default_velocity_rad_per_s", l.default_velocity_rad_per_s),
            ("default_velocity_m_per_s", l.default_velocity_m_per_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(bad(format!(
                    "limits.{name} must be positive and finite, got {value}"
                )));
            }
        }
        for (joint, value) in &l.acceleration {
            if !(value.is_finite() && *value > 0.0) {
                return Err(bad(format!(
                    "limits.acceleration.{joint} must be positive and finite, got {value}"
                )));
            }
        }
        let c = &self.collision;
        if !(c.padding_m.is_finite() && c.padding_m >= 0.0) {
            return Err(bad(format!(
                "collision.padding_m must be non-negative and finite, got {}",
                c.padding_m
            )));
        }
        for link in &c.links {
            for capsule in &link.capsules {
                let finite = capsule.a.iter().chain(&capsule.b).all(|v| v.is_finite());
                if !(finite && capsule.radius_m.is_finite() && capsule.radius_m >= 0.0) {
                    return Err(bad(format!(
                        "collision.links `{}`: capsule needs finite points and a non-negative radius",
                        link.link
                    )));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_apply_to_an_empty_file() {
        let config = RobotConfig::from_toml_str("", "test").unwrap();
        assert_eq!(config, RobotConfig::default());
        assert_eq!(config.limits.default_acceleration_rad_per_s2, 10.0);
        assert!(config.collision.skip_adjacent);
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let err =
            RobotConfig::from_toml_str("[limits]\nacceleraton = 3.0\n", "t.toml").unwrap_err();
        assert!(err.to_string().contains("acceleraton"), "{err}");
    }

    #[test]
    fn negative_values_are_rejected() {
        let err =
            RobotConfig::from_toml_str("[collision]\npadding_m = -0.1\n", "t.toml").unwrap_err();
        assert!(err.to_string().contains("padding_m"), "{err}");
        let err =
            RobotConfig::from_toml_str("[limits.acceleration]\nj1 = 0.0\n", "t.toml").unwrap_err();
        assert!(err.to_string().contains("j1"), "{err}");
    }

    #[test]
    fn overrides_parse() {
        let text = r#"
            [collision]
            ignore_pairs = [["a", "b"]]
            [[collision.links]]
            link = "tool"
            capsules = [{ a = [0.0, 0.0, 0.0], b = [0.0, 0.0, 0.1], radius_m = 0.05 }]
        "#;
        let config = RobotConfig::from_toml_str(text, "t.toml").unwrap();
        assert_eq!(
            config.collision.ignore_pairs,
            vec![["a".to_owned(), "b".to_owned()]]
        );
        assert_eq!(config.collision.links[0].capsules[0].radius_m, 0.05);
    }
}
