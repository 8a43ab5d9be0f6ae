//! Live scoring of a real-time run with the simulator's ground-truth metrics.
//!
//! The world advances in chunks of at most the scenario's substep (10 ms in the shipped
//! file); after each chunk every arm link and the camera are checked against every
//! obstacle with the arm at its latest joint state. Every control step (50 ms) of world
//! time is one record, as in the lock-step loop: tracking is ground-truth visibility of the
//! target from the wrist camera at the step's start, the IK outcome is that of the last
//! `PlannerStatus` that arrived during the step (none: `NotRun`), collisions are any contact
//! during the step. The metrics stop at the first collision (the paper's test ends there);
//! contacts after it are still counted.
//!
//! Steps before the first joint state are not scored (the arm is not there yet); steps
//! scored with a joint state older than the staleness limit are counted apart.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3};
use serde::Serialize;
use sightline_robot::{Capsule, RobotModel};
use sightline_schemas::{JointState, MarkerDetections, PlannerStatus, WireMessage};
use sightline_sim::detect::{CameraView, target_visibility};
use sightline_sim::metrics::nearest_obstacle;
use sightline_sim::{
    DepthSensor, DetectorInput, IkOutcomeKind, MetricsRecorder, Miss, ScenarioFile, StepRecord,
    TestMetrics, World,
};
use sightline_wire::{ik_outcome_from_wire, joints_in_order};

/// Counts of one input stream.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StreamCounts {
    pub ok: u64,
    pub malformed: u64,
    /// Well-formed but unusable (a joint state lacking one of the model's joints).
    pub unusable: u64,
}

/// One camera's detections as they arrived.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct CameraCounts {
    pub messages: u64,
    pub target_found: u64,
}

/// The live state of the run, for the status line.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveView {
    pub world_time_s: f64,
    pub scored_steps: u32,
    pub tracking_rate: f64,
    pub ik_failure_rate: f64,
    pub collided_at: Option<u32>,
    pub nearest_obstacle_m: Option<f64>,
    /// Age of the newest joint state and planner status (s), `None` before the first.
    pub joint_age_s: Option<f64>,
    pub planner_age_s: Option<f64>,
    /// Whether the wrist camera sees the target (ground truth), and why not.
    pub visible: Option<Result<(), Miss>>,
}

/// Everything the run measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score {
    pub metrics: TestMetrics,
    /// Steps scored (the metrics' elapsed steps, plus those after a collision).
    pub scored_steps: u32,
    /// Steps before the first joint state arrived.
    pub steps_before_arm: u32,
    /// Scored steps whose joint state was stale.
    pub steps_with_stale_arm: u32,
    /// Scored steps in which no planner status arrived.
    pub steps_without_planner: u32,
    /// Steps (before or after the first collision) with any contact.
    pub steps_in_contact: u32,
    /// Steps whose planner status said it saw the target.
    pub planner_target_seen_steps: u32,
    pub joint_states: StreamCounts,
    pub planner_statuses: StreamCounts,
    pub detections_malformed: u64,
    pub cameras: BTreeMap<String, CameraCounts>,
}

/// The step being accumulated.
#[derive(Debug, Clone)]
struct OpenStep {
    index: u32,
    /// Ground truth at the step's start; `None` when the arm was unknown.
    truth: Option<Truth>,
    nearest: Option<(f64, u32)>,
    collided: bool,
    planner: Option<(IkOutcomeKind, bool)>,
}

#[derive(Debug, Clone, Copy)]
struct Truth {
    visible: Result<(), Miss>,
    distance_m: f64,
    angle_rad: f64,
    stale_arm: bool,
}

/// Scores one real-time run.
pub struct LiveScorer {
    file: ScenarioFile,
    model: RobotModel,
    joint_names: Vec<String>,
    wrist_link: usize,
    wrist_sensor: DepthSensor,
    stale_after_ns: i64,
    link_poses: Vec<Isometry3<f64>>,
    capsules: Vec<Capsule>,
    /// The newest joint positions (model order) and when they arrived.
    joints: Option<(Vec<f64>, i64)>,
    arm_posed: bool,
    last_planner_ns: Option<i64>,
    recorder: MetricsRecorder,
    open: OpenStep,
    score: Score,
    last_visible: Option<Result<(), Miss>>,
}

