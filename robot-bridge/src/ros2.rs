//! The `ros2` backend: a ros2_control `joint_trajectory_controller` reached over rmw_zenoh,
//! on the bridge's own Zenoh session and Tokio runtime.
//!
//! - **State in**: `sensor_msgs/JointState` on the joint-states topic, read in the model's
//!   joint order by name ([`JointOrder`]; a driver's extra joints are ignored). A sample without
//!   rmw_zenoh's attachment, with a payload that is not a JointState's CDR, with joint names
//!   that do not cover the URDF's, ragged arrays or a non-finite value is dropped, counted by
//!   [`StateDrop`] reason and logged (at most once per interval per reason, with how many were
//!   not logged). The subscriber's callback runs on a Zenoh thread; it only decodes, checks
//!   and stores the newest state under a short lock.
//! - **[`Backend::read`]** returns that newest state, or an error when it is older than
//!   `state_timeout` by when it was received (the bridge's monotonic clock, so a controller's
//!   clock offset does not matter), or when none has arrived: the bridge goes to `Fault` and
//!   brakes. [`Ros2Backend::wait_for_state`] is the start-up grace the service gives the
//!   controller before the bridge is built on the first state.
//! - **Set points out**: each [`Backend::write`] hands the tick's set point to a publishing
//!   task through a [`watch`] channel and returns: the control tick never waits on the network.
//!   The task publishes it as a one-point `trajectory_msgs/JointTrajectory`
//!   ([`trajectory_to`]): the set point's positions and velocities, `time_from_start` = the
//!   tick, a zero stamp ("start now"). The set point is by definition where the arm should be at
//!   the end of the coming tick; a longer horizon would make the controller arrive later, so the
//!   arm would lag the set point (and the state the bridge publishes would lag its commands) by
//!   the difference. Each trajectory replaces the last (latest wins: a trajectory the task had
//!   no time to send before the next is superseded, and counted); braking set points stream the
//!   same way, and a stopped bridge streams its hold (the set point at rest, zero velocity).
//!   A publication error is reported by the next `write`, which faults the bridge.
//! - **When trajectories stop coming** the controller does what it does: a
//!   joint_trajectory_controller reaches the last point (one tick ahead) and holds it, which
//!   from speed is an abrupt stop. That is why every stop the bridge makes (watchdog, fault,
//!   shutdown) is streamed as braking set points, and why a late trajectory costs a short hold.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use sightline_transport::process::Throttle;
use sightline_transport::ros2::{
    Qos, Received, Ros2Error, Ros2Node, Ros2Publisher, Ros2Settings, Ros2Subscriber, SampleError,
    SampleErrorKind, fully_qualified, topic_key,
};
use sightline_transport::zenoh::Session;
use sightline_wire::ros2::RosMessage;
use sightline_wire::ros2::joints::{JointOrder, JointStateError, trajectory_to};
use sightline_wire::ros2::msg::{JointState, JointTrajectory};
use tokio::sync::{Notify, oneshot, watch};
use tokio::task::JoinHandle;

use crate::backend::{Backend, BackendCounters, BackendError, MeasuredState};
use crate::motion::SetPoint;
use crate::settings::Settings;

const NAME: &str = "ros2";

/// How long the service waits for the controller's first joint state before it gives up
/// (the bridge is built on that state, so it drives nothing before). Long enough for a
/// controller started alongside the bridge to come up and its route to form; a controller
/// that is not there by then is a deployment error, reported with the exit status 1.
pub const STARTUP_GRACE: Duration = Duration::from_secs(10);

/// Where the controller is and how fresh its state must be, resolved from the settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Config {
    pub ros: Ros2Settings,
    /// The bridge's node name on the ROS graph.
    pub node_name: String,
    /// Fully qualified.
    pub joint_states_topic: String,
    /// Fully qualified.
    pub trajectory_topic: String,
    pub state_timeout: Duration,
    /// Drops are logged at most once per this interval per reason.
    pub drop_log_interval: Duration,
}

