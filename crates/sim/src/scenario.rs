//! The scenario file: every detail of the paper's Section V that DESIGN.md leaves open,
//! fixed in one TOML file (`scenarios/paper.toml`) so results stay comparable.
//!
//! The file is embedded in the crate ([`ScenarioFile::paper`]) and can also be loaded from
//! disk ([`ScenarioFile::load`]). Every struct rejects unknown keys. [`Overrides`] makes
//! harder cases than the paper's without editing the file.

use std::path::Path;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// The shipped scenario file, as the repository fixes it.
pub const PAPER_SCENARIO_TOML: &str = include_str!("../../../scenarios/paper.toml");

/// Errors loading or validating a scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("malformed scenario file {path}: {source}")]
    Parse {
        path: String,
        source: Box<toml::de::Error>,
    },
    #[error("invalid scenario: {field} = {value}: {reason}")]
    Invalid {
        field: &'static str,
        value: String,
        reason: &'static str,
    },
    #[error("invalid scenario: detection.rendered: {reason}")]
    InvalidRendered { reason: String },
    #[error("unknown case {0:?} (expected one of s1-0, s1-1, s1-2, s2-stop, s2-move)")]
    UnknownCase(String),
}

/// The five cases of Tables I and II.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Case {
    /// Scenario 1 with this many obstacles passing between arm and target (paper: 0, 1, 2).
    Scenario1 { obstacles: u32 },
    /// Scenario 2, an obstacle that moves in and stops in the line of sight; target still.
    Scenario2Stop,
    /// Scenario 2 with the target moving.
    Scenario2Move,
}

impl Case {
    /// The paper's five cases, in the tables' order.
    pub const PAPER: [Case; 5] = [
        Case::Scenario1 { obstacles: 0 },
        Case::Scenario1 { obstacles: 1 },
        Case::Scenario1 { obstacles: 2 },
        Case::Scenario2Stop,
        Case::Scenario2Move,
    ];

    /// Short name used on the command line and in JSON: `s1-0`, `s1-1`, `s1-2`, `s2-stop`,
    /// `s2-move`.
    pub fn name(&self) -> String {
        match self {
            Case::Scenario1 { obstacles } => format!("s1-{obstacles}"),
            Case::Scenario2Stop => "s2-stop".to_owned(),
            Case::Scenario2Move => "s2-move".to_owned(),
        }
    }

    /// Parses [`Case::name`]'s form. `s1-N` accepts any N (a harder case than the paper's).
    pub fn parse(name: &str) -> Result<Case, ScenarioError> {
        let name = name.trim().to_ascii_lowercase();
        match name.as_str() {
            "s2-stop" => return Ok(Case::Scenario2Stop),
            "s2-move" => return Ok(Case::Scenario2Move),
            _ => {}
        }
        if let Some(n) = name.strip_prefix("s1-")
            && let Ok(obstacles) = n.parse::<u32>()
            && obstacles <= 16
        {
            return Ok(Case::Scenario1 { obstacles });
        }
        Err(ScenarioError::UnknownCase(name))
    }

    /// True when the target moves in this case.
    pub fn target_moves(&self) -> bool {
        !matches!(self, Case::Scenario2Stop)
    }
}

impl std::fmt::Display for Case {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

/// A closed interval from which a value is drawn uniformly.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

impl Range {
    pub fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    fn check(&self, field: &'static str) -> Result<(), ScenarioError> {
        if !(self.min.is_finite() && self.max.is_finite() && self.min <= self.max) {
            return Err(ScenarioError::Invalid {
                field,
                value: format!("[{}, {}]", self.min, self.max),
                reason: "needs finite min <= max",
            });
        }
        Ok(())
    }
}

/// The whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    pub timing: Timing,
    pub world: WorldSpec,
    pub robot: RobotSpec,
    pub target: TargetSpec,
    pub detection: DetectionSpec,
    pub wrist_camera: CameraSpec,
    pub external_camera: CameraSpec,
    pub scenario1: Scenario1Spec,
    pub scenario2: Scenario2Spec,
}

