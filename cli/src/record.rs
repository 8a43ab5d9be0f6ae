//! `sightline record`: Sightline's Zenoh traffic as an MCAP file. Every key's FlatBuffers
//! bytes on a channel of its own (the topic is the key, message encoding `flatbuffer`, the
//! message type's binary schema as the channel's schema) and, unless `--no-people`, the
//! channels for people ([`sightline_view::scene`]) in the same file. The log time of a
//! message is its Zenoh sample's timestamp (the sender's clock), or the time it was received
//! when the sample has none. Records until SIGINT/SIGTERM or `--duration`, then prints what
//! the file holds (messages per channel).
//!
//! The cameras' `CameraInfo` is a query on each edge camera, not a publication: the
//! recorder asks for it at the start and again while a camera that sends frames has not
//! answered, and records the answer on the camera's info key.
//!
//! [`record_session`] is the recording on a session of the caller's (`demo --record`).

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow};
use sightline_schemas::Keys;
use sightline_transport::process::{Throttle, shutdown_signal};
use sightline_transport::zenoh::Session;
use sightline_transport::zenoh::key_expr::KeyExpr;
use sightline_transport::zenoh::pubsub::Subscriber;
use sightline_transport::zenoh::sample::Sample;
use sightline_transport::{ZenohArgs, now_ns, sample_time_ns};
use sightline_view::record::{RecordOptions, RecordSummary, Recorder};
use sightline_view::scene::SceneOptions;

use crate::exit::CliError;
use crate::model_args::PlacedArmArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP file to write.
    #[arg(short = 'o', long = "output", value_name = "FILE.mcap")]
    output: PathBuf,
    /// Replace the file if it exists.
    #[arg(long)]
    force: bool,
    /// Key expressions to record [default: `<prefix>/**`].
    #[arg(value_name = "KEYEXPR")]
    keyexprs: Vec<String>,
    /// Deployment prefix of every key.
    #[arg(long, default_value = Keys::DEFAULT_PREFIX)]
    prefix: String,
    /// Stop after this many seconds [default: at SIGINT or SIGTERM].
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Record only the wire channels, not the channels for people.
    #[arg(long)]
    no_people: bool,
    #[command(flatten)]
    arm: PlacedArmArgs,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// What to record from a session.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    /// The key expressions subscribed to.
    pub keyexprs: Vec<String>,
    /// The deployment's keys: whose cameras are asked for their `CameraInfo` (`None`: none
    /// are asked).
    pub camera_info_of: Option<Keys>,
    /// Samples waiting for the writer at most; beyond, a sample is dropped and counted.
    pub queue: usize,
}

impl SessionOptions {
    /// Everything under `keys`' prefix, and its cameras' `CameraInfo`.
    pub fn everything(keys: &Keys) -> Self {
        Self {
            keyexprs: vec![format!("{}/**", keys.prefix())],
            camera_info_of: Some(keys.clone()),
            queue: DEFAULT_QUEUE,
        }
    }
}

/// Samples waiting for the writer, at most (a few seconds of the demo's depth frames).
pub const DEFAULT_QUEUE: usize = 512;

/// What a session's recording did; the recorder to close.
#[derive(Debug)]
pub struct SessionRecording {
    pub recorder: Recorder,
    /// Samples received (and camera-info replies).
    pub samples: u64,
    /// Samples dropped because the writer was behind.
    pub dropped: u64,
    /// Samples the recorder could not use (counted by the recorder, reported here).
    pub errors: u64,
    pub last_error: Option<String>,
}

struct Item {
    key: String,
    payload: Vec<u8>,
    log_time_ns: u64,
}

/// Feeds the writer thread from Zenoh's callbacks.
#[derive(Clone)]
struct Feed {
    tx: SyncSender<Item>,
    samples: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
}

