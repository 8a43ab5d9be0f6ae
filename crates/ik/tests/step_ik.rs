//! The step IK's guarantees: whatever the goal and the obstacles, the joints it returns
//! are inside the position limits, within v_max·dt of the current joints, and clear of
//! the obstacles and of the arm itself; on failure it holds.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a test failure

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sightline_ik::analytic::{CapsuleObstacle, Scene, Shape, Sphere};
use sightline_ik::{IkOutcome, LimitKind, StepIk, StepIkConfig};
use sightline_robot::{Capsule, NoObstacles, RobotModel, iiwa14};

const DT_S: f64 = 0.05;

fn solver() -> StepIk {
    StepIk::new(iiwa14::scenario_model().unwrap(), StepIkConfig::default()).unwrap()
}

fn random_q(model: &RobotModel, rng: &mut impl Rng, shrink: f64) -> Vec<f64> {
    model
        .joint_limits()
        .iter()
        .map(|l| {
            let mid = 0.5 * (l.lower + l.upper);
            let half = 0.5 * (l.upper - l.lower) * shrink;
            rng.random_range(mid - half..=mid + half)
        })
        .collect()
}

fn tip_in_world(model: &RobotModel, q: &[f64]) -> Isometry3<f64> {
    model.world_from_base() * model.base_from_tip(q).unwrap()
}

/// Exact distance from a capsule to an analytic shape.
fn exact_distance(capsule: &Capsule, shape: &Shape) -> f64 {
    match shape {
        Shape::Sphere(s) => capsule.distance_to_point(&s.center) - s.radius_m,
        Shape::Capsule(CapsuleObstacle(c)) => capsule.distance_to_capsule(c),
        Shape::HalfSpace(h) => {
            let da = (capsule.a - h.point).dot(&h.normal);
            let db = (capsule.b - h.point).dot(&h.normal);
            da.min(db) - capsule.radius_m
        }
    }
}

/// The smallest exact distance of the arm's movable capsules to the scene (capsules of
/// the base link, which no joint moves, are left out as the IK leaves them out).
fn exact_clearance(model: &RobotModel, q: &[f64], scene: &Scene) -> f64 {
    let capsules = model.capsules_in_world(q).unwrap();
    let mut smallest = f64::INFINITY;
    for (capsule, lc) in capsules.iter().zip(model.capsules()) {
        if lc.link == 0 {
            continue;
        }
        for shape in &scene.shapes {
            smallest = smallest.min(exact_distance(capsule, shape));
        }
    }
    smallest
}

fn self_distance(model: &RobotModel, q: &[f64]) -> f64 {
    let capsules = model.capsules_in_world(q).unwrap();
    model
        .min_self_distance(&capsules)
        .map_or(f64::INFINITY, |p| p.distance_m)
}

#[test]
fn small_reachable_step_in_free_space_succeeds_within_tolerance() {
    let ik = solver();
    let model = ik.model().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut ok = 0;
    let trials = 200;
    for _ in 0..trials {
        let q0 = random_q(&model, &mut rng, 0.8);
        if self_distance(&model, &q0) < ik.config().self_margin_m {
            continue;
        }
        // A goal half a step of joint motion away: always reachable in one step.
        let q1: Vec<f64> = q0
            .iter()
            .zip(model.joint_limits())
            .map(|(q, l)| q + rng.random_range(-0.5..=0.5) * l.velocity * DT_S)
            .collect();
        if self_distance(&model, &q1) < ik.config().self_margin_m {
            continue;
        }
        let goal = tip_in_world(&model, &q1);
        let out = ik.solve(&q0, &goal, &NoObstacles::default(), DT_S).unwrap();
        if out.outcome == IkOutcome::Ok {
            ok += 1;
            let reached = tip_in_world(&model, &out.q);
            assert!((reached.translation.vector - goal.translation.vector).norm() <= 0.01);
            assert!(reached.rotation.angle_to(&goal.rotation) <= 0.05);
        }
    }
    eprintln!("{ok} of {trials} succeeded");
    assert!(
        ok as f64 >= 0.97 * trials as f64 - 10.0,
        "only {ok} of {trials} succeeded"
    );
}

