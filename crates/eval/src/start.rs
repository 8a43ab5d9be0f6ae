//! The scenario's start configuration: the arm's redundancy resolved for manipulability.
//!
//! The paper fixes where the camera starts (1 m from the target, looking at it) but not the
//! joints. A 7-joint arm reaches that camera pose along a one-parameter self-motion, and
//! where on it the arm starts decides how far each joint is from its limits and from a
//! singularity, and so how much of Table III's per-step box (±0.05 m, ±0.2 rad in 50 ms)
//! the joints can deliver within their velocity limits. This module finds, once, the
//! configuration on that self-motion that maximises
//!
//! ```text
//! score(q) = ½ log det(J_s J_sᵀ) + κ Σ_i log(1 − s_i²)
//! J_s = W · J(q) · diag(v_max)     s_i = (q_i − mid_i) / half-range_i
//! ```
//!
//! - the first term is the log of Yoshikawa's manipulability of the *velocity-scaled*
//!   Jacobian, with the rotation rows weighted by `rotation_weight_m_per_rad` (the step
//!   IK's own task weighting, 0.2 m/rad): the log-volume of the camera motions the joints
//!   can make in one step at their velocity limits. It goes to −∞ at a singularity.
//! - the second is a joint-limit barrier (−∞ at a limit), weighted by κ
//!   (`limit_weight`, default 0.1), so that a joint is not parked at a limit to buy a
//!   little volume.
//!
//! Procedure ([`find_start_configuration`]), deterministic: IK to the camera pose from
//! `seeds` random joint vectors (one damped-least-squares attempt each, seeded ChaCha8),
//! keeping the solutions free of self-collision; from each, projected gradient ascent of
//! the score along the self-motion (the gradient projected into the Jacobian's null space,
//! then back onto the pose by Gauss–Newton), with a halving step until the score stops
//! rising; the best local maximum wins. `cargo run --release -p sightline-eval --example
//! start_configuration` prints it; `scenarios/paper.toml` holds the result, and
//! `crates/eval/tests/start_configuration.rs` checks it.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6, Matrix6xX, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sightline_ik::kin::pose_error;
use sightline_ik::{IkError, RestartIk, RestartIkConfig};
use sightline_robot::{Capsule, RobotModel};

/// The search's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct StartSearch {
    /// Random IK seeds. Default 64.
    pub seeds: usize,
    /// Seed of the random joint vectors. Default 0.
    pub seed: u64,
    /// Rotation rows' weight in the manipulability, metres per radian. Default 0.2 (the
    /// step IK's `rotation_weight_m_per_rad`).
    pub rotation_weight_m_per_rad: f64,
    /// κ, the joint-limit barrier's weight. Default 0.1.
    pub limit_weight: f64,
    /// Smallest self-collision pair distance a start may have, metres. Default 0.02 (twice
    /// the step IK's self margin; the iiwa's capsules of links 4 and 6 are never farther
    /// than 0.0455 m apart around the wrist).
    pub self_margin_m: f64,
    /// Most ascent iterations per seed. Default 400.
    pub max_iterations: usize,
}

impl Default for StartSearch {
    fn default() -> Self {
        Self {
            seeds: 64,
            seed: 0,
            rotation_weight_m_per_rad: 0.2,
            limit_weight: 0.1,
            self_margin_m: 0.02,
            max_iterations: 400,
        }
    }
}

/// A configuration's score and its parts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StartScore {
    /// The total, ½ log det(J_s J_sᵀ) + κ Σ log(1 − s²).
    pub score: f64,
    /// ½ log det(J_s J_sᵀ).
    pub log_manipulability: f64,
    /// The smallest distance of a joint from either limit, as a share of its range.
    pub min_limit_margin: f64,
    /// The smallest self-collision pair distance, metres.
    pub self_distance_m: f64,
    /// The smallest singular value of J_s (m/s or weighted rad/s at full joint speed).
    pub min_singular_value: f64,
}

/// The search's answer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StartConfiguration {
    pub q: Vec<f64>,
    pub score: StartScore,
    /// The local maxima found (one per seed that converged), best first, for the record.
    pub local_maxima: Vec<(Vec<f64>, f64)>,
}

/// The score of `q` (see the module documentation); `None` where it is undefined (at a
/// singularity or a joint limit).
pub fn start_score(
    model: &RobotModel,
    q: &[f64],
    search: &StartSearch,
) -> Result<Option<StartScore>, IkError> {
    let mut poses = vec![Isometry3::identity(); model.num_links()];
    let mut jacobian = model.new_jacobian();
    let Some((log_m, sigma)) = log_manipulability(model, q, search, &mut poses, &mut jacobian)?
    else {
        return Ok(None);
    };
    let Some((barrier, margin)) = barrier(model, q) else {
        return Ok(None);
    };
    let mut posed = vec![
        Capsule {
            a: nalgebra::Point3::origin(),
            b: nalgebra::Point3::origin(),
            radius_m: 0.0,
        };
        model.num_capsules()
    ];
    model.fk_all_in_world(q, &mut poses)?;
    model.pose_capsules(&poses, &mut posed)?;
    let self_distance_m = model
        .min_self_distance(&posed)
        .map_or(f64::INFINITY, |p| p.distance_m);
    Ok(Some(StartScore {
        score: log_m + search.limit_weight * barrier,
        log_manipulability: log_m,
        min_limit_margin: margin,
        self_distance_m,
        min_singular_value: sigma,
    }))
}