impl Ros2Config {
    /// From checked settings ([`Settings::validate`] has checked the names).
    pub fn from_settings(settings: &Settings) -> Result<Self, Ros2Error> {
        let r = &settings.ros2;
        Ok(Self {
            ros: Ros2Settings {
                domain: r.domain,
                namespace: r.namespace.clone(),
                distro: r.distro,
            },
            node_name: node_name(&settings.robot_id),
            joint_states_topic: fully_qualified(&r.namespace, &r.joint_states_topic)?,
            trajectory_topic: fully_qualified(&r.namespace, &r.trajectory_topic)?,
            state_timeout: Duration::from_millis(r.state_timeout_ms),
            drop_log_interval: Duration::from_secs_f64(settings.gate.drop_log_interval_s),
        })
    }

    /// The data key expression the joint states arrive on.
    pub fn joint_states_key(&self) -> String {
        topic_key(self.ros.domain, &self.joint_states_topic, JointState::TYPE)
    }

    /// The data key expression the trajectories leave on.
    pub fn trajectory_key(&self) -> String {
        topic_key(
            self.ros.domain,
            &self.trajectory_topic,
            JointTrajectory::TYPE,
        )
    }
}

/// `sightline_bridge_<robot id>`, with every character a ROS node name cannot hold as `_`.
pub fn node_name(robot_id: &str) -> String {
    let id: String = robot_id
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("sightline_bridge_{id}")
}

/// Why a joint-state sample was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateDrop {
    /// No rmw_zenoh attachment (rmw_zenoh itself drops such samples).
    MissingAttachment,
    /// An attachment that is not rmw_zenoh's 33 bytes.
    BadAttachment,
    /// A payload that is not a JointState's CDR (truncated, another type's bytes).
    BadCdr,
    /// Names that do not cover the URDF's joints (missing or duplicated).
    JointNames,
    /// Positions or velocities not one per name.
    Ragged,
    /// A NaN or infinite position or velocity.
    NonFinite,
}