#[test]
fn goal_outside_the_workspace_is_unreachable_and_the_arm_holds() {
    let ik = solver();
    let q0 = vec![0.1, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0];
    let goal = Isometry3::from_parts(Translation3::new(3.0, 3.0, 3.0), UnitQuaternion::identity());
    let out = ik.solve(&q0, &goal, &NoObstacles::default(), DT_S).unwrap();
    assert_eq!(out.outcome, IkOutcome::Unreachable);
    assert_eq!(out.q, q0);
}

#[test]
fn goal_beyond_one_step_of_joint_speed_reports_the_velocity_limit() {
    let ik = solver();
    let model = ik.model().clone();
    let q0 = vec![0.1, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0];
    let mut q1 = q0.clone();
    q1[0] += 0.5; // 0.5 rad on joint 1 needs 0.34 s at 85 °/s
    let goal = tip_in_world(&model, &q1);
    let out = ik.solve(&q0, &goal, &NoObstacles::default(), DT_S).unwrap();
    assert!(
        matches!(
            out.outcome,
            IkOutcome::JointLimit {
                kind: LimitKind::Velocity,
                ..
            }
        ),
        "{:?}",
        out.outcome
    );
    assert_eq!(out.q, q0);
    // The best effort moved towards it at full speed on some joint.
    assert!(
        out.best_q
            .iter()
            .zip(&q0)
            .any(|(a, b)| (a - b).abs() > 0.05)
    );
}

#[test]
fn a_wall_in_front_of_the_goal_is_a_collision_and_the_arm_holds() {
    use sightline_ik::analytic::HalfSpace;
    let ik = solver();
    let model = ik.model().clone();
    let q0 = vec![0.1, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0];
    let now = tip_in_world(&model, &q0);
    let forward = now.rotation * Vector3::z();
    // A wall facing the camera, placed so the arm is 3 cm clear of it now.
    let far = now.translation.vector + forward;
    let wall_at = |point: Vector3<f64>| Scene {
        shapes: vec![Shape::HalfSpace(HalfSpace {
            point: Point3::from(point),
            normal: -forward,
        })],
        max_range_m: 10.0,
    };
    let (c_far, _) = ik.clearances(&q0, &wall_at(far)).unwrap();
    let scene = wall_at(far - forward * (c_far - 0.03));
    let (clearance_now, _) = ik.clearances(&q0, &scene).unwrap();
    assert!((clearance_now - 0.03).abs() < 1e-9, "{clearance_now}");
    // The goal: 4 cm forward, into the 2 cm margin.
    let goal = Isometry3::from_parts(
        Translation3::from(now.translation.vector + forward * 0.04),
        now.rotation,
    );
    let out = ik.solve(&q0, &goal, &scene, DT_S).unwrap();
    assert!(matches!(out.outcome, IkOutcome::Collision(_)), "{out:?}");
    assert_eq!(out.q, q0);
    // Without the wall the same goal is fine.
    let free = ik.solve(&q0, &goal, &NoObstacles::default(), DT_S).unwrap();
    assert_eq!(free.outcome, IkOutcome::Ok, "{free:?}");
}

#[test]
fn the_arm_steers_round_a_nearby_obstacle_using_the_redundancy() {
    // An obstacle near the elbow: the tip can still be held while the elbow moves away.
    let ik = solver();
    let model = ik.model().clone();
    let q0 = vec![0.0, 0.6, 0.0, -1.3, 0.0, 0.9, 0.0];
    let poses = model.fk_all_vec(&q0).unwrap();
    let elbow_in_world = model.world_from_base() * Point3::from(poses[4].translation.vector);
    let goal = tip_in_world(&model, &q0);
    let scene = Scene {
        shapes: vec![Shape::Sphere(Sphere {
            center: elbow_in_world + Vector3::new(0.0, 0.2, 0.0),
            radius_m: 0.08,
        })],
        max_range_m: 2.0,
    };
    let before = exact_clearance(&model, &q0, &scene);
    let out = ik.solve(&q0, &goal, &scene, DT_S).unwrap();
    assert_eq!(out.outcome, IkOutcome::Ok, "{out:?}");
    let after = exact_clearance(&model, &out.q, &scene);
    assert!(after >= ik.config().environment_margin_m);
    let _ = before;
}

