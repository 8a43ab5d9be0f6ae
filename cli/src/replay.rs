//! `sightline replay`: a recording back on Zenoh, or the planner re-run on a lock-step
//! recording.
//!
//! `sightline replay FILE.mcap` republishes every `flatbuffer` channel of the file on
//! Zenoh, the key being the channel's topic, in log-time order and paced by the log times
//! (`--rate`: 2 is twice as fast, 0 as fast as possible), and prints what it published.
//! The channels for people (Foxglove's schemas) are not republished: the services make
//! them.
//!
//! `sightline replay FILE.mcap --lockstep` re-runs the planner on a recording of
//! `sightline eval --record` ([`lockstep`]) and compares its commands with the recorded
//! ones bit for bit: it prints `N steps, N commands identical`, or the first mismatch and
//! exits with status 1.

pub mod lockstep;

use std::collections::{BTreeMap, HashMap};
use std::future::IntoFuture;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context as _, anyhow};
use sightline_transport::ZenohArgs;
use sightline_transport::process::shutdown_signal;
use sightline_transport::zenoh::Session;
use sightline_transport::zenoh::key_expr::KeyExpr;
use sightline_transport::zenoh::pubsub::Publisher;
use sightline_transport::zenoh::qos::CongestionControl;
use sightline_view::replay::Recording;
use sightline_view::wire_channels::MESSAGE_ENCODING;

use crate::exit::CliError;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP recording.
    #[arg(value_name = "FILE.mcap")]
    file: PathBuf,
    /// Pace: 1 as recorded, 2 twice as fast, 0 as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// Only topics matching these Zenoh key expressions (`*` one chunk, `**` any number).
    #[arg(long, value_name = "KEYEXPR", num_args = 1..)]
    topics: Vec<String>,
    /// Before the first message, wait up to this many seconds for a subscriber to any of
    /// the replayed topics (0: do not wait).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    wait_subscribers: f64,
    /// Re-run the planner on a lock-step recording (`sightline eval --record`) and compare
    /// its commands with the recorded ones, bit for bit.
    #[arg(long)]
    lockstep: bool,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