/// The lock-step clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// Control period (paper: 50 ms).
    pub step_s: f64,
    /// Steps per test (paper: 100).
    pub steps: u32,
    /// Collision checks (and arm/world integration) per step, so that a fast obstacle
    /// cannot pass through a link between two checks.
    pub substeps: u32,
}

/// Static parts of the world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    /// Height of the floor plane (z up).
    pub floor_z_m: f64,
    /// Where the robot's base link `iiwa_link_0` stands; its axes are the world's.
    pub base_in_world_m: [f64; 3],
    /// The pedestal is a box from the floor up to the base, centred under it.
    pub pedestal_half_width_m: f64,
}

/// The arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// URDF path, relative to the repository root.
    pub urdf: String,
    pub base_link: String,
    /// The planner's and the IK's tip: the wrist camera's optical frame.
    pub tip_link: String,
    /// Joint positions at the start of every test (rad).
    pub initial_joints_rad: Vec<f64>,
}

/// The target cube.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// Edge length of the cube (a marker on each face).
    pub edge_m: f64,
    /// Speed along each straight segment (paper: 0.5 m/s).
    pub speed_m_per_s: f64,
    /// The box the target's centre stays in (paper: x = −1.0, y ∈ [1.8, 2.4],
    /// z ∈ [1.0, 2.0]).
    pub box_min_m: [f64; 3],
    pub box_max_m: [f64; 3],
    /// The centre at t = 0.
    pub start_m: [f64; 3],
    /// Each straight segment lasts a time drawn from this range (s), unless the box's wall
    /// ends it first; at its end (or at the wall) a new heading is drawn.
    pub segment_duration_s: Range,
}

/// Geometric marker detection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionSpec {
    /// A face's marker is readable when the angle between its normal and the direction to
    /// the camera is at most this (degrees).
    pub max_face_angle_deg: f64,
    /// The target's centre must project at least this far inside the image border (px).
    pub image_margin_px: f64,
    /// Standard deviation of the reported position, per axis (m).
    pub position_noise_m: f64,
    /// Standard deviation of the reported rotation, per axis of a small rotation (rad).
    pub rotation_noise_rad: f64,
    /// The image-based detection (`--detection rendered`): how the wrist camera's
    /// intensity image is rendered and read. The four fields above are the geometric
    /// detection's only; the rendered one decides nothing from geometry.
    #[serde(default)]
    pub rendered: RenderedDetectionSpec,
}

/// Rendered detection: the target cube's real AprilTag patterns drawn into the camera's
/// intensity image (hidden where the arm, an obstacle or a static solid is nearer), with
/// blur, noise, lighting and motion blur, then read by `sightline_fiducial`'s detector.
/// Every field has a default; `[detection.rendered]` may give any subset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderedDetectionSpec {
    /// Exposure time (s): the target and the camera move during it (motion blur). 0: a
    /// still image. Default 0.01.
    pub exposure_s: f64,
    /// Grey level of every other surface in view (floor, pedestal, people, the arm), 0–255.
    /// Default 90.
    pub surface_level: u8,
    /// A found pose this recent (s) is the prior that settles a single tag's planar
    /// ambiguity. 0: no prior. Default 0.5.
    pub prior_max_age_s: f64,
    /// The image: lighting, blur, sensor noise, reflectances, supersampling, motion samples
    /// (`sightline_fiducial::RenderOptions`; its `seed` is replaced per frame by the test's
    /// seeded stream, and `background_level` is the grey where nothing is in view).
    pub image: sightline_fiducial::RenderOptions,
    /// The AprilTag detector (`sightline_fiducial::DetectorConfig`). The default searches
    /// quads at full resolution (`decimation = 1`): the cube's tags are small.
    pub detector: sightline_fiducial::DetectorConfig,
    /// Pose estimation and fusion (`sightline_fiducial::PoseConfig`).
    pub pose: sightline_fiducial::PoseConfig,
    /// The tags on the target. Default (absent): one 36h11 tag on each face of the cube,
    /// ids 0–5 on faces +x, −x, +y, −y, +z, −z (the simulator's face order, which the
    /// wire's marker ids follow), the black border 8/10 of the edge (printed to the face's
    /// edges, AprilTag's white quiet zone filling the rest).
    pub layout: Option<sightline_fiducial::TargetLayout>,
}

