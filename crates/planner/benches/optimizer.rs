//! The pose optimiser on scenes shaped like the paper's scenario: the iiwa's base at world
//! (−1.0, 0.5, 0.8), the camera about 1.1 m from a target at (−1.0, 2.1, 1.5) looking 20°
//! off it, and a person-sized capsule (radius 0.2 m) clear of, next to, or across the line
//! of sight. All four terms are on (F_reach from an analytic shoulder-distance score with
//! finite-difference gradients, as a grid map would give). The field is either the exact
//! analytic one or the perception crate's SDF over a 5 cm occupancy map of the same scene.
//! SLSQP and PANOC run on the same cases in the same run.
//!
//! After Criterion's figures, a second pass times single solves and prints the median and
//! p99 per case (Criterion reports means over batches, not tails).

#![allow(clippy::unwrap_used)] // benchmark set-up: a failure is a bug

use std::hint::black_box;
use std::time::{Duration, Instant};

use cpu_time::ThreadTime;
use criterion::Criterion;
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use sightline_ik::analytic::{CapsuleObstacle, HalfSpace, Scene, Shape};
use sightline_perception::{MapConfig, OccupancyMap, SdfConfig, SignedDistanceField};
use sightline_planner::{
    Optimizer, OptimizerConfig, ReachabilityScore, SolverKind, UConfiguration,
};
use sightline_robot::stats::quantile;
use sightline_robot::{Capsule, DistanceField};

/// V falls off with the distance from the iiwa's shoulder (base + 0.36 m): 1 between 0.3
/// and 0.6 m, 0 beyond 0.95 m, smooth in between.
struct ShoulderReach {
    shoulder: Point3<f64>,
}

impl ReachabilityScore for ShoulderReach {
    fn score(&self, world_from_camera: &Isometry3<f64>) -> f64 {
        let r = (Point3::from(world_from_camera.translation.vector) - self.shoulder).norm();
        let s = ((r - 0.6) / 0.35).clamp(0.0, 1.0);
        1.0 - s * s * (3.0 - 2.0 * s)
    }
}

struct Case {
    name: &'static str,
    scene: Scene,
}

const TARGET: [f64; 3] = [-1.0, 2.1, 1.5];

fn person_at(x: f64, y: f64) -> Scene {
    Scene {
        shapes: vec![
            Shape::Capsule(CapsuleObstacle(Capsule {
                a: Point3::new(x, y, 0.2),
                b: Point3::new(x, y, 1.6),
                radius_m: 0.2,
            })),
            Shape::HalfSpace(HalfSpace {
                point: Point3::origin(),
                normal: Vector3::z(),
            }),
        ],
        max_range_m: 2.0,
    }
}

fn cases() -> Vec<Case> {
    vec![
        // Person 0.5 m off the line of sight: F_occl off, F_col on.
        Case {
            name: "clear",
            scene: person_at(-0.3, 1.6),
        },
        // 0.2 m off it: F_occl on.
        Case {
            name: "near",
            scene: person_at(-0.6, 1.6),
        },
        // Across it: the cone penetrates the person.
        Case {
            name: "blocking",
            scene: person_at(-1.0, 1.6),
        },
    ]
}

fn camera() -> Isometry3<f64> {
    let camera = Point3::new(-1.0, 1.0, 1.45);
    let at_target =
        UnitQuaternion::rotation_between(&Vector3::z(), &(Point3::from(TARGET) - camera)).unwrap();
    let off = UnitQuaternion::from_axis_angle(
        &Unit::new_normalize(Vector3::new(1.0, 0.0, 1.0)),
        20f64.to_radians(),
    );
    Isometry3::from_parts(Translation3::from(camera.coords), off * at_target)
}

