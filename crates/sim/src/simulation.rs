//! One lock-step test: the world, the simulated arm, the two RGB-D cameras, marker detection
//! and the ground-truth metrics, advanced one control step at a time.
//!
//! Each step: [`Simulation::observe`] renders and encodes every camera's depth at the step's
//! start, detects the target in the wrist camera and reads the joint state, exactly what a
//! planner would get off the wire; the controller answers; [`Simulation::apply`] hands the
//! arm the command (or holds it), advances arm and world in substeps, checks every link and
//! the camera against every obstacle, and records the step.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use sightline_perception::DepthInput;
use sightline_perception::{DepthCodec, DepthEncoder, PinholeIntrinsics, RangeLimits};
use sightline_robot::{CameraMount, Capsule, RobotError, RobotModel, SimulatedArm};

use crate::detect::{
    CameraView, Detection, DetectionMode, DetectorInput, GeometricDetector, MarkerDetector, Miss,
    target_visibility,
};
use crate::metrics::{
    IkOutcomeKind, MetricsRecorder, RenderedStep, StepRecord, TermValues, TestMetrics,
    nearest_obstacle,
};
use crate::render::{DepthSensor, Renderer, SceneView, look_at};
use crate::rendered::{RenderedDetector, RenderedError};
use crate::scenario::{Case, MountSpec, ScenarioFile};
use crate::shapes::Body;
use crate::world::{Stream, World, rng_stream};

/// Errors of the lock-step simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("robot model: {0}")]
    Robot(#[from] RobotError),
    #[error("depth codec: {0}")]
    Codec(#[from] sightline_perception::CodecError),
    #[error("camera {camera}: mount link {link:?} is not on the robot's chain")]
    UnknownMountLink { camera: String, link: String },
    #[error("the scenario's initial joints collide with obstacle {obstacle} at t = 0")]
    StartsInCollision { obstacle: u32 },
    #[error("the test is over (step {step}); no more steps")]
    Finished { step: u32 },
    #[error(transparent)]
    Rendered(#[from] RenderedError),
}

impl MountSpec {
    /// The mount this spec describes, with the model's index of the link it rides on
    /// (`None` for a world-fixed camera); `Err(link)` when the model has no link of that
    /// name.
    pub fn to_mount(&self, model: &RobotModel) -> Result<(CameraMount, Option<usize>), String> {
        Ok(match self {
            MountSpec::World {
                position_m,
                look_at_m,
            } => (
                CameraMount::World {
                    world_from_camera: look_at(
                        &Point3::from(*position_m),
                        &Point3::from(*look_at_m),
                    ),
                },
                None,
            ),
            MountSpec::RobotLink { link } => {
                let index = model.link_index(link).map_err(|_| link.clone())?;
                (
                    CameraMount::RobotLink {
                        link: link.clone(),
                        link_from_camera: Isometry3::identity(),
                    },
                    Some(index),
                )
            }
        })
    }
}

/// One encoded depth frame, as the wire's `DepthFrame` carries it.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedFrame {
    pub camera_id: String,
    pub stamp_ns: i64,
    pub seq: u64,
    pub intrinsics: PinholeIntrinsics,
    pub depth_scale_m: f64,
    pub range: RangeLimits,
    pub codec: DepthCodec,
    pub payload: Vec<u8>,
    pub mount: CameraMount,
}

impl EncodedFrame {
    /// The frame as the map takes it.
    pub fn as_input(&self) -> DepthInput<'_> {
        DepthInput {
            camera_id: &self.camera_id,
            stamp_ns: self.stamp_ns,
            intrinsics: self.intrinsics,
            depth_scale_m: self.depth_scale_m,
            range: self.range,
            codec: self.codec,
            payload: &self.payload,
            mount: &self.mount,
        }
    }
}

/// The arm's measured state, as the wire's `JointState`.
#[derive(Debug, Clone, PartialEq)]
pub struct JointState {
    pub stamp_ns: i64,
    pub names: Vec<String>,
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
}

