//! `sightline-probe`: the small Zenoh tool that every Sightline container image carries
//! beside its service (see `compose/README.md`).
//!
//! - `router`: a Zenoh router and nothing else: the hub of a compose deployment, where the
//!   access-control rules are enforced (its `-c` file holds them). Stops on SIGTERM/SIGINT.
//! - `health`: the health check of a container (a `FROM scratch` image has no shell). It
//!   opens a short-lived session, checks that it reached a router, that each `--alive`
//!   liveliness token is declared, and that each `--fresh` stream delivers a sample, all
//!   within `--timeout-ms`. Exit 0 healthy, 1 unhealthy (the reason on stderr), 2 bad flags.
//! - `observe`: a status line per interval from the services' own published state: the
//!   bridge's `JointState` mode and gate counters, the planners' `PlannerStatus`, the
//!   simulator's `WorldState`.
//!
//! Every wait has a timeout; multicast scouting stays off (the shared `ZenohArgs`).

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use clap::{Parser, Subcommand};
use sightline_schemas::keys::Role;
use sightline_schemas::{BridgeMode, JointState, Keys, PlannerStatus, WireMessage, WorldState};
use sightline_transport::zenoh::Session;
use sightline_transport::{DefaultEndpoints, Mode, ZenohArgs};

#[derive(Debug, Parser)]
#[command(
    name = "sightline-probe",
    version,
    about = "Router, health check and status observer for Sightline deployments"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a Zenoh router (mode router unless -m says otherwise) until SIGTERM/SIGINT.
    Router {
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Check a service's health over Zenoh; exit 0 healthy, 1 unhealthy.
    Health(HealthArgs),
    /// Print a status line per interval from the deployment's published state.
    Observe(ObserveArgs),
}

#[derive(Debug, clap::Args)]
struct HealthArgs {
    /// Deployment prefix of every key.
    #[arg(long, default_value = Keys::DEFAULT_PREFIX)]
    prefix: String,
    /// A liveliness token that must be declared, as ROLE/ID (role: camera, planner,
    /// bridge, simulator), e.g. `bridge/iiwa` (repeatable).
    #[arg(long, value_name = "ROLE/ID")]
    alive: Vec<String>,
    /// A stream that must deliver a sample: `state/<robot>`, `status/<planner>`,
    /// `depth/<camera>` or `world` (repeatable).
    #[arg(long, value_name = "STREAM")]
    fresh: Vec<String>,
    /// The whole check's time limit.
    #[arg(long, default_value_t = 3000)]
    timeout_ms: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Debug, clap::Args)]
struct ObserveArgs {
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("sightline-probe: starting the runtime: {e}");
            return ExitCode::from(1);
        }
    };
    let result = runtime.block_on(async {
        match cli.command {
            Command::Router { zenoh } => router(zenoh).await,
            Command::Health(args) => health(args).await,
            Command::Observe(args) => observe(args).await,
        }
    });
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("sightline-probe: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// Completes on SIGINT or SIGTERM.
async fn shutdown_signal() -> anyhow::Result<()> {
    let mut terminate = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("watching SIGTERM")?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = terminate.recv() => {}
    }
    Ok(())
}

async fn router(mut zenoh: ZenohArgs) -> anyhow::Result<ExitCode> {
    zenoh.mode.get_or_insert(Mode::Router);
    let session = zenoh
        .open(&DefaultEndpoints::hub())
        .await
        .map_err(|e| anyhow!("{e}"))?;
    println!("sightline-probe router ready: zid {}", session.zid());
    shutdown_signal().await?;
    println!("sightline-probe router stopping");
    session.close().await.map_err(|e| anyhow!("{e}"))?;
    Ok(ExitCode::SUCCESS)
}

/// What one `--fresh` names.
fn fresh_key(keys: &Keys, spec: &str) -> anyhow::Result<String> {
    let (kind, id) = spec.split_once('/').unwrap_or((spec, ""));
    Ok(match kind {
        "state" => keys.robot_state(id)?,
        "status" => keys.planner_status(id)?,
        "depth" => keys.camera_depth(id)?,
        "world" if id.is_empty() => keys.world_state(),
        _ => bail!(
            "--fresh {spec:?}: expected state/<robot>, status/<planner>, depth/<camera> or world"
        ),
    })
}