impl LiveScorer {
    /// A scorer for `file`'s robot `model` (its base placed); joint states older than
    /// `stale_after_ns` count as stale.
    pub fn new(
        file: &ScenarioFile,
        model: RobotModel,
        stale_after_ns: i64,
    ) -> anyhow::Result<Self> {
        let wrist_link = match &file.wrist_camera.mount {
            sightline_sim::scenario::MountSpec::RobotLink { link } => model
                .link_index(link)
                .map_err(|e| anyhow::anyhow!("the wrist camera's mount: {e}"))?,
            sightline_sim::scenario::MountSpec::World { .. } => {
                anyhow::bail!("the wrist camera is fixed in the world, not on the robot");
            }
        };
        let empty = Capsule {
            a: Point3::origin(),
            b: Point3::origin(),
            radius_m: 0.0,
        };
        Ok(LiveScorer {
            joint_names: model.dof_names(),
            link_poses: vec![Isometry3::identity(); model.num_links()],
            capsules: vec![empty; model.num_capsules()],
            wrist_sensor: DepthSensor::from_spec(&file.wrist_camera),
            file: file.clone(),
            model,
            wrist_link,
            stale_after_ns,
            joints: None,
            arm_posed: false,
            last_planner_ns: None,
            recorder: MetricsRecorder::new(),
            open: OpenStep {
                index: 0,
                truth: None,
                nearest: None,
                collided: false,
                planner: None,
            },
            score: Score {
                metrics: MetricsRecorder::new().metrics(),
                scored_steps: 0,
                steps_before_arm: 0,
                steps_with_stale_arm: 0,
                steps_without_planner: 0,
                steps_in_contact: 0,
                planner_target_seen_steps: 0,
                joint_states: StreamCounts::default(),
                planner_statuses: StreamCounts::default(),
                detections_malformed: 0,
                cameras: BTreeMap::new(),
            },
            last_visible: None,
        })
    }

    /// Takes a `JointState` buffer.
    pub fn on_joint_state(&mut self, buf: &[u8], received_ns: i64) {
        let Ok(state) = JointState::decode(buf) else {
            self.score.joint_states.malformed += 1;
            return;
        };
        let Ok(positions) = joints_in_order(&state, &self.joint_names).map(|j| j.positions) else {
            self.score.joint_states.unusable += 1;
            return;
        };
        if self.model.check_joint_count(&positions).is_err() {
            self.score.joint_states.unusable += 1;
            return;
        }
        self.score.joint_states.ok += 1;
        self.joints = Some((positions, received_ns));
        self.arm_posed = false;
    }

    /// Takes a `PlannerStatus` buffer: its IK outcome counts for the step it arrives in.
    pub fn on_planner_status(&mut self, buf: &[u8], received_ns: i64) {
        let Ok(status) = PlannerStatus::decode(buf) else {
            self.score.planner_statuses.malformed += 1;
            return;
        };
        self.score.planner_statuses.ok += 1;
        self.last_planner_ns = Some(received_ns);
        self.open.planner = Some((ik_outcome_from_wire(status.ik_outcome), status.target_seen));
    }

    /// Takes a `MarkerDetections` buffer.
    pub fn on_detections(&mut self, buf: &[u8]) {
        match MarkerDetections::decode(buf) {
            Ok(d) => {
                let counts = self.score.cameras.entry(d.camera_id).or_default();
                counts.messages += 1;
                counts.target_found += u64::from(d.camera_from_target.is_some());
            }
            Err(_) => self.score.detections_malformed += 1,
        }
    }

    /// Poses the arm's capsules at the newest joints; false when there are none.
    fn pose_arm(&mut self) -> bool {
        if self.arm_posed {
            return true;
        }
        let Some((q, _)) = &self.joints else {
            return false;
        };
        let posed = self
            .model
            .fk_all_in_world(q, &mut self.link_poses)
            .and_then(|()| {
                self.model
                    .pose_capsules(&self.link_poses, &mut self.capsules)
            });
        self.arm_posed = posed.is_ok();
        self.arm_posed
    }

    /// Checks the arm against the world's obstacles now (after a chunk of world motion).
    pub fn check_collisions(&mut self, world: &World) {
        if !self.pose_arm() {
            return;
        }
        if let Some(n) = nearest_obstacle(&self.capsules, &world.obstacles) {
            if self.open.nearest.is_none_or(|(d, _)| n.distance_m < d) {
                self.open.nearest = Some((n.distance_m, n.obstacle_id));
            }
            if n.distance_m <= 0.0 {
                self.open.collided = true;
            }
        }
    }

