//! The planner service on the ROS 2 graph: the real binary over loopback, fed a joint state
//! and a camera's target sightings on Sightline's keys (the camera's `CameraInfo` answered
//! by a queryable), publishes its camera goal and the target as
//! `geometry_msgs/msg/PoseStamped` on rmw_zenoh's keys of the domain its `[ros2]` settings
//! name, each sample with rmw_zenoh's attachment, from a node the ROS graph shows; and it
//! still stops cleanly at SIGTERM.
//!
//! The same run checks what the planner publishes for viewers on Sightline's keys: a
//! second camera's depth frames (a floor a metre below it) make its map, which comes on
//! `planner/<id>/map` as an `OccupancyMap` that decodes, cut to `[view] map_max_voxels`
//! with the real count beside, at no more than `[view] map_rate_hz`; and each
//! `PlannerStatus` carries the step's camera goal and the target estimate.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use sightline_schemas::{
    DepthCodec, DepthFrame, Intrinsics, Keys, OccupancyMap, PlannerStatus, WireMessage, golden,
};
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

/// The overhead camera: 64 × 48 px, 2.5 m up, looking straight down.
fn overhead_intrinsics() -> Intrinsics {
    Intrinsics {
        width: 64,
        height: 48,
        fx: 60.0,
        fy: 60.0,
        cx: 31.5,
        cy: 23.5,
    }
}

fn overhead_pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(-1.5, 2.0, 2.5),
        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
    )
}

/// A frame of the overhead camera: a floor 1 m below it, at z = 1.5 m.
fn overhead_frame(stamp_ns: i64, seq: u64) -> DepthFrame {
    let k = overhead_intrinsics();
    let mut frame = golden::depth_frame();
    frame.header.stamp_ns = stamp_ns;
    frame.header.seq = seq;
    frame.camera_id = "overhead".into();
    frame.intrinsics = k;
    frame.codec = DepthCodec::Raw;
    frame.depth_scale_m = 0.001;
    frame.payload = std::iter::repeat_n(1000u16.to_le_bytes(), k.pixel_count())
        .flatten()
        .collect();
    frame
}

/// Every message of one type on one key, decoded, and what failed to decode.
struct Collected<M> {
    messages: Arc<Mutex<Vec<(Instant, M)>>>,
    errors: Arc<Mutex<Vec<String>>>,
}

