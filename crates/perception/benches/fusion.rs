//! Fusion of two 640×480 frames (eye-in-hand and external camera) of the synthetic room
//! with moving obstacles into the 5 cm map, clearing included; the SDF update over the
//! scenario box; SDF and view-cone queries.
//! Run: `cargo bench -p sightline-perception --bench fusion`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Point3;
use sightline_perception::synthetic::{self, RenderOptions};
use sightline_perception::{
    CameraFrame, DepthImage, Exclusion, MapConfig, OccupancyMap, RangeLimits, SdfConfig,
    SignedDistanceField, ViewCone,
};
use sightline_robot::{Capsule, DistanceField};

/// Consecutive 50 ms steps of the room: the obstacles move 5 cm a step.
struct Steps {
    frames: Vec<([DepthImage; 2], Vec<Capsule>)>,
}

fn steps(count: usize) -> Steps {
    let intrinsics = synthetic::camera_intrinsics();
    let cameras = synthetic::scenario_cameras();
    let frames = (0..count)
        .map(|step| {
            let scene = synthetic::room(step as f64 * 0.05);
            let options = RenderOptions {
                seed: step as u64,
                ..RenderOptions::default()
            };
            let render = |i: usize| synthetic::render(&scene, &intrinsics, &cameras[i], &options);
            ([render(0), render(1)], scene.robot.clone())
        })
        .collect();
    Steps { frames }
}

fn fuse(map: &mut OccupancyMap, depths: &[DepthImage; 2], robot: &[Capsule]) {
    let intrinsics = synthetic::camera_intrinsics();
    let cameras = synthetic::scenario_cameras();
    let frames = [0, 1].map(|i| CameraFrame {
        depth: &depths[i],
        intrinsics: &intrinsics,
        world_from_camera: cameras[i],
        range: RangeLimits::default(),
    });
    let exclusion = Exclusion {
        robot_capsules_in_world: robot,
        robot_margin_m: 0.05,
        target: None,
    };
    map.integrate(&frames, &exclusion).expect("integrate");
}

fn fusion(c: &mut Criterion) {
    let steps = steps(16);
    let mut map = OccupancyMap::new(MapConfig::default()).expect("map");
    for (depths, robot) in &steps.frames {
        fuse(&mut map, depths, robot);
    }
    let mut next = 0usize;
    c.bench_function("fuse_two_640x480_frames_5cm", |b| {
        b.iter(|| {
            let (depths, robot) = &steps.frames[next % steps.frames.len()];
            next += 1;
            fuse(&mut map, black_box(depths), robot);
        })
    });

    let mut sdf = SignedDistanceField::new(&map, SdfConfig::default()).expect("sdf");
    c.bench_function("sdf_update_scenario_box_5cm", |b| {
        b.iter(|| sdf.update(black_box(&map)).expect("update"))
    });
    eprintln!(
        "map: {} blocks, {:.2} MiB; sdf: {} occupied cells",
        map.allocated_blocks(),
        map.memory_bytes() as f64 / 1048576.0,
        sdf.occupied_cells()
    );

    let points: Vec<_> = (0..1000)
        .map(|i| {
            let t = i as f64 / 1000.0;
            Point3::new(-2.0 + 2.0 * t, 0.2 + 2.5 * t, 0.5 + 1.5 * (t * 7.0).fract())
        })
        .collect();
    c.bench_function("sdf_distance_and_gradient_x1000", |b| {
        b.iter(|| {
            let mut sum = 0.0;
            for p in &points {
                sum += sdf.distance_and_gradient(black_box(p)).0;
            }
            sum
        })
    });
    let cone = ViewCone {
        apex_in_world: Point3::new(-0.8, 1.15, 1.65),
        base_center_in_world: Point3::new(-1.0, 2.1, 1.5),
        base_radius_m: 0.1,
    };
    c.bench_function("view_cone_clearance_1m", |b| {
        b.iter(|| sdf.cone_clearance(black_box(&cone)))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(100).measurement_time(std::time::Duration::from_secs(5));
    targets = fusion
}
criterion_main!(benches);
