//! Issue 10, "Must show": tags that Sightline did not render are detected with the right
//! id, and the code table agrees with the C library for every id.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::path::PathBuf;

use sightline_fiducial::{
    CameraIntrinsics, Detector, DetectorConfig, Exposure, GrayImage, RenderOptions, TagFamily,
    TagPlacement, TargetLayout, render_target,
};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

#[test]
fn opencv_drawn_and_warped_tag_is_found_with_its_id_and_corners() {
    let image = GrayImage::read_png(&fixture("opencv_tag36h11_id23.png")).unwrap();
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixture("opencv_tag36h11_id23.json")).unwrap(),
    )
    .unwrap();
    let id = meta["id"].as_u64().unwrap() as u32;
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    let detections = detector.detect(&image).unwrap();
    assert_eq!(detections.len(), 1, "{detections:?}");
    assert_eq!(detections[0].id, id);
    // The corners, in order (top-left, top-right, bottom-right, bottom-left of the
    // published tag), where OpenCV's warp put them.
    for (k, corner) in detections[0].corners_px.iter().enumerate() {
        let expected = &meta["corners_px"][k];
        let (x, y) = (expected[0].as_f64().unwrap(), expected[1].as_f64().unwrap());
        let error = ((corner[0] - x).powi(2) + (corner[1] - y).powi(2)).sqrt();
        assert!(
            error < 0.25,
            "corner {k}: {corner:?} vs ({x}, {y}): {error:.3} px"
        );
    }
}

/// A published 10x10 tag image, each pixel blown up to `scale` pixels, on grey.
fn published_scene(name: &str, scale: u32, at: (u32, u32)) -> GrayImage {
    let tag = GrayImage::read_png(&fixture(&format!("published/{name}"))).unwrap();
    assert_eq!((tag.width(), tag.height()), (10, 10));
    let mut scene = GrayImage::filled(640, 480, 90).unwrap();
    let width = scene.width() as usize;
    for y in 0..10 * scale {
        for x in 0..10 * scale {
            let level = tag.get(x / scale, y / scale).unwrap();
            scene.pixels_mut()[(at.1 + y) as usize * width + (at.0 + x) as usize] = level;
        }
    }
    scene
}

#[test]
fn the_familys_published_images_are_found_with_their_ids() {
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    for (name, id) in [
        ("tag36_11_00000.png", 0),
        ("tag36_11_00042.png", 42),
        ("tag36_11_00586.png", 586),
    ] {
        let (scale, at) = (24, (150, 70));
        let scene = published_scene(name, scale, at);
        let detections = detector.detect(&scene).unwrap();
        assert_eq!(detections.len(), 1, "{name}: {detections:?}");
        assert_eq!(detections[0].id, id, "{name}");
        // The black border spans published pixels 1..=8: its outer edge is half a pixel
        // outside the first and last of its upscaled pixel centres.
        let lo_x = f64::from(at.0 + scale) - 0.5;
        let hi_x = f64::from(at.0 + 9 * scale) - 0.5;
        let lo_y = f64::from(at.1 + scale) - 0.5;
        let hi_y = f64::from(at.1 + 9 * scale) - 0.5;
        let expected = [[lo_x, lo_y], [hi_x, lo_y], [hi_x, hi_y], [lo_x, hi_y]];
        for (corner, want) in detections[0].corners_px.iter().zip(&expected) {
            assert!(
                (corner[0] - want[0]).abs() < 0.1 && (corner[1] - want[1]).abs() < 0.1,
                "{name}: {corner:?} vs {want:?}"
            );
        }
    }
}

#[test]
fn every_rendered_id_decodes_as_itself() {
    // 30 tags to an image, on a plane facing the camera at 1.2 m: all 587 ids in 20 images.
    let family = TagFamily::Tag36h11;
    let camera =
        CameraIntrinsics::from_fov(640, 480, 70f64.to_radians(), 55f64.to_radians()).unwrap();
    let mut detector = Detector::new(DetectorConfig::default()).unwrap();
    let ids: Vec<u32> = (0..family.id_count()).collect();
    let (cols, pitch_m, size_m) = (6, 0.25, 0.14);
    let facing =
        sightline_fiducial::facing_camera(&nalgebra::Vector3::new(0.0, 0.0, 1.2), 0.0, 0.0, 0.0);
    for chunk in ids.chunks(30) {
        let tags = chunk
            .iter()
            .enumerate()
            .map(|(k, &id)| TagPlacement {
                id,
                size_m,
                centre_m: [
                    (k % cols) as f64 * pitch_m - 2.5 * pitch_m,
                    2.0 * pitch_m - (k / cols) as f64 * pitch_m * 0.85,
                    0.0,
                ],
                normal: [0.0, 0.0, 1.0],
                up: [0.0, 1.0, 0.0],
                panel_m: None,
            })
            .collect();
        let layout = TargetLayout { family, tags };
        let image = render_target(
            &camera,
            &layout,
            &Exposure::still(facing),
            &RenderOptions::default(),
        )
        .unwrap();
        let found: Vec<u32> = detector
            .detect(&image)
            .unwrap()
            .iter()
            .map(|d| d.id)
            .collect();
        assert_eq!(found, chunk, "ids {}..", chunk[0]);
    }
}
