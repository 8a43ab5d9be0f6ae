//! The edge camera's settings: a TOML file (`--settings`) over the documented defaults
//! (`config/default.toml`, embedded), with command-line overrides on top. Unknown keys are
//! rejected; [`Settings::validate`] checks every value before anything starts.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sightline_perception::DepthCodec;
use sightline_schemas::Keys;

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
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SourceSettings {
    pub kind: SourceKind,
    pub sim: SimSettings,
    pub recorded: RecordedSettings,
}

impl Default for SourceSettings {
    fn default() -> Self {
        SourceSettings {
            kind: SourceKind::Sim,
            sim: SimSettings::default(),
            recorded: RecordedSettings::default(),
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

impl Settings {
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
    fn settings_round_trip_through_toml() {
        let mut s = Settings {
            clock_offset_ms: -200,
            ..Settings::default()
        };
        s.source.kind = SourceKind::Recorded;
        s.source.recorded.dir = "/tmp/rec".into();
        assert_eq!(Settings::from_toml(&s.to_toml(), "x").unwrap(), s);
    }
}
