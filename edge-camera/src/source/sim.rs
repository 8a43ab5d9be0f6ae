//! The simulator's camera: renders the world of the newest `WorldState`, with the arm at
//! the joint state interpolated to that state's stamp, from the camera's pose (fixed, or
//! FK of those joints for an eye-in-hand camera), with the scenario's intrinsics, range
//! and depth noise; and, when set, detects the target from geometry.
//!
//! It reuses the lock-step simulator's pieces (`Renderer`, `GeometricDetector`, the seeded
//! noise streams), so a frame here is the frame `sightline_sim::Simulation` would render of
//! the same world and joints.

use std::path::Path;
use std::time::Instant;

use nalgebra::{Isometry3, Point3};
use sightline_perception::RangeLimits;
use sightline_robot::{Capsule, RobotError, RobotModel};
use sightline_sim::detect::CameraView;
use sightline_sim::scenario::CameraSpec;
use sightline_sim::world::{Stream, rng_stream};
use sightline_sim::{
    Body, CameraMount, Case, DepthSensor, DetectorInput, GeometricDetector, MarkerDetector,
    Renderer, ScenarioFile, SceneView, SimError, World,
};

use super::{Capture, FrameSource, Skip};
use crate::inputs::{Freshness, SharedInputs};
use crate::settings::{MarkerMode, Settings};
use crate::wire::{CameraDescription, apply_world_state};

/// Why a simulated camera cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum SimSourceError {
    #[error("the scenario has no camera {name:?} (it has {known:?})")]
    UnknownCamera { name: String, known: Vec<String> },
    #[error("camera {camera}: mount link {link:?} is not on the robot's chain")]
    UnknownMountLink { camera: String, link: String },
    #[error("the scenario's robot: {0}")]
    Robot(#[from] SimError),
}

/// The simulator's camera.
pub struct SimSource {
    description: CameraDescription,
    joint_names: Vec<String>,
    model: RobotModel,
    /// For a camera on the robot, its link's index in the model.
    link_index: Option<usize>,
    /// The camera's place in the scenario file (0 wrist, 1 external): its noise stream.
    camera_index: u32,
    renderer: Renderer,
    detector: Option<GeometricDetector>,
    noise: bool,
    world: World,
    bodies: Vec<Body>,
    link_poses: Vec<Isometry3<f64>>,
    capsules: Vec<Capsule>,
    freshness: Freshness,
    frame: u64,
}

impl std::fmt::Debug for SimSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimSource")
            .field("description", &self.description)
            .field("camera_index", &self.camera_index)
            .field("frame", &self.frame)
            .finish_non_exhaustive()
    }
}

fn ms_to_ns(ms: u64) -> i64 {
    i64::try_from(ms.saturating_mul(1_000_000)).unwrap_or(i64::MAX)
}

impl SimSource {
    /// The camera `settings.scenario_camera()` of `file`, with the scenario's robot (its
    /// URDF read relative to `repo_root` unless it is the shipped one).
    pub fn new(
        file: &ScenarioFile,
        repo_root: &Path,
        settings: &Settings,
    ) -> Result<Self, SimSourceError> {
        let name = settings.scenario_camera();
        let specs: [&CameraSpec; 2] = [&file.wrist_camera, &file.external_camera];
        let (camera_index, spec) = specs
            .iter()
            .enumerate()
            .find(|(_, spec)| spec.id == name)
            .ok_or_else(|| SimSourceError::UnknownCamera {
                name: name.to_owned(),
                known: specs.iter().map(|s| s.id.clone()).collect(),
            })?;
        let model = sightline_sim::load_robot(file, repo_root)?;
        let (mount, link_index) = CameraMount::from_spec(&spec.mount, &model).map_err(|link| {
            SimSourceError::UnknownMountLink {
                camera: spec.id.clone(),
                link,
            }
        })?;
        let detect = match settings.source.sim.markers {
            MarkerMode::Geometric => true,
            MarkerMode::None => false,
            MarkerMode::Auto => link_index.is_some(),
        };
        let sensor = DepthSensor::from_spec(spec);
        let description = CameraDescription {
            intrinsics: sensor.intrinsics,
            depth_scale_m: sensor.depth_scale_m,
            range: RangeLimits {
                min_m: sensor.min_range_m,
                max_m: sensor.max_range_m,
            },
            mount,
            distortion_model: "none".into(),
            distortion: Vec::new(),
            rate_hz: settings.rate_or(1.0 / file.timing.step_s),
        };
        let mut world = World::new(file, Case::Scenario1 { obstacles: 0 }, 0, &Point3::origin());
        world.clear_obstacles();
        let sim = &settings.source.sim;
        Ok(SimSource {
            description,
            joint_names: model.dof_names(),
            link_poses: vec![Isometry3::identity(); model.num_links()],
            capsules: Vec::with_capacity(model.num_capsules()),
            model,
            link_index,
            camera_index: camera_index as u32,
            renderer: Renderer::new(sensor),
            detector: detect.then(|| GeometricDetector::new(file.detection.clone())),
            noise: sim.noise,
            world,
            bodies: Vec::new(),
            freshness: Freshness {
                stale_after_ns: ms_to_ns(sim.stale_after_ms),
                joint_tolerance_ns: ms_to_ns(sim.joint_tolerance_ms),
            },
            frame: 0,
        })
    }

