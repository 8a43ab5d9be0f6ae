//! Sample messages, one per type, that the golden buffers in `schemas/golden/` were made
//! from. A test decodes the committed buffers and compares them with these values, so a
//! schema change that would break a running peer fails the build.
//!
//! Generations: `v1` (the first seven types), `v2` (adds `OccupancyMap` and
//! `PlannerStatus`'s `world_from_camera_goal` and `world_from_target`). A released
//! generation is never rewritten: the test also decodes every older generation, into these
//! samples less the fields added since ([`planner_status_v1`]).
//!
//! Regenerate deliberately, only when adding a new generation of golden files:
//! `cargo run -p sightline-schemas --example write_golden -- schemas/golden/v2`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::messages::*;
use crate::types::{Header, Intrinsics};

fn pose(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

fn intrinsics() -> Intrinsics {
    Intrinsics {
        width: 4,
        height: 3,
        fx: 457.0,
        fy: 461.5,
        cx: 1.5,
        cy: 1.0,
    }
}

pub fn depth_frame() -> DepthFrame {
    let depth: [u16; 12] = [0, 1000, 1001, 1002, 2000, 2000, 2000, 0, 0, 5999, 6000, 250];
    DepthFrame {
        header: Header::new(1_765_584_000_000_000_000, 41, "wrist_optical_frame"),
        camera_id: "wrist".into(),
        intrinsics: intrinsics(),
        depth_scale_m: 0.001,
        codec: DepthCodec::Raw,
        payload: depth.iter().flat_map(|d| d.to_le_bytes()).collect(),
        min_range_m: 0.25,
        max_range_m: 6.0,
    }
}

pub fn marker_detections() -> MarkerDetections {
    MarkerDetections {
        header: Header::new(1_765_584_000_050_000_000, 42, "wrist_optical_frame"),
        camera_id: "wrist".into(),
        markers: vec![Marker {
            id: 7,
            family: MarkerFamily::AprilTag36h11,
            corners_px: [
                [300.5, 200.25],
                [340.0, 201.0],
                [339.5, 240.75],
                [301.0, 240.0],
            ],
            camera_from_marker: pose(0.05, -0.02, 1.0, 0.1, -0.2, 0.3),
            reprojection_error_px: 0.35,
        }],
        camera_from_target: Some(pose(0.05, -0.02, 1.04, 0.1, -0.2, 0.3)),
        detect_us: 612.5,
    }
}

pub fn camera_info() -> CameraInfo {
    CameraInfo {
        header: Header::new(1_765_584_000_000_000_000, 0, "world"),
        camera_id: "external".into(),
        intrinsics: intrinsics(),
        distortion_model: "plumb_bob".into(),
        distortion: vec![0.01, -0.02, 0.0, 0.0, 0.001],
        depth_scale_m: 0.001,
        min_range_m: 0.25,
        max_range_m: 6.0,
        rate_hz: 20.0,
        mount: CameraMount {
            kind: MountKind::World,
            parent_frame: "world".into(),
            parent_from_camera: pose(0.6, 1.3, 2.0, -2.0, 0.0, 1.9),
        },
    }
}

fn joint_names() -> Vec<String> {
    (1..=7).map(|i| format!("iiwa_joint_{i}")).collect()
}

pub fn joint_command() -> JointCommand {
    JointCommand {
        header: Header::new(1_765_584_000_100_000_000, 2, "iiwa_link_0"),
        planner_id: "planner-1".into(),
        joint_names: joint_names(),
        positions: vec![0.1, 0.5, -0.2, -1.2, 0.05, 0.9, 0.0],
        velocities: vec![0.0, 0.1, -0.1, 0.2, 0.0, -0.05, 0.0],
        valid_until_ns: 1_765_584_000_200_000_000,
        step: 2,
        newest_frame_stamp_ns: 1_765_584_000_050_000_000,
    }
}

pub fn joint_state() -> JointState {
    JointState {
        header: Header::new(1_765_584_000_104_000_000, 26, "iiwa_link_0"),
        robot_id: "iiwa".into(),
        joint_names: joint_names(),
        positions: vec![0.1, 0.49, -0.2, -1.19, 0.05, 0.9, 0.0],
        velocities: vec![0.0, 0.1, -0.1, 0.2, 0.0, -0.05, 0.0],
        mode: BridgeMode::Stopping,
        fault_reason: "watchdog: no valid command for 100 ms".into(),
        last_command_seq: 2,
        commands_accepted: 3,
        commands_dropped: 1,
    }
}

pub fn planner_status() -> PlannerStatus {
    PlannerStatus {
        header: Header::new(1_765_584_000_100_000_000, 2, "world"),
        planner_id: "planner-1".into(),
        step: 2,
        timings: StageTimings {
            decode_us: 410.0,
            fusion_us: 3100.5,
            sdf_us: 1800.0,
            optimize_us: 220.25,
            ik_us: 140.0,
            total_us: 5700.0,
        },
        terms: ObjectiveTerms {
            f_track: 0.125,
            f_occl: 0.0,
            f_col: 0.75,
            f_reach: 1.5,
            total: 2.375,
            target_distance_m: 1.02,
            target_angle_rad: 0.04,
            occlusion_distance_m: 0.45,
            collision_distance_m: 0.6,
            reachability: 0.62,
        },
        ik_outcome: IkOutcome::Collision,
        target_seen: true,
        nearest_obstacle_m: 0.6,
        frames_fused: 2,
        newest_frame_age_ms: 12.5,
        world_from_camera_goal: Some(pose(0.4, 0.9, 1.1, -1.9, 0.1, 2.4)),
        world_from_target: Some(Isometry3::translation(-1.0, 2.1, 1.5)),
    }
}

/// [`planner_status`] as the `v1` generation holds it, before the poses were added.
pub fn planner_status_v1() -> PlannerStatus {
    PlannerStatus {
        world_from_camera_goal: None,
        world_from_target: None,
        ..planner_status()
    }
}

pub fn occupancy_map() -> OccupancyMap {
    OccupancyMap {
        header: Header::new(1_765_584_000_100_000_000, 1, "world"),
        planner_id: "planner-1".into(),
        voxel_size_m: 0.05,
        origin: Vector3::new(-1.975, -1.975, 0.025),
        dims: [80, 80, 50],
        occupied: vec![
            Voxel::new(0, 0, 0),
            Voxel::new(20, 51, 23),
            Voxel::new(21, 51, 23),
            Voxel::new(79, 79, 49),
        ],
        occupied_total: 6,
    }
}

pub fn world_state() -> WorldState {
    WorldState {
        header: Header::new(1_765_584_000_100_000_000, 2, "world"),
        scenario: "scenario1-one-obstacle".into(),
        seed: 17,
        step: 2,
        world_from_target: pose(-1.0, 2.1, 1.5, 0.0, 0.0, 0.5),
        target_velocity_m_per_s: Vector3::new(0.0, 0.3, -0.4),
        target_size_m: 0.1,
        obstacles: vec![Obstacle {
            id: 1,
            shape: ShapeKind::Capsule,
            size: Vector3::new(0.2, 0.6, 0.0),
            world_from_obstacle: pose(-0.4, 1.4, 1.2, 0.0, 0.0, 0.0),
            linear_velocity_m_per_s: Vector3::new(-1.0, 0.0, 0.0),
        }],
    }
}

/// Every sample of the current generation (`v2`), as (file name, encoded buffer).
pub fn all() -> Vec<(&'static str, Vec<u8>)> {
    vec![
        ("depth_frame.bin", depth_frame().encode()),
        ("marker_detections.bin", marker_detections().encode()),
        ("camera_info.bin", camera_info().encode()),
        ("joint_command.bin", joint_command().encode()),
        ("joint_state.bin", joint_state().encode()),
        ("planner_status.bin", planner_status().encode()),
        ("world_state.bin", world_state().encode()),
        ("occupancy_map.bin", occupancy_map().encode()),
    ]
}