/// One camera's marker detection result, as the wire's `MarkerDetections`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraDetection {
    pub camera_id: String,
    pub stamp_ns: i64,
    pub detection: Detection,
}

/// Everything a planner gets in one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub step: u32,
    pub stamp_ns: i64,
    /// Frames that arrived this step (a dropped frame is absent).
    pub frames: Vec<EncodedFrame>,
    /// The wrist camera's detection.
    pub detection: CameraDetection,
    pub joints: JointState,
}

/// What the controller tells the arm.
#[derive(Debug, Clone, PartialEq)]
pub enum ArmCommand {
    /// Move to these joint positions, optionally with a feed-forward velocity.
    Move {
        positions: Vec<f64>,
        velocities: Option<Vec<f64>>,
    },
    /// Stay where it is (the IK found nothing): the arm stops within its limits and holds.
    Hold,
}

/// What the controller reports about its step, for the metrics and the trace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    pub ik: IkOutcomeKind,
    pub terms: Option<TermValues>,
}

/// Options beyond the scenario file.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// How depth frames are encoded.
    pub codec: DepthCodec,
    /// Probability that a camera's frame (and for the wrist camera its detection) is lost in
    /// a step.
    pub camera_dropout: f64,
    /// How the wrist camera's detection is made: from geometry (the default) or by the
    /// AprilTag detector on a rendered image (`[detection.rendered]` of the scenario).
    pub detection: DetectionMode,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            codec: DepthCodec::Rvl,
            camera_dropout: 0.0,
            detection: DetectionMode::Geometric,
        }
    }
}

/// Wall-clock time the simulator spent in its last step (not part of any result).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SimTimings {
    pub render_us: f64,
    pub encode_us: f64,
    /// The whole detection: with rendered detection, making the image and reading it.
    pub detect_us: f64,
    /// Rendered detection only: reading the image (AprilTag, corners, pose, fusion), the
    /// part an edge camera runs on a real image.
    pub detector_us: Option<f64>,
}

struct SimCamera {
    id: String,
    mount: CameraMount,
    /// For a robot-mounted camera, the link's index in the model.
    link_index: Option<usize>,
    renderer: Renderer,
    seq: u64,
}

/// One test of one case and seed.
pub struct Simulation {
    file: ScenarioFile,
    case: Case,
    seed: u64,
    options: SimOptions,
    model: RobotModel,
    arm: SimulatedArm,
    world: World,
    cameras: Vec<SimCamera>,
    wrist: usize,
    detector: GeometricDetector,
    rendered: Option<RenderedDetector>,
    /// The wrist camera's pose at the last observation, and its time (for the record's
    /// relative speeds).
    last_wrist: Option<(f64, Isometry3<f64>, nalgebra::Point3<f64>)>,
    encoder: DepthEncoder,
    link_poses: Vec<Isometry3<f64>>,
    capsules: Vec<Capsule>,
    bodies: Vec<Body>,
    step: u32,
    recorder: MetricsRecorder,
    observation: Option<Observation>,
    /// Ground truth at the last observation: (visible, miss, distance, angle), and with
    /// rendered detection what the detector found.
    observed_truth: Option<(bool, Option<Miss>, f64, f64)>,
    observed_rendered: Option<(bool, Option<Miss>, RenderedStep)>,
    timings: SimTimings,
}

