//! The box-constrained pose optimisation of eq. 2: Δx_ee = argmin U(Δx_ee), l ≤ Δx_ee ≤ u.

use std::cell::{Cell, RefCell};

use nalgebra::{Isometry3, Point3};
use optimization_engine::constraints::Rectangle;
use optimization_engine::panoc::{PANOCCache, PANOCOptimizer};
use optimization_engine::{Problem, SolverError};
use serde::Serialize;
use sightline_robot::DistanceField;

use crate::config::{OptimizerConfig, SolverKind};
use crate::error::OptimizerError;
use crate::pose::{PoseGradient, apply_delta, gradient_in_delta};
use crate::reach::ReachabilityScore;
use crate::terms::{self, TermValues};

/// One evaluation of (scaled) U at Δ, and its gradient ∂U/∂Δ.
type Evaluate<'e> = dyn Fn(&[f64; 6]) -> (f64, [f64; 6]) + 'e;

/// The last point PANOC asked about: Δ, U(Δ), ∂U/∂Δ.
type Memo = RefCell<Option<([f64; 6], f64, [f64; 6])>>;

/// U as a function of Δx_ee around one current camera pose, for one target and one map.
pub struct Objective<'a> {
    config: &'a OptimizerConfig,
    current_world_from_camera: Isometry3<f64>,
    target_in_world: Point3<f64>,
    field: &'a dyn DistanceField,
    /// The field F_occl reads (`field` unless [`Objective::with_occlusion_field`] says).
    occlusion_field: &'a dyn DistanceField,
    reach: Option<&'a dyn ReachabilityScore>,
}

impl<'a> Objective<'a> {
    /// F_occl reads `field` instead of the objective's field (e.g. a predicted one).
    pub fn with_occlusion_field(mut self, field: &'a dyn DistanceField) -> Self {
        self.occlusion_field = field;
        self
    }

    /// The objective; fails on non-finite inputs, or when F_reach is on without a score.
    pub fn new(
        config: &'a OptimizerConfig,
        current_world_from_camera: &Isometry3<f64>,
        target_in_world: &Point3<f64>,
        field: &'a dyn DistanceField,
        reach: Option<&'a dyn ReachabilityScore>,
    ) -> Result<Self, OptimizerError> {
        let pose_finite = current_world_from_camera
            .translation
            .vector
            .iter()
            .all(|v| v.is_finite())
            && current_world_from_camera
                .rotation
                .coords
                .iter()
                .all(|v| v.is_finite());
        if !pose_finite {
            return Err(OptimizerError::NonFinite {
                what: "current_world_from_camera",
            });
        }
        if !target_in_world.coords.iter().all(|v| v.is_finite()) {
            return Err(OptimizerError::NonFinite {
                what: "target_in_world",
            });
        }
        if config.reach.enabled && reach.is_none() {
            return Err(OptimizerError::MissingReachability);
        }
        Ok(Self {
            config,
            current_world_from_camera: *current_world_from_camera,
            target_in_world: *target_in_world,
            field,
            occlusion_field: field,
            reach,
        })
    }

    /// Every term at `apply_delta(current, delta)`, and ∂U/∂Δ.
    pub fn evaluate(&self, delta: &[f64; 6]) -> (TermValues, [f64; 6]) {
        let pose = apply_delta(&self.current_world_from_camera, delta);
        let (values, gradient) = self.evaluate_pose(&pose);
        (
            values,
            gradient_in_delta(&self.current_world_from_camera, delta, &gradient),
        )
    }

