//! `sightline view`: the live view. Subscribes to every Sightline key under the prefix
//! (`<prefix>/**`), turns the traffic into the channels for people
//! ([`sightline_view::scene`]: the arm's frames, the scene, the depth images, the objective
//! terms) and the wire channels ([`sightline_view::wire_channels`]: every key's FlatBuffers
//! bytes with their binary schema), and serves them over Foxglove's WebSocket protocol
//! ([`sightline_view::live`]). Open Foxglove, connect to `ws://HOST:PORT`, and load
//! `docs/foxglove/sightline-layout.json`.
//!
//! The cameras' `CameraInfo` (where each is mounted) is a query on each edge camera, not a
//! publication: the view asks every camera that sends frames until it answers.
//!
//! Zenoh's callbacks only queue the samples, stamped with the time they were received (the
//! log time every Foxglove message of the view carries); a worker thread feeds them to the
//! scene. A sample that finds the queue full is dropped and counted: the view shows the
//! latest state and need not see every sample.
//!
//! [`start`] runs the same in another process's runtime (`demo --view` may call it
//! in-process with its own session); [`run`] is the command, which stops on SIGINT or
//! SIGTERM.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow};
use sightline_robot::RobotModel;
use sightline_schemas::Keys;
use sightline_transport::process::Throttle;
use sightline_transport::zenoh::Session;
use sightline_transport::zenoh::pubsub::Subscriber;
use sightline_transport::{ZenohArgs, now_ns};
use sightline_view::ViewError;
use sightline_view::live::{Context, LiveOptions, LiveView};
use sightline_view::scene::{Scene, SceneOptions, SceneStats};
use sightline_view::wire_channels::{WireChannels, WireStats};

use crate::exit::CliError;
use crate::model_args::PlacedArmArgs;

/// The layout file shipped for Foxglove.
pub const LAYOUT: &str = "docs/foxglove/sightline-layout.json";

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Deployment prefix of every key.
    #[arg(long, default_value = Keys::DEFAULT_PREFIX)]
    prefix: String,
    /// The address the WebSocket server binds.
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// The WebSocket server's port (0: any free port, printed at start).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    #[command(flatten)]
    arm: PlacedArmArgs,
    /// Most scene updates and frame transforms a second.
    #[arg(long, default_value_t = 10.0)]
    scene_rate_hz: f64,
    /// Most depth images a second, per camera.
    #[arg(long, default_value_t = 5.0)]
    image_rate_hz: f64,
    /// Most voxels of the map drawn as cubes.
    #[arg(long, default_value_t = SceneOptions::default().map_max_cubes)]
    map_max_cubes: usize,
    /// Serve only the channels for people, not every key's FlatBuffers bytes.
    #[arg(long)]
    no_wire: bool,
    /// Seconds between status lines on stderr (0: none).
    #[arg(long, default_value_t = 10.0)]
    status_every_s: f64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// What a live view serves, and where.
#[derive(Debug, Clone)]
pub struct ViewSetup {
    pub keys: Keys,
    /// The arm, placed in the world.
    pub model: Arc<RobotModel>,
    pub scene: SceneOptions,
    pub live: LiveOptions,
    /// Also serve the wire channels (every key's FlatBuffers bytes).
    pub wire_channels: bool,
}

/// What a live view did.
#[derive(Debug, Clone, Default)]
pub struct ViewReport {
    /// Samples received (and camera-info replies), and those dropped because the worker
    /// was behind.
    pub samples: u64,
    pub dropped: u64,
    pub scene: SceneStats,
    pub wire: Option<WireStats>,
}

