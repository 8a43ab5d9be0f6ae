//! The IK solvers' parameters, with documented defaults; unknown keys are rejected.

use serde::{Deserialize, Serialize};

use crate::IkError;

/// The step IK (one control step: from the current joints to the optimised camera pose).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StepIkConfig {
    /// A result is accepted within this distance of the goal position, metres. Default 0.01.
    pub position_tolerance_m: f64,
    /// ... and within this angle of the goal orientation, radians. Default 0.05.
    pub rotation_tolerance_rad: f64,
    /// Iterating stops early once this close in position, metres. Default 1e-4.
    pub converged_position_m: f64,
    /// ... and in rotation, radians. Default 1e-3.
    pub converged_rotation_rad: f64,
    /// Most iterations (each: FK, Jacobians, clearances, one QP). Default 12.
    pub max_iterations: usize,
    /// Share of each joint's velocity limit one step may use (≤ 1). Default 1.
    pub velocity_scale: f64,
    /// Every movable capsule keeps at least this (lower-bounded) distance from the field,
    /// metres. Default 0.02.
    pub environment_margin_m: f64,
    /// Every self-collision capsule pair keeps at least this distance, metres. Default 0.01.
    pub self_margin_m: f64,
    /// A capsule or pair within this distance beyond its margin enters the QP as a
    /// linearised constraint, metres. Default 0.1.
    pub activation_distance_m: f64,
    /// Spacing of the points a capsule is sampled at against the field, metres. Default 0.04.
    pub capsule_sample_spacing_m: f64,
    /// Task-space weight of rotation relative to position, metres per radian: rotation
    /// errors are scaled by it. Default 0.2 (the ratio of the two tolerances).
    pub rotation_weight_m_per_rad: f64,
    /// Smallest damping λ² of the least-squares step. Default 1e-6.
    pub min_damping: f64,
    /// Damping grows as `min_damping + error_damping · ½|e|²` (Sugihara's
    /// Levenberg–Marquardt rule), so a far or singular goal gives short, stable steps.
    /// Default 1.0 (per m²).
    pub error_damping: f64,
    /// Weight pulling towards the current joints (the smallest change; continuity). Small
    /// against the task's curvature (≈ 1 for position, ≈ 0.04 for weighted rotation), so
    /// it biases the pose by well under a millimetre and acts mainly in the null space.
    /// Default 1e-5.
    pub continuity_weight: f64,
    /// Weight pushing a joint out of the band near its position limit (towards the band's
    /// inner edge). Default 5e-6: against `continuity_weight` a joint leaves a third of the
    /// way per step.
    pub limit_avoidance_weight: f64,
    /// The band near each limit, as a share of the joint's range. Default 0.1.
    pub limit_band_fraction: f64,
    /// Weight of the gradient of log-manipulability (log √det(J Jᵀ), rotation rows scaled
    /// by `rotation_weight_m_per_rad`), a push away from singularities through the
    /// redundancy. Default 5e-8 (a few milliradians per step against
    /// `continuity_weight`); 0 switches it off.
    pub singularity_avoidance_weight: f64,
    /// Coordinate sweeps of the QP solver. Default 60.
    pub qp_max_sweeps: usize,
}

impl Default for StepIkConfig {
    fn default() -> Self {
        Self {
            position_tolerance_m: 0.01,
            rotation_tolerance_rad: 0.05,
            converged_position_m: 1e-4,
            converged_rotation_rad: 1e-3,
            max_iterations: 12,
            velocity_scale: 1.0,
            environment_margin_m: 0.02,
            self_margin_m: 0.01,
            activation_distance_m: 0.1,
            capsule_sample_spacing_m: 0.04,
            rotation_weight_m_per_rad: 0.2,
            min_damping: 1e-6,
            error_damping: 1.0,
            continuity_weight: 1e-5,
            limit_avoidance_weight: 5e-6,
            limit_band_fraction: 0.1,
            singularity_avoidance_weight: 5e-8,
            qp_max_sweeps: 60,
        }
    }
}

/// The random-restart solver (arbitrary poses: the reachability builder, `sightline robot ik`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RestartIkConfig {
    /// Success within this distance of the goal position, metres. Default 1e-5 (TRAC-IK's ε).
    pub position_tolerance_m: f64,
    /// ... and this angle, radians. Default 1e-5.
    pub rotation_tolerance_rad: f64,
    /// Iterations of one attempt before a restart. Default 60.
    pub max_iterations_per_attempt: usize,
    /// An attempt is abandoned when its error has not halved within this many iterations.
    /// Default 8.
    pub stall_iterations: usize,
    /// Most attempts (the first from the caller's seed, the rest from random joints).
    /// Default 200.
    pub max_attempts: usize,
    /// Budget in the calling thread's CPU time, seconds, checked between attempts. Default
    /// 0.005 (TRAC-IK's default timeout). The result is deterministic for a seed whenever
    /// the budget is not what stopped the search.
    pub time_budget_s: f64,
    /// Reject solutions in self-collision (capsule pairs closer than `self_margin_m`).
    /// Default false (TRAC-IK's protocol checks none).
    pub check_self_collision: bool,
    /// Self-collision margin, metres. Default 0.0.
    pub self_margin_m: f64,
    /// With a field given: every movable capsule at least this far from it, metres.
    /// Default 0.0.
    pub environment_margin_m: f64,
    /// Spacing of capsule samples against a field, metres. Default 0.04.
    pub capsule_sample_spacing_m: f64,
    /// As in [`StepIkConfig`]. Default 0.2.
    pub rotation_weight_m_per_rad: f64,
    /// Smallest damping λ². Default 1e-9.
    pub min_damping: f64,
    /// Damping per ½|e|². Default 0.5.
    pub error_damping: f64,
}

