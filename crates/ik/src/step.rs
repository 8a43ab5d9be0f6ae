//! The step IK: from the current joints to the optimised camera pose within one control
//! step, collision-aware (the role RCIK plays in the paper).
//!
//! Each iteration linearises at the current iterate `q` and solves one small QP over the
//! joint change δ:
//!
//! ```text
//! min  ½|S(J δ − e)|² + ½(λ² + w_c)|δ|² + w_c (q − q₀)·δ + limit and singularity terms
//! s.t. lo ≤ q + δ ≤ hi                       lo/hi: position limits ∩ q₀ ± v_max·dt
//!      d_k + ∇d_k·δ ≥ margin                 each movable capsule near the field
//!      d_ij + ∇d_ij·δ ≥ self margin          each self-collision pair near contact
//! ```
//!
//! with `e` the pose error (rotation rows scaled by S), λ² Sugihara's error-dependent
//! damping (stable at and near singularities), `w_c` pulling towards the current joints
//! (the smallest change), a push out of the band near each position limit and a small
//! log-manipulability gradient through the redundancy. The next iterate is `q + δ`
//! clamped into the box, so the joint and velocity limits hold exactly whatever the QP
//! did. Every iterate is checked exactly (pose error, capsule clearances lower-bounded as
//! in [`crate::arm`], self distances); the best one within tolerance and clear of
//! collision is the answer. When none is, the arm holds: `q` is the current joints and
//! the outcome says why.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6xX, Point3};
use serde::{Deserialize, Serialize};
use sightline_robot::{Capsule, DistanceField, RobotModel};

use crate::arm::{
    ArmGeometry, CapsuleClearance, PairClearance, environment_clearances, point_direction_row,
    self_clearances,
};
use crate::config::StepIkConfig;
use crate::kin::{
    check_inputs, log_manipulability_gradient, pose_error, weight_rotation_rows, weighted_error,
};
use crate::{IkError, qp};

/// Which bound stopped a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitKind {
    /// The joint's position limit.
    Position,
    /// Its velocity limit times dt.
    Velocity,
}

/// What collided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionKind {
    /// A capsule (index into the model's capsules) against the distance field.
    Environment { capsule: usize },
    /// Two of the arm's own capsules.
    SelfCollision { capsules: [usize; 2] },
}

/// How a step IK ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case", tag = "outcome")]
pub enum IkOutcome {
    /// A configuration within tolerance of the goal, inside every limit, clear of
    /// collision.
    Ok,
    /// The goal lies outside the arm's workspace.
    Unreachable,
    /// Configurations near the goal collide (with the field or the arm itself), or the
    /// arm already does and cannot get clear.
    Collision(CollisionKind),
    /// A joint's position limit or its per-step velocity bound keeps the arm from the goal.
    JointLimit { joint: usize, kind: LimitKind },
    /// None of the above was found to block, but the iterations ran out.
    DidNotConverge,
}

impl IkOutcome {
    pub fn is_ok(&self) -> bool {
        matches!(self, IkOutcome::Ok)
    }

    /// The outcome without its detail.
    pub fn kind(&self) -> IkOutcomeKind {
        match self {
            IkOutcome::Ok => IkOutcomeKind::Ok,
            IkOutcome::Unreachable => IkOutcomeKind::Unreachable,
            IkOutcome::Collision(_) => IkOutcomeKind::Collision,
            IkOutcome::JointLimit { .. } => IkOutcomeKind::JointLimit,
            IkOutcome::DidNotConverge => IkOutcomeKind::DidNotConverge,
        }
    }
}

/// A control step's IK verdict without the detail: what the metrics count, the status
/// reports and the wire's `IkOutcome` carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum IkOutcomeKind {
    Ok,
    Unreachable,
    Collision,
    JointLimit,
    DidNotConverge,
    /// The step ran no IK (no target yet, or the planner held on purpose).
    NotRun,
}

impl IkOutcomeKind {
    /// True when the IK ran and found no acceptable configuration (the arm holds).
    pub fn is_failure(self) -> bool {
        !matches!(self, IkOutcomeKind::Ok | IkOutcomeKind::NotRun)
    }
}

/// The step IK's answer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IkOutput {
    /// The joints to command: the solution when `outcome` is `Ok`, else the current joints
    /// (the arm holds).
    pub q: Vec<f64>,
    pub outcome: IkOutcome,
    /// The configuration closest to the goal among those reached that are inside every
    /// limit and clear of collision (the solution when `Ok`; at worst the current joints
    /// when they are clear). A caller wanting partial progress on failure may command it.
    pub best_q: Vec<f64>,
    /// Its position and rotation errors from the goal.
    pub position_error_m: f64,
    pub rotation_error_rad: f64,
    /// Its smallest capsule–field clearance (a lower bound), metres.
    pub clearance_m: f64,
    /// Its smallest self-collision pair distance, metres.
    pub self_clearance_m: f64,
    pub iterations: usize,
}

