//! `sightline ros2 decode | encode | key | echo` through the real binary: the golden payloads
//! (made by rosbags, `scripts/ros2-golden.py`) decode and re-encode to the same bytes, bad
//! input is exit status 2 with the reason, `key` prints rmw_zenoh's data key with the hash
//! rosbags computes, and `echo` prints a live topic published by a `Ros2Node` over loopback.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

mod common;

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{expect_success, stderr, stdout};
use serde_json::{Value, json};
use sightline_transport::ros2::{Attachment, Qos, Ros2Node, Ros2Settings};
use sightline_transport::zenoh::Session;
use sightline_transport::{DefaultEndpoints, ZenohArgs};
use sightline_wire::ros2::{MessageType, msg};

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../crates/wire/tests/ros2-golden")
        .join(name)
}

fn stem(t: MessageType) -> String {
    t.name().replace("/msg/", "__")
}

/// Runs `sightline ARGS` with `input` on its stdin.
fn with_stdin(args: &[&str], input: &[u8]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_sightline"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the sightline binary runs");
    let mut stdin = child.stdin.take().expect("a stdin pipe");
    let input = input.to_vec();
    // Written from a thread, so a large output cannot deadlock against a full input pipe.
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(&input);
    });
    let out = child.wait_with_output().expect("the sightline binary ends");
    writer.join().expect("the stdin writer");
    out
}

#[test]
fn every_golden_payload_decodes_to_json_and_encodes_back_to_the_same_bytes() {
    for t in MessageType::ALL {
        let payload = std::fs::read(golden(&format!("{}.cdr", stem(t)))).unwrap();
        let decoded = with_stdin(&["ros2", "decode", t.name()], &payload);
        expect_success(&decoded);
        // The JSON is the message rosbags was given (field names as in the .msg files).
        let json: Value = serde_json::from_slice(&decoded.stdout).unwrap();
        let source: Value = serde_json::from_str(
            &std::fs::read_to_string(golden(&format!("{}.json", stem(t)))).unwrap(),
        )
        .unwrap();
        assert_eq!(json, source, "{}", t.name());
        if t == MessageType::Image {
            // Fields in .msg order, as `ros2 topic echo` shows them.
            let text = stdout(&decoded);
            let at = |field: &str| text.find(&format!("\"{field}\":")).unwrap();
            assert!(
                at("header") < at("height") && at("height") < at("width"),
                "{text}"
            );
            assert!(
                at("encoding") < at("is_bigendian") && at("step") < at("data"),
                "{text}"
            );
        }
        let encoded = with_stdin(&["ros2", "encode", t.name()], &decoded.stdout);
        expect_success(&encoded);
        assert_eq!(encoded.stdout, payload, "{}: re-encoded bytes", t.name());
    }
}

#[test]
fn bad_input_exits_2_with_the_reason() {
    let state = std::fs::read(golden("sensor_msgs__JointState.cdr")).unwrap();
    let mut wrong_encapsulation = state.clone();
    wrong_encapsulation[1] = 7;
    let js = "sensor_msgs/msg/JointState";
    let time = "builtin_interfaces/msg/Time";
    let cases: [(&[&str], &[u8], &str); 10] = [
        (
            &["ros2", "decode", "sensor_msgs/JointState"],
            &state,
            "unknown ROS 2 message type",
        ),
        (
            &["ros2", "encode", "std_msgs/msg/String"],
            b"{}",
            "std_msgs/msg/String",
        ),
        (
            &["ros2", "decode", js],
            &state[..state.len() - 9],
            "is not a sensor_msgs/msg/JointState",
        ),
        (
            &["ros2", "decode", js],
            b"",
            "shorter than the 4-byte CDR encapsulation header",
        ),
        (
            &["ros2", "decode", js],
            &wrong_encapsulation,
            "not plain CDR",
        ),
        (&["ros2", "decode", time], &state, "trail the message"),
        (
            &["ros2", "encode", time],
            b"{\"sec\": 1,",
            "stdin is not JSON",
        ),
        (
            &["ros2", "encode", time],
            b"{\"sec\": 1}",
            "missing field `nanosec`",
        ),
        (
            &["ros2", "encode", time],
            b"{\"sec\": 1, \"nanosec\": 2, \"x\": 3}",
            "unknown field `x`",
        ),
        (
            &["ros2", "encode", time],
            b"{\"sec\": 1.5, \"nanosec\": 2}",
            "is not a builtin_interfaces/msg/Time",
        ),
    ];
    for (args, input, needle) in cases {
        let out = with_stdin(args, input);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err:?} lacks {needle:?}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}: wrote to stdout on error");
    }
}