impl std::fmt::Display for ViewReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = &self.scene;
        let by_type: Vec<String> = s.messages.iter().map(|(t, n)| format!("{t} {n}")).collect();
        write!(
            f,
            "{} samples, {} dropped ({}); {} scene updates, {} transforms, {} depth images ({} held by the rate), {} term messages, {} maps drawn",
            self.samples,
            self.dropped,
            if by_type.is_empty() {
                "none decoded".to_owned()
            } else {
                by_type.join(", ")
            },
            s.scenes,
            s.transforms,
            s.images,
            s.images_held,
            s.terms,
            s.maps_drawn
        )?;
        if s.rejected_total() > 0 {
            let reasons: Vec<String> = s
                .rejected
                .iter()
                .map(|(r, n)| format!("{r}: {n}"))
                .collect();
            write!(f, "; not used: {}", reasons.join(", "))?;
            if let Some(last) = &s.last_rejection {
                write!(f, " (last: {last})")?;
            }
        }
        if let Some(w) = &self.wire {
            write!(
                f,
                "; wire channels: {} messages, {} bytes, {} not Sightline",
                w.messages, w.bytes, w.not_sightline
            )?;
        }
        Ok(())
    }
}

/// One sample, stamped when it was received.
struct Item {
    key: String,
    payload: Vec<u8>,
    log_time_ns: u64,
}

/// Samples waiting for the worker, at most; beyond, a sample is dropped and counted (the
/// view shows the latest state, it need not see every sample).
const QUEUE: usize = 512;
/// How often the worker publishes its counts and the cameras still without a `CameraInfo`
/// (a period).
const SHARE_EVERY: Duration = Duration::from_millis(200);

/// What Zenoh's callbacks and the camera queries hand the worker, and what it shares back.
struct Shared {
    tx: SyncSender<Item>,
    received: AtomicU64,
    dropped: AtomicU64,
    stop: AtomicBool,
    /// Cameras that send frames but have not answered their `CameraInfo` query.
    without_info: Mutex<Vec<String>>,
    report: Mutex<ViewReport>,
}

impl Shared {
    /// Queues a sample received now; drops it when the worker is behind.
    fn push(&self, key: &str, payload: Vec<u8>) {
        self.received.fetch_add(1, Ordering::Relaxed);
        let item = Item {
            key: key.to_owned(),
            payload,
            log_time_ns: u64::try_from(now_ns()).unwrap_or(0),
        };
        if self.tx.try_send(item).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn report(&self) -> ViewReport {
        let mut report = lock(&self.report).clone();
        report.samples = self.received.load(Ordering::Relaxed);
        report.dropped = self.dropped.load(Ordering::Relaxed);
        report
    }
}

/// Every update is complete before it unlocks: a poisoned lock is still consistent.
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(|p| p.into_inner())
}

/// The worker: feeds the scene and the wire channels from the queue until told to stop.
fn work(mut scene: Scene, mut wire: Option<WireChannels>, rx: Receiver<Item>, shared: Arc<Shared>) {
    let mut warnings = Throttle::new(Duration::from_secs(5));
    let mut shared_at = Instant::now();
    let share = |scene: &Scene, wire: &Option<WireChannels>| {
        *lock(&shared.without_info) = scene.cameras_without_info();
        let mut report = lock(&shared.report);
        report.scene = scene.stats().clone();
        report.wire = wire.as_ref().map(|w| w.stats().clone());
    };
    loop {
        let item = match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(item) => item,
            Err(RecvTimeoutError::Timeout) if !shared.stop.load(Ordering::Acquire) => {
                share(&scene, &wire);
                continue;
            }
            Err(_) => break,
        };
        let Item {
            key,
            payload,
            log_time_ns,
        } = item;
        let shown = scene.ingest(&key, &payload, log_time_ns);
        // A payload the scene could not decode is not logged on the wire channels either
        // (they skip verifying: the scene has done it).
        let undecodable = matches!(shown, Err(ViewError::Wire { .. }));
        let logged = match (&mut wire, undecodable) {
            (Some(wire), false) => wire.log(&key, &payload, log_time_ns),
            _ => Ok(()),
        };
        for error in [shown.err(), logged.err()].into_iter().flatten() {
            if let Some(held) = warnings.allow("input", Instant::now()) {
                let more = if held > 0 {
                    format!(" ({held} more since the last one said)")
                } else {
                    String::new()
                };
                eprintln!("view: not shown: {error}{more}");
            }
        }
        if shared_at.elapsed() >= SHARE_EVERY {
            shared_at = Instant::now();
            share(&scene, &wire);
        }
        if shared.stop.load(Ordering::Acquire) {
            break;
        }
    }
    share(&scene, &wire);
}