    /// Every term at a camera pose, and the gradient of U with respect to that pose.
    pub fn evaluate_pose(&self, world_from_camera: &Isometry3<f64>) -> (TermValues, PoseGradient) {
        let c = self.config;
        let mut gradient = PoseGradient::zeros();
        let track = terms::track(&c.track, world_from_camera, &self.target_in_world);
        let mut values = TermValues {
            total: 0.0,
            track: 0.0,
            track_distance: 0.0,
            track_angle: 0.0,
            occlusion: 0.0,
            collision: 0.0,
            reach: 0.0,
            distance_to_target_m: track.distance_m,
            view_angle_rad: track.angle_rad,
            occlusion_distance_m: None,
            collision_distance_m: None,
            reach_score: None,
        };
        if c.track.enabled {
            values.track = track.value;
            values.track_distance = track.distance_value;
            values.track_angle = track.angle_value;
            gradient.add_scaled(&track.gradient, 1.0);
        }
        if c.occlusion.enabled {
            let e = terms::occlusion(
                &c.occlusion,
                world_from_camera,
                &self.target_in_world,
                self.occlusion_field,
            );
            values.occlusion = e.value;
            values.occlusion_distance_m = Some(e.measure);
            gradient.add_scaled(&e.gradient, 1.0);
        }
        if c.collision.enabled {
            let e = terms::collision(&c.collision, world_from_camera, self.field);
            values.collision = e.value;
            values.collision_distance_m = Some(e.measure);
            gradient.add_scaled(&e.gradient, 1.0);
        }
        if let (true, Some(score)) = (c.reach.enabled, self.reach) {
            let e = terms::reach(&c.reach, world_from_camera, score);
            values.reach = e.value;
            values.reach_score = Some(e.measure);
            gradient.add_scaled(&e.gradient, 1.0);
        }
        values.total = values.track + values.occlusion + values.collision + values.reach;
        (values, gradient)
    }
}

/// How the solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveStatus {
    /// The solver's own stopping test was met.
    Converged,
    /// The iteration or evaluation limit stopped it; the best point found is returned.
    IterationLimit,
    /// The solver stopped early (e.g. SLSQP's "roundoff limited"); its point is returned.
    SolverStopped,
    /// The solver's point was no better than Δ = 0 (or not finite): Δ = 0 is returned.
    NoImprovement,
}

/// The optimiser's answer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OptimizerOutput {
    /// Δx_ee = [Δp (m, world), Δφ (rad, Euler XYZ in the camera frame)], inside [l, u].
    pub delta: [f64; 6],
    /// `apply_delta(current, delta)`: the camera pose to hand to the IK.
    #[serde(skip)]
    pub world_from_camera_goal: Isometry3<f64>,
    /// The terms at the goal.
    pub terms: TermValues,
    /// The terms at the current pose (Δ = 0).
    pub terms_at_start: TermValues,
    /// Solver iterations (SLSQP: objective evaluations with gradient).
    pub iterations: usize,
    /// Evaluations of U and its gradient.
    pub evaluations: usize,
    pub status: SolveStatus,
    pub solver: SolverKind,
}

/// The pose optimiser: a validated configuration, no other state.
#[derive(Debug, Clone)]
pub struct Optimizer {
    config: OptimizerConfig,
}

impl Optimizer {
    pub fn new(config: OptimizerConfig) -> Result<Self, OptimizerError> {
        config.validate()?;
        Ok(Self { config })
    }

    pub fn config(&self) -> &OptimizerConfig {
        &self.config
    }

