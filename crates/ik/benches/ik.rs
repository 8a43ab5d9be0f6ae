//! The step IK on scenes shaped like the paper's scenario (the iiwa's base at world
//! (−1.0, 0.5, 0.8), the camera looking at a target around (−1.0, 2.1, 1.5), a
//! person-sized capsule of radius 0.2 m between them), and the random-restart IK on random
//! reachable poses.
//!
//! Step-IK goals are what the optimiser hands over: the current camera pose moved by up
//! to Table III's bounds (±0.05 m, ±0.2 rad per axis), scaled to what one 50 ms step of
//! joint speed allows in the reachable cases. After Criterion's figures a second pass
//! times single solves and prints the median and p99 per case.

#![allow(clippy::unwrap_used)] // benchmark set-up: a failure is a bug

use std::hint::black_box;
use std::time::{Duration, Instant};

use cpu_time::ThreadTime;
use criterion::Criterion;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sightline_ik::analytic::{CapsuleObstacle, HalfSpace, Scene, Shape};
use sightline_ik::{IkOutcome, RestartIk, RestartIkConfig, StepIk, StepIkConfig};
use sightline_robot::stats::quantile;
use sightline_robot::{Capsule, DistanceField, NoObstacles, iiwa14};

const DT_S: f64 = 0.05;
const TARGET: [f64; 3] = [-1.0, 2.1, 1.5];

fn scene(person: Option<[f64; 2]>) -> Scene {
    let mut shapes = vec![Shape::HalfSpace(HalfSpace {
        point: Point3::origin(),
        normal: Vector3::z(),
    })];
    if let Some([x, y]) = person {
        shapes.push(Shape::Capsule(CapsuleObstacle(Capsule {
            a: Point3::new(x, y, 0.2),
            b: Point3::new(x, y, 1.6),
            radius_m: 0.2,
        })));
    }
    Scene {
        shapes,
        max_range_m: 2.0,
    }
}

struct Case {
    name: &'static str,
    scene: Scene,
    goal: Isometry3<f64>,
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let timing_pass = args.iter().any(|a| a == "--bench") && !args.iter().any(|a| a == "--test");
    let mut criterion = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .sample_size(40)
        .configure_from_args();

    let model = iiwa14::scenario_model().unwrap();
    let step = StepIk::new(model.clone(), StepIkConfig::default()).unwrap();
    let restart = RestartIk::new(
        model.clone(),
        RestartIkConfig {
            check_self_collision: true,
            self_margin_m: 0.01,
            time_budget_s: 1.0,
            ..RestartIkConfig::default()
        },
    )
    .unwrap();

    // The starting posture: the camera at (−1.0, 1.0, 1.45) looking at the target.
    let camera = Point3::new(-1.0, 1.0, 1.45);
    let look =
        UnitQuaternion::rotation_between(&Vector3::z(), &(Point3::from(TARGET) - camera)).unwrap();
    let start_pose = Isometry3::from_parts(Translation3::from(camera.coords), look);
    let q_current = restart
        .solve(&start_pose, &[0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0], 1, None)
        .unwrap()
        .q
        .expect("the start posture is reachable");
    let world_from_camera = model.world_from_base() * model.base_from_tip(&q_current).unwrap();

