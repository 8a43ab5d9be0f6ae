//! Watching a test without changing it: what each step's controller was given and what it
//! answered, and the world's ground truth at the step's start (a recording of the test is
//! one such watcher). An observer gets shared references only, so a test runs the same with
//! or without one.

use sightline_planner::StepOutput;
use sightline_sim::{Observation, Simulation};

use crate::controller::{ControlOutput, TestSpec};
use crate::run::TestResult;

/// Why an observer could not go on (a recording's file could not be written, ...): the
/// test's run stops with it.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct ObserverError {
    pub message: String,
}

impl ObserverError {
    pub fn new(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
        }
    }
}

/// Watches one test, step by step.
pub trait TestObserver {
    /// The simulation at the start of a step, before it is observed: its world is the
    /// ground truth the step's observation is made of ([`Simulation::step`] is the step).
    fn before_step(&mut self, sim: &Simulation) -> Result<(), ObserverError>;

    /// What the controller was given this step and what it answered, and the planner's
    /// own record of the step when the controller is the planner
    /// ([`Controller::last_step`](crate::Controller::last_step)).
    fn after_step(
        &mut self,
        observation: &Observation,
        output: &ControlOutput,
        planner_step: Option<&StepOutput>,
    ) -> Result<(), ObserverError>;

    /// The test is over, with this result.
    fn finish(self: Box<Self>, result: &TestResult) -> Result<(), ObserverError>;
}

/// Makes an observer for each test; shared by the worker threads.
pub trait ObserverFactory: Sync {
    /// An observer for `spec`, given the test's simulation at t = 0.
    fn make(
        &self,
        spec: &TestSpec,
        sim: &Simulation,
    ) -> Result<Box<dyn TestObserver>, ObserverError>;
}
