//! `sightline ros2 sim-controller`: a stand-in ros2_control on rmw_zenoh keys. A simulated arm
//! (the robot crate's [`SimulatedArm`], the shipped iiwa14 by default) behind a
//! `joint_trajectory_controller`'s topic interface and a `joint_state_broadcaster`:
//!
//! - it subscribes `trajectory_msgs/JointTrajectory` and follows the newest one as a
//!   joint_trajectory_controller does: a zero stamp starts it at the next control tick (a
//!   later stamp then), from the arm's current state; between points it interpolates a cubic
//!   (positions and velocities given) or linearly (positions only); after the last point it
//!   holds that point; an empty trajectory stops the arm (braking at its acceleration limits)
//!   and holds it where it stopped. With no trajectory it holds. Every joint of the arm must be
//!   named (in any order; JTC's `allow_partial_joints_goal` is off by default). The arm moves
//!   within its URDF position and velocity limits and its acceleration limits whatever it is
//!   sent.
//! - it publishes `sensor_msgs/JointState` (every joint, URDF order, positions and velocities,
//!   stamped with the wall clock) at `--rate-hz`;
//! - the node, publisher and subscription are on the ROS graph (liveliness tokens), so `ros2
//!   node list` and `ros2 topic list` see them.
//!
//! A bad trajectory (no attachment, not a JointTrajectory's CDR, joints that are not the arm's,
//! ragged or non-finite points, times that do not increase) is dropped and counted by reason,
//! logged at most once a second per reason; the arm keeps what it was doing, as JTC does. Runs
//! until SIGINT/SIGTERM, then prints its counters as a JSON line on stdout.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use clap::Args as ClapArgs;
use sightline_robot::{
    CollisionRequirement, LoadOptions, RobotConfig, RobotModel, SimulatedArm, iiwa14,
};
use sightline_sim::ScenarioFile;
use sightline_transport::process::{Throttle, shutdown_signal};
use sightline_transport::ros2::{
    Qos, Received, Ros2Node, Ros2Settings, SampleError, SampleErrorKind, fully_qualified,
};
use sightline_transport::{ZenohArgs, now_ns};
use sightline_wire::ros2::msg::{Header, JointState, JointTrajectory, Time};

use crate::exit::CliError;

#[derive(Debug, ClapArgs)]
pub struct Args {
    /// ROS_DOMAIN_ID.
    #[arg(long, value_name = "N", default_value_t = 0)]
    ros_domain: u32,
    /// Where the arm starts, at rest: one value per joint, comma-separated (rad, or m)
    /// [default: the scenarios' initial configuration of the shipped iiwa14
    /// (scenarios/paper.toml), also the robot bridge's simulated arm's].
    #[arg(long, value_name = "Q1,Q2,...", allow_hyphen_values = true)]
    initial_joints: Option<String>,
    /// The arm's URDF, its chain from the root to the link with the most movable joints above
    /// it, with the robot configuration of the same name beside it if there is one
    /// (acceleration limits) [default: the shipped iiwa14, iiwa_link_0 to
    /// camera_optical_frame, as the robot bridge drives it].
    #[arg(long, value_name = "FILE")]
    urdf: Option<PathBuf>,
    /// How often the arm is stepped and its JointState published (Hz).
    #[arg(long, default_value_t = 250.0)]
    rate_hz: f64,
    /// The sensor_msgs/JointState topic it publishes.
    #[arg(long, value_name = "TOPIC", default_value = "/joint_states")]
    joint_states_topic: String,
    /// The trajectory_msgs/JointTrajectory topic it follows.
    #[arg(
        long,
        value_name = "TOPIC",
        default_value = "/joint_trajectory_controller/joint_trajectory"
    )]
    trajectory_topic: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// Dropped trajectories are logged at most this often per reason.
const DROP_LOG_INTERVAL: Duration = Duration::from_secs(1);

/// How often a summary line goes to stderr.
const SUMMARY_INTERVAL: Duration = Duration::from_secs(10);

/// The ROS node name.
const NODE_NAME: &str = "sim_controller";