impl StateDrop {
    pub const ALL: [StateDrop; 6] = [
        Self::MissingAttachment,
        Self::BadAttachment,
        Self::BadCdr,
        Self::JointNames,
        Self::Ragged,
        Self::NonFinite,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::MissingAttachment => "missing_attachment",
            Self::BadAttachment => "bad_attachment",
            Self::BadCdr => "bad_cdr",
            Self::JointNames => "joint_names",
            Self::Ragged => "ragged",
            Self::NonFinite => "non_finite",
        }
    }

    /// Its name among the backend's counters.
    pub fn counter(self) -> &'static str {
        match self {
            Self::MissingAttachment => "joint_states_dropped_missing_attachment",
            Self::BadAttachment => "joint_states_dropped_bad_attachment",
            Self::BadCdr => "joint_states_dropped_bad_cdr",
            Self::JointNames => "joint_states_dropped_joint_names",
            Self::Ragged => "joint_states_dropped_ragged",
            Self::NonFinite => "joint_states_dropped_non_finite",
        }
    }

    fn of_sample(e: &SampleError) -> Self {
        match e.kind() {
            SampleErrorKind::MissingAttachment => Self::MissingAttachment,
            SampleErrorKind::BadAttachment => Self::BadAttachment,
            SampleErrorKind::BadCdr => Self::BadCdr,
        }
    }

    fn of_state(e: &JointStateError) -> Self {
        match e {
            JointStateError::Missing(..) | JointStateError::Duplicate(_) => Self::JointNames,
            JointStateError::Lengths { .. } | JointStateError::VelocityLengths { .. } => {
                Self::Ragged
            }
            JointStateError::NotFinite { .. } => Self::NonFinite,
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// What the subscriber's callback keeps: the newest good state and the drops.
struct Inbox {
    order: JointOrder,
    positions: Vec<f64>,
    velocities: Vec<f64>,
    /// Scratch for a sample being read, swapped in when it is good.
    next_positions: Vec<f64>,
    next_velocities: Vec<f64>,
    received_at: Option<Instant>,
    received: u64,
    drops: [u64; StateDrop::ALL.len()],
    /// One per reason, so that one kind of bad sample cannot hide another.
    throttles: Vec<Throttle>,
    key: String,
}

impl Inbox {
    fn new(names: Vec<String>, key: String, log_interval: Duration) -> Self {
        Self {
            order: JointOrder::new(names),
            positions: Vec::new(),
            velocities: Vec::new(),
            next_positions: Vec::new(),
            next_velocities: Vec::new(),
            received_at: None,
            received: 0,
            drops: [0; StateDrop::ALL.len()],
            throttles: vec![Throttle::new(log_interval); StateDrop::ALL.len()],
            key,
        }
    }

    /// Takes one sample; true when it became the newest state.
    fn take(&mut self, sample: Result<Received<JointState>, SampleError>) -> bool {
        let result = match &sample {
            Err(e) => Err((StateDrop::of_sample(e), e.to_string())),
            Ok(r) => self
                .order
                .read(
                    &r.message,
                    &mut self.next_positions,
                    &mut self.next_velocities,
                )
                .map_err(|e| {
                    let reason = StateDrop::of_state(&e);
                    let detail = if reason == StateDrop::JointNames {
                        format!(
                            "{}: {e} (the URDF's joints are {:?})",
                            self.key,
                            self.order.names()
                        )
                    } else {
                        format!("{}: {e}", self.key)
                    };
                    (reason, detail)
                }),
        };
        match result {
            Ok(()) => {
                std::mem::swap(&mut self.positions, &mut self.next_positions);
                std::mem::swap(&mut self.velocities, &mut self.next_velocities);
                self.received_at = Some(Instant::now());
                self.received += 1;
                true
            }
            Err((reason, detail)) => {
                let i = reason.index();
                self.drops[i] += 1;
                if let Some(not_logged) = self.throttles[i].allow(reason.name(), Instant::now()) {
                    tracing::warn!(
                        reason = reason.name(),
                        count = self.drops[i],
                        not_logged_since_last = not_logged,
                        "dropped a joint state: {detail}"
                    );
                }
                false
            }
        }
    }

    fn dropped(&self) -> String {
        let parts: Vec<String> = StateDrop::ALL
            .iter()
            .filter(|r| self.drops[r.index()] > 0)
            .map(|r| format!("{} {}", r.name(), self.drops[r.index()]))
            .collect();
        if parts.is_empty() {
            "none dropped".into()
        } else {
            format!("dropped: {}", parts.join(", "))
        }
    }
}

fn lock(inbox: &Mutex<Inbox>) -> MutexGuard<'_, Inbox> {
    // Every update is complete before it unlocks: a poisoned lock is still consistent.
    inbox.lock().unwrap_or_else(|e| e.into_inner())
}

/// The set point of one tick, as the publishing task takes it.
#[derive(Debug, Clone, Default)]
struct Outgoing {
    /// Counts the writes, so that the task can count what it never sent.
    seq: u64,
    positions: Vec<f64>,
    velocities: Vec<f64>,
    seconds_ahead: f64,
}

/// What the publishing task reports back.
#[derive(Debug, Default)]
struct Published {
    sent: AtomicU64,
    superseded: AtomicU64,
    errors: AtomicU64,
    last_error: Mutex<Option<String>>,
}

/// The controller behind the bridge, as a ros2_control `joint_trajectory_controller`.
pub struct Ros2Backend {
    names: Vec<String>,
    inbox: Arc<Mutex<Inbox>>,
    arrived: Arc<Notify>,
    outbox: watch::Sender<Outgoing>,
    published: Arc<Published>,
    /// Publication errors already reported as a fault.
    errors_seen: u64,
    state_timeout: Duration,
    /// Whether the last read found a fresh state (to count each loss once).
    fresh: bool,
    state_timeouts: u64,
    joint_states_topic: String,
}

/// The Zenoh side of a [`Ros2Backend`]: the node, its subscription and the publishing task.
/// Keep it while the bridge runs; [`Ros2Link::finish`] sends what is left and ends the task.
pub struct Ros2Link {
    _node: Ros2Node,
    _subscriber: Ros2Subscriber,
    stop: oneshot::Sender<()>,
    task: JoinHandle<()>,
}

impl Ros2Link {
    /// Publishes the last set point if the task has not yet (the hold of a bridge that has
    /// stopped), then ends the task; waits at most `within`.
    pub async fn finish(self, within: Duration) {
        // An error means the task has ended already.
        let _ = self.stop.send(());
        match tokio::time::timeout(within, self.task).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::error!("the trajectory publisher failed: {e}"),
            Err(_) => tracing::warn!(
                "the trajectory publisher did not finish within {within:?}; the last set point may not have been sent"
            ),
        }
    }
}

