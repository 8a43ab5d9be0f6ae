//! The edge camera's settings: a TOML file (`--settings`) over the documented defaults
//! (`config/default.toml`, embedded), with command-line overrides on top. Unknown keys are
//! rejected; [`Settings::validate`] checks every value before anything starts.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sightline_perception::{DepthCodec, RangeLimits};
use sightline_schemas::Keys;
use sightline_transport::ros2::{Distro, Ros2Settings, fully_qualified};

use crate::source::MountFile;

/// The documented default settings file, as shipped.
pub const DEFAULT_SETTINGS_TOML: &str = include_str!("../config/default.toml");

/// Why settings could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    #[error("cannot read settings file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("malformed settings file {path}: {source}")]
    Parse {
        path: String,
        source: Box<toml::de::Error>,
    },
    #[error("invalid setting `{field}` = {value}: {reason}")]
    Invalid {
        field: &'static str,
        value: String,
        reason: String,
    },
}

fn invalid(field: &'static str, value: impl ToString, reason: impl Into<String>) -> SettingsError {
    SettingsError::Invalid {
        field,
        value: value.to_string(),
        reason: reason.into(),
    }
}

/// Everything an edge camera process is told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    pub camera_id: String,
    pub prefix: String,
    pub rate_hz: f64,
    pub codec: DepthCodec,
    pub zstd_level: i32,
    pub clock_offset_ms: i64,
    pub status_every_s: f64,
    pub source: SourceSettings,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            camera_id: "wrist".into(),
            prefix: Keys::DEFAULT_PREFIX.into(),
            rate_hz: 0.0,
            codec: DepthCodec::Rvl,
            zstd_level: sightline_perception::codec::DEFAULT_ZSTD_LEVEL,
            clock_offset_ms: 0,
            status_every_s: 5.0,
            source: SourceSettings::default(),
        }
    }
}

/// Which source feeds the camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    /// Render the simulator's published world.
    Sim,
    /// Play a folder of recorded 16-bit depth PNGs.
    Recorded,
    /// Take a ROS 2 camera driver's depth image and camera info (and optionally an image
    /// for marker detection) over rmw_zenoh.
    Ros2,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SourceSettings {
    pub kind: SourceKind,
    pub sim: SimSettings,
    pub recorded: RecordedSettings,
    pub ros2: Ros2SourceSettings,
}

impl Default for SourceSettings {
    fn default() -> Self {
        SourceSettings {
            kind: SourceKind::Sim,
            sim: SimSettings::default(),
            recorded: RecordedSettings::default(),
            ros2: Ros2SourceSettings::default(),
        }
    }
}

/// Marker detection of a simulated camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkerMode {
    /// Geometric for a camera on the robot, none for one fixed in the world.
    Auto,
    /// Decided from the simulator's geometry (`sightline_sim::GeometricDetector`).
    Geometric,
    /// The AprilTag detector on the camera's rendered intensity image
    /// (`sightline_sim::RenderedDetector`, the scenario's `[detection.rendered]`): the
    /// markers it read, their corners and reprojection errors, and the fused target pose.
    Rendered,
    /// No detection: depth only.
    None,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimSettings {
    /// Scenario file; empty = the embedded `scenarios/paper.toml`.
    pub scenario: PathBuf,
    /// The scenario camera to be; empty = the one whose id is `camera_id`.
    pub scenario_camera: String,
    pub robot_id: String,
    pub markers: MarkerMode,
    pub noise: bool,
    pub stale_after_ms: u64,
    pub joint_tolerance_ms: u64,
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            scenario: PathBuf::new(),
            scenario_camera: String::new(),
            robot_id: "iiwa".into(),
            markers: MarkerMode::Auto,
            noise: true,
            stale_after_ms: 250,
            joint_tolerance_ms: 50,
        }
    }
}

