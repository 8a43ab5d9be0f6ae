//! The committed golden buffers still decode to the values they were made from, so that a
//! schema change cannot silently break a running peer; a corrupted golden buffer is
//! refused with an error that names its message type. Every generation is kept and
//! checked: `v1` decodes with today's code into today's samples less the fields added
//! since.

use std::path::PathBuf;

use sightline_schemas::{
    CameraInfo, DepthFrame, JointCommand, JointState, MarkerDetections, OccupancyMap,
    PlannerStatus, WireMessage, WorldState, golden,
};

/// The current generation: what `golden::all()` encodes.
const CURRENT: &str = "v2";

fn golden_bytes_of(generation: &str, name: &str) -> Vec<u8> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("golden")
        .join(generation)
        .join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn golden_bytes(name: &str) -> Vec<u8> {
    golden_bytes_of(CURRENT, name)
}

fn check_in<M: WireMessage + PartialEq + std::fmt::Debug>(
    generation: &str,
    file: &str,
    expected: M,
) {
    let bytes = golden_bytes_of(generation, file);
    let decoded = M::decode(&bytes)
        .unwrap_or_else(|e| panic!("golden {generation}/{file} no longer decodes: {e}"));
    assert_eq!(
        decoded, expected,
        "golden {generation}/{file} decodes to different values"
    );
}

fn check<M: WireMessage + PartialEq + std::fmt::Debug>(file: &str, expected: M) {
    check_in(CURRENT, file, expected);
}

#[test]
fn golden_buffers_still_decode() {
    check("depth_frame.bin", golden::depth_frame());
    check("marker_detections.bin", golden::marker_detections());
    check("camera_info.bin", golden::camera_info());
    check("joint_command.bin", golden::joint_command());
    check("joint_state.bin", golden::joint_state());
    check("planner_status.bin", golden::planner_status());
    check("world_state.bin", golden::world_state());
    check("occupancy_map.bin", golden::occupancy_map());
}

#[test]
fn the_current_generation_is_what_the_samples_encode_to() {
    for (name, bytes) in golden::all() {
        assert_eq!(
            golden_bytes(name),
            bytes,
            "golden {CURRENT}/{name} differs from its sample's encoding: a new generation \
             is due (see sightline_schemas::golden)"
        );
    }
}

#[test]
fn the_v1_generation_still_decodes() {
    check_in("v1", "depth_frame.bin", golden::depth_frame());
    check_in("v1", "marker_detections.bin", golden::marker_detections());
    check_in("v1", "camera_info.bin", golden::camera_info());
    check_in("v1", "joint_command.bin", golden::joint_command());
    check_in("v1", "joint_state.bin", golden::joint_state());
    check_in("v1", "planner_status.bin", golden::planner_status_v1());
    check_in("v1", "world_state.bin", golden::world_state());
    // A status with the new poses left out is byte for byte what a v1 peer wrote.
    assert_eq!(
        golden::planner_status_v1().encode(),
        golden_bytes_of("v1", "planner_status.bin")
    );
}

fn corrupted_is_refused<M: WireMessage + std::fmt::Debug>(file: &str) {
    let original = golden_bytes(file);
    // Truncation, a broken root offset, and a broken vtable offset: each must fail with an
    // error that names the type.
    let mut cases: Vec<Vec<u8>> = vec![original[..original.len() / 2].to_vec()];
    let mut root = original.clone();
    root[0] = 0xff;
    root[1] = 0xff;
    cases.push(root);
    let mut vtable = original.clone();
    let root_offset =
        u32::from_le_bytes([original[0], original[1], original[2], original[3]]) as usize;
    vtable[root_offset] ^= 0x7f;
    vtable[root_offset + 1] ^= 0x7f;
    cases.push(vtable);
    for (i, bytes) in cases.iter().enumerate() {
        let error = M::decode(bytes).expect_err(&format!("corruption {i} of {file} was accepted"));
        assert_eq!(error.message_type(), M::NAME);
        assert!(error.to_string().starts_with(M::NAME), "{error}");
    }
}

#[test]
fn corrupted_golden_buffers_are_refused_naming_the_type() {
    corrupted_is_refused::<DepthFrame>("depth_frame.bin");
    corrupted_is_refused::<MarkerDetections>("marker_detections.bin");
    corrupted_is_refused::<CameraInfo>("camera_info.bin");
    corrupted_is_refused::<JointCommand>("joint_command.bin");
    corrupted_is_refused::<JointState>("joint_state.bin");
    corrupted_is_refused::<PlannerStatus>("planner_status.bin");
    corrupted_is_refused::<WorldState>("world_state.bin");
    corrupted_is_refused::<OccupancyMap>("occupancy_map.bin");
}
