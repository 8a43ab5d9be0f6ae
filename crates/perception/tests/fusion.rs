//! Fusion into the occupancy map: obstacles kept while seen and forgotten after they move,
//! robot and target points kept out, unknown space kept unknown, several cameras fused.

#![allow(clippy::unwrap_used)] // test helpers: a panic is a failed test

use nalgebra::{Isometry3, Point3};
use sightline_perception::synthetic::{self, Aabb, RenderOptions, Scene};
use sightline_perception::{
    CameraFrame, DepthImage, Exclusion, MapConfig, Occupancy, OccupancyMap, PinholeIntrinsics,
    RangeLimits, Sphere, VoxelKey,
};

fn small_camera() -> PinholeIntrinsics {
    PinholeIntrinsics::from_horizontal_fov(160, 120, 70f64.to_radians())
}

fn aabb(min: [f64; 3], max: [f64; 3]) -> Aabb {
    Aabb {
        min: Point3::from(min),
        max: Point3::from(max),
    }
}

/// A wall inside the box at y ≈ 2.85 and, optionally, an obstacle in front of it.
fn wall_scene(obstacle: Option<Aabb>) -> Scene {
    let mut boxes = vec![aabb([-2.5, 2.8, 0.0], [0.5, 2.9, 3.0])];
    boxes.extend(obstacle);
    Scene {
        boxes,
        ..Scene::default()
    }
}

fn camera_looking_along_y() -> Isometry3<f64> {
    synthetic::look_at(Point3::new(-1.0, 0.0, 1.2), Point3::new(-1.0, 2.0, 1.2))
}

fn render(scene: &Scene, k: &PinholeIntrinsics, pose: &Isometry3<f64>, seed: u64) -> DepthImage {
    let options = RenderOptions {
        seed,
        ..RenderOptions::default()
    };
    synthetic::render(scene, k, pose, &options)
}

fn integrate(
    map: &mut OccupancyMap,
    depth: &DepthImage,
    k: &PinholeIntrinsics,
    pose: &Isometry3<f64>,
) {
    let frame = CameraFrame {
        depth,
        intrinsics: k,
        world_from_camera: *pose,
        range: RangeLimits::default(),
    };
    map.integrate_frame(&frame, &Exclusion::default()).unwrap();
}

/// Voxels whose centre lies inside `b` shrunk by a small tolerance.
fn keys_inside(map: &OccupancyMap, b: &Aabb) -> Vec<VoxelKey> {
    let mut keys = Vec::new();
    let dims = map.dims();
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let key = VoxelKey { x, y, z };
                if b.contains(&map.center_of(key)) {
                    keys.push(key);
                }
            }
        }
    }
    keys
}

#[test]
fn obstacle_is_kept_while_seen_and_its_cells_turn_free_within_misses_to_free_frames() {
    let k = small_camera();
    let pose = camera_looking_along_y();
    let obstacle = aabb([-1.2, 1.5, 1.0], [-0.8, 1.8, 1.4]);
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    let front_face = aabb([-1.15, 1.5, 1.05], [-0.85, 1.55, 1.35]);
    let face_keys: Vec<_> = keys_inside(&map, &front_face);
    assert!(
        face_keys.len() >= 20,
        "the face spans voxels: {}",
        face_keys.len()
    );

    let with = wall_scene(Some(obstacle));
    for step in 0..12 {
        integrate(&mut map, &render(&with, &k, &pose, step), &k, &pose);
        for key in &face_keys {
            assert_eq!(
                map.occupancy_of(*key),
                Occupancy::Occupied,
                "step {step}, {key:?}"
            );
        }
    }
    // Cells the obstacle filled that the camera saw: everything occupied inside its box.
    let left_behind: Vec<_> = map
        .occupied_keys()
        .into_iter()
        .filter(|key| obstacle.contains(&map.center_of(*key)))
        .collect();
    assert!(left_behind.len() >= face_keys.len());

    // The obstacle moves away: the wall behind it is now in view through its cells.
    let bound = map.misses_to_free();
    assert_eq!(bound, 3, "the stated bound for the default configuration");
    let without = wall_scene(None);
    for frame in 1..=bound {
        integrate(
            &mut map,
            &render(&without, &k, &pose, 100 + u64::from(frame)),
            &k,
            &pose,
        );
        let still = left_behind
            .iter()
            .filter(|key| map.occupancy_of(**key) == Occupancy::Occupied)
            .count();
        if frame < bound {
            assert!(
                still > 0,
                "frame {frame}: already all free, the bound is loose"
            );
        } else {
            assert_eq!(still, 0, "frame {frame}: {still} cells still occupied");
        }
    }
    for key in &left_behind {
        assert_eq!(map.occupancy_of(*key), Occupancy::Free);
    }
    // The wall stays.
    let wall_point = Point3::new(-1.0, 2.825, 1.2);
    assert_eq!(map.occupancy_at(&wall_point), Occupancy::Occupied);
}