impl Default for RenderedDetectionSpec {
    fn default() -> Self {
        Self {
            exposure_s: 0.01,
            surface_level: 90,
            prior_max_age_s: 0.5,
            image: sightline_fiducial::RenderOptions::default(),
            detector: sightline_fiducial::DetectorConfig {
                decimation: 1.0,
                ..sightline_fiducial::DetectorConfig::default()
            },
            pose: sightline_fiducial::PoseConfig::default(),
            layout: None,
        }
    }
}

impl RenderedDetectionSpec {
    /// The tag layout: the configured one, or the cube of `edge_m` with ids 0–5.
    pub fn layout(
        &self,
        edge_m: f64,
    ) -> Result<sightline_fiducial::TargetLayout, sightline_fiducial::FiducialError> {
        match &self.layout {
            Some(layout) => {
                layout.validate()?;
                Ok(layout.clone())
            }
            None => {
                sightline_fiducial::TargetLayout::cube(edge_m, 0.8 * edge_m, [0, 1, 2, 3, 4, 5])
            }
        }
    }

    /// Checks every value (the target's edge gives the default layout).
    pub fn validate(&self, edge_m: f64) -> Result<(), ScenarioError> {
        let invalid = |reason: String| ScenarioError::InvalidRendered { reason };
        if !(self.exposure_s.is_finite() && (0.0..=0.5).contains(&self.exposure_s)) {
            return Err(invalid(format!(
                "exposure_s = {}: must be 0 to 0.5 s",
                self.exposure_s
            )));
        }
        if !(self.prior_max_age_s.is_finite() && self.prior_max_age_s >= 0.0) {
            return Err(invalid(format!(
                "prior_max_age_s = {}: must be finite and not negative",
                self.prior_max_age_s
            )));
        }
        self.image
            .validate()
            .map_err(|e| invalid(format!("image: {e}")))?;
        self.detector
            .validate()
            .map_err(|e| invalid(format!("detector: {e}")))?;
        self.pose
            .validate()
            .map_err(|e| invalid(format!("pose: {e}")))?;
        let layout = self
            .layout(edge_m)
            .map_err(|e| invalid(format!("layout: {e}")))?;
        if layout.family != self.detector.family {
            return Err(invalid(format!(
                "layout family {} differs from the detector's {}",
                layout.family, self.detector.family
            )));
        }
        Ok(())
    }
}

/// Where a camera is: on the robot's tip link, or fixed in the world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum MountSpec {
    /// Rigidly at the robot link named (its optical frame is that link's frame).
    RobotLink { link: String },
    /// Fixed in the world at `position_m`, looking at `look_at_m`, its image's "up" as
    /// close to world +z as the view allows.
    World {
        position_m: [f64; 3],
        look_at_m: [f64; 3],
    },
}

/// An RGB-D camera's depth stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    pub id: String,
    pub mount: MountSpec,
    pub width_px: u32,
    pub height_px: u32,
    /// Full horizontal and vertical field of view (degrees).
    pub hfov_deg: f64,
    pub vfov_deg: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Depth unit (m per count) of the 16-bit image.
    pub depth_scale_m: f64,
    /// Depth noise: standard deviation `noise_a_m + noise_b_per_m * z²` (metres).
    pub noise_a_m: f64,
    pub noise_b_per_m: f64,
    /// No return where the surface is seen more obliquely than this (degrees between the
    /// ray and the surface normal).
    pub grazing_max_deg: f64,
}

