//! The simulator's camera: renders the world of the newest `WorldState`, with the arm at
//! the joint state interpolated to that state's stamp, from the camera's pose (fixed, or
//! FK of those joints for an eye-in-hand camera), with the scenario's intrinsics, range
//! and depth noise; and, when set, detects the target from geometry or with the AprilTag
//! detector on the rendered intensity image.
//!
//! It reuses the lock-step simulator's pieces (`Renderer`, `GeometricDetector`,
//! `RenderedDetector`, the seeded noise streams), so a frame here is the frame
//! `sightline_sim::Simulation` would render of the same world and joints.

use std::path::Path;
use std::time::Instant;

use nalgebra::{Isometry3, Point3};
use sightline_fiducial::{FiducialError, GrayImage};
use sightline_perception::RangeLimits;
use sightline_robot::{CameraMount, Capsule, RobotError, RobotModel};
use sightline_sim::detect::CameraView;
use sightline_sim::scenario::CameraSpec;
use sightline_sim::world::{Stream, rng_stream};
use sightline_sim::{
    Body, Case, DepthSensor, Detection, DetectorInput, GeometricDetector, MarkerDetector,
    RenderedDetector, RenderedError, Renderer, ScenarioFile, SceneView, SimError, World,
};

use super::{Capture, FrameSource, MarkerSetup, Skip};
use crate::inputs::{Freshness, SharedInputs};
use crate::settings::{MarkerMode, Settings};
use sightline_wire::CameraDescription;
use sightline_wire::sim::{apply_world_state, marker_report};