    /// The objective around `current_world_from_camera` (for inspecting the terms).
    pub fn objective<'a>(
        &'a self,
        current_world_from_camera: &Isometry3<f64>,
        target_in_world: &Point3<f64>,
        field: &'a dyn DistanceField,
        reach: Option<&'a dyn ReachabilityScore>,
    ) -> Result<Objective<'a>, OptimizerError> {
        Objective::new(
            &self.config,
            current_world_from_camera,
            target_in_world,
            field,
            reach,
        )
    }

    /// Solves eq. 2 from Δ = 0 with the configured solver. Deterministic: a plain function
    /// of its inputs.
    pub fn solve(
        &self,
        current_world_from_camera: &Isometry3<f64>,
        target_in_world: &Point3<f64>,
        field: &dyn DistanceField,
        reach: Option<&dyn ReachabilityScore>,
    ) -> Result<OptimizerOutput, OptimizerError> {
        self.solve_with(
            self.config.solver.kind,
            current_world_from_camera,
            target_in_world,
            field,
            reach,
        )
    }

    /// [`Optimizer::solve`] with a chosen solver (the benchmarks compare the two).
    pub fn solve_with(
        &self,
        kind: SolverKind,
        current_world_from_camera: &Isometry3<f64>,
        target_in_world: &Point3<f64>,
        field: &dyn DistanceField,
        reach: Option<&dyn ReachabilityScore>,
    ) -> Result<OptimizerOutput, OptimizerError> {
        let objective = self.objective(current_world_from_camera, target_in_world, field, reach)?;
        Ok(self.solve_objective(kind, &objective))
    }

    /// Solves eq. 2 from Δ = 0 for an objective made by [`Optimizer::objective`] (with,
    /// say, its own field for F_occl).
    pub fn solve_objective(&self, kind: SolverKind, objective: &Objective<'_>) -> OptimizerOutput {
        let current_world_from_camera = &objective.current_world_from_camera;
        let (terms_at_start, gradient_at_start) = objective.evaluate(&[0.0; 6]);
        // The solvers see U scaled so that its value and its first-order change across the
        // box are at most about 1. Scaling changes no minimiser, but Table III's cubic terms
        // reach 10^3 with gradients of 10^5 (F_reach below V = 0.45), and there SLSQP's
        // first quadratic subproblem comes back uphill ("positive directional derivative
        // in the line search"), which it reports as converged at Δ = 0: the optimiser
        // stood still exactly where U was largest.
        let spread = (0..6).fold(terms_at_start.total.abs(), |spread: f64, k| {
            spread.max(gradient_at_start[k].abs() * (self.config.upper[k] - self.config.lower[k]))
        });
        let scale = if spread.is_finite() && spread > 1.0 {
            1.0 / spread
        } else {
            1.0
        };
        let evaluations = Cell::new(0usize);
        let counted = |delta: &[f64; 6]| {
            evaluations.set(evaluations.get() + 1);
            let (values, gradient) = objective.evaluate(delta);
            (values.total * scale, gradient.map(|g| g * scale))
        };
        let (raw, mut iterations, mut status) = match kind {
            SolverKind::Slsqp => self.run_slsqp(&counted),
            SolverKind::Panoc => self.run_panoc(&counted),
        };
        let mut delta = clamped(&raw, &self.config);
        let (mut terms, _) = objective.evaluate(&delta);
        // Still no lower than at Δ = 0 while the projected gradient says U falls inside
        // the box: SLSQP gave up; PANOC (projected gradient steps with L-BFGS) takes over.
        if kind == SolverKind::Slsqp
            && (terms.total >= terms_at_start.total || !terms.total.is_finite())
            && self.descent_possible(&gradient_at_start)
        {
            let (panoc, panoc_iterations, panoc_status) = self.run_panoc(&counted);
            iterations += panoc_iterations;
            let panoc_delta = clamped(&panoc, &self.config);
            let (panoc_terms, _) = objective.evaluate(&panoc_delta);
            if panoc_terms.total < terms.total {
                delta = panoc_delta;
                terms = panoc_terms;
                status = panoc_status;
            }
        }
        let finite = delta.iter().all(|v| v.is_finite()) && terms.total.is_finite();
        if !finite || terms.total > terms_at_start.total {
            delta = [0.0; 6];
            terms = terms_at_start;
            status = SolveStatus::NoImprovement;
        }
        OptimizerOutput {
            delta,
            world_from_camera_goal: apply_delta(current_world_from_camera, &delta),
            terms,
            terms_at_start,
            iterations,
            evaluations: evaluations.get(),
            status,
            solver: kind,
        }
    }

    /// Whether a projected steepest-descent step from Δ = 0 stays inside the box and moves:
    /// some component of −∇U points into the box.
    fn descent_possible(&self, gradient: &[f64; 6]) -> bool {
        (0..6).any(|k| {
            let g = gradient[k];
            g.is_finite()
                && ((g < -1e-9 && self.config.upper[k] > 0.0)
                    || (g > 1e-9 && self.config.lower[k] < 0.0))
        })
    }

    fn run_slsqp(&self, evaluate: &Evaluate<'_>) -> ([f64; 6], usize, SolveStatus) {
        let s = &self.config.solver;
        let bounds: Vec<(f64, f64)> = (0..6)
            .map(|k| (self.config.lower[k], self.config.upper[k]))
            .collect();
        let calls = Cell::new(0usize);
        let objective = |x: &[f64], gradient: Option<&mut [f64]>, _: &mut ()| -> f64 {
            calls.set(calls.get() + 1);
            let (value, g) = evaluate(&to_array(x));
            if let Some(out) = gradient {
                out.copy_from_slice(&g);
            }
            value
        };
        let no_constraints: [&dyn slsqp::Func<()>; 0] = [];
        let tolerances = slsqp::StopTols {
            ftol_rel: s.ftol_rel,
            xtol_abs: vec![s.xtol_abs; 6],
            ..slsqp::StopTols::default()
        };
        let result = slsqp::minimize(
            objective,
            &[0.0; 6],
            &bounds,
            &no_constraints,
            (),
            s.max_iterations,
            Some(tolerances),
        );
        let iterations = calls.get();
        match result {
            Ok((status, x, _)) => {
                let status = match status {
                    slsqp::SuccessStatus::MaxEvalReached | slsqp::SuccessStatus::MaxTimeReached => {
                        SolveStatus::IterationLimit
                    }
                    _ => SolveStatus::Converged,
                };
                (to_array(&x), iterations, status)
            }
            Err((_, x, _)) => (to_array(&x), iterations, SolveStatus::SolverStopped),
        }
    }

    fn run_panoc(&self, evaluate: &Evaluate<'_>) -> ([f64; 6], usize, SolveStatus) {
        let s = &self.config.solver;
        // PANOC asks for the cost and the gradient separately, often at the same point:
        // remember the last evaluation.
        let memo: Memo = RefCell::new(None);
        let both = |u: &[f64]| -> (f64, [f64; 6]) {
            let x = to_array(u);
            if let Some((at, value, gradient)) = *memo.borrow()
                && at == x
            {
                return (value, gradient);
            }
            let (value, gradient) = evaluate(&x);
            *memo.borrow_mut() = Some((x, value, gradient));
            (value, gradient)
        };
        let cost = |u: &[f64], c: &mut f64| -> Result<(), SolverError> {
            *c = both(u).0;
            if c.is_finite() {
                Ok(())
            } else {
                Err(SolverError::NotFiniteComputation("U"))
            }
        };
        let gradient = |u: &[f64], g: &mut [f64]| -> Result<(), SolverError> {
            g.copy_from_slice(&both(u).1);
            Ok(())
        };
        let rectangle = Rectangle::new(Some(&self.config.lower), Some(&self.config.upper));
        let problem = Problem::new(&rectangle, gradient, cost);
        let mut cache = PANOCCache::new(6, s.panoc_tolerance, s.panoc_lbfgs_memory);
        let mut optimizer =
            PANOCOptimizer::new(problem, &mut cache).with_max_iter(s.max_iterations);
        let mut u = [0.0; 6];
        match optimizer.solve(&mut u) {
            Ok(status) => {
                let kind = if status.has_converged() {
                    SolveStatus::Converged
                } else {
                    SolveStatus::IterationLimit
                };
                (u, status.iterations(), kind)
            }
            Err(_) => ([0.0; 6], 0, SolveStatus::SolverStopped),
        }
    }
}