    /// Opens a step at its start: ground-truth visibility from the wrist camera.
    pub fn begin_step(&mut self, index: u32, world: &World, now_ns: i64) {
        let stale_arm = self
            .joints
            .as_ref()
            .is_some_and(|(_, at)| now_ns - at > self.stale_after_ns);
        let truth = self.pose_arm().then(|| {
            let world_from_camera = self.link_poses[self.wrist_link];
            let sensor = &self.wrist_sensor;
            let input = DetectorInput {
                camera: CameraView::of(sensor, world_from_camera),
                world,
                arm_capsules: &self.capsules,
                occluder_depth_m: None,
            };
            let visible = target_visibility(&self.file.detection, &input).map(|_| ());
            let target_in_camera = world_from_camera.inverse() * world.target.position_in_world;
            let distance_m = target_in_camera.coords.norm();
            let angle_rad = if distance_m > 0.0 {
                (target_in_camera.z / distance_m).clamp(-1.0, 1.0).acos()
            } else {
                0.0
            };
            Truth {
                visible,
                distance_m,
                angle_rad,
                stale_arm,
            }
        });
        self.last_visible = truth.map(|t| t.visible);
        self.open = OpenStep {
            index,
            truth,
            nearest: None,
            collided: false,
            planner: None,
        };
        self.check_collisions(world);
    }

    /// Closes the open step (call at its end, before the next `begin_step`).
    pub fn end_step(&mut self) {
        let open = &self.open;
        if open.collided {
            self.score.steps_in_contact += 1;
        }
        let Some(truth) = open.truth else {
            self.score.steps_before_arm += 1;
            return;
        };
        self.score.scored_steps += 1;
        self.score.steps_with_stale_arm += u32::from(truth.stale_arm);
        let ik = match open.planner {
            Some((ik, seen)) => {
                self.score.planner_target_seen_steps += u32::from(seen);
                ik
            }
            None => {
                self.score.steps_without_planner += 1;
                IkOutcomeKind::NotRun
            }
        };
        let record = StepRecord {
            step: open.index,
            time_s: f64::from(open.index) * self.file.timing.step_s,
            target_distance_m: truth.distance_m,
            target_angle_rad: truth.angle_rad,
            detected: truth.visible.is_ok(),
            miss: truth.visible.err(),
            ik,
            terms: None,
            nearest_obstacle_m: open.nearest.map(|(d, _)| d),
            nearest_obstacle_id: open.nearest.map(|(_, id)| id),
            collided: open.collided,
            rendered: None,
        };
        // After the first collision the recorder refuses further steps: the metrics stay
        // those of the paper's test, which ends there.
        self.recorder.record(record);
    }

    /// The live state, for the status line.
    pub fn live(&self, world_time_s: f64, now_ns: i64) -> LiveView {
        let metrics = self.recorder.metrics();
        let age = |at: i64| (now_ns - at) as f64 * 1e-9;
        LiveView {
            world_time_s,
            scored_steps: metrics.elapsed_steps,
            tracking_rate: metrics.tracking_rate,
            ik_failure_rate: metrics.ik_failure_rate,
            collided_at: metrics.collision_step,
            nearest_obstacle_m: self.open.nearest.map(|(d, _)| d),
            joint_age_s: self.joints.as_ref().map(|(_, at)| age(*at)),
            planner_age_s: self.last_planner_ns.map(age),
            visible: self.last_visible,
        }
    }

    /// Everything measured so far.
    pub fn score(&self) -> Score {
        let mut score = self.score.clone();
        score.metrics = self.recorder.metrics();
        score
    }

