//! `sightline-probe observe`: a status line per interval from the services' published state.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::anyhow;
use sightline_schemas::{BridgeMode, JointState, Keys, PlannerStatus, WireMessage, WorldState};
use sightline_transport::{DefaultEndpoints, Mode, ZenohArgs};

use sightline_transport::process::shutdown_signal;

#[derive(Debug, clap::Args)]
pub(crate) struct ObserveArgs {
    /// Deployment prefix of every key.
    #[arg(long, default_value = Keys::DEFAULT_PREFIX)]
    prefix: String,
    /// The arm whose state is shown.
    #[arg(long, default_value = "iiwa")]
    robot_id: String,
    /// Seconds between status lines.
    #[arg(long, default_value_t = 1.0)]
    every_s: f64,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// What the observer has seen in the current interval.
#[derive(Default)]
struct Seen {
    state: Option<JointState>,
    states: u64,
    statuses: BTreeMap<String, PlannerWindow>,
    world: Option<WorldState>,
    worlds: u64,
}

#[derive(Default)]
struct PlannerWindow {
    steps: u64,
    target_seen: u64,
    frames_fused: u64,
    last: Option<PlannerStatus>,
}

fn mode_name(mode: BridgeMode) -> &'static str {
    match mode {
        BridgeMode::Stopped => "Stopped",
        BridgeMode::Running => "Running",
        BridgeMode::Stopping => "Stopping",
        BridgeMode::Fault => "Fault",
    }
}

pub(crate) async fn observe(args: ObserveArgs) -> anyhow::Result<ExitCode> {
    if !(args.every_s.is_finite() && args.every_s > 0.0) {
        eprintln!("sightline-probe observe: --every-s must be > 0");
        return Ok(ExitCode::from(2));
    }
    let keys = Keys::new(&args.prefix)?;
    let mut zenoh = args.zenoh.clone();
    zenoh.mode.get_or_insert(Mode::Client);
    let session = zenoh
        .open(&DefaultEndpoints::spoke())
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let seen = Arc::new(Mutex::new(Seen::default()));
    let on_state = Arc::clone(&seen);
    let _state = session
        .declare_subscriber(keys.robot_state(&args.robot_id)?)
        .callback(move |sample| {
            if let Ok(state) = JointState::decode(&sample.payload().to_bytes()) {
                let mut s = on_state.lock().unwrap_or_else(|e| e.into_inner());
                s.states += 1;
                s.state = Some(state);
            }
        })
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let on_status = Arc::clone(&seen);
    let _status = session
        .declare_subscriber(keys.all_planner_status())
        .callback(move |sample| {
            if let Ok(status) = PlannerStatus::decode(&sample.payload().to_bytes()) {
                let mut s = on_status.lock().unwrap_or_else(|e| e.into_inner());
                let w = s.statuses.entry(status.planner_id.clone()).or_default();
                w.steps += 1;
                w.target_seen += u64::from(status.target_seen);
                w.frames_fused += u64::from(status.frames_fused);
                w.last = Some(status);
            }
        })
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let on_world = Arc::clone(&seen);
    let _world = session
        .declare_subscriber(keys.world_state())
        .callback(move |sample| {
            if let Ok(world) = WorldState::decode(&sample.payload().to_bytes()) {
                let mut s = on_world.lock().unwrap_or_else(|e| e.into_inner());
                s.worlds += 1;
                s.world = Some(world);
            }
        })
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let every = Duration::from_secs_f64(args.every_s);
    let end = args
        .duration_s
        .map(|s| Instant::now() + Duration::from_secs_f64(s.max(0.0)));
    let mut ticker = tokio::time::interval(every);
    ticker.tick().await;
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = ticker.tick() => {}
            _ = &mut shutdown => break,
        }
        let line = {
            let mut s = seen.lock().unwrap_or_else(|e| e.into_inner());
            let line = status_line(&s, &args.robot_id, args.every_s);
            // Each line covers one interval: a stream silent in it shows as silent.
            *s = Seen::default();
            line
        };
        println!("{line}");
        if end.is_some_and(|e| Instant::now() >= e) {
            break;
        }
    }
    let _ = session.close().await;
    Ok(ExitCode::SUCCESS)
}

fn status_line(s: &Seen, robot_id: &str, every_s: f64) -> String {
    let bridge = match &s.state {
        None => format!("bridge {robot_id}: silent"),
        Some(j) => format!(
            "bridge {robot_id}: {}{} ({:.0} Hz), accepted {}, dropped {}",
            mode_name(j.mode),
            if j.fault_reason.is_empty() {
                String::new()
            } else {
                format!(" ({})", j.fault_reason)
            },
            s.states as f64 / every_s,
            j.commands_accepted,
            j.commands_dropped
        ),
    };
    let planners = if s.statuses.is_empty() {
        "planner: silent".to_owned()
    } else {
        s.statuses
            .iter()
            .map(|(id, w)| {
                let age = w.last.as_ref().map_or(0.0, |l| l.newest_frame_age_ms);
                format!(
                    "planner {id}: {:.0} steps/s, target seen {:.2}, {:.1} frames/step, newest frame {age:.0} ms",
                    w.steps as f64 / every_s,
                    w.target_seen as f64 / w.steps.max(1) as f64,
                    w.frames_fused as f64 / w.steps.max(1) as f64,
                )
            })
            .collect::<Vec<_>>()
            .join(" | ")
    };
    let world = match &s.world {
        None => "world: silent".to_owned(),
        Some(w) => format!(
            "world: {} obstacles ({:.0} Hz)",
            w.obstacles.len(),
            s.worlds as f64 / every_s
        ),
    };
    format!("{bridge} | {planners} | {world}")
}
