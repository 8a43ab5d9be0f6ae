//! The planner's occupancy map to the viewers' `OccupancyMap` message
//! (`occupancy_map_to_wire`): the scan of the map's blocks, the subsample, the message, and
//! its encoding, on the synthetic room fused from 16 steps of the two 640×480 scenario
//! cameras (as the perception crate's fusion bench), at the shipped 5 cm and at 2 cm; and
//! the planner service's way: a copy of the distance field's dense occupancy on the
//! control thread (`snapshot_copy`, which must stay well under half a millisecond), the
//! message made from it on another (`snapshot_to_wire`).
//! Run: `cargo bench -p sightline-wire --bench occupancy_map`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Point3;
use sightline_perception::synthetic::{self, RenderOptions};
use sightline_perception::{
    CameraFrame, Exclusion, MapConfig, OccupancyMap, RangeLimits, SdfConfig, SignedDistanceField,
};
use sightline_schemas::{Header, WireMessage};
use sightline_wire::{OccupancySnapshot, WORLD_FRAME, occupancy_map_to_wire};

/// The room fused into a map of `resolution_m` from 16 consecutive 50 ms steps.
fn room_map(resolution_m: f64) -> OccupancyMap {
    let mut map = OccupancyMap::new(MapConfig {
        resolution_m,
        ..MapConfig::default()
    })
    .expect("map");
    let intrinsics = synthetic::camera_intrinsics();
    let cameras = synthetic::scenario_cameras();
    for step in 0..16 {
        let scene = synthetic::room(step as f64 * 0.05);
        let options = RenderOptions {
            seed: step as u64,
            ..RenderOptions::default()
        };
        let depths = [0, 1].map(|i| synthetic::render(&scene, &intrinsics, &cameras[i], &options));
        let frames = [0, 1].map(|i| CameraFrame {
            depth: &depths[i],
            intrinsics: &intrinsics,
            world_from_camera: cameras[i],
            range: RangeLimits::default(),
        });
        let exclusion = Exclusion {
            robot_capsules_in_world: &scene.robot,
            robot_margin_m: 0.05,
            target: None,
        };
        map.integrate(&frames, &exclusion).expect("integrate");
    }
    map
}

fn occupancy_map(c: &mut Criterion) {
    // The shipped arm's base (planner-service/config/default.toml).
    let base = Point3::new(-1.0, 0.5, 0.8);
    for (label, resolution_m) in [("5cm", 0.05), ("2cm", 0.02)] {
        let map = room_map(resolution_m);
        let probe =
            occupancy_map_to_wire(&map, Header::default(), "planner", 20_000, &base).expect("map");
        eprintln!(
            "{label}: {} blocks, {} occupied, {} sent, {} bytes",
            map.allocated_blocks(),
            probe.occupied_total,
            probe.occupied.len(),
            probe.encode().len()
        );
        c.bench_function(&format!("map_to_wire_20000_{label}"), |b| {
            b.iter(|| {
                occupancy_map_to_wire(
                    black_box(&map),
                    Header::new(1, 0, WORLD_FRAME),
                    "planner",
                    20_000,
                    &base,
                )
                .expect("map")
            })
        });
        c.bench_function(&format!("map_to_wire_2000_{label}"), |b| {
            b.iter(|| {
                occupancy_map_to_wire(
                    black_box(&map),
                    Header::new(1, 0, WORLD_FRAME),
                    "planner",
                    2_000,
                    &base,
                )
                .expect("map")
            })
        });
        let mut sdf = SignedDistanceField::new(&map, SdfConfig::default()).expect("sdf");
        sdf.update(&map).expect("sdf");
        let mut snapshot = OccupancySnapshot::default();
        c.bench_function(&format!("snapshot_copy_{label}"), |b| {
            b.iter(|| snapshot.copy_from(black_box(&sdf)).expect("copy"))
        });
        c.bench_function(&format!("snapshot_to_wire_20000_{label}"), |b| {
            b.iter(|| {
                black_box(&snapshot)
                    .to_wire(Header::new(1, 0, WORLD_FRAME), "planner", 20_000, &base)
                    .expect("map")
            })
        });
        c.bench_function(&format!("map_encode_{label}"), |b| {
            b.iter(|| black_box(&probe).encode().len())
        });
    }
}

criterion_group!(benches, occupancy_map);
criterion_main!(benches);
