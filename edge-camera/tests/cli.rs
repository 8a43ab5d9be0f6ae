//! The `edge-camera` binary's command line: the settings in effect can be printed, and bad
//! settings, flags or input end with a clear message and exit status 2, before any network.

use std::process::{Command, Output};

fn edge_camera(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edge-camera"))
        .args(args)
        .output()
        .expect("the edge-camera binary runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn print_settings_shows_the_defaults_with_the_flags_applied() {
    let out = edge_camera(&[
        "--print-settings",
        "--camera-id",
        "external",
        "--codec",
        "rvl_zstd",
        "--clock-offset-ms",
        "-200",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).expect("UTF-8");
    let settings = edge_camera::Settings::from_toml(&text, "stdout").expect("parses back");
    assert_eq!(settings.camera_id, "external");
    assert_eq!(settings.codec, sightline_perception::DepthCodec::RvlZstd);
    assert_eq!(settings.clock_offset_ms, -200);
    assert_eq!(settings.source, edge_camera::Settings::default().source);
}

#[test]
fn the_ros2_flags_set_the_ros2_source_settings() {
    let out = edge_camera(&[
        "--print-settings",
        "--source",
        "ros2",
        "--ros-domain",
        "7",
        "--depth-topic",
        "/camera/camera/depth/image_rect_raw",
        "--info-topic",
        "/camera/camera/depth/camera_info",
        "--image-topic",
        "/camera/camera/color/image_raw",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).expect("UTF-8");
    let settings = edge_camera::Settings::from_toml(&text, "stdout").expect("parses back");
    let ros2 = &settings.source.ros2;
    assert_eq!(settings.source.kind, edge_camera::SourceKind::Ros2);
    assert_eq!(ros2.domain, 7);
    assert_eq!(ros2.depth_topic, "/camera/camera/depth/image_rect_raw");
    assert_eq!(ros2.info_topic, "/camera/camera/depth/camera_info");
    assert_eq!(ros2.image_topic, "/camera/camera/color/image_raw");
}

#[test]
fn bad_settings_flags_and_input_exit_2_with_the_reason() {
    let dir = std::env::temp_dir().join(format!("edge-camera-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    let unknown = dir.join("unknown.toml");
    std::fs::write(&unknown, "camera_id = \"wrist\"\nexposure = 3\n").expect("written");
    let unknown = unknown.display().to_string();
    let cases: [(&[&str], &str); 11] = [
        (
            &["--source", "ros2", "--depth-topic", "depth image"],
            "source.ros2.depth_topic",
        ),
        (&["--source", "ros2", "--ros-domain", "-1"], "-1"),
        // A camera the scenario does not have, with no mount of its own.
        (&["--source", "ros2", "--camera-id", "d435"], "d435"),
        (&["--settings", &unknown], "exposure"),
        (
            &["--settings", "/nonexistent/settings.toml"],
            "/nonexistent/settings.toml",
        ),
        (&["--camera-id", "a/b"], "camera_id"),
        (&["--codec", "jpeg"], "jpeg"),
        (&["--rate-hz=-5"], "rate_hz"),
        (
            &["--recording", "/nonexistent/recording"],
            "/nonexistent/recording",
        ),
        (&["--scenario-camera", "belly"], "belly"),
        (&["-e", "not an endpoint"], "not an endpoint"),
    ];
    for (args, needle) in cases {
        let out = edge_camera(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(needle), "{args:?}: {}", stderr(&out));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
