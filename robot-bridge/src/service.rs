//! The `robot-bridge` process: settings, the Zenoh session, the subscriber that feeds the
//! gate, the controller-rate loop that ticks the core and publishes `JointState`, and the
//! controlled stop on SIGTERM/SIGINT.

use std::future::Future;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use sightline_robot::RobotModel;
use sightline_schemas::keys::Role;
use sightline_schemas::{Keys, WireMessage};
use sightline_transport::process::{Shutdown, memory_kb, shutdown_signal};
use sightline_transport::zenoh::Session;
use sightline_transport::zenoh::liveliness::LivelinessToken;
use sightline_transport::zenoh::pubsub::{Publisher, Subscriber};
use sightline_transport::zenoh::qos::Priority;
use sightline_transport::{DefaultEndpoints, TransportError, ZenohArgs, now_ns, stream_publisher};

use crate::backend::SimulatedBackend;
use crate::bridge::{Bridge, BridgeConfig, Counters, load_model, simulated_backend};
use crate::settings::{BackendKind, DEFAULT_SETTINGS_PATH, Settings, parse_joint_list};

/// The command line.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "robot-bridge",
    version,
    about = "Robot bridge: a safety gate, interpolation and a watchdog between the planner's \
             joint commands and the arm controller.",
    after_help = "Exit status: 0 after a controlled stop (SIGTERM/SIGINT), 1 on a runtime \
                  failure, 2 on bad settings or flags."
)]
pub struct Cli {
    /// Sightline settings (TOML), laid over the embedded defaults
    /// (robot-bridge/config/default.toml); unknown keys are refused.
    #[arg(long, value_name = "FILE")]
    pub settings: Option<PathBuf>,
    /// Key-expression prefix of the deployment.
    #[arg(long, default_value = Keys::DEFAULT_PREFIX)]
    pub prefix: String,
    /// The arm's id (overrides the settings' `robot_id`).
    #[arg(long, value_name = "ID")]
    pub robot_id: Option<String>,
    /// Where the simulated arm starts, comma-separated, one per joint (rad or m); overrides
    /// `simulated.initial_joints_rad`.
    #[arg(long, value_name = "Q1,Q2,...", allow_hyphen_values = true)]
    pub initial_joints: Option<String>,
    /// Check the settings, print the resolved joints and limits, and exit.
    #[arg(long)]
    pub check: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// How the process ends badly.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Bad settings or flags: exit status 2.
    #[error("{0}")]
    Usage(String),
    /// Anything else: exit status 1.
    #[error(transparent)]
    Failure(#[from] anyhow::Error),
}

impl RunError {
    pub fn exit_code(&self) -> i32 {
        match self {
            Self::Usage(_) => 2,
            Self::Failure(_) => 1,
        }
    }
}

fn usage(e: impl std::fmt::Display) -> RunError {
    RunError::Usage(e.to_string())
}

/// Settings resolved against the model, ready to run.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub settings: Settings,
    pub model: RobotModel,
    pub config: BridgeConfig,
    pub keys: Keys,
    pub initial_joints: Vec<f64>,
}

/// Reads and checks everything the flags and settings name; every error is a usage error.
pub fn prepare(cli: &Cli) -> Result<Prepared, RunError> {
    let (mut settings, origin) = match &cli.settings {
        Some(path) => (
            Settings::from_file(path).map_err(usage)?,
            path.display().to_string(),
        ),
        None => (
            Settings::defaults().map_err(usage)?,
            DEFAULT_SETTINGS_PATH.to_owned(),
        ),
    };
    if let Some(id) = &cli.robot_id {
        sightline_schemas::keys::check_id(id)
            .map_err(|reason| usage(format!("--robot-id {id:?} {reason}")))?;
        settings.robot_id = id.clone();
    }
    let keys = Keys::new(&cli.prefix).map_err(|e| usage(format!("--prefix: {e}")))?;
    let model = load_model(&settings, &origin).map_err(usage)?;
    let config = BridgeConfig::from_settings(&settings, &model, &origin).map_err(usage)?;
    let (initial_joints, source) = match &cli.initial_joints {
        Some(text) => (
            parse_joint_list(text).map_err(|e| usage(format!("--initial-joints: {e}")))?,
            "--initial-joints".to_owned(),
        ),
        None => (
            settings.simulated.initial_joints_rad.clone(),
            format!("{origin} (simulated.initial_joints_rad)"),
        ),
    };
    config
        .check_initial_joints(&initial_joints, &source)
        .map_err(usage)?;
    Ok(Prepared {
        settings,
        model,
        config,
        keys,
        initial_joints,
    })
}

