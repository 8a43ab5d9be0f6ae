//! The ROS 2 system test: Sightline on rmw_zenoh's keys, between a stand-in ROS 2 camera
//! driver and a stand-in ros2_control, every one its own process on the test's Zenoh router
//! (a free loopback port, multicast off, a timeout on every wait).
//!
//! The ROS 2 side: `sightline ros2 sim-camera` once per camera (sensor_msgs/Image 16UC1 +
//! CameraInfo, and for the wrist camera a mono8 image for marker detection) and `sightline
//! ros2 sim-controller` (/joint_states out, JointTrajectory in), each a ROS 2 node with its
//! liveliness tokens and an attachment on every sample. Sightline's side: `edge-camera
//! --source ros2` per camera, `planner-service`, `robot-bridge --backend ros2`. The sim node
//! moves the world the stand-in cameras render. All on ROS domain 17, so that the domain flag
//! is exercised end to end.
//!
//! The test checks that the loop closes (the planner fuses both cameras' frames, sees the
//! target, and its commands reach the arm: the controller's /joint_states move and the
//! bridge's own joint state runs), that the ROS graph lists every node with its publishers
//! and subscriptions, that every ROS sample carried a well-formed attachment, and that
//! killing the stand-in controller brings a controlled stop: the bridge stops commanding
//! motion and reports the fault within its state timeout and braking time.
//!
//! Build the binaries first (`cargo build --bins`), or run `cargo test --workspace`.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::collections::{BTreeMap, BTreeSet};
use std::future::IntoFuture;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::anyhow;
use sightline_schemas::{BridgeMode, JointCommand, JointState, Keys, PlannerStatus};
use sightline_system_tests::stop::{STOP_SLACK_S, default_bridge_config};
use sightline_system_tests::{
    Hub, Recorder, Service, WAIT, fused_by_camera, scratch_dir, small_scenario, within,
};
use sightline_transport::ros2::{self, GraphEntity};
use sightline_transport::zenoh::Session;
use sightline_transport::zenoh::pubsub::Subscriber;
use sightline_wire::ros2::{RosMessage, msg};

const ROBOT: &str = "iiwa";
const PLANNER: &str = "planner";
/// Not the default 0: every process must be told.
const DOMAIN: u32 = 17;
const JOINT_STATES: &str = "/joint_states";
const TRAJECTORY: &str = "/joint_trajectory_controller/joint_trajectory";
/// The bridge's default `[ros2] state_timeout_ms`: a /joint_states older than this is a fault.
const STATE_TIMEOUT_S: f64 = 0.1;

/// One camera's ROS 2 topics: the stand-in driver publishes them, the edge camera reads them.
fn camera_topics(camera: &str) -> Vec<(String, &'static str)> {
    let mut topics = vec![
        (format!("/{camera}/depth/image_raw"), "--depth-topic"),
        (format!("/{camera}/depth/camera_info"), "--info-topic"),
    ];
    if camera == "wrist" {
        topics.push((format!("/{camera}/color/image_raw"), "--image-topic"));
    }
    topics
}

/// Every sample of one ROS 2 topic, received as rmw_zenoh delivers it (attachment checked,
/// CDR decoded), and every sample that was not.
struct RosRecorder<T> {
    received: Arc<Mutex<Vec<ros2::Received<T>>>>,
    dropped: Arc<Mutex<Vec<String>>>,
    _subscriber: Subscriber<()>,
}

