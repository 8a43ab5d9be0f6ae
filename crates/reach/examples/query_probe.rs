//! Runs `N` queries of one kind on a default-size synthetic map (2.4 m cube at 5 cm, 64
//! orientations), for instruction counts that load does not change:
//!
//! ```text
//! valgrind --tool=callgrind --callgrind-out-file=/dev/null target/release/examples/query_probe KIND N
//! ```
//!
//! minus the same with KIND `none` (the loop alone), divided by `N`. KIND: `position`,
//! `position_gradient`, `pose`, `pose_gradient`, `placed_position`, `placed_pose`.

use std::hint::black_box;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3};
use sightline_reach::test_support::{poses_in_reach, synthetic_map};
use sightline_reach::{PlacedMap, ReachMode, ReachQueryConfig};
use sightline_robot::iiwa14;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let kind = args.get(1).map(String::as_str).unwrap_or("pose");
    let n: usize = args
        .get(2)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(100_000);
    let map = Arc::new(synthetic_map(0.05, 64, 1));
    let kernel = map.orientations().default_kernel();
    let world_from_base = iiwa14::scenario_world_from_base();
    let mode = if kind == "placed_pose" {
        ReachMode::Pose
    } else {
        ReachMode::Position
    };
    let placed = PlacedMap::new(
        map.clone(),
        world_from_base,
        &ReachQueryConfig {
            mode,
            kernel_radius_rad: None,
        },
    );
    let poses = poses_in_reach(1024, 5);
    let world: Vec<Isometry3<f64>> = poses.iter().map(|p| world_from_base * p).collect();
    type Query<'a> = Box<dyn Fn(usize) -> f64 + 'a>;
    let at = |i: usize| Point3::from(poses[i & 1023].translation.vector);
    let query: Query = match kind {
        "position" => Box::new(|i| map.value(&at(i))),
        "position_gradient" => Box::new(|i| map.value_and_gradient(&at(i)).value),
        "pose" => Box::new(|i| map.pose_value(&poses[i & 1023], &kernel)),
        "pose_gradient" => {
            Box::new(|i| map.pose_value_and_gradient(&poses[i & 1023], &kernel).value)
        }
        "placed_position" | "placed_pose" => {
            Box::new(|i| placed.score_and_gradient(&world[i & 1023]).value)
        }
        "none" => Box::new(|i| black_box(i) as f64),
        other => return Err(format!("unknown kind {other}").into()),
    };
    let mut sum = 0.0;
    for i in 0..n {
        sum += query(black_box(i));
    }
    println!("{kind} × {n}: sum {sum:.3}");
    Ok(())
}