/// The scenario's robot: the shipped iiwa (compiled in) unless the file names another URDF,
/// which is read relative to `repo_root`; its base placed where the file says.
pub fn load_robot(
    file: &ScenarioFile,
    repo_root: &std::path::Path,
) -> Result<RobotModel, SimError> {
    let mut model = if file.robot.urdf == sightline_robot::iiwa14::URDF_PATH
        && file.robot.base_link == sightline_robot::iiwa14::BASE_LINK
        && file.robot.tip_link == sightline_robot::iiwa14::CAMERA_OPTICAL_FRAME
    {
        sightline_robot::iiwa14::model()?
    } else {
        let options =
            sightline_robot::LoadOptions::chain(&file.robot.base_link, &file.robot.tip_link);
        RobotModel::load(&repo_root.join(&file.robot.urdf), &options)?
    };
    let base = file.base_in_world();
    model.set_world_from_base(Isometry3::from_parts(
        Translation3::from(base.coords),
        UnitQuaternion::identity(),
    ));
    Ok(model)
}

impl Simulation {
    /// A test with the shipped robot.
    pub fn new(
        file: &ScenarioFile,
        case: Case,
        seed: u64,
        options: SimOptions,
    ) -> Result<Self, SimError> {
        let model = load_robot(file, std::path::Path::new("."))?;
        Self::with_model(file, case, seed, options, model)
    }

    /// A test with a given robot model (its base already placed in the world).
    pub fn with_model(
        file: &ScenarioFile,
        case: Case,
        seed: u64,
        options: SimOptions,
        model: RobotModel,
    ) -> Result<Self, SimError> {
        let q0 = file.robot.initial_joints_rad.clone();
        model.check_joint_count(&q0)?;
        model.check_limits(&q0)?;
        let arm = SimulatedArm::from_model(&model, &q0)?;
        let mut cameras = Vec::new();
        let mut wrist = 0;
        for (index, spec) in [&file.wrist_camera, &file.external_camera]
            .into_iter()
            .enumerate()
        {
            let (mount, link_index) =
                spec.mount
                    .to_mount(&model)
                    .map_err(|link| SimError::UnknownMountLink {
                        camera: spec.id.clone(),
                        link,
                    })?;
            if index == 0 && link_index.is_some() {
                wrist = cameras.len();
            }
            cameras.push(SimCamera {
                id: spec.id.clone(),
                mount,
                link_index,
                renderer: Renderer::new(DepthSensor::from_spec(spec)),
                seq: 0,
            });
        }
        let link_poses = vec![Isometry3::identity(); model.num_links()];
        let capsules = vec![
            Capsule {
                a: Point3::origin(),
                b: Point3::origin(),
                radius_m: 0.0,
            };
            model.num_capsules()
        ];
        let rendered = match options.detection {
            DetectionMode::Geometric => None,
            DetectionMode::Rendered => Some(RenderedDetector::new(
                &file.detection.rendered,
                file.target.edge_m,
            )?),
        };
        let mut sim = Simulation {
            file: file.clone(),
            case,
            seed,
            options,
            model,
            arm,
            world: World::new(file, case, seed, &Point3::origin()),
            cameras,
            wrist,
            detector: GeometricDetector::new(file.detection.clone()),
            rendered,
            last_wrist: None,
            encoder: DepthEncoder::new(sightline_perception::codec::DEFAULT_ZSTD_LEVEL)?,
            link_poses,
            capsules,
            bodies: Vec::new(),
            step: 0,
            recorder: MetricsRecorder::new(),
            observation: None,
            observed_truth: None,
            observed_rendered: None,
            timings: SimTimings::default(),
        };
        sim.update_arm_geometry()?;
        // Scenario 2 stops its obstacle on the line from the wrist camera's start.
        let camera_start = Point3::from(sim.world_from_camera(sim.wrist).translation.vector);
        sim.world = World::new(file, case, seed, &camera_start);
        if let Some(n) = nearest_obstacle(&sim.capsules, &sim.world.obstacles)
            && n.distance_m <= 0.0
        {
            return Err(SimError::StartsInCollision {
                obstacle: n.obstacle_id,
            });
        }
        Ok(sim)
    }

    fn update_arm_geometry(&mut self) -> Result<(), SimError> {
        self.model
            .fk_all_in_world(self.arm.positions(), &mut self.link_poses)?;
        self.model
            .pose_capsules(&self.link_poses, &mut self.capsules)?;
        Ok(())
    }

