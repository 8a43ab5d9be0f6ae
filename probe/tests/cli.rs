//! The `sightline-probe` binary's flags: bad ones exit with status 2 before any Zenoh session
//! is opened. (This test also makes `cargo test --workspace` build the binary that
//! `compose/build-images.sh` puts in every image, for the compose system tests in `tests/`.)

use std::process::{Command, Output};

fn probe(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sightline-probe"))
        .args(args)
        .output()
        .expect("the sightline-probe binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn it_names_itself_and_its_version() {
    let o = probe(&["--version"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.starts_with("sightline-probe "), "{out}");
}

#[test]
fn a_bad_alive_spec_is_a_bad_flag() {
    for spec in ["iiwa", "arm/iiwa", "bridge/a*b"] {
        let o = probe(&["health", "--alive", spec, "--timeout-ms", "100"]);
        assert_eq!(o.status.code(), Some(2), "--alive {spec}: {}", stderr(&o));
        let named = spec.rsplit('/').next().unwrap_or(spec);
        assert!(stderr(&o).contains(named), "{}", stderr(&o));
    }
}

#[test]
fn a_bad_fresh_spec_is_a_bad_flag() {
    for spec in ["joints/iiwa", "world/x", "state/a/b"] {
        let o = probe(&["health", "--fresh", spec, "--timeout-ms", "100"]);
        assert_eq!(o.status.code(), Some(2), "--fresh {spec}: {}", stderr(&o));
    }
}

#[test]
fn a_bad_prefix_is_a_bad_flag() {
    let o = probe(&["health", "--prefix", "a//b", "--timeout-ms", "100"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--prefix"), "{}", stderr(&o));
}

#[test]
fn the_observer_needs_a_positive_interval() {
    let o = probe(&["observe", "--every-s", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--every-s"), "{}", stderr(&o));
}