/// The exact state of one iterate.
struct State {
    position_error_m: f64,
    rotation_error_rad: f64,
    clearance_m: f64,
    worst_capsule: usize,
    self_clearance_m: f64,
    worst_pair: [usize; 2],
}

/// A configuration kept as an answer: its score, joints and state.
type Candidate = Option<(f64, Vec<f64>, State)>;

/// Buffers reused across iterations of one solve.
struct Scratch {
    poses: Vec<Isometry3<f64>>,
    posed: Vec<Capsule>,
    jacobian: Matrix6xX<f64>,
    link_jacobian: Matrix6xX<f64>,
    environment: Vec<CapsuleClearance>,
    pairs: Vec<PairClearance>,
    manipulability: Vec<f64>,
}

/// The collision-aware step IK for one robot model (the tip is the model's tip link,
/// e.g. `camera_optical_frame`; poses are in the world frame of the model's
/// `world_from_base`). Holds no state between calls; `Sync`.
#[derive(Debug, Clone)]
pub struct StepIk {
    model: RobotModel,
    config: StepIkConfig,
    geometry: ArmGeometry,
    /// The first movable joint's origin, in the base frame, and an upper bound on the
    /// tip's distance from it.
    reach_origin_in_base: Point3<f64>,
    reach_bound_m: f64,
}

impl StepIk {
    pub fn new(model: RobotModel, config: StepIkConfig) -> Result<Self, IkError> {
        config.validate()?;
        let geometry = ArmGeometry::new(&model, config.capsule_sample_spacing_m);
        let (reach_origin_in_base, reach_bound_m) = reach_bound(&model)?;
        Ok(Self {
            model,
            config,
            geometry,
            reach_origin_in_base,
            reach_bound_m,
        })
    }

    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    pub fn config(&self) -> &StepIkConfig {
        &self.config
    }

    /// The arm's clearances at `q` as the IK judges them: the smallest capsule–field
    /// distance (a lower bound) and the smallest self-collision pair distance.
    pub fn clearances(&self, q: &[f64], field: &dyn DistanceField) -> Result<(f64, f64), IkError> {
        let mut scratch = self.scratch();
        let state = self.evaluate(q, &Isometry3::identity(), field, &mut scratch)?;
        Ok((state.clearance_m, state.self_clearance_m))
    }

    fn scratch(&self) -> Scratch {
        Scratch {
            poses: vec![Isometry3::identity(); self.model.num_links()],
            posed: vec![
                Capsule {
                    a: Point3::origin(),
                    b: Point3::origin(),
                    radius_m: 0.0,
                };
                self.model.num_capsules()
            ],
            jacobian: self.model.new_jacobian(),
            link_jacobian: self.model.new_jacobian(),
            environment: Vec::with_capacity(self.model.num_capsules()),
            pairs: Vec::new(),
            manipulability: vec![0.0; self.model.dof()],
        }
    }

    /// FK, pose error and exact clearances at `q` (fills the scratch buffers).
    fn evaluate(
        &self,
        q: &[f64],
        goal: &Isometry3<f64>,
        field: &dyn DistanceField,
        s: &mut Scratch,
    ) -> Result<State, IkError> {
        self.model.fk_all_in_world(q, &mut s.poses)?;
        self.model.pose_capsules(&s.poses, &mut s.posed)?;
        let (ep, er) = pose_error(&s.poses[self.model.tip_index()], goal);
        environment_clearances(&self.geometry, &s.posed, field, &mut s.environment);
        let within = self.config.self_margin_m + self.config.activation_distance_m;
        let self_clearance_m = self_clearances(&self.model, &s.posed, within, &mut s.pairs);
        let (mut clearance_m, mut worst_capsule) = (f64::INFINITY, 0);
        for c in &s.environment {
            if c.distance_m < clearance_m {
                clearance_m = c.distance_m;
                worst_capsule = c.capsule;
            }
        }
        let mut worst_pair = [0, 0];
        for p in &s.pairs {
            if p.distance_m <= self_clearance_m {
                worst_pair = p.capsules;
            }
        }
        Ok(State {
            position_error_m: ep.norm(),
            rotation_error_rad: er.norm(),
            clearance_m,
            worst_capsule,
            self_clearance_m,
            worst_pair,
        })
    }