    fn world_from_camera(&self, camera: usize) -> Isometry3<f64> {
        let cam = &self.cameras[camera];
        // Construction gives every robot-mounted camera its link.
        cam.mount
            .world_from_camera(cam.link_index, &self.link_poses)
            .unwrap_or_else(Isometry3::identity)
    }

    fn stamp_ns(&self) -> i64 {
        (f64::from(self.step) * self.file.timing.step_s * 1e9).round() as i64
    }

    pub fn case(&self) -> Case {
        self.case
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn scenario(&self) -> &ScenarioFile {
        &self.file
    }

    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The step about to be observed (0-based).
    pub fn step(&self) -> u32 {
        self.step
    }

    /// Ground truth, for tests and for a simulator node publishing `WorldState`.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Ground truth to edit in hand-built situations (before the first step).
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    /// The arm's collision capsules (every link and the camera) in the world, now.
    pub fn arm_capsules(&self) -> &[Capsule] {
        &self.capsules
    }

    /// The wrist camera's optical frame in the world, now.
    pub fn world_from_wrist_camera(&self) -> Isometry3<f64> {
        self.world_from_camera(self.wrist)
    }

    pub fn joint_positions(&self) -> &[f64] {
        self.arm.positions()
    }

    /// True when the test is over: a collision, or every step done.
    pub fn finished(&self) -> bool {
        self.recorder.ended() || self.step >= self.file.timing.steps
    }

    pub fn metrics(&self) -> TestMetrics {
        self.recorder.metrics()
    }

    pub fn records(&self) -> &[StepRecord] {
        self.recorder.records()
    }

    pub fn into_records(self) -> Vec<StepRecord> {
        self.recorder.into_records()
    }

    pub fn timings(&self) -> SimTimings {
        self.timings
    }

    /// The detection mode of this simulation.
    pub fn detection_mode(&self) -> DetectionMode {
        self.options.detection
    }

    /// The wrist camera's rendered detector (rendered detection only): its last image.
    pub fn rendered_detector(&self) -> Option<&RenderedDetector> {
        self.rendered.as_ref()
    }

    /// Renders one camera's depth from its current pose with the step's noise (no encoding).
    /// With rendered detection the wrist camera also keeps the depth of everything but the
    /// target (the same image: one z-buffer), which is what hides the target's tags.
    pub fn render_camera(&mut self, camera: usize) -> &sightline_perception::DepthImage {
        let pose = self.world_from_camera(camera);
        self.bodies.clear();
        let overlay = self.rendered.is_some() && camera == self.wrist;
        if overlay {
            self.bodies.extend(self.world.bodies_but_target());
        } else {
            self.bodies.extend(self.world.visible_bodies());
        }
        let scene = SceneView {
            floor_z_m: Some(self.world.floor_z_m),
            bodies: &self.bodies,
            capsules: &self.capsules,
        };
        let mut noise = rng_stream(
            self.seed,
            Stream::DepthNoise {
                camera: camera as u32,
                step: self.step,
            },
        );
        let renderer = &mut self.cameras[camera].renderer;
        if overlay {
            let target = [self.world.target.body()];
            renderer.render_with_overlay(&pose, &scene, &target, Some(&mut noise))
        } else {
            renderer.render(&pose, &scene, Some(&mut noise))
        }
    }

    /// Renders and encodes every camera, detects the target in the wrist camera and reads
    /// the joint state: the planner's input for this step.
    pub fn observe(&mut self) -> Result<&Observation, SimError> {
        if self.finished() {
            return Err(SimError::Finished { step: self.step });
        }
        let stamp_ns = self.stamp_ns();
        let mut dropout = rng_stream(self.seed, Stream::Dropout { step: self.step });
        let mut frames = Vec::with_capacity(self.cameras.len());
        let mut timings = SimTimings::default();
        let mut wrist_dropped = false;
        for camera in 0..self.cameras.len() {
            let dropped = self.options.camera_dropout > 0.0
                && rand::Rng::random_bool(
                    &mut dropout,
                    self.options.camera_dropout.clamp(0.0, 1.0),
                );
            if dropped {
                wrist_dropped |= camera == self.wrist;
                continue;
            }
            let started = Instant::now();
            self.render_camera(camera);
            let rendered = Instant::now();
            let cam = &mut self.cameras[camera];
            let mut payload = Vec::new();
            self.encoder.encode_into(
                self.options.codec,
                cam.renderer.image().pixels(),
                &mut payload,
            )?;
            timings.render_us += (rendered - started).as_secs_f64() * 1e6;
            timings.encode_us += rendered.elapsed().as_secs_f64() * 1e6;
            let sensor = cam.renderer.sensor();
            frames.push(EncodedFrame {
                camera_id: cam.id.clone(),
                stamp_ns,
                seq: cam.seq,
                intrinsics: sensor.intrinsics,
                depth_scale_m: sensor.depth_scale_m,
                range: RangeLimits {
                    min_m: sensor.min_range_m,
                    max_m: sensor.max_range_m,
                },
                codec: self.options.codec,
                payload,
                mount: cam.mount.clone(),
            });
            cam.seq += 1;
        }
        let started = Instant::now();
        let world_from_camera = self.world_from_camera(self.wrist);
        let sensor = self.cameras[self.wrist].renderer.sensor().clone();
        let input = DetectorInput {
            camera: CameraView::of(&sensor, world_from_camera),
            world: &self.world,
            arm_capsules: &self.capsules,
            occluder_depth_m: None,
        };
        let visibility = target_visibility(&self.file.detection, &input);
        let mut noise = rng_stream(self.seed, Stream::DetectionNoise { step: self.step });
        let detection = match (wrist_dropped, self.rendered.as_mut()) {
            (true, _) => Detection::missed(Miss::NoFrame),
            (false, None) => self.detector.detect(&input, &mut noise),
            (false, Some(rendered)) => {
                let input = DetectorInput {
                    occluder_depth_m: self.cameras[self.wrist].renderer.depth_under_overlay_m(),
                    ..input
                };
                let detection = rendered.detect(&input, &mut noise);
                timings.detector_us = Some(rendered.timings().detector_us);
                detection
            }
        };
        timings.detect_us = started.elapsed().as_secs_f64() * 1e6;
        let target_in_camera = world_from_camera.inverse() * self.world.target.position_in_world;
        let distance = target_in_camera.coords.norm();
        let angle = if distance > 0.0 {
            (target_in_camera.z / distance).clamp(-1.0, 1.0).acos()
        } else {
            0.0
        };
        self.observed_truth = Some((visibility.is_ok(), visibility.err(), distance, angle));
        self.observed_rendered = None;
        let time_s = self.world.time_s;
        if self.rendered.is_some() {
            let truth = world_from_camera.inverse() * self.world.target.world_from_target();
            let (relative_speed_m_per_s, camera_turn_rad_per_s) = match self.last_wrist {
                Some((t, last_camera, last_target)) if time_s > t => {
                    let dt = time_s - t;
                    let before = last_camera.inverse() * last_target;
                    (
                        (truth.translation.vector - before.coords).norm() / dt,
                        last_camera.rotation.angle_to(&world_from_camera.rotation) / dt,
                    )
                }
                _ => (0.0, 0.0),
            };
            let found = detection.target_found;
            let eye = Point3::from(world_from_camera.translation.vector);
            let half = 0.5 * self.world.target.edge_m;
            let best_face_angle_deg = crate::detect::FACE_NORMALS
                .iter()
                .map(|n| {
                    let n = nalgebra::Vector3::from(*n);
                    let to_eye = eye - (self.world.target.position_in_world + n * half);
                    (n.dot(&to_eye) / to_eye.norm().max(1e-12))
                        .clamp(-1.0, 1.0)
                        .acos()
                        .to_degrees()
                })
                .fold(180.0, f64::min);
            self.observed_rendered = Some((
                found,
                detection.miss,
                RenderedStep {
                    geometric_visible: visibility.is_ok(),
                    geometric_miss: visibility.err(),
                    faces_seen: detection.faces_seen,
                    reprojection_error_px: detection.reprojection_error_px,
                    position_error_m: found.then(|| {
                        (detection.camera_from_target.translation.vector - truth.translation.vector)
                            .norm()
                    }),
                    relative_speed_m_per_s,
                    camera_turn_rad_per_s,
                    best_face_angle_deg,
                },
            ));
        }
        self.last_wrist = Some((
            time_s,
            world_from_camera,
            self.world.target.position_in_world,
        ));
        self.timings = timings;
        self.observation = Some(Observation {
            step: self.step,
            stamp_ns,
            frames,
            detection: CameraDetection {
                camera_id: self.cameras[self.wrist].id.clone(),
                stamp_ns,
                detection,
            },
            joints: JointState {
                stamp_ns,
                names: self.model.dof_names(),
                positions: self.arm.positions().to_vec(),
                velocities: self.arm.velocities().to_vec(),
            },
        });
        // Just set above.
        Ok(self.observation.as_ref().expect("observation stored"))
    }

    /// Applies the controller's answer to the last observation: commands (or holds) the arm,
    /// advances arm and world by one step in substeps, checks collisions after each, and
    /// records the step. Returns the step's record.
    pub fn apply(
        &mut self,
        command: &ArmCommand,
        report: StepReport,
    ) -> Result<&StepRecord, SimError> {
        if self.finished() {
            return Err(SimError::Finished { step: self.step });
        }
        if self.observed_truth.is_none() {
            // A step without an observation: observe so the record has its ground truth.
            self.observe()?;
        }
        let (mut visible, mut miss, distance, angle) = self
            .observed_truth
            .take()
            .unwrap_or((false, None, 0.0, 0.0));
        // With rendered detection, tracking is what the detector found.
        let rendered = self.observed_rendered.take().map(|(found, why, step)| {
            visible = found;
            miss = why;
            step
        });
        match command {
            ArmCommand::Move {
                positions,
                velocities,
            } => self.arm.command(positions, velocities.as_deref())?,
            ArmCommand::Hold => self.arm.command_stop(),
        }
        let substeps = self.file.timing.substeps;
        let dt = self.file.timing.step_s / f64::from(substeps);
        let mut nearest: Option<f64> = None;
        let mut nearest_id: Option<u32> = None;
        let mut collided = false;
        for _ in 0..substeps {
            self.arm.step(dt);
            self.world.advance(dt);
            self.update_arm_geometry()?;
            if let Some(n) = nearest_obstacle(&self.capsules, &self.world.obstacles) {
                if nearest.is_none_or(|d| n.distance_m < d) {
                    nearest = Some(n.distance_m);
                    nearest_id = Some(n.obstacle_id);
                }
                if n.distance_m <= 0.0 {
                    collided = true;
                    break;
                }
            }
        }
        let record = StepRecord {
            step: self.step,
            time_s: f64::from(self.step) * self.file.timing.step_s,
            target_distance_m: distance,
            target_angle_rad: angle,
            // Tracking is ground truth (in view, in range, facing and unblocked) with the
            // geometric detection, and the detector's finding with the rendered one.
            detected: visible,
            miss,
            ik: report.ik,
            terms: report.terms,
            nearest_obstacle_m: nearest,
            nearest_obstacle_id: nearest_id,
            collided,
            rendered,
        };
        self.recorder.record(record);
        self.observation = None;
        self.step += 1;
        Ok(self
            .recorder
            .records()
            .last()
            .expect("a record was just pushed"))
    }
}