#[test]
fn unknown_space_stays_unknown_and_seen_space_is_free() {
    let k = small_camera();
    let pose = camera_looking_along_y();
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    integrate(
        &mut map,
        &render(&wall_scene(None), &k, &pose, 1),
        &k,
        &pose,
    );
    // Behind the wall, beside the camera's view, and behind the camera.
    for p in [
        Point3::new(-1.0, 2.975, 1.2),
        Point3::new(-2.4, 0.2, 2.9),
        Point3::new(-1.0, -0.4, 1.2),
    ] {
        assert_eq!(map.occupancy_at(&p), Occupancy::Unknown, "{p:?}");
    }
    assert_eq!(
        map.occupancy_at(&Point3::new(-1.0, 1.5, 1.2)),
        Occupancy::Free
    );
    assert_eq!(
        map.occupancy_at(&Point3::new(-1.0, 0.5, 1.0)),
        Occupancy::Free
    );
    // Memory follows observed space: far from every block.
    let dims = map.dims();
    let all_blocks: usize = dims.iter().map(|&d| d.div_ceil(8) as usize).product();
    assert!(
        map.allocated_blocks() < all_blocks / 2,
        "{} blocks",
        map.allocated_blocks()
    );
}

#[test]
fn robot_points_never_enter_the_map() {
    let intrinsics = synthetic::camera_intrinsics();
    let [eye_in_hand, external] = synthetic::scenario_cameras();
    let robot = synthetic::robot_capsules();
    let exclusion = Exclusion {
        robot_capsules_in_world: &robot,
        robot_margin_m: 0.05,
        target: None,
    };
    // The robot alone: nothing at all may become occupied.
    let alone = Scene {
        robot: robot.clone(),
        robot_visible: true,
        ..Scene::default()
    };
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    let depth = synthetic::render(&alone, &intrinsics, &external, &RenderOptions::default());
    let seen = depth.pixels().iter().filter(|&&p| p != 0).count();
    assert!(
        seen > 5_000,
        "the external camera sees the arm: {seen} pixels"
    );
    let frame = CameraFrame {
        depth: &depth,
        intrinsics: &intrinsics,
        world_from_camera: external,
        range: RangeLimits::default(),
    };
    let stats = map.integrate_frame(&frame, &exclusion).unwrap();
    assert!(stats.points_excluded > 5_000);
    assert_eq!(map.occupied_keys(), vec![]);
    // Without the exclusion the same frame does put the arm in the map (the test can fail).
    let mut unfiltered = OccupancyMap::new(MapConfig::default()).unwrap();
    unfiltered
        .integrate_frame(&frame, &Exclusion::default())
        .unwrap();
    assert!(unfiltered.occupied_keys().len() > 50);

    // The whole room, both cameras, the arm moving through frames: no occupied voxel centre
    // inside the arm.
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    for step in 0..6 {
        let scene = synthetic::room(step as f64 * 0.05);
        let depths: Vec<_> = [eye_in_hand, external]
            .iter()
            .map(|pose| synthetic::render(&scene, &intrinsics, pose, &RenderOptions::default()))
            .collect();
        let frames: Vec<_> = depths
            .iter()
            .zip([eye_in_hand, external])
            .map(|(depth, pose)| CameraFrame {
                depth,
                intrinsics: &intrinsics,
                world_from_camera: pose,
                range: RangeLimits::default(),
            })
            .collect();
        map.integrate(&frames, &exclusion).unwrap();
    }
    let occupied = map.occupied_keys();
    assert!(
        occupied.len() > 1000,
        "the room is mapped: {}",
        occupied.len()
    );
    for key in occupied {
        let center = map.center_of(key);
        for capsule in &robot {
            assert!(
                capsule.distance_to_point(&center) > 0.0,
                "occupied voxel {key:?} at {center:?} inside the arm"
            );
        }
    }
}