/// The arm the flags name.
fn load_model(urdf: Option<&Path>) -> Result<RobotModel, CliError> {
    match urdf {
        None => {
            let options = LoadOptions {
                config: iiwa14::config().map_err(CliError::usage)?,
                collision: CollisionRequirement::Optional,
                ..LoadOptions::chain(iiwa14::BASE_LINK, iiwa14::CAMERA_OPTICAL_FRAME)
            };
            iiwa14::load_or_shipped(Path::new(""), &options).map_err(CliError::usage)
        }
        Some(path) => {
            let beside = path.with_extension("toml");
            let config = if beside.is_file() {
                RobotConfig::from_file(&beside).map_err(CliError::usage)?
            } else {
                RobotConfig::default()
            };
            let options = LoadOptions {
                config,
                collision: CollisionRequirement::Optional,
                ..LoadOptions::default()
            };
            RobotModel::load(path, &options).map_err(CliError::usage)
        }
    }
}

fn parse_joints(text: &str) -> Result<Vec<f64>, CliError> {
    text.split(',')
        .enumerate()
        .map(|(i, item)| match item.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(CliError::usage(anyhow!(
                "--initial-joints value {} ({:?}) is not a finite number",
                i + 1,
                item.trim()
            ))),
        })
        .collect()
}

/// The arm at its start, or why not.
fn arm(args: &Args, model: &RobotModel) -> Result<SimulatedArm, CliError> {
    let q0 = match &args.initial_joints {
        Some(text) => parse_joints(text)?,
        None => ScenarioFile::paper().robot.initial_joints_rad,
    };
    SimulatedArm::from_model(model, &q0).map_err(|e| {
        CliError::usage(anyhow!(
            "--initial-joints {q0:?} for the arm's joints {:?}: {e}",
            model.dof_names()
        ))
    })
}

/// Why a trajectory was refused (dropped).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Refusal {
    MissingAttachment,
    BadAttachment,
    BadCdr,
    /// A joint the arm does not have, one named twice, or one of the arm's not named.
    JointNames,
    /// A point's positions (or velocities) not one per joint.
    Ragged,
    NonFinite,
    /// `time_from_start` negative or not increasing.
    BadTiming,
}

impl Refusal {
    const ALL: [Refusal; 7] = [
        Self::MissingAttachment,
        Self::BadAttachment,
        Self::BadCdr,
        Self::JointNames,
        Self::Ragged,
        Self::NonFinite,
        Self::BadTiming,
    ];

    fn name(self) -> &'static str {
        match self {
            Self::MissingAttachment => "missing_attachment",
            Self::BadAttachment => "bad_attachment",
            Self::BadCdr => "bad_cdr",
            Self::JointNames => "joint_names",
            Self::Ragged => "ragged",
            Self::NonFinite => "non_finite",
            Self::BadTiming => "bad_timing",
        }
    }
}

/// One trajectory point in the arm's joint order.
#[derive(Debug, Clone, PartialEq)]
struct Point {
    /// From the trajectory's start (s).
    t_s: f64,
    positions: Vec<f64>,
    velocities: Option<Vec<f64>>,
}

/// A checked trajectory in the arm's joint order.
#[derive(Debug, Clone, PartialEq)]
struct Plan {
    /// The header stamp (ns since the epoch); 0 = start at the next tick.
    start_ns: i64,
    points: Vec<Point>,
}

