//! `sightline codec bench`: reports every codec on a 16-bit depth PNG, lossless, and
//! refuses files that are not 16-bit depth images.

#![allow(clippy::unwrap_used)] // test helpers: a panic is a failed test

mod common;

use std::path::PathBuf;

use common::{expect_success, sightline};

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/depth_room_160x120.png")
}

#[test]
fn bench_reports_every_codec_lossless_as_json() {
    let fixture = fixture();
    let out = sightline(&[
        "codec",
        "bench",
        fixture.to_str().unwrap(),
        "--json",
        "--repeat",
        "3",
    ]);
    expect_success(&out);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let file = &report["files"][0];
    assert_eq!(
        (file["width"].as_u64(), file["height"].as_u64()),
        (Some(160), Some(120))
    );
    let codecs = file["codecs"].as_array().unwrap();
    let names: Vec<_> = codecs
        .iter()
        .map(|c| c["codec"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["raw", "rvl", "zstd", "rvl_zstd"]);
    for codec in codecs {
        assert_eq!(codec["lossless"], true, "{codec}");
        assert_eq!(codec["raw_bytes"], 160 * 120 * 2);
        assert!(codec["encode_mb_per_s"].as_f64().unwrap() > 0.0);
        assert!(codec["decode_mb_per_s"].as_f64().unwrap() > 0.0);
    }
    assert!((codecs[0]["ratio"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    for compressed in &codecs[1..] {
        assert!(compressed["ratio"].as_f64().unwrap() > 1.5, "{compressed}");
    }
}

#[test]
fn bench_prints_a_table_for_several_files() {
    let fixture = fixture();
    let path = fixture.to_str().unwrap();
    let out = sightline(&["codec", "bench", path, path, "--repeat", "1"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("rvl_zstd") && text.contains("all files"),
        "{text}"
    );
}

#[test]
fn bench_refuses_missing_and_non_depth_files() {
    let out = sightline(&["codec", "bench", "/nonexistent/depth.png"]);
    assert_eq!(out.status.code(), Some(2));

    let dir = std::env::temp_dir().join(format!("sightline-codec-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rgb = dir.join("colour.png");
    let file = std::io::BufWriter::new(std::fs::File::create(&rgb).unwrap());
    let mut encoder = png::Encoder::new(file, 4, 4);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder
        .write_header()
        .unwrap()
        .write_image_data(&[7u8; 48])
        .unwrap();
    let out = sightline(&["codec", "bench", rgb.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("16-bit"));

    let text = dir.join("not.png");
    std::fs::write(&text, b"not a png").unwrap();
    assert_eq!(
        sightline(&["codec", "bench", text.to_str().unwrap()])
            .status
            .code(),
        Some(2)
    );
    std::fs::remove_dir_all(&dir).unwrap();

    assert_eq!(sightline(&["codec", "bench"]).status.code(), Some(2));
}
