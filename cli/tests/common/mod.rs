//! Helpers shared by the CLI tests: run the real `sightline` binary, read its output, find
//! the shipped iiwa, make a scratch folder. Each test binary uses some of them.

#![allow(dead_code)] // each test binary uses only some of the helpers

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `sightline ARGS` (without `ROS_PACKAGE_PATH`, so only the URDF's own folders are
/// searched for meshes).
pub fn sightline(args: &[&str]) -> Output {
    sightline_with_env(args, &[])
}

/// The same with extra environment variables.
pub fn sightline_with_env(args: &[&str], env: &[(&str, &Path)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_sightline"));
    command.args(args).env_remove("ROS_PACKAGE_PATH");
    for (k, v) in env {
        command.env(k, v);
    }
    command.output().expect("the sightline binary runs")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The shipped KUKA LBR iiwa 14's URDF.
pub fn iiwa() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../robots/iiwa14/iiwa14.urdf")
        .display()
        .to_string()
}

/// Runs `sightline COMMAND --urdf <the shipped iiwa> --base-link iiwa_link_0 --tip-link TIP
/// REST`.
pub fn on_iiwa(command: &[&str], tip: &str, rest: &[&str]) -> Output {
    let urdf = iiwa();
    let mut args = command.to_vec();
    args.extend([
        "--urdf",
        &urdf,
        "--base-link",
        "iiwa_link_0",
        "--tip-link",
        tip,
    ]);
    args.extend(rest);
    sightline(&args)
}

/// The arguments `sightline reachability build` takes for the shipped iiwa's camera chain.
pub fn iiwa_camera_chain(urdf: &str) -> Vec<&str> {
    vec![
        "--urdf",
        urdf,
        "--base-link",
        "iiwa_link_0",
        "--tip-link",
        "camera_optical_frame",
    ]
}

/// Asserts that a run succeeded, showing its stderr when it did not.
pub fn expect_success(out: &Output) {
    assert!(out.status.success(), "{}", stderr(out));
}

/// An empty folder `<prefix>_<name>` under Cargo's temporary folder for integration tests.
pub fn scratch(prefix: &str, name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{prefix}_{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    dir
}