/// Why a simulated camera cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum SimSourceError {
    #[error("the scenario has no camera {name:?} (it has {known:?})")]
    UnknownCamera { name: String, known: Vec<String> },
    #[error("camera {camera}: mount link {link:?} is not on the robot's chain")]
    UnknownMountLink { camera: String, link: String },
    #[error("the scenario's robot: {0}")]
    Robot(#[from] SimError),
    #[error("camera {camera}: {source}")]
    Rendered {
        camera: String,
        source: RenderedError,
    },
    #[error("the scenario's target: {0}")]
    Target(#[from] FiducialError),
}

/// A simulated camera's marker detector.
#[derive(Debug)]
enum SimDetector {
    Geometric(Box<GeometricDetector>),
    Rendered(Box<RenderedDetector>),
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
    detector: Option<SimDetector>,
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

/// The camera `name` of `file`, with its place in the file (0 wrist, 1 external).
fn find_camera<'f>(
    file: &'f ScenarioFile,
    name: &str,
) -> Result<(usize, &'f CameraSpec), SimSourceError> {
    let specs: [&CameraSpec; 2] = [&file.wrist_camera, &file.external_camera];
    specs
        .into_iter()
        .enumerate()
        .find(|(_, spec)| spec.id == name)
        .ok_or_else(|| SimSourceError::UnknownCamera {
            name: name.to_owned(),
            known: specs.iter().map(|s| s.id.clone()).collect(),
        })
}

/// The mount of `spec` on `model`, and its link's index for a camera on the robot.
fn mount_of(
    spec: &CameraSpec,
    model: &RobotModel,
) -> Result<(CameraMount, Option<usize>), SimSourceError> {
    spec.mount
        .to_mount(model)
        .map_err(|link| SimSourceError::UnknownMountLink {
            camera: spec.id.clone(),
            link,
        })
}

/// Where the scenario camera `settings.scenario_camera()` of `file` is and what depth range
/// it has: what a ROS 2 camera standing in for it takes when its settings give no mount.
/// The mount's link is checked on the scenario's robot (its URDF read relative to
/// `repo_root` unless it is the shipped one).
pub fn scenario_camera(
    file: &ScenarioFile,
    repo_root: &Path,
    settings: &Settings,
) -> Result<(CameraMount, RangeLimits), SimSourceError> {
    let (_, spec) = find_camera(file, settings.scenario_camera())?;
    let model = sightline_sim::load_robot(file, repo_root)?;
    let (mount, _) = mount_of(spec, &model)?;
    let sensor = DepthSensor::from_spec(spec);
    Ok((
        mount,
        RangeLimits {
            min_m: sensor.min_range_m,
            max_m: sensor.max_range_m,
        },
    ))
}

/// The scenario's target and how its rendered detection reads it (`[detection.rendered]`:
/// the tag layout, the AprilTag detector, the pose settings, the prior's age): what a ROS 2
/// camera's marker detection takes when its settings name no layout.
pub fn scenario_markers(file: &ScenarioFile) -> Result<MarkerSetup, SimSourceError> {
    let rendered = &file.detection.rendered;
    Ok(MarkerSetup {
        layout: rendered.layout(file.target.edge_m)?,
        detector: rendered.detector.clone(),
        pose: rendered.pose.clone(),
        prior_max_age_s: rendered.prior_max_age_s,
    })
}

impl SimSource {
    /// The camera `settings.scenario_camera()` of `file`, with the scenario's robot (its
    /// URDF read relative to `repo_root` unless it is the shipped one).
    pub fn new(
        file: &ScenarioFile,
        repo_root: &Path,
        settings: &Settings,
    ) -> Result<Self, SimSourceError> {
        let (camera_index, spec) = find_camera(file, settings.scenario_camera())?;
        let model = sightline_sim::load_robot(file, repo_root)?;
        let (mount, link_index) = mount_of(spec, &model)?;
        let detector = match settings.source.sim.markers {
            MarkerMode::Geometric => Some(SimDetector::Geometric(Box::new(
                GeometricDetector::new(file.detection.clone()),
            ))),
            MarkerMode::Rendered => Some(SimDetector::Rendered(Box::new(
                RenderedDetector::new(&file.detection.rendered, file.target.edge_m).map_err(
                    |source| SimSourceError::Rendered {
                        camera: spec.id.clone(),
                        source,
                    },
                )?,
            ))),
            MarkerMode::None => None,
            MarkerMode::Auto => link_index.is_some().then(|| {
                SimDetector::Geometric(Box::new(GeometricDetector::new(file.detection.clone())))
            }),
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
            detector,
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

    /// The intensity image the rendered detector made of the last frame (the target's
    /// tags drawn in, hidden by what stands in front of them, lit, blurred and noisy as the
    /// scenario's `[detection.rendered]` says): what a colour camera beside the depth
    /// camera would see. `None` unless the markers are `rendered` and a frame was captured.
    pub fn intensity_image(&self) -> Option<&GrayImage> {
        match &self.detector {
            Some(SimDetector::Rendered(detector)) => detector.image(),
            _ => None,
        }
    }

    fn world_from_camera(&self) -> Isometry3<f64> {
        // Construction gives a robot-mounted camera its link.
        self.description
            .mount
            .world_from_camera(self.link_index, &self.link_poses)
            .unwrap_or_else(Isometry3::identity)
    }

    /// The target's detection from `world_from_camera`, when this camera detects. A
    /// rendered detector reads the depth of the scene rendered last (the target apart).
    fn detect(
        &mut self,
        world_from_camera: Isometry3<f64>,
        seed: u64,
        step: u32,
    ) -> Option<Detection> {
        let sensor = self.renderer.sensor();
        let input = DetectorInput {
            camera: CameraView::of(sensor, world_from_camera),
            world: &self.world,
            arm_capsules: &self.capsules,
            occluder_depth_m: self.renderer.depth_under_overlay_m(),
        };
        let mut noise = rng_stream(seed, Stream::DetectionNoise { step });
        match self.detector.as_mut()? {
            SimDetector::Geometric(detector) => Some(detector.detect(&input, &mut noise)),
            SimDetector::Rendered(detector) => Some(detector.detect(&input, &mut noise)),
        }
    }

    fn pose_arm(&mut self, joints: &[f64]) -> Result<(), RobotError> {
        self.model.fk_all_in_world(joints, &mut self.link_poses)?;
        self.model
            .pose_capsules_into(&self.link_poses, &mut self.capsules)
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
        let rendered = matches!(self.detector, Some(SimDetector::Rendered(_)));
        // Rendered detection reads the rendered scene, so the depth comes first (the
        // target drawn last, keeping the depth of what can hide it); the geometric one
        // needs no image.
        let mut detect_us = 0.0;
        let mut detection = None;
        if !rendered {
            detection = self.detect(world_from_camera, seed, step);
            detect_us = started.elapsed().as_secs_f64() * 1e6;
        }
        let render_started = Instant::now();
        self.bodies.clear();
        if rendered {
            self.bodies.extend(self.world.bodies_but_target());
        } else {
            self.bodies.extend(self.world.visible_bodies());
        }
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
        let noise = self.noise.then_some(&mut noise);
        if rendered {
            let target = [self.world.target.body()];
            self.renderer
                .render_with_overlay(&world_from_camera, &view, &target, noise);
        } else {
            self.renderer.render(&world_from_camera, &view, noise);
        }
        let mut capture_us = render_started.elapsed().as_secs_f64() * 1e6;
        if rendered {
            capture_us += (render_started - started).as_secs_f64() * 1e6;
            let detect_started = Instant::now();
            detection = self.detect(world_from_camera, seed, step);
            detect_us = detect_started.elapsed().as_secs_f64() * 1e6;
        }
        self.frame += 1;
        Ok(Capture {
            stamp_ns: scene.world.header.stamp_ns,
            image: self.renderer.image(),
            markers: detection
                .map(|d| marker_report(&d, &self.description.intrinsics, self.world.target.edge_m)),
            markers_stamp_ns: None,
            capture_us,
            detect_us,
        })
    }
}
