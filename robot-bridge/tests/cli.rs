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

#[test]
fn the_ros2_backend_is_placed_by_flags_and_settings() {
    let o = bridge(&[
        "--check",
        "--backend",
        "ros2",
        "--ros-domain",
        "3",
        "--joint-states-topic",
        "/arm/joint_states",
        "--initial-joints",
        "0,0,0,0,0,0,0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "backend: ros2",
        "node sightline_bridge_iiwa on domain 3",
        "joint states: /arm/joint_states on 3/arm/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_",
        "trajectories: /joint_trajectory_controller/joint_trajectory on 3/joint_trajectory_controller/joint_trajectory/trajectory_msgs::msg::dds_::JointTrajectory_/RIHS01_",
        "state timeout: 100 ms",
    ] {
        assert!(out.contains(needle), "{needle:?} in {out}");
    }
    // The arm starts where the controller is: no simulated start.
    assert!(!out.contains("starts at"), "{out}");
    assert!(
        stderr(&o).contains("--initial-joints is ignored"),
        "{}",
        stderr(&o)
    );

    let path = settings_file(
        "ros2.toml",
        "backend = \"ros2\"\n[ros2]\ndomain = 9\nnamespace = \"/cell\"\njoint_states_topic = \"arm/joint_states\"\nstate_timeout_ms = 250\n",
    );
    let o = bridge(&["--check", "--settings", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("joint states: /cell/arm/joint_states on 9/cell/arm/joint_states/"),
        "{out}"
    );
    assert!(out.contains("state timeout: 250 ms"), "{out}");
}

#[test]
fn bad_ros2_settings_and_flags_exit_2_naming_them() {
    let o = bridge(&["--check", "--backend", "ros2", "--trajectory-topic", "a b"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--trajectory-topic"), "{}", stderr(&o));
    let o = bridge(&["--check", "--backend", "ros3"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    for (name, text, key) in [
        (
            "timeout.toml",
            "[ros2]\nstate_timeout = 100\n",
            "ros2.state_timeout",
        ),
        (
            "zero.toml",
            "[ros2]\nstate_timeout_ms = 0\n",
            "ros2.state_timeout_ms",
        ),
        (
            "ns.toml",
            "[ros2]\nnamespace = \"cell\"\n",
            "ros2.namespace",
        ),
        ("distro.toml", "[ros2]\ndistro = \"humble\"\n", "humble"),
    ] {
        let path = settings_file(name, text);
        let o = bridge(&["--check", "--settings", path.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{text}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(key) && stderr(&o).contains(name),
            "{text}: {}",
            stderr(&o)
        );
    }
}

/// Without a controller the bridge waits for its first joint state, driving nothing; a
/// SIGTERM then ends it cleanly.
#[test]
fn a_sigterm_while_waiting_for_the_controller_exits_0() {
    use std::io::{BufRead, BufReader, Read};
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("a free port")
        .local_addr()
        .expect("its address")
        .port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_robot-bridge"))
        .args([
            "--backend",
            "ros2",
            "--ros-domain",
            "41",
            "-e",
            &format!("tcp/127.0.0.1:{port}"),
        ])
        .env("RUST_LOG", "info,zenoh=warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the robot-bridge binary starts");
    let (tx, rx) = std::sync::mpsc::channel();
    let err = child.stderr.take().expect("stderr");
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(15);
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        let line = rx.recv_timeout(left).expect("the bridge says it waits");
        if line.contains("waiting up to 10 s for the first joint state on /joint_states") {
            break;
        }
    }
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(killed.success());
    let status = child.wait().expect("the bridge exits");
    let mut out = String::new();
    child
        .stdout
        .take()
        .expect("stdout")
        .read_to_string(&mut out)
        .expect("its output");
    assert!(status.success(), "{status}");
    assert!(!out.contains("ready"), "{out}");
    assert!(
        out.contains("counters ") && out.contains("shut down before the first joint state"),
        "{out}"
    );
}
