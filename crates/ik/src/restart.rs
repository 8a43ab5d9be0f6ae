//! The random-restart IK: reach an arbitrary pose from anywhere, within a time budget.
//!
//! Each attempt runs damped least squares (Levenberg–Marquardt with Sugihara's
//! error-dependent damping, position limits enforced by clamping) from a start
//! configuration; an attempt that stops halving its error for a few iterations is dropped
//! and the next starts from uniformly random joints. The first attempt starts from the
//! caller's seed configuration; the random starts come from a ChaCha8 generator seeded
//! with the caller's `seed`, so for a given seed the answer is the same on every run and
//! every thread unless the time budget cut the search short (reported). The budget is
//! the calling thread's CPU time, so waiting for a core on a busy machine (or beside the
//! reachability builder's other threads) does not eat it.

use cpu_time::ThreadTime;
use nalgebra::{Isometry3, Matrix6, Point3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sightline_robot::{Capsule, DistanceField, RobotModel};

use crate::IkError;
use crate::arm::{ArmGeometry, environment_clearances, self_clearances};
use crate::config::RestartIkConfig;
use crate::kin::{check_inputs, pose_error, weight_rotation_rows, weighted_error};

/// The random-restart solver's answer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RestartOutput {
    /// The solution, or `None` when no attempt met the tolerances (and collision checks).
    pub q: Option<Vec<f64>>,
    /// Attempts started (1 = solved from the seed configuration).
    pub attempts: usize,
    /// Iterations over all attempts.
    pub iterations: usize,
    /// Errors of the solution, or of the closest configuration seen when unsolved.
    pub position_error_m: f64,
    pub rotation_error_rad: f64,
    /// Whether the time budget (rather than success or the attempt limit) ended the search.
    pub stopped_by_budget: bool,
}

/// The random-restart IK for one robot model. Holds no state between calls; `Sync`, so one
/// solver serves many threads.
#[derive(Debug, Clone)]
pub struct RestartIk {
    model: RobotModel,
    config: RestartIkConfig,
    geometry: ArmGeometry,
}

impl RestartIk {
    pub fn new(model: RobotModel, config: RestartIkConfig) -> Result<Self, IkError> {
        config.validate()?;
        let geometry = ArmGeometry::new(&model, config.capsule_sample_spacing_m);
        Ok(Self {
            model,
            config,
            geometry,
        })
    }

    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    pub fn config(&self) -> &RestartIkConfig {
        &self.config
    }

    /// Uniformly random joints inside the position limits (continuous joints in [−π, π]).
    pub fn random_configuration(&self, rng: &mut impl Rng) -> Vec<f64> {
        self.model
            .joint_limits()
            .iter()
            .map(|l| {
                let (lo, hi) = if l.lower.is_finite() && l.upper.is_finite() {
                    (l.lower, l.upper)
                } else {
                    (-std::f64::consts::PI, std::f64::consts::PI)
                };
                if hi > lo {
                    rng.random_range(lo..=hi)
                } else {
                    lo
                }
            })
            .collect()
    }

