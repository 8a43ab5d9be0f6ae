//! `sightline reachability build | info | query | show | check`, run as the real binary on
//! a coarse map of the shipped iiwa.

#![allow(clippy::unwrap_used)] // test helpers: a failed fixture write is a failed test

mod common;

use common::{
    expect_success, iiwa, iiwa_camera_chain, on_iiwa, scratch, sightline, sightline_with_env,
    stderr, stdout,
};

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use sightline_reach::{BuildConfig, ChainId, cache};
use sightline_robot::iiwa14;

const COARSE: [&str; 4] = ["--resolution", "0.3", "--orientations", "50"];

/// A coarse camera-tip map, built once through the CLI.
fn map() -> &'static Path {
    static MAP: OnceLock<PathBuf> = OnceLock::new();
    MAP.get_or_init(|| {
        let path = scratch("reach_cli", "shared").join("iiwa.slreach");
        let urdf = iiwa();
        let out = path.display().to_string();
        let mut args = vec!["reachability", "build"];
        args.extend(iiwa_camera_chain(&urdf));
        args.extend(["--out", &out, "--quiet"]);
        args.extend(COARSE);
        let o = sightline(&args);
        expect_success(&o);
        assert!(stdout(&o).contains("reachable poses"), "{}", stdout(&o));
        path
    })
}

fn map_arg() -> String {
    map().display().to_string()
}

#[test]
fn info_names_the_robot_chain_and_grid() {
    let o = sightline(&["reachability", "info", &map_arg(), "--json"]);
    expect_success(&o);
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["robot"], "iiwa14");
    assert_eq!(v["tip_link"], "camera_optical_frame");
    assert_eq!(v["dims"], serde_json::json!([8, 8, 8]));
    assert_eq!(v["orientations"], 50);
    assert!(v["max_score"].as_f64().unwrap() <= 1.0);
}

#[test]
fn query_gives_position_and_pose_scores() {
    let o = sightline(&[
        "reachability",
        "query",
        &map_arg(),
        "--point",
        "0.6,0,0.36",
        "--orientation",
        "0,0.7071068,0,0.7071068",
        "--json",
    ]);
    expect_success(&o);
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let position = v["v"].as_f64().unwrap();
    assert!(position > 0.3 && position <= 1.0, "{v}");
    let pose = v["pose"]["v"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&pose), "{v}");
    assert_eq!(v["v_gradient"].as_array().unwrap().len(), 3);

    let far = sightline(&["reachability", "query", &map_arg(), "--point", "0,3,0.36"]);
    assert!(far.status.success());
    assert!(stdout(&far).contains("V(p) = 0.0000"), "{}", stdout(&far));
    assert!(stdout(&far).contains("outside the map's grid"));
}

#[test]
fn show_writes_a_png() {
    let png = scratch("reach_cli", "show").join("layer.png");
    let o = sightline(&[
        "reachability",
        "show",
        &map_arg(),
        "--z",
        "0.36",
        "--png",
        &png.display().to_string(),
    ]);
    expect_success(&o);
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn corrupt_and_truncated_maps_are_bad_input() {
    let dir = scratch("reach_cli", "corrupt");
    let good = std::fs::read(map()).unwrap();
    let mut flipped = good.clone();
    let middle = flipped.len() / 2;
    flipped[middle] ^= 0x10;
    let flipped_path = dir.join("flipped.slreach");
    std::fs::write(&flipped_path, &flipped).unwrap();
    let o = sightline(&[
        "reachability",
        "query",
        &flipped_path.display().to_string(),
        "--point",
        "0,0,0",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("corrupt"), "{}", stderr(&o));

    let short_path = dir.join("short.slreach");
    std::fs::write(&short_path, &good[..good.len() - 100]).unwrap();
    let o = sightline(&["reachability", "info", &short_path.display().to_string()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("truncated"), "{}", stderr(&o));

    let o = sightline(&[
        "reachability",
        "info",
        &dir.join("missing").display().to_string(),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_map_for_another_chain_is_refused_with_a_reason() {
    let o = on_iiwa(
        &["reachability", "check", &map_arg()],
        "iiwa_link_ee",
        &["--poses", "5", "--cells", "1"],
    );
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("another chain") && err.contains("iiwa_link_ee"),
        "{err}"
    );
}

#[test]
fn check_reports_both_rates() {
    let o = on_iiwa(
        &["reachability", "check", &map_arg()],
        "camera_optical_frame",
        &[
            "--poses",
            "200",
            "--cells",
            "2",
            "--attempts",
            "10",
            "--json",
        ],
    );
    expect_success(&o);
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["independent"]["poses"], 200);
    assert!(v["independent"]["position_high"]["trials"].is_u64());
    assert_eq!(v["comparison"]["problems"], 100);
}

#[test]
fn build_into_the_cache_lands_where_the_library_looks() {
    let dir = scratch("reach_cli", "cache");
    let urdf = iiwa();
    let mut args = vec!["reachability", "build"];
    args.extend(iiwa_camera_chain(&urdf));
    args.extend(["--cache", "--quiet"]);
    args.extend(COARSE);
    let o = sightline_with_env(&args, &[(cache::CACHE_ENV, &dir)]);
    expect_success(&o);
    // The library's identity of the compiled-in iiwa is the CLI's of the URDF file, so a
    // map built here is the one `cache::load_or_build` finds.
    let model = iiwa14::model().unwrap();
    let config = BuildConfig {
        resolution_m: 0.3,
        orientations: 50,
        ..BuildConfig::default()
    };
    let expected = cache::cached_path(Some(&dir), &ChainId::iiwa14(&model), &config);
    assert!(
        expected.is_file(),
        "no {}: {}",
        expected.display(),
        stdout(&o)
    );
}

#[test]
fn malformed_arguments_are_bad_input() {
    let o = sightline(&["reachability", "query", &map_arg(), "--point", "1,2"]);
    assert_eq!(o.status.code(), Some(2));
    let o = sightline(&[
        "reachability",
        "query",
        &map_arg(),
        "--point",
        "1,2,3",
        "--orientation",
        "0,0,0,0",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let urdf = iiwa();
    let o = sightline(&[
        "reachability",
        "build",
        "--urdf",
        &urdf,
        "--orientations",
        "10",
        "--out",
        "/tmp/never.slreach",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("orientations"), "{}", stderr(&o));
}