    fn is_clear(&self, state: &State) -> bool {
        state.clearance_m >= self.config.environment_margin_m
            && state.self_clearance_m >= self.config.self_margin_m
    }

    fn within_tolerance(&self, state: &State) -> bool {
        state.position_error_m <= self.config.position_tolerance_m
            && state.rotation_error_rad <= self.config.rotation_tolerance_rad
    }

    fn converged(&self, state: &State) -> bool {
        state.position_error_m <= self.config.converged_position_m
            && state.rotation_error_rad <= self.config.converged_rotation_rad
    }

    /// Keeps `q` as the best candidate of each kind it qualifies for.
    fn record(&self, q: &[f64], state: &State, best: &mut Candidate, best_clear: &mut Candidate) {
        if !self.is_clear(state) {
            return;
        }
        let score = self.score(state);
        let better = |c: &Candidate| c.as_ref().is_none_or(|(b, _, _)| score < *b);
        if better(best_clear) {
            *best_clear = Some((score, q.to_vec(), clone_state(state)));
        }
        if self.within_tolerance(state) && better(best) {
            *best = Some((score, q.to_vec(), clone_state(state)));
        }
    }

    fn score(&self, state: &State) -> f64 {
        state.position_error_m / self.config.position_tolerance_m
            + state.rotation_error_rad / self.config.rotation_tolerance_rad
    }

    /// Solves for the joints that put the tip at `world_from_camera_goal` within one step
    /// of `dt_s` seconds from `q_current`. Deterministic; a plain function of its inputs.
    ///
    /// Errors only on malformed input (wrong joint count, non-finite values, dt ≤ 0); every
    /// kinematic failure is an [`IkOutcome`] with the arm holding at `q_current`.
    pub fn solve(
        &self,
        q_current: &[f64],
        world_from_camera_goal: &Isometry3<f64>,
        field: &dyn DistanceField,
        dt_s: f64,
    ) -> Result<IkOutput, IkError> {
        let n = self.model.dof();
        check_inputs(
            n,
            q_current,
            "q_current",
            world_from_camera_goal,
            "world_from_camera_goal",
        )?;
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(IkError::NonFinite {
                what: format!("dt_s = {dt_s}"),
            });
        }
        let c = &self.config;
        let limits = self.model.joint_limits();

        let mut scratch = self.scratch();
        let start = self.evaluate(q_current, world_from_camera_goal, field, &mut scratch)?;
        let hold =
            |outcome: IkOutcome, best_q: Vec<f64>, state: &State, iterations: usize| IkOutput {
                q: q_current.to_vec(),
                outcome,
                best_q,
                position_error_m: state.position_error_m,
                rotation_error_rad: state.rotation_error_rad,
                clearance_m: state.clearance_m,
                self_clearance_m: state.self_clearance_m,
                iterations,
            };

        // The box: position limits ∩ the velocity bound. A current value outside its limit
        // may stay where it is but not move further out.
        let mut lo = vec![0.0; n];
        let mut hi = vec![0.0; n];
        for i in 0..n {
            let step = limits[i].velocity * dt_s * c.velocity_scale;
            lo[i] = (q_current[i] - step).max(limits[i].lower.min(q_current[i]));
            hi[i] = (q_current[i] + step).min(limits[i].upper.max(q_current[i]));
        }

        // Outside the workspace: no configuration can do it.
        let world_from_base = self.model.world_from_base();
        let goal_in_base = world_from_base
            .inverse_transform_point(&Point3::from(world_from_camera_goal.translation.vector));
        if (goal_in_base - self.reach_origin_in_base).norm()
            > self.reach_bound_m + c.position_tolerance_m
        {
            return Ok(hold(IkOutcome::Unreachable, q_current.to_vec(), &start, 0));
        }