/// Checks a trajectory against the arm's joints and maps it onto their order.
fn plan_of(t: &JointTrajectory, joints: &[String]) -> Result<Plan, (Refusal, String)> {
    let mut index = Vec::with_capacity(joints.len());
    for (i, name) in t.joint_names.iter().enumerate() {
        if !joints.contains(name) {
            return Err((
                Refusal::JointNames,
                format!("names joint {name:?}, which the arm does not have ({joints:?})"),
            ));
        }
        if t.joint_names[..i].contains(name) {
            return Err((Refusal::JointNames, format!("names joint {name:?} twice")));
        }
    }
    for joint in joints {
        match t.joint_names.iter().position(|n| n == joint) {
            Some(i) => index.push(i),
            None => {
                return Err((
                    Refusal::JointNames,
                    format!(
                        "lacks the arm's joint {joint:?} (it names {:?}; partial goals are refused)",
                        t.joint_names
                    ),
                ));
            }
        }
    }
    let n = t.joint_names.len();
    let mut points = Vec::with_capacity(t.points.len());
    let mut last_t = f64::NEG_INFINITY;
    for (k, p) in t.points.iter().enumerate() {
        if p.positions.len() != n || !(p.velocities.is_empty() || p.velocities.len() == n) {
            return Err((
                Refusal::Ragged,
                format!(
                    "point {k} has {} positions and {} velocities for {n} joints",
                    p.positions.len(),
                    p.velocities.len()
                ),
            ));
        }
        if let Some(v) = p
            .positions
            .iter()
            .chain(&p.velocities)
            .find(|v| !v.is_finite())
        {
            return Err((Refusal::NonFinite, format!("point {k} holds {v}")));
        }
        let t_s = p.time_from_start.as_secs_f64();
        if !(t_s >= 0.0 && t_s > last_t) {
            return Err((
                Refusal::BadTiming,
                format!(
                    "point {k}'s time_from_start {t_s} s is negative or not after the previous point's"
                ),
            ));
        }
        last_t = t_s;
        points.push(Point {
            t_s,
            positions: index.iter().map(|&i| p.positions[i]).collect(),
            velocities: (!p.velocities.is_empty())
                .then(|| index.iter().map(|&i| p.velocities[i]).collect()),
        });
    }
    Ok(Plan {
        start_ns: t.header.stamp.to_ns(),
        points,
    })
}

/// The newest checked trajectory and the drops, shared with the subscription's callback.
struct Inbox {
    joints: Vec<String>,
    newest: Option<Plan>,
    received: u64,
    /// Received but replaced by a newer one before a control tick took it up.
    superseded: u64,
    drops: [u64; Refusal::ALL.len()],
    throttles: Vec<Throttle>,
}

impl Inbox {
    fn new(joints: Vec<String>) -> Self {
        Self {
            joints,
            newest: None,
            received: 0,
            superseded: 0,
            drops: [0; Refusal::ALL.len()],
            throttles: vec![Throttle::new(DROP_LOG_INTERVAL); Refusal::ALL.len()],
        }
    }

    fn take(&mut self, r: Result<Received<JointTrajectory>, SampleError>) {
        let result = match r {
            Err(e) => {
                let reason = match e.kind() {
                    SampleErrorKind::MissingAttachment => Refusal::MissingAttachment,
                    SampleErrorKind::BadAttachment => Refusal::BadAttachment,
                    SampleErrorKind::BadCdr => Refusal::BadCdr,
                };
                Err((reason, e.to_string()))
            }
            Ok(r) => plan_of(&r.message, &self.joints),
        };
        match result {
            Ok(plan) => {
                self.received += 1;
                if self.newest.replace(plan).is_some() {
                    self.superseded += 1;
                }
            }
            Err((reason, detail)) => {
                let i = reason as usize;
                self.drops[i] += 1;
                if let Some(not_logged) = self.throttles[i].allow(reason.name(), Instant::now()) {
                    eprintln!(
                        "sim-controller: dropped a trajectory ({}, {} so far, {not_logged} not logged since the last): {detail}",
                        reason.name(),
                        self.drops[i]
                    );
                }
            }
        }
    }

    fn drops_json(&self) -> serde_json::Value {
        Refusal::ALL
            .iter()
            .map(|r| (r.name().to_owned(), self.drops[*r as usize].into()))
            .collect::<serde_json::Map<_, _>>()
            .into()
    }
}

fn lock(inbox: &Mutex<Inbox>) -> MutexGuard<'_, Inbox> {
    // Every update is complete before it unlocks: a poisoned lock is still consistent.
    inbox.lock().unwrap_or_else(|e| e.into_inner())
}

/// What the controller is doing.
#[derive(Debug, Clone, PartialEq)]
enum Follow {
    /// Holding these positions.
    Hold(Vec<f64>),
    /// Braking to rest after an empty trajectory (then holding where it stopped).
    Stop,
    /// Following a trajectory.
    Trajectory(Active),
}

