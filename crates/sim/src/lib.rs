//! Simulator: scenarios, simulated RGB-D cameras, marker detection (from geometry, or by the
//! real detector on rendered marker images), the simulated arm's world and ground-truth
//! metrics.
//!
//! - [`scenario`]: the scenario file (`scenarios/paper.toml`) and the five cases.
//! - [`world`]: floor, pedestal, target and obstacles, with seeded motion.
//! - [`shapes`]: solid shapes, analytic ray casts and distances.
//! - [`render`]: ray-cast depth images of the whole world, the arm included.
//! - [`detect`]: the [`detect::MarkerDetector`] seam and marker detection from geometry.
//! - [`rendered`]: marker detection by the real AprilTag detector on a rendered intensity
//!   image (the target's tag patterns, hidden by the rest of the scene, blurred, noisy).
//! - [`simulation`]: one lock-step test: observe (render, encode, detect), apply a command,
//!   advance in substeps, check collisions, record.
//! - [`metrics`]: collisions, elapsed steps, IK failure and tracking rates, step traces.

pub mod colour;
pub mod detect;
pub mod metrics;
pub mod render;
pub mod rendered;
pub mod scenario;
pub mod shapes;
pub mod simulation;
pub mod world;

pub use detect::{
    Detection, DetectionMode, DetectorInput, GeometricDetector, MarkerDetector, Miss, SeenTag,
};
pub use metrics::{
    IkOutcomeKind, MetricsRecorder, RenderedStep, StepRecord, TermValues, TestMetrics,
};
pub use render::{DepthImage, DepthSensor, Intrinsics, Renderer, SceneView};
pub use rendered::{RenderedDetector, RenderedError};
pub use scenario::{Case, Overrides, ScenarioError, ScenarioFile};
pub use shapes::{Body, Shape};
pub use simulation::{
    ArmCommand, CameraDetection, EncodedFrame, JointState, Observation, SimError, SimOptions,
    Simulation, StepReport, load_robot,
};
pub use world::{Obstacle, Target, World};