/// A human-readable summary of what `--check` resolved.
pub fn describe(p: &Prepared) -> String {
    let c = &p.config;
    let mut out = format!(
        "robot-bridge settings OK\nrobot_id: {}\nbackend: {:?}\ncommand key: {}\nstate key: {}\ncontroller: {} Hz, command period {} s, watchdog {} s\njoints (bridge limits: position, velocity, acceleration):\n",
        c.robot_id,
        p.settings.backend,
        p.keys.robot_command(&c.robot_id).unwrap_or_default(),
        p.keys.robot_state(&c.robot_id).unwrap_or_default(),
        p.settings.controller.rate_hz,
        c.command_period_s,
        c.watchdog_timeout_s,
    );
    for ((name, l), q0) in c.joint_names.iter().zip(&c.limits).zip(&p.initial_joints) {
        out.push_str(&format!(
            "  {name}: [{:.4}, {:.4}], {:.4}/s, {:.3}/s², starts at {q0:.6}\n",
            l.lower, l.upper, l.velocity, l.acceleration
        ));
    }
    out
}

fn lock<B: crate::backend::Backend>(bridge: &Mutex<Bridge<B>>) -> MutexGuard<'_, Bridge<B>> {
    // A poisoned lock means a panic elsewhere, which is a bug; keep stopping the arm.
    bridge.lock().unwrap_or_else(|e| e.into_inner())
}

fn transport(e: TransportError) -> RunError {
    match e {
        TransportError::ConfigFile { .. } | TransportError::ConfigValue { .. } => usage(e),
        other => RunError::Failure(other.into()),
    }
}

/// How often a summary line is logged.
const SUMMARY_INTERVAL: Duration = Duration::from_secs(10);

/// The longest a shutdown may take before the process gives up waiting for the arm.
const SHUTDOWN_LIMIT: Duration = Duration::from_secs(10);

/// The bridge's Zenoh declarations, kept alive while it runs.
struct Wiring {
    state: Publisher<'static>,
    _commands: Subscriber<()>,
    _token: LivelinessToken,
}

/// Declares the state publisher, the command subscriber (every command goes to the gate)
/// and the liveliness token.
async fn declare<B: crate::backend::Backend + Send + 'static>(
    session: &Session,
    keys: &Keys,
    robot_id: &str,
    bridge: &Arc<Mutex<Bridge<B>>>,
) -> Result<Wiring, RunError> {
    let command_key = keys.robot_command(robot_id).map_err(usage)?;
    let state_key = keys.robot_state(robot_id).map_err(usage)?;
    let alive_key = keys.alive(Role::Bridge, robot_id).map_err(usage)?;
    let state = stream_publisher(session, state_key.clone(), Priority::DataHigh)
        .await
        .map_err(transport)?;
    let for_commands = Arc::clone(bridge);
    let commands = session
        .declare_subscriber(command_key.clone())
        .callback(move |sample| {
            let payload = sample.payload().to_bytes();
            let _ = lock(&for_commands).on_command(&payload, now_ns());
        })
        .await
        .map_err(|e| RunError::Failure(anyhow::anyhow!("subscribing to {command_key}: {e}")))?;
    let token = session
        .liveliness()
        .declare_token(alive_key.clone())
        .await
        .map_err(|e| RunError::Failure(anyhow::anyhow!("declaring {alive_key}: {e}")))?;
    tracing::info!(
        commands = %command_key,
        state = %state_key,
        alive = %alive_key,
        "robot-bridge up, Stopped until commands start from the measured state"
    );
    println!(
        "robot-bridge ready: robot {robot_id}, commands on {command_key}, state on {state_key}"
    );
    Ok(Wiring {
        state,
        _commands: commands,
        _token: token,
    })
}

