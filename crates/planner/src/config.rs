//! The optimiser's parameters: Table III's values as defaults, every one settable.
//!
//! A TOML or JSON file may give any subset; missing keys take the defaults below and
//! unknown keys are rejected. [`OptimizerConfig::validate`] checks the values.

use serde::{Deserialize, Serialize};

use sightline_ik::StepIkConfig;
use sightline_perception::{MapConfig, SdfConfig};

use crate::error::{OptimizerError, PlannerError};
use crate::rescale::Cubic;

/// Everything the pose optimiser reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizerConfig {
    /// Lower bound l of Δx_ee = [Δpx, Δpy, Δpz (m, world), φx, φy, φz (rad, Euler XYZ in
    /// the camera frame)]. Table III: [−0.05, −0.05, −0.05, −0.2, −0.2, −0.2].
    pub lower: [f64; 6],
    /// Upper bound u of Δx_ee. Table III: [0.05, 0.05, 0.05, 0.2, 0.2, 0.2].
    pub upper: [f64; 6],
    pub track: TrackConfig,
    pub occlusion: OcclusionConfig,
    pub collision: CollisionConfig,
    pub reach: ReachConfig,
    pub solver: SolverConfig,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            lower: [-0.05, -0.05, -0.05, -0.2, -0.2, -0.2],
            upper: [0.05, 0.05, 0.05, 0.2, 0.2, 0.2],
            track: TrackConfig::default(),
            occlusion: OcclusionConfig::default(),
            collision: CollisionConfig::default(),
            reach: ReachConfig::default(),
            solver: SolverConfig::default(),
        }
    }
}

/// F_track = G_wd(|d_des − d|) + G_wθ(θ).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackConfig {
    pub enabled: bool,
    /// w_d. Table III: [0.5, 1.0, 0].
    pub w_distance: Cubic,
    /// w_θ. Table III: [7.5, 1.5, 0].
    pub w_angle: Cubic,
    /// d_des, metres. Table III: 1.0.
    pub desired_distance_m: f64,
}

impl Default for TrackConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            w_distance: Cubic([0.5, 1.0, 0.0]),
            w_angle: Cubic([7.5, 1.5, 0.0]),
            desired_distance_m: 1.0,
        }
    }
}

/// F_occl = G_wocc(d_Λ) while d_Λ < u_occl, else 0; d_Λ is the signed distance between
/// the view cone Λ (apex at the camera, base disk at the target) and the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OcclusionConfig {
    pub enabled: bool,
    /// w_occl. Table III: [−1.0, 5.0, −1.5].
    pub w: Cubic,
    /// u_occl, metres. Table III: 0.3.
    pub deactivation_distance_m: f64,
    /// Radius of the cone's base disk at the target, metres. Not in the paper: the
    /// target's half-size (a small cube) plus a little; 0.05 by default.
    pub cone_base_radius_m: f64,
    /// Number of inscribed spheres along the cone's axis, apex to base, used to take the
    /// minimum of the distance field over the cone (at least 2). 24 by default: at 1 m the
    /// spacing is about 4 cm, near the map's voxel size.
    pub samples: usize,
    /// What d_Λ is where an obstacle cuts the cone (see [`Penetration`]). Default
    /// `lateral`.
    pub penetration: Penetration,
    /// How far sideways the lateral penetration is searched for, metres; a cone still
    /// blocked that far out counts as blocked by this much. Default 0.8.
    pub lateral_search_m: f64,
    /// Directions around the cone's axis in which the lateral escape is searched (at least
    /// 3). Default 8 (every 45°).
    pub lateral_directions: usize,
}

/// The penetration depth d_Λ < 0 of an obstacle cutting the view cone.
///
/// The paper defines d_Λ as a signed distance whose negative values are the penetration
/// depth. A depth camera maps an obstacle as the shell of surface it sees, one or two
/// voxels thick with unknown (free) space behind, so the field's own value inside is a few
/// millimetres and its gradient points along the line of sight: a camera looking straight
/// through a person's mapped front has no direction in which d_Λ improves and stays
/// blocked. The penetration depth of two bodies is the smallest translation that separates
/// them; moving the cone along its axis never does, so `Lateral` measures the smallest
/// sideways translation of each blocked axis sample that clears it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Penetration {
    /// Where a sample's inscribed sphere is cut, d_Λ there is minus the distance it must
    /// move, perpendicular to the axis, until the field clears it (searched along
    /// `lateral_directions` directions by sphere tracing). Its gradient points along the
    /// easiest way out.
    Lateral,
    /// The distance field's value at the sample, as outside (the field's penetration depth
    /// inside occupied cells).
    Field,
}