impl Feed {
    fn push(&self, key: &str, payload: Vec<u8>, log_time_ns: u64) {
        self.samples.fetch_add(1, Ordering::Relaxed);
        let item = Item {
            key: key.to_owned(),
            payload,
            log_time_ns,
        };
        match self.tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn sample(&self, sample: &Sample) {
        let log_time_ns = sample_time_ns(sample).unwrap_or_else(now_ns);
        let payload = sample.payload().to_bytes().into_owned();
        self.push(
            sample.key_expr().as_str(),
            payload,
            u64::try_from(log_time_ns).unwrap_or(0),
        );
    }
}

struct Written {
    recorder: Recorder,
    errors: u64,
    last_error: Option<String>,
    /// Cameras that sent frames.
    cameras: BTreeSet<String>,
}

/// How often the writer finishes its chunk and flushes the file (a period): a write error
/// shows within it, and a recording cut short keeps all but its last seconds.
const FLUSH_EVERY: Duration = Duration::from_secs(5);

/// The writer thread: ingests every item until `stop` is set, then what is still queued.
fn write_items(
    mut recorder: Recorder,
    rx: Receiver<Item>,
    stop: Arc<AtomicBool>,
    keys: Option<Keys>,
    missing_info: Arc<std::sync::Mutex<BTreeSet<String>>>,
) -> Result<Written, anyhow::Error> {
    let mut errors = 0u64;
    let mut last_error = None;
    let mut warnings = Throttle::new(Duration::from_secs(5));
    let mut cameras = BTreeSet::new();
    let mut with_info = BTreeSet::new();
    let mut last_flush = Instant::now();
    loop {
        let item = match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(item) => Some(item),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) if stop.load(Ordering::Acquire) => {
                break;
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => None,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        };
        if let Some(item) = item {
            if let Some(keys) = &keys
                && let Some(camera) = keys.camera_id_of(&item.key)
            {
                if keys.camera_info(camera).is_ok_and(|k| k == item.key) {
                    with_info.insert(camera.to_owned());
                    lock(&missing_info).remove(camera);
                } else if cameras.insert(camera.to_owned()) && !with_info.contains(camera) {
                    lock(&missing_info).insert(camera.to_owned());
                }
            }
            if let Err(e) = recorder.ingest(&item.key, &item.payload, item.log_time_ns) {
                errors += 1;
                let text = e.to_string();
                if let Some(held) = warnings.allow("ingest", Instant::now()) {
                    let more = if held > 0 {
                        format!(" ({held} more not shown)")
                    } else {
                        String::new()
                    };
                    eprintln!("record: not recorded: {text}{more}");
                }
                last_error = Some(text);
            }
        }
        if last_flush.elapsed() >= FLUSH_EVERY {
            recorder.flush().context("flushing the recording")?;
            last_flush = Instant::now();
        }
    }
    Ok(Written {
        recorder,
        errors,
        last_error,
        cameras,
    })
}

fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // Every update is complete before it unlocks: a poisoned lock is still consistent.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// How long one `CameraInfo` query may take (a timeout).
const INFO_QUERY_TIMEOUT: Duration = Duration::from_millis(500);
/// How often cameras without a recorded `CameraInfo` are asked again (a period).
const INFO_QUERY_EVERY: Duration = Duration::from_secs(1);

/// Asks `keys`' cameras for their `CameraInfo`: all of them once, then those that send
/// frames and have not answered.
async fn query_camera_infos(
    session: Session,
    keys: Keys,
    feed: Feed,
    missing: Arc<std::sync::Mutex<BTreeSet<String>>>,
) {
    let mut first = true;
    loop {
        let targets: Vec<String> = if first {
            vec![keys.all_camera_info()]
        } else {
            lock(&missing)
                .iter()
                .filter_map(|c| keys.camera_info(c).ok())
                .collect()
        };
        first = false;
        for key in targets {
            let Ok(replies) = session.get(key.clone()).timeout(INFO_QUERY_TIMEOUT).await else {
                continue;
            };
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    let at = u64::try_from(now_ns()).unwrap_or(0);
                    feed.push(
                        sample.key_expr().as_str(),
                        sample.payload().to_bytes().into_owned(),
                        at,
                    );
                }
            }
        }
        tokio::time::sleep(INFO_QUERY_EVERY).await;
    }
}

/// A recording running on a session: its subscribers, its camera queries and its writer
/// thread. [`stop`](Self::stop) ends it and gives the recorder back, to close.
pub struct RecordingSession {
    subscribers: Vec<Subscriber<()>>,
    queries: Option<tokio::task::JoinHandle<()>>,
    feed: Feed,
    missing: Arc<std::sync::Mutex<BTreeSet<String>>>,
    finish: Arc<AtomicBool>,
    writer: std::thread::JoinHandle<Result<Written, anyhow::Error>>,
}