        let mut q = q_current.to_vec();
        let start_state = clone_state(&start);
        let mut state = start;
        // The closest iterate within tolerance and clear; the closest clear one.
        let mut best: Candidate = None;
        let mut best_clear: Candidate = None;
        let mut iterations = 0;
        let mut rows: Vec<DVector<f64>> = Vec::new();
        let mut bounds: Vec<f64> = Vec::new();
        let mut collision_row_active = false;
        // Iterations in a row that bettered the score by less than 1 %.
        let mut slow_iterations = 0;
        loop {
            self.record(&q, &state, &mut best, &mut best_clear);
            if self.within_tolerance(&state) && self.is_clear(&state) && self.converged(&state) {
                break;
            }
            if iterations >= c.max_iterations {
                break;
            }
            iterations += 1;

            // The linearised problem at q.
            let tip = self.model.tip_index();
            self.model
                .jacobian_from_poses(&scratch.poses, tip, &mut scratch.jacobian)?;
            let (ep, er) = pose_error(&scratch.poses[tip], world_from_camera_goal);
            let error = weighted_error(&ep, &er, c.rotation_weight_m_per_rad);
            let mut weighted = scratch.jacobian.clone();
            weight_rotation_rows(&mut weighted, c.rotation_weight_m_per_rad);
            let damping = c.min_damping + c.error_damping * 0.5 * error.norm_squared();
            let mut hessian =
                DMatrix::from_fn(n, n, |i, j| weighted.column(i).dot(&weighted.column(j)));
            let mut linear = DVector::from_fn(n, |i, _| -weighted.column(i).dot(&error));
            for i in 0..n {
                hessian[(i, i)] += damping + c.continuity_weight;
                linear[i] += c.continuity_weight * (q[i] - q_current[i]);
                // Out of the band near a limit, towards its inner edge.
                let range = limits[i].upper - limits[i].lower;
                if range.is_finite() && c.limit_avoidance_weight > 0.0 {
                    let band = c.limit_band_fraction * range;
                    let inner_low = limits[i].lower + band;
                    let inner_high = limits[i].upper - band;
                    let target = if q[i] < inner_low {
                        Some(inner_low)
                    } else if q[i] > inner_high {
                        Some(inner_high)
                    } else {
                        None
                    };
                    if let Some(target) = target {
                        hessian[(i, i)] += c.limit_avoidance_weight;
                        linear[i] += c.limit_avoidance_weight * (q[i] - target);
                    }
                }
            }
            if c.singularity_avoidance_weight > 0.0
                && log_manipulability_gradient(
                    &scratch.jacobian,
                    c.rotation_weight_m_per_rad,
                    &mut scratch.manipulability,
                )
            {
                for i in 0..n {
                    linear[i] -= c.singularity_avoidance_weight * scratch.manipulability[i];
                }
            }

            rows.clear();
            bounds.clear();
            for i in 0..n {
                let mut row = DVector::zeros(n);
                row[i] = 1.0;
                rows.push(row.clone());
                bounds.push(hi[i] - q[i]);
                rows.push(-row);
                bounds.push(q[i] - lo[i]);
            }
            collision_row_active = false;
            for clearance in &scratch.environment {
                let slack = clearance.distance_m - c.environment_margin_m;
                if slack >= c.activation_distance_m || clearance.gradient.norm_squared() < 1e-12 {
                    continue;
                }
                let link = self.geometry.link[clearance.capsule];
                self.model
                    .jacobian_from_poses(&scratch.poses, link, &mut scratch.link_jacobian)?;
                let row = point_direction_row(
                    &scratch.link_jacobian,
                    &scratch.poses[link],
                    &clearance.point_in_world,
                    &clearance.gradient,
                );
                rows.push(-DVector::from_vec(row));
                bounds.push(slack);
                collision_row_active |= slack < 1e-3;
            }
            for pair in &scratch.pairs {
                let slack = pair.distance_m - c.self_margin_m;
                let normal = pair.point_a_in_world - pair.point_b_in_world;
                let length = normal.norm();
                if slack >= c.activation_distance_m || length < 1e-9 {
                    continue;
                }
                let normal = normal / length;
                let [ca, cb] = pair.capsules;
                let (la, lb) = (self.geometry.link[ca], self.geometry.link[cb]);
                self.model
                    .jacobian_from_poses(&scratch.poses, la, &mut scratch.link_jacobian)?;
                let row_a = point_direction_row(
                    &scratch.link_jacobian,
                    &scratch.poses[la],
                    &pair.point_a_in_world,
                    &normal,
                );
                self.model
                    .jacobian_from_poses(&scratch.poses, lb, &mut scratch.link_jacobian)?;
                let row_b = point_direction_row(
                    &scratch.link_jacobian,
                    &scratch.poses[lb],
                    &pair.point_b_in_world,
                    &normal,
                );
                // d grows with n·(ẋ_a − ẋ_b).
                rows.push(DVector::from_fn(n, |i, _| row_b[i] - row_a[i]));
                bounds.push(slack);
                collision_row_active |= slack < 1e-3;
            }

            let Some(solution) = qp::solve(&hessian, &linear, &rows, &bounds, c.qp_max_sweeps)
            else {
                break;
            };
            let mut largest_step: f64 = 0.0;
            for i in 0..n {
                let next = (q[i] + solution.delta[i]).clamp(lo[i], hi[i]);
                largest_step = largest_step.max((next - q[i]).abs());
                q[i] = next;
            }
            let previous_score = self.score(&state);
            state = self.evaluate(&q, world_from_camera_goal, field, &mut scratch)?;
            // A bound or a collision row holds the iterate and the error no longer falls:
            // more iterations would not change the verdict.
            if self.score(&state) > 0.99 * previous_score {
                slow_iterations += 1;
            } else {
                slow_iterations = 0;
            }
            if largest_step < 1e-7 || slow_iterations >= 2 {
                // Stalled: nothing more to gain. Record this iterate if it qualifies.
                self.record(&q, &state, &mut best, &mut best_clear);
                break;
            }
        }