    /// Solves for joints that put the tip at `world_from_tip_goal` (world frame of the
    /// model's `world_from_base`), starting from `q_seed`. With `field`, solutions must
    /// also keep every movable capsule `environment_margin_m` clear of it.
    pub fn solve(
        &self,
        world_from_tip_goal: &Isometry3<f64>,
        q_seed: &[f64],
        seed: u64,
        field: Option<&dyn DistanceField>,
    ) -> Result<RestartOutput, IkError> {
        let n = self.model.dof();
        check_inputs(
            n,
            q_seed,
            "q_seed",
            world_from_tip_goal,
            "world_from_tip_goal",
        )?;
        let c = &self.config;
        let started = ThreadTime::now();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let limits = self.model.joint_limits();
        let tip = self.model.tip_index();
        let world_from_base = *self.model.world_from_base();
        let mut poses = vec![Isometry3::identity(); self.model.num_links()];
        let mut jacobian = self.model.new_jacobian();
        let mut posed = vec![
            Capsule {
                a: Point3::origin(),
                b: Point3::origin(),
                radius_m: 0.0,
            };
            self.model.num_capsules()
        ];
        let mut clearances = Vec::new();
        let mut pairs = Vec::new();

        let mut q = q_seed.to_vec();
        self.model.clamp_to_limits(&mut q);
        let mut iterations = 0;
        let mut closest = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut attempts = 0;
        let mut stopped_by_budget = false;
        while attempts < c.max_attempts {
            if attempts > 0 {
                if started.elapsed().as_secs_f64() > c.time_budget_s {
                    stopped_by_budget = true;
                    break;
                }
                q = self.random_configuration(&mut rng);
            }
            attempts += 1;
            let mut reference = f64::INFINITY;
            let mut since_halved = 0;
            for _ in 0..c.max_iterations_per_attempt {
                self.model.fk_all_from(&q, &world_from_base, &mut poses)?;
                let (ep, er) = pose_error(&poses[tip], world_from_tip_goal);
                let (pe, re) = (ep.norm(), er.norm());
                let error = weighted_error(&ep, &er, c.rotation_weight_m_per_rad);
                let magnitude = error.norm();
                if magnitude < closest.0 {
                    closest = (magnitude, pe, re);
                }
                if pe <= c.position_tolerance_m && re <= c.rotation_tolerance_rad {
                    if self.collision_free(
                        &poses,
                        &mut posed,
                        field,
                        &mut clearances,
                        &mut pairs,
                    )? {
                        return Ok(RestartOutput {
                            q: Some(q),
                            attempts,
                            iterations,
                            position_error_m: pe,
                            rotation_error_rad: re,
                            stopped_by_budget: false,
                        });
                    }
                    break;
                }
                if magnitude < 0.5 * reference {
                    reference = magnitude;
                    since_halved = 0;
                } else {
                    since_halved += 1;
                    if since_halved > c.stall_iterations {
                        break;
                    }
                }
                iterations += 1;
                self.model.jacobian_from_poses(&poses, tip, &mut jacobian)?;
                weight_rotation_rows(&mut jacobian, c.rotation_weight_m_per_rad);
                let damping = c.min_damping + c.error_damping * 0.5 * magnitude * magnitude;
                // Joints on a limit that the step pushes further out are locked (their
                // columns dropped) and the step recomputed, so the free joints make up for
                // them instead of the clamp silently eating the step.
                let mut step = None;
                for _ in 0..3 {
                    let mut a: Matrix6<f64> = &jacobian * jacobian.transpose();
                    for i in 0..6 {
                        a[(i, i)] += damping;
                    }
                    let Some(cholesky) = a.cholesky() else {
                        break;
                    };
                    let candidate = jacobian.transpose() * cholesky.solve(&error);
                    let mut locked_more = false;
                    for i in 0..n {
                        let pushing_out = (q[i] <= limits[i].lower && candidate[i] < 0.0)
                            || (q[i] >= limits[i].upper && candidate[i] > 0.0);
                        if pushing_out && jacobian.column(i).iter().any(|v| *v != 0.0) {
                            jacobian.column_mut(i).fill(0.0);
                            locked_more = true;
                        }
                    }
                    step = Some(candidate);
                    if !locked_more {
                        break;
                    }
                }
                let Some(step) = step else {
                    break;
                };
                for i in 0..n {
                    q[i] = (q[i] + step[i]).clamp(limits[i].lower, limits[i].upper);
                }
            }
        }
        Ok(RestartOutput {
            q: None,
            attempts,
            iterations,
            position_error_m: closest.1,
            rotation_error_rad: closest.2,
            stopped_by_budget,
        })
    }

    fn collision_free(
        &self,
        poses: &[Isometry3<f64>],
        posed: &mut [Capsule],
        field: Option<&dyn DistanceField>,
        clearances: &mut Vec<crate::arm::CapsuleClearance>,
        pairs: &mut Vec<crate::arm::PairClearance>,
    ) -> Result<bool, IkError> {
        let c = &self.config;
        if !c.check_self_collision && field.is_none() {
            return Ok(true);
        }
        self.model.pose_capsules(poses, posed)?;
        if c.check_self_collision
            && self_clearances(&self.model, posed, f64::NEG_INFINITY, pairs) < c.self_margin_m
        {
            return Ok(false);
        }
        if let Some(field) = field {
            environment_clearances(&self.geometry, posed, field, clearances);
            if clearances
                .iter()
                .any(|k| k.distance_m < c.environment_margin_m)
            {
                return Ok(false);
            }
        }
        Ok(true)
    }
}