    #[cfg(test)]
    pub fn records(&self) -> &[StepRecord] {
        self.recorder.records()
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;
    use sightline_schemas::{Header, IkOutcome as WireIk, ObjectiveTerms, StageTimings};
    use sightline_sim::{Body, Case, Shape, SimOptions, Simulation};

    use super::*;

    const STALE: i64 = 250_000_000;

    fn setup() -> (LiveScorer, Simulation) {
        let file = ScenarioFile::paper();
        let sim = Simulation::new(&file, Case::Scenario2Stop, 0, SimOptions::default()).unwrap();
        let scorer = LiveScorer::new(&file, sim.model().clone(), STALE).unwrap();
        (scorer, sim)
    }

    fn joint_state(sim: &Simulation, q: &[f64]) -> Vec<u8> {
        let names = sim.model().dof_names();
        JointState::at_rest(Header::new(1, 0, "iiwa_link_0"), "iiwa", names, q.to_vec()).encode()
    }

    fn status(ik: WireIk) -> Vec<u8> {
        PlannerStatus {
            header: Header::new(1, 0, "world"),
            planner_id: "planner".into(),
            step: 0,
            timings: StageTimings::default(),
            terms: ObjectiveTerms::default(),
            ik_outcome: ik,
            target_seen: true,
            nearest_obstacle_m: 1.0,
            frames_fused: 2,
            newest_frame_age_ms: 10.0,
            world_from_camera_goal: None,
            world_from_target: None,
        }
        .encode()
    }

    #[test]
    fn without_an_arm_nothing_is_scored_and_nothing_breaks() {
        let (mut scorer, sim) = setup();
        let world = sim.world().clone();
        for k in 0..5 {
            scorer.begin_step(k, &world, 0);
            scorer.check_collisions(&world);
            scorer.end_step();
        }
        let score = scorer.score();
        assert_eq!(score.steps_before_arm, 5);
        assert_eq!(score.metrics.elapsed_steps, 0);
        assert_eq!(score.metrics.tracking_rate, 0.0);
        let live = scorer.live(0.25, 0);
        assert_eq!(live.joint_age_s, None);
        assert_eq!(live.visible, None);
    }

    #[test]
    fn the_initial_pose_tracks_like_the_lock_step_loop_and_ik_comes_from_the_planner() {
        let (_, mut sim) = setup();
        let q = sim.joint_positions().to_vec();
        // The lock-step loop's own verdict on step 0 (the obstacle is still walking in).
        sim.observe().unwrap();
        let lockstep = sim
            .apply(
                &sightline_sim::ArmCommand::Hold,
                sightline_sim::StepReport {
                    ik: IkOutcomeKind::NotRun,
                    terms: None,
                },
            )
            .unwrap()
            .clone();
        let (mut scorer2, sim2) = setup();
        scorer2.on_joint_state(&joint_state(&sim2, &q), 0);
        let world = sim2.world().clone();
        scorer2.begin_step(0, &world, 1);
        scorer2.on_planner_status(&status(WireIk::Unreachable), 2);
        scorer2.end_step();
        scorer2.begin_step(1, &world, 3);
        scorer2.end_step();
        let records = scorer2.records();
        assert_eq!(records[0].detected, lockstep.detected);
        assert!((records[0].target_distance_m - lockstep.target_distance_m).abs() < 1e-9);
        assert!(records[0].detected, "the start pose sees the target");
        assert_eq!(records[0].ik, IkOutcomeKind::Unreachable);
        assert_eq!(records[1].ik, IkOutcomeKind::NotRun);
        let score = scorer2.score();
        assert_eq!(score.metrics.ik_failures, 1);
        assert_eq!(score.steps_without_planner, 1);
        assert_eq!(score.planner_target_seen_steps, 1);
    }

    #[test]
    fn an_obstacle_on_the_camera_is_a_collision_that_ends_the_metrics() {
        let (mut scorer, sim) = setup();
        let q = sim.joint_positions().to_vec();
        scorer.on_joint_state(&joint_state(&sim, &q), 0);
        let mut world = sim.world().clone();
        world.clear_obstacles();
        scorer.begin_step(0, &world, 0);
        scorer.end_step();
        // A ball around the wrist camera.
        let camera = sim.world_from_wrist_camera().translation.vector;
        world.add_linear_obstacle(
            Body {
                shape: Shape::Sphere { radius_m: 0.1 },
                world_from_body: Isometry3::translation(camera.x, camera.y, camera.z),
            },
            Vector3::zeros(),
        );
        scorer.begin_step(1, &world, 0);
        scorer.check_collisions(&world);
        scorer.end_step();
        scorer.begin_step(2, &world, 0);
        scorer.end_step();
        let score = scorer.score();
        assert!(score.metrics.collided);
        assert_eq!(score.metrics.collision_step, Some(1));
        assert_eq!(score.metrics.elapsed_steps, 2);
        assert_eq!(score.steps_in_contact, 2);
        assert_eq!(score.scored_steps, 3);
    }

    #[test]
    fn bad_buffers_are_counted_and_a_stale_arm_is_noted() {
        let (mut scorer, sim) = setup();
        scorer.on_joint_state(b"garbage", 0);
        scorer.on_planner_status(b"", 0);
        scorer.on_detections(&[0xff; 40]);
        let mut wrong = sim.model().dof_names();
        wrong[0] = "nope".into();
        let bad_names = JointState::at_rest(
            Header::new(1, 0, "x"),
            "iiwa",
            wrong.clone(),
            vec![0.0; wrong.len()],
        )
        .encode();
        scorer.on_joint_state(&bad_names, 0);
        let q = sim.joint_positions().to_vec();
        scorer.on_joint_state(&joint_state(&sim, &q), 0);
        let world = sim.world().clone();
        scorer.begin_step(0, &world, 2 * STALE);
        scorer.end_step();
        let score = scorer.score();
        assert_eq!(score.joint_states.malformed, 1);
        assert_eq!(score.joint_states.unusable, 1);
        assert_eq!(score.joint_states.ok, 1);
        assert_eq!(score.planner_statuses.malformed, 1);
        assert_eq!(score.detections_malformed, 1);
        assert_eq!(score.steps_with_stale_arm, 1);
        assert_eq!(score.metrics.elapsed_steps, 1);
    }
}
