//! Every message type survives encode → decode unchanged, and the typed wrappers refuse
//! values that the validation rules forbid.

use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};
use sightline_schemas::{
    AnyMessage, CameraInfo, DepthCodec, DepthFrame, JointCommand, JointState, MarkerDetections,
    OccupancyMap, PlannerStatus, Voxel, WireError, WireMessage, WorldState, golden,
};

fn roundtrip<M: WireMessage + PartialEq + std::fmt::Debug + Clone>(message: M) {
    let bytes = message.encode();
    assert_eq!(&bytes[4..8], M::IDENTIFIER.as_bytes());
    let back = M::decode(&bytes).unwrap_or_else(|e| panic!("{} did not decode: {e}", M::NAME));
    assert_eq!(back, message);
    let mut fbb = flatbuffers::FlatBufferBuilder::new();
    assert_eq!(message.encode_with(&mut fbb), bytes.as_slice());
}

#[test]
fn every_message_type_round_trips() {
    roundtrip(golden::depth_frame());
    roundtrip(golden::marker_detections());
    roundtrip(golden::camera_info());
    roundtrip(golden::joint_command());
    roundtrip(golden::joint_state());
    roundtrip(golden::planner_status());
    roundtrip(golden::world_state());
    roundtrip(golden::occupancy_map());
}

#[test]
fn optional_parts_round_trip() {
    let mut detections = golden::marker_detections();
    detections.camera_from_target = None;
    detections.markers.clear();
    roundtrip(detections);
    let mut world = golden::world_state();
    world.obstacles.clear();
    roundtrip(world);
    roundtrip(golden::planner_status_v1());
    let mut status = golden::planner_status();
    status.world_from_target = None;
    roundtrip(status);
    let mut map = golden::occupancy_map();
    map.occupied.clear();
    map.occupied_total = 0;
    roundtrip(map);
    for codec in DepthCodec::ALL {
        let mut frame = golden::depth_frame();
        frame.codec = *codec;
        roundtrip(frame);
    }
}

#[test]
fn any_message_tells_types_apart() {
    for (name, bytes) in golden::all() {
        let any = AnyMessage::decode(&bytes).unwrap();
        let expected = match any {
            AnyMessage::DepthFrame(_) => "depth_frame.bin",
            AnyMessage::MarkerDetections(_) => "marker_detections.bin",
            AnyMessage::CameraInfo(_) => "camera_info.bin",
            AnyMessage::JointCommand(_) => "joint_command.bin",
            AnyMessage::JointState(_) => "joint_state.bin",
            AnyMessage::PlannerStatus(_) => "planner_status.bin",
            AnyMessage::WorldState(_) => "world_state.bin",
            AnyMessage::OccupancyMap(_) => "occupancy_map.bin",
        };
        assert_eq!(name, expected);
    }
    assert!(AnyMessage::decode(b"not a flatbuffer").is_err());
}

fn invalid_field<M: WireMessage + std::fmt::Debug>(bytes: &[u8]) -> String {
    match M::decode(bytes) {
        Err(WireError::Invalid { message, field, .. }) => {
            assert_eq!(message, M::NAME);
            field
        }
        other => panic!("expected an Invalid error, got {other:?}"),
    }
}

#[test]
fn non_finite_numbers_are_refused_with_the_field_named() {
    let mut command = golden::joint_command();
    command.positions[3] = f64::NAN;
    assert_eq!(
        invalid_field::<JointCommand>(&command.encode()),
        "positions[3]"
    );

    let mut command = golden::joint_command();
    command.velocities[0] = f64::INFINITY;
    assert_eq!(
        invalid_field::<JointCommand>(&command.encode()),
        "velocities[0]"
    );

    let mut state = golden::joint_state();
    state.positions[6] = f64::NEG_INFINITY;
    assert_eq!(invalid_field::<JointState>(&state.encode()), "positions[6]");

    let mut status = golden::planner_status();
    status.terms.f_col = f64::NAN;
    assert_eq!(
        invalid_field::<PlannerStatus>(&status.encode()),
        "terms.f_col"
    );

    let mut frame = golden::depth_frame();
    frame.depth_scale_m = f64::NAN;
    assert_eq!(
        invalid_field::<DepthFrame>(&frame.encode()),
        "depth_scale_m"
    );

    let mut world = golden::world_state();
    world.obstacles[0].linear_velocity_m_per_s.y = f64::NAN;
    assert_eq!(
        invalid_field::<WorldState>(&world.encode()),
        "obstacles[0].linear_velocity_m_per_s.y"
    );
}

