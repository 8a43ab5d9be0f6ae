//! The planner's control step as a [`Controller`]: one `Planner::step` per lock-step step,
//! fed exactly what it would get off the wire, through the planner service's freshness
//! rules ([`RealTimeConfig`]: a frame or joint state past its age limit is not used; in
//! lock-step every input is fresh, so they hold the service to what is evaluated here).

use std::path::Path;
use std::sync::Arc;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use sightline_planner::config::UConfiguration;
use sightline_planner::{
    Command, DepthInput, Planner, PlannerConfig, ReachabilityScore, RealTimeConfig, StepIkOutcome,
    StepInput, StepOutput, TargetSighting,
};
use sightline_reach::{
    ChainId, PlacedMap, Progress, ReachError, ReachQueryConfig, ReachabilityMap, cache,
};
use sightline_robot::{CameraMount, RobotModel};
use sightline_sim::metrics::TermValues;
use sightline_sim::{ArmCommand, Observation, Simulation, StepReport};

use crate::controller::{
    ControlOutput, Controller, ControllerError, ControllerFactory, StepDiagnostics, TestSpec,
};

/// Makes a reachability score for a planner (shared, loaded once by the caller).
pub type ReachProvider = Arc<dyn Fn() -> Box<dyn ReachabilityScore + Send> + Send + Sync>;

/// The evaluation's reachability map: the file at `path` when given (an error if it was
/// built for another robot or chain), else the cached map for `model`'s chain and the
/// default build configuration, built on first use and cached (`sightline_reach::cache`:
/// `$SIGHTLINE_REACH_CACHE`, else `~/.cache/sightline/reach`). `urdf_text` is the URDF the
/// model was loaded from (it is part of the chain's identity).
pub fn load_reach_map(
    model: &RobotModel,
    urdf_text: &str,
    path: Option<&Path>,
    progress: Progress,
) -> Result<Arc<ReachabilityMap>, ReachError> {
    let chain = ChainId::new(urdf_text, model);
    cache::load_map(model, &chain, path, progress).map(Arc::new)
}

/// A provider of `map` placed at `world_from_base`, answering `V(p)` or `V(p, R)` as
/// `query` says.
pub fn reach_provider(
    map: Arc<ReachabilityMap>,
    world_from_base: Isometry3<f64>,
    query: ReachQueryConfig,
) -> ReachProvider {
    let placed = PlacedMap::new(map, world_from_base, &query);
    Arc::new(move || Box::new(placed.clone()) as Box<dyn ReachabilityScore + Send>)
}

/// How the planner's joint command is handed to the simulated arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandMode {
    /// As the robot bridge follows a command (`Command::Move`: be at these positions one
    /// step from now, at about these velocities): the arm's reference starts at the
    /// measured joints when the command arrives and reaches the commanded positions one
    /// step later, moving at the commanded velocities (which are the finite differences of
    /// the positions), and goes on at them until the next command. The default.
    #[default]
    Ramp,
    /// The commanded positions as the arm's target from the moment the command arrives,
    /// the velocities as a feed-forward on top: the target then runs a whole step past
    /// the configuration the IK checked. Kept to compare with the first runs.
    Target,
}

/// Builds a [`Planner`] per test, with the test's configuration of U switched on.
pub struct PlannerFactory {
    pub config: PlannerConfig,
    /// Required for the configurations with F_reach.
    pub reach: Option<ReachProvider>,
    pub command_mode: CommandMode,
}

impl PlannerFactory {
    /// Table III's parameters and the planner's documented defaults.
    pub fn new(reach: Option<ReachProvider>) -> Self {
        PlannerFactory {
            config: PlannerConfig::default(),
            reach,
            command_mode: CommandMode::default(),
        }
    }
}

/// One test's planner.
pub struct PlannerController {
    planner: Planner,
    policy: RealTimeConfig,
    spec: TestSpec,
    command_mode: CommandMode,
    last: Option<StepOutput>,
}

impl PlannerController {
    pub fn new(planner: Planner, spec: TestSpec, command_mode: CommandMode) -> Self {
        Self {
            policy: RealTimeConfig::defaults(planner.config().step_s),
            planner,
            spec,
            command_mode,
            last: None,
        }
    }

    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    /// What the planner's last step did (its Δ, the IK's verdicts, the back-off).
    pub fn last_output(&self) -> Option<&StepOutput> {
        self.last.as_ref()
    }
}

