//! `planner-service`'s command line and settings: bad input ends with exit status 2 and a
//! message naming what was wrong, before any network; good input starts, holds the arm
//! (no inputs arrive) and ends cleanly at `--duration-s`.

use std::path::PathBuf;
use std::process::{Command, Output};

fn planner(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planner-service"))
        .args(args)
        .output()
        .expect("the planner-service binary runs")
}

fn settings_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("planner-service-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("a temporary settings file");
    path
}

fn assert_usage_error(args: &[&str], needle: &str) {
    let out = planner(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(
        stderr.contains(needle),
        "{args:?}: stderr does not name {needle:?}: {stderr}"
    );
}

#[test]
fn bad_flags_exit_2_with_the_reason() {
    assert_usage_error(&["--u", "track_everything"], "track_everything");
    assert_usage_error(&["--prefix", "a//b"], "a//b");
    assert_usage_error(&["--duration-s", "nan"], "duration");
    // Refused before the reachability map is loaded or built (a minute on a new machine;
    // the default `--u all` needs it): an empty map cache stays empty.
    let cache =
        std::env::temp_dir().join(format!("planner-service-cli-cache-{}", std::process::id()));
    std::fs::create_dir_all(&cache).expect("a temporary folder");
    let out = Command::new(env!("CARGO_BIN_EXE_planner-service"))
        .args(["-e", "not an endpoint"])
        .env("SIGHTLINE_REACH_CACHE", &cache)
        .output()
        .expect("the planner-service binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("not an endpoint"), "{stderr}");
    let built: Vec<_> = std::fs::read_dir(&cache)
        .expect("the cache folder")
        .collect();
    assert!(
        built.is_empty(),
        "a bad endpoint was refused only after the map: {built:?}"
    );
    std::fs::remove_dir_all(&cache).ok();
    assert_usage_error(
        &["--settings", "/nonexistent/planner.toml"],
        "/nonexistent/planner.toml",
    );
}

#[test]
fn bad_settings_exit_2_naming_the_key_or_the_file() {
    let unknown = settings_file("unknown.toml", "rate_hz = 20.0\nrate_hzz = 10.0\n");
    assert_usage_error(&["-s", unknown.to_str().expect("utf-8")], "rate_hzz");

    let nested = settings_file("nested.toml", "[planner.optimizer]\nlamda = 1.0\n");
    assert_usage_error(&["-s", nested.to_str().expect("utf-8")], "lamda");

    let urdf = settings_file("urdf.toml", "[robot]\nurdf = \"/nonexistent/arm.urdf\"\n");
    assert_usage_error(
        &["-s", urdf.to_str().expect("utf-8")],
        "/nonexistent/arm.urdf",
    );

    let link = settings_file("link.toml", "[robot]\ntip_link = \"camera_on_the_moon\"\n");
    assert_usage_error(&["-s", link.to_str().expect("utf-8")], "camera_on_the_moon");

    let map = settings_file(
        "map.toml",
        "u = \"all\"\n[reachability]\nmap = \"/nonexistent/iiwa.reach\"\n",
    );
    assert_usage_error(
        &["-s", map.to_str().expect("utf-8")],
        "/nonexistent/iiwa.reach",
    );

    let mode = settings_file("mode.toml", "[reachability.query]\nmode = \"sideways\"\n");
    assert_usage_error(&["-s", mode.to_str().expect("utf-8")], "sideways");
}

#[test]
fn it_starts_holds_without_inputs_and_stops_at_its_duration() {
    let out = planner(&[
        "-m",
        "peer",
        "-l",
        "tcp/127.0.0.1:0",
        "-e",
        "tcp/127.0.0.1:1",
        "--prefix",
        &format!("sightline-test-planner-cli-{}", std::process::id()),
        "--u",
        "track_occl_col",
        "--duration-s",
        "1.5",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
}