#[test]
fn inconsistent_lengths_are_refused() {
    let mut command = golden::joint_command();
    command.positions.pop();
    assert_eq!(
        invalid_field::<JointCommand>(&command.encode()),
        "positions"
    );

    let mut command = golden::joint_command();
    command.joint_names[2] = command.joint_names[1].clone();
    assert_eq!(
        invalid_field::<JointCommand>(&command.encode()),
        "joint_names[2]"
    );

    let mut command = golden::joint_command();
    command.joint_names.clear();
    command.positions.clear();
    command.velocities.clear();
    assert_eq!(
        invalid_field::<JointCommand>(&command.encode()),
        "joint_names"
    );

    let mut frame = golden::depth_frame();
    frame.payload.pop();
    assert_eq!(invalid_field::<DepthFrame>(&frame.encode()), "payload");

    let mut frame = golden::depth_frame();
    frame.codec = DepthCodec::Rvl;
    frame.payload = vec![0; DepthFrame::max_payload_len(12) + 1];
    assert_eq!(invalid_field::<DepthFrame>(&frame.encode()), "payload");

    let mut frame = golden::depth_frame();
    frame.intrinsics.width = 0;
    assert_eq!(
        invalid_field::<DepthFrame>(&frame.encode()),
        "intrinsics.width"
    );
}

#[test]
fn non_unit_quaternions_are_refused() {
    let mut world = golden::world_state();
    // A quaternion of norm 2 cannot be built through UnitQuaternion, so build the pose's
    // rotation unchecked, as a faulty peer would send it.
    world.world_from_target.rotation =
        UnitQuaternion::new_unchecked(Quaternion::new(2.0, 0.0, 0.0, 0.0));
    assert_eq!(
        invalid_field::<WorldState>(&world.encode()),
        "world_from_target.orientation"
    );

    let mut detections = golden::marker_detections();
    detections.markers[0].camera_from_marker.rotation =
        UnitQuaternion::new_unchecked(Quaternion::new(0.0, 0.0, 0.0, 0.0));
    assert_eq!(
        invalid_field::<MarkerDetections>(&detections.encode()),
        "markers[0].camera_from_marker.orientation"
    );
}

#[test]
fn nearly_unit_quaternions_are_renormalised() {
    let mut info = golden::camera_info();
    let q = *info.mount.parent_from_camera.rotation.quaternion() * 1.0005;
    info.mount.parent_from_camera.rotation = UnitQuaternion::new_unchecked(q);
    let back = CameraInfo::decode(&info.encode()).unwrap();
    assert!((back.mount.parent_from_camera.rotation.quaternion().norm() - 1.0).abs() < 1e-12);
}

#[test]
fn bad_identifiers_are_refused() {
    let mut command = golden::joint_command();
    command.planner_id = "planner/*".into();
    assert_eq!(
        invalid_field::<JointCommand>(&command.encode()),
        "planner_id"
    );
    let mut frame = golden::depth_frame();
    frame.camera_id = String::new();
    assert_eq!(invalid_field::<DepthFrame>(&frame.encode()), "camera_id");
}

#[test]
fn a_buffer_of_another_type_is_refused_by_identifier() {
    let bytes = golden::joint_state().encode();
    match JointCommand::decode(&bytes) {
        Err(WireError::WrongIdentifier {
            message,
            expected,
            found,
        }) => {
            assert_eq!(message, "JointCommand");
            assert_eq!(expected, "SLJC");
            assert_eq!(found, "SLJS");
        }
        other => panic!("expected WrongIdentifier, got {other:?}"),
    }
}

#[test]
fn oversized_buffers_are_refused_before_verification() {
    let bytes = vec![0u8; JointCommand::MAX_BYTES + 1];
    assert!(matches!(
        JointCommand::decode(&bytes),
        Err(WireError::TooLarge { .. })
    ));
}