impl Default for RestartIkConfig {
    fn default() -> Self {
        Self {
            position_tolerance_m: 1e-5,
            rotation_tolerance_rad: 1e-5,
            max_iterations_per_attempt: 60,
            stall_iterations: 8,
            max_attempts: 200,
            time_budget_s: 0.005,
            check_self_collision: false,
            self_margin_m: 0.0,
            environment_margin_m: 0.0,
            capsule_sample_spacing_m: 0.04,
            rotation_weight_m_per_rad: 0.2,
            min_damping: 1e-9,
            error_damping: 0.5,
        }
    }
}

fn at_least_one(field: &'static str, count: usize) -> Result<(), IkError> {
    check(field, count as f64, count > 0)
}

fn positive(field: &'static str, value: f64) -> Result<(), IkError> {
    check(field, value, value > 0.0)
}

fn check(field: &'static str, value: f64, ok: bool) -> Result<(), IkError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(IkError::InvalidConfig {
            field,
            reason: format!("got {value}"),
        })
    }
}

/// The settings both solvers share.
fn check_shared(
    capsule_sample_spacing_m: f64,
    rotation_weight_m_per_rad: f64,
    min_damping: f64,
    error_damping: f64,
) -> Result<(), IkError> {
    positive("capsule_sample_spacing_m", capsule_sample_spacing_m)?;
    positive("rotation_weight_m_per_rad", rotation_weight_m_per_rad)?;
    positive("min_damping", min_damping)?;
    check("error_damping", error_damping, error_damping >= 0.0)
}

impl StepIkConfig {
    pub fn validate(&self) -> Result<(), IkError> {
        positive("position_tolerance_m", self.position_tolerance_m)?;
        positive("rotation_tolerance_rad", self.rotation_tolerance_rad)?;
        positive("converged_position_m", self.converged_position_m)?;
        positive("converged_rotation_rad", self.converged_rotation_rad)?;
        at_least_one("max_iterations", self.max_iterations)?;
        check(
            "velocity_scale",
            self.velocity_scale,
            self.velocity_scale > 0.0 && self.velocity_scale <= 1.0,
        )?;
        check("environment_margin_m", self.environment_margin_m, true)?;
        check("self_margin_m", self.self_margin_m, true)?;
        check(
            "activation_distance_m",
            self.activation_distance_m,
            self.activation_distance_m >= 0.0,
        )?;
        check_shared(
            self.capsule_sample_spacing_m,
            self.rotation_weight_m_per_rad,
            self.min_damping,
            self.error_damping,
        )?;
        check(
            "continuity_weight",
            self.continuity_weight,
            self.continuity_weight >= 0.0,
        )?;
        check(
            "limit_avoidance_weight",
            self.limit_avoidance_weight,
            self.limit_avoidance_weight >= 0.0,
        )?;
        check(
            "limit_band_fraction",
            self.limit_band_fraction,
            (0.0..0.5).contains(&self.limit_band_fraction),
        )?;
        check(
            "singularity_avoidance_weight",
            self.singularity_avoidance_weight,
            self.singularity_avoidance_weight >= 0.0,
        )?;
        at_least_one("qp_max_sweeps", self.qp_max_sweeps)?;
        Ok(())
    }
}

impl RestartIkConfig {
    pub fn validate(&self) -> Result<(), IkError> {
        positive("position_tolerance_m", self.position_tolerance_m)?;
        positive("rotation_tolerance_rad", self.rotation_tolerance_rad)?;
        at_least_one(
            "max_iterations_per_attempt",
            self.max_iterations_per_attempt,
        )?;
        at_least_one("stall_iterations", self.stall_iterations)?;
        at_least_one("max_attempts", self.max_attempts)?;
        positive("time_budget_s", self.time_budget_s)?;
        check("self_margin_m", self.self_margin_m, true)?;
        check("environment_margin_m", self.environment_margin_m, true)?;
        check_shared(
            self.capsule_sample_spacing_m,
            self.rotation_weight_m_per_rad,
            self.min_damping,
            self.error_damping,
        )?;
        Ok(())
    }
}