impl<T: RosMessage + Clone + Send + 'static> RosRecorder<T> {
    async fn start(session: &Session, topic: &str) -> anyhow::Result<Self> {
        let key = ros2::topic_key(DOMAIN, topic, T::TYPE);
        let received = Arc::new(Mutex::new(Vec::new()));
        let dropped = Arc::new(Mutex::new(Vec::new()));
        let (sink, drops) = (received.clone(), dropped.clone());
        let subscriber = within(
            "a ROS 2 subscription",
            WAIT,
            session
                .declare_subscriber(key.clone())
                .callback(move |sample| match ros2::receive::<T>(&sample) {
                    Ok(r) => sink.lock().unwrap().push(r),
                    Err(e) => drops.lock().unwrap().push(e.to_string()),
                })
                .into_future(),
        )
        .await?
        .map_err(|e| anyhow!("subscribing to {key}: {e}"))?;
        Ok(Self {
            received,
            dropped,
            _subscriber: subscriber,
        })
    }

    fn snapshot(&self) -> Vec<ros2::Received<T>> {
        self.received.lock().unwrap().clone()
    }

    fn dropped(&self) -> Vec<String> {
        self.dropped.lock().unwrap().clone()
    }

    /// Every publisher's samples numbered 1, 2, 3, ... in the order received, with source
    /// stamps that never go back: rmw_zenoh's attachment, per publisher GID. Returns the
    /// number of publishers seen.
    fn check_attachments(&self, what: &str) -> usize {
        let mut last: BTreeMap<[u8; 16], (i64, i64)> = BTreeMap::new();
        for r in self.snapshot() {
            let a = r.attachment;
            if let Some((seq, stamp)) = last.get(&a.source_gid) {
                assert!(
                    a.sequence_number > *seq,
                    "{what}: sequence number {} after {seq} from one publisher",
                    a.sequence_number
                );
                assert!(
                    a.source_timestamp_ns >= *stamp,
                    "{what}: source timestamp went back by {} ns",
                    stamp - a.source_timestamp_ns
                );
            }
            assert!(
                a.source_timestamp_ns > 0,
                "{what}: no source timestamp in the attachment"
            );
            last.insert(a.source_gid, (a.sequence_number, a.source_timestamp_ns));
        }
        last.len()
    }
}