/// A trajectory being followed: its points after the state it started from.
#[derive(Debug, Clone, PartialEq)]
struct Active {
    /// Controller time of `time_from_start = 0` (s).
    start_s: f64,
    from_positions: Vec<f64>,
    from_velocities: Vec<f64>,
    points: Vec<Point>,
}

impl Active {
    /// The desired position of joint `j` at controller time `t_s`.
    fn position(&self, j: usize, t_s: f64) -> f64 {
        let tau = t_s - self.start_s;
        if tau <= 0.0 {
            return self.from_positions[j];
        }
        let mut q0 = self.from_positions[j];
        let mut v0 = Some(self.from_velocities[j]);
        let mut t0 = 0.0;
        for p in &self.points {
            if tau <= p.t_s {
                let q1 = p.positions[j];
                let span = p.t_s - t0;
                if span <= 0.0 {
                    return q1;
                }
                let s = (tau - t0) / span;
                return match (v0, &p.velocities) {
                    (Some(v0), Some(v)) => hermite(q0, v0 * span, q1, v[j] * span, s),
                    _ => q0 + (q1 - q0) * s,
                };
            }
            q0 = p.positions[j];
            v0 = p.velocities.as_ref().map(|v| v[j]);
            t0 = p.t_s;
        }
        q0
    }
}

/// The cubic Hermite curve from `q0` (tangent `m0`) to `q1` (tangent `m1`) at `s` in [0, 1].
fn hermite(q0: f64, m0: f64, q1: f64, m1: f64, s: f64) -> f64 {
    let (s2, s3) = (s * s, s * s * s);
    (2.0 * s3 - 3.0 * s2 + 1.0) * q0
        + (s3 - 2.0 * s2 + s) * m0
        + (-2.0 * s3 + 3.0 * s2) * q1
        + (s3 - s2) * m1
}

/// The controller: the arm, what it follows, and the controller clock.
struct Controller {
    arm: SimulatedArm,
    follow: Follow,
    /// Controller time (s), advanced by each tick.
    t_s: f64,
    /// Scratch: the command of one tick.
    target: Vec<f64>,
    feed_forward: Vec<f64>,
}

impl Controller {
    fn new(arm: SimulatedArm) -> Self {
        let n = arm.positions().len();
        Self {
            follow: Follow::Hold(arm.positions().to_vec()),
            arm,
            t_s: 0.0,
            target: vec![0.0; n],
            feed_forward: vec![0.0; n],
        }
    }

    /// Takes up a trajectory at this tick; `now_ns` is the wall clock, for a stamped start.
    fn start(&mut self, plan: Plan, now_ns: i64) {
        if plan.points.is_empty() {
            self.arm.command_stop();
            self.follow = Follow::Stop;
            return;
        }
        let start_s = if plan.start_ns == 0 {
            self.t_s
        } else {
            self.t_s + (plan.start_ns - now_ns) as f64 * 1e-9
        };
        self.follow = Follow::Trajectory(Active {
            start_s,
            from_positions: self.arm.positions().to_vec(),
            from_velocities: self.arm.velocities().to_vec(),
            points: plan.points,
        });
    }

    /// One control tick of `dt_s`. Following a trajectory, each joint moves at the
    /// trajectory's speed over the tick (a feed-forward) and closes its error to where the
    /// trajectory is now; the arm's limits bound both. The arm advances its target by the
    /// feed-forward before it closes the error, hence the target one feed-forward step back.
    fn tick(&mut self, dt_s: f64) -> Result<(), sightline_robot::RobotError> {
        match &self.follow {
            Follow::Hold(q) => self.arm.command(q, None)?,
            Follow::Stop => {}
            Follow::Trajectory(active) => {
                for j in 0..self.target.len() {
                    let now = active.position(j, self.t_s);
                    let next = active.position(j, self.t_s + dt_s);
                    let v = (next - now) / dt_s;
                    self.feed_forward[j] = v;
                    self.target[j] = now - v * dt_s;
                }
                self.arm.command(&self.target, Some(&self.feed_forward))?;
            }
        }
        self.arm.step(dt_s);
        self.t_s += dt_s;
        Ok(())
    }
}

