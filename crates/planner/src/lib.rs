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
//! - [`realtime`]: the real-time policy around a step (when to step, which inputs are
//!   fresh, clock correction, the braking hold, the status line).
//! - [`target`]: the target gate, which turns away sightings that do not fit the predicted
//!   target position.

pub mod config;
pub mod error;
pub mod optimizer;
pub mod pose;
pub mod predict;
pub mod reach;
pub mod realtime;
pub mod rescale;
pub mod step;
pub mod target;
pub mod terms;

pub use config::{BackoffConfig, OptimizerConfig, PlannerConfig, SolverKind, UConfiguration};
pub use error::{OptimizerError, PlannerError};
pub use optimizer::{Objective, Optimizer, OptimizerOutput, SolveStatus};
pub use pose::{PoseGradient, apply_delta};
pub use reach::ReachabilityScore;
pub use realtime::{
    ClockEstimate, FusionCost, RealTimeConfig, StatusSummary, StepClock, Trigger, hold_command,
};
pub use rescale::Cubic;
pub use sightline_perception::DepthInput;
pub use sightline_robot::CameraMount;
pub use step::{
    Command, FrameRejection, MapUpdate, Planner, StepIkOutcome, StepInput, StepOutput, StepTimings,
    TargetSighting,
};
pub use target::{TargetGate, TargetGateConfig, TargetRejection};
pub use terms::TermValues;