/// The perception SDF over a 5 cm map with every voxel whose centre is inside the scene
/// marked occupied.
fn map_field(scene: &Scene) -> SignedDistanceField {
    let config = MapConfig::default();
    let mut map = OccupancyMap::new(config.clone()).unwrap();
    let r = map.resolution_m();
    let dims = map.dims();
    let origin = map.origin_m();
    for x in 0..dims[0] {
        for y in 0..dims[1] {
            for z in 0..dims[2] {
                let center = origin
                    + Vector3::new(f64::from(x) + 0.5, f64::from(y) + 0.5, f64::from(z) + 0.5) * r;
                if scene.distance_m(&center) <= 0.0
                    && let Some(key) = map.key_of(&center)
                {
                    map.apply_observation(key, true);
                    map.apply_observation(key, true);
                }
            }
        }
    }
    let mut sdf = SignedDistanceField::new(&map, SdfConfig::default()).unwrap();
    sdf.update(&map).unwrap();
    sdf
}

fn solver_name(kind: SolverKind) -> &'static str {
    match kind {
        SolverKind::Slsqp => "slsqp",
        SolverKind::Panoc => "panoc",
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let timing_pass = args.iter().any(|a| a == "--bench") && !args.iter().any(|a| a == "--test");
    let mut criterion = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .sample_size(40)
        .configure_from_args();

    let optimizer =
        Optimizer::new(OptimizerConfig::for_configuration(UConfiguration::All)).unwrap();
    let reach = ShoulderReach {
        shoulder: Point3::new(-1.0, 0.5, 0.8 + 0.36),
    };
    let current = camera();
    let target = Point3::from(TARGET);
    let cases = cases();
    let maps: Vec<SignedDistanceField> = cases.iter().map(|c| map_field(&c.scene)).collect();

    let mut rows = Vec::new();
    let mut group = criterion.benchmark_group("optimizer");
    for (case, map) in cases.iter().zip(&maps) {
        let fields: [(&str, &dyn DistanceField); 2] = [("analytic", &case.scene), ("map", map)];
        for (field_name, field) in fields {
            for kind in [SolverKind::Slsqp, SolverKind::Panoc] {
                let id = format!("{}/{}/{}", solver_name(kind), field_name, case.name);
                group.bench_function(&id, |b| {
                    b.iter(|| {
                        optimizer
                            .solve_with(
                                kind,
                                black_box(&current),
                                black_box(&target),
                                field,
                                Some(&reach),
                            )
                            .unwrap()
                    })
                });
                rows.push((id, kind, field));
            }
        }
    }
    group.finish();
    criterion.final_summary();

    // Tails: single solves, timed one by one.
    let repeats = if timing_pass { 2000 } else { 5 };
    println!("\nsingle-solve times over {repeats} solves (all four terms on):");
    println!(
        "(wall clock, then the thread's CPU time: the CPU columns leave out waiting for a core)"
    );
    println!(
        "{:<28} {:>10} {:>10} {:>10} {:>10} {:>10} {:>6} {:>9} {:>9}",
        "case", "median µs", "p99 µs", "max µs", "cpu med", "cpu p99", "iters", "U start", "U goal"
    );
    for (id, kind, field) in rows {
        let mut times = Vec::with_capacity(repeats);
        let mut cpu = Vec::with_capacity(repeats);
        let mut last = None;
        for _ in 0..repeats {
            let began = Instant::now();
            let began_cpu = ThreadTime::now();
            let out = optimizer
                .solve_with(kind, &current, &target, field, Some(&reach))
                .unwrap();
            cpu.push(began_cpu.elapsed().as_secs_f64() * 1e6);
            times.push(began.elapsed().as_secs_f64() * 1e6);
            last = Some(out);
        }
        times.sort_by(f64::total_cmp);
        cpu.sort_by(f64::total_cmp);
        let out = last.unwrap();
        println!(
            "{:<28} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>6} {:>9.3} {:>9.3}",
            id,
            quantile(&times, 0.5),
            quantile(&times, 0.99),
            quantile(&times, 1.0),
            quantile(&cpu, 0.5),
            quantile(&cpu, 0.99),
            out.iterations,
            out.terms_at_start.total,
            out.terms.total
        );
    }
}
