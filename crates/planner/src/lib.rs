//! The paper's planner: objective terms, box-constrained pose optimisation and the control step.
//!
//! Section IV-B: each control step solves Δx_ee = argmin U(Δx_ee), l ≤ Δx_ee ≤ u, with
//! U = F_track + F_occl + F_col + F_reach and every term rescaled by the cubic
//! G_w(x) = w0 (w1 x + w2)^3.
//!
//! - [`config`]: the parameters (Table III's values as defaults) and the paper's four
//!   configurations of U ([`UConfiguration`]).
//! - [`terms`]: the four terms, each with its measure and analytic gradient.
//! - [`pose`]: how Δx_ee composes with the current camera pose.
//! - [`reach`]: the [`ReachabilityScore`] trait F_reach reads.
//! - [`predict`]: a distance field predicted ahead from its own change (F_occl may read it;
//!   off by default).
//! - [`optimizer`]: [`Optimizer::solve`], SLSQP or PANOC.
//! - [`target`]: the target gate, which turns away sightings that do not fit the predicted
//!   target position.

pub mod config;
pub mod optimizer;
pub mod pose;
pub mod predict;
pub mod reach;
pub mod rescale;
pub mod step;
pub mod target;
pub mod terms;

pub use config::{OptimizerConfig, SolverKind, UConfiguration};
pub use optimizer::{Objective, Optimizer, OptimizerOutput, SolveStatus};
pub use pose::{PoseGradient, apply_delta};
pub use reach::ReachabilityScore;
pub use rescale::Cubic;
pub use step::{
    BackoffConfig, CameraMount, Command, DepthInput, FrameRejection, MapUpdate, Planner,
    PlannerConfig, PlannerError, StepIkOutcome, StepInput, StepOutput, StepTimings, TargetSighting,
};
pub use target::{TargetGate, TargetGateConfig, TargetRejection};
pub use terms::TermValues;

/// What can go wrong before or while optimising.
#[derive(Debug, thiserror::Error)]
pub enum OptimizerError {
    #[error("invalid optimiser configuration: {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error("{what} is not finite")]
    NonFinite { what: &'static str },
    #[error("F_reach is switched on but no reachability score was given")]
    MissingReachability,
}