/// What a recording does at its last frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum AtEnd {
    /// Start again at the first frame.
    Loop,
    /// End the process (exit 0).
    Stop,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordedSettings {
    pub dir: PathBuf,
    pub camera_info: PathBuf,
    pub at_end: AtEnd,
}

impl Default for RecordedSettings {
    fn default() -> Self {
        RecordedSettings {
            dir: PathBuf::new(),
            camera_info: PathBuf::from("camera_info.toml"),
            at_end: AtEnd::Loop,
        }
    }
}

/// A ROS 2 camera driver as the source (`kind = "ros2"`): where it publishes, and what
/// its messages do not say (where the camera is, what range its depth is good for, which
/// target's tags its image shows).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2SourceSettings {
    /// `ROS_DOMAIN_ID` of the driver.
    pub domain: u32,
    /// The namespace relative topic names resolve in (and this camera's node lives in).
    pub namespace: String,
    pub distro: Distro,
    /// `sensor_msgs/Image`, `16UC1` millimetres or `32FC1` metres; "" =
    /// `/<camera_id>/depth/image_raw`.
    pub depth_topic: String,
    /// `sensor_msgs/CameraInfo` of the depth image (its intrinsics); "" =
    /// `/<camera_id>/depth/camera_info`.
    pub info_topic: String,
    /// A `mono8`/`rgb8`/`bgr8` image registered to the depth image (same size and
    /// intrinsics) on which the AprilTag detector runs; "" = no marker detection.
    pub image_topic: String,
    /// No depth image for this long is reported (the camera keeps running).
    pub silent_after_ms: u64,
    /// Depths outside `[min, max]` metres carry no measurement. Absent: the scenario
    /// camera's (built with the simulator), else [`DEFAULT_ROS2_RANGE_M`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub range_m: Option<[f64; 2]>,
    /// A target layout file (TOML, as `sightline detect --layout` reads): the tags on the
    /// target and where. "" = the scenario's target (built with the simulator).
    pub target_layout: PathBuf,
    /// Where the camera is (`[source.ros2.mount.world]` or `[source.ros2.mount.robot_link]`,
    /// as in a recording's camera info file). Absent: the scenario camera's (built with
    /// the simulator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mount: Option<MountFile>,
}

/// The depth range of a ROS 2 camera when neither the settings nor a scenario give one.
pub const DEFAULT_ROS2_RANGE_M: [f64; 2] = [0.25, 6.0];

impl Default for Ros2SourceSettings {
    fn default() -> Self {
        let ros2 = Ros2Settings::default();
        Ros2SourceSettings {
            domain: ros2.domain,
            namespace: ros2.namespace,
            distro: ros2.distro,
            depth_topic: String::new(),
            info_topic: String::new(),
            image_topic: String::new(),
            silent_after_ms: 500,
            range_m: None,
            target_layout: PathBuf::new(),
            mount: None,
        }
    }
}

/// A ROS 2 source's topics, fully qualified.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Topics {
    pub depth: String,
    pub info: String,
    /// `None`: no marker detection.
    pub image: Option<String>,
}

impl Ros2SourceSettings {
    /// Where the node lives on the ROS graph.
    pub fn ros2(&self) -> Ros2Settings {
        Ros2Settings {
            domain: self.domain,
            namespace: self.namespace.clone(),
            distro: self.distro,
        }
    }

    /// The range from the settings, if they give one.
    pub fn range(&self) -> Option<RangeLimits> {
        self.range_m
            .map(|[min_m, max_m]| RangeLimits { min_m, max_m })
    }
}

