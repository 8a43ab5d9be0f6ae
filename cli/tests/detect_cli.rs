//! `sightline detect`, run as the real binary: a foreign tag image, a rendered cube with a
//! layout, and bad input (exit status 2, a clear message, no panic).

mod common;

use std::path::{Path, PathBuf};

use common::{expect_success, sightline};

use sightline_fiducial::{
    CameraIntrinsics, Exposure, RenderOptions, TargetLayout, facing_camera, render_target,
};

fn fixture() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../crates/fiducial/fixtures/opencv_tag36h11_id23.png")
        .display()
        .to_string()
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("detect_cli_{name}"));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

const INTRINSICS: [&str; 8] = [
    "--fx", "457", "--fy", "462", "--cx", "319.5", "--cy", "239.5",
];

#[test]
fn a_foreign_tag_image_prints_its_id_corners_and_pose_as_json() {
    let image = fixture();
    let mut args = vec!["detect", "--image", &image, "--tag-size", "0.16", "--json"];
    args.extend(INTRINSICS);
    let out = sightline(&args);
    expect_success(&out);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let tags = report["tags"].as_array().expect("tags");
    assert_eq!(tags.len(), 1);
    assert_eq!(tags[0]["id"], 23);
    assert_eq!(tags[0]["corners_px"].as_array().map(Vec::len), Some(4));
    assert!(
        tags[0]["pose"]["distance_m"]
            .as_f64()
            .is_some_and(|d| d > 0.2 && d < 0.8)
    );

    let mut args = vec!["detect", "--image", &image, "--tag-size", "0.16"];
    args.extend(INTRINSICS);
    let out = sightline(&args);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("tag  23"));
}

#[test]
fn a_rendered_cube_with_its_layout_gives_the_target_pose() {
    let dir = scratch("cube");
    let camera = CameraIntrinsics::new(457.0, 462.0, 319.5, 239.5, 640, 480).expect("camera");
    let layout = TargetLayout::cube(0.2, 0.16, [0, 1, 2, 3, 4, 5]).expect("layout");
    let truth = facing_camera(&nalgebra::Vector3::new(0.05, 0.0, 1.0), 0.8, 0.7, 0.2);
    let image = render_target(
        &camera,
        &layout,
        &Exposure::still(truth),
        &RenderOptions::default(),
    )
    .expect("render");
    let image_path = dir.join("cube.png");
    image.write_png(&image_path).expect("write png");
    let layout_path = dir.join("cube.toml");
    std::fs::write(&layout_path, toml::to_string(&layout).expect("toml")).expect("write layout");
    let (image_arg, layout_arg) = (
        image_path.display().to_string(),
        layout_path.display().to_string(),
    );
    let mut args = vec![
        "detect",
        "--image",
        &image_arg,
        "--tag-size",
        "0.16",
        "--layout",
        &layout_arg,
        "--json",
    ];
    args.extend(INTRINSICS);
    let out = sightline(&args);
    expect_success(&out);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let t = &report["target"]["translation_m"];
    let found: Vec<f64> = (0..3).map(|k| t[k].as_f64().expect("number")).collect();
    let want = truth.translation.vector;
    let error =
        ((found[0] - want.x).powi(2) + (found[1] - want.y).powi(2) + (found[2] - want.z).powi(2))
            .sqrt();
    assert!(error < 0.01, "target at {found:?}, truth {want:?}");
    assert!(
        report["target"]["tag_ids"]
            .as_array()
            .is_some_and(|ids| ids.len() >= 2)
    );
}

#[test]
fn bad_input_exits_2_with_a_message() {
    let dir = scratch("bad");
    let image = fixture();
    let garbage = dir.join("garbage.png");
    std::fs::write(&garbage, b"definitely not a png").expect("write");
    let garbage = garbage.display().to_string();
    let deep = dir.join("deep.png");
    {
        let file = std::fs::File::create(&deep).expect("create");
        let mut encoder = png::Encoder::new(file, 4, 4);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Sixteen);
        let mut writer = encoder.write_header().expect("header");
        writer.write_image_data(&[0u8; 32]).expect("data");
    }
    let deep = deep.display().to_string();
    let bad_layout = dir.join("layout.toml");
    std::fs::write(&bad_layout, "[[tags]]\nid = 1\nsize_m = 0.1\ncolour = 3\n").expect("write");
    let bad_layout = bad_layout.display().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--image", "/nonexistent/x.png", "--tag-size", "0.1"],
            "cannot read",
        ),
        (vec!["--image", &garbage, "--tag-size", "0.1"], "PNG"),
        (vec!["--image", &deep, "--tag-size", "0.1"], "16 bits"),
        (vec!["--image", &image, "--tag-size", "-1"], "tag-size"),
        (vec!["--image", &image, "--tag-size", "NaN"], "tag-size"),
        (
            vec![
                "--image",
                &image,
                "--tag-size",
                "0.1",
                "--layout",
                &bad_layout,
            ],
            "layout",
        ),
    ];
    for (extra, message) in cases {
        let mut args = vec!["detect"];
        args.extend(extra.iter().copied());
        args.extend(INTRINSICS);
        let out = sightline(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {stderr}");
        assert!(stderr.contains(message), "{extra:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{extra:?}: {stderr}");
    }
    for (flag, value, message) in [
        ("--fx", "0", "fx_px"),
        ("--cy", "inf", "cy_px"),
        ("--fy", "1e12", "fy_px"),
    ] {
        let mut args = vec!["detect", "--image", &image, "--tag-size", "0.1"];
        let mut intrinsics = INTRINSICS.to_vec();
        let k = intrinsics.iter().position(|a| *a == flag).expect("flag") + 1;
        intrinsics[k] = value;
        args.extend(intrinsics);
        let out = sightline(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flag} {value}: {stderr}");
        assert!(stderr.contains(message), "{flag} {value}: {stderr}");
    }
}
