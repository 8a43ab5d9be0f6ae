//! Detection per 640x480 frame (the paper's ArUco figure: about 2 ms), tag pose, fusion
//! and rendering. Run: `cargo bench -p sightline-fiducial --bench detect`, then
//! `python3 crates/fiducial/benches/summary.py` for medians and p99.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use sightline_fiducial::{
    CameraIntrinsics, Detector, DetectorConfig, Exposure, GrayImage, PoseConfig, RenderOptions,
    TargetLayout, estimate_tag_pose, estimate_target_pose, facing_camera, render_target,
};

fn camera() -> CameraIntrinsics {
    CameraIntrinsics::from_fov(640, 480, 70f64.to_radians(), 55f64.to_radians()).unwrap()
}

/// The 0.2 m cube with 0.16 m tags at 1 m (the paper's desired distance), turned so that
/// three faces show, rendered with the default blur, noise and lighting.
fn cube_frame() -> (TargetLayout, GrayImage) {
    let layout = TargetLayout::cube(0.2, 0.16, [0, 1, 2, 3, 4, 5]).unwrap();
    let camera_from_target = facing_camera(&Vector3::new(0.05, -0.03, 1.0), 0.9, 0.8, 0.3);
    let image = render_target(
        &camera(),
        &layout,
        &Exposure::still(camera_from_target),
        &RenderOptions::default(),
    )
    .unwrap();
    (layout, image)
}

fn bench_detect(c: &mut Criterion) {
    let (_, frame) = cube_frame();
    let empty = {
        let layout = TargetLayout::cube(0.2, 0.16, [0, 1, 2, 3, 4, 5]).unwrap();
        let away = Exposure::still(nalgebra::Isometry3::translation(0.0, 0.0, -2.0));
        render_target(&camera(), &layout, &away, &RenderOptions::default()).unwrap()
    };
    let mut group = c.benchmark_group("detect_640x480");
    for (name, decimation) in [
        ("decimation_2", 2.0f32),
        ("decimation_1.5", 1.5),
        ("decimation_1", 1.0),
    ] {
        let mut detector = Detector::new(DetectorConfig {
            decimation,
            ..DetectorConfig::default()
        })
        .unwrap();
        assert_eq!(detector.detect(&frame).unwrap().len(), 3, "{name}");
        group.bench_function(format!("cube_1m/{name}"), |b| {
            b.iter(|| detector.detect(black_box(&frame)).unwrap())
        });
    }
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    group.bench_function("no_tag/decimation_2", |b| {
        b.iter(|| detector.detect(black_box(&empty)).unwrap())
    });
    let mut library_corners = Detector::new(DetectorConfig {
        corner_refinement_rounds: 0,
        ..DetectorConfig::default()
    })
    .unwrap();
    group.bench_function("cube_1m/decimation_2_library_corners_only", |b| {
        b.iter(|| library_corners.detect(black_box(&frame)).unwrap())
    });
    group.finish();
}

fn bench_pose(c: &mut Criterion) {
    let (layout, frame) = cube_frame();
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    let detections = detector.detect(&frame).unwrap();
    let config = PoseConfig::default();
    let camera = camera();
    let mut group = c.benchmark_group("pose");
    group.bench_function("one_tag", |b| {
        b.iter(|| {
            estimate_tag_pose(
                &camera,
                black_box(&detections[0].corners_px),
                0.16,
                None,
                &config,
            )
            .unwrap()
        })
    });
    group.bench_function("cube_three_tags", |b| {
        b.iter(|| {
            estimate_target_pose(&camera, &layout, black_box(&detections), None, &config).unwrap()
        })
    });
    group.finish();
}

fn bench_render(c: &mut Criterion) {
    let layout = TargetLayout::cube(0.2, 0.16, [0, 1, 2, 3, 4, 5]).unwrap();
    let camera = camera();
    let mut group = c.benchmark_group("render_640x480");
    for (name, distance) in [("cube_1m", 1.0), ("cube_0.4m", 0.4)] {
        let pose = facing_camera(&Vector3::new(0.0, 0.0, distance), 0.9, 0.8, 0.3);
        group.bench_function(name, |b| {
            b.iter(|| {
                render_target(
                    &camera,
                    &layout,
                    &Exposure::still(pose),
                    &RenderOptions::default(),
                )
                .unwrap()
            })
        });
    }
    let start = facing_camera(&Vector3::new(0.0, 0.0, 1.0), 0.9, 0.8, 0.3);
    let end = facing_camera(&Vector3::new(0.03, 0.0, 1.0), 0.9, 0.8, 0.35);
    group.bench_function("cube_1m_motion_8_samples", |b| {
        b.iter(|| {
            let exposure = Exposure {
                camera_from_target: start,
                camera_from_target_at_end: Some(end),
            };
            render_target(&camera, &layout, &exposure, &RenderOptions::default()).unwrap()
        })
    });
    group.finish();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(100)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_detect, bench_pose, bench_render
}
criterion_main!(benches);
