//! What can go wrong building the planner, optimising, or stepping.

use sightline_ik::IkError;
use sightline_perception::PerceptionError;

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

/// What can stop the planner from being built or from stepping at all (bad frames and
/// missing data are not errors: they are reported in [`crate::StepOutput`] and the arm holds).
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    #[error("planner configuration: {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error("camera mount link `{link}` is not a link of the robot model: {source}")]
    UnknownMountLink {
        link: String,
        #[source]
        source: sightline_robot::RobotError,
    },
    #[error("joint state has {got} positions, the model has {expected} joints")]
    JointCount { expected: usize, got: usize },
    #[error("joint state is not finite")]
    NonFiniteJoints,
    #[error(transparent)]
    Optimizer(#[from] OptimizerError),
    #[error(transparent)]
    Ik(#[from] IkError),
    #[error(transparent)]
    Perception(#[from] PerceptionError),
    #[error(transparent)]
    Robot(#[from] sightline_robot::RobotError),
}