impl Settings {
    /// The topics a ROS 2 source subscribes, the defaults filled in from `camera_id`, each
    /// checked as a ROS 2 name.
    pub fn ros2_topics(&self) -> Result<Ros2Topics, SettingsError> {
        let r = &self.source.ros2;
        let id = &self.camera_id;
        let resolve = |field: &'static str, topic: &str, default: String| {
            let topic = if topic.is_empty() {
                default
            } else {
                topic.to_owned()
            };
            fully_qualified(&r.namespace, &topic).map_err(|e| invalid(field, &topic, e.to_string()))
        };
        Ok(Ros2Topics {
            depth: resolve(
                "source.ros2.depth_topic",
                &r.depth_topic,
                format!("/{id}/depth/image_raw"),
            )?,
            info: resolve(
                "source.ros2.info_topic",
                &r.info_topic,
                format!("/{id}/depth/camera_info"),
            )?,
            image: if r.image_topic.is_empty() {
                None
            } else {
                Some(resolve(
                    "source.ros2.image_topic",
                    &r.image_topic,
                    String::new(),
                )?)
            },
        })
    }

    /// The ROS 2 node name of this camera: `sightline_camera_<camera_id>`, every character
    /// a ROS 2 name may not hold written `_`.
    pub fn ros2_node_name(&self) -> String {
        let id: String = self
            .camera_id
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        format!("sightline_camera_{id}")
    }

    /// Parses a settings file's text over the defaults; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, SettingsError> {
        toml::from_str(text).map_err(|source| SettingsError::Parse {
            path: origin.to_owned(),
            source: Box::new(source),
        })
    }

    /// Reads a settings file over the defaults (not yet validated: flags may follow).
    pub fn load(path: &Path) -> Result<Self, SettingsError> {
        let text = std::fs::read_to_string(path).map_err(|source| SettingsError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The settings as a TOML document.
    pub fn to_toml(&self) -> String {
        // Plain data with string keys: serialisation cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// The key layout these settings publish under.
    pub fn keys(&self) -> Result<Keys, SettingsError> {
        Keys::new(&self.prefix).map_err(|e| invalid("prefix", &self.prefix, e.to_string()))
    }

    /// The scenario camera a simulated source renders.
    /// The rate to use when the source's own is `source_rate_hz`.
    pub fn rate_or(&self, source_rate_hz: f64) -> f64 {
        if self.rate_hz > 0.0 {
            self.rate_hz
        } else {
            source_rate_hz
        }
    }

    pub fn scenario_camera(&self) -> &str {
        if self.source.sim.scenario_camera.is_empty() {
            &self.camera_id
        } else {
            &self.source.sim.scenario_camera
        }
    }

    /// Checks every value; run after the command-line overrides.
    pub fn validate(&self) -> Result<(), SettingsError> {
        sightline_schemas::keys::check_id(&self.camera_id)
            .map_err(|reason| invalid("camera_id", format!("{:?}", self.camera_id), reason))?;
        self.keys()?;
        if !(self.rate_hz == 0.0 || (self.rate_hz > 0.0 && self.rate_hz <= 1000.0)) {
            return Err(invalid(
                "rate_hz",
                self.rate_hz,
                "must be 0 (the source's own rate) or in (0, 1000]",
            ));
        }
        let levels = zstd_levels();
        if !levels.contains(&self.zstd_level) {
            return Err(invalid(
                "zstd_level",
                self.zstd_level,
                format!("must be in {}..={}", levels.start(), levels.end()),
            ));
        }
        const HOUR_MS: i64 = 3_600_000;
        if self.clock_offset_ms.abs() > HOUR_MS {
            return Err(invalid(
                "clock_offset_ms",
                self.clock_offset_ms,
                "must be within one hour (±3600000)",
            ));
        }
        if !(self.status_every_s.is_finite() && self.status_every_s >= 0.0) {
            return Err(invalid(
                "status_every_s",
                self.status_every_s,
                "must be finite and not negative",
            ));
        }
        match self.source.kind {
            SourceKind::Sim => {
                let sim = &self.source.sim;
                sightline_schemas::keys::check_id(&sim.robot_id).map_err(|reason| {
                    invalid("source.sim.robot_id", format!("{:?}", sim.robot_id), reason)
                })?;
                if sim.stale_after_ms == 0 {
                    return Err(invalid("source.sim.stale_after_ms", 0, "must be positive"));
                }
            }
            SourceKind::Recorded => {
                if self.source.recorded.dir.as_os_str().is_empty() {
                    return Err(invalid(
                        "source.recorded.dir",
                        "\"\"",
                        "a recorded source needs its folder (--recording DIR)",
                    ));
                }
            }
            SourceKind::Ros2 => self.validate_ros2()?,
        }
        Ok(())
    }

    fn validate_ros2(&self) -> Result<(), SettingsError> {
        let r = &self.source.ros2;
        if r.namespace != "/" {
            fully_qualified("/", &r.namespace).map_err(|e| {
                invalid(
                    "source.ros2.namespace",
                    format!("{:?}", r.namespace),
                    e.to_string(),
                )
            })?;
        }
        self.ros2_topics()?;
        if r.silent_after_ms == 0 {
            return Err(invalid(
                "source.ros2.silent_after_ms",
                0,
                "must be positive",
            ));
        }
        if let Some(range) = r.range() {
            range.validate().map_err(|e| {
                invalid(
                    "source.ros2.range_m",
                    format!("{:?}", r.range_m.unwrap_or_default()),
                    e.to_string(),
                )
            })?;
        }
        if let Some(mount) = &r.mount {
            mount
                .to_mount()
                .map_err(|reason| invalid("source.ros2.mount", format!("{mount:?}"), reason))?;
        }
        Ok(())
    }
}

/// zstd's accepted compression levels.
fn zstd_levels() -> std::ops::RangeInclusive<i32> {
    1..=22
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_default_file_is_the_default() {
        let parsed = Settings::from_toml(DEFAULT_SETTINGS_TOML, "default.toml").unwrap();
        assert_eq!(parsed, Settings::default());
        parsed.validate().unwrap();
    }

    #[test]
    fn an_empty_file_gives_the_defaults_and_a_partial_one_overrides_only_its_keys() {
        assert_eq!(Settings::from_toml("", "x").unwrap(), Settings::default());
        let s = Settings::from_toml(
            "camera_id = \"external\"\n[source.sim]\nnoise = false\n",
            "x",
        )
        .unwrap();
        assert_eq!(s.camera_id, "external");
        assert!(!s.source.sim.noise);
        assert_eq!(s.source.sim.robot_id, "iiwa");
        assert_eq!(s.scenario_camera(), "external");
    }

    #[test]
    fn unknown_keys_are_rejected_at_every_level() {
        for text in [
            "surprise = 1\n",
            "[source]\nsurprise = 1\n",
            "[source.sim]\nsurprise = 1\n",
            "[source.recorded]\nsurprise = 1\n",
            "[source.ros2]\nsurprise = 1\n",
            "[source.ros2.mount.world]\ntranslation_m = [0.0, 0.0, 0.0]\nrotation_xyzw = [0.0, 0.0, 0.0, 1.0]\nsurprise = 1\n",
            "codec = \"jpeg\"\n",
        ] {
            assert!(
                matches!(
                    Settings::from_toml(text, "x"),
                    Err(SettingsError::Parse { .. })
                ),
                "{text:?} accepted"
            );
        }
    }

    #[test]
    fn bad_values_are_named_in_the_error() {
        let ros2 = "[source]\nkind = \"ros2\"\n[source.ros2]\n";
        let ros2_cases = [
            (
                format!("{ros2}depth_topic = \"a b\"\n"),
                "source.ros2.depth_topic",
            ),
            (
                format!("{ros2}info_topic = \"/x//y\"\n"),
                "source.ros2.info_topic",
            ),
            (
                format!("{ros2}image_topic = \"~/image\"\n"),
                "source.ros2.image_topic",
            ),
            (
                format!("{ros2}namespace = \"/a b\"\n"),
                "source.ros2.namespace",
            ),
            (
                format!("{ros2}silent_after_ms = 0\n"),
                "source.ros2.silent_after_ms",
            ),
            (
                format!("{ros2}range_m = [2.0, 1.0]\n"),
                "source.ros2.range_m",
            ),
            (
                format!(
                    "{ros2}[source.ros2.mount.world]\ntranslation_m = [0.0, 0.0, 0.0]\nrotation_xyzw = [0.0, 0.0, 0.0, 0.0]\n"
                ),
                "source.ros2.mount",
            ),
            // The default topics take the camera id, which must then be a ROS 2 name too.
            (
                format!("camera_id = \"cam-1\"\n{ros2}"),
                "source.ros2.depth_topic",
            ),
        ];
        for (text, field) in ros2_cases {
            let error = Settings::from_toml(&text, "x")
                .unwrap()
                .validate()
                .unwrap_err()
                .to_string();
            assert!(error.contains(field), "{text:?}: {error}");
        }
        let cases: [(&str, &str); 7] = [
            ("camera_id = \"a/b\"\n", "camera_id"),
            ("prefix = \"\"\n", "prefix"),
            ("rate_hz = -1.0\n", "rate_hz"),
            ("zstd_level = 99\n", "zstd_level"),
            ("clock_offset_ms = 99999999\n", "clock_offset_ms"),
            ("[source]\nkind = \"recorded\"\n", "source.recorded.dir"),
            ("[source.sim]\nrobot_id = \"*\"\n", "source.sim.robot_id"),
        ];
        for (text, field) in cases {
            let error = Settings::from_toml(text, "x")
                .unwrap()
                .validate()
                .unwrap_err()
                .to_string();
            assert!(error.contains(field), "{text:?}: {error}");
        }
    }

    #[test]
    fn the_scenario_camera_files_parse_and_validate() {
        for (text, id) in [
            (include_str!("../config/wrist.toml"), "wrist"),
            (include_str!("../config/external.toml"), "external"),
        ] {
            let s = Settings::from_toml(text, id).unwrap();
            s.validate().unwrap();
            assert_eq!(s.camera_id, id);
            assert_eq!(s.scenario_camera(), id);
        }
    }

    #[test]
    fn a_ros2_source_takes_its_topics_from_the_camera_id_unless_given() {
        let mut s =
            Settings::from_toml("camera_id = \"wrist\"\n[source]\nkind = \"ros2\"\n", "x").unwrap();
        s.validate().unwrap();
        assert_eq!(
            s.ros2_topics().unwrap(),
            Ros2Topics {
                depth: "/wrist/depth/image_raw".into(),
                info: "/wrist/depth/camera_info".into(),
                image: None,
            }
        );
        s.source.ros2.namespace = "/arm".into();
        s.source.ros2.depth_topic = "camera/depth".into();
        s.source.ros2.image_topic = "/camera/color/image_raw".into();
        let topics = s.ros2_topics().unwrap();
        assert_eq!(topics.depth, "/arm/camera/depth");
        assert_eq!(topics.info, "/wrist/depth/camera_info");
        assert_eq!(topics.image.as_deref(), Some("/camera/color/image_raw"));
        s.camera_id = "cam.1".into();
        assert_eq!(s.ros2_node_name(), "sightline_camera_cam_1");
    }

    #[test]
    fn settings_round_trip_through_toml() {
        let mut s = Settings {
            clock_offset_ms: -200,
            ..Settings::default()
        };
        s.source.kind = SourceKind::Recorded;
        s.source.recorded.dir = "/tmp/rec".into();
        assert_eq!(Settings::from_toml(&s.to_toml(), "x").unwrap(), s);
        s.source.kind = SourceKind::Ros2;
        s.source.ros2.domain = 3;
        s.source.ros2.image_topic = "/camera/color/image_raw".into();
        s.source.ros2.range_m = Some([0.3, 4.0]);
        s.source.ros2.mount = Some(MountFile::RobotLink {
            link: "camera_optical_frame".into(),
            translation_m: [0.0, 0.0, 0.01],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        });
        s.validate().unwrap();
        assert_eq!(Settings::from_toml(&s.to_toml(), "x").unwrap(), s);
    }
}