#[test]
fn key_prints_rmw_zenohs_data_key_with_the_hash_rosbags_computes() {
    let hashes: BTreeMap<String, String> =
        serde_json::from_str(&std::fs::read_to_string(golden("hashes.json")).unwrap()).unwrap();
    let cases: [(&[&str], String); 3] = [
        (
            &[
                "--topic",
                "/joint_states",
                "--type",
                "sensor_msgs/msg/JointState",
            ],
            format!(
                "0/joint_states/sensor_msgs::msg::dds_::JointState_/{}\n",
                hashes["sensor_msgs/msg/JointState"]
            ),
        ),
        (
            &[
                "--domain",
                "42",
                "--topic",
                "wrist/depth/image_raw",
                "--type",
                "sensor_msgs/msg/Image",
            ],
            format!(
                "42/wrist/depth/image_raw/sensor_msgs::msg::dds_::Image_/{}\n",
                hashes["sensor_msgs/msg/Image"]
            ),
        ),
        (
            &[
                "--domain",
                "3",
                "--namespace",
                "/arm",
                "--topic",
                "joint_trajectory_controller/joint_trajectory",
                "--type",
                "trajectory_msgs/msg/JointTrajectory",
            ],
            format!(
                "3/arm/joint_trajectory_controller/joint_trajectory/trajectory_msgs::msg::dds_::JointTrajectory_/{}\n",
                hashes["trajectory_msgs/msg/JointTrajectory"]
            ),
        ),
    ];
    for (args, expected) in cases {
        let mut all = vec!["ros2", "key"];
        all.extend(args);
        let out = common::sightline(&all);
        expect_success(&out);
        assert_eq!(stdout(&out), expected, "{args:?}");
    }
    for (args, needle) in [
        (
            &["--topic", "a b", "--type", "sensor_msgs/msg/Image"],
            "a b",
        ),
        (
            &["--topic", "/x", "--type", "sensor_msgs/Image"],
            "sensor_msgs/Image",
        ),
        (
            &["--topic", "~/x", "--type", "sensor_msgs/msg/Image"],
            "private",
        ),
    ] {
        let mut all = vec!["ros2", "key"];
        all.extend(args);
        let out = common::sightline(&all);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(needle), "{args:?}: {}", stderr(&out));
    }
}

/// A Zenoh session listening on a free loopback port, and that port's endpoint.
async fn hub() -> (Session, String) {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let (hub, _) = ZenohArgs::hub_and_spoke(&endpoint);
    let session = tokio::time::timeout(
        Duration::from_secs(10),
        hub.open(&DefaultEndpoints::default()),
    )
    .await
    .expect("the session opens within 10 s")
    .expect("a session");
    (session, endpoint)
}

