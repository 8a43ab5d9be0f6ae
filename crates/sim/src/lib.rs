//! Simulator: scenarios, simulated RGB-D cameras, geometric marker detection, the simulated
//! arm's world and ground-truth metrics.
//!
//! - [`scenario`]: the scenario file (`scenarios/paper.toml`) and the five cases.
//! - [`world`]: floor, pedestal, target and obstacles, with seeded motion.
//! - [`shapes`]: solid shapes, analytic ray casts and distances.
//! - [`render`]: ray-cast depth images of the whole world, the arm included.
//! - [`detect`]: marker detection from geometry, behind the [`detect::MarkerDetector`] seam.
//! - [`simulation`]: one lock-step test: observe (render, encode, detect), apply a command,
//!   advance in substeps, check collisions, record.
//! - [`metrics`]: collisions, elapsed steps, IK failure and tracking rates, step traces.

pub mod detect;
pub mod metrics;
pub mod render;
pub mod scenario;
pub mod shapes;
pub mod simulation;
pub mod world;

pub use detect::{Detection, DetectorInput, GeometricDetector, MarkerDetector, Miss};
pub use metrics::{IkOutcome, MetricsRecorder, StepRecord, TermValues, TestMetrics};
pub use render::{DepthImage, DepthSensor, Intrinsics, Renderer, SceneView};
pub use scenario::{Case, Overrides, ScenarioError, ScenarioFile};
pub use shapes::{Body, Shape};
pub use simulation::{
    ArmCommand, CameraDetection, CameraMount, EncodedFrame, JointState, Observation, SimError,
    SimOptions, Simulation, StepReport, load_robot,
};
pub use world::{Obstacle, Target, World};