    /// True when this camera detects markers.
    pub fn detects(&self) -> bool {
        self.detector.is_some()
    }

    fn world_from_camera(&self) -> Isometry3<f64> {
        match (&self.description.mount, self.link_index) {
            (CameraMount::World { world_from_camera }, _) => *world_from_camera,
            (
                CameraMount::RobotLink {
                    link_from_camera, ..
                },
                Some(link),
            ) => self.link_poses[link] * link_from_camera,
            // Construction gives a robot-mounted camera its link.
            (CameraMount::RobotLink { .. }, None) => Isometry3::identity(),
        }
    }

    fn pose_arm(&mut self, joints: &[f64]) -> Result<(), RobotError> {
        self.model.fk_all_in_world(joints, &mut self.link_poses)?;
        self.capsules.resize(
            self.model.num_capsules(),
            Capsule {
                a: Point3::origin(),
                b: Point3::origin(),
                radius_m: 0.0,
            },
        );
        self.model
            .pose_capsules(&self.link_poses, &mut self.capsules)
    }
}

impl FrameSource for SimSource {
    fn description(&self) -> &CameraDescription {
        &self.description
    }

    fn joint_names(&self) -> Option<&[String]> {
        Some(&self.joint_names)
    }

    fn capture(&mut self, inputs: &SharedInputs, now_ns: i64) -> Result<Capture<'_>, Skip> {
        let scene = inputs.lock().scene(now_ns, self.freshness)?;
        let started = Instant::now();
        apply_world_state(&mut self.world, &scene.world);
        self.pose_arm(&scene.joints).map_err(|e| Skip::BadJoints {
            reason: e.to_string(),
        })?;
        let world_from_camera = self.world_from_camera();
        let step = self.frame as u32;
        let seed = scene.world.seed;
        let detection = self.detector.as_mut().map(|detector| {
            let sensor = self.renderer.sensor();
            let input = DetectorInput {
                camera: CameraView {
                    world_from_camera,
                    intrinsics: sensor.intrinsics,
                    min_range_m: sensor.min_range_m,
                    max_range_m: sensor.max_range_m,
                },
                world: &self.world,
                arm_capsules: &self.capsules,
            };
            let mut noise = rng_stream(seed, Stream::DetectionNoise { step });
            detector.detect(&input, &mut noise)
        });
        let detected = Instant::now();
        self.bodies.clear();
        self.bodies.extend(self.world.visible_bodies());
        let view = SceneView {
            floor_z_m: Some(self.world.floor_z_m),
            bodies: &self.bodies,
            capsules: &self.capsules,
        };
        let mut noise = rng_stream(
            seed,
            Stream::DepthNoise {
                camera: self.camera_index,
                step,
            },
        );
        let image =
            self.renderer
                .render(&world_from_camera, &view, self.noise.then_some(&mut noise));
        self.frame += 1;
        Ok(Capture {
            stamp_ns: scene.world.header.stamp_ns,
            image,
            detection,
            target_edge_m: self.world.target.edge_m,
            capture_us: detected.elapsed().as_secs_f64() * 1e6,
            detect_us: (detected - started).as_secs_f64() * 1e6,
        })
    }
}