fn check_args(args: &Args) -> Result<(String, String), CliError> {
    if !(args.rate_hz.is_finite() && args.rate_hz > 0.0 && args.rate_hz <= 2000.0) {
        return Err(CliError::usage(anyhow!(
            "--rate-hz {} is not in (0, 2000]",
            args.rate_hz
        )));
    }
    let topic = |flag: &str, t: &str| {
        fully_qualified("/", t).map_err(|e| CliError::usage(anyhow!("{flag}: {e}")))
    };
    let states = topic("--joint-states-topic", &args.joint_states_topic)?;
    let trajectories = topic("--trajectory-topic", &args.trajectory_topic)?;
    args.zenoh
        .to_config(&edge_camera::agent::default_endpoints())
        .map_err(CliError::usage)?;
    Ok((states, trajectories))
}

pub fn run(args: Args) -> Result<(), CliError> {
    let (states_topic, trajectory_topic) = check_args(&args)?;
    let model = load_model(args.urdf.as_deref())?;
    let arm = arm(&args, &model)?;
    let runtime = sightline_transport::process::runtime()
        .context("starting the runtime")
        .map_err(CliError::failure)?;
    runtime.block_on(serve(
        &args,
        model.dof_names(),
        arm,
        &states_topic,
        &trajectory_topic,
    ))
}

async fn serve(
    args: &Args,
    joints: Vec<String>,
    arm: SimulatedArm,
    states_topic: &str,
    trajectory_topic: &str,
) -> Result<(), CliError> {
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    let session = args
        .zenoh
        .open(&edge_camera::agent::default_endpoints())
        .await
        .map_err(CliError::failure)?;
    let settings = Ros2Settings {
        domain: args.ros_domain,
        ..Ros2Settings::default()
    };
    let node = Ros2Node::new(&session, &settings, NODE_NAME)
        .await
        .map_err(CliError::failure)?;
    let inbox = Arc::new(Mutex::new(Inbox::new(joints.clone())));
    let for_callback = Arc::clone(&inbox);
    let subscription = node
        .subscriber::<JointTrajectory, _>(trajectory_topic, Qos::DEFAULT, move |r| {
            lock(&for_callback).take(r)
        })
        .await
        .map_err(CliError::failure)?;
    let publisher = node
        .publisher::<JointState>(states_topic, Qos::DEFAULT)
        .await
        .map_err(CliError::failure)?;
    println!(
        "sim-controller ready: {} joints, JointState on {states_topic} ({}), following {trajectory_topic} ({}) at {} Hz",
        joints.len(),
        publisher.key(),
        subscription.key(),
        args.rate_hz
    );

    let dt_s = 1.0 / args.rate_hz;
    let mut controller = Controller::new(arm);
    let mut state = JointState {
        header: Header {
            stamp: Time::default(),
            frame_id: String::new(),
        },
        name: joints,
        position: Vec::new(),
        velocity: Vec::new(),
        effort: Vec::new(),
    };
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(dt_s));
    // A late tick is caught up, so the arm keeps time with the wall clock.
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
    let (mut published, mut publish_errors, mut started) = (0u64, 0u64, 0u64);
    let mut publish_throttle = Throttle::new(DROP_LOG_INTERVAL);
    let mut last_summary = Instant::now();
    let signal = loop {
        tokio::select! {
            _ = ticker.tick() => {}
            signal = &mut shutdown => break signal,
        }
        let newest = lock(&inbox).newest.take();
        if let Some(plan) = newest {
            controller.start(plan, now_ns());
            started += 1;
        }
        controller
            .tick(dt_s)
            .context("commanding the simulated arm")
            .map_err(CliError::failure)?;
        state.header.stamp = Time::from_ns(now_ns());
        state.position.clear();
        state.position.extend_from_slice(controller.arm.positions());
        state.velocity.clear();
        state
            .velocity
            .extend_from_slice(controller.arm.velocities());
        match publisher.publish(&state).await {
            Ok(()) => published += 1,
            Err(e) => {
                publish_errors += 1;
                if let Some(n) = publish_throttle.allow("publish", Instant::now()) {
                    eprintln!(
                        "sim-controller: {e} ({publish_errors} errors, {n} not logged since the last)"
                    );
                }
            }
        }
        if last_summary.elapsed() >= SUMMARY_INTERVAL {
            last_summary = Instant::now();
            let inbox = lock(&inbox);
            eprintln!(
                "sim-controller: {published} joint states published, {} trajectories received ({started} followed), dropped {}",
                inbox.received,
                inbox.drops_json()
            );
        }
    };
    eprintln!("sim-controller: {}: exiting", signal.name());
    let counters = {
        let inbox = lock(&inbox);
        serde_json::json!({
            "joint_states_published": published,
            "joint_state_publish_errors": publish_errors,
            "trajectories_received": inbox.received,
            "trajectories_followed": started,
            "trajectories_superseded": inbox.superseded,
            "trajectories_dropped": inbox.drops_json(),
        })
    };
    println!("counters {counters}");
    drop((subscription, publisher, node));
    session
        .close()
        .await
        .map_err(|e| CliError::failure(anyhow!("closing the zenoh session: {e}")))
}