impl std::fmt::Debug for RecordingSession {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingSession")
            .field("subscribers", &self.subscribers.len())
            .field("samples", &self.samples())
            .finish_non_exhaustive()
    }
}

impl RecordingSession {
    /// Samples received so far.
    pub fn samples(&self) -> u64 {
        self.feed.samples.load(Ordering::Relaxed)
    }

    /// Stops listening, writes what is queued, and gives the recorder back (to close) with
    /// what was received.
    pub async fn stop(self) -> Result<SessionRecording, anyhow::Error> {
        let RecordingSession {
            subscribers,
            queries,
            feed,
            missing,
            finish,
            writer,
        } = self;
        if let Some(q) = queries {
            q.abort();
            // An aborted task ends with a cancellation: nothing to report.
            let _ = q.await;
        }
        for s in subscribers {
            // An undeclare that fails leaves a subscriber the session's close ends.
            let _ = s.undeclare().await;
        }
        let samples = feed.samples.load(Ordering::Relaxed);
        let dropped = feed.dropped.load(Ordering::Relaxed);
        drop(feed);
        // The writer records what is queued, then stops.
        finish.store(true, Ordering::Release);
        let written = tokio::task::spawn_blocking(move || writer.join())
            .await
            .context("waiting for the recording's writer thread")?
            .map_err(|_| anyhow!("the recording's writer thread panicked"))??;
        let without_info: Vec<String> = lock(&missing).iter().cloned().collect();
        if !without_info.is_empty() && !written.cameras.is_empty() {
            eprintln!(
                "record: no CameraInfo answered by camera(s) {}: their mounts are not in the file",
                without_info.join(", ")
            );
        }
        Ok(SessionRecording {
            recorder: written.recorder,
            samples,
            dropped,
            errors: written.errors,
            last_error: written.last_error,
        })
    }
}

/// Starts recording `session`'s traffic on `options.keyexprs` into `recorder` (inside a
/// Tokio runtime; the file is written on a thread of its own). The subscriptions are
/// declared when it returns.
pub async fn start_recording(
    session: &Session,
    options: &SessionOptions,
    recorder: Recorder,
) -> Result<RecordingSession, anyhow::Error> {
    let (tx, rx) = std::sync::mpsc::sync_channel(options.queue.max(1));
    let feed = Feed {
        tx,
        samples: Arc::new(AtomicU64::new(0)),
        dropped: Arc::new(AtomicU64::new(0)),
    };
    let missing = Arc::new(std::sync::Mutex::new(BTreeSet::new()));
    let keys = options.camera_info_of.clone();
    let writer_missing = Arc::clone(&missing);
    let finish = Arc::new(AtomicBool::new(false));
    let writer_finish = Arc::clone(&finish);
    let writer = std::thread::Builder::new()
        .name("record-writer".into())
        .spawn(move || write_items(recorder, rx, writer_finish, keys, writer_missing))
        .context("starting the recording's writer thread")?;
    let mut recording = RecordingSession {
        subscribers: Vec::with_capacity(options.keyexprs.len()),
        queries: None,
        feed,
        missing,
        finish,
        writer,
    };
    for keyexpr in &options.keyexprs {
        let f = recording.feed.clone();
        match session
            .declare_subscriber(keyexpr.clone())
            .callback(move |sample| f.sample(&sample))
            .await
        {
            Ok(s) => recording.subscribers.push(s),
            Err(e) => {
                // Stop what was started; the recorder goes with it (its file is finished).
                if let Ok(r) = recording.stop().await {
                    let _ = r.recorder.close();
                }
                return Err(anyhow!("subscribing to {keyexpr}: {e}"));
            }
        }
    }
    if let Some(keys) = &options.camera_info_of {
        recording.queries = Some(tokio::spawn(query_camera_infos(
            session.clone(),
            keys.clone(),
            recording.feed.clone(),
            Arc::clone(&recording.missing),
        )));
    }
    Ok(recording)
}

