//! The camera on the network: a Zenoh session, the input subscriptions, the two stream
//! publishers, the `CameraInfo` queryable, the liveliness token, and the capture loop at
//! the camera's rate.
//!
//! Inputs are decoded in the subscriber callbacks (small messages) and kept in
//! [`SharedInputs`]; the capture loop runs on its own thread, snapshots them, renders,
//! encodes and publishes with `put().wait()`. Publications are latest-wins: congestion
//! drops a frame rather than queueing it.
//!
//! A source with a network feed (a ROS 2 driver, [`crate::source::Ros2Feed`]) is subscribed
//! here too, and paced by its frames: the loop captures as each depth image arrives (no
//! sooner than `rate_hz` allows, when set), and wakes after the feed's silence period to
//! report a silent topic. Its `CameraInfo` is answered once its first frame went out (its
//! intrinsics come from the driver), with what the source says then.

use std::future::Future;
use std::sync::mpsc::{self, RecvTimeoutError, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sightline_schemas::keys::Role;
use sightline_schemas::{CameraInfo, KeyError, Keys, WireMessage};
use sightline_transport::process::{Shutdown, Throttle, memory_mb};
use sightline_transport::ros2::Ros2Error;
use sightline_transport::zenoh::pubsub::{Publisher, Subscriber};
use sightline_transport::zenoh::qos::Priority;
use sightline_transport::zenoh::query::Queryable;
use sightline_transport::zenoh::{Session, Wait};
use sightline_transport::{DefaultEndpoints, TransportError, ZenohArgs, now_ns, stream_publisher};
use sightline_wire::CameraDescription;
use tracing::{info, warn};

use crate::camera::{Camera, CameraCounters, FrameOutput};
use crate::inputs::{InputCounters, Inputs, SharedInputs};
use crate::settings::{Settings, SettingsError};
use crate::skip::Skip;
use crate::source::{Ros2Counters, Ros2Feed, Wake};

/// Why the agent could not run.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error(transparent)]
    Keys(#[from] KeyError),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Ros2(#[from] Ros2Error),
    #[error("declaring {what} on `{key}`: {reason}")]
    Declare {
        what: &'static str,
        key: String,
        reason: String,
    },
    #[error("the capture loop stopped abnormally: {0}")]
    Loop(String),
}

/// Why the capture loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndReason {
    /// Asked to stop (a signal, or the caller's future).
    Shutdown,
    /// A recording that does not loop played its last frame.
    EndOfRecording,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    pub camera: CameraCounters,
    pub inputs: InputCounters,
    /// A ROS 2 source's messages, taken and dropped.
    pub ros2: Option<Ros2Counters>,
    pub publish_errors: u64,
    pub ended_by: EndReason,
}

impl std::fmt::Display for RunSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = &self.camera;
        write!(
            f,
            "{} frames published, {} ticks skipped, {} detections ({} found the target), {} \
             publish errors; inputs: {}",
            c.frames, c.skipped, c.detections, c.target_found, self.publish_errors, self.inputs
        )?;
        if let Some(ros2) = &self.ros2 {
            write!(f, "; ROS 2: {ros2}")?;
        }
        Ok(())
    }
}

fn declare_error(what: &'static str, key: &str, e: impl std::fmt::Display) -> AgentError {
    AgentError::Declare {
        what,
        key: key.to_owned(),
        reason: e.to_string(),
    }
}

/// The built-in endpoints of a camera (and of the sim node): connect to the local hub
/// ([`DefaultEndpoints::spoke`]) and also listen on an ephemeral loopback port. Peers that
/// connect to a peer hub reach the hub but not each other unless they can mesh: the hub
/// gossips each spoke's listening locator and the spokes connect directly, so the world
/// state (sim node) and the joint state (bridge) reach the camera without a router.
pub fn default_endpoints() -> DefaultEndpoints {
    let mut endpoints = DefaultEndpoints::spoke();
    endpoints.listen = vec!["tcp/127.0.0.1:0".into()];
    endpoints
}