        if let Some((_, best_q, best_state)) = best {
            return Ok(IkOutput {
                q: best_q.clone(),
                outcome: IkOutcome::Ok,
                best_q,
                position_error_m: best_state.position_error_m,
                rotation_error_rad: best_state.rotation_error_rad,
                clearance_m: best_state.clearance_m,
                self_clearance_m: best_state.self_clearance_m,
                iterations,
            });
        }

        // Why not: collision at the end (or on the way, blocking), a bound, or neither.
        let outcome =
            if !self.is_clear(&state) || (collision_row_active && !self.within_tolerance(&state)) {
                if state.clearance_m - c.environment_margin_m
                    <= state.self_clearance_m - c.self_margin_m
                {
                    IkOutcome::Collision(CollisionKind::Environment {
                        capsule: state.worst_capsule,
                    })
                } else {
                    IkOutcome::Collision(CollisionKind::SelfCollision {
                        capsules: state.worst_pair,
                    })
                }
            } else if let Some((joint, kind)) =
                blocking_bound(&q, &lo, &hi, q_current, limits, dt_s * c.velocity_scale)
            {
                IkOutcome::JointLimit { joint, kind }
            } else {
                IkOutcome::DidNotConverge
            };
        Ok(match best_clear {
            Some((_, best_q, best_state)) => hold(outcome, best_q, &best_state, iterations),
            None => hold(outcome, q_current.to_vec(), &start_state, iterations),
        })
    }
}

fn clone_state(s: &State) -> State {
    State {
        position_error_m: s.position_error_m,
        rotation_error_rad: s.rotation_error_rad,
        clearance_m: s.clearance_m,
        worst_capsule: s.worst_capsule,
        self_clearance_m: s.self_clearance_m,
        worst_pair: s.worst_pair,
    }
}

/// The first joint sitting on its box bound, and which limit the bound is.
fn blocking_bound(
    q: &[f64],
    lo: &[f64],
    hi: &[f64],
    q_current: &[f64],
    limits: &[sightline_robot::JointLimit],
    dt_scaled: f64,
) -> Option<(usize, LimitKind)> {
    let tol = 1e-9;
    for i in 0..q.len() {
        let at_low = q[i] <= lo[i] + tol;
        let at_high = q[i] >= hi[i] - tol;
        if !(at_low || at_high) {
            continue;
        }
        let velocity_bound = (q[i] - q_current[i]).abs() >= limits[i].velocity * dt_scaled - tol;
        let position_bound =
            (at_low && q[i] <= limits[i].lower + tol) || (at_high && q[i] >= limits[i].upper - tol);
        if position_bound {
            return Some((i, LimitKind::Position));
        }
        if velocity_bound {
            return Some((i, LimitKind::Velocity));
        }
    }
    None
}

/// The first movable joint's origin (base frame) and an upper bound on the tip's distance
/// from it: the sum of the distances between consecutive joint origins and the tip, at
/// the zero configuration (joint-to-joint distances along a revolute chain do not change
/// with the joint values).
pub(crate) fn reach_bound(model: &RobotModel) -> Result<(Point3<f64>, f64), IkError> {
    let zeros = vec![0.0; model.dof()];
    let poses = model.fk_all_vec(&zeros)?;
    let tip = model.tip_index();
    let links = model.links();
    let movable = model.driven_links_to_tip();
    if movable.iter().any(|&i| {
        links[i]
            .joint
            .as_ref()
            .is_some_and(|j| !j.kind.is_rotational())
    }) {
        // A prismatic joint changes the distances: no finite bound from this argument.
        let first = movable.first().copied().unwrap_or(tip);
        return Ok((Point3::from(poses[first].translation.vector), f64::INFINITY));
    }
    let Some(&first) = movable.first() else {
        return Ok((Point3::from(poses[tip].translation.vector), 0.0));
    };
    let mut points: Vec<Point3<f64>> = movable
        .iter()
        .map(|&i| Point3::from(poses[i].translation.vector))
        .collect();
    points.push(Point3::from(poses[tip].translation.vector));
    let bound = points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    Ok((Point3::from(poses[first].translation.vector), bound))
}
