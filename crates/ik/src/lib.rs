//! Collision-aware inverse kinematics: the real-time step IK and the random-restart solver.
//!
//! - [`StepIk`]: one control step, from the current joints to the optimised camera pose:
//!   inside position limits, at most `v_max · dt` per joint, every movable link capsule
//!   clear of the [`DistanceField`](sightline_robot::DistanceField) by a margin, clear of
//!   the arm itself, preferring the smallest change away from limits and singularities.
//!   The outcome is an [`IkOutcome`]; on failure the arm holds.
//! - [`RestartIk`]: an arbitrary pose from random restarts within a time budget, for the
//!   reachability builder and `sightline robot ik`; deterministic for a seed, `Sync`.
//! - [`protocol`]: the TRAC-IK benchmark protocol over random poses.
//! - [`analytic`]: exact distance fields of simple shapes for tests and benchmarks.

pub mod analytic;
pub mod arm;
pub mod config;
pub mod kin;
pub mod protocol;
pub mod qp;
pub mod restart;
pub mod step;

pub use config::{RestartIkConfig, StepIkConfig};
pub use restart::{RestartIk, RestartOutput};
pub use step::{CollisionKind, IkOutcome, IkOutcomeKind, IkOutput, LimitKind, StepIk};

/// Malformed input or configuration (kinematic failures are [`IkOutcome`]s, not errors).
#[derive(Debug, thiserror::Error)]
pub enum IkError {
    #[error("expected {expected} joint values, got {got}")]
    JointCount { expected: usize, got: usize },
    #[error("{what} is not finite")]
    NonFinite { what: String },
    #[error("invalid IK configuration: {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error(transparent)]
    Robot(#[from] sightline_robot::RobotError),
}
