//! The planner service on the ROS 2 graph: the real binary over loopback, fed a joint state
//! and a camera's target sightings on Sightline's keys (the camera's `CameraInfo` answered
//! by a queryable), publishes its camera goal and the target as
//! `geometry_msgs/msg/PoseStamped` on rmw_zenoh's keys of the domain its `[ros2]` settings
//! name, each sample with rmw_zenoh's attachment, from a node the ROS graph shows; and it
//! still stops cleanly at SIGTERM.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sightline_schemas::{Keys, WireMessage, golden};
use sightline_transport::ros2::{Qos, Received, Ros2Node, Ros2Settings, graph};
use sightline_transport::zenoh::Wait;
use sightline_transport::{DefaultEndpoints, ZenohArgs, now_ns};
use sightline_wire::ros2::msg::PoseStamped;

/// The planner process, killed when the test ends however it ends.
struct Planner {
    child: Child,
    log: PathBuf,
}

impl Planner {
    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Planner {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("planner-service-ros2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    dir
}

type Log = Arc<Mutex<Vec<Received<PoseStamped>>>>;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_camera_goal_and_the_target_reach_ros2_as_pose_stamped() {
    let started_ns = now_ns();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let (hub, _) = ZenohArgs::hub_and_spoke(&endpoint);
    let wait = Duration::from_secs(10);
    let session = tokio::time::timeout(wait, hub.open(&DefaultEndpoints::default()))
        .await
        .expect("the session opens within 10 s")
        .expect("a session");
    let prefix = format!("sightline-test-planner-ros2-{}", std::process::id());
    let keys = Keys::new(&prefix).unwrap();

    // The ROS 2 side, as RViz would be: a node on domain 17 subscribing to both topics.
    let domain = 17;
    let rviz = Ros2Node::new(
        &session,
        &Ros2Settings {
            domain,
            ..Ros2Settings::default()
        },
        "rviz",
    )
    .await
    .unwrap();
    let goals: Log = Arc::default();
    let targets: Log = Arc::default();
    let drops = Arc::new(Mutex::new(Vec::<String>::new()));
    let mut subscriptions = Vec::new();
    for (topic, log) in [
        ("/sightline/camera_goal", &goals),
        ("/sightline/target_pose", &targets),
    ] {
        let (log, drops) = (log.clone(), drops.clone());
        subscriptions.push(
            rviz.subscriber::<PoseStamped, _>(topic, Qos::DEFAULT, move |r| match r {
                Ok(received) => log.lock().unwrap().push(received),
                Err(e) => drops.lock().unwrap().push(e.to_string()),
            })
            .await
            .unwrap(),
        );
    }

    // A world-mounted camera "external": its CameraInfo on query, its sightings below.
    let mut info = golden::camera_info();
    info.camera_id = "external".into();
    let info_bytes = info.encode();
    let _queryable = session
        .declare_queryable(keys.camera_info("external").unwrap())
        .callback(move |query| {
            let _ = query
                .reply(query.key_expr().clone(), info_bytes.clone())
                .wait();
        })
        .await
        .unwrap();

    let dir = scratch();
    let settings = dir.join("ros2.toml");
    // The file names another domain: `--ros-domain` overrides that one key and keeps the rest
    // of the table.
    std::fs::write(
        &settings,
        format!(
            "[ros2]\ndomain = {}\ncamera_goal_topic = \"/sightline/camera_goal\"\n",
            domain + 1
        ),
    )
    .unwrap();
    let log = dir.join("planner.log");
    let child = Command::new(env!("CARGO_BIN_EXE_planner-service"))
        .args(["-m", "peer", "-e", &endpoint, "-l", "tcp/127.0.0.1:0"])
        .args([
            "--prefix",
            &prefix,
            "--u",
            "track_occl",
            "--duration-s",
            "60",
            "--ros-domain",
            &domain.to_string(),
        ])
        .arg("-s")
        .arg(&settings)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .expect("the planner-service binary starts");
    let mut planner = Planner { child, log };

    // Feed the arm's state at 100 Hz and a sighting at 20 Hz until both poses have come:
    // a bound on the planner's start-up (loading the model, allocating the map) and its
    // first steps, not a measurement.
    let state_key = keys.robot_state("iiwa").unwrap();
    let markers_key = keys.camera_markers("external").unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut tick = 0u64;
    while goals.lock().unwrap().is_empty() || targets.lock().unwrap().is_empty() {
        assert!(
            Instant::now() < deadline,
            "no PoseStamped on both topics within 60 s (drops {:?}); planner log:\n{}",
            drops.lock().unwrap(),
            planner.log()
        );
        if let Some(status) = planner.child.try_wait().unwrap() {
            panic!("the planner exited ({status}):\n{}", planner.log());
        }
        let mut state = golden::joint_state();
        state.header.stamp_ns = now_ns();
        session.put(&state_key, state.encode()).await.unwrap();
        if tick.is_multiple_of(5) {
            let mut detections = golden::marker_detections();
            detections.camera_id = "external".into();
            detections.header.stamp_ns = now_ns() - 5_000_000;
            session
                .put(&markers_key, detections.encode())
                .await
                .unwrap();
        }
        tick += 1;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }

    let goal = goals.lock().unwrap()[0].clone();
    let target = targets.lock().unwrap()[0].clone();
    for (what, r) in [("camera goal", &goal), ("target", &target)] {
        let stamp_ns = r.message.header.stamp.to_ns();
        assert_eq!(r.message.header.frame_id, "world", "{what}");
        assert!(
            started_ns <= stamp_ns && stamp_ns <= now_ns(),
            "{what}: stamp {stamp_ns} is not the step's time"
        );
        // Published after the step that it reports.
        assert!(r.attachment.source_timestamp_ns >= stamp_ns, "{what}");
        assert!(r.attachment.sequence_number >= 1, "{what}");
        assert_ne!(r.attachment.source_gid, [0; 16], "{what}");
        let q = r.message.pose.orientation;
        let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
        assert!((norm - 1.0).abs() < 1e-9, "{what}: |q| = {norm}");
    }
    assert_ne!(goal.attachment.source_gid, target.attachment.source_gid);
    // The target: the sighting placed with the camera's world mount, position only.
    let expected = info.mount.parent_from_camera
        * golden::marker_detections()
            .camera_from_target
            .expect("the golden sighting found the target");
    let p = target.message.pose.position;
    let e = expected.translation.vector;
    assert!(
        (p.x - e.x).abs() < 1e-9 && (p.y - e.y).abs() < 1e-9 && (p.z - e.z).abs() < 1e-9,
        "target at {p:?}, the sighting at {e:?}"
    );
    assert_eq!(
        target.message.pose.orientation,
        sightline_wire::ros2::msg::Quaternion::default()
    );
    assert!(drops.lock().unwrap().is_empty(), "{:?}", drops.lock());

    // The ROS graph shows the planner's node and its publishers on domain 17.
    let entities = graph(&session, domain, Duration::from_secs(2))
        .await
        .unwrap();
    let publishes = |topic: &str| {
        entities.iter().any(|e| {
            e.kind == "MP"
                && e.node == "sightline_planner"
                && e.topic.as_ref().is_some_and(|t| {
                    t.0 == topic && t.1 == "geometry_msgs::msg::dds_::PoseStamped_"
                })
        })
    };
    assert!(
        publishes("/sightline/camera_goal") && publishes("/sightline/target_pose"),
        "{entities:?}"
    );
    assert!(
        entities
            .iter()
            .any(|e| e.kind == "NN" && e.node == "sightline_planner"),
        "{entities:?}"
    );

    // SIGTERM ends it cleanly (the ROS 2 task finishes and its node is undeclared).
    let pid = planner.child.id().to_string();
    let sent = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(sent.success());
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(status) = planner.child.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "the planner did not stop within 10 s of SIGTERM:\n{}",
            planner.log()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert!(status.success(), "{status}:\n{}", planner.log());
    drop(planner);
    drop(subscriptions);
    session.close().await.unwrap();
}
