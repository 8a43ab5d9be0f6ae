//! The ros2 backend over real Zenoh sessions on loopback: the `robot-bridge` binary with
//! `--backend ros2` against a stand-in ros2_control run in this test process (a simulated arm
//! that follows the newest JointTrajectory point and publishes /joint_states at 250 Hz, on
//! rmw_zenoh keys with attachments), and the backend as a library on a session of its own.
//!
//! - commands sent to the bridge move the stand-in's arm, and it reads the arm back;
//! - a controller that goes silent is a fault: the bridge brakes the set point it streams to a
//!   hold within the state timeout plus the braking time (by the bridge's own stamps and
//!   ticks), and counts it;
//! - bad joint states (truncated CDR, another type's bytes, no or a wrong attachment, joint
//!   names that are not the URDF's, ragged arrays, NaN) are each a counted drop with a log line,
//!   and the bridge keeps running;
//! - the library waits for the first state, faults on a stale one, and writes without waiting.
//!
//! Every wait has a timeout; the sleeps in polling loops are retry periods, not bounds.
#![allow(clippy::unwrap_used)] // test helpers and the stand-in: a failure is a failed test

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use robot_bridge::bridge::load_model;
use robot_bridge::ros2::{Ros2Backend, Ros2Config};
use robot_bridge::{Backend, BridgeConfig, MeasuredState, SetPoint, Settings};
use sightline_robot::SimulatedArm;
use sightline_schemas::{BridgeMode, Header, JointCommand, Keys, WireMessage};
use sightline_transport::ros2::{Qos, Ros2Node, Ros2Settings};
use sightline_transport::zenoh::Session;
use sightline_transport::zenoh::pubsub::Subscriber;
use sightline_transport::zenoh::qos::Priority;
use sightline_transport::{DefaultEndpoints, ZenohArgs, now_ns};
use sightline_wire::ros2::encode;
use sightline_wire::ros2::msg::{JointState, JointTrajectory, Time};

/// The bound on any one wait (a process starting, a route forming, a state arriving): a
/// timeout, never a measurement.
const WAIT: Duration = Duration::from_secs(15);

/// The slack on a time the bridge's stamps tell, beyond what the settings allow: its tick
/// loop delayed by the scheduler on a loaded 2-core machine (as `tests/src/stop.rs`).
const SLACK_S: f64 = 0.15;

const JOINT_STATES: &str = "/joint_states";
const TRAJECTORIES: &str = "/joint_trajectory_controller/joint_trajectory";

fn free_endpoint() -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("a free loopback port");
    format!("tcp/127.0.0.1:{}", listener.local_addr().unwrap().port())
}

async fn hub(endpoint: &str) -> Session {
    let (hub, _) = ZenohArgs::hub_and_spoke(endpoint);
    tokio::time::timeout(WAIT, hub.open(&DefaultEndpoints::default()))
        .await
        .expect("the test session opens in time")
        .expect("the test session opens")
}

fn defaults() -> (Settings, BridgeConfig) {
    let settings = Settings::defaults().unwrap();
    let model = load_model(&settings, "test").unwrap();
    let config = BridgeConfig::from_settings(&settings, &model, "test").unwrap();
    (settings, config)
}

