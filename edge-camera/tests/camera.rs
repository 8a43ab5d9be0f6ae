//! The camera without the network: a simulated camera fed the lock-step simulator's world
//! renders exactly the simulator's frame; its detections are the simulator's; stamps,
//! clock offset, codecs and staleness behave as documented.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use edge_camera::inputs::{Inputs, SharedInputs};
use edge_camera::settings::{MarkerMode, Settings};
use edge_camera::{Skip, build_camera};
use sightline_perception::DepthCodec;
use sightline_schemas::{
    CameraInfo, DepthFrame, Header, JointState, MarkerDetections, MarkerFamily, MountKind,
    WireMessage,
};
use sightline_sim::{Case, ScenarioFile, SimOptions, Simulation};
use sightline_wire::sim::world_state_from_world;
use sightline_wire::{WORLD_FRAME, codec_from_wire, intrinsics_from_wire};

const T0_NS: i64 = 1_700_000_000_000_000_000;

fn settings(camera: &str) -> Settings {
    Settings {
        camera_id: camera.into(),
        ..Settings::default()
    }
}

fn joint_state(sim: &Simulation, stamp_ns: i64) -> Vec<u8> {
    let names = sim.model().dof_names();
    JointState::at_rest(
        Header::new(stamp_ns, 0, "iiwa_link_0"),
        "iiwa",
        names,
        sim.joint_positions().to_vec(),
    )
    .encode()
}

/// Inputs holding the simulator's world at t = 0 and its initial joints, both at `T0_NS`.
fn inputs_from(sim: &Simulation, joint_names: Vec<String>) -> SharedInputs {
    let mut inputs = Inputs::new(joint_names);
    let state = world_state_from_world(
        sim.world(),
        Header::new(T0_NS, 0, WORLD_FRAME),
        &sim.case().name(),
        sim.seed(),
        0,
    );
    inputs.on_world_state(&state.encode(), T0_NS).unwrap();
    inputs
        .on_joint_state(&joint_state(sim, T0_NS), T0_NS)
        .unwrap();
    SharedInputs::new(inputs)
}

fn decode_depth(buf: &[u8]) -> (DepthFrame, Vec<u16>) {
    let frame = DepthFrame::decode(buf).expect("a valid DepthFrame");
    let k = intrinsics_from_wire(&frame.intrinsics);
    let pixels = sightline_perception::decode(
        codec_from_wire(frame.codec),
        &frame.payload,
        k.pixel_count(),
    )
    .expect("the payload decodes");
    (frame, pixels)
}

#[test]
fn a_simulated_camera_renders_exactly_the_simulators_frame_of_the_same_world() {
    let file = ScenarioFile::paper();
    for (index, id) in [(0usize, "wrist"), (1, "external")] {
        for codec in DepthCodec::ALL {
            let mut sim = Simulation::new(
                &file,
                Case::Scenario1 { obstacles: 2 },
                7,
                SimOptions::default(),
            )
            .unwrap();
            let mut s = settings(id);
            s.codec = codec;
            let mut camera = build_camera(&s, std::path::Path::new(".")).unwrap();
            let inputs = inputs_from(&sim, camera.joint_names().unwrap());
            let out = camera.tick(&inputs, T0_NS + 1_000_000).unwrap();
            let (frame, pixels) = decode_depth(&out.depth);
            let expected = sim.render_camera(index).pixels().to_vec();
            assert_eq!(frame.camera_id, id);
            assert_eq!(
                frame.header.stamp_ns, T0_NS,
                "stamped with the world state's time"
            );
            assert_eq!(codec_from_wire(frame.codec), codec);
            assert!(
                pixels == expected,
                "{id}/{codec}: {} of {} pixels differ",
                pixels.iter().zip(&expected).filter(|(a, b)| a != b).count(),
                pixels.len()
            );
            // The picture has content: the arm, the floor, the target.
            let valid = pixels.iter().filter(|p| **p > 0).count();
            assert!(valid > pixels.len() / 4, "{id}: only {valid} valid pixels");
        }
    }
}