/// Subscribes a simulated camera to the sim node's world state ([`Keys::world_state`]) and
/// the arm's joint state ([`Keys::robot_state`] of `source.sim.robot_id`), decoding into
/// `inputs` (a recording and a ROS 2 camera need neither). Keep the subscribers alive.
pub async fn subscribe_inputs(
    session: &Session,
    keys: &Keys,
    settings: &Settings,
    inputs: &Arc<SharedInputs>,
) -> Result<Vec<Subscriber<()>>, AgentError> {
    let world_key = keys.world_state();
    let state_key = keys.robot_state(&settings.source.sim.robot_id)?;
    let mut subscribers = Vec::new();
    for (key, is_world) in [(world_key, true), (state_key, false)] {
        let inputs = Arc::clone(inputs);
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let mut inputs = inputs.lock();
                // A bad buffer is counted in the inputs and reported by the loop.
                let _ = if is_world {
                    inputs.on_world_state(&bytes, now_ns())
                } else {
                    inputs.on_joint_state(&bytes, now_ns())
                };
            })
            .await
            .map_err(|e| declare_error("a subscriber", &key, e))?;
        subscribers.push(subscriber);
    }
    Ok(subscribers)
}

/// The `CameraInfo` the queryable answers with: `None` until the camera knows its
/// intrinsics.
type InfoTemplate = Arc<Mutex<Option<CameraInfo>>>;

/// Answers `CameraInfo` queries on `info_key` with the template, stamped now (plus the
/// settings' clock offset); no answer while the template is empty.
async fn declare_camera_info(
    session: &Session,
    info_key: String,
    template: InfoTemplate,
    offset_ns: i64,
) -> Result<Queryable<()>, AgentError> {
    let reply_key = info_key.clone();
    let queries = std::sync::atomic::AtomicU64::new(0);
    session
        .declare_queryable(info_key.clone())
        .callback(move |query| {
            let held = template
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .clone();
            let Some(mut info) = held else {
                return;
            };
            info.header.stamp_ns = now_ns().saturating_add(offset_ns).max(0);
            info.header.seq = queries.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if let Err(e) = query.reply(reply_key.clone(), info.encode()).wait() {
                warn!("replying to a camera info query: {e}");
            }
        })
        .await
        .map_err(|e| declare_error("the camera info queryable", &info_key, e))
}

/// Runs `camera` with `settings` over a Zenoh session from `zenoh` (default:
/// [`default_endpoints`]) until `shutdown` completes or a non-looping recording ends.
pub async fn run(
    settings: &Settings,
    camera: Camera,
    zenoh: &ZenohArgs,
    shutdown: impl Future<Output = Shutdown>,
) -> Result<RunSummary, AgentError> {
    let keys = settings.keys()?;
    let id = camera.camera_id().to_owned();
    let session = zenoh.open(&default_endpoints()).await?;
    let joint_names = camera.joint_names();
    let inputs = Arc::new(SharedInputs::new(Inputs::new(
        joint_names.clone().unwrap_or_default(),
    )));
    let subscribers = if joint_names.is_some() {
        subscribe_inputs(&session, &keys, settings, &inputs).await?
    } else {
        Vec::new()
    };
    let feed = camera.feed().cloned();
    let ros2_subscriptions = match &feed {
        Some(feed) => Some(feed.subscribe(&session).await?),
        None => None,
    };
    let depth = stream_publisher(&session, keys.camera_depth(&id)?, Priority::Data).await?;
    let markers = stream_publisher(&session, keys.camera_markers(&id)?, Priority::DataHigh).await?;
    let offset_ns = settings.clock_offset_ms.saturating_mul(1_000_000);
    // A fed source learns its intrinsics from its first frames.
    let template: InfoTemplate =
        Arc::new(Mutex::new(feed.is_none().then(|| camera.camera_info(0, 0))));
    let queryable = declare_camera_info(
        &session,
        keys.camera_info(&id)?,
        Arc::clone(&template),
        offset_ns,
    )
    .await?;
    let alive_key = keys.alive(Role::Camera, &id)?;
    let token = session
        .liveliness()
        .declare_token(alive_key.clone())
        .await
        .map_err(|e| declare_error("the liveliness token", &alive_key, e))?;
    let k = camera.description().intrinsics;
    let rate_hz = camera.description().rate_hz;
    match &feed {
        Some(feed) => {
            let (depth_topic, info_topic, image_topic) = feed.topics();
            info!(
                "camera {id}: ROS 2 depth {depth_topic}, camera info {info_topic}, {}; {}, \
                 codec {}, publishing under {}/camera/{id}/ (clock offset {} ms)",
                image_topic.map_or("no marker detection".to_owned(), |t| format!(
                    "markers read in {t}"
                )),
                if rate_hz > 0.0 {
                    format!("at most {rate_hz} Hz")
                } else {
                    "at the driver's rate".to_owned()
                },
                settings.codec,
                keys.prefix(),
                settings.clock_offset_ms
            );
        }
        None => info!(
            "camera {id}: {}x{} at {} Hz, codec {}, publishing under {}/camera/{id}/ ({} clock offset {} ms)",
            k.width,
            k.height,
            rate_hz,
            settings.codec,
            keys.prefix(),
            if joint_names.is_some() {
                "simulated;"
            } else {
                "recorded;"
            },
            settings.clock_offset_ms
        ),
    }

    // For whoever started this process: everything is declared.
    println!("ready: camera {id}");
    let (stop_tx, stop_rx) = mpsc::channel::<()>();
    let loop_inputs = Arc::clone(&inputs);
    let options = LoopOptions {
        // Validated rates are finite and at most 1 kHz; 0 (a fed source at its driver's
        // rate) is no pause.
        period: if rate_hz > 0.0 {
            Duration::from_secs_f64(1.0 / rate_hz)
        } else {
            Duration::ZERO
        },
        status_every: (settings.status_every_s > 0.0)
            .then(|| Duration::from_secs_f64(settings.status_every_s)),
    };
    let outputs = Outputs {
        depth,
        markers,
        info: template,
    };
    let mut capture = tokio::task::spawn_blocking(move || {
        capture_loop(camera, &loop_inputs, &outputs, options, &stop_rx)
    });
    let joined = tokio::select! {
        joined = &mut capture => joined,
        _ = shutdown => {
            // The loop may already be gone (it ended on its own): then nobody listens.
            let _ = stop_tx.send(());
            if let Some(feed) = &feed {
                feed.interrupt();
            }
            capture.await
        }
    };
    let (counters, publish_errors, ended_by) =
        joined.map_err(|e| AgentError::Loop(e.to_string()))?;
    drop(token);
    drop(queryable);
    drop(subscribers);
    drop(ros2_subscriptions);
    if let Err(e) = session.close().await {
        warn!("closing the zenoh session: {e}");
    }
    let inputs = inputs.lock().counters();
    Ok(RunSummary {
        camera: counters,
        inputs,
        ros2: feed.map(|f| f.counters()),
        publish_errors,
        ended_by,
    })
}