fn spawn_echo(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_sightline"))
        .args(["ros2", "echo"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the sightline binary runs")
}

/// Calls `publish` every 50 ms (a retry period, not a bound) until the echo exits, at most
/// 15 s; returns its stdout and stderr.
async fn publish_until_exit<F, Fut>(mut child: Child, mut publish: F) -> (bool, String, String)
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    let deadline = Instant::now() + Duration::from_secs(15);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("sightline ros2 echo did not exit within 15 s");
        }
        publish().await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let (mut out, mut err) = (String::new(), String::new());
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    (status.success(), out, err)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn echo_prints_a_live_topic_as_json_lines_and_reports_bad_samples() {
    let (session, endpoint) = hub().await;
    let settings = Ros2Settings {
        domain: 5,
        ..Ros2Settings::default()
    };
    let node = Ros2Node::new(&session, &settings, "talker").await.unwrap();
    let publisher = node
        .publisher::<msg::JointState>("/joint_states", Qos::DEFAULT)
        .await
        .unwrap();
    let state = msg::JointState {
        header: msg::Header {
            stamp: msg::Time::from_ns(1_734_567_890_123_456_789),
            frame_id: "iiwa_link_0".into(),
        },
        name: vec!["iiwa_joint_1".into(), "iiwa_joint_2".into()],
        position: vec![0.25, -1.5],
        velocity: vec![0.0, 0.125],
        effort: vec![],
    };
    // A type Sightline does not speak on the same topic, with a valid attachment.
    let string_key = "5/joint_states/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
    let attachment = Attachment {
        sequence_number: 1,
        source_timestamp_ns: 1,
        source_gid: [7; 16],
    }
    .encode();
    let child = spawn_echo(&[
        "/joint_states",
        "--ros-domain",
        "5",
        "-e",
        &endpoint,
        "--count",
        "2",
        "--timeout-s",
        "10",
    ]);
    let (p, s, m) = (&publisher, &session, &state);
    let (ok, out, err) = publish_until_exit(child, move || async move {
        p.publish(m).await.unwrap();
        // A truncated payload and a foreign type: reported, not counted as messages.
        p.put(vec![0u8, 1, 0, 0, 9]).await.unwrap();
        s.put(string_key, vec![0u8, 1, 0, 0, 1, 0, 0, 0, 0])
            .attachment(attachment.to_vec())
            .await
            .unwrap();
    })
    .await;
    assert!(ok, "{err}");
    let lines: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l:?}: {e}")))
        .collect();
    assert_eq!(lines.len(), 2, "{out}");
    let expected_message = serde_json::to_value(&state).unwrap();
    assert!(
        out.starts_with("{\"topic\":\"/joint_states\",\"type\":"),
        "{out}"
    );
    for line in &lines {
        assert_eq!(line["topic"], "/joint_states");
        assert_eq!(line["type"], "sensor_msgs/msg/JointState");
        assert_eq!(line["message"], expected_message);
        assert!(line["sequence_number"].as_i64().unwrap() >= 1);
        assert!(line["source_timestamp_ns"].as_i64().unwrap() > 1_700_000_000_000_000_000);
        assert_eq!(line.as_object().unwrap().len(), 5, "{line}");
    }
    assert!(
        lines[1]["sequence_number"].as_i64() > lines[0]["sequence_number"].as_i64(),
        "{out}"
    );
    assert!(err.contains("not a sensor_msgs/msg/JointState"), "{err}");
    assert!(err.contains("not a type Sightline speaks"), "{err}");
    assert!(err.contains("echo: 2 messages"), "{err}");
    drop(publisher);
    session.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn echo_prints_an_images_data_as_its_length_unless_full() {
    let (session, endpoint) = hub().await;
    let node = Ros2Node::new(&session, &Ros2Settings::default(), "camera")
        .await
        .unwrap();
    let publisher = node
        .publisher::<msg::Image>("/wrist/depth/image_raw", Qos::SENSOR_DATA)
        .await
        .unwrap();
    let image = msg::Image {
        header: msg::Header::default(),
        height: 2,
        width: 3,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: 6,
        data: (0..12).collect(),
    };
    for (full, data) in [
        (false, json!(12)),
        (true, json!((0..12).collect::<Vec<u8>>())),
    ] {
        let mut args = vec![
            "wrist/depth/image_raw",
            "--type",
            "sensor_msgs/msg/Image",
            "-e",
            &endpoint,
            "--count",
            "1",
            "--timeout-s",
            "10",
        ];
        if full {
            args.push("--full");
        }
        let child = spawn_echo(&args);
        let (p, m) = (&publisher, &image);
        let (ok, out, err) = publish_until_exit(child, move || async move {
            p.publish(m).await.unwrap();
        })
        .await;
        assert!(ok, "{err}");
        let line: Value = serde_json::from_str(out.trim()).unwrap();
        assert_eq!(line["type"], "sensor_msgs/msg/Image");
        assert_eq!(line["topic"], "/wrist/depth/image_raw");
        assert_eq!(line["message"]["data"], data, "--full {full}");
        assert_eq!(line["message"]["encoding"], "16UC1");
        assert_eq!(line["message"]["width"], 3);
    }
    drop(publisher);
    session.close().await.unwrap();
}

#[test]
fn echo_exits_1_when_nothing_arrives_by_its_timeout_and_2_on_bad_flags() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let out = common::sightline(&[
        "ros2",
        "echo",
        "/joint_states",
        "-e",
        &endpoint,
        "--timeout-s",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("no message on 0/joint_states/*/*"),
        "{}",
        stderr(&out)
    );
    for (args, needle) in [
        (&["/a b"][..], "a b"),
        (&["/x", "--type", "sensor_msgs/Image"], "sensor_msgs/Image"),
        (&["/x", "--timeout-s", "nan"], "--timeout-s"),
        (&["/x", "--count", "0"], "--count"),
        (&["/x", "-e", "not an endpoint"], "not an endpoint"),
    ] {
        let mut all = vec!["ros2", "echo"];
        all.extend(args);
        let out = common::sightline(&all);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(needle), "{args:?}: {}", stderr(&out));
    }
}