impl Default for OcclusionConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            w: Cubic([-1.0, 5.0, -1.5]),
            deactivation_distance_m: 0.3,
            cone_base_radius_m: 0.05,
            samples: 24,
            penetration: Penetration::Lateral,
            lateral_search_m: 0.8,
            lateral_directions: 8,
        }
    }
}

/// F_col = G_wcol(d_ee) while d_ee < u_col, else 0; d_ee is the signed distance from the
/// camera body to the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CollisionConfig {
    pub enabled: bool,
    /// w_col. Table III: [−1.0, 1.5, −1.5].
    pub w: Cubic,
    /// u_col, metres. Table III: 1.0.
    pub deactivation_distance_m: f64,
    /// The camera body, a sphere: its centre in the camera optical frame, metres.
    /// Default [0, 0, −0.02] (the body sits just behind the optical centre).
    pub body_center_in_camera_m: [f64; 3],
    /// The camera body sphere's radius, metres. Default 0.06.
    pub body_radius_m: f64,
}

impl Default for CollisionConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            w: Cubic([-1.0, 1.5, -1.5]),
            deactivation_distance_m: 1.0,
            body_center_in_camera_m: [0.0, 0.0, -0.02],
            body_radius_m: 0.06,
        }
    }
}

/// F_reach = G_wreach(V) while V < u_reach, else 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReachConfig {
    pub enabled: bool,
    /// w_reach. Table III: [−5.0, 100.0, −50.0].
    pub w: Cubic,
    /// u_reach (a score). Table III: 0.5.
    pub deactivation_score: f64,
}

impl Default for ReachConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            w: Cubic([-5.0, 100.0, -50.0]),
            deactivation_score: 0.5,
        }
    }
}

/// Which bounded solver minimises U.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolverKind {
    /// SLSQP (the `slsqp` crate, a port of NLopt's; the paper's algorithm, Kraft 1988).
    Slsqp,
    /// PANOC (the `optimization_engine` crate): projected gradient with L-BFGS directions.
    Panoc,
}

/// Solver settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverConfig {
    /// Default `slsqp`: see docs/PERFORMANCE.md for the comparison behind the choice.
    pub kind: SolverKind,
    /// Most objective evaluations (SLSQP) or iterations (PANOC). Default 100.
    pub max_iterations: usize,
    /// SLSQP: stop when U changes by less than `ftol_rel · |U|`. Default 1e-6.
    pub ftol_rel: f64,
    /// SLSQP: stop when every Δ component changes by less than this. Default 1e-6.
    pub xtol_abs: f64,
    /// PANOC: tolerance on the fixed-point residual. Default 1e-6.
    pub panoc_tolerance: f64,
    /// PANOC: L-BFGS memory. Default 5.
    pub panoc_lbfgs_memory: usize,
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            kind: SolverKind::Slsqp,
            max_iterations: 100,
            ftol_rel: 1e-6,
            xtol_abs: 1e-6,
            panoc_tolerance: 1e-6,
            panoc_lbfgs_memory: 5,
        }
    }
}

/// The paper's four configurations of U (Tables I and II).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UConfiguration {
    /// F_track + F_occl (the baseline).
    TrackOccl,
    /// F_track + F_occl + F_col.
    TrackOcclCol,
    /// F_track + F_occl + F_reach.
    TrackOcclReach,
    /// F_track + F_occl + F_col + F_reach (the paper's method).
    All,
}

impl UConfiguration {
    pub const ALL: [UConfiguration; 4] = [
        UConfiguration::TrackOccl,
        UConfiguration::TrackOcclCol,
        UConfiguration::TrackOcclReach,
        UConfiguration::All,
    ];

