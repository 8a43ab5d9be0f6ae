//! One control step of the paper's planner (Fig. 3): decode the depth frames, place each in
//! the world at its stamp, fuse them into the occupancy map (robot and target excluded),
//! update the signed distance field, optimise the camera's pose change Δx_ee, and turn the
//! goal pose into joints with the collision-aware IK.
//!
//! [`Planner::step`] is a plain function of its inputs and the planner's own state (the map,
//! the joint history, the last target sighting). The lock-step evaluation and the planner
//! service call the same function; only where the inputs come from differs.

use std::collections::HashMap;
use std::time::Instant;

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};
use sightline_ik::{IkOutcome, IkOutcomeKind, StepIk};
use sightline_perception::{
    CameraFrame, DepthDecoder, DepthImage, DepthInput, Exclusion, JointHistory, OccupancyMap,
    PerceptionError, SignedDistanceField, Sphere,
};
use sightline_robot::{CameraMount, Capsule, RobotModel};

use crate::config::PlannerConfig;
use crate::error::{OptimizerError, PlannerError};
use crate::optimizer::Optimizer;
use crate::pose::apply_delta;
use crate::reach::ReachabilityScore;
use crate::terms::TermValues;

/// A camera saw the target.
#[derive(Debug, Clone, Copy)]
pub struct TargetSighting<'a> {
    /// Capture time on the planner's clock, ns.
    pub stamp_ns: i64,
    pub camera_from_target: Isometry3<f64>,
    pub mount: &'a CameraMount,
    /// The detector's reprojection error of this pose, pixels (`None`: not known, as for
    /// the geometric detection); the target gate bounds it.
    pub reprojection_error_px: Option<f64>,
}

/// Everything one step reads.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    /// The step's time on the planner's clock, ns.
    pub stamp_ns: i64,
    /// The arm's measured joint positions at `stamp_ns`, in the model's joint order.
    pub joint_positions: &'a [f64],
    /// Frames that arrived since the last step (any number of cameras).
    pub frames: &'a [DepthInput<'a>],
    /// The newest target sighting, if a camera saw the target since the last step.
    pub target: Option<TargetSighting<'a>>,
}

/// What the planner tells the arm.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Go to these joints, arriving at about these velocities, one step from now.
    Move {
        positions: Vec<f64>,
        velocities: Vec<f64>,
    },
    /// Hold where it is: the IK found no configuration, or there is no target yet.
    Hold,
}

/// Why a frame was not fused.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameRejection {
    /// The payload did not decode (truncated, inflated, wrong codec).
    Decode(String),
    /// The frame's stamp is outside the joint history, so an eye-in-hand camera's pose at
    /// that stamp is unknown.
    NoJointStateAtStamp { stamp_ns: i64 },
    /// The map refused it (sizes, range limits, pose).
    Map(String),
}

/// The IK's verdict for this step; `NotRun` when no goal was sent to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepIkOutcome {
    Ran(IkOutcome),
    NotRun,
}

impl StepIkOutcome {
    pub fn is_ok(&self) -> bool {
        matches!(self, Self::Ran(IkOutcome::Ok))
    }

    /// The verdict without the detail.
    pub fn kind(&self) -> IkOutcomeKind {
        match self {
            Self::Ran(outcome) => outcome.kind(),
            Self::NotRun => IkOutcomeKind::NotRun,
        }
    }
}

/// Wall-clock time of each stage, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepTimings {
    pub decode_us: f64,
    pub fusion_us: f64,
    pub sdf_us: f64,
    pub optimize_us: f64,
    pub ik_us: f64,
    pub total_us: f64,
}

/// What [`Planner::integrate`] did with a batch of frames.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MapUpdate {
    pub frames_fused: usize,
    pub rejected_frames: Vec<(String, FrameRejection)>,
    pub decode_us: f64,
    pub fusion_us: f64,
    /// The distance field's update (0 when nothing was fused).
    pub sdf_us: f64,
}