/// Whether python3 with eclipse-zenoh and rosbags is on this machine (CI installs neither).
fn python_with_zenoh_and_rosbags() -> bool {
    Command::new("python3")
        .args(["-c", "import zenoh, zenoh.ext, rosbags.typesys"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn spawn_foreign_check(endpoint: &str, domain: &str, count: &str) -> Child {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scripts/ros2-foreign-check.py");
    Command::new("python3")
        .arg(script)
        .args([
            "-e",
            endpoint,
            "--domain",
            domain,
            "--topic",
            "/joint_states",
        ])
        .args([
            "--type",
            "sensor_msgs/msg/JointState",
            "--count",
            count,
            "--timeout-s",
            "10",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs")
}

/// `scripts/ros2-foreign-check.py` (eclipse-zenoh and rosbags) reads a `Ros2Node`'s
/// JointState as rmw_zenoh's peers would, and fails on an attachment that is not theirs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_foreign_check_passes_on_a_ros2_publisher_and_fails_on_a_bad_attachment() {
    if !python_with_zenoh_and_rosbags() {
        eprintln!("skipped: python3 with eclipse-zenoh and rosbags is not installed");
        return;
    }
    let (session, endpoint) = hub().await;
    let node = Ros2Node::new(
        &session,
        &Ros2Settings {
            domain: 9,
            ..Ros2Settings::default()
        },
        "stand_in_controller",
    )
    .await
    .unwrap();
    let publisher = node
        .publisher::<msg::JointState>("/joint_states", Qos::SENSOR_DATA)
        .await
        .unwrap();
    let state = msg::JointState {
        header: msg::Header {
            stamp: msg::Time::from_ns(1_765_584_000_104_000_000),
            frame_id: "w".into(),
        },
        name: (1..=7).map(|i| format!("iiwa_joint_{i}")).collect(),
        position: vec![0.1, 0.49, -0.2, -1.19, 0.05, 0.9, 0.0],
        velocity: vec![0.0; 7],
        effort: vec![],
    };
    let (p, m) = (&publisher, &state);
    let (ok, out, err) = publish_until_exit(
        spawn_foreign_check(&endpoint, "9", "3"),
        move || async move {
            p.publish(m).await.unwrap();
        },
    )
    .await;
    // What it checked, for `cargo test -- --nocapture`.
    eprintln!("{out}");
    assert!(ok, "{out}\n{err}");
    assert!(out.contains("passed: 3 samples"), "{out}");
    assert!(
        out.contains("bit for bit") && out.contains("z_serialize"),
        "{out}"
    );

    // The same payload with rmw_zenoh's pre-0.2.4 keyed attachment: a mismatch, exit 1.
    let (s, key, payload) = (
        &session,
        publisher.key().to_owned(),
        sightline_wire::ros2::encode(&state),
    );
    let (key, payload) = (&key, &payload);
    let child = spawn_foreign_check(&endpoint, "9", "1");
    let (ok, out, _) = publish_until_exit(child, move || async move {
        s.put(key, payload.clone())
            .attachment(b"sequence_number\x01\0\0\0\0\0\0\0".to_vec())
            .await
            .unwrap();
    })
    .await;
    assert!(!ok && out.contains("MISMATCH: attachment"), "{out}");
    drop(publisher);
    session.close().await.unwrap();
}
