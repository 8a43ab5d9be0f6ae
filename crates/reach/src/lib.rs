//! Reachability map: offline builder, file format and interpolated queries V(p) and V(p, R).
//!
//! The paper's F_reach reads a reachability score V(x_ee): the share of uniformly sampled
//! orientations at the camera's position that IK reaches (self-collision included),
//! precomputed on a 3-D grid and interpolated. This crate builds that map for any robot
//! model ([`build()`]), keeps per cell *which* orientations were reached, so that the
//! score can answer for a whole camera pose, and queries it in well under a microsecond:
//!
//! - [`ReachabilityMap::value`] / [`ReachabilityMap::value_and_gradient`]: `V(p)`, the
//!   paper's score;
//! - [`ReachabilityMap::pose_value`] / [`ReachabilityMap::pose_value_and_gradient`]:
//!   `V(p, R)`, smooth in the orientation;
//! - [`PlacedMap`]: either of them (by [`ReachMode`]) for world-frame camera poses.
//!
//! Maps live in the robot's base frame and the chain's tip frame (the planner's tip is
//! `camera_optical_frame`). Files carry a header ([`mod@format`]) naming the robot and a hash
//! of the chain ([`ChainId`]); [`cache::load_or_build`] finds a cached map or builds one.
//!
//! ```no_run
//! use std::sync::Arc;
//! use sightline_reach::{cache, ChainId, PlacedMap, ReachQueryConfig, BuildConfig, Progress};
//! use sightline_robot::iiwa14;
//!
//! let model = iiwa14::model().unwrap();
//! let chain = ChainId::iiwa14(&model);
//! let map = cache::load_or_build(None, &model, &chain, &BuildConfig::default(), Progress::Bars)
//!     .unwrap();
//! let placed = PlacedMap::new(Arc::new(map), iiwa14::scenario_world_from_base(),
//!     &ReachQueryConfig::default());
//! # let world_from_camera = nalgebra::Isometry3::identity();
//! let v = placed.score(&world_from_camera);
//! ```

//!
//! # For the planner
//!
//! `sightline_planner::ReachabilityScore` (the trait F_reach reads) is implemented for
//! [`PlacedMap`] in the planner crate (this crate does not depend on it):
//!
//! ```text
//! impl ReachabilityScore for sightline_reach::PlacedMap {
//!     fn score(&self, world_from_camera: &Isometry3<f64>) -> f64 {
//!         PlacedMap::score(self, world_from_camera)
//!     }
//!     fn score_and_gradient(&self, world_from_camera: &Isometry3<f64>) -> (f64, PoseGradient) {
//!         let g = PlacedMap::score_and_gradient(self, world_from_camera);
//!         (g.value, PoseGradient { position: g.position, rotation_in_world: g.rotation })
//!     }
//! }
//! ```
//!
//! The gradient conventions are the same (world frame; rotation per radian of a world-frame
//! rotation vector applied on the left). [`ReachQueryConfig`] (serde, `mode = "position" |
//! "pose"`, `kernel_radius_rad`) chooses `V(p)` or `V(p, R)`.

pub mod build;
pub mod cache;
pub mod chain;
pub mod check;
pub mod error;
pub mod format;
pub mod grid;
pub mod map;
pub mod orientation;
pub mod render;
#[doc(hidden)]
pub mod test_support;

pub use build::{BuildConfig, BuildReport, Progress, build};
pub use chain::{ChainId, ReachBound};
pub use error::ReachError;
pub use grid::Grid;
pub use map::{
    OrientationSet, PlacedMap, ReachMode, ReachQueryConfig, ReachabilityMap, ScoreGradient,
};
pub use orientation::OrientationKernel;