#[test]
fn the_wrist_cameras_detection_is_the_simulators_and_the_external_one_detects_nothing() {
    let file = ScenarioFile::paper();
    let mut sim = Simulation::new(&file, Case::Scenario2Stop, 3, SimOptions::default()).unwrap();
    let mut wrist = build_camera(&settings("wrist"), std::path::Path::new(".")).unwrap();
    let inputs = inputs_from(&sim, wrist.joint_names().unwrap());
    let out = wrist.tick(&inputs, T0_NS).unwrap();
    let detections =
        MarkerDetections::decode(out.markers.as_ref().expect("the wrist detects")).unwrap();
    let expected = sim.observe().unwrap().detection.detection.clone();
    assert!(expected.target_found, "the start pose sees the target");
    assert_eq!(
        detections.camera_from_target,
        Some(expected.camera_from_target)
    );
    let ids: Vec<u32> = detections.markers.iter().map(|m| m.id).collect();
    assert_eq!(ids, expected.face_ids().collect::<Vec<_>>());
    assert_eq!(detections.header.stamp_ns, T0_NS);
    assert_eq!(detections.header.seq, out.seq);

    let mut external = build_camera(&settings("external"), std::path::Path::new(".")).unwrap();
    assert!(external.tick(&inputs, T0_NS).unwrap().markers.is_none());
    let mut forced = settings("external");
    forced.source.sim.markers = MarkerMode::Geometric;
    let mut forced = build_camera(&forced, std::path::Path::new(".")).unwrap();
    assert!(forced.tick(&inputs, T0_NS).unwrap().markers.is_some());
}

#[test]
fn rendered_mode_publishes_the_tags_read_with_corners_and_reprojection_errors() {
    let file = ScenarioFile::paper();
    let options = SimOptions {
        detection: sightline_sim::DetectionMode::Rendered,
        ..SimOptions::default()
    };
    let mut sim = Simulation::new(&file, Case::Scenario2Stop, 3, options).unwrap();
    let mut s = settings("wrist");
    s.source.sim.markers = MarkerMode::Rendered;
    let mut wrist = build_camera(&s, std::path::Path::new(".")).unwrap();
    let inputs = inputs_from(&sim, wrist.joint_names().unwrap());
    let out = wrist.tick(&inputs, T0_NS).unwrap();
    let detections =
        MarkerDetections::decode(out.markers.as_ref().expect("the wrist detects")).unwrap();
    // The start pose looks squarely at the cube's -y face from 1 m: its tag (id 3) is read.
    let pose = detections.camera_from_target.expect("the target is found");
    assert_eq!(detections.markers.len(), 1, "{:?}", detections.markers);
    let marker = &detections.markers[0];
    assert_eq!(marker.id, 3);
    assert_eq!(marker.family, MarkerFamily::AprilTag36h11);
    assert!(
        marker.reprojection_error_px > 0.0 && marker.reprojection_error_px < 1.0,
        "{}",
        marker.reprojection_error_px
    );
    // The corners are the tag's in the image: a square about fx * 0.064 m / 0.96 m wide
    // around the image centre, not a projection of the fused pose.
    let k = intrinsics_from_wire(&wrist.camera_info(T0_NS, 0).intrinsics);
    let side = (marker.corners_px[1][0] - marker.corners_px[0][0]).abs();
    assert!((side - k.fx * 0.064 / 0.96).abs() < 1.5, "{side}");
    assert!(detections.detect_us > 0.0);
    // The same detection as the lock-step simulator's rendered one, for the same world.
    let expected = sim.observe().unwrap().detection.detection.clone();
    assert!(expected.target_found);
    assert!(
        (pose.translation.vector - expected.camera_from_target.translation.vector).norm() < 1e-9
    );
    let truth = sim.world_from_wrist_camera().inverse() * sim.world().target.position_in_world;
    assert!((pose.translation.vector - truth.coords).norm() < 0.01);
}