/// A running live view: the subscriber, the camera queries, the worker and the server.
pub struct ViewHandle {
    live: LiveView,
    subscriber: Subscriber<()>,
    queries: tokio::task::JoinHandle<()>,
    worker: std::thread::JoinHandle<()>,
    shared: Arc<Shared>,
}

impl ViewHandle {
    /// `ws://HOST:PORT`, for Foxglove (the port is the one bound, also when 0 was asked).
    pub fn url(&self) -> String {
        self.live.url()
    }

    /// What it has done so far.
    pub fn report(&self) -> ViewReport {
        self.shared.report()
    }

    /// Foxglove clients connected now.
    pub fn clients(&self) -> usize {
        self.live.client_count()
    }

    /// Stops listening and serving; what it did.
    pub async fn stop(self) -> ViewReport {
        self.queries.abort();
        // An undeclare that fails leaves a subscriber the session's close ends.
        let _ = self.subscriber.undeclare().await;
        self.shared.stop.store(true, Ordering::Release);
        let worker = self.worker;
        // The worker ends within its 100 ms poll; a panic in it has been printed already.
        let _ = tokio::task::spawn_blocking(move || worker.join()).await;
        self.live.stop().await;
        self.shared.report()
    }
}

/// Starts a live view on `session` (inside a Tokio runtime).
pub async fn start(session: &Session, setup: ViewSetup) -> Result<ViewHandle, CliError> {
    let ctx = Context::new();
    let scene = Scene::new(&ctx, setup.model.clone(), setup.scene.clone());
    let wire = setup
        .wire_channels
        .then(|| WireChannels::new(&ctx).with_verification(false));
    let live = LiveView::start(&ctx, &setup.live)
        .await
        .map_err(CliError::failure)?;
    let (tx, rx) = sync_channel(QUEUE);
    let shared = Arc::new(Shared {
        tx,
        received: AtomicU64::new(0),
        dropped: AtomicU64::new(0),
        stop: AtomicBool::new(false),
        without_info: Mutex::new(Vec::new()),
        report: Mutex::new(ViewReport::default()),
    });
    let worker = {
        let shared = Arc::clone(&shared);
        std::thread::Builder::new()
            .name("view".into())
            .spawn(move || work(scene, wire, rx, shared))
            .context("starting the view's worker thread")
            .map_err(CliError::failure)?
    };
    let key = format!("{}/**", setup.keys.prefix());
    let feed = Arc::clone(&shared);
    let subscriber = session
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            let payload = sample.payload().to_bytes().into_owned();
            feed.push(sample.key_expr().as_str(), payload);
        })
        .await
        .map_err(|e| CliError::failure(anyhow!("subscribing to {key}: {e}")))?;
    let queries = tokio::spawn(query_camera_infos(
        session.clone(),
        setup.keys.clone(),
        Arc::clone(&shared),
    ));
    Ok(ViewHandle {
        live,
        subscriber,
        queries,
        worker,
        shared,
    })
}

/// How long one camera's `CameraInfo` query may take (a timeout).
const INFO_QUERY_TIMEOUT: Duration = Duration::from_millis(500);
/// How often the cameras without a `CameraInfo` are asked again (a period).
const INFO_QUERY_EVERY: Duration = Duration::from_millis(500);

/// Asks every camera that sends frames for its `CameraInfo` until it answers.
async fn query_camera_infos(session: Session, keys: Keys, shared: Arc<Shared>) {
    loop {
        let missing = lock(&shared.without_info).clone();
        for camera in missing {
            let Ok(key) = keys.camera_info(&camera) else {
                continue;
            };
            let Ok(replies) = session.get(key.clone()).timeout(INFO_QUERY_TIMEOUT).await else {
                continue;
            };
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    shared.push(&key, sample.payload().to_bytes().into_owned());
                }
            }
        }
        tokio::time::sleep(INFO_QUERY_EVERY).await;
    }
}

