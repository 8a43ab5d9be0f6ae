//! The camera on the network: a Zenoh session, the input subscriptions, the two stream
//! publishers, the `CameraInfo` queryable, the liveliness token, and the capture loop at
//! the camera's rate.
//!
//! Inputs are decoded in the subscriber callbacks (small messages) and kept in
//! [`SharedInputs`]; the capture loop runs on its own thread, snapshots them, renders,
//! encodes and publishes with `put().wait()`. Publications are latest-wins: congestion
//! drops a frame rather than queueing it.

use std::future::Future;
use std::sync::Arc;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::{Duration, Instant};

use sightline_schemas::keys::Role;
use sightline_schemas::{KeyError, WireMessage};
use sightline_transport::zenoh::qos::Priority;
use sightline_transport::zenoh::{self, Wait};
use sightline_transport::{DefaultEndpoints, TransportError, ZenohArgs, now_ns, stream_publisher};
use tracing::{info, warn};

use crate::camera::{Camera, CameraCounters};
use crate::inputs::{InputCounters, Inputs, SharedInputs};
use crate::settings::{Settings, SettingsError};
use crate::source::Skip;
use crate::status::{Throttle, resident_memory_mb};

/// Why the agent could not run.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error(transparent)]
    Keys(#[from] KeyError),
    #[error(transparent)]
    Transport(#[from] TransportError),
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
        )
    }
}

fn declare_error(what: &'static str, key: &str, e: impl std::fmt::Display) -> AgentError {
    AgentError::Declare {
        what,
        key: key.to_owned(),
        reason: e.to_string(),
    }
}