/// Records `session`'s traffic on `options.keyexprs` into `recorder` until `stop`
/// resolves; returns the recorder (to close) and what was received.
pub async fn record_session(
    session: &Session,
    options: &SessionOptions,
    recorder: Recorder,
    stop: impl std::future::Future<Output = ()>,
) -> Result<SessionRecording, anyhow::Error> {
    let recording = start_recording(session, options, recorder).await?;
    stop.await;
    recording.stop().await
}

fn record_options(args: &Args) -> Result<RecordOptions, CliError> {
    if args.no_people {
        return Ok(RecordOptions::default());
    }
    let model = args.arm.load()?;
    Ok(RecordOptions {
        people_channels: Some((
            Arc::new(model),
            SceneOptions {
                cone_base_radius_m: sightline_planner::config::OcclusionConfig::default()
                    .cone_base_radius_m,
                ..SceneOptions::default()
            },
        )),
        ..RecordOptions::default()
    })
}

/// Prints a finished recording's summary and what the session dropped.
pub fn print_summary(summary: &RecordSummary, samples: u64, dropped: u64, errors: u64) {
    print!("{summary}");
    println!(
        "record: {samples} samples received, {} recorded on the wire channels, {errors} not recorded, {dropped} dropped (the writer was behind)",
        summary.wire.messages
    );
}

pub fn run(args: Args) -> Result<(), CliError> {
    let keys = Keys::new(&args.prefix).map_err(CliError::usage)?;
    let mut session_options = SessionOptions::everything(&keys);
    if !args.keyexprs.is_empty() {
        session_options.keyexprs = args.keyexprs.clone();
    }
    let keyexprs = session_options.keyexprs.clone();
    for k in &keyexprs {
        KeyExpr::try_from(k.as_str())
            .map_err(|e| CliError::usage(anyhow!("key expression {k:?}: {e}")))?;
    }
    let duration = match args.duration {
        Some(s) if s.is_finite() && s > 0.0 && s < 1e9 => Some(Duration::from_secs_f64(s)),
        Some(s) => {
            return Err(CliError::usage(anyhow!(
                "--duration {s}: must be a positive number of seconds"
            )));
        }
        None => None,
    };
    if args.output.exists() && !args.force {
        return Err(CliError::usage(anyhow!(
            "{} exists (--force replaces it)",
            args.output.display()
        )));
    }
    let options = record_options(&args)?;
    let defaults = edge_camera::agent::default_endpoints();
    args.zenoh.to_config(&defaults).map_err(CliError::usage)?;
    let recorder = Recorder::create(&args.output, options).map_err(CliError::usage)?;
    let runtime = sightline_transport::process::runtime()
        .context("starting the runtime")
        .map_err(CliError::failure)?;
    let (recording, why) = runtime.block_on(async {
        // Watched from now on, so a signal during the set-up is not lost.
        let signal = shutdown_signal();
        let session = args
            .zenoh
            .open(&defaults)
            .await
            .map_err(CliError::failure)?;
        let why = Arc::new(std::sync::Mutex::new(String::from("stopped")));
        let said = Arc::clone(&why);
        let stop = async move {
            let expired = async {
                match duration {
                    Some(d) => tokio::time::sleep(d).await,
                    None => std::future::pending().await,
                }
            };
            let text = tokio::select! {
                s = signal => format!("stopped by {}", s.name()),
                () = expired => "the duration is over".to_owned(),
            };
            *lock(&said) = text;
        };
        // Awaited once the subscriptions are declared: say so, then wait.
        let ready_then_stop = async {
            println!(
                "record: recording {} to {}",
                keyexprs.join(", "),
                args.output.display()
            );
            stop.await;
        };
        let recording = record_session(&session, &session_options, recorder, ready_then_stop).await;
        // A close that fails at exit has nobody to tell.
        let _ = session.close().await;
        let why = lock(&why).clone();
        recording.map(|r| (r, why)).map_err(CliError::failure)
    })?;
    println!("record: {why}");
    let summary = recording
        .recorder
        .close()
        .map_err(|e| CliError::failure(anyhow!("finishing the recording: {e}")))?;
    print_summary(
        &summary,
        recording.samples,
        recording.dropped,
        recording.errors,
    );
    if let Some(e) = &recording.last_error {
        println!("record: last not recorded: {e}");
    }
    Ok(())
}