impl Ros2Backend {
    /// Declares the node, the joint-state subscription and the trajectory publisher on
    /// `session`, and starts the publishing task on the current Tokio runtime. `joint_names`
    /// are the model's, in its order.
    pub async fn connect(
        session: &Session,
        config: &Ros2Config,
        joint_names: Vec<String>,
    ) -> Result<(Self, Ros2Link), BackendError> {
        let declare = |e: Ros2Error| BackendError::Controller {
            backend: NAME,
            message: e.to_string(),
        };
        let node = Ros2Node::new(session, &config.ros, &config.node_name)
            .await
            .map_err(declare)?;
        let inbox = Arc::new(Mutex::new(Inbox::new(
            joint_names.clone(),
            config.joint_states_key(),
            config.drop_log_interval,
        )));
        let arrived = Arc::new(Notify::new());
        let (for_callback, notify) = (Arc::clone(&inbox), Arc::clone(&arrived));
        let subscriber = node
            .subscriber::<JointState, _>(&config.joint_states_topic, Qos::DEFAULT, move |r| {
                if lock(&for_callback).take(r) {
                    notify.notify_one();
                }
            })
            .await
            .map_err(declare)?;
        let publisher = node
            .publisher::<JointTrajectory>(&config.trajectory_topic, Qos::DEFAULT)
            .await
            .map_err(declare)?;
        let (outbox, updates) = watch::channel(Outgoing::default());
        let (stop, stopped) = oneshot::channel();
        let published = Arc::new(Published::default());
        let task = tokio::spawn(stream_trajectories(
            publisher,
            joint_names.clone(),
            updates,
            stopped,
            Arc::clone(&published),
            config.drop_log_interval,
        ));
        tracing::info!(
            node = config.node_name,
            domain = config.ros.domain,
            joint_states = %config.joint_states_key(),
            trajectories = %config.trajectory_key(),
            "ros2 backend: reading {}, streaming to {}",
            config.joint_states_topic,
            config.trajectory_topic
        );
        let backend = Self {
            names: joint_names,
            inbox,
            arrived,
            outbox,
            published,
            errors_seen: 0,
            state_timeout: config.state_timeout,
            fresh: false,
            state_timeouts: 0,
            joint_states_topic: config.joint_states_topic.clone(),
        };
        let link = Ros2Link {
            _node: node,
            _subscriber: subscriber,
            stop,
            task,
        };
        Ok((backend, link))
    }

    /// Waits until a good joint state has arrived, at most `within`.
    pub async fn wait_for_state(&self, within: Duration) -> Result<(), BackendError> {
        let deadline = tokio::time::Instant::now() + within;
        loop {
            // Registered before the check, so an arrival in between is not missed.
            let notified = self.arrived.notified();
            if lock(&self.inbox).received_at.is_some() {
                return Ok(());
            }
            if tokio::time::timeout_at(deadline, notified).await.is_err() {
                let inbox = lock(&self.inbox);
                return Err(BackendError::Controller {
                    backend: NAME,
                    message: format!(
                        "no usable joint state on {} ({}) within {:.1} s ({}); is the controller up, on this ROS domain and Zenoh network?",
                        self.joint_states_topic,
                        inbox.key,
                        within.as_secs_f64(),
                        inbox.dropped()
                    ),
                });
            }
        }
    }
}

