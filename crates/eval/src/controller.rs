//! The seam between the lock-step loop and whatever drives the arm.
//!
//! A [`Controller`] gets exactly what a planner gets off the wire (a
//! [`sightline_sim::Observation`]: encoded depth frames with intrinsics and mounts, the
//! wrist camera's marker detection, the joint state and the time) and answers with a joint
//! command (or a hold), its per-step report and its stage timings. Plugging the planner's
//! control step in is one call per step.

use serde::{Deserialize, Serialize};
use sightline_planner::config::UConfiguration;
use sightline_sim::metrics::IkOutcomeKind;
use sightline_sim::{ArmCommand, Case, Observation, Simulation, StepReport};

/// Time each stage of one control step took (µs): the planner's own record.
pub use sightline_planner::StepTimings;

/// What a planner did inside one step beyond the metrics: whether the IK met the
/// optimiser's full step, and what share of it was commanded (the back-off).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepDiagnostics {
    /// The IK ran on the full step Δ and failed it (the paper's planner would hold here).
    pub full_step_ik_failed: bool,
    /// The share of Δ commanded (1 = the full step); `None` when the arm held.
    pub step_fraction: Option<f64>,
    /// IK solves in the step.
    pub ik_attempts: u32,
    /// The IK met no goal and the arm was sent to the closest configuration it reached.
    #[serde(default)]
    pub closest_commanded: bool,
    /// The planner's target gate turned the step's sighting away (it did not fit the
    /// predicted target position, or its reprojection error was too large).
    #[serde(default)]
    pub target_rejected: bool,
}

/// A controller's answer to one observation.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlOutput {
    pub command: ArmCommand,
    pub report: StepReport,
    pub timings: StepTimings,
    pub diagnostics: StepDiagnostics,
}

impl ControlOutput {
    /// Hold the arm where it is, running no IK.
    pub fn hold() -> Self {
        ControlOutput {
            command: ArmCommand::Hold,
            report: StepReport {
                ik: IkOutcomeKind::NotRun,
                terms: None,
            },
            timings: StepTimings::default(),
            diagnostics: StepDiagnostics::default(),
        }
    }
}

/// Drives the arm of one test, one step at a time.
pub trait Controller {
    fn step(&mut self, observation: &Observation) -> Result<ControlOutput, ControllerError>;

    /// The planner's own record of the last step, for a controller that is the planner
    /// (what its status message is made of); `None` for any other.
    fn last_step(&self) -> Option<&sightline_planner::StepOutput> {
        None
    }
}

/// One test of the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TestSpec {
    pub case: Case,
    pub configuration: UConfiguration,
    pub seed: u64,
}

/// Errors making a controller.
#[derive(Debug, thiserror::Error)]
#[error("cannot make a controller for {case} / {configuration:?} / seed {seed}: {message}")]
pub struct ControllerError {
    pub case: Case,
    pub configuration: UConfiguration,
    pub seed: u64,
    pub message: String,
}

/// Makes a fresh controller for each test; shared by the worker threads.
pub trait ControllerFactory: Sync {
    /// A short name for reports ("planner", "hold", ...).
    fn name(&self) -> &str;

    /// A controller for `spec`, given the test's simulation at t = 0 (its robot model and
    /// scenario).
    fn make(
        &self,
        spec: &TestSpec,
        sim: &Simulation,
    ) -> Result<Box<dyn Controller>, ControllerError>;
}

/// Holds the arm still every step and runs no IK: the simulator's own cost and a floor for
/// every metric.
#[derive(Debug, Clone, Copy, Default)]
pub struct HoldStill;

impl Controller for HoldStill {
    fn step(&mut self, _observation: &Observation) -> Result<ControlOutput, ControllerError> {
        Ok(ControlOutput::hold())
    }
}

/// Sweeps each joint sinusoidally around its start (amplitude `amplitude_rad`, period
/// `period_s`, phase shifted per joint): a scripted motion that moves the arm and its
/// camera through the scene.
#[derive(Debug, Clone)]
pub struct ScriptedSweep {
    pub start: Vec<f64>,
    pub amplitude_rad: f64,
    pub period_s: f64,
}

impl Controller for ScriptedSweep {
    fn step(&mut self, observation: &Observation) -> Result<ControlOutput, ControllerError> {
        let t = observation.stamp_ns as f64 * 1e-9;
        let positions = self
            .start
            .iter()
            .enumerate()
            .map(|(i, q)| {
                let phase = std::f64::consts::TAU * (t / self.period_s + i as f64 / 7.0);
                q + self.amplitude_rad * phase.sin()
            })
            .collect();
        Ok(ControlOutput {
            command: ArmCommand::Move {
                positions,
                velocities: None,
            },
            report: StepReport {
                ik: IkOutcomeKind::NotRun,
                terms: None,
            },
            timings: StepTimings::default(),
            diagnostics: StepDiagnostics::default(),
        })
    }
}

/// Factory for [`HoldStill`].
#[derive(Debug, Clone, Copy, Default)]
pub struct HoldStillFactory;

impl ControllerFactory for HoldStillFactory {
    fn name(&self) -> &str {
        "hold"
    }

    fn make(
        &self,
        _spec: &TestSpec,
        _sim: &Simulation,
    ) -> Result<Box<dyn Controller>, ControllerError> {
        Ok(Box::new(HoldStill))
    }
}

/// Factory for [`ScriptedSweep`] from each test's initial joints.
#[derive(Debug, Clone, Copy)]
pub struct ScriptedSweepFactory {
    pub amplitude_rad: f64,
    pub period_s: f64,
}

impl Default for ScriptedSweepFactory {
    fn default() -> Self {
        ScriptedSweepFactory {
            amplitude_rad: 0.3,
            period_s: 4.0,
        }
    }
}

impl ControllerFactory for ScriptedSweepFactory {
    fn name(&self) -> &str {
        "scripted"
    }

    fn make(
        &self,
        _spec: &TestSpec,
        sim: &Simulation,
    ) -> Result<Box<dyn Controller>, ControllerError> {
        Ok(Box::new(ScriptedSweep {
            start: sim.joint_positions().to_vec(),
            amplitude_rad: self.amplitude_rad,
            period_s: self.period_s,
        }))
    }
}