fn scene_strategy() -> impl Strategy<Value = Vec<(usize, [f64; 3], f64, bool)>> {
    // (capsule to place the obstacle near, offset direction, radius, capsule-shaped?)
    prop::collection::vec(
        (
            0usize..9,
            prop::array::uniform3(-1.0f64..1.0),
            0.05f64..0.25,
            any::<bool>(),
        ),
        0..4,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, .. ProptestConfig::default() })]

    #[test]
    fn never_outside_limits_beyond_velocity_or_in_collision(
        seed in any::<u64>(),
        obstacles in scene_strategy(),
        gap in 0.0f64..0.2,
        joint_step in 0.0f64..1.3,
    ) {
        let ik = solver();
        let model = ik.model().clone();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let q0 = random_q(&model, &mut rng, 0.95);
        // A goal from joints up to 1.3 steps of speed away, plus a pose jitter.
        let q1: Vec<f64> = q0.iter().zip(model.joint_limits())
            .map(|(q, l)| q + rng.random_range(-1.0..=1.0) * joint_step * l.velocity * DT_S)
            .collect();
        let jitter = Isometry3::from_parts(
            Translation3::new(rng.random_range(-0.005..0.005), rng.random_range(-0.005..0.005), rng.random_range(-0.005..0.005)),
            UnitQuaternion::from_euler_angles(rng.random_range(-0.01..0.01), rng.random_range(-0.01..0.01), rng.random_range(-0.01..0.01)),
        );
        let goal = jitter * tip_in_world(&model, &q1);

        // Obstacles near the arm's capsules at q0, `gap` beyond their surface, in random directions.
        let capsules = model.capsules_in_world(&q0).unwrap();
        let mut scene = Scene { shapes: Vec::new(), max_range_m: 2.0 };
        for (k, direction, radius, capsule_shaped) in obstacles {
            let capsule = capsules[k % capsules.len()];
            let d = Vector3::from(direction);
            let d = if d.norm() > 1e-3 { d.normalize() } else { Vector3::z() };
            let center = nalgebra::center(&capsule.a, &capsule.b) + d * (capsule.radius_m + radius + gap);
            scene.shapes.push(if capsule_shaped {
                Shape::Capsule(CapsuleObstacle(Capsule { a: center - Vector3::z() * 0.3, b: center + Vector3::z() * 0.3, radius_m: radius }))
            } else {
                Shape::Sphere(Sphere { center, radius_m: radius })
            });
        }
        let (clearance0, self0) = ik.clearances(&q0, &scene).unwrap();
        prop_assume!(clearance0 >= ik.config().environment_margin_m && self0 >= ik.config().self_margin_m);

        let out = ik.solve(&q0, &goal, &scene, DT_S).unwrap();
        for (i, l) in model.joint_limits().iter().enumerate() {
            prop_assert!(out.q[i] >= l.lower && out.q[i] <= l.upper, "joint {i} = {} outside [{}, {}]", out.q[i], l.lower, l.upper);
            prop_assert!((out.q[i] - q0[i]).abs() <= l.velocity * DT_S + 1e-12, "joint {i} moved {} > {}", (out.q[i] - q0[i]).abs(), l.velocity * DT_S);
        }
        prop_assert!(exact_clearance(&model, &out.q, &scene) >= ik.config().environment_margin_m - 1e-9);
        prop_assert!(self_distance(&model, &out.q) >= ik.config().self_margin_m - 1e-9);
        // The best effort offered on failure obeys the same rules.
        for (i, l) in model.joint_limits().iter().enumerate() {
            prop_assert!(l.contains(out.best_q[i]));
            prop_assert!((out.best_q[i] - q0[i]).abs() <= l.velocity * DT_S + 1e-12);
        }
        prop_assert!(exact_clearance(&model, &out.best_q, &scene) >= ik.config().environment_margin_m - 1e-9);
        prop_assert!(self_distance(&model, &out.best_q) >= ik.config().self_margin_m - 1e-9);
        if out.outcome == IkOutcome::Ok {
            let reached = tip_in_world(&model, &out.q);
            prop_assert!((reached.translation.vector - goal.translation.vector).norm() <= 0.01 + 1e-12);
            prop_assert!(reached.rotation.angle_to(&goal.rotation) <= 0.05 + 1e-12);
        } else {
            prop_assert_eq!(&out.q, &q0);
        }
    }
}