impl MapUpdate {
    /// Adds `other`'s frames and times to these (updates between two steps).
    pub fn merge(&mut self, other: MapUpdate) {
        self.frames_fused += other.frames_fused;
        self.rejected_frames.extend(other.rejected_frames);
        self.decode_us += other.decode_us;
        self.fusion_us += other.fusion_us;
        self.sdf_us += other.sdf_us;
    }
}

/// What one step did.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    pub step: u64,
    pub command: Command,
    pub ik: StepIkOutcome,
    /// The objective's terms at the chosen pose (`None` when no optimisation ran).
    pub terms: Option<TermValues>,
    /// The camera pose the command reaches (the IK's last goal when none was met).
    pub world_from_camera_goal: Option<Isometry3<f64>>,
    /// The optimiser's Δx_ee (`None` when no optimisation ran).
    pub delta: Option<[f64; 6]>,
    /// The share of Δ the command moves by: 1 for the full step, a back-off fraction
    /// otherwise; `None` when the arm holds.
    pub step_fraction: Option<f64>,
    /// The IK's verdict on the full step Δ (what the paper's planner acts on); equals
    /// `ik` unless the back-off ran.
    pub ik_full_step: StepIkOutcome,
    /// IK solves this step (1 + back-off attempts).
    pub ik_attempts: usize,
    /// The IK met no goal and the command is the closest configuration it reached
    /// ([`BackoffConfig::closest`]); `ik` says why the goal was not met.
    pub closest_commanded: bool,
    /// Whether a camera saw the target this step (and the target gate accepted it).
    pub target_seen: bool,
    /// The target gate turned this step's sighting away, and why.
    pub target_rejected: Option<crate::target::TargetRejection>,
    /// The target position the step tracked (the newest sighting, possibly held).
    pub target_in_world: Option<Point3<f64>>,
    /// The arm's smallest clearance to the mapped obstacles at the measured joints, metres
    /// (a lower bound, capped at the SDF's range).
    pub nearest_obstacle_m: f64,
    pub frames_fused: usize,
    pub rejected_frames: Vec<(String, FrameRejection)>,
    pub timings: StepTimings,
}

impl StepOutput {
    /// Reports `update` as this step's map update: its frames, rejections and the decode,
    /// fusion and distance-field times (a service that fuses between steps reports there
    /// what it fused since the last step).
    pub fn set_map_update(&mut self, update: MapUpdate) {
        self.frames_fused = update.frames_fused;
        self.rejected_frames = update.rejected_frames;
        self.timings.decode_us = update.decode_us;
        self.timings.fusion_us = update.fusion_us;
        self.timings.sdf_us = update.sdf_us;
    }
}

/// The planner: its configuration, the robot, the map and its distance field, the
/// reachability score, and the little state a step carries over (joint history, target).
pub struct Planner {
    config: PlannerConfig,
    model: RobotModel,
    optimizer: Optimizer,
    ik: StepIk,
    map: OccupancyMap,
    sdf: SignedDistanceField,
    reach: Option<Box<dyn ReachabilityScore + Send>>,
    history: JointHistory,
    decoder: DepthDecoder,
    /// Link indices of the camera mounts seen so far.
    mount_links: HashMap<String, usize>,
    fk_scratch: Vec<Isometry3<f64>>,
    capsule_scratch: Vec<Capsule>,
    /// The newest target sighting: its stamp and position in the world.
    last_target: Option<(i64, Point3<f64>)>,
    target_gate: crate::target::TargetGate,
    /// Distance fields of earlier steps, oldest first, for the prediction.
    sdf_history: std::collections::VecDeque<(i64, SignedDistanceField)>,
    step: u64,
}

impl std::fmt::Debug for Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner")
            .field("robot", &self.model.robot_name())
            .field("step", &self.step)
            .field("has_reach", &self.reach.is_some())
            .finish_non_exhaustive()
    }
}