#[cfg(test)]
mod tests {
    use sightline_wire::ros2::joints::trajectory_to;
    use sightline_wire::ros2::msg::{Duration as RosDuration, JointTrajectoryPoint};

    use super::*;

    fn shipped() -> (RobotModel, SimulatedArm) {
        let model = load_model(None).unwrap();
        let q0 = ScenarioFile::paper().robot.initial_joints_rad;
        let arm = SimulatedArm::from_model(&model, &q0).unwrap();
        (model, arm)
    }

    #[test]
    fn a_point_one_tick_ahead_is_landed_in_that_tick_and_its_speed_kept() {
        let (model, arm) = shipped();
        let names = model.dof_names();
        let mut c = Controller::new(arm);
        let dt = 0.004;
        let mut q = c.arm.positions().to_vec();
        let v = [0.2, -0.1, 0.0, 0.3, 0.0, -0.2, 0.1];
        // Start at rest, then a set point stream that accelerates within the limits.
        for k in 0..100 {
            let scale = (f64::from(k + 1) * 0.05).min(1.0);
            let vk: Vec<f64> = v.iter().map(|x| x * scale).collect();
            for (q, v) in q.iter_mut().zip(&vk) {
                *q += v * dt;
            }
            let plan = plan_of(&trajectory_to(&names, &q, &vk, dt), &names).unwrap();
            c.start(plan, 0);
            c.tick(dt).unwrap();
            for (j, (at, want)) in c.arm.positions().iter().zip(&q).enumerate() {
                assert!(
                    (at - want).abs() < 1e-9,
                    "tick {k} joint {j}: {at} vs {want}"
                );
            }
        }
        // No further trajectory: the arm holds the last point (decelerating within its limits).
        for _ in 0..200 {
            c.tick(dt).unwrap();
        }
        assert!(c.arm.is_at_rest());
        for (j, (at, want)) in c.arm.positions().iter().zip(&q).enumerate() {
            assert!((at - want).abs() < 0.01, "joint {j}: {at} vs {want}");
        }
    }

    #[test]
    fn a_long_trajectory_is_followed_to_its_end_within_the_limits() {
        let (model, arm) = shipped();
        let names = model.dof_names();
        let mut c = Controller::new(arm);
        let q0 = c.arm.positions().to_vec();
        let goal: Vec<f64> = q0.iter().map(|q| q + 0.3).collect();
        let t = JointTrajectory {
            header: Header::default(),
            joint_names: names.iter().rev().cloned().collect(),
            points: vec![JointTrajectoryPoint {
                positions: goal.iter().rev().copied().collect(),
                velocities: Vec::new(),
                accelerations: Vec::new(),
                effort: Vec::new(),
                time_from_start: RosDuration::from_secs_f64(1.0),
            }],
        };
        c.start(plan_of(&t, &names).unwrap(), 0);
        let limits = c.arm.limits().to_vec();
        let dt = 0.004;
        let mut v_prev = c.arm.velocities().to_vec();
        for k in 0..500 {
            c.tick(dt).unwrap();
            for (j, l) in limits.iter().enumerate() {
                let v = c.arm.velocities()[j];
                assert!(v.abs() <= l.velocity + 1e-9, "tick {k} joint {j}");
                assert!((v - v_prev[j]).abs() <= l.acceleration * dt + 1e-9);
            }
            v_prev = c.arm.velocities().to_vec();
            if k == 124 {
                // Half way in time: the linear interpolation's middle.
                let mid = c.arm.positions()[0];
                assert!((mid - (q0[0] + 0.15)).abs() < 0.01, "{mid}");
            }
        }
        for (j, g) in goal.iter().enumerate() {
            assert!((c.arm.positions()[j] - g).abs() < 1e-6, "joint {j}");
        }
    }