/// Polls `check` every 10 ms until it gives a value, at most `within`.
async fn until<T>(within: Duration, what: &str, mut check: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + within;
    loop {
        if let Some(v) = check() {
            return v;
        }
        assert!(
            Instant::now() < deadline,
            "timed out after {within:?} waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// A stand-in ros2_control: the shipped iiwa simulated at 250 Hz, landing each newest
/// trajectory point at its time_from_start and holding it after, publishing /joint_states.
struct StandIn {
    /// Cleared to silence /joint_states (the controller "dies" but the test still listens).
    publishing: Arc<AtomicBool>,
    /// The wall-clock stamp of the last JointState published.
    last_state_ns: Arc<AtomicI64>,
    /// Every trajectory received, in order.
    trajectories: Arc<Mutex<Vec<JointTrajectory>>>,
    /// The arm's positions after the last tick.
    positions: Arc<Mutex<Vec<f64>>>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for StandIn {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl StandIn {
    async fn start(session: &Session, domain: u32) -> Self {
        let (settings, config) = defaults();
        let q0 = settings.simulated.initial_joints_rad.clone();
        let model = load_model(&settings, "test").unwrap();
        let mut arm = SimulatedArm::from_model(&model, &q0).unwrap();
        let names = config.joint_names.clone();
        let ros = Ros2Settings {
            domain,
            ..Ros2Settings::default()
        };
        let node = Ros2Node::new(session, &ros, "stand_in_controller")
            .await
            .unwrap();
        let trajectories: Arc<Mutex<Vec<JointTrajectory>>> = Arc::default();
        let newest: Arc<Mutex<Option<JointTrajectory>>> = Arc::default();
        let (log, slot) = (Arc::clone(&trajectories), Arc::clone(&newest));
        let subscription = node
            .subscriber::<JointTrajectory, _>(TRAJECTORIES, Qos::DEFAULT, move |r| {
                if let Ok(r) = r {
                    log.lock().unwrap().push(r.message.clone());
                    *slot.lock().unwrap() = Some(r.message);
                }
            })
            .await
            .unwrap();
        let publisher = node
            .publisher::<JointState>(JOINT_STATES, Qos::DEFAULT)
            .await
            .unwrap();
        let publishing = Arc::new(AtomicBool::new(true));
        let last_state_ns = Arc::new(AtomicI64::new(0));
        let positions = Arc::new(Mutex::new(q0.clone()));
        let (on, last, at) = (
            Arc::clone(&publishing),
            Arc::clone(&last_state_ns),
            Arc::clone(&positions),
        );
        let task = tokio::spawn(async move {
            let _keep = (node, subscription);
            let dt = 0.004;
            let mut ticker = tokio::time::interval(Duration::from_secs_f64(dt));
            ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
            let mut hold = q0;
            loop {
                ticker.tick().await;
                let taken = newest.lock().unwrap().take();
                if let Some(t) = taken {
                    assert_eq!(t.joint_names, names);
                    let point = &t.points[0];
                    let ahead = point.time_from_start.as_secs_f64().max(dt);
                    let v: Vec<f64> = point
                        .positions
                        .iter()
                        .zip(arm.positions())
                        .map(|(p, x)| (p - x) / ahead)
                        .collect();
                    let target: Vec<f64> = arm
                        .positions()
                        .iter()
                        .zip(&v)
                        .map(|(x, v)| x - v * dt)
                        .collect();
                    arm.command(&target, Some(&v)).unwrap();
                    hold.clone_from(&point.positions);
                } else {
                    arm.command(&hold, None).unwrap();
                }
                arm.step(dt);
                at.lock().unwrap().copy_from_slice(arm.positions());
                if on.load(Ordering::Relaxed) {
                    let stamp = now_ns();
                    let state = JointState {
                        header: sightline_wire::ros2::msg::Header {
                            stamp: Time::from_ns(stamp),
                            frame_id: String::new(),
                        },
                        name: names.clone(),
                        position: arm.positions().to_vec(),
                        velocity: arm.velocities().to_vec(),
                        effort: Vec::new(),
                    };
                    publisher.publish(&state).await.unwrap();
                    last.store(stamp, Ordering::Relaxed);
                }
            }
        });
        Self {
            publishing,
            last_state_ns,
            trajectories,
            positions,
            task,
        }
    }

    fn positions(&self) -> Vec<f64> {
        self.positions.lock().unwrap().clone()
    }

    fn trajectories(&self) -> Vec<JointTrajectory> {
        self.trajectories.lock().unwrap().clone()
    }
}

/// The `robot-bridge` binary, its output collected line by line; killed on drop.
struct BridgeProcess {
    child: Child,
    stdout: Arc<Mutex<Vec<String>>>,
    stderr: Arc<Mutex<Vec<String>>>,
}

impl Drop for BridgeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl BridgeProcess {
    fn spawn(endpoint: &str, prefix: &str, domain: u32) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_robot-bridge"))
            .args([
                "-e",
                endpoint,
                "--prefix",
                prefix,
                "--backend",
                "ros2",
                "--ros-domain",
                &domain.to_string(),
            ])
            .env("RUST_LOG", "info,zenoh=warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the robot-bridge binary starts");
        let collect = |pipe: Box<dyn std::io::Read + Send>| {
            let lines: Arc<Mutex<Vec<String>>> = Arc::default();
            let sink = Arc::clone(&lines);
            std::thread::spawn(move || {
                for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                    sink.lock().unwrap().push(line);
                }
            });
            lines
        };
        let stdout = collect(Box::new(child.stdout.take().unwrap()));
        let stderr = collect(Box::new(child.stderr.take().unwrap()));
        Self {
            child,
            stdout,
            stderr,
        }
    }

    fn line(lines: &Mutex<Vec<String>>, needle: &[&str]) -> Option<String> {
        lines
            .lock()
            .unwrap()
            .iter()
            .find(|l| needle.iter().all(|n| l.contains(n)))
            .cloned()
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().join("\n")
    }

    async fn wait_ready(&mut self) {
        let deadline = Instant::now() + WAIT;
        while Self::line(&self.stdout, &["robot-bridge ready"]).is_none() {
            if let Some(status) = self.child.try_wait().unwrap() {
                panic!(
                    "the bridge exited ({status}) before ready:\n{}",
                    self.stderr()
                );
            }
            assert!(
                Instant::now() < deadline,
                "the bridge was not ready within {WAIT:?}:\n{}",
                self.stderr()
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// A stderr line holding every needle, waiting at most `within`.
    async fn wait_log(&self, needle: &[&str], within: Duration) -> String {
        let what = format!("a bridge log line with {needle:?}");
        until(within, &what, || Self::line(&self.stderr, needle)).await
    }

    /// SIGTERM, the exit status and the counters line.
    async fn terminate(&mut self) -> (ExitStatus, serde_json::Value) {
        let status = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let child = &mut self.child;
        let status = until(WAIT, "the bridge to exit after SIGTERM", || {
            child.try_wait().unwrap()
        })
        .await;
        // The reader threads see the end of the pipes shortly after the exit.
        let line = until(WAIT, "the counters line", || {
            Self::line(&self.stdout, &["counters "])
        })
        .await;
        let json = serde_json::from_str(line.trim_start_matches("counters ")).unwrap();
        (status, json)
    }
}

/// The bridge's published state, every one received.
struct States(Arc<Mutex<Vec<sightline_schemas::JointState>>>);

impl States {
    async fn subscribe(session: &Session, keys: &Keys) -> (Self, Subscriber<()>) {
        let log: Arc<Mutex<Vec<sightline_schemas::JointState>>> = Arc::default();
        let sink = Arc::clone(&log);
        let subscriber = session
            .declare_subscriber(keys.robot_state("iiwa").unwrap())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                if let Ok(s) = sightline_schemas::JointState::decode(&bytes) {
                    sink.lock().unwrap().push(s);
                }
            })
            .await
            .unwrap();
        (Self(log), subscriber)
    }

    fn newest(&self) -> Option<sightline_schemas::JointState> {
        self.0.lock().unwrap().last().cloned()
    }

    fn all(&self) -> Vec<sightline_schemas::JointState> {
        self.0.lock().unwrap().clone()
    }
}

/// A planner stand-in: 20 Hz commands along `profile(t)` (positions, velocities), one
/// command period ahead, from the test's clock.
struct Commands {
    session: Session,
    key: String,
    names: Vec<String>,
    seq: u64,
}

impl Commands {
    async fn send(&mut self, positions: Vec<f64>, velocities: Vec<f64>) {
        let now = now_ns();
        let c = JointCommand {
            header: Header::new(now, self.seq, "iiwa_link_0"),
            planner_id: "test".into(),
            joint_names: self.names.clone(),
            positions,
            velocities,
            valid_until_ns: now + 150_000_000,
            step: self.seq,
            newest_frame_stamp_ns: 0,
        };
        self.seq += 1;
        self.session
            .put(self.key.clone(), c.encode())
            .priority(Priority::DataHigh)
            .await
            .unwrap();
    }
}

/// Joint 1 along `q0 + A(1 − cos ωt)/2`: from rest, as a resuming command must be.
fn ramp(q0: &[f64], amplitude: f64, period_s: f64, t: f64) -> (Vec<f64>, Vec<f64>) {
    let w = 2.0 * std::f64::consts::PI / period_s;
    let mut q = q0.to_vec();
    let mut v = vec![0.0; q0.len()];
    q[0] += amplitude * (1.0 - (w * t).cos()) / 2.0;
    v[0] = amplitude * w * (w * t).sin() / 2.0;
    (q, v)
}

struct Rig {
    session: Session,
    controller: StandIn,
    bridge: BridgeProcess,
    states: States,
    _state_subscriber: Subscriber<()>,
    commands: Commands,
    q0: Vec<f64>,
    config: BridgeConfig,
}

impl Rig {
    async fn start(test: &str, domain: u32) -> Self {
        let endpoint = free_endpoint();
        let session = hub(&endpoint).await;
        let controller = StandIn::start(&session, domain).await;
        let prefix = format!("t/{test}");
        let mut bridge = BridgeProcess::spawn(&endpoint, &prefix, domain);
        bridge.wait_ready().await;
        let keys = Keys::new(&prefix).unwrap();
        let (states, subscriber) = States::subscribe(&session, &keys).await;
        let (settings, config) = defaults();
        let q0 = settings.simulated.initial_joints_rad.clone();
        let first = until(WAIT, "the bridge's first state", || states.newest()).await;
        // The bridge starts from the controller's state.
        assert_eq!(first.positions, controller.positions(), "{first:?}");
        assert_eq!(first.mode, BridgeMode::Stopped);
        let commands = Commands {
            session: session.clone(),
            key: keys.robot_command("iiwa").unwrap(),
            names: config.joint_names.clone(),
            seq: 0,
        };
        Self {
            session,
            controller,
            bridge,
            states,
            _state_subscriber: subscriber,
            commands,
            q0,
            config,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commands_through_the_ros2_backend_move_the_controllers_arm() {
    let mut rig = Rig::start("ros2-loop", 31).await;
    let amplitude = 0.3;
    let period = rig.config.command_period_s;
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(period));
    // 1 s along the ramp (half its 2 s cycle: to q0 + A), then 0.5 s holding its end.
    for k in 1..=30 {
        ticker.tick().await;
        let t = (f64::from(k) * period).min(1.0);
        let (q, v) = ramp(&rig.q0, amplitude, 2.0, t);
        rig.commands.send(q, v).await;
        if k == 10 {
            let s = rig.states.newest().unwrap();
            assert_eq!(s.mode, BridgeMode::Running, "{}", s.fault_reason);
        }
    }
    let goal = rig.q0[0] + amplitude;
    let reached = rig.controller.positions()[0];
    assert!(
        (reached - goal).abs() < 0.01,
        "the controller's arm is at {reached}, the commands ended at {goal}"
    );
    // The bridge reads the arm back from /joint_states.
    let s = until(WAIT, "the bridge's state at the goal", || {
        rig.states
            .newest()
            .filter(|s| (s.positions[0] - goal).abs() < 0.01)
    })
    .await;
    assert!(s.velocities.iter().all(|v| v.abs() < 0.05), "{s:?}");
    // One-point trajectories, the tick ahead, in the URDF's joint order.
    let trajectories = rig.controller.trajectories();
    assert!(
        trajectories.len() > 200,
        "{} trajectories",
        trajectories.len()
    );
    for t in &trajectories {
        assert_eq!(t.joint_names, rig.config.joint_names);
        assert_eq!(t.points.len(), 1);
        let ahead = t.points[0].time_from_start.as_secs_f64();
        assert!((ahead - rig.config.tick_s).abs() < 1e-9, "{ahead}");
        assert_eq!(t.header.stamp.to_ns(), 0);
    }
    // The commands stop: the watchdog stops the bridge, which then streams its hold.
    until(WAIT, "the watchdog's stop", || {
        rig.states
            .newest()
            .filter(|s| s.mode == BridgeMode::Stopped)
    })
    .await;
    let n = rig.controller.trajectories().len();
    until(WAIT, "hold trajectories", || {
        (rig.controller.trajectories().len() > n + 5).then_some(())
    })
    .await;
    let last = rig.controller.trajectories().pop().unwrap();
    assert!(last.points[0].velocities.iter().all(|v| *v == 0.0));
    let (status, summary) = rig.bridge.terminate().await;
    assert!(status.success(), "{status}: {}", rig.bridge.stderr());
    let c = &summary["counters"];
    let b = &c["backend"];
    assert_eq!(c["faults"], 0, "{summary}");
    assert_eq!(c["dropped_total"], 0, "{summary}");
    assert!(b["joint_states"].as_u64().unwrap() > 200, "{summary}");
    assert!(b["trajectories_sent"].as_u64().unwrap() > 200, "{summary}");
    assert_eq!(b["trajectory_publish_errors"], 0, "{summary}");
    assert_eq!(b["state_timeouts"], 0, "{summary}");
    drop(rig.session);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_controller_is_a_counted_fault_and_a_controlled_stop() {
    let mut rig = Rig::start("ros2-silent", 32).await;
    let period = rig.config.command_period_s;
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(period));
    let mut k = 0u32;
    // Along a ramp that peaks at 0.79 rad/s, until the arm moves fast.
    loop {
        ticker.tick().await;
        k += 1;
        let (q, v) = ramp(&rig.q0, 1.0, 4.0, f64::from(k) * period);
        rig.commands.send(q, v).await;
        let moving = rig
            .states
            .newest()
            .is_some_and(|s| s.mode == BridgeMode::Running && s.velocities[0] > 0.3);
        if moving {
            break;
        }
        assert!(k < 100, "the arm never got moving");
    }
    // The controller dies as far as the bridge can tell: no more /joint_states. The planner
    // (this test) keeps commanding.
    rig.controller.publishing.store(false, Ordering::Relaxed);
    let sent_before = rig.controller.trajectories().len();
    let fault = loop {
        ticker.tick().await;
        k += 1;
        let (q, v) = ramp(&rig.q0, 1.0, 4.0, f64::from(k) * period);
        rig.commands.send(q, v).await;
        if let Some(s) = rig.states.newest().filter(|s| s.mode == BridgeMode::Fault) {
            break s;
        }
        assert!(k < 400, "no fault: {:?}", rig.states.newest());
    };
    // The planner keeps commanding for a while; the bridge refuses it.
    for _ in 0..3 {
        ticker.tick().await;
        k += 1;
        let (q, v) = ramp(&rig.q0, 1.0, 4.0, f64::from(k) * period);
        rig.commands.send(q, v).await;
    }
    let silent_ns = rig.controller.last_state_ns.load(Ordering::Relaxed);
    let states = rig.states.all();
    let first_fault = states
        .iter()
        .find(|s| s.mode == BridgeMode::Fault)
        .unwrap()
        .clone();
    assert!(
        fault.fault_reason.contains(JOINT_STATES) && fault.fault_reason.contains("ms old"),
        "{}",
        fault.fault_reason
    );
    // Detected within the state timeout (100 ms), by the bridge's stamp.
    let detect_s = (first_fault.header.stamp_ns - silent_ns) as f64 * 1e-9;
    assert!(
        detect_s <= 0.1 + SLACK_S,
        "fault {detect_s} s after the last joint state"
    );
    // Braked to rest within the stopping time it announced, by its own ticks.
    let announced_ms: f64 = first_fault
        .fault_reason
        .rsplit("stopping within ")
        .next()
        .and_then(|r| r.trim_end_matches(" ms").parse().ok())
        .unwrap_or_else(|| panic!("{}", first_fault.fault_reason));
    let stopped = until(WAIT, "the fault's stop", || {
        rig.states
            .all()
            .into_iter()
            .find(|s| s.fault_reason.contains("stopped within"))
    })
    .await;
    let ticks = stopped.header.seq - first_fault.header.seq;
    let bound = (announced_ms * 1e-3 / rig.config.tick_s).ceil() as u64 + 2;
    eprintln!(
        "fault {detect_s:.3} s after the last joint state; stopped in {ticks} ticks (announced {announced_ms} ms)"
    );
    assert!(
        ticks <= bound,
        "{ticks} ticks to stop, announced {announced_ms} ms"
    );
    assert!(
        (stopped.header.stamp_ns - first_fault.header.stamp_ns) as f64 * 1e-9
            <= announced_ms * 1e-3 + SLACK_S
    );
    // Holds streamed after the stop.
    let n = rig.controller.trajectories().len();
    until(WAIT, "hold trajectories", || {
        (rig.controller.trajectories().len() > n + 10).then_some(())
    })
    .await;
    let (status, summary) = rig.bridge.terminate().await;
    assert!(status.success(), "{status}: {}", rig.bridge.stderr());
    let c = &summary["counters"];
    assert_eq!(c["faults"], 1, "{summary}");
    assert_eq!(c["mode"], "Fault", "{summary}");
    assert_eq!(c["backend"]["state_timeouts"], 1, "{summary}");
    assert!(c["dropped"]["faulted"].as_u64().unwrap() >= 1, "{summary}");
    assert!(
        rig.bridge
            .stderr()
            .contains("the controller stopped reporting")
    );
    let superseded = c["backend"]["trajectories_superseded"].as_u64().unwrap() as f64;
    // The stop reached the controller: the trajectories after the silence slow within the
    // deceleration limit (a tick's worth more for each one superseded before it was sent) to
    // holds at one position.
    let after = rig.controller.trajectories().split_off(sent_before);
    let speeds: Vec<Vec<f64>> = after
        .iter()
        .map(|t| t.points[0].velocities.clone())
        .collect();
    let first_hold = speeds
        .iter()
        .position(|v| v.iter().all(|v| *v == 0.0))
        .expect("a hold trajectory");
    assert!(first_hold > 0, "the arm was moving when the state stopped");
    for pair in speeds.windows(2) {
        for (j, l) in rig.config.limits.iter().enumerate() {
            let dv = (pair[1][j] - pair[0][j]).abs();
            let bound = (1.0 + superseded) * l.acceleration * rig.config.tick_s + 1e-9;
            assert!(dv <= bound, "joint {j}: {dv}");
        }
    }
    let hold = &after[first_hold].points[0].positions;
    assert!(after[first_hold..].iter().all(
        |t| &t.points[0].positions == hold && t.points[0].velocities.iter().all(|v| *v == 0.0)
    ));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_joint_states_are_counted_drops_and_the_bridge_keeps_running() {
    let mut rig = Rig::start("ros2-bad", 33).await;
    let names = rig.config.joint_names.clone();
    let ros = Ros2Settings {
        domain: 33,
        ..Ros2Settings::default()
    };
    let vandal = Ros2Node::new(&rig.session, &ros, "vandal").await.unwrap();
    let states = vandal
        .publisher::<JointState>(JOINT_STATES, Qos::DEFAULT)
        .await
        .unwrap();
    let key = states.key().to_owned();
    let good = JointState {
        name: names.clone(),
        position: rig.q0.clone(),
        ..JointState::default()
    };
    let with = |f: &dyn Fn(&mut JointState)| {
        let mut s = good.clone();
        f(&mut s);
        encode(&s)
    };
    let bytes = encode(&good);
    // Everything below goes at the publisher's priority on one link, so it arrives in order.
    let bare = |payload: Vec<u8>, attachment: Option<Vec<u8>>| {
        let put = rig
            .session
            .put(key.clone(), payload)
            .priority(Priority::DataHigh);
        match attachment {
            Some(a) => put.attachment(a),
            None => put,
        }
    };
    for _ in 0..3 {
        // Truncated CDR.
        states.put(bytes[..bytes.len() / 2].to_vec()).await.unwrap();
        // Samples without rmw_zenoh's attachment.
        bare(bytes.clone(), None).await.unwrap();
        // The joint names of another arm (a KUKA driver's `joint_a1` …).
        let other = with(&|s| {
            s.name = (1..=7).map(|i| format!("joint_a{i}")).collect();
        });
        states.put(other).await.unwrap();
    }
    for _ in 0..2 {
        // A keyed (pre-0.2.4) attachment.
        bare(bytes.clone(), Some(b"sequence_number".to_vec()))
            .await
            .unwrap();
        // Six positions for seven names.
        states
            .put(with(&|s| {
                s.position.pop();
            }))
            .await
            .unwrap();
        // Another type's bytes on the JointState key.
        let trajectory =
            sightline_wire::ros2::joints::trajectory_to(&names, &rig.q0, &rig.q0, 0.004);
        states.put(encode(&trajectory)).await.unwrap();
    }
    // A JointTrajectory published on /joint_states is on another key (the type is in it):
    // the bridge never sees it.
    let wrong_type = vandal
        .publisher::<JointTrajectory>(JOINT_STATES, Qos::DEFAULT)
        .await
        .unwrap();
    assert_ne!(wrong_type.key(), key);
    wrong_type
        .publish(&JointTrajectory {
            joint_names: names.clone(),
            ..JointTrajectory::default()
        })
        .await
        .unwrap();
    // Last, one NaN: once it is logged, everything before it has arrived.
    states
        .put(with(&|s| s.position[3] = f64::NAN))
        .await
        .unwrap();
    let nan = rig
        .bridge
        .wait_log(&["dropped a joint state", "non_finite"], WAIT)
        .await;
    assert!(
        nan.contains("iiwa_joint_4") && nan.contains("not finite"),
        "{nan}"
    );
    for (reason, says) in [
        ("bad_cdr", "not a sensor_msgs/msg/JointState"),
        ("missing_attachment", "no attachment"),
        ("bad_attachment", "33"),
        ("joint_names", "lacks the model's joint \"iiwa_joint_1\""),
        ("ragged", "7 names but 6 positions"),
    ] {
        let line = rig
            .bridge
            .wait_log(&["dropped a joint state", reason], Duration::from_secs(1))
            .await;
        assert!(line.contains(says), "{line}");
        assert!(line.contains(&key), "{line}");
    }
    // Still running on the good states, never faulted.
    let before = rig.states.all().len();
    until(WAIT, "more bridge states", || {
        (rig.states.all().len() > before + 25).then_some(())
    })
    .await;
    let s = rig.states.newest().unwrap();
    assert_eq!(s.mode, BridgeMode::Stopped, "{}", s.fault_reason);
    let (status, summary) = rig.bridge.terminate().await;
    assert!(status.success(), "{status}: {}", rig.bridge.stderr());
    let c = &summary["counters"];
    let b = &c["backend"];
    let count = |name: &str| b[format!("joint_states_dropped_{name}")].as_u64().unwrap();
    assert_eq!(c["faults"], 0, "{summary}");
    assert_eq!(count("missing_attachment"), 3, "{summary}");
    assert_eq!(count("bad_attachment"), 2, "{summary}");
    assert_eq!(count("joint_names"), 3, "{summary}");
    assert_eq!(count("non_finite"), 1, "{summary}");
    // Truncated (3) and another type's bytes (2, which do not parse as a JointState).
    assert_eq!(count("bad_cdr"), 3 + 2, "{summary}");
    assert_eq!(count("ragged"), 2, "{summary}");
    assert!(b["joint_states"].as_u64().unwrap() > 25, "{summary}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_backend_waits_for_a_first_state_faults_on_a_stale_one_and_writes_without_waiting() {
    let endpoint = free_endpoint();
    let test_session = hub(&endpoint).await;
    let (_, spoke) = ZenohArgs::hub_and_spoke(&endpoint);
    let bridge_session = tokio::time::timeout(WAIT, spoke.open(&DefaultEndpoints::default()))
        .await
        .unwrap()
        .unwrap();
    let (mut settings, config) = defaults();
    settings.ros2.domain = 34;
    settings.ros2.state_timeout_ms = 50;
    let ros2 = Ros2Config::from_settings(&settings).unwrap();
    assert_eq!(ros2.node_name, "sightline_bridge_iiwa");
    let (mut backend, link) =
        Ros2Backend::connect(&bridge_session, &ros2, config.joint_names.clone())
            .await
            .unwrap();
    // Nothing published: the grace runs out with the topic named; a read is an error too.
    let e = backend
        .wait_for_state(Duration::from_millis(300))
        .await
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(JOINT_STATES) && e.contains("within 0.3 s"),
        "{e}"
    );
    let mut state = MeasuredState::default();
    let e = backend.read(&mut state).unwrap_err().to_string();
    assert!(
        e.starts_with("ros2 backend: no joint state has arrived"),
        "{e}"
    );

    let ros = Ros2Settings {
        domain: 34,
        ..Ros2Settings::default()
    };
    let controller = Ros2Node::new(&test_session, &ros, "controller")
        .await
        .unwrap();
    let publisher = controller
        .publisher::<JointState>(JOINT_STATES, Qos::DEFAULT)
        .await
        .unwrap();
    let received: Arc<Mutex<Vec<JointTrajectory>>> = Arc::default();
    let sink = Arc::clone(&received);
    let _subscription = controller
        .subscriber::<JointTrajectory, _>(TRAJECTORIES, Qos::DEFAULT, move |r| {
            sink.lock().unwrap().push(r.unwrap().message);
        })
        .await
        .unwrap();
    // The controller's order differs from the URDF's and it has a gripper joint.
    let mut names: Vec<String> = config.joint_names.iter().rev().cloned().collect();
    names.push("gripper_finger".into());
    let q: Vec<f64> = (0..7).map(|i| 0.1 * f64::from(i)).collect();
    let mut position: Vec<f64> = q.iter().rev().copied().collect();
    position.push(0.04);
    let message = JointState {
        name: names,
        position,
        ..JointState::default()
    };
    // Published until the route exists (a retry period), then it is waited for.
    {
        let waiting = backend.wait_for_state(WAIT);
        tokio::pin!(waiting);
        loop {
            publisher.publish(&message).await.unwrap();
            tokio::select! {
                r = &mut waiting => { r.unwrap(); break; }
                _ = tokio::time::sleep(Duration::from_millis(50)) => {}
            }
        }
    }
    backend.read(&mut state).unwrap();
    assert_eq!(state.positions, q);
    assert_eq!(state.velocities, vec![0.0; 7]);
    // No newer state: stale after the 50 ms timeout, and counted once however often read.
    let e = until(WAIT, "a stale read", || backend.read(&mut state).err()).await;
    assert!(
        e.to_string().contains("ms old (state_timeout_ms = 50)"),
        "{e}"
    );
    assert!(backend.read(&mut state).is_err());
    assert_eq!(backend.counters()["state_timeouts"], 1);

    // A write returns at once; the trajectory follows on the runtime.
    let setpoint = SetPoint {
        positions: q.clone(),
        velocities: vec![0.25; 7],
    };
    let started = Instant::now();
    for _ in 0..100 {
        backend.write(&setpoint, 0.004).unwrap();
    }
    // A hundred writes in a row: each replaces the last before the task sends it, or not.
    assert!(started.elapsed() < Duration::from_secs(1));
    let mut hold = SetPoint::at_rest(&q);
    hold.positions[0] = 0.05;
    backend.write(&hold, 0.004).unwrap();
    link.finish(WAIT).await;
    let last = until(WAIT, "the hold trajectory", || {
        received
            .lock()
            .unwrap()
            .last()
            .filter(|t| t.points[0].velocities == vec![0.0; 7])
            .cloned()
    })
    .await;
    assert_eq!(last.points[0].positions, hold.positions);
    assert_eq!(last.joint_names, config.joint_names);
    let c = backend.counters();
    assert_eq!(
        c["trajectories_sent"] + c["trajectories_superseded"],
        101,
        "{c:?}"
    );
    assert!(c["joint_states"] >= 1, "{c:?}");
    // Once the link has finished, a write says so.
    let e = backend.write(&hold, 0.004).unwrap_err().to_string();
    assert!(e.contains("the trajectory publisher has stopped"), "{e}");
}