/// Δ clamped into the box [l, u].
fn clamped(raw: &[f64; 6], config: &OptimizerConfig) -> [f64; 6] {
    let mut delta = [0.0; 6];
    for k in 0..6 {
        delta[k] = raw[k].clamp(config.lower[k], config.upper[k]);
    }
    delta
}

fn to_array(x: &[f64]) -> [f64; 6] {
    let mut out = [0.0; 6];
    for (o, v) in out.iter_mut().zip(x) {
        *o = *v;
    }
    out
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use sightline_ik::analytic::{HalfSpace, Sphere};
    use sightline_robot::NoObstacles;

    use super::*;
    use crate::UConfiguration;

    fn pose(p: [f64; 3], looking: Vector3<f64>) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::rotation_between(&Vector3::z(), &looking).unwrap(),
        )
    }

    struct Bowl;
    impl ReachabilityScore for Bowl {
        fn score(&self, world_from_camera: &Isometry3<f64>) -> f64 {
            (0.9 - 10.0 * world_from_camera.translation.vector.norm_squared()).clamp(0.0, 1.0)
        }
    }

    /// The analytic gradient of U with respect to Δ, against central differences, with
    /// every term active.
    #[test]
    fn analytic_gradient_matches_finite_differences() {
        let config = OptimizerConfig::for_configuration(UConfiguration::All);
        let field = Sphere {
            center: Point3::new(0.4, 0.15, 0.1),
            radius_m: 0.1,
        };
        let current = pose([0.05, -0.1, 0.2], Vector3::new(1.0, 0.3, -0.2));
        let target = Point3::new(0.9, 0.1, 0.0);
        let objective = Objective::new(&config, &current, &target, &field, Some(&Bowl)).unwrap();
        let delta = [0.01, -0.02, 0.015, 0.05, -0.08, 0.1];
        let (values, gradient) = objective.evaluate(&delta);
        assert!(
            values.occlusion > 0.0 && values.collision > 0.0 && values.reach > 0.0,
            "{values}"
        );
        for k in 0..6 {
            let h = 1e-6;
            let mut plus = delta;
            plus[k] += h;
            let mut minus = delta;
            minus[k] -= h;
            let fd = (objective.evaluate(&plus).0.total - objective.evaluate(&minus).0.total)
                / (2.0 * h);
            let tol = 1e-4 * (1.0 + fd.abs());
            assert!(
                (fd - gradient[k]).abs() < tol,
                "component {k}: analytic {} vs fd {fd}",
                gradient[k]
            );
        }
    }

    #[test]
    fn both_solvers_stay_in_bounds_and_lower_u() {
        let field = HalfSpace {
            point: Point3::new(0.0, 0.0, -0.5),
            normal: Vector3::z(),
        };
        let current = pose([0.0, 0.0, 0.0], Vector3::new(1.0, 0.6, 0.0));
        let target = Point3::new(1.5, 0.0, 0.0);
        for kind in [SolverKind::Slsqp, SolverKind::Panoc] {
            let mut config = OptimizerConfig::for_configuration(UConfiguration::TrackOcclCol);
            config.solver.kind = kind;
            let optimizer = Optimizer::new(config.clone()).unwrap();
            let out = optimizer.solve(&current, &target, &field, None).unwrap();
            assert!(
                out.terms.total < out.terms_at_start.total,
                "{kind:?}: {:?}",
                out
            );
            for k in 0..6 {
                assert!(out.delta[k] >= config.lower[k] && out.delta[k] <= config.upper[k]);
            }
        }
    }

    /// V rising along +x, 0.42 at the origin: F_reach is about 2 560 there, with a
    /// gradient of 10^5 per metre.
    struct Slope;
    impl ReachabilityScore for Slope {
        fn score(&self, world_from_camera: &Isometry3<f64>) -> f64 {
            (0.42 + world_from_camera.translation.vector.x).clamp(0.0, 1.0)
        }
    }

    /// Where F_reach is in the thousands the optimiser still moves down its slope, as far
    /// as the box allows (SLSQP on the unscaled U stopped at Δ = 0 here and called it
    /// converged).
    #[test]
    fn a_steep_reach_penalty_is_descended_not_mistaken_for_a_minimum() {
        let config = OptimizerConfig::for_configuration(UConfiguration::All);
        let optimizer = Optimizer::new(config.clone()).unwrap();
        let current = pose([0.0, 0.0, 0.0], Vector3::new(0.0, 1.0, 0.0));
        let target = Point3::new(0.0, 1.0, 0.0);
        let out = optimizer
            .solve(&current, &target, &NoObstacles::default(), Some(&Slope))
            .unwrap();
        assert!(out.terms_at_start.reach > 1000.0, "{}", out.terms_at_start);
        assert!(
            out.terms.total < 0.5 * out.terms_at_start.total,
            "U {} -> {} ({:?})",
            out.terms_at_start.total,
            out.terms.total,
            out.status
        );
        assert!(
            (out.delta[0] - config.upper[0]).abs() < 1e-6,
            "Δx {} is not at the box's edge {}",
            out.delta[0],
            config.upper[0]
        );
    }

    #[test]
    fn reach_on_without_a_score_is_an_error() {
        let optimizer = Optimizer::new(OptimizerConfig::default()).unwrap();
        let r = optimizer.solve(
            &Isometry3::identity(),
            &Point3::new(1.0, 0.0, 0.0),
            &NoObstacles::default(),
            None,
        );
        assert!(matches!(r, Err(OptimizerError::MissingReachability)));
    }

    #[test]
    fn non_finite_target_is_an_error_not_a_nan() {
        let optimizer = Optimizer::new(OptimizerConfig::track_only()).unwrap();
        let r = optimizer.solve(
            &Isometry3::identity(),
            &Point3::new(f64::NAN, 0.0, 0.0),
            &NoObstacles::default(),
            None,
        );
        assert!(matches!(r, Err(OptimizerError::NonFinite { .. })));
    }
}