/// ½ log det(J_s J_sᵀ) and J_s's smallest singular value.
fn log_manipulability(
    model: &RobotModel,
    q: &[f64],
    search: &StartSearch,
    poses: &mut [Isometry3<f64>],
    jacobian: &mut Matrix6xX<f64>,
) -> Result<Option<(f64, f64)>, IkError> {
    model.fk_all_in_world(q, poses)?;
    model.jacobian_from_poses(poses, model.tip_index(), jacobian)?;
    let limits = model.joint_limits();
    let mut scaled = jacobian.clone();
    for (j, mut column) in scaled.column_iter_mut().enumerate() {
        column *= limits[j].velocity;
        for r in 3..6 {
            column[r] *= search.rotation_weight_m_per_rad;
        }
    }
    let a: Matrix6<f64> = &scaled * scaled.transpose();
    let eigen = a.symmetric_eigen();
    let smallest = eigen.eigenvalues.min();
    if smallest.is_nan() || smallest <= 1e-12 {
        return Ok(None);
    }
    let log_det: f64 = eigen.eigenvalues.iter().map(|l| l.ln()).sum();
    Ok(Some((0.5 * log_det, smallest.sqrt())))
}

/// Σ log(1 − s_i²) and the smallest limit margin as a share of the range.
fn barrier(model: &RobotModel, q: &[f64]) -> Option<(f64, f64)> {
    let mut sum = 0.0;
    let mut margin = f64::INFINITY;
    for (l, &v) in model.joint_limits().iter().zip(q) {
        let range = l.upper - l.lower;
        if !range.is_finite() {
            continue;
        }
        let mid = 0.5 * (l.upper + l.lower);
        let s = (v - mid) / (0.5 * range);
        if s.abs() >= 1.0 {
            return None;
        }
        sum += (1.0 - s * s).ln();
        margin = margin.min((v - l.lower).min(l.upper - v) / range);
    }
    Some((sum, margin))
}

fn total(model: &RobotModel, q: &[f64], search: &StartSearch) -> Result<Option<f64>, IkError> {
    let mut poses = vec![Isometry3::identity(); model.num_links()];
    let mut jacobian = model.new_jacobian();
    let Some((log_m, _)) = log_manipulability(model, q, search, &mut poses, &mut jacobian)? else {
        return Ok(None);
    };
    Ok(barrier(model, q).map(|(b, _)| log_m + search.limit_weight * b))
}

/// Gauss–Newton back onto `goal` from `q`; the pose error afterwards (metres + radians).
fn project_onto_pose(
    model: &RobotModel,
    q: &mut [f64],
    goal: &Isometry3<f64>,
) -> Result<f64, IkError> {
    let n = model.dof();
    let mut poses = vec![Isometry3::identity(); model.num_links()];
    let mut jacobian = model.new_jacobian();
    let mut error_norm = f64::INFINITY;
    for _ in 0..8 {
        model.fk_all_in_world(q, &mut poses)?;
        let (ep, er) = pose_error(&poses[model.tip_index()], goal);
        error_norm = ep.norm() + er.norm();
        if error_norm < 1e-12 {
            break;
        }
        model.jacobian_from_poses(&poses, model.tip_index(), &mut jacobian)?;
        let e = Vector6::new(ep.x, ep.y, ep.z, er.x, er.y, er.z);
        let a: Matrix6<f64> = &jacobian * jacobian.transpose();
        let Some(cholesky) = a.cholesky() else {
            break;
        };
        let step = jacobian.transpose() * cholesky.solve(&e);
        for i in 0..n {
            q[i] += step[i];
        }
    }
    Ok(error_norm)
}

/// The score's gradient by central differences, projected into J's null space.
fn null_space_gradient(
    model: &RobotModel,
    q: &[f64],
    search: &StartSearch,
) -> Result<Option<DVector<f64>>, IkError> {
    let n = model.dof();
    let h = 1e-6;
    let mut gradient = DVector::zeros(n);
    for i in 0..n {
        let mut plus = q.to_vec();
        plus[i] += h;
        let mut minus = q.to_vec();
        minus[i] -= h;
        let (Some(a), Some(b)) = (total(model, &plus, search)?, total(model, &minus, search)?)
        else {
            return Ok(None);
        };
        gradient[i] = (a - b) / (2.0 * h);
    }
    let mut poses_world = vec![Isometry3::identity(); model.num_links()];
    model.fk_all_in_world(q, &mut poses_world)?;
    let mut jacobian = model.new_jacobian();
    model.jacobian_from_poses(&poses_world, model.tip_index(), &mut jacobian)?;
    let j = DMatrix::from_fn(6, n, |r, c| jacobian[(r, c)]);
    let jjt = &j * j.transpose();
    let Some(inverse) = jjt.try_inverse() else {
        return Ok(None);
    };
    let projector = DMatrix::identity(n, n) - j.transpose() * inverse * &j;
    Ok(Some(projector * gradient))
}