/// What one `--alive` names.
fn alive_key(keys: &Keys, spec: &str) -> anyhow::Result<String> {
    let (role, id) = spec
        .split_once('/')
        .ok_or_else(|| anyhow!("--alive {spec:?}: expected ROLE/ID"))?;
    let role = match role {
        "camera" => Role::Camera,
        "planner" => Role::Planner,
        "bridge" => Role::Bridge,
        "simulator" => Role::Simulator,
        _ => bail!("--alive {spec:?}: role must be camera, planner, bridge or simulator"),
    };
    Ok(keys.alive(role, id)?)
}

/// Opens a session that gives up after `timeout` instead of retrying for ever.
async fn bounded_session(zenoh: &ZenohArgs, timeout: Duration) -> anyhow::Result<Session> {
    let mut zenoh = zenoh.clone();
    zenoh.mode.get_or_insert(Mode::Client);
    let mut config = zenoh
        .to_config(&DefaultEndpoints::spoke())
        .map_err(|e| anyhow!("{e}"))?;
    let ms = timeout.as_millis().to_string();
    for (key, value) in [
        ("connect/timeout_ms", ms.as_str()),
        ("connect/exit_on_failure", "true"),
    ] {
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow!("zenoh config {key}: {e}"))?;
    }
    tokio::time::timeout(timeout, sightline_transport::zenoh::open(config))
        .await
        .map_err(|_| anyhow!("no Zenoh session within {timeout:?}"))?
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))
}

async fn health(args: HealthArgs) -> anyhow::Result<ExitCode> {
    let keys = match Keys::new(&args.prefix) {
        Ok(k) => k,
        Err(e) => {
            eprintln!("sightline-probe health: --prefix: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    let checks: anyhow::Result<(Vec<String>, Vec<String>)> = (|| {
        let alive = args
            .alive
            .iter()
            .map(|s| alive_key(&keys, s))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let fresh = args
            .fresh
            .iter()
            .map(|s| fresh_key(&keys, s))
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok((alive, fresh))
    })();
    let (alive, fresh) = match checks {
        Ok(c) => c,
        Err(e) => {
            eprintln!("sightline-probe health: {e:#}");
            return Ok(ExitCode::from(2));
        }
    };
    let timeout = Duration::from_millis(args.timeout_ms.max(100));
    let deadline = Instant::now() + timeout;
    match check_health(&args.zenoh, timeout, deadline, &alive, &fresh).await {
        Ok(()) => {
            println!("healthy");
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("unhealthy: {e:#}");
            Ok(ExitCode::from(1))
        }
    }
}

async fn check_health(
    zenoh: &ZenohArgs,
    timeout: Duration,
    deadline: Instant,
    alive: &[String],
    fresh: &[String],
) -> anyhow::Result<()> {
    let session = bounded_session(zenoh, timeout).await?;
    let result = async {
        let left = || deadline.saturating_duration_since(Instant::now());
        let routers = session.info().routers_zid().await.count();
        let peers = session.info().peers_zid().await.count();
        if routers + peers == 0 {
            bail!("connected to no router or peer");
        }
        for key in alive {
            let replies = session
                .liveliness()
                .get(key.as_str())
                .timeout(left())
                .await
                .map_err(|e| anyhow!("liveliness query {key}: {e}"))?;
            let found = tokio::time::timeout(left(), async {
                while let Ok(reply) = replies.recv_async().await {
                    if reply.result().is_ok() {
                        return true;
                    }
                }
                false
            })
            .await
            .unwrap_or(false);
            if !found {
                bail!("no liveliness token {key}");
            }
        }
        for key in fresh {
            let subscriber = session
                .declare_subscriber(key.as_str())
                .await
                .map_err(|e| anyhow!("subscribing to {key}: {e}"))?;
            tokio::time::timeout(left(), subscriber.recv_async())
                .await
                .map_err(|_| anyhow!("no sample on {key} within the time limit"))?
                .map_err(|e| anyhow!("{key}: {e}"))?;
        }
        Ok(())
    }
    .await;
    let _ = session.close().await;
    result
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

async fn observe(args: ObserveArgs) -> anyhow::Result<ExitCode> {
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
            r = &mut shutdown => { r?; break; }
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