#[derive(Debug, Clone, Copy)]
struct LoopOptions {
    /// Between ticks on the clock; for a fed source, the least time between captures.
    period: Duration,
    status_every: Option<Duration>,
}

/// Where the capture loop's output goes.
struct Outputs {
    depth: Publisher<'static>,
    markers: Publisher<'static>,
    /// What the `CameraInfo` queryable answers.
    info: InfoTemplate,
}

/// What the capture loop says, and how often.
struct Reporter {
    id: String,
    skips: Throttle,
    drops: Throttle,
    put_errors: Throttle,
    publish_errors: u64,
    skipping: bool,
    dropped_seen: u64,
    last_status: (Instant, u64),
    status_every: Option<Duration>,
}

impl Reporter {
    fn new(id: String, status_every: Option<Duration>) -> Self {
        Self {
            id,
            skips: Throttle::new(Duration::from_secs(5)),
            drops: Throttle::new(Duration::from_secs(1)),
            put_errors: Throttle::new(Duration::from_secs(5)),
            publish_errors: 0,
            skipping: false,
            dropped_seen: 0,
            last_status: (Instant::now(), 0),
            status_every,
        }
    }

    /// Publishes a frame's buffers, counting and reporting failures.
    fn publish(
        &mut self,
        frame: FrameOutput,
        depth: &Publisher<'static>,
        markers: &Publisher<'static>,
        now: Instant,
    ) {
        let id = &self.id;
        if self.skipping {
            info!("camera {id}: publishing again");
            self.skipping = false;
            self.skips.reset();
        }
        if let Some(m) = frame.markers
            && let Err(e) = markers.put(m).wait()
        {
            self.publish_errors += 1;
            if self.put_errors.allow("put", now).is_some() {
                warn!("camera {id}: publishing detections: {e}");
            }
        }
        if let Err(e) = depth.put(frame.depth).wait() {
            self.publish_errors += 1;
            if self.put_errors.allow("put", now).is_some() {
                warn!("camera {id}: publishing depth: {e}");
            }
        }
    }