/// Projected gradient ascent of the score along the self-motion from `q`.
fn ascend(
    model: &RobotModel,
    mut q: Vec<f64>,
    goal: &Isometry3<f64>,
    search: &StartSearch,
) -> Result<Option<(Vec<f64>, f64)>, IkError> {
    let Some(mut value) = total(model, &q, search)? else {
        return Ok(None);
    };
    let mut alpha = 0.1;
    for _ in 0..search.max_iterations {
        let Some(direction) = null_space_gradient(model, &q, search)? else {
            return Ok(None);
        };
        let norm = direction.norm();
        if norm < 1e-10 {
            break;
        }
        let mut accepted = false;
        while alpha > 1e-7 {
            let mut next: Vec<f64> = q
                .iter()
                .zip(direction.iter())
                .map(|(v, d)| v + alpha * d / norm)
                .collect();
            let error = project_onto_pose(model, &mut next, goal)?;
            if error < 1e-9
                && let Some(next_value) = total(model, &next, search)?
                && next_value > value
            {
                q = next;
                value = next_value;
                alpha = (alpha * 1.5).min(0.2);
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    Ok(Some((q, value)))
}

/// Finds the start configuration for the camera pose `world_from_camera` (see the module
/// documentation). `None` when no seed reached the pose free of self-collision.
pub fn find_start_configuration(
    model: &RobotModel,
    world_from_camera: &Isometry3<f64>,
    search: &StartSearch,
) -> Result<Option<StartConfiguration>, IkError> {
    let ik = RestartIk::new(
        model.clone(),
        RestartIkConfig {
            position_tolerance_m: 1e-10,
            rotation_tolerance_rad: 1e-10,
            max_iterations_per_attempt: 200,
            stall_iterations: 30,
            max_attempts: 1,
            time_budget_s: 10.0,
            check_self_collision: true,
            self_margin_m: 0.0,
            ..RestartIkConfig::default()
        },
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(search.seed);
    let mut maxima: Vec<(Vec<f64>, f64)> = Vec::new();
    for k in 0..search.seeds {
        let seed_q = ik.random_configuration(&mut rng);
        let solved = ik.solve(world_from_camera, &seed_q, search.seed + k as u64, None)?;
        let Some(q) = solved.q else {
            continue;
        };
        let Some((q, value)) = ascend(model, q, world_from_camera, search)? else {
            continue;
        };
        let Some(score) = start_score(model, &q, search)? else {
            continue;
        };
        if score.self_distance_m < search.self_margin_m {
            continue;
        }
        maxima.push((q, value));
    }
    maxima.sort_by(|a, b| b.1.total_cmp(&a.1));
    let Some((q, _)) = maxima.first().cloned() else {
        return Ok(None);
    };
    let Some(score) = start_score(model, &q, search)? else {
        return Ok(None);
    };
    Ok(Some(StartConfiguration {
        q,
        score,
        local_maxima: maxima,
    }))
}

/// The score along the self-motion through `q`: `(signed arc step, score)` at `steps`
/// points each side, `step_rad` apart in joint space (for the test that `q` is a local
/// maximum).
pub fn score_along_self_motion(
    model: &RobotModel,
    q: &[f64],
    goal: &Isometry3<f64>,
    search: &StartSearch,
    step_rad: f64,
    steps: usize,
) -> Result<Vec<(f64, Option<f64>)>, IkError> {
    let n = model.dof();
    let mut out = Vec::new();
    for sign in [-1.0, 1.0] {
        let mut at = q.to_vec();
        let mut previous_direction: Option<DVector<f64>> = None;
        for k in 1..=steps {
            let poses = {
                let mut p = vec![Isometry3::identity(); model.num_links()];
                model.fk_all_in_world(&at, &mut p)?;
                p
            };
            let mut jacobian = model.new_jacobian();
            model.jacobian_from_poses(&poses, model.tip_index(), &mut jacobian)?;
            let j = DMatrix::from_fn(6, n, |r, c| jacobian[(r, c)]);
            let svd = (j.transpose() * &j).symmetric_eigen();
            let smallest = svd.eigenvalues.imin();
            let mut direction: DVector<f64> = svd.eigenvectors.column(smallest).into_owned();
            // Keep walking the same way along the self-motion.
            let reference = previous_direction.clone().unwrap_or_else(|| {
                // The first direction's sign: joint 1's null-space component positive.
                let mut d = DVector::zeros(n);
                d[0] = 1.0;
                d
            });
            if direction.dot(&reference) < 0.0 {
                direction = -direction;
            }
            for i in 0..n {
                at[i] += sign * step_rad * direction[i];
            }
            project_onto_pose(model, &mut at, goal)?;
            out.push((sign * step_rad * k as f64, total(model, &at, search)?));
            previous_direction = Some(direction);
        }
    }
    Ok(out)
}
