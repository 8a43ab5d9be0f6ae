//! The scenario file's fixed choices hold what it says they hold.

use nalgebra::Point3;
use sightline_sim::render::{intrinsics_from_fov, look_at};
use sightline_sim::scenario::MountSpec;
use sightline_sim::{Case, ScenarioFile, SimOptions, Simulation};

#[test]
fn the_initial_joints_put_the_camera_one_metre_from_the_target_looking_at_it() {
    let file = ScenarioFile::paper();
    for case in Case::PAPER {
        let sim = Simulation::new(&file, case, 0, SimOptions::default()).expect("scenario loads");
        let camera = sim.world_from_wrist_camera();
        let target_in_camera = camera.inverse() * file.target_start();
        let distance = target_in_camera.coords.norm();
        let angle = (target_in_camera.z / distance).acos();
        assert!(
            (distance - 1.0).abs() < 0.005,
            "{case}: distance {distance}"
        );
        assert!(angle < 0.01, "{case}: angle {angle}");
        // The image is upright: the camera's y (down) points down in the world.
        assert!((camera.rotation * nalgebra::Vector3::y()).z < -0.99);
    }
}

#[test]
fn every_paper_test_starts_collision_free_with_the_target_in_view() {
    let file = ScenarioFile::paper();
    for case in Case::PAPER {
        for seed in 0..50 {
            // Construction refuses a start in collision.
            let mut sim = Simulation::new(&file, case, seed, SimOptions::default())
                .unwrap_or_else(|e| panic!("{case} seed {seed}: {e}"));
            let obs = sim.observe().expect("first step");
            // Scenario 2's obstacle walks in; the target is seen at the start of every test.
            assert!(
                obs.detection.detection.target_found,
                "{case} seed {seed}: {:?}",
                obs.detection.detection.miss
            );
        }
    }
}

#[test]
fn the_external_camera_sees_the_arm_and_the_target_box() {
    let file = ScenarioFile::paper();
    let MountSpec::World {
        position_m,
        look_at_m,
    } = file.external_camera.mount.clone()
    else {
        panic!("the external camera is fixed in the world");
    };
    let pose = look_at(&Point3::from(position_m), &Point3::from(look_at_m));
    let k = intrinsics_from_fov(640, 480, 70.0, 55.0);
    let (lo, hi) = file.target_box();
    let points = [
        file.base_in_world(),
        Point3::new(-1.0, 1.1, 1.5),
        Point3::from(lo),
        Point3::from(hi),
        Point3::new(lo.x, lo.y, hi.z),
        Point3::new(hi.x, hi.y, lo.z),
    ];
    for p in points {
        let (u, v) = k.project(&(pose.inverse() * p)).expect("in front");
        assert!(
            (0.0..640.0).contains(&u) && (0.0..480.0).contains(&v),
            "{p} at ({u}, {v})"
        );
    }
}
