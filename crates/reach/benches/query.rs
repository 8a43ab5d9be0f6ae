//! Query time of the map: V(p), V(p) with its gradient, V(p, R), V(p, R) with its
//! gradient, and the world-frame `PlacedMap` the planner calls, on a map of the default
//! size (2.4 m cube at 5 cm, 64 orientations) over poses in the arm's reach.
//!
//! The map's bits are synthetic (a query's cost does not depend on them). After
//! Criterion's figures a second pass times batches of 64 queries and prints the median
//! and p99 of the per-query time.

#![allow(clippy::unwrap_used)] // benchmark set-up: a failure is a bug

use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::Criterion;
use nalgebra::{Isometry3, Point3};
use sightline_reach::test_support::{poses_in_reach, synthetic_map};
use sightline_reach::{PlacedMap, ReachMode, ReachQueryConfig};
use sightline_robot::iiwa14;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let timing_pass = args.iter().any(|a| a == "--bench") && !args.iter().any(|a| a == "--test");
    let mut criterion = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .configure_from_args();

    let map = Arc::new(synthetic_map(0.05, 64, 1));
    let kernel = map.orientations().default_kernel();
    let world_from_base = iiwa14::scenario_world_from_base();
    let placed_position =
        PlacedMap::new(map.clone(), world_from_base, &ReachQueryConfig::default());
    let placed_pose = PlacedMap::new(
        map.clone(),
        world_from_base,
        &ReachQueryConfig {
            mode: ReachMode::Pose,
            kernel_radius_rad: None,
        },
    );
    let in_base = poses_in_reach(1024, 5);
    let in_world: Vec<Isometry3<f64>> = in_base.iter().map(|p| world_from_base * p).collect();

    type Query<'a> = Box<dyn Fn(usize) -> f64 + 'a>;
    let cases: Vec<(&str, Query)> = vec![
        (
            "V(p)",
            Box::new(|i| map.value(&Point3::from(in_base[i].translation.vector))),
        ),
        (
            "V(p) + gradient",
            Box::new(|i| {
                map.value_and_gradient(&Point3::from(in_base[i].translation.vector))
                    .value
            }),
        ),
        (
            "V(p, R)",
            Box::new(|i| map.pose_value(&in_base[i], &kernel)),
        ),
        (
            "V(p, R) + gradient",
            Box::new(|i| map.pose_value_and_gradient(&in_base[i], &kernel).value),
        ),
        (
            "placed V(p) + gradient (world)",
            Box::new(|i| placed_position.score_and_gradient(&in_world[i]).value),
        ),
        (
            "placed V(p, R) + gradient (world)",
            Box::new(|i| placed_pose.score_and_gradient(&in_world[i]).value),
        ),
    ];

    let mut group = criterion.benchmark_group("reach_query");
    for (name, query) in &cases {
        let mut i = 0;
        group.bench_function(*name, |b| {
            b.iter(|| {
                i = (i + 1) & 1023;
                black_box(query(black_box(i)))
            })
        });
    }
    group.finish();

    if timing_pass {
        println!("\nper-query time over batches of 64 (median, p99):");
        for (name, query) in &cases {
            let mut per_query_ns: Vec<f64> = (0..4000)
                .map(|batch| {
                    let start = Instant::now();
                    for j in 0..64 {
                        black_box(query((batch * 64 + j) & 1023));
                    }
                    start.elapsed().as_nanos() as f64 / 64.0
                })
                .collect();
            per_query_ns.sort_by(f64::total_cmp);
            let at = |q: f64| per_query_ns[((per_query_ns.len() - 1) as f64 * q) as usize];
            println!(
                "  {name:36} median {:7.1} ns   p99 {:7.1} ns",
                at(0.5),
                at(0.99)
            );
        }
    }
}
