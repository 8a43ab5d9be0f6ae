//! The `robot-bridge` binary's settings and flags: defaults that check, bad settings that name
//! the file and key and exit with status 2. (This test also makes `cargo test --workspace`
//! build the binary the system tests in `tests/` start.)

use std::process::{Command, Output};

fn bridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_robot-bridge"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the robot-bridge binary runs")
}

fn settings_file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("robot-bridge-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("a temporary settings file");
    path
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn the_embedded_defaults_check_out() {
    let o = bridge(&["--check"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("settings OK"), "{out}");
    assert!(out.contains("sightline/robot/iiwa/command"), "{out}");
    assert!(out.contains("iiwa_joint_7"), "{out}");
    assert!(out.contains("250 Hz"), "{out}");
}

#[test]
fn the_shipped_default_file_is_the_embedded_default() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml");
    let with_file = bridge(&["--check", "--settings", path]);
    let without = bridge(&["--check"]);
    assert!(with_file.status.success(), "{}", stderr(&with_file));
    assert_eq!(with_file.stdout, without.stdout);
}

#[test]
fn flags_override_the_settings() {
    let o = bridge(&[
        "--check",
        "--prefix",
        "cell-2",
        "--robot-id",
        "left",
        "--initial-joints",
        "0,0.5,0,-1,0,0.5,0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("cell-2/robot/left/state"), "{out}");
    assert!(out.contains("starts at -1.000000"), "{out}");
}

#[test]
fn an_unknown_key_exits_2_naming_file_and_key() {
    let path = settings_file("typo.toml", "[watchdog]\ntimeout_ms = 100\n");
    let o = bridge(&["--check", "--settings", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("typo.toml") && e.contains("watchdog.timeout_ms"),
        "{e}"
    );
}

#[test]
fn a_bad_value_exits_2_naming_the_key() {
    let path = settings_file("bad.toml", "[controller]\nrate_hz = -250.0\n");
    let o = bridge(&["--settings", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("controller.rate_hz"), "{}", stderr(&o));

    let path = settings_file(
        "joint.toml",
        "[limits.acceleration_rad_per_s2]\nelbow = 3.0\n",
    );
    let o = bridge(&["--check", "--settings", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("limits.acceleration_rad_per_s2.elbow"),
        "{}",
        stderr(&o)
    );

    let path = settings_file("urdf.toml", "[robot]\nurdf = \"/nonexistent/arm.urdf\"\n");
    let o = bridge(&["--check", "--settings", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("/nonexistent/arm.urdf"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_missing_settings_file_exits_2() {
    let o = bridge(&["--settings", "/nonexistent/bridge.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("/nonexistent/bridge.toml"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bad_initial_joints_exit_2() {
    for (value, needle) in [
        ("0,0,0", "7 joints"),
        ("0,0,0,0,0,0,x", "value 7"),
        ("3.1,0,0,0,0,0,0", "iiwa_joint_1"),
    ] {
        let o = bridge(&["--check", "--initial-joints", value]);
        assert_eq!(o.status.code(), Some(2), "{value}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{value}: {}", stderr(&o));
    }
}

#[test]
fn a_bad_prefix_or_zenoh_endpoint_exits_2() {
    let o = bridge(&["--check", "--prefix", "a/*"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = bridge(&["-e", "not-an-endpoint"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