/// Starts a live view, says where, serves until `shutdown` resolves (a line of what it has
/// done every `status_every`, if any), and stops.
pub async fn serve(
    session: &Session,
    setup: ViewSetup,
    status_every: Option<Duration>,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<ViewReport, CliError> {
    let handle = start(session, setup).await?;
    println!("Foxglove: {}", handle.url());
    println!("view: open Foxglove, connect to it, and load the layout {LAYOUT}");
    let mut shutdown = std::pin::pin!(shutdown);
    match status_every {
        None => shutdown.await,
        Some(every) => {
            let mut ticks = tokio::time::interval_at(tokio::time::Instant::now() + every, every);
            ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                tokio::select! {
                    () = &mut shutdown => break,
                    _ = ticks.tick() => {
                        eprintln!("view: {} client(s); {}", handle.clients(), handle.report());
                    }
                }
            }
        }
    }
    Ok(handle.stop().await)
}

/// The arm the view draws: the URDF given (or the shipped iiwa, with its configuration),
/// from `base_link` to `tip_link`, placed in the world.
fn setup_of(args: &Args) -> Result<ViewSetup, CliError> {
    let keys = Keys::new(&args.prefix).map_err(CliError::usage)?;
    for (what, rate) in [
        ("--scene-rate-hz", args.scene_rate_hz),
        ("--image-rate-hz", args.image_rate_hz),
    ] {
        if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
            return Err(CliError::usage(anyhow!(
                "{what} {rate} is not in (0, 1000]"
            )));
        }
    }
    if !(args.status_every_s.is_finite() && args.status_every_s >= 0.0) {
        return Err(CliError::usage(anyhow!(
            "--status-every-s {} must be finite and >= 0",
            args.status_every_s
        )));
    }
    let model = args.arm.load()?;
    Ok(ViewSetup {
        keys,
        model: Arc::new(model),
        scene: SceneOptions {
            scene_rate_hz: args.scene_rate_hz,
            image_rate_hz: args.image_rate_hz,
            map_max_cubes: args.map_max_cubes,
            cone_base_radius_m: sightline_planner::config::OcclusionConfig::default()
                .cone_base_radius_m,
            ..SceneOptions::default()
        },
        live: LiveOptions {
            host: args.host.clone(),
            port: args.port,
            message_backlog: None,
        },
        wire_channels: !args.no_wire,
    })
}

pub fn run(args: Args) -> Result<(), CliError> {
    let setup = setup_of(&args)?;
    let defaults = edge_camera::agent::default_endpoints();
    args.zenoh.to_config(&defaults).map_err(CliError::usage)?;
    let runtime = sightline_transport::process::runtime()
        .context("starting the runtime")
        .map_err(CliError::failure)?;
    let report = runtime.block_on(async {
        // Watched from now on, so a signal during the set-up is not lost.
        let signal = sightline_transport::process::shutdown_signal();
        let session = args
            .zenoh
            .open(&defaults)
            .await
            .map_err(CliError::failure)?;
        let stopped = Arc::new(Mutex::new(None));
        let said = Arc::clone(&stopped);
        let shutdown = async move {
            let which = signal.await;
            if let Ok(mut s) = said.lock() {
                *s = Some(which);
            }
        };
        let status_every =
            (args.status_every_s > 0.0).then(|| Duration::from_secs_f64(args.status_every_s));
        let report = serve(&session, setup, status_every, shutdown).await;
        // A close that fails at exit has nobody to tell.
        let _ = session.close().await;
        let which = stopped.lock().ok().and_then(|s| *s);
        report.map(|r| (r, which))
    })?;
    let (report, which) = report;
    let why = which.map_or("stopped".to_owned(), |s| format!("stopped by {}", s.name()));
    println!("view: {why}: {report}");
    Ok(())
}