    /// The paper's label, e.g. `F_track + F_occl + F_col`.
    pub fn label(self) -> &'static str {
        match self {
            UConfiguration::TrackOccl => "F_track + F_occl",
            UConfiguration::TrackOcclCol => "F_track + F_occl + F_col",
            UConfiguration::TrackOcclReach => "F_track + F_occl + F_reach",
            UConfiguration::All => "F_track + F_occl + F_col + F_reach",
        }
    }

    fn switches(self) -> (bool, bool) {
        match self {
            UConfiguration::TrackOccl => (false, false),
            UConfiguration::TrackOcclCol => (true, false),
            UConfiguration::TrackOcclReach => (false, true),
            UConfiguration::All => (true, true),
        }
    }
}

impl OptimizerConfig {
    /// Table III's parameters with the terms of `configuration` switched on.
    pub fn for_configuration(configuration: UConfiguration) -> Self {
        let mut config = Self::default();
        config.set_configuration(configuration);
        config
    }

    /// Switches the terms on and off as `configuration` says, keeping every weight.
    pub fn set_configuration(&mut self, configuration: UConfiguration) {
        let (collision, reach) = configuration.switches();
        self.track.enabled = true;
        self.occlusion.enabled = true;
        self.collision.enabled = collision;
        self.reach.enabled = reach;
    }

    /// Only F_track switched on.
    pub fn track_only() -> Self {
        let mut config = Self::default();
        config.occlusion.enabled = false;
        config.collision.enabled = false;
        config.reach.enabled = false;
        config
    }

    /// Checks every value: finite, bounds bracketing zero, positive sizes.
    pub fn validate(&self) -> Result<(), OptimizerError> {
        let invalid = |field: &'static str, reason: String| {
            Err(OptimizerError::InvalidConfig { field, reason })
        };
        for k in 0..6 {
            let (l, u) = (self.lower[k], self.upper[k]);
            if !(l.is_finite() && u.is_finite() && l <= 0.0 && 0.0 <= u && l < u) {
                return invalid(
                    "lower/upper",
                    format!("component {k}: need finite l <= 0 <= u, l < u; got l = {l}, u = {u}"),
                );
            }
            if k >= 3 && (l < -1.0 || u > 1.0) {
                return invalid(
                    "lower/upper",
                    format!("rotation component {k} beyond ±1 rad per step: l = {l}, u = {u}"),
                );
            }
        }
        let weights = [
            ("track.w_distance", self.track.w_distance),
            ("track.w_angle", self.track.w_angle),
            ("occlusion.w", self.occlusion.w),
            ("collision.w", self.collision.w),
            ("reach.w", self.reach.w),
        ];
        for (field, w) in weights {
            if !w.is_finite() {
                return invalid(field, format!("weights must be finite, got {:?}", w.0));
            }
        }
        let finite = [
            ("track.desired_distance_m", self.track.desired_distance_m),
            (
                "occlusion.deactivation_distance_m",
                self.occlusion.deactivation_distance_m,
            ),
            (
                "collision.deactivation_distance_m",
                self.collision.deactivation_distance_m,
            ),
            ("reach.deactivation_score", self.reach.deactivation_score),
        ];
        for (field, v) in finite {
            if !v.is_finite() {
                return invalid(field, format!("must be finite, got {v}"));
            }
        }
        if self.track.desired_distance_m <= 0.0 {
            return invalid(
                "track.desired_distance_m",
                format!("must be positive, got {}", self.track.desired_distance_m),
            );
        }
        if !(self.occlusion.cone_base_radius_m.is_finite()
            && self.occlusion.cone_base_radius_m >= 0.0)
        {
            return invalid(
                "occlusion.cone_base_radius_m",
                format!("must be >= 0, got {}", self.occlusion.cone_base_radius_m),
            );
        }
        if self.occlusion.samples < 2 {
            return invalid(
                "occlusion.samples",
                format!("need at least 2, got {}", self.occlusion.samples),
            );
        }
        if !(self.collision.body_radius_m.is_finite() && self.collision.body_radius_m >= 0.0) {
            return invalid(
                "collision.body_radius_m",
                format!("must be >= 0, got {}", self.collision.body_radius_m),
            );
        }
        if !self
            .collision
            .body_center_in_camera_m
            .iter()
            .all(|v| v.is_finite())
        {
            return invalid(
                "collision.body_center_in_camera_m",
                "must be finite".to_string(),
            );
        }
        let s = &self.solver;
        if s.max_iterations == 0 {
            return invalid("solver.max_iterations", "must be at least 1".to_string());
        }
        for (field, v) in [
            ("solver.ftol_rel", s.ftol_rel),
            ("solver.xtol_abs", s.xtol_abs),
            ("solver.panoc_tolerance", s.panoc_tolerance),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return invalid(field, format!("must be positive, got {v}"));
            }
        }
        if s.panoc_lbfgs_memory == 0 {
            return invalid(
                "solver.panoc_lbfgs_memory",
                "must be at least 1".to_string(),
            );
        }
        Ok(())
    }
}