    #[test]
    fn an_empty_trajectory_stops_the_arm_where_it_is() {
        let (model, arm) = shipped();
        let names = model.dof_names();
        let mut c = Controller::new(arm);
        let q: Vec<f64> = c.arm.positions().iter().map(|q| q + 0.5).collect();
        c.start(
            plan_of(&trajectory_to(&names, &q, &[], 0.5), &names).unwrap(),
            0,
        );
        for _ in 0..50 {
            c.tick(0.004).unwrap();
        }
        assert!(!c.arm.is_at_rest());
        let empty = JointTrajectory {
            joint_names: names.clone(),
            ..JointTrajectory::default()
        };
        c.start(plan_of(&empty, &names).unwrap(), 0);
        for _ in 0..100 {
            c.tick(0.004).unwrap();
        }
        assert!(c.arm.is_at_rest());
        assert!(c.arm.positions()[0] < q[0] - 0.1);
    }

    #[test]
    fn bad_trajectories_are_refused_with_their_reason() {
        let (model, _) = shipped();
        let names = model.dof_names();
        let q = vec![0.0; names.len()];
        let good = trajectory_to(&names, &q, &q, 0.004);
        assert!(plan_of(&good, &names).is_ok());
        let reason = |t: &JointTrajectory| plan_of(t, &names).unwrap_err().0;
        let mut t = good.clone();
        t.joint_names[0] = "joint_a1".into();
        assert_eq!(reason(&t), Refusal::JointNames);
        let mut t = good.clone();
        t.joint_names.pop();
        t.points[0].positions.pop();
        t.points[0].velocities.pop();
        assert_eq!(reason(&t), Refusal::JointNames);
        let mut t = good.clone();
        t.joint_names[1] = t.joint_names[0].clone();
        assert_eq!(reason(&t), Refusal::JointNames);
        let mut t = good.clone();
        t.points[0].positions.pop();
        assert_eq!(reason(&t), Refusal::Ragged);
        let mut t = good.clone();
        t.points[0].velocities[3] = f64::NAN;
        assert_eq!(reason(&t), Refusal::NonFinite);
        let mut t = good.clone();
        t.points.push(t.points[0].clone());
        assert_eq!(reason(&t), Refusal::BadTiming);
        let mut t = good;
        t.points[0].time_from_start = RosDuration {
            sec: -1,
            nanosec: 0,
        };
        assert_eq!(reason(&t), Refusal::BadTiming);
    }

    #[test]
    fn the_default_start_and_bad_starts() {
        let model = load_model(None).unwrap();
        assert_eq!(model.dof_names().len(), iiwa14::DOF);
        let args = |joints: Option<&str>| Args {
            ros_domain: 0,
            initial_joints: joints.map(str::to_owned),
            urdf: None,
            rate_hz: 250.0,
            joint_states_topic: "/joint_states".into(),
            trajectory_topic: "/t".into(),
            zenoh: ZenohArgs::default(),
        };
        assert!(arm(&args(None), &model).is_ok());
        for bad in ["0,0", "0,0,0,0,0,0,x", "9,0,0,0,0,0,0"] {
            assert!(
                matches!(arm(&args(Some(bad)), &model), Err(CliError::Usage(_))),
                "{bad}"
            );
        }
    }
}