async fn collect<M: WireMessage + Send + 'static>(
    session: &sightline_transport::zenoh::Session,
    key: String,
) -> (
    Collected<M>,
    sightline_transport::zenoh::pubsub::Subscriber<()>,
) {
    let messages = Arc::new(Mutex::new(Vec::new()));
    let errors = Arc::new(Mutex::new(Vec::new()));
    let (m, e) = (messages.clone(), errors.clone());
    let subscriber = session
        .declare_subscriber(key)
        .callback(
            move |sample| match M::decode(&sample.payload().to_bytes()) {
                Ok(message) => m
                    .lock()
                    .expect("unpoisoned")
                    .push((Instant::now(), message)),
                Err(error) => e.lock().expect("unpoisoned").push(error.to_string()),
            },
        )
        .await
        .expect("a subscriber");
    (Collected { messages, errors }, subscriber)
}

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
    // And a world-mounted camera "overhead" that sends depth frames only.
    let mut overhead = golden::camera_info();
    overhead.camera_id = "overhead".into();
    overhead.intrinsics = overhead_intrinsics();
    overhead.mount.parent_from_camera = overhead_pose();
    let overhead_bytes = overhead.encode();
    let _overhead_queryable = session
        .declare_queryable(keys.camera_info("overhead").unwrap())
        .callback(move |query| {
            let _ = query
                .reply(query.key_expr().clone(), overhead_bytes.clone())
                .wait();
        })
        .await
        .unwrap();
    // The planner's map and status, as a viewer takes them.
    let (maps, _maps_subscriber) =
        collect::<OccupancyMap>(&session, keys.planner_map("planner").unwrap()).await;
    let (statuses, _status_subscriber) =
        collect::<PlannerStatus>(&session, keys.planner_status("planner").unwrap()).await;
    let map_rate_hz = 10.0;
    let map_max_voxels = 50;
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
            "[ros2]\ndomain = {}\ncamera_goal_topic = \"/sightline/camera_goal\"\n\
             [view]\nmap_rate_hz = {map_rate_hz:?}\nmap_max_voxels = {map_max_voxels}\n",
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

    // Feed the arm's state at 100 Hz, a sighting and an overhead depth frame at 20 Hz until
    // both poses have come, a map of the floor (more voxels than a message takes) and a
    // status with both poses: a bound on the planner's start-up (loading the model,
    // allocating the map) and its first steps, not a measurement.
    let state_key = keys.robot_state("iiwa").unwrap();
    let markers_key = keys.camera_markers("external").unwrap();
    let depth_key = keys.camera_depth("overhead").unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut tick = 0u64;
    let map_of_the_floor = |maps: &Collected<OccupancyMap>| {
        maps.messages
            .lock()
            .unwrap()
            .iter()
            .any(|(_, m)| m.occupied_total as usize > map_max_voxels)
    };
    let status_with_poses = |statuses: &Collected<PlannerStatus>| {
        statuses
            .messages
            .lock()
            .unwrap()
            .iter()
            .any(|(_, s)| s.world_from_camera_goal.is_some() && s.world_from_target.is_some())
    };
    while goals.lock().unwrap().is_empty()
        || targets.lock().unwrap().is_empty()
        || !map_of_the_floor(&maps)
        || !status_with_poses(&statuses)
    {
        assert!(
            Instant::now() < deadline,
            "within 60 s: PoseStamped on both topics {}, a map of the floor {}, a status with \
             both poses {} (drops {:?}, undecodable maps {:?}, statuses {:?}); planner log:\n{}",
            !goals.lock().unwrap().is_empty() && !targets.lock().unwrap().is_empty(),
            map_of_the_floor(&maps),
            status_with_poses(&statuses),
            drops.lock().unwrap(),
            maps.errors.lock().unwrap(),
            statuses.errors.lock().unwrap(),
            planner.log()
        );
        if let Some(status) = planner.child.try_wait().unwrap() {
            panic!("the planner exited ({status}):\n{}", planner.log());
        }
        let mut state = golden::joint_state();
        state.header.stamp_ns = now_ns();
        session.put(&state_key, state.encode()).await.unwrap();
        if tick.is_multiple_of(5) {
            // Stamped a little back, inside the joint history the planner has.
            let frame = overhead_frame(now_ns() - 20_000_000, tick / 5);
            session.put(&depth_key, frame.encode()).await.unwrap();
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

    // The map: every message decoded; cut to the limit, the real count beside; the floor's
    // voxels at z = 1.5 m; no faster than the rate.
    assert!(
        maps.errors.lock().unwrap().is_empty(),
        "{:?}",
        maps.errors.lock()
    );
    let received_maps = maps.messages.lock().unwrap().clone();
    for (_, map) in &received_maps {
        assert_eq!(map.planner_id, "planner");
        assert_eq!(map.header.frame_id, "world");
        assert!(
            map.occupied.len() <= map_max_voxels,
            "{}",
            map.occupied.len()
        );
        assert!(map.occupied_total as usize >= map.occupied.len());
        assert!((map.voxel_size_m - 0.05).abs() < 1e-12);
        for centre in map.voxel_centres() {
            assert!((centre.z - 1.5).abs() <= 0.05 + 1e-9, "voxel at {centre}");
            assert!((-2.1..=-0.9).contains(&centre.x), "voxel at {centre}");
            assert!((1.5..=2.5).contains(&centre.y), "voxel at {centre}");
        }
    }
    let floor = received_maps
        .iter()
        .map(|(_, m)| m)
        .find(|m| m.occupied_total as usize > map_max_voxels)
        .expect("a map of the floor");
    assert_eq!(floor.occupied.len(), map_max_voxels);
    let seqs: Vec<u64> = received_maps.iter().map(|(_, m)| m.header.seq).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
    if let (Some((first, _)), Some((last, _))) = (received_maps.first(), received_maps.last()) {
        // A bound with a slack of two messages for the delivery's jitter, not a measurement.
        let allowed = (last.duration_since(*first).as_secs_f64() * map_rate_hz).ceil() + 2.0;
        assert!(
            received_maps.len() as f64 <= allowed,
            "{} maps in {:?} at {map_rate_hz} Hz",
            received_maps.len(),
            last.duration_since(*first)
        );
    }

    // The status: the step's camera goal and the target estimate, the same target as on
    // the ROS 2 graph.
    assert!(
        statuses.errors.lock().unwrap().is_empty(),
        "{:?}",
        statuses.errors.lock()
    );
    let status = statuses
        .messages
        .lock()
        .unwrap()
        .iter()
        .map(|(_, s)| s.clone())
        .find(|s| s.world_from_camera_goal.is_some() && s.world_from_target.is_some())
        .expect("a status with both poses");
    let estimate = status.world_from_target.expect("checked above");
    assert!(
        (estimate.translation.vector - e).norm() < 1e-9,
        "target estimate at {}, the sighting at {e}",
        estimate.translation.vector
    );
    assert_eq!(estimate.rotation, UnitQuaternion::identity());
    let goal = status.world_from_camera_goal.expect("checked above");
    assert!(goal.translation.vector.iter().all(|v| v.is_finite()));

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