/// Everything one planner reads, with documented defaults; unknown keys are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// The control period, seconds. The IK moves each joint at most v_max · step_s.
    /// Default 0.05 (the paper's 50 ms).
    pub step_s: f64,
    /// How long the last target sighting is used once the target is lost, seconds; past it
    /// the arm holds. `None` (the default) uses it for ever, as the paper does ("when the
    /// target is missed ... we use the most recent target position").
    pub target_hold_s: Option<f64>,
    /// Points within this distance of the robot's own capsules are not obstacles, metres.
    /// Default 0.05.
    pub robot_margin_m: f64,
    /// Points within this distance of the target's centre are not obstacles, metres.
    /// Default 0.15 (the 8 cm cube's half-diagonal is 7 cm; the rest absorbs pose noise).
    pub target_exclusion_radius_m: f64,
    /// A frame whose stamp lies this far outside the joint history is not fused (its
    /// camera pose would be a guess), milliseconds. Default 30.
    pub joint_history_tolerance_ms: f64,
    /// Joint states kept for interpolation at frame stamps. Default 64 (a quarter second
    /// of a 250 Hz bridge).
    pub joint_history_len: usize,
    pub map: MapConfig,
    pub sdf: SdfConfig,
    pub optimizer: OptimizerConfig,
    pub ik: StepIkConfig,
    /// What the step does when the IK cannot meet the optimiser's goal. Default: back off
    /// along Δ (not in the paper; `backoff.enabled = false` is the paper's hold).
    pub backoff: BackoffConfig,
    /// Which sightings are used: those that fit the predicted target position
    /// ([`crate::target`]). Default on; `target_gate.enabled = false` uses every one.
    pub target_gate: crate::target::TargetGateConfig,
    /// F_occl reads the distance field predicted this far ahead from its change over
    /// `prediction_baseline_s` ([`crate::predict`]), seconds; F_col and the IK read the
    /// current one. Default 0: the current field everywhere (the paper).
    pub prediction_horizon_s: f64,
    /// How far apart the two fields are whose difference gives the obstacles' motion,
    /// seconds. Default 0.2.
    pub prediction_baseline_s: f64,
}

/// The back-off: when the IK finds no configuration for the optimiser's goal
/// `x + Δ`, the step tries the goals `x + f·Δ` for each fraction `f` in turn and commands
/// the first one the IK meets (within tolerance, inside every limit, clear of collision).
///
/// Not in the paper, which holds the arm whenever the IK fails. Δ is the minimiser of U
/// over Table III's box, and the box allows up to 0.05 m and 0.2 rad in one 50 ms step,
/// which often asks more of a joint than its velocity limit allows in one step. `f·Δ` lies
/// on the segment from 0 to Δ, inside the box; a fraction is tried only while it still
/// lowers U below its value at Δ = 0, so every command is a descent step of U the arm can
/// make. It eases no constraint: the IK's tolerance, limits and collision checks are the
/// same for every goal tried, and the IK failure rate counts a step as failed when no
/// fraction was met.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BackoffConfig {
    /// Default true; false is the paper's behaviour (hold when the full step fails).
    pub enabled: bool,
    /// The fractions of Δ tried after the full step fails, each in (0, 1), decreasing.
    /// Default [0.5, 0.25].
    pub fractions: Vec<f64>,
    /// When no fraction is met either, command the configuration the IK came closest with
    /// (`IkOutput::best_q`: inside every position and velocity limit, clear of collision
    /// by the IK's own checks), provided it lowers U below its value at Δ = 0. The step
    /// still counts as an IK failure. Without it the arm holds, and a goal the IK cannot
    /// meet (a joint at its velocity bound near the straight elbow, say) is asked for
    /// again, unchanged, every step: the arm stays where it is for the rest of the run.
    /// With it, the arm moves as far as its limits allow and the next step plans from
    /// there. Default true.
    pub closest: bool,
}

impl Default for BackoffConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            fractions: vec![0.5, 0.25],
            closest: true,
        }
    }
}