/// Scenario 1: person-sized obstacles keep passing between the arm and the target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario1Spec {
    /// Capsule radius (paper's reading: 0.15–0.25 m).
    pub radius_m: Range,
    /// Height of the person (the capsule stands on the floor).
    pub height_m: Range,
    /// Walking speed, drawn once per obstacle (paper: 0.8–1.2 m/s).
    pub speed_m_per_s: Range,
    /// Each pass crosses the vertical plane x = `crossing_x_m` (the plane holding the base
    /// and the target box) at a y drawn from this range: between the arm and the target.
    pub crossing_x_m: f64,
    pub crossing_y_m: Range,
    /// Heading of a pass, measured from the ±x axis in the floor plane (degrees).
    pub heading_deg: Range,
    /// A pass starts this far before its crossing point and ends as far after it.
    pub pass_half_length_m: f64,
    /// At t = 0 the first pass is this far before its crossing point.
    pub first_crossing_distance_m: Range,
}

/// Scenario 2: one obstacle walks in and stops in the camera's line of sight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario2Spec {
    pub radius_m: Range,
    pub height_m: Range,
    pub speed_m_per_s: Range,
    /// The obstacle stops on the segment from the initial camera position to the target's
    /// start, at this fraction of the way from the camera.
    pub stop_fraction: Range,
    /// It walks this far to its stop (m), from either side.
    pub approach_distance_m: Range,
    /// Heading of the approach, measured from the ±x axis (degrees).
    pub heading_deg: Range,
}

/// Harder cases than the paper's, applied on top of the file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    /// Obstacle speed range for both scenarios (m/s).
    pub obstacle_speed_m_per_s: Option<Range>,
    /// Target speed (m/s).
    pub target_speed_m_per_s: Option<f64>,
    /// Multiplies both cameras' depth noise.
    pub depth_noise_scale: Option<f64>,
    /// Probability that a camera's frame (and its detection) is lost in a step.
    pub camera_dropout: Option<f64>,
}

impl ScenarioFile {
    /// The shipped scenario file (`scenarios/paper.toml`).
    pub fn paper() -> Self {
        // The embedded file is part of the crate and is tested: failing here is a bug.
        Self::from_toml(PAPER_SCENARIO_TOML, "scenarios/paper.toml")
            .expect("the embedded scenarios/paper.toml is valid")
    }