pub fn run(args: Args) -> Result<(), CliError> {
    let recording = Recording::open(&args.file).map_err(CliError::usage)?;
    if args.lockstep {
        let report = lockstep::replay(&recording).map_err(CliError::failure)?;
        println!("replay: {report}");
        return if report.first_mismatch.is_none() && report.identical == report.steps {
            Ok(())
        } else {
            Err(CliError::failure(anyhow!(
                "the replayed planner's commands are not the recorded ones"
            )))
        };
    }
    if !(args.rate.is_finite() && args.rate >= 0.0) {
        return Err(CliError::usage(anyhow!(
            "--rate {}: must be 0 (as fast as possible) or a positive factor",
            args.rate
        )));
    }
    if !(args.wait_subscribers.is_finite() && (0.0..1e6).contains(&args.wait_subscribers)) {
        return Err(CliError::usage(anyhow!(
            "--wait-subscribers {}: must be a number of seconds",
            args.wait_subscribers
        )));
    }
    let filters = args
        .topics
        .iter()
        .map(|t| {
            KeyExpr::try_from(t.clone())
                .map_err(|e| CliError::usage(anyhow!("--topics {t:?}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    // The channels replayed: `flatbuffer` ones whose topic is a key expression the filters
    // take.
    let mut replayed = BTreeMap::new();
    let mut not_replayed = Vec::new();
    for channel in recording.channels().map_err(CliError::usage)? {
        let key = KeyExpr::try_from(channel.topic.clone()).ok();
        let wanted = channel.message_encoding == MESSAGE_ENCODING
            && key
                .as_ref()
                .is_some_and(|k| filters.is_empty() || filters.iter().any(|f| f.includes(k)));
        match key {
            Some(key) if wanted => {
                replayed.insert(channel.topic.clone(), key);
            }
            _ => not_replayed.push(channel.topic.clone()),
        }
    }
    if replayed.is_empty() {
        return Err(CliError::usage(anyhow!(
            "{} has no flatbuffer channel to replay{}",
            args.file.display(),
            if filters.is_empty() {
                String::new()
            } else {
                format!(" matching {}", args.topics.join(", "))
            }
        )));
    }
    let defaults = edge_camera::agent::default_endpoints();
    args.zenoh.to_config(&defaults).map_err(CliError::usage)?;
    let runtime = sightline_transport::process::runtime()
        .context("starting the runtime")
        .map_err(CliError::failure)?;
    let mut report = runtime.block_on(async {
        let signal = shutdown_signal();
        let session = args
            .zenoh
            .open(&defaults)
            .await
            .map_err(CliError::failure)?;
        let report = publish(&session, &recording, &replayed, &args, signal).await;
        // A close that fails at exit has nobody to tell.
        let _ = session.close().await;
        report
    })?;
    for topic in &not_replayed {
        report.skipped_channels.push(topic.clone());
    }
    print!("{report}");
    if report.errors > 0 {
        return Err(CliError::failure(anyhow!(
            "{} messages could not be published",
            report.errors
        )));
    }
    Ok(())
}

/// What a replay published.
#[derive(Debug, Default)]
struct ReplayReport {
    per_topic: BTreeMap<String, u64>,
    published: u64,
    /// Messages on channels not replayed.
    skipped: u64,
    skipped_channels: Vec<String>,
    errors: u64,
    last_error: Option<String>,
    /// Log time covered, wall time taken (s).
    log_span_s: f64,
    wall_s: f64,
    interrupted: Option<&'static str>,
}

impl std::fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "replay: {} messages on {} topics, {:.3} s of log time in {:.3} s{}",
            self.published,
            self.per_topic.len(),
            self.log_span_s,
            self.wall_s,
            self.interrupted
                .map(|s| format!(" (stopped by {s})"))
                .unwrap_or_default()
        )?;
        let width = self.per_topic.keys().map(String::len).max().unwrap_or(0);
        for (topic, n) in &self.per_topic {
            writeln!(f, "  {topic:<width$}  {n:>8}")?;
        }
        if self.skipped > 0 {
            writeln!(
                f,
                "replay: {} messages on {} channels not replayed (not flatbuffer, or not asked for): {}",
                self.skipped,
                self.skipped_channels.len(),
                self.skipped_channels.join(", ")
            )?;
        }
        if self.errors > 0 {
            writeln!(
                f,
                "replay: {} messages not published (last: {})",
                self.errors,
                self.last_error.as_deref().unwrap_or("?")
            )?;
        }
        Ok(())
    }
}

/// How often the wait for a subscriber looks again (a period).
const MATCH_POLL: Duration = Duration::from_millis(20);

async fn publish(
    session: &Session,
    recording: &Recording,
    replayed: &BTreeMap<String, KeyExpr<'static>>,
    args: &Args,
    signal: impl std::future::Future<Output = sightline_transport::process::Shutdown>,
) -> Result<ReplayReport, CliError> {
    // Every message matters in a replay: block rather than drop on congestion.
    let mut publishers: HashMap<&str, Publisher<'static>> = HashMap::new();
    for (topic, key) in replayed {
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(|e| CliError::failure(anyhow!("declaring a publisher on {topic}: {e}")))?;
        publishers.insert(topic.as_str(), publisher);
    }
    tokio::pin!(signal);
    if args.wait_subscribers > 0.0 {
        let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(args.wait_subscribers);
        'wait: loop {
            for p in publishers.values() {
                if p.matching_status().await.is_ok_and(|s| s.matching()) {
                    break 'wait;
                }
            }
            if tokio::time::Instant::now() >= deadline {
                eprintln!(
                    "replay: no subscriber after {} s; replaying anyway",
                    args.wait_subscribers
                );
                break;
            }
            tokio::select! {
                () = tokio::time::sleep(MATCH_POLL) => {}
                s = &mut signal => {
                    return Ok(ReplayReport { interrupted: Some(s.name()), ..ReplayReport::default() });
                }
            }
        }
    }
    let mut report = ReplayReport::default();
    let started = tokio::time::Instant::now();
    let mut first_log: Option<u64> = None;
    let mut last_log = 0u64;
    for message in recording.messages() {
        let message = message.map_err(CliError::failure)?;
        let Some(publisher) = publishers.get(message.topic.as_str()) else {
            report.skipped += 1;
            continue;
        };
        let first = *first_log.get_or_insert(message.log_time_ns);
        last_log = message.log_time_ns;
        if args.rate > 0.0 {
            let offset_s = message.log_time_ns.saturating_sub(first) as f64 * 1e-9 / args.rate;
            let due = started + Duration::from_secs_f64(offset_s);
            tokio::select! {
                () = tokio::time::sleep_until(due) => {}
                s = &mut signal => {
                    report.interrupted = Some(s.name());
                    break;
                }
            }
        }
        let put = publisher.put(message.data).into_future();
        let result = tokio::select! {
            biased;
            s = &mut signal => {
                report.interrupted = Some(s.name());
                break;
            }
            r = put => r,
        };
        match result {
            Ok(()) => {
                report.published += 1;
                *report.per_topic.entry(message.topic).or_default() += 1;
            }
            Err(e) => {
                report.errors += 1;
                report.last_error = Some(format!("{}: {e}", message.topic));
            }
        }
    }
    report.log_span_s = first_log.map_or(0.0, |f| last_log.saturating_sub(f) as f64 * 1e-9);
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}