impl BackoffConfig {
    /// The paper's behaviour: no back-off.
    pub fn paper() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }

    pub(crate) fn validate(&self) -> Result<(), PlannerError> {
        let mut previous = 1.0;
        for &f in &self.fractions {
            if !(f.is_finite() && f > 0.0 && f < previous) {
                return Err(PlannerError::InvalidConfig {
                    field: "backoff.fractions",
                    reason: format!(
                        "{:?}: each fraction must lie in (0, 1) and below the one before",
                        self.fractions
                    ),
                });
            }
            previous = f;
        }
        Ok(())
    }
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            step_s: 0.05,
            target_hold_s: None,
            robot_margin_m: 0.05,
            target_exclusion_radius_m: 0.15,
            joint_history_tolerance_ms: 30.0,
            joint_history_len: 64,
            map: MapConfig::default(),
            sdf: SdfConfig::default(),
            optimizer: OptimizerConfig::default(),
            ik: StepIkConfig::default(),
            backoff: BackoffConfig::default(),
            target_gate: crate::target::TargetGateConfig::default(),
            prediction_horizon_s: 0.0,
            prediction_baseline_s: 0.2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_table_iii() {
        let c = OptimizerConfig::default();
        assert_eq!(c.lower, [-0.05, -0.05, -0.05, -0.2, -0.2, -0.2]);
        assert_eq!(c.upper, [0.05, 0.05, 0.05, 0.2, 0.2, 0.2]);
        assert_eq!(c.track.w_distance.0, [0.5, 1.0, 0.0]);
        assert_eq!(c.track.w_angle.0, [7.5, 1.5, 0.0]);
        assert_eq!(c.track.desired_distance_m, 1.0);
        assert_eq!(c.occlusion.w.0, [-1.0, 5.0, -1.5]);
        assert_eq!(c.occlusion.deactivation_distance_m, 0.3);
        assert_eq!(c.collision.w.0, [-1.0, 1.5, -1.5]);
        assert_eq!(c.collision.deactivation_distance_m, 1.0);
        assert_eq!(c.reach.w.0, [-5.0, 100.0, -50.0]);
        assert_eq!(c.reach.deactivation_score, 0.5);
        c.validate().unwrap();
    }

    #[test]
    fn partial_file_takes_defaults_and_unknown_keys_are_rejected() {
        let c: OptimizerConfig = toml::from_str(
            "[track]\ndesired_distance_m = 0.8\n[collision]\nenabled = false\n[solver]\nkind = \"panoc\"\n",
        )
        .unwrap();
        assert_eq!(c.track.desired_distance_m, 0.8);
        assert!(!c.collision.enabled);
        assert_eq!(c.solver.kind, SolverKind::Panoc);
        assert_eq!(c.occlusion, OcclusionConfig::default());
        assert!(toml::from_str::<OptimizerConfig>("[track]\ndesired_distance = 0.8\n").is_err());
        assert!(toml::from_str::<OptimizerConfig>("bounds = 1\n").is_err());
    }

    #[test]
    fn the_four_configurations_switch_the_right_terms() {
        let on = |c: UConfiguration| {
            let c = OptimizerConfig::for_configuration(c);
            (
                c.track.enabled,
                c.occlusion.enabled,
                c.collision.enabled,
                c.reach.enabled,
            )
        };
        assert_eq!(on(UConfiguration::TrackOccl), (true, true, false, false));
        assert_eq!(on(UConfiguration::TrackOcclCol), (true, true, true, false));
        assert_eq!(
            on(UConfiguration::TrackOcclReach),
            (true, true, false, true)
        );
        assert_eq!(on(UConfiguration::All), (true, true, true, true));
        let parsed: UConfiguration = serde_json::from_str("\"track_occl_reach\"").unwrap();
        assert_eq!(parsed, UConfiguration::TrackOcclReach);
    }

    #[test]
    fn validation_rejects_bad_values() {
        let mut c = OptimizerConfig::default();
        c.lower[2] = 0.01;
        assert!(c.validate().is_err());
        let mut c = OptimizerConfig::default();
        c.occlusion.samples = 1;
        assert!(c.validate().is_err());
        let mut c = OptimizerConfig::default();
        c.reach.w = Cubic([f64::NAN, 1.0, 0.0]);
        assert!(c.validate().is_err());
    }
}
