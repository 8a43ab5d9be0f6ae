//! A recorded source: a folder of 16-bit PNGs and its camera info file, played in order,
//! looping or stopping at the end; bad folders are refused at start with the reason.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

use edge_camera::inputs::{Inputs, SharedInputs};
use edge_camera::settings::{AtEnd, Settings, SourceKind};
use edge_camera::{Skip, build_camera};
use sightline_schemas::{CameraInfo, DepthFrame, MountKind, WireMessage};
use sightline_wire::{codec_from_wire, intrinsics_from_wire};

const INFO: &str = r#"
rate_hz = 15.0
depth_scale_m = 0.001
min_range_m = 0.2
max_range_m = 5.0
distortion_model = "none"
distortion = []

[intrinsics]
width = 32
height = 24
fx = 30.0
fy = 30.0
cx = 15.5
cy = 11.5

[mount.robot_link]
link = "camera_optical_frame"
translation_m = [0.0, 0.0, 0.02]
rotation_xyzw = [0.0, 0.0, 0.0, 2.0]
"#;

/// A fresh, empty folder for one test.
fn scratch(name: &str) -> PathBuf {
    static N: AtomicU32 = AtomicU32::new(0);
    let dir = std::env::temp_dir().join(format!(
        "edge-camera-{}-{}-{name}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_png(path: &Path, width: u32, height: u32, depth: png::BitDepth, pixels: &[u16]) {
    let mut encoder = png::Encoder::new(
        BufWriter::new(std::fs::File::create(path).unwrap()),
        width,
        height,
    );
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(depth);
    let bytes: Vec<u8> = match depth {
        png::BitDepth::Sixteen => pixels.iter().flat_map(|p| p.to_be_bytes()).collect(),
        _ => pixels.iter().map(|p| *p as u8).collect(),
    };
    encoder
        .write_header()
        .unwrap()
        .write_image_data(&bytes)
        .unwrap();
}

fn frame_pixels(i: u16) -> Vec<u16> {
    (0..32 * 24)
        .map(|p| {
            if p % 7 == 0 {
                0
            } else {
                500 + i * 100 + (p % 32) as u16
            }
        })
        .collect()
}

/// A recording of three frames; returns its folder.
fn recording(name: &str) -> PathBuf {
    let dir = scratch(name);
    std::fs::write(dir.join("camera_info.toml"), INFO).unwrap();
    // Written out of order: playback follows the names.
    for i in [2u16, 0, 1] {
        write_png(
            &dir.join(format!("frame_{i:04}.png")),
            32,
            24,
            png::BitDepth::Sixteen,
            &frame_pixels(i),
        );
    }
    std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
    dir
}

fn settings(dir: &Path, at_end: AtEnd) -> Settings {
    let mut s = Settings {
        camera_id: "replay".into(),
        ..Settings::default()
    };
    s.source.kind = SourceKind::Recorded;
    s.source.recorded.dir = dir.to_path_buf();
    s.source.recorded.at_end = at_end;
    s
}

fn played(buf: &[u8]) -> Vec<u16> {
    let frame = DepthFrame::decode(buf).unwrap();
    let k = intrinsics_from_wire(&frame.intrinsics);
    sightline_perception::decode(
        codec_from_wire(frame.codec),
        &frame.payload,
        k.pixel_count(),
    )
    .unwrap()
}

#[test]
fn frames_play_in_name_order_and_loop() {
    let dir = recording("loop");
    let mut camera = build_camera(&settings(&dir, AtEnd::Loop), Path::new(".")).unwrap();
    assert!(
        camera.joint_names().is_none(),
        "a recording needs no inputs"
    );
    let inputs = SharedInputs::new(Inputs::new(Vec::new()));
    for (tick, expected) in [0u16, 1, 2, 0, 1].into_iter().enumerate() {
        let now = 1_000 + tick as i64;
        let out = camera.tick(&inputs, now).unwrap();
        assert_eq!(played(&out.depth), frame_pixels(expected), "tick {tick}");
        assert_eq!(out.stamp_ns, now, "a recording is stamped at playback");
        assert!(out.markers.is_none());
    }
    let info = CameraInfo::decode(&camera.camera_info(5, 0).encode()).unwrap();
    assert!(
        (info.rate_hz - 15.0).abs() < 1e-6,
        "the recording's own rate"
    );
    assert_eq!(info.mount.kind, MountKind::RobotLink);
    assert_eq!(info.mount.parent_frame, "camera_optical_frame");
    assert!((info.mount.parent_from_camera.translation.z - 0.02).abs() < 1e-12);
    assert!(
        info.mount.parent_from_camera.rotation.angle() < 1e-12,
        "normalised"
    );
    assert_eq!((info.intrinsics.width, info.intrinsics.height), (32, 24));
}

#[test]
fn a_recording_that_stops_ends_after_its_last_frame() {
    let dir = recording("stop");
    let mut s = settings(&dir, AtEnd::Stop);
    s.rate_hz = 5.0;
    let mut camera = build_camera(&s, Path::new(".")).unwrap();
    assert!(
        (camera.description().rate_hz - 5.0).abs() < 1e-12,
        "--rate-hz overrides"
    );
    let inputs = SharedInputs::new(Inputs::new(Vec::new()));
    for _ in 0..3 {
        camera.tick(&inputs, 1).unwrap();
    }
    assert_eq!(camera.tick(&inputs, 2).unwrap_err(), Skip::EndOfRecording);
    assert_eq!(camera.tick(&inputs, 3).unwrap_err(), Skip::EndOfRecording);
}

#[test]
fn a_frame_spoiled_after_the_start_is_skipped_and_reported() {
    let dir = recording("spoiled");
    let mut camera = build_camera(&settings(&dir, AtEnd::Loop), Path::new(".")).unwrap();
    std::fs::write(dir.join("frame_0001.png"), b"no longer a png").unwrap();
    let inputs = SharedInputs::new(Inputs::new(Vec::new()));
    assert!(camera.tick(&inputs, 1).is_ok());
    let skip = camera.tick(&inputs, 2).unwrap_err();
    assert!(
        matches!(&skip, Skip::FrameUnreadable { reason } if reason.contains("frame_0001.png")),
        "{skip}"
    );
    assert_eq!(
        played(&camera.tick(&inputs, 3).unwrap().depth),
        frame_pixels(2)
    );
}

#[test]
fn bad_recordings_are_refused_with_the_reason() {
    let check = |dir: &Path, needle: &str| {
        let error = build_camera(&settings(dir, AtEnd::Loop), Path::new("."))
            .unwrap_err()
            .to_string();
        assert!(error.contains(needle), "{needle}: {error}");
    };
    check(Path::new("/nonexistent/recording"), "camera_info.toml");
    let empty = scratch("empty");
    std::fs::write(empty.join("camera_info.toml"), INFO).unwrap();
    check(&empty, "no .png frames");
    let wrong_size = recording("size");
    write_png(
        &wrong_size.join("frame_0003.png"),
        16,
        24,
        png::BitDepth::Sixteen,
        &vec![1; 16 * 24],
    );
    check(&wrong_size, "16x24");
    let eight_bit = recording("depth");
    write_png(
        &eight_bit.join("frame_0003.png"),
        32,
        24,
        png::BitDepth::Eight,
        &vec![1; 32 * 24],
    );
    check(&eight_bit, "not 16-bit greyscale");
    let bad_info = recording("info");
    std::fs::write(
        bad_info.join("camera_info.toml"),
        INFO.replace("rate_hz = 15.0", "rate_hz = 15.0\nshutter = 1"),
    )
    .unwrap();
    check(&bad_info, "shutter");
}