/// Go to `positions` from `from` in one step of `step_s`, arriving at the mean velocity.
fn move_command(positions: Vec<f64>, from: &[f64], step_s: f64) -> Command {
    let velocities = positions
        .iter()
        .zip(from)
        .map(|(next, now)| (next - now) / step_s)
        .collect();
    Command::Move {
        positions,
        velocities,
    }
}

fn micros(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e6
}

impl Planner {
    /// A planner for `model` (its tip is the camera, its `world_from_base` placed).
    /// `reach` is required when the configuration switches F_reach on.
    pub fn new(
        model: RobotModel,
        config: PlannerConfig,
        reach: Option<Box<dyn ReachabilityScore + Send>>,
    ) -> Result<Self, PlannerError> {
        let positive = |field, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(PlannerError::InvalidConfig {
                    field,
                    reason: format!("{value} is not a positive number"),
                })
            }
        };
        positive("step_s", config.step_s)?;
        positive(
            "target_exclusion_radius_m",
            config.target_exclusion_radius_m,
        )?;
        positive(
            "joint_history_tolerance_ms",
            config.joint_history_tolerance_ms,
        )?;
        if !(config.robot_margin_m.is_finite() && config.robot_margin_m >= 0.0) {
            return Err(PlannerError::InvalidConfig {
                field: "robot_margin_m",
                reason: format!("{} is not a non-negative number", config.robot_margin_m),
            });
        }
        if let Some(hold) = config.target_hold_s {
            positive("target_hold_s", hold)?;
        }
        if !(config.prediction_horizon_s.is_finite() && config.prediction_horizon_s >= 0.0) {
            return Err(PlannerError::InvalidConfig {
                field: "prediction_horizon_s",
                reason: format!(
                    "{} is not a non-negative number",
                    config.prediction_horizon_s
                ),
            });
        }
        positive("prediction_baseline_s", config.prediction_baseline_s)?;
        config.backoff.validate()?;
        if config.optimizer.reach.enabled && reach.is_none() {
            return Err(OptimizerError::MissingReachability.into());
        }
        let optimizer = Optimizer::new(config.optimizer.clone())?;
        let ik = StepIk::new(model.clone(), config.ik.clone())?;
        let map = OccupancyMap::new(config.map.clone())?;
        let sdf = SignedDistanceField::new(&map, config.sdf.clone())?;
        Ok(Self {
            fk_scratch: vec![Isometry3::identity(); model.num_links()],
            capsule_scratch: Vec::new(),
            history: JointHistory::new(config.joint_history_len),
            decoder: DepthDecoder::new().map_err(PerceptionError::from)?,
            mount_links: HashMap::new(),
            last_target: None,
            target_gate: crate::target::TargetGate::new(config.target_gate.clone())?,
            sdf_history: std::collections::VecDeque::new(),
            step: 0,
            config,
            model,
            optimizer,
            ik,
            map,
            sdf,
            reach,
        })
    }

    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    pub fn map(&self) -> &OccupancyMap {
        &self.map
    }

    pub fn sdf(&self) -> &SignedDistanceField {
        &self.sdf
    }

    /// Records a measured joint state (the service calls this for every state the bridge
    /// publishes, so that frames can be placed at their own stamps). Returns false for a
    /// state out of order, of the wrong length, or not finite.
    pub fn record_joint_state(&mut self, stamp_ns: i64, positions: &[f64]) -> bool {
        positions.len() == self.model.dof() && self.history.push(stamp_ns, positions)
    }

    /// Forgets the map, the target and the joint history (e.g. between evaluation tests).
    pub fn reset(&mut self) -> Result<(), PlannerError> {
        self.map.clear();
        self.sdf.update(&self.map)?;
        self.history = JointHistory::new(self.config.joint_history_len);
        self.last_target = None;
        self.target_gate.reset();
        self.sdf_history.clear();
        self.step = 0;
        Ok(())
    }

    /// The world pose of a camera mount at joints `q`.
    fn world_from_camera(
        &mut self,
        mount: &CameraMount,
        q: &[f64],
    ) -> Result<Isometry3<f64>, PlannerError> {
        match mount {
            CameraMount::World { world_from_camera } => Ok(*world_from_camera),
            CameraMount::RobotLink {
                link,
                link_from_camera,
            } => {
                let index = match self.mount_links.get(link) {
                    Some(index) => *index,
                    None => {
                        let index = self.model.link_index(link).map_err(|source| {
                            PlannerError::UnknownMountLink {
                                link: link.clone(),
                                source,
                            }
                        })?;
                        self.mount_links.insert(link.clone(), index);
                        index
                    }
                };
                self.model.fk_all_in_world(q, &mut self.fk_scratch)?;
                Ok(self.fk_scratch[index] * link_from_camera)
            }
        }
    }

    /// The joints at `stamp_ns`, from the history.
    fn joints_at(&self, stamp_ns: i64) -> Option<Vec<f64>> {
        let tolerance_ns = (self.config.joint_history_tolerance_ms * 1e6) as i64;
        self.history.at(stamp_ns, tolerance_ns)
    }

    /// Decodes and fuses depth frames into the map, each at its own stamp's camera pose
    /// (joint states up to the frames' stamps must have been recorded), then updates the
    /// distance field once. [`Planner::step`] calls it with the step's frames; a real-time
    /// service can call it as frames arrive, between steps, and step with no frames.
    pub fn integrate(&mut self, frames: &[DepthInput<'_>]) -> Result<MapUpdate, PlannerError> {
        let mut update = MapUpdate::default();
        for frame in frames {
            let t = Instant::now();
            let mut pixels = vec![0u16; frame.intrinsics.pixel_count()];
            let decoded = self
                .decoder
                .decode_into(frame.codec, frame.payload, &mut pixels);
            update.decode_us += micros(t);
            if let Err(e) = decoded {
                update.rejected_frames.push((
                    frame.camera_id.to_owned(),
                    FrameRejection::Decode(e.to_string()),
                ));
                continue;
            }
            let t = Instant::now();
            let Some(q_then) = self.joints_at(frame.stamp_ns) else {
                update.rejected_frames.push((
                    frame.camera_id.to_owned(),
                    FrameRejection::NoJointStateAtStamp {
                        stamp_ns: frame.stamp_ns,
                    },
                ));
                continue;
            };
            let world_from_camera = self.world_from_camera(frame.mount, &q_then)?;
            self.model.fk_all_in_world(&q_then, &mut self.fk_scratch)?;
            self.model
                .pose_capsules_into(&self.fk_scratch, &mut self.capsule_scratch)?;
            let depth = match DepthImage::new(
                frame.intrinsics.width,
                frame.intrinsics.height,
                frame.depth_scale_m,
                pixels,
            ) {
                Ok(depth) => depth,
                Err(e) => {
                    update.rejected_frames.push((
                        frame.camera_id.to_owned(),
                        FrameRejection::Map(e.to_string()),
                    ));
                    continue;
                }
            };
            let exclusion = Exclusion {
                robot_capsules_in_world: &self.capsule_scratch,
                robot_margin_m: self.config.robot_margin_m,
                target: self.last_target.map(|(_, center_in_world)| Sphere {
                    center_in_world,
                    radius_m: self.config.target_exclusion_radius_m,
                }),
            };
            let camera_frame = CameraFrame {
                depth: &depth,
                intrinsics: &frame.intrinsics,
                world_from_camera,
                range: frame.range,
            };
            match self.map.integrate_frame(&camera_frame, &exclusion) {
                Ok(_) => update.frames_fused += 1,
                Err(e) => update.rejected_frames.push((
                    frame.camera_id.to_owned(),
                    FrameRejection::Map(e.to_string()),
                )),
            }
            update.fusion_us += micros(t);
        }

        let t = Instant::now();
        if update.frames_fused > 0 {
            self.sdf.update(&self.map)?;
        }
        update.sdf_us = micros(t);

        Ok(update)
    }

    /// One control step.
    pub fn step(&mut self, input: &StepInput<'_>) -> Result<StepOutput, PlannerError> {
        let started = Instant::now();
        let q = input.joint_positions;
        if q.len() != self.model.dof() {
            return Err(PlannerError::JointCount {
                expected: self.model.dof(),
                got: q.len(),
            });
        }
        if !q.iter().all(|v| v.is_finite()) {
            return Err(PlannerError::NonFiniteJoints);
        }
        // The step's own joint state belongs in the history too (it may already be there).
        self.history.push(input.stamp_ns, q);
        let step = self.step;
        self.step += 1;

        // The target: a new sighting is placed in the world with its camera's pose at the
        // sighting's stamp.
        // It is used only when it fits the predicted target position (`crate::target`).
        let mut target_seen = false;
        let mut target_rejected = None;
        if let Some(sighting) = &input.target
            && let Some(q_then) = self.joints_at(sighting.stamp_ns)
        {
            let world_from_camera = self.world_from_camera(sighting.mount, &q_then)?;
            let target = world_from_camera * sighting.camera_from_target;
            let position = Point3::from(target.translation.vector);
            if position.coords.iter().all(|v| v.is_finite()) {
                let stamp = sighting.stamp_ns;
                match self
                    .target_gate
                    .check(stamp, &position, sighting.reprojection_error_px)
                {
                    Ok(()) => {
                        self.last_target = Some((stamp, position));
                        target_seen = true;
                    }
                    Err(why) => target_rejected = Some(why),
                }
            }
        }

        let update = self.integrate(input.frames)?;

        let (nearest_obstacle_m, _) = self.ik.clearances(q, &self.sdf)?;

        // The target to track: the newest sighting, unless it is older than the hold time.
        let target_in_world = self.last_target.and_then(|(stamp, position)| {
            let age_s = (input.stamp_ns - stamp) as f64 * 1e-9;
            match self.config.target_hold_s {
                Some(hold) if age_s > hold => None,
                _ => Some(position),
            }
        });

        let mut output = StepOutput {
            step,
            command: Command::Hold,
            ik: StepIkOutcome::NotRun,
            terms: None,
            world_from_camera_goal: None,
            delta: None,
            step_fraction: None,
            ik_full_step: StepIkOutcome::NotRun,
            ik_attempts: 0,
            closest_commanded: false,
            target_seen,
            target_rejected,
            target_in_world,
            nearest_obstacle_m,
            frames_fused: 0,
            rejected_frames: Vec::new(),
            timings: StepTimings::default(),
        };
        output.set_map_update(update);
        let Some(target) = target_in_world else {
            output.timings.total_us = micros(started);
            return Ok(output);
        };

        let t = Instant::now();
        self.model.fk_all_in_world(q, &mut self.fk_scratch)?;
        let world_from_camera = self.fk_scratch[self.model.tip_index()];
        let reach = self.reach.as_deref().map(|r| r as &dyn ReachabilityScore);
        // The field the optimiser reads: now, or predicted from the field a baseline ago.
        let horizon_s = self.config.prediction_horizon_s;
        let baseline_ns = (self.config.prediction_baseline_s * 1e9) as i64;
        if horizon_s > 0.0 {
            while self.sdf_history.len() > 1
                && input.stamp_ns - self.sdf_history[1].0 >= baseline_ns
            {
                self.sdf_history.pop_front();
            }
        }
        let before = self
            .sdf_history
            .front()
            .filter(|(stamp, _)| horizon_s > 0.0 && input.stamp_ns - stamp >= baseline_ns / 2);
        let predicted = before.map(|(stamp, before)| crate::predict::PredictedField {
            now: &self.sdf,
            before,
            gain: horizon_s / ((input.stamp_ns - stamp) as f64 * 1e-9),
        });
        // F_occl reads the predicted field; F_col the current one, as the IK does.
        let occlusion_field: &dyn sightline_robot::DistanceField = match &predicted {
            Some(p) => p,
            None => &self.sdf,
        };
        let objective = self
            .optimizer
            .objective(&world_from_camera, &target, &self.sdf, reach)?
            .with_occlusion_field(occlusion_field);
        let solution = self
            .optimizer
            .solve_objective(self.optimizer.config().solver.kind, &objective);
        output.timings.optimize_us = micros(t);
        output.terms = Some(solution.terms);
        output.world_from_camera_goal = Some(solution.world_from_camera_goal);
        output.delta = Some(solution.delta);

        // The full step first; then, if the IK cannot meet it, the back-off's fractions
        // of it while they still lower U.
        let t = Instant::now();
        let mut ik = self.ik.solve(
            q,
            &solution.world_from_camera_goal,
            &self.sdf,
            self.config.step_s,
        )?;
        output.ik_full_step = StepIkOutcome::Ran(ik.outcome);
        output.ik_attempts = 1;
        let mut fraction = 1.0;
        // The configurations each failed attempt came closest with, for the last resort.
        let mut closest: Vec<Vec<f64>> = Vec::new();
        if !ik.outcome.is_ok() && self.config.backoff.enabled {
            let u_start = solution.terms_at_start.total;
            closest.push(ik.best_q.clone());
            for &f in &self.config.backoff.fractions {
                let scaled = solution.delta.map(|d| d * f);
                let (terms, _) = objective.evaluate(&scaled);
                if !terms.total.is_finite() || terms.total >= u_start {
                    continue;
                }
                let goal = apply_delta(&world_from_camera, &scaled);
                let attempt = self.ik.solve(q, &goal, &self.sdf, self.config.step_s)?;
                output.ik_attempts += 1;
                output.terms = Some(terms);
                output.world_from_camera_goal = Some(goal);
                fraction = f;
                ik = attempt;
                if ik.outcome.is_ok() {
                    break;
                }
                closest.push(ik.best_q.clone());
            }
            if !ik.outcome.is_ok() && self.config.backoff.closest {
                // The lowest U among the closest configurations, if below U at Δ = 0.
                let mut best: Option<(Vec<f64>, Isometry3<f64>, TermValues)> = None;
                for candidate in closest {
                    if candidate.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-9) {
                        continue;
                    }
                    self.model
                        .fk_all_in_world(&candidate, &mut self.fk_scratch)?;
                    let pose = self.fk_scratch[self.model.tip_index()];
                    let (terms, _) = objective.evaluate_pose(&pose);
                    if terms.total.is_finite()
                        && terms.total < u_start
                        && best.as_ref().is_none_or(|(_, _, b)| terms.total < b.total)
                    {
                        best = Some((candidate, pose, terms));
                    }
                }
                if let Some((positions, pose, terms)) = best {
                    output.closest_commanded = true;
                    output.terms = Some(terms);
                    output.world_from_camera_goal = Some(pose);
                    output.command = move_command(positions, q, self.config.step_s);
                }
            }
        }
        output.timings.ik_us = micros(t);
        output.ik = StepIkOutcome::Ran(ik.outcome);
        if ik.outcome.is_ok() {
            output.step_fraction = Some(fraction);
            output.command = move_command(ik.q, q, self.config.step_s);
        }
        if horizon_s > 0.0 {
            // A few steps' fields at most (stamps that stall or run backwards must not
            // grow it).
            if self.sdf_history.len() >= 16 {
                self.sdf_history.pop_front();
            }
            self.sdf_history
                .push_back((input.stamp_ns, self.sdf.clone()));
        }
        output.timings.total_us = micros(started);
        Ok(output)
    }
}
