//! The random-restart IK: the TRAC-IK protocol in miniature, determinism for a seed,
//! one solver shared by threads, and the collision checks.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a test failure

use nalgebra::{Isometry3, Point3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sightline_ik::analytic::{Scene, Shape, Sphere};
use sightline_ik::{RestartIk, RestartIkConfig};
use sightline_robot::{RobotModel, iiwa14};

fn tip(model: &RobotModel, q: &[f64]) -> Isometry3<f64> {
    model.world_from_base() * model.base_from_tip(q).unwrap()
}

#[test]
fn solves_random_reachable_poses_from_random_starts() {
    // A generous budget: the test machine is shared, and the budget is what makes a
    // search non-deterministic. Speed is measured by `sightline robot ik` and the benches.
    let config = RestartIkConfig {
        time_budget_s: 10.0,
        ..RestartIkConfig::default()
    };
    let ik = RestartIk::new(iiwa14::model().unwrap(), config).unwrap();
    let model = ik.model().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let trials = 300;
    let mut solved = 0;
    for i in 0..trials {
        let q_true = ik.random_configuration(&mut rng);
        let start = ik.random_configuration(&mut rng);
        let goal = tip(&model, &q_true);
        let out = ik.solve(&goal, &start, i, None).unwrap();
        if out.q.is_none() {
            eprintln!("unsolved: {out:?}");
        }
        if let Some(q) = out.q {
            solved += 1;
            let reached = tip(&model, &q);
            assert!((reached.translation.vector - goal.translation.vector).norm() <= 1e-5);
            assert!(reached.rotation.angle_to(&goal.rotation) <= 1e-5);
            for (v, l) in q.iter().zip(model.joint_limits()) {
                assert!(l.contains(*v));
            }
        }
    }
    assert!(solved >= trials - 1, "solved {solved} of {trials}");
}

#[test]
fn same_seed_same_answer_on_every_thread() {
    let ik = RestartIk::new(
        iiwa14::model().unwrap(),
        RestartIkConfig {
            time_budget_s: 10.0,
            ..RestartIkConfig::default()
        },
    )
    .unwrap();
    let model = ik.model().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let cases: Vec<(Isometry3<f64>, Vec<f64>)> = (0..20)
        .map(|_| {
            let q = ik.random_configuration(&mut rng);
            (tip(&model, &q), ik.random_configuration(&mut rng))
        })
        .collect();
    let run = || -> Vec<Option<Vec<f64>>> {
        cases
            .iter()
            .enumerate()
            .map(|(i, (g, s))| ik.solve(g, s, i as u64, None).unwrap().q)
            .collect()
    };
    let first = run();
    let (a, b) = std::thread::scope(|scope| {
        let a = scope.spawn(run);
        let b = scope.spawn(run);
        (a.join().unwrap(), b.join().unwrap())
    });
    assert_eq!(first, a);
    assert_eq!(first, b);
}

#[test]
fn collision_checks_reject_colliding_solutions() {
    let config = RestartIkConfig {
        check_self_collision: true,
        self_margin_m: 0.005,
        environment_margin_m: 0.01,
        time_budget_s: 10.0,
        ..RestartIkConfig::default()
    };
    let ik = RestartIk::new(iiwa14::model().unwrap(), config).unwrap();
    let model = ik.model().clone();
    // A ball beside the arm's upper reach.
    let scene = Scene {
        shapes: vec![Shape::Sphere(Sphere {
            center: Point3::new(0.3, 0.0, 0.9),
            radius_m: 0.15,
        })],
        max_range_m: 2.0,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut solved = 0;
    for i in 0..40 {
        let q_true = ik.random_configuration(&mut rng);
        let start = ik.random_configuration(&mut rng);
        let out = ik
            .solve(&tip(&model, &q_true), &start, i, Some(&scene))
            .unwrap();
        if let Some(q) = out.q {
            solved += 1;
            let capsules = model.capsules_in_world(&q).unwrap();
            assert!(model.min_self_distance(&capsules).unwrap().distance_m >= 0.005);
            for (c, lc) in capsules.iter().zip(model.capsules()) {
                if lc.link != 0 {
                    assert!(c.distance_to_point(&Point3::new(0.3, 0.0, 0.9)) - 0.15 >= 0.01);
                }
            }
        }
    }
    assert!(solved > 10, "{solved}");
}