#[test]
fn target_exclusion_sphere_is_kept_out() {
    let k = small_camera();
    let pose = camera_looking_along_y();
    let target = Sphere {
        center_in_world: Point3::new(-1.0, 1.6, 1.2),
        radius_m: 0.2,
    };
    let cube = aabb([-1.08, 1.52, 1.12], [-0.92, 1.68, 1.28]);
    let depth = render(&wall_scene(Some(cube)), &k, &pose, 3);
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    let frame = CameraFrame {
        depth: &depth,
        intrinsics: &k,
        world_from_camera: pose,
        range: RangeLimits::default(),
    };
    let exclusion = Exclusion {
        target: Some(target),
        ..Exclusion::default()
    };
    map.integrate_frame(&frame, &exclusion).unwrap();
    for key in map.occupied_keys() {
        let d = (map.center_of(key) - target.center_in_world).norm();
        assert!(
            d > target.radius_m - 0.05,
            "occupied voxel {d} m from the target"
        );
    }
    assert_eq!(
        map.occupancy_at(&Point3::new(-1.6, 2.825, 1.2)),
        Occupancy::Occupied
    );
    // Without the sphere the cube is in the map.
    let mut plain = OccupancyMap::new(MapConfig::default()).unwrap();
    plain
        .integrate_frame(&frame, &Exclusion::default())
        .unwrap();
    assert_eq!(
        plain.occupancy_at(&Point3::new(-1.0, 1.53, 1.2)),
        Occupancy::Occupied
    );
}

#[test]
fn several_cameras_are_fused_and_invalid_pixels_clear() {
    let k = small_camera();
    let left = aabb([-2.0, 1.5, 1.0], [-1.7, 1.8, 1.4]);
    let right = aabb([-0.3, 1.5, 1.0], [0.0, 1.8, 1.4]);
    let scene = wall_scene(Some(left))
        .boxes
        .into_iter()
        .chain([right])
        .collect();
    let scene = Scene {
        boxes: scene,
        ..Scene::default()
    };
    let pose_left = synthetic::look_at(Point3::new(-1.85, 0.0, 1.2), Point3::new(-1.85, 2.0, 1.2));
    let pose_right = synthetic::look_at(Point3::new(-0.15, 0.0, 1.2), Point3::new(-0.15, 2.0, 1.2));
    let narrow = PinholeIntrinsics::from_horizontal_fov(160, 120, 20f64.to_radians());
    let d_left = render(&scene, &narrow, &pose_left, 1);
    let d_right = render(&scene, &narrow, &pose_right, 2);
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    let frames = [
        CameraFrame {
            depth: &d_left,
            intrinsics: &narrow,
            world_from_camera: pose_left,
            range: RangeLimits::default(),
        },
        CameraFrame {
            depth: &d_right,
            intrinsics: &narrow,
            world_from_camera: pose_right,
            range: RangeLimits::default(),
        },
    ];
    map.integrate(&frames, &Exclusion::default()).unwrap();
    let left_face = Point3::new(-1.85, 1.525, 1.2);
    let right_face = Point3::new(-0.15, 1.525, 1.2);
    assert_eq!(map.occupancy_at(&left_face), Occupancy::Occupied);
    assert_eq!(map.occupancy_at(&right_face), Occupancy::Occupied);

    // All-invalid frames from the left camera clear its obstacle (up to the range limit).
    let blank = DepthImage::zeros(160, 120, 0.001).unwrap();
    let _ = k;
    for _ in 0..map.misses_to_free() {
        let frame = CameraFrame {
            depth: &blank,
            ..frames[0]
        };
        map.integrate_frame(&frame, &Exclusion::default()).unwrap();
    }
    assert_eq!(map.occupancy_at(&left_face), Occupancy::Free);
    assert_eq!(map.occupancy_at(&right_face), Occupancy::Occupied);

    // Unless configured not to.
    let mut keep = OccupancyMap::new(MapConfig {
        clear_invalid_pixels: false,
        ..MapConfig::default()
    })
    .unwrap();
    keep.integrate(&frames, &Exclusion::default()).unwrap();
    for _ in 0..5 {
        let frame = CameraFrame {
            depth: &blank,
            ..frames[0]
        };
        keep.integrate_frame(&frame, &Exclusion::default()).unwrap();
    }
    assert_eq!(keep.occupancy_at(&left_face), Occupancy::Occupied);
}

#[test]
fn bad_frames_are_errors() {
    let k = small_camera();
    let depth = DepthImage::zeros(10, 10, 0.001).unwrap();
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    let frame = CameraFrame {
        depth: &depth,
        intrinsics: &k,
        world_from_camera: Isometry3::identity(),
        range: RangeLimits::default(),
    };
    assert!(map.integrate_frame(&frame, &Exclusion::default()).is_err());
    let depth = DepthImage::zeros(160, 120, 0.001).unwrap();
    let mut pose = Isometry3::identity();
    pose.translation.vector.x = f64::NAN;
    let frame = CameraFrame {
        depth: &depth,
        intrinsics: &k,
        world_from_camera: pose,
        range: RangeLimits::default(),
    };
    assert!(map.integrate_frame(&frame, &Exclusion::default()).is_err());
}