/// Logs the counters and the resident memory.
fn log_summary(counters: &Counters) {
    let memory = memory_kb(None).map(|(rss, _)| rss).unwrap_or(0);
    tracing::info!(
        mode = counters.mode,
        accepted = counters.accepted,
        dropped = counters.dropped_total,
        rss_kb = memory,
        "summary: dropped by reason {}",
        serde_json::to_string(&counters.dropped).unwrap_or_default()
    );
}

/// Ticks the bridge and publishes its state until the arm has stopped after a signal (or
/// failed to within [`SHUTDOWN_LIMIT`]).
async fn tick_loop<B: crate::backend::Backend>(
    bridge: &Mutex<Bridge<B>>,
    state: &Publisher<'static>,
    tick: Duration,
    signal: impl Future<Output = Shutdown>,
) {
    tokio::pin!(signal);
    let mut interval = tokio::time::interval(tick);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
    let mut last_summary = Instant::now();
    let mut shutdown_at: Option<Instant> = None;
    loop {
        tokio::select! {
            _ = interval.tick() => {
                let (message, done) = {
                    let mut b = lock(bridge);
                    b.tick();
                    (b.state_message(now_ns()).encode(), b.is_done())
                };
                if let Err(e) = state.put(message).await {
                    tracing::warn!("publishing the joint state: {e}");
                }
                if done {
                    break;
                }
                if shutdown_at.is_some_and(|t| t.elapsed() > SHUTDOWN_LIMIT) {
                    tracing::error!("the arm did not stop within {SHUTDOWN_LIMIT:?} of the shutdown request");
                    break;
                }
                if last_summary.elapsed() >= SUMMARY_INTERVAL {
                    last_summary = Instant::now();
                    log_summary(&lock(bridge).counters());
                }
            }
            signal = &mut signal, if shutdown_at.is_none() => {
                tracing::info!("{}: controlled stop, then exit", signal.name());
                lock(bridge).begin_shutdown();
                shutdown_at.get_or_insert_with(Instant::now);
            }
        }
    }
}

/// Runs the bridge until SIGTERM/SIGINT has brought the arm to a stop; returns its counters.
pub async fn run(cli: Cli) -> Result<Counters, RunError> {
    // Watched from here on, so a signal during the set-up is not lost.
    let signal = shutdown_signal();
    let Prepared {
        settings,
        model,
        config,
        keys,
        initial_joints,
    } = prepare(&cli)?;
    let robot_id = config.robot_id.clone();
    let tick = Duration::from_secs_f64(config.tick_s);
    let backend: SimulatedBackend = match settings.backend {
        BackendKind::Simulated => {
            simulated_backend(&model, &initial_joints).map_err(|e| usage(e.to_string()))?
        }
    };
    let bridge = Bridge::new(config, backend).map_err(|e| RunError::Failure(e.into()))?;
    let bridge = Arc::new(Mutex::new(bridge));
    let session = cli
        .zenoh
        .open(&DefaultEndpoints::spoke())
        .await
        .map_err(transport)?;
    let wiring = declare(&session, &keys, &robot_id, &bridge).await?;
    tick_loop(&bridge, &wiring.state, tick, signal).await;
    let counters = lock(&bridge).counters();
    let memory = memory_kb(None);
    let summary = serde_json::json!({
        "robot_id": robot_id,
        "counters": counters,
        "vm_rss_kb": memory.map(|m| m.0),
        "vm_hwm_kb": memory.map(|m| m.1),
    });
    println!("counters {summary}");
    drop(wiring);
    if let Err(e) = session.close().await {
        tracing::warn!("closing the zenoh session: {e}");
    }
    Ok(counters)
}