/// Completes on SIGINT or SIGTERM (or, where SIGTERM cannot be watched, on SIGINT alone).
pub async fn shutdown_signal() {
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        () = terminate => {}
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

/// Runs `camera` with `settings` over a Zenoh session from `zenoh` (default:
/// [`default_endpoints`]) until `shutdown` completes or a non-looping recording ends.
pub async fn run(
    settings: &Settings,
    camera: Camera,
    zenoh: &ZenohArgs,
    shutdown: impl Future<Output = ()>,
) -> Result<RunSummary, AgentError> {
    let keys = settings.keys()?;
    let id = camera.camera_id().to_owned();
    let session = zenoh.open(&default_endpoints()).await?;
    let joint_names = camera.joint_names();
    let inputs = Arc::new(SharedInputs::new(Inputs::new(
        joint_names.clone().unwrap_or_default(),
    )));
    // A simulated camera listens to the world and the arm; a recording needs nothing.
    let mut subscribers = Vec::new();
    if joint_names.is_some() {
        let world_key = keys.world_state();
        let state_key = keys.robot_state(&settings.source.sim.robot_id)?;
        for (key, is_world) in [(world_key, true), (state_key, false)] {
            let inputs = Arc::clone(&inputs);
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
    }
    let depth_key = keys.camera_depth(&id)?;
    let markers_key = keys.camera_markers(&id)?;
    let info_key = keys.camera_info(&id)?;
    let depth = stream_publisher(&session, depth_key, Priority::Data).await?;
    let markers = stream_publisher(&session, markers_key, Priority::DataHigh).await?;
    let template = camera.camera_info(0, 0);
    let offset_ns = settings.clock_offset_ms.saturating_mul(1_000_000);
    let reply_key = info_key.clone();
    let queries = std::sync::atomic::AtomicU64::new(0);
    let queryable = session
        .declare_queryable(info_key.clone())
        .callback(move |query| {
            let mut info = template.clone();
            info.header.stamp_ns = now_ns().saturating_add(offset_ns).max(0);
            info.header.seq = queries.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if let Err(e) = query.reply(reply_key.clone(), info.encode()).wait() {
                warn!("replying to a camera info query: {e}");
            }
        })
        .await
        .map_err(|e| declare_error("the camera info queryable", &info_key, e))?;
    let alive_key = keys.alive(Role::Camera, &id)?;
    let token = session
        .liveliness()
        .declare_token(alive_key.clone())
        .await
        .map_err(|e| declare_error("the liveliness token", &alive_key, e))?;
    let k = camera.description().intrinsics;
    let rate_hz = camera.description().rate_hz;
    info!(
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
    );

    // For whoever started this process: everything is declared.
    println!("ready: camera {id}");
    let (stop_tx, stop_rx) = mpsc::channel::<()>();
    let loop_inputs = Arc::clone(&inputs);
    let options = LoopOptions {
        period: Duration::from_secs_f64(1.0 / rate_hz),
        status_every: (settings.status_every_s > 0.0)
            .then(|| Duration::from_secs_f64(settings.status_every_s)),
    };
    let mut capture = tokio::task::spawn_blocking(move || {
        capture_loop(camera, &loop_inputs, &depth, &markers, options, &stop_rx)
    });
    let joined = tokio::select! {
        joined = &mut capture => joined,
        () = shutdown => {
            // The loop may already be gone (it ended on its own): then nobody listens.
            let _ = stop_tx.send(());
            capture.await
        }
    };
    let (counters, publish_errors, ended_by) =
        joined.map_err(|e| AgentError::Loop(e.to_string()))?;
    drop(token);
    drop(queryable);
    drop(subscribers);
    if let Err(e) = session.close().await {
        warn!("closing the zenoh session: {e}");
    }
    let inputs = inputs.lock().counters();
    Ok(RunSummary {
        camera: counters,
        inputs,
        publish_errors,
        ended_by,
    })
}

#[derive(Debug, Clone, Copy)]
struct LoopOptions {
    period: Duration,
    status_every: Option<Duration>,
}

/// Ticks at the camera's rate until told to stop (or a recording ends).
fn capture_loop(
    mut camera: Camera,
    inputs: &SharedInputs,
    depth: &zenoh::pubsub::Publisher<'static>,
    markers: &zenoh::pubsub::Publisher<'static>,
    options: LoopOptions,
    stop: &mpsc::Receiver<()>,
) -> (CameraCounters, u64, EndReason) {
    let id = camera.camera_id().to_owned();
    let mut skips = Throttle::new(Duration::from_secs(5));
    let mut drops = Throttle::new(Duration::from_secs(1));
    let mut put_errors = Throttle::new(Duration::from_secs(5));
    let mut publish_errors = 0u64;
    let mut skipping = false;
    let mut dropped_seen = 0u64;
    let started = Instant::now();
    let mut last_status = (started, 0u64);
    let mut next = Instant::now();
    let ended_by = loop {
        let now = Instant::now();
        match camera.tick(inputs, now_ns()) {
            Ok(frame) => {
                if skipping {
                    info!("camera {id}: publishing again");
                    skipping = false;
                    skips.reset();
                }
                if let Some(m) = frame.markers
                    && let Err(e) = markers.put(m).wait()
                {
                    publish_errors += 1;
                    if put_errors.allow("put", now).is_some() {
                        warn!("camera {id}: publishing detections: {e}");
                    }
                }
                if let Err(e) = depth.put(frame.depth).wait() {
                    publish_errors += 1;
                    if put_errors.allow("put", now).is_some() {
                        warn!("camera {id}: publishing depth: {e}");
                    }
                }
            }
            Err(Skip::EndOfRecording) => {
                info!("camera {id}: the recording ended; stopping");
                break EndReason::EndOfRecording;
            }
            Err(skip) => {
                skipping = true;
                if let Some(held) = skips.allow(skip.kind(), now) {
                    let more = if held > 0 {
                        format!(" ({held} more ticks since the last report)")
                    } else {
                        String::new()
                    };
                    warn!("camera {id}: publishing nothing: {skip}{more}");
                }
            }
        }
        let (dropped, last_error) = {
            let inputs = inputs.lock();
            (
                inputs.counters().dropped(),
                inputs.last_error().map(str::to_owned),
            )
        };
        if dropped > dropped_seen && drops.allow("drop", now).is_some() {
            warn!(
                "camera {id}: dropped {} bad input buffers ({dropped} in all); last: {}",
                dropped - dropped_seen,
                last_error.unwrap_or_default()
            );
            dropped_seen = dropped;
        }
        if let Some(every) = options.status_every
            && now.duration_since(last_status.0) >= every
        {
            let c = camera.counters();
            let rate =
                (c.frames - last_status.1) as f64 / now.duration_since(last_status.0).as_secs_f64();
            let memory = resident_memory_mb()
                .map(|(rss, peak)| format!("; rss {rss:.1} MB (peak {peak:.1} MB)"))
                .unwrap_or_default();
            info!(
                "camera {id}: {} frames ({rate:.1} Hz), {} skipped; inputs: {}{memory}",
                c.frames,
                c.skipped,
                inputs.lock().counters()
            );
            last_status = (now, c.frames);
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
    (camera.counters(), publish_errors, ended_by)
}