impl Controller for PlannerController {
    fn step(&mut self, observation: &Observation) -> Result<ControlOutput, ControllerError> {
        let now = observation.stamp_ns;
        if self
            .policy
            .joint_state_fresh(now, observation.joints.stamp_ns)
            .is_err()
        {
            // The service sends nothing, and the bridge's watchdog stops the arm.
            return Ok(ControlOutput::hold());
        }
        let frames: Vec<DepthInput<'_>> = observation
            .frames
            .iter()
            .filter(|f| self.policy.frame_fresh(now, f.stamp_ns).is_ok())
            .map(|f| f.as_input())
            .collect();
        // The wrist camera's mount, as its frames carry it.
        let wrist_mount = observation
            .frames
            .iter()
            .find(|f| f.camera_id == observation.detection.camera_id)
            .map(|f| f.mount.clone())
            .unwrap_or(CameraMount::RobotLink {
                link: self.planner.model().tip_link().to_owned(),
                link_from_camera: nalgebra::Isometry3::identity(),
            });
        let detection = &observation.detection.detection;
        let target = detection.target_found.then_some(TargetSighting {
            stamp_ns: observation.detection.stamp_ns,
            camera_from_target: detection.camera_from_target,
            mount: &wrist_mount,
            reprojection_error_px: detection.reprojection_error_px,
        });
        let input = StepInput {
            stamp_ns: observation.stamp_ns,
            joint_positions: &observation.joints.positions,
            frames: &frames,
            target,
        };
        let output = self.planner.step(&input).map_err(|e| ControllerError {
            case: self.spec.case,
            configuration: self.spec.configuration,
            seed: self.spec.seed,
            message: format!("planner step {}: {e}", observation.step),
        })?;
        let command = match (&output.command, self.command_mode) {
            (Command::Move { velocities, .. }, CommandMode::Ramp) => ArmCommand::Move {
                positions: observation.joints.positions.clone(),
                velocities: Some(velocities.clone()),
            },
            (
                Command::Move {
                    positions,
                    velocities,
                },
                CommandMode::Target,
            ) => ArmCommand::Move {
                positions: positions.clone(),
                velocities: Some(velocities.clone()),
            },
            (Command::Hold, _) => ArmCommand::Hold,
        };
        let t = output.timings;
        let report = StepReport {
            ik: output.ik.kind(),
            terms: output.terms.map(|v| TermValues {
                f_track: v.track,
                f_occl: v.occlusion,
                f_col: v.collision,
                f_reach: v.reach,
                total: v.total,
            }),
        };
        let diagnostics = StepDiagnostics {
            full_step_ik_failed: matches!(output.ik_full_step, StepIkOutcome::Ran(o) if !o.is_ok()),
            step_fraction: output.step_fraction,
            ik_attempts: output.ik_attempts as u32,
            closest_commanded: output.closest_commanded,
            target_rejected: output.target_rejected.is_some(),
        };
        self.last = Some(output);
        Ok(ControlOutput {
            command,
            report,
            diagnostics,
            timings: t,
        })
    }

    fn last_step(&self) -> Option<&StepOutput> {
        self.last.as_ref()
    }
}

impl ControllerFactory for PlannerFactory {
    fn name(&self) -> &str {
        "planner"
    }

    fn make(
        &self,
        spec: &TestSpec,
        sim: &Simulation,
    ) -> Result<Box<dyn Controller>, ControllerError> {
        let error = |message: String| ControllerError {
            case: spec.case,
            configuration: spec.configuration,
            seed: spec.seed,
            message,
        };
        let mut config = self.config.clone();
        config.step_s = sim.scenario().timing.step_s;
        config.optimizer.set_configuration(spec.configuration);
        let needs_reach = matches!(
            spec.configuration,
            UConfiguration::TrackOcclReach | UConfiguration::All
        );
        let reach = match (&self.reach, needs_reach) {
            (Some(provider), true) => Some(provider()),
            (None, true) => {
                return Err(error(
                    "this configuration needs F_reach, and no reachability map was given"
                        .to_owned(),
                ));
            }
            (_, false) => None,
        };
        let planner =
            Planner::new(sim.model().clone(), config, reach).map_err(|e| error(e.to_string()))?;
        Ok(Box::new(PlannerController::new(
            planner,
            *spec,
            self.command_mode,
        )))
    }
}