impl Backend for Ros2Backend {
    fn name(&self) -> &'static str {
        NAME
    }

    fn joint_names(&self) -> &[String] {
        &self.names
    }

    fn write(&mut self, setpoint: &SetPoint, dt_s: f64) -> Result<(), BackendError> {
        let errors = self.published.errors.load(Ordering::Relaxed);
        if errors > self.errors_seen {
            self.errors_seen = errors;
            let last = self
                .published
                .last_error
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clone()
                .unwrap_or_default();
            return Err(BackendError::Controller {
                backend: NAME,
                message: format!("publishing the trajectory: {last}"),
            });
        }
        if self.outbox.is_closed() {
            return Err(BackendError::Controller {
                backend: NAME,
                message: "the trajectory publisher has stopped".into(),
            });
        }
        self.outbox.send_modify(|o| {
            o.seq += 1;
            o.positions.clone_from(&setpoint.positions);
            o.velocities.clone_from(&setpoint.velocities);
            o.seconds_ahead = dt_s;
        });
        Ok(())
    }

    fn read(&mut self, state: &mut MeasuredState) -> Result<(), BackendError> {
        let inbox = lock(&self.inbox);
        let stale = match inbox.received_at {
            None => Some(format!(
                "no joint state has arrived on {} ({})",
                self.joint_states_topic, inbox.key
            )),
            Some(at) if at.elapsed() > self.state_timeout => Some(format!(
                "the newest joint state on {} is {:.0} ms old (state_timeout_ms = {}): the controller stopped reporting ({})",
                self.joint_states_topic,
                at.elapsed().as_secs_f64() * 1e3,
                self.state_timeout.as_millis(),
                inbox.dropped()
            )),
            Some(_) => None,
        };
        if let Some(message) = stale {
            if std::mem::take(&mut self.fresh) {
                self.state_timeouts += 1;
            }
            return Err(BackendError::Controller {
                backend: NAME,
                message,
            });
        }
        if !self.fresh {
            self.fresh = true;
        }
        state.positions.clone_from(&inbox.positions);
        state.velocities.clone_from(&inbox.velocities);
        Ok(())
    }

    fn counters(&self) -> BackendCounters {
        let mut c = BackendCounters::new();
        {
            let inbox = lock(&self.inbox);
            c.insert("joint_states", inbox.received);
            for r in StateDrop::ALL {
                c.insert(r.counter(), inbox.drops[r.index()]);
            }
        }
        c.insert("state_timeouts", self.state_timeouts);
        let p = &self.published;
        c.insert("trajectories_sent", p.sent.load(Ordering::Relaxed));
        c.insert(
            "trajectories_superseded",
            p.superseded.load(Ordering::Relaxed),
        );
        c.insert(
            "trajectory_publish_errors",
            p.errors.load(Ordering::Relaxed),
        );
        c
    }
}

/// Publishes the newest set point as a one-point trajectory whenever it changes, until
/// `stop` (after sending one not yet sent) or until the backend is dropped.
async fn stream_trajectories(
    publisher: Ros2Publisher<JointTrajectory>,
    names: Vec<String>,
    mut updates: watch::Receiver<Outgoing>,
    mut stop: oneshot::Receiver<()>,
    published: Arc<Published>,
    log_interval: Duration,
) {
    let mut trajectory = trajectory_to(&names, &[], &[], 0.0);
    let mut last_seq = 0u64;
    let mut throttle = Throttle::new(log_interval);
    loop {
        let stopping = tokio::select! {
            biased;
            changed = updates.changed() => {
                if changed.is_err() {
                    break;
                }
                false
            }
            _ = &mut stop => true,
        };
        if stopping && !updates.has_changed().unwrap_or(false) {
            break;
        }
        {
            let o = updates.borrow_and_update();
            let point = &mut trajectory.points[0];
            point.positions.clone_from(&o.positions);
            point.velocities.clone_from(&o.velocities);
            point.time_from_start =
                sightline_wire::ros2::msg::Duration::from_secs_f64(o.seconds_ahead);
            let skipped = o.seq.saturating_sub(last_seq).saturating_sub(1);
            published.superseded.fetch_add(skipped, Ordering::Relaxed);
            last_seq = o.seq;
        }
        match publisher.publish(&trajectory).await {
            Ok(()) => {
                published.sent.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => {
                let n = published.errors.fetch_add(1, Ordering::Relaxed) + 1;
                if let Some(not_logged) = throttle.allow("publish", Instant::now()) {
                    tracing::error!(
                        count = n,
                        not_logged_since_last = not_logged,
                        "ros2 backend: {e}"
                    );
                }
                *published
                    .last_error
                    .lock()
                    .unwrap_or_else(|p| p.into_inner()) = Some(e.to_string());
            }
        }
        if stopping {
            break;
        }
    }
}
