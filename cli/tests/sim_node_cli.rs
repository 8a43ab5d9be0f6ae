//! `sightline sim-node`'s command line: bad input ends with a clear message and exit status
//! 2 before any network. (Runs over Zenoh are the system tests' `camera_system.rs`.)

use std::process::{Command, Output};

fn sim_node(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sightline"))
        .arg("sim-node")
        .args(args)
        .output()
        .expect("the sightline binary runs")
}

#[test]
fn bad_arguments_exit_2_with_the_reason() {
    let cases: [(&[&str], &str); 8] = [
        (&["--case", "s3-1"], "s3-1"),
        (&["--duration=-1"], "--duration"),
        (&["--rate-hz", "0.5"], "--rate-hz"),
        (&["--prefix", "a//b"], "a//b"),
        (&["--robot-id", "*"], "--robot-id"),
        (
            &["--scenario", "/nonexistent/scenario.toml"],
            "/nonexistent/scenario.toml",
        ),
        (&["--start", "later"], "later"),
        (&["-e", "not an endpoint"], "not an endpoint"),
    ];
    for (args, needle) in cases {
        let out = sim_node(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}