#[test]
fn occupancy_maps_are_checked_against_their_grid() {
    let mut map = golden::occupancy_map();
    map.occupied[1].y = 80;
    assert_eq!(
        invalid_field::<OccupancyMap>(&map.encode()),
        "occupied[1].y"
    );

    let mut map = golden::occupancy_map();
    map.dims[2] = 0;
    assert_eq!(invalid_field::<OccupancyMap>(&map.encode()), "dims[2]");

    let mut map = golden::occupancy_map();
    map.dims[0] = OccupancyMap::MAX_DIM + 1;
    assert_eq!(invalid_field::<OccupancyMap>(&map.encode()), "dims[0]");

    let mut map = golden::occupancy_map();
    map.occupied_total = 3;
    assert_eq!(
        invalid_field::<OccupancyMap>(&map.encode()),
        "occupied_total"
    );

    let mut map = golden::occupancy_map();
    map.dims = [2, 2, 2];
    map.occupied = vec![Voxel::new(1, 1, 1)];
    map.occupied_total = 9;
    assert_eq!(
        invalid_field::<OccupancyMap>(&map.encode()),
        "occupied_total"
    );

    for size in [0.0, -0.05, f64::NAN, f64::INFINITY] {
        let mut map = golden::occupancy_map();
        map.voxel_size_m = size;
        assert_eq!(invalid_field::<OccupancyMap>(&map.encode()), "voxel_size_m");
    }

    let mut map = golden::occupancy_map();
    map.origin.z = f64::NAN;
    assert_eq!(invalid_field::<OccupancyMap>(&map.encode()), "origin.z");

    let mut map = golden::occupancy_map();
    map.planner_id = "a/b".into();
    assert_eq!(invalid_field::<OccupancyMap>(&map.encode()), "planner_id");
}

#[test]
fn the_largest_occupancy_map_fits_and_one_more_voxel_is_refused() {
    let mut map = golden::occupancy_map();
    map.dims = [256, 256, 256];
    map.occupied = (0..OccupancyMap::MAX_VOXELS)
        .map(|i| Voxel::new((i % 256) as u16, (i / 256) as u16, 7))
        .collect();
    map.occupied_total = u32::MAX >> 8;
    let bytes = map.encode();
    assert!(
        bytes.len() <= OccupancyMap::MAX_BYTES,
        "{} bytes",
        bytes.len()
    );
    assert_eq!(OccupancyMap::decode(&bytes).unwrap(), map);

    map.occupied.push(Voxel::new(0, 0, 8));
    assert_eq!(invalid_field::<OccupancyMap>(&map.encode()), "occupied");
}

#[test]
fn voxel_centres_are_in_the_world() {
    let map = golden::occupancy_map();
    let centres: Vec<Point3<f64>> = map.voxel_centres().collect();
    assert_eq!(centres.len(), map.occupied.len());
    assert_eq!(centres[0], Point3::from(map.origin));
    let expected = Point3::new(
        -1.975 + 20.0 * 0.05,
        -1.975 + 51.0 * 0.05,
        0.025 + 23.0 * 0.05,
    );
    assert!((centres[1] - expected).norm() < 1e-12, "{}", centres[1]);
    assert!((centres[2] - centres[1] - Vector3::new(0.05, 0.0, 0.0)).norm() < 1e-12);
    assert!(!map.is_complete());
}

#[test]
fn planner_status_poses_are_validated() {
    let mut status = golden::planner_status();
    if let Some(goal) = status.world_from_camera_goal.as_mut() {
        goal.rotation = UnitQuaternion::new_unchecked(Quaternion::new(0.5, 0.0, 0.0, 0.0));
    }
    assert_eq!(
        invalid_field::<PlannerStatus>(&status.encode()),
        "world_from_camera_goal.orientation"
    );
    let mut status = golden::planner_status();
    if let Some(target) = status.world_from_target.as_mut() {
        target.translation.vector.x = f64::NAN;
    }
    assert_eq!(
        invalid_field::<PlannerStatus>(&status.encode()),
        "world_from_target.position.x"
    );
}