    // Optimiser-like goals: a Table III step, and one scaled down to a comfortable step.
    let full_step = Isometry3::from_parts(
        Translation3::new(0.0, 0.05, -0.03),
        world_from_camera.rotation,
    ) * Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_euler_angles(0.1, -0.08, 0.0),
    );
    let full_step_goal = Isometry3::from_parts(
        Translation3::from(world_from_camera.translation.vector + full_step.translation.vector),
        full_step.rotation,
    );
    let small_goal = Isometry3::from_parts(
        Translation3::from(world_from_camera.translation.vector + Vector3::new(0.0, 0.02, -0.01)),
        world_from_camera.rotation * UnitQuaternion::from_euler_angles(0.03, -0.02, 0.0),
    );
    let person_near_elbow = {
        // The person 0.3 m from the elbow, beside the arm.
        let poses = model.fk_all_vec(&q_current).unwrap();
        let elbow = model.world_from_base() * Point3::from(poses[4].translation.vector);
        [elbow.x + 0.45, elbow.y]
    };
    let cases = vec![
        Case {
            name: "free/small_step",
            scene: scene(None),
            goal: small_goal,
        },
        Case {
            name: "free/table_iii_step",
            scene: scene(None),
            goal: full_step_goal,
        },
        Case {
            name: "person_near_arm/small_step",
            scene: scene(Some(person_near_elbow)),
            goal: small_goal,
        },
        Case {
            name: "person_between/small_step",
            scene: scene(Some([-1.0, 1.6])),
            goal: small_goal,
        },
        Case {
            name: "person_on_camera/small_step",
            scene: scene(Some([-1.0, 1.25])),
            goal: small_goal,
        },
    ];

    let mut group = criterion.benchmark_group("step_ik");
    for case in &cases {
        group.bench_function(case.name, |b| {
            b.iter(|| {
                step.solve(
                    black_box(&q_current),
                    black_box(&case.goal),
                    &case.scene,
                    DT_S,
                )
                .unwrap()
            })
        });
    }
    group.finish();

    // Random reachable poses (TRAC-IK's protocol), one goal per iteration, cycling.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let goals: Vec<(Isometry3<f64>, Vec<f64>)> = (0..200)
        .map(|_| {
            let q = restart.random_configuration(&mut rng);
            (
                model.world_from_base() * model.base_from_tip(&q).unwrap(),
                restart.random_configuration(&mut rng),
            )
        })
        .collect();
    let mut group = criterion.benchmark_group("restart_ik");
    let mut next = 0usize;
    group.bench_function("random_pose_self_collision_checked", |b| {
        b.iter(|| {
            let (goal, start) = &goals[next % goals.len()];
            next += 1;
            restart
                .solve(goal, start, next as u64, None::<&dyn DistanceField>)
                .unwrap()
        })
    });
    group.finish();
    criterion.final_summary();

    let repeats = if timing_pass { 2000 } else { 3 };
    println!("\nsingle-solve times over {repeats} solves:");
    println!(
        "(wall clock, then the thread's CPU time: the CPU columns leave out waiting for a core)"
    );
    println!(
        "{:<32} {:>10} {:>10} {:>10} {:>10} {:>10} {:>6}  outcome",
        "case", "median µs", "p99 µs", "max µs", "cpu med", "cpu p99", "iters"
    );
    for case in &cases {
        let mut times = Vec::with_capacity(repeats);
        let mut cpu = Vec::with_capacity(repeats);
        let mut last = None;
        for _ in 0..repeats {
            let began = Instant::now();
            let began_cpu = ThreadTime::now();
            let out = step
                .solve(&q_current, &case.goal, &case.scene, DT_S)
                .unwrap();
            cpu.push(began_cpu.elapsed().as_secs_f64() * 1e6);
            times.push(began.elapsed().as_secs_f64() * 1e6);
            last = Some(out);
        }
        times.sort_by(f64::total_cmp);
        cpu.sort_by(f64::total_cmp);
        let out = last.unwrap();
        println!(
            "{:<32} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>6}  {:?} (clearance {:.3} m, error {:.4} m {:.4} rad)",
            case.name,
            quantile(&times, 0.5),
            quantile(&times, 0.99),
            quantile(&times, 1.0),
            quantile(&cpu, 0.5),
            quantile(&cpu, 0.99),
            out.iterations,
            out.outcome,
            out.clearance_m,
            out.position_error_m,
            out.rotation_error_rad
        );
    }
    let free = step
        .solve(&q_current, &small_goal, &NoObstacles::default(), DT_S)
        .unwrap();
    assert_eq!(
        free.outcome,
        IkOutcome::Ok,
        "the benchmark's reference step must succeed"
    );
}