#[test]
fn the_clock_offset_shifts_every_stamp_and_nothing_else() {
    let file = ScenarioFile::paper();
    let mut sim = Simulation::new(&file, Case::Scenario2Stop, 0, SimOptions::default()).unwrap();
    let mut s = settings("wrist");
    s.clock_offset_ms = 200;
    let mut camera = build_camera(&s, std::path::Path::new(".")).unwrap();
    let inputs = inputs_from(&sim, camera.joint_names().unwrap());
    let out = camera.tick(&inputs, T0_NS).unwrap();
    let (frame, pixels) = decode_depth(&out.depth);
    assert_eq!(frame.header.stamp_ns, T0_NS + 200_000_000);
    let markers = MarkerDetections::decode(&out.markers.unwrap()).unwrap();
    assert_eq!(markers.header.stamp_ns, T0_NS + 200_000_000);
    assert_eq!(pixels, sim.render_camera(0).pixels());
    let info = camera.camera_info(T0_NS, 0);
    assert_eq!(info.header.stamp_ns, T0_NS + 200_000_000);
    s.clock_offset_ms = -200;
    let mut early = build_camera(&s, std::path::Path::new(".")).unwrap();
    let out = early.tick(&inputs, T0_NS).unwrap();
    assert_eq!(
        DepthFrame::decode(&out.depth).unwrap().header.stamp_ns,
        T0_NS - 200_000_000
    );
}

#[test]
fn camera_info_gives_the_intrinsics_and_the_mount() {
    let wrist = build_camera(&settings("wrist"), std::path::Path::new(".")).unwrap();
    let info = CameraInfo::decode(&wrist.camera_info(T0_NS, 4).encode()).unwrap();
    assert_eq!(info.camera_id, "wrist");
    assert_eq!(info.header.seq, 4);
    assert_eq!((info.intrinsics.width, info.intrinsics.height), (640, 480));
    assert_eq!(info.mount.kind, MountKind::RobotLink);
    assert_eq!(info.mount.parent_frame, "camera_optical_frame");
    assert!((info.rate_hz - 20.0).abs() < 1e-6);
    assert!((info.min_range_m - 0.25).abs() < 1e-6 && (info.max_range_m - 6.0).abs() < 1e-6);
    let external = build_camera(&settings("external"), std::path::Path::new(".")).unwrap();
    let info = CameraInfo::decode(&external.camera_info(T0_NS, 0).encode()).unwrap();
    assert_eq!(info.mount.kind, MountKind::World);
    assert_eq!(info.mount.parent_frame, "world");
    let t = info.mount.parent_from_camera.translation.vector;
    assert!((t - nalgebra::Vector3::new(0.6, 1.3, 2.0)).norm() < 1e-9);
}

#[test]
fn without_inputs_or_with_stale_ones_the_camera_publishes_nothing_and_says_why() {
    let file = ScenarioFile::paper();
    let sim = Simulation::new(&file, Case::Scenario2Stop, 0, SimOptions::default()).unwrap();
    let mut camera = build_camera(&settings("wrist"), std::path::Path::new(".")).unwrap();
    let names = camera.joint_names().unwrap();
    let empty = SharedInputs::new(Inputs::new(names.clone()));
    assert_eq!(camera.tick(&empty, T0_NS).unwrap_err(), Skip::NoWorldState);
    let inputs = inputs_from(&sim, names);
    assert!(camera.tick(&inputs, T0_NS).is_ok());
    // A second later nothing new has come: both inputs are stale.
    assert!(matches!(
        camera.tick(&inputs, T0_NS + 1_000_000_000),
        Err(Skip::WorldStale { .. })
    ));
    let c = camera.counters();
    assert_eq!((c.frames, c.skipped), (1, 2));
}

#[test]
fn unknown_scenario_cameras_and_missing_scenario_files_are_errors() {
    let mut s = settings("wrist");
    s.source.sim.scenario_camera = "belly".into();
    let error = build_camera(&s, std::path::Path::new("."))
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("belly") && error.contains("wrist"),
        "{error}"
    );
    let mut s = settings("wrist");
    s.source.sim.scenario = "/nonexistent/scenario.toml".into();
    let error = build_camera(&s, std::path::Path::new("."))
        .unwrap_err()
        .to_string();
    assert!(error.contains("/nonexistent/scenario.toml"), "{error}");
}