/// Processes by label, in the order they were started (killed in reverse at the end).
struct Processes(Vec<(&'static str, Service)>);

impl Processes {
    fn spawn(
        &mut self,
        label: &'static str,
        binary: &str,
        args: &[String],
        hub: &Hub,
    ) -> anyhow::Result<()> {
        // Every process is a client of the test's router: clients reach each other through it.
        let mut all: Vec<&str> = args.iter().map(String::as_str).collect();
        all.extend(["-m", "client", "-e", hub.endpoint()]);
        self.0.push((label, Service::spawn(binary, &all)?));
        Ok(())
    }

    fn get(&self, label: &str) -> &Service {
        self.0
            .iter()
            .find(|(l, _)| *l == label)
            .map(|(_, s)| s)
            .unwrap()
    }

    fn get_mut(&mut self, label: &str) -> &mut Service {
        self.0
            .iter_mut()
            .find(|(l, _)| *l == label)
            .map(|(_, s)| s)
            .unwrap()
    }

    /// The logs' last lines of every process, for a failure message.
    fn tails(&self) -> String {
        self.0
            .iter()
            .map(|(label, s)| format!("--- {label} ---\n{}", s.stderr_tail(8)))
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Fails naming the first of them that has exited.
    fn check_alive(&mut self) -> anyhow::Result<()> {
        for (label, s) in &mut self.0 {
            if let Ok(status) = s.wait_exit(Duration::ZERO) {
                return Err(anyhow!("{label} exited ({status}): {}", s.stderr_tail(20)));
            }
        }
        Ok(())
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        while self.0.pop().is_some() {}
    }
}

fn strings(items: &[&str]) -> Vec<String> {
    items.iter().map(|s| s.to_string()).collect()
}

/// Is there an entity of `kind` ("MP", "MS") on `topic`, and which nodes hold it.
fn holders(graph: &[GraphEntity], kind: &str, topic: &str) -> BTreeSet<String> {
    graph
        .iter()
        .filter(|e| e.kind == kind && e.topic.as_ref().is_some_and(|t| t.0 == topic))
        .map(|e| e.node.clone())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ros2_stand_ins_close_the_loop_and_a_dead_controller_stops_the_arm() {
    let started = Instant::now();
    let hub = Hub::start().await.unwrap();
    let dir = scratch_dir("ros2-system").unwrap();
    let scenario = small_scenario(&dir).unwrap();
    let scenario_arg = scenario.display().to_string();
    let q0 = sightline_sim::ScenarioFile::load(&scenario)
        .unwrap()
        .robot
        .initial_joints_rad
        .iter()
        .map(|q| q.to_string())
        .collect::<Vec<_>>()
        .join(",");
    // The planner shows its camera goal and target on the same domain.
    let planner_settings = dir.join("planner.toml");
    std::fs::write(&planner_settings, format!("[ros2]\ndomain = {DOMAIN}\n")).unwrap();
    let domain = DOMAIN.to_string();

    let keys = Keys::default();
    let session = hub.session();
    let states = Recorder::<JointState>::start(session, keys.robot_state(ROBOT).unwrap())
        .await
        .unwrap();
    let statuses = Recorder::<PlannerStatus>::start(session, keys.planner_status(PLANNER).unwrap())
        .await
        .unwrap();
    let commands = Recorder::<JointCommand>::start(session, keys.robot_command(ROBOT).unwrap())
        .await
        .unwrap();
    let ros_states = RosRecorder::<msg::JointState>::start(session, JOINT_STATES)
        .await
        .unwrap();
    let trajectories = RosRecorder::<msg::JointTrajectory>::start(session, TRAJECTORY)
        .await
        .unwrap();
    let wrist_info = RosRecorder::<msg::CameraInfo>::start(session, "/wrist/depth/camera_info")
        .await
        .unwrap();

    let mut run = Processes(Vec::new());
    // The world: no obstacles, longer than the test; it starts at the planner's first step.
    run.spawn(
        "sim-node",
        "sightline",
        &strings(&[
            "sim-node",
            "--scenario",
            &scenario_arg,
            "--case",
            "s1-0",
            "--duration",
            "120",
            "--start",
            "planner",
            "--status-every-s",
            "0",
        ]),
        &hub,
    )
    .unwrap();
    run.spawn(
        "sim-controller",
        "sightline",
        &strings(&[
            "ros2",
            "sim-controller",
            "--ros-domain",
            &domain,
            "--initial-joints",
            &q0,
        ]),
        &hub,
    )
    .unwrap();
    run.spawn(
        "robot-bridge",
        "robot-bridge",
        &strings(&["--backend", "ros2", "--ros-domain", &domain]),
        &hub,
    )
    .unwrap();
    for (camera, driver_label, edge_label) in [
        ("wrist", "sim-camera-wrist", "edge-camera-wrist"),
        ("external", "sim-camera-external", "edge-camera-external"),
    ] {
        let mut common = strings(&[
            "--camera-id",
            camera,
            "--scenario",
            &scenario_arg,
            "--ros-domain",
            &domain,
        ]);
        for (topic, flag) in camera_topics(camera) {
            common.extend([flag.to_owned(), topic]);
        }
        let mut driver = strings(&["ros2", "sim-camera"]);
        driver.extend(common.iter().cloned());
        if camera == "external" {
            // Depth only, as the native external camera, which detects no markers.
            driver.push("--no-image".into());
        }
        run.spawn(driver_label, "sightline", &driver, &hub).unwrap();
        let mut edge = strings(&["--source", "ros2"]);
        edge.extend(common);
        run.spawn(edge_label, "edge-camera", &edge, &hub).unwrap();
    }
    run.spawn(
        "planner-service",
        "planner-service",
        &strings(&[
            "--u",
            "track_occl_col",
            "--settings",
            &planner_settings.display().to_string(),
        ]),
        &hub,
    )
    .unwrap();

    // The loop closes: the bridge runs on the planner's commands (cold start of eight
    // processes: a wait, 5-30 s on a loaded 2-core machine).
    let running = states
        .wait_for(
            "the bridge Running on the ROS 2 backend",
            Duration::from_secs(60),
            None,
            |s| s.mode == BridgeMode::Running,
        )
        .await
        .map_err(|e| anyhow!("{e}\n{}", run.tails()))
        .unwrap();
    eprintln!(
        "ros2 loop: bridge Running {:.1} s after the start",
        running.at.duration_since(started).as_secs_f64()
    );
    let first = ros_states
        .snapshot()
        .first()
        .cloned()
        .expect("a /joint_states sample before the bridge ran");
    // The planner's commands reach the arm: the controller's own /joint_states move away from
    // where it started (a wait for 1 s of motion at most WAIT).
    let moved = within("the controller's /joint_states to move", WAIT, async {
        loop {
            if let Some(last) = ros_states.snapshot().last()
                && let Some(d) = last
                    .message
                    .position
                    .iter()
                    .zip(&first.message.position)
                    .map(|(a, b)| (a - b).abs())
                    .reduce(f64::max)
                && d > 0.02
            {
                return d;
            }
            tokio::time::sleep(Duration::from_millis(50)).await; // polling, under `within`
        }
    })
    .await
    .map_err(|e| anyhow!("{e}\n{}", run.tails()))
    .unwrap();
    // Both cameras' frames are fused and the wrist camera's detector (on the stand-in's mono8
    // image) sees the target.
    let planner = run.get("planner-service");
    within("a planner status line fusing both cameras", WAIT, async {
        loop {
            if planner.stderr().iter().any(|line| {
                fused_by_camera(line)
                    .is_some_and(|f| f.contains_key("wrist") && f.contains_key("external"))
            }) {
                return;
            }
            tokio::time::sleep(Duration::from_millis(200)).await; // polling, under `within`
        }
    })
    .await
    .map_err(|e| anyhow!("{e}\n{}", run.tails()))
    .unwrap();
    statuses
        .wait_for("a step that sees the target", WAIT, None, |s| s.target_seen)
        .await
        .map_err(|e| anyhow!("{e}\n{}", run.tails()))
        .unwrap();
    run.check_alive().unwrap();
    let steps = statuses.snapshot();
    let seen = steps.iter().filter(|s| s.message.target_seen).count();
    eprintln!(
        "ros2 loop: the arm moved {moved:.3} rad; {} commands, {} /joint_states, {} trajectories; \
         target seen in {seen} of {} steps",
        commands.len(),
        ros_states.snapshot().len(),
        trajectories.snapshot().len(),
        steps.len()
    );

    // The ROS graph: the stand-ins' and Sightline's nodes, publishers and subscriptions.
    let graph = ros2::graph(session, DOMAIN, Duration::from_secs(2))
        .await
        .unwrap();
    let nodes: BTreeSet<String> = graph
        .iter()
        .filter(|e| e.kind == "NN")
        .map(|e| e.node.clone())
        .collect();
    eprintln!("ros2 graph on domain {DOMAIN}: nodes {nodes:?}");
    for e in graph.iter().filter(|e| e.kind != "NN") {
        eprintln!("  {} {} {:?}", e.kind, e.node, e.topic);
    }
    let one_each = |topic: &str| -> (String, String) {
        let publishers = holders(&graph, "MP", topic);
        let subscribers = holders(&graph, "MS", topic);
        assert!(
            publishers.len() == 1 && subscribers.len() == 1,
            "{topic}: publishers {publishers:?}, subscriptions {subscribers:?}; graph {graph:#?}"
        );
        let pair = (
            publishers.into_iter().next().unwrap(),
            subscribers.into_iter().next().unwrap(),
        );
        assert_ne!(pair.0, pair.1, "{topic}: one node at both ends");
        assert!(
            nodes.contains(&pair.0) && nodes.contains(&pair.1),
            "{topic}: a node without its node token: {pair:?}, nodes {nodes:?}"
        );
        pair
    };
    // ros2_control publishes /joint_states and subscribes to the trajectory; the bridge the
    // reverse.
    let (controller, bridge) = one_each(JOINT_STATES);
    assert_eq!(one_each(TRAJECTORY), (bridge.clone(), controller.clone()));
    for camera in ["wrist", "external"] {
        let ends: BTreeSet<(String, String)> = camera_topics(camera)
            .iter()
            .map(|(topic, _)| one_each(topic))
            .collect();
        assert_eq!(
            ends.len(),
            1,
            "{camera}: one driver node publishes every topic, one camera node reads them: {ends:?}"
        );
    }
    for topic in ["/sightline/camera_goal", "/sightline/target_pose"] {
        assert_eq!(
            holders(&graph, "MP", topic),
            BTreeSet::from(["sightline_planner".to_owned()]),
            "{topic}: {graph:#?}"
        );
    }

    // Kill the stand-in controller while the bridge commands motion (so that the stop has
    // something to brake): its /joint_states stop.
    within("a trajectory moving the arm", WAIT, async {
        loop {
            let moving = trajectories
                .received
                .lock()
                .unwrap()
                .last()
                .is_some_and(|t| {
                    t.message
                        .points
                        .iter()
                        .flat_map(|p| &p.velocities)
                        .any(|v| v.abs() > 0.05)
                });
            if moving {
                return;
            }
            tokio::time::sleep(Duration::from_millis(2)).await; // polling, under `within`
        }
    })
    .await
    .map_err(|e| anyhow!("{e}\n{}", run.tails()))
    .unwrap();
    let before_kill = Instant::now();
    run.get_mut("sim-controller").kill().unwrap();
    let faulted = states
        .wait_for(
            "the bridge to fault after the controller died",
            WAIT,
            Some(before_kill),
            |s| s.mode == BridgeMode::Fault,
        )
        .await
        .map_err(|e| anyhow!("{e}\n{}", run.tails()))
        .unwrap();
    assert!(
        faulted.message.fault_reason.contains(JOINT_STATES),
        "the fault names the silent topic: {}",
        faulted.message.fault_reason
    );
    let last_state = ros_states
        .snapshot()
        .last()
        .cloned()
        .expect("the controller's last /joint_states");
    // The controller's last word, on its own clock (the bridge's stamps and the trajectories'
    // source timestamps are on the same machine's wall clock).
    let silent_from_ns = last_state.attachment.source_timestamp_ns;
    // The first Fault state the bridge published (it publishes one per tick from then on).
    let first_fault = states
        .snapshot()
        .into_iter()
        .map(|r| r.message)
        .filter(|s| s.mode == BridgeMode::Fault && s.header.seq <= faulted.message.header.seq)
        .min_by_key(|s| s.header.seq)
        .unwrap_or_else(|| faulted.message.clone());
    let fault_ns = first_fault.header.stamp_ns;
    // It stops commanding motion: after the fault it streams braking set points, each no
    // faster than the one before, then holds (zero velocity, one position). A window of
    // 0.6 s to look at (the braking takes under 0.3 s), not a bound.
    tokio::time::sleep(Duration::from_millis(600)).await;
    let after_fault: Vec<ros2::Received<msg::JointTrajectory>> = trajectories
        .snapshot()
        .into_iter()
        .filter(|t| t.attachment.source_timestamp_ns >= fault_ns)
        .collect();
    let speeds = |t: &ros2::Received<msg::JointTrajectory>| -> Vec<f64> {
        t.message
            .points
            .first()
            .map(|p| p.velocities.iter().map(|v| v.abs()).collect())
            .unwrap_or_default()
    };
    for pair in after_fault.windows(2) {
        for (joint, (v0, v1)) in speeds(&pair[0]).iter().zip(speeds(&pair[1])).enumerate() {
            assert!(
                v1 <= v0 + 1e-9,
                "joint {joint} sped up after the fault: {v0} then {v1} rad/s"
            );
        }
    }
    let hold_at = after_fault
        .iter()
        .position(|t| speeds(t).iter().all(|v| *v == 0.0))
        .unwrap_or_else(|| {
            panic!(
                "no hold among the {} trajectories after the fault",
                after_fault.len()
            )
        });
    let holds = &after_fault[hold_at..];
    let hold_positions = holds[0].message.points[0].positions.clone();
    for t in holds {
        let p = &t.message.points[0];
        assert!(
            speeds(t).iter().all(|v| *v == 0.0) && p.positions == hold_positions,
            "the hold moved: {p:?} after {hold_positions:?}"
        );
    }
    let held_ns = holds[0].attachment.source_timestamp_ns;
    // Within the state timeout, then the braking from the speeds at the fault at the
    // deceleration limits, from the controller's last /joint_states (plus the slack the
    // other stop tests allow a loaded machine).
    let config = default_bridge_config();
    let braking_s = after_fault
        .first()
        .map(speeds)
        .unwrap_or_default()
        .iter()
        .zip(&config.limits)
        .map(|(v, l)| v / l.acceleration)
        .fold(0.0, f64::max);
    let detect_s = (fault_ns - silent_from_ns) as f64 * 1e-9;
    let held_s = (held_ns - silent_from_ns) as f64 * 1e-9;
    let bound_s = STATE_TIMEOUT_S + braking_s + STOP_SLACK_S;
    eprintln!(
        "controller killed: the bridge faulted {:.0} ms and held the arm {:.0} ms after the \
         last /joint_states ({} braking set points; bound {:.0} ms = state timeout {:.0} + \
         braking {:.0} + slack {:.0}): {}",
        detect_s * 1e3,
        held_s * 1e3,
        hold_at,
        bound_s * 1e3,
        STATE_TIMEOUT_S * 1e3,
        braking_s * 1e3,
        STOP_SLACK_S * 1e3,
        first_fault.fault_reason
    );
    assert!(
        detect_s <= STATE_TIMEOUT_S + STOP_SLACK_S,
        "the bridge faulted {detect_s:.3} s after the last /joint_states"
    );
    assert!(
        held_s <= bound_s,
        "the bridge held the arm {held_s:.3} s after the last /joint_states; bound {bound_s:.3} s"
    );
    // It stays faulted whatever the planner sends, and has nothing new to say of the arm: its
    // state repeats the controller's last measurement.
    let later: Vec<JointState> = states
        .snapshot()
        .into_iter()
        .map(|r| r.message)
        .filter(|s| s.header.stamp_ns > held_ns)
        .collect();
    assert!(!later.is_empty(), "the bridge keeps publishing its state");
    for s in &later {
        assert_eq!(s.mode, BridgeMode::Fault, "the bridge left Fault: {s:?}");
        assert!(
            s.positions == later[0].positions && s.velocities == later[0].velocities,
            "the bridge's state changed with no controller: {:?} then {s:?}",
            later[0]
        );
    }

    // Every ROS 2 sample carried rmw_zenoh's attachment and decoded.
    assert!(
        ros_states.dropped().is_empty(),
        "{:?}",
        ros_states.dropped()
    );
    assert!(
        trajectories.dropped().is_empty(),
        "{:?}",
        trajectories.dropped()
    );
    assert!(
        wrist_info.dropped().is_empty(),
        "{:?}",
        wrist_info.dropped()
    );
    assert_eq!(ros_states.check_attachments("/joint_states"), 1);
    assert_eq!(trajectories.check_attachments(TRAJECTORY), 1);
    assert_eq!(wrist_info.check_attachments("/wrist/depth/camera_info"), 1);
    // The stand-in driver says which optical frame its images are in, as a driver does.
    let infos = wrist_info.snapshot();
    assert!(!infos.is_empty(), "no CameraInfo from the wrist driver");
    for info in &infos {
        assert_eq!(info.message.header.frame_id, "wrist_optical_frame");
        assert_eq!((info.message.width, info.message.height), (320, 240));
    }
    eprintln!(
        "ros2 system test: {:.1} s of wall time",
        started.elapsed().as_secs_f64()
    );
}
