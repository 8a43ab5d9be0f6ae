//! Depth rendering of the scenario's world (scenario 1, two obstacles mid-pass), from the
//! external camera and from the wrist camera, at 640×480 and 320×240, with noise.
//!
//! `cargo bench -p sightline-sim --bench render`

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sightline_robot::Capsule;
use sightline_sim::render::look_at;
use sightline_sim::scenario::MountSpec;
use sightline_sim::{Body, Case, DepthSensor, Renderer, ScenarioFile, SceneView, World};

/// An iiwa-like chain of capsules from the base towards the camera's start.
fn arm_capsules() -> Vec<Capsule> {
    let points = [
        Point3::new(-1.0, 0.5, 0.8),
        Point3::new(-1.0, 0.5, 1.16),
        Point3::new(-1.0, 0.75, 1.5),
        Point3::new(-1.0, 1.0, 1.55),
        Point3::new(-1.0, 1.08, 1.5),
    ];
    let radii = [0.1, 0.08, 0.07, 0.05];
    points
        .windows(2)
        .zip(radii)
        .map(|(w, radius_m)| Capsule {
            a: w[0],
            b: w[1],
            radius_m,
        })
        .collect()
}

fn bench_render(c: &mut Criterion) {
    let file = ScenarioFile::paper();
    let camera_start = Point3::new(-1.0, 1.1, 1.5);
    let mut world = World::new(&file, Case::Scenario1 { obstacles: 2 }, 3, &camera_start);
    for _ in 0..30 {
        world.advance(0.05);
    }
    let bodies: Vec<Body> = world.visible_bodies().collect();
    let capsules = arm_capsules();
    let scene = SceneView {
        floor_z_m: Some(world.floor_z_m),
        bodies: &bodies,
        capsules: &capsules,
    };
    let MountSpec::World {
        position_m,
        look_at_m,
    } = file.external_camera.mount.clone()
    else {
        panic!("the external camera is fixed in the world");
    };
    let external_pose = look_at(&Point3::from(position_m), &Point3::from(look_at_m));
    let wrist_pose = look_at(&camera_start, &world.target.position_in_world);
    for (width, height) in [(640, 480), (320, 240)] {
        let spec = file
            .with_resolution(width, height)
            .expect("valid resolution");
        for (name, cam, pose) in [
            ("external", &spec.external_camera, external_pose),
            ("wrist", &spec.wrist_camera, wrist_pose),
        ] {
            let mut renderer = Renderer::new(DepthSensor::from_spec(cam));
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            c.bench_function(&format!("render_{name}_{width}x{height}"), |b| {
                b.iter(|| {
                    renderer.render(&pose, &scene, Some(&mut rng));
                })
            });
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench_render
}
criterion_main!(benches);