    /// Loads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and validates a scenario file's text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|source| ScenarioError::Parse {
            path: origin.to_owned(),
            source: Box::new(source),
        })?;
        file.validate()?;
        Ok(file)
    }

    /// Checks ranges and signs; every constructor calls it.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ScenarioError::Invalid {
                    field,
                    value: v.to_string(),
                    reason: "must be finite and positive",
                })
            }
        };
        positive("timing.step_s", self.timing.step_s)?;
        if self.timing.steps == 0 || self.timing.substeps == 0 {
            return Err(ScenarioError::Invalid {
                field: "timing.steps/substeps",
                value: format!("{}/{}", self.timing.steps, self.timing.substeps),
                reason: "must be at least 1",
            });
        }
        positive("target.edge_m", self.target.edge_m)?;
        if !(self.target.speed_m_per_s.is_finite() && self.target.speed_m_per_s >= 0.0) {
            return Err(ScenarioError::Invalid {
                field: "target.speed_m_per_s",
                value: self.target.speed_m_per_s.to_string(),
                reason: "must be finite and not negative",
            });
        }
        for i in 0..3 {
            if !(self.target.box_min_m[i] <= self.target.start_m[i]
                && self.target.start_m[i] <= self.target.box_max_m[i])
            {
                return Err(ScenarioError::Invalid {
                    field: "target.start_m",
                    value: format!("{:?}", self.target.start_m),
                    reason: "must lie inside the target box",
                });
            }
        }
        self.target
            .segment_duration_s
            .check("target.segment_duration_s")?;
        positive(
            "target.segment_duration_s.min",
            self.target.segment_duration_s.min,
        )?;
        for cam in [&self.wrist_camera, &self.external_camera] {
            positive("camera.hfov_deg", cam.hfov_deg)?;
            positive("camera.vfov_deg", cam.vfov_deg)?;
            positive("camera.depth_scale_m", cam.depth_scale_m)?;
            positive("camera.max_range_m", cam.max_range_m)?;
            if cam.width_px == 0 || cam.height_px == 0 || cam.hfov_deg >= 179.0 {
                return Err(ScenarioError::Invalid {
                    field: "camera",
                    value: cam.id.clone(),
                    reason: "needs a non-empty image and a field of view below 179°",
                });
            }
            if !(cam.min_range_m >= 0.0 && cam.min_range_m < cam.max_range_m) {
                return Err(ScenarioError::Invalid {
                    field: "camera.min_range_m",
                    value: cam.min_range_m.to_string(),
                    reason: "must be in [0, max_range_m)",
                });
            }
        }
        self.detection.rendered.validate(self.target.edge_m)?;
        let s1 = &self.scenario1;
        s1.radius_m.check("scenario1.radius_m")?;
        s1.height_m.check("scenario1.height_m")?;
        s1.speed_m_per_s.check("scenario1.speed_m_per_s")?;
        s1.crossing_y_m.check("scenario1.crossing_y_m")?;
        s1.heading_deg.check("scenario1.heading_deg")?;
        s1.first_crossing_distance_m
            .check("scenario1.first_crossing_distance_m")?;
        positive("scenario1.pass_half_length_m", s1.pass_half_length_m)?;
        let s2 = &self.scenario2;
        s2.radius_m.check("scenario2.radius_m")?;
        s2.height_m.check("scenario2.height_m")?;
        s2.speed_m_per_s.check("scenario2.speed_m_per_s")?;
        s2.stop_fraction.check("scenario2.stop_fraction")?;
        s2.approach_distance_m
            .check("scenario2.approach_distance_m")?;
        s2.heading_deg.check("scenario2.heading_deg")?;
        Ok(())
    }

    /// This file with the harder-case overrides applied.
    pub fn with_overrides(&self, overrides: &Overrides) -> Result<Self, ScenarioError> {
        let mut out = self.clone();
        if let Some(speed) = overrides.obstacle_speed_m_per_s {
            out.scenario1.speed_m_per_s = speed;
            out.scenario2.speed_m_per_s = speed;
        }
        if let Some(speed) = overrides.target_speed_m_per_s {
            out.target.speed_m_per_s = speed;
        }
        if let Some(scale) = overrides.depth_noise_scale {
            if !(scale.is_finite() && scale >= 0.0) {
                return Err(ScenarioError::Invalid {
                    field: "depth_noise_scale",
                    value: scale.to_string(),
                    reason: "must be finite and not negative",
                });
            }
            for cam in [&mut out.wrist_camera, &mut out.external_camera] {
                cam.noise_a_m *= scale;
                cam.noise_b_per_m *= scale;
            }
        }
        if let Some(p) = overrides.camera_dropout
            && !(0.0..=1.0).contains(&p)
        {
            return Err(ScenarioError::Invalid {
                field: "camera_dropout",
                value: p.to_string(),
                reason: "must be a probability in [0, 1]",
            });
        }
        out.validate()?;
        Ok(out)
    }

    /// Sets both cameras' resolution, keeping their fields of view.
    pub fn with_resolution(&self, width_px: u32, height_px: u32) -> Result<Self, ScenarioError> {
        let mut out = self.clone();
        out.wrist_camera.width_px = width_px;
        out.wrist_camera.height_px = height_px;
        out.external_camera.width_px = width_px;
        out.external_camera.height_px = height_px;
        out.validate()?;
        Ok(out)
    }

    pub fn base_in_world(&self) -> Point3<f64> {
        Point3::from(self.world.base_in_world_m)
    }

    pub fn target_start(&self) -> Point3<f64> {
        Point3::from(self.target.start_m)
    }

    pub fn target_box(&self) -> (Vector3<f64>, Vector3<f64>) {
        (
            Vector3::from(self.target.box_min_m),
            Vector3::from(self.target.box_max_m),
        )
    }

    /// Seconds in a whole test.
    pub fn duration_s(&self) -> f64 {
        self.timing.step_s * f64::from(self.timing.steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_parses_and_validates() {
        let file = ScenarioFile::paper();
        assert_eq!(file.timing.steps, 100);
        assert!((file.timing.step_s - 0.05).abs() < 1e-12);
        assert_eq!(file.world.base_in_world_m, [-1.0, 0.5, 0.8]);
        assert!((file.target.speed_m_per_s - 0.5).abs() < 1e-12);
        assert_eq!(file.target.box_min_m, [-1.0, 1.8, 1.0]);
        assert_eq!(file.target.box_max_m, [-1.0, 2.4, 2.0]);
        assert_eq!(file.robot.initial_joints_rad.len(), 7);
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let text = format!("{PAPER_SCENARIO_TOML}\nsurprise = 1\n");
        assert!(matches!(
            ScenarioFile::from_toml(&text, "test"),
            Err(ScenarioError::Parse { .. })
        ));
    }

    #[test]
    fn the_rendered_detection_section_documents_the_defaults_and_is_checked() {
        let file = ScenarioFile::paper();
        assert_eq!(file.detection.rendered, RenderedDetectionSpec::default());
        for (from, to) in [
            ("exposure_s = 0.01", "exposure_s = 0.01\nshutter = 1"),
            ("decimation = 1.0", "decimation = 1.0\nspeed = 2"),
            ("blur_sigma_px = 0.6", "blur_sigma_px = 0.6\nblurr = 1.0"),
        ] {
            let text = PAPER_SCENARIO_TOML.replace(from, to);
            assert!(
                matches!(
                    ScenarioFile::from_toml(&text, "test"),
                    Err(ScenarioError::Parse { .. })
                ),
                "{to:?} accepted"
            );
        }
        for (from, to) in [
            ("exposure_s = 0.01", "exposure_s = -0.01"),
            ("blur_sigma_px = 0.6", "blur_sigma_px = 50.0"),
            ("decimation = 1.0", "decimation = 0.0"),
            ("motion_samples = 8", "motion_samples = 0"),
        ] {
            let text = PAPER_SCENARIO_TOML.replace(from, to);
            let error = ScenarioFile::from_toml(&text, "test").unwrap_err();
            assert!(
                matches!(error, ScenarioError::InvalidRendered { .. }),
                "{to}: {error}"
            );
        }
        // A section without the rendered table takes the defaults.
        let start = PAPER_SCENARIO_TOML.find("[detection.rendered]").unwrap();
        let end = PAPER_SCENARIO_TOML.find("[wrist_camera]").unwrap();
        let text = format!(
            "{}{}",
            &PAPER_SCENARIO_TOML[..start],
            &PAPER_SCENARIO_TOML[end..]
        );
        let file = ScenarioFile::from_toml(&text, "test").unwrap();
        assert_eq!(file.detection.rendered, RenderedDetectionSpec::default());
    }

    #[test]
    fn case_names_round_trip() {
        for case in Case::PAPER {
            assert_eq!(Case::parse(&case.name()).ok(), Some(case));
        }
        assert_eq!(
            Case::parse("s1-3").ok(),
            Some(Case::Scenario1 { obstacles: 3 })
        );
        assert!(Case::parse("s3").is_err());
    }

    #[test]
    fn overrides_are_checked() {
        let file = ScenarioFile::paper();
        let bad = Overrides {
            camera_dropout: Some(1.5),
            ..Overrides::default()
        };
        assert!(file.with_overrides(&bad).is_err());
        let faster = Overrides {
            obstacle_speed_m_per_s: Some(Range::new(1.5, 2.0)),
            depth_noise_scale: Some(2.0),
            ..Overrides::default()
        };
        let out = file.with_overrides(&faster).expect("valid overrides");
        assert_eq!(out.scenario1.speed_m_per_s, Range::new(1.5, 2.0));
        assert!((out.wrist_camera.noise_a_m - 2.0 * file.wrist_camera.noise_a_m).abs() < 1e-15);
    }
}