    fn skipped(&mut self, skip: &Skip, now: Instant) {
        self.skipping = true;
        if let Some(held) = self.skips.allow(skip.kind(), now) {
            let more = if held > 0 {
                format!(" ({held} more ticks since the last report)")
            } else {
                String::new()
            };
            warn!("camera {}: publishing nothing: {skip}{more}", self.id);
        }
    }

    /// Reports bad input buffers dropped since the last report, and the periodic status.
    fn inputs_and_status(&mut self, camera: &Camera, inputs: &SharedInputs, now: Instant) {
        let id = &self.id;
        // A fed source says its own drops as they happen.
        let (dropped, last_error) = {
            let inputs = inputs.lock();
            (
                inputs.counters().dropped(),
                inputs.last_error().map(str::to_owned),
            )
        };
        if dropped > self.dropped_seen && self.drops.allow("drop", now).is_some() {
            warn!(
                "camera {id}: dropped {} bad input buffers ({dropped} in all); last: {}",
                dropped - self.dropped_seen,
                last_error.unwrap_or_default()
            );
            self.dropped_seen = dropped;
        }
        if let Some(every) = self.status_every
            && now.duration_since(self.last_status.0) >= every
        {
            let c = camera.counters();
            let elapsed = now.duration_since(self.last_status.0).as_secs_f64();
            let rate = (c.frames - self.last_status.1) as f64 / elapsed;
            let memory = memory_mb(None)
                .map(|(rss, peak)| format!("; rss {rss:.1} MB (peak {peak:.1} MB)"))
                .unwrap_or_default();
            let source = match camera.feed() {
                Some(feed) => format!("ROS 2: {}", feed.counters()),
                None => format!("inputs: {}", inputs.lock().counters()),
            };
            info!(
                "camera {id}: {} frames ({rate:.1} Hz), {} skipped; {source}{memory}",
                c.frames, c.skipped
            );
            self.last_status = (now, c.frames);
        }
    }
}

/// Ticks at the camera's rate (a fed source: as its frames arrive) until told to stop (or
/// a recording ends).
fn capture_loop(
    mut camera: Camera,
    inputs: &SharedInputs,
    outputs: &Outputs,
    options: LoopOptions,
    stop: &mpsc::Receiver<()>,
) -> (CameraCounters, u64, EndReason) {
    let mut report = Reporter::new(camera.camera_id().to_owned(), options.status_every);
    let feed: Option<Ros2Feed> = camera.feed().cloned();
    let mut described: Option<CameraDescription> = None;
    let mut next = Instant::now();
    let mut last_capture: Option<Instant> = None;
    let ended_by = loop {
        if let Some(feed) = &feed {
            let not_before = last_capture
                .filter(|_| !options.period.is_zero())
                .map(|t| t + options.period);
            let woke = feed.wait(not_before);
            let stopped = !matches!(stop.try_recv(), Err(TryRecvError::Empty));
            if woke == Wake::Stop || stopped {
                break EndReason::Shutdown;
            }
        }
        let now = Instant::now();
        last_capture = Some(now);
        match camera.tick(inputs, now_ns()) {
            Ok(frame) => {
                report.publish(frame, &outputs.depth, &outputs.markers, now);
                // The queryable answers with what the camera is now (a fed source's
                // intrinsics and rate come from its driver).
                if described.as_ref() != Some(camera.description()) {
                    let info = camera.camera_info(0, 0);
                    *outputs
                        .info
                        .lock()
                        .unwrap_or_else(|poisoned| poisoned.into_inner()) = Some(info);
                    described = Some(camera.description().clone());
                }
            }
            Err(Skip::EndOfRecording) => {
                info!("camera {}: the recording ended; stopping", report.id);
                break EndReason::EndOfRecording;
            }
            Err(skip) => report.skipped(&skip, now),
        }
        report.inputs_and_status(&camera, inputs, now);
        if feed.is_some() {
            continue;
        }
        next += options.period;
        let now = Instant::now();
        if next < now {
            // Behind: skip the missed ticks rather than bursting to catch up.
            next = now;
        }
        match stop.recv_timeout(next - now) {
            Err(RecvTimeoutError::Timeout) => {}
            Ok(()) | Err(RecvTimeoutError::Disconnected) => break EndReason::Shutdown,
        }
    };
    (camera.counters(), report.publish_errors, ended_by)
}
