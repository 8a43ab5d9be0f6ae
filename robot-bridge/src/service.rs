//! The `robot-bridge` process: settings, the Zenoh session, the backend (the simulated arm,
//! or ros2_control over rmw_zenoh on the same session), the subscriber that feeds the gate,
//! the controller-rate loop that ticks the core and publishes `JointState`, and the controlled
//! stop on SIGTERM/SIGINT.

use std::future::Future;
use std::path::PathBuf;
use std::pin::Pin;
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

use crate::backend::Backend;
use crate::bridge::{Bridge, BridgeConfig, Counters, load_model, simulated_backend};
use crate::gate::DropCounts;
use crate::ros2::{Ros2Backend, Ros2Config, STARTUP_GRACE};
use crate::settings::{
    BackendKind, DEFAULT_SETTINGS_PATH, Settings, SettingsError, parse_joint_list,
};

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
    /// The controller behind the bridge (overrides the settings' `backend`).
    #[arg(long, value_enum)]
    pub backend: Option<BackendKind>,
    /// Where the simulated arm starts, comma-separated, one per joint (rad or m); overrides
    /// `simulated.initial_joints_rad`. The ros2 backend starts where the controller is.
    #[arg(long, value_name = "Q1,Q2,...", allow_hyphen_values = true)]
    pub initial_joints: Option<String>,
    /// The ros2 backend's ROS_DOMAIN_ID (overrides `ros2.domain`).
    #[arg(long, value_name = "N")]
    pub ros_domain: Option<u32>,
    /// The ros2 backend's sensor_msgs/JointState topic (overrides `ros2.joint_states_topic`).
    #[arg(long, value_name = "TOPIC")]
    pub joint_states_topic: Option<String>,
    /// The ros2 backend's trajectory_msgs/JointTrajectory topic, a joint_trajectory_controller's
    /// `<controller>/joint_trajectory` (overrides `ros2.trajectory_topic`).
    #[arg(long, value_name = "TOPIC")]
    pub trajectory_topic: Option<String>,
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
    /// The simulated arm's start (unused by the ros2 backend).
    pub initial_joints: Vec<f64>,
    /// The ros2 backend's placement (resolved whichever backend runs).
    pub ros2: Ros2Config,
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
    if let Some(kind) = cli.backend {
        settings.backend = kind;
    }
    let r = &mut settings.ros2;
    if let Some(domain) = cli.ros_domain {
        r.domain = domain;
    }
    if let Some(topic) = &cli.joint_states_topic {
        r.joint_states_topic = topic.clone();
    }
    if let Some(topic) = &cli.trajectory_topic {
        r.trajectory_topic = topic.clone();
    }
    settings
        .ros2
        .check(settings.tick_s())
        .map_err(|(key, reason)| {
            let flag = match key {
                "ros2.joint_states_topic" if cli.joint_states_topic.is_some() => {
                    Some("--joint-states-topic")
                }
                "ros2.trajectory_topic" if cli.trajectory_topic.is_some() => {
                    Some("--trajectory-topic")
                }
                _ => None,
            };
            match flag {
                Some(flag) => usage(format!("{flag}: {reason}")),
                None => usage(SettingsError::Invalid {
                    origin: origin.clone(),
                    key: key.to_owned(),
                    reason,
                }),
            }
        })?;
    let ros2 = Ros2Config::from_settings(&settings).map_err(usage)?;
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
    match settings.backend {
        BackendKind::Simulated => config
            .check_initial_joints(&initial_joints, &source)
            .map_err(usage)?,
        BackendKind::Ros2 if cli.initial_joints.is_some() => tracing::warn!(
            "--initial-joints is ignored: the ros2 backend starts where the controller reports the arm"
        ),
        BackendKind::Ros2 => {}
    }
    Ok(Prepared {
        settings,
        model,
        config,
        keys,
        initial_joints,
        ros2,
    })
}

/// A human-readable summary of what `--check` resolved.
pub fn describe(p: &Prepared) -> String {
    let c = &p.config;
    let mut out = format!(
        "robot-bridge settings OK\nrobot_id: {}\nbackend: {}\ncommand key: {}\nstate key: {}\ncontroller: {} Hz, command period {} s, watchdog {} s\n",
        c.robot_id,
        p.settings.backend.name(),
        p.keys.robot_command(&c.robot_id).unwrap_or_default(),
        p.keys.robot_state(&c.robot_id).unwrap_or_default(),
        p.settings.controller.rate_hz,
        c.command_period_s,
        c.watchdog_timeout_s,
    );
    let ros2 = p.settings.backend == BackendKind::Ros2;
    if ros2 {
        let r = &p.ros2;
        out.push_str(&format!(
            "ros2: node {} on domain {} (namespace {}, {:?})\njoint states: {} on {}\ntrajectories: {} on {}\nstate timeout: {} ms (first state awaited up to {} s)\n",
            r.node_name,
            r.ros.domain,
            r.ros.namespace,
            r.ros.distro,
            r.joint_states_topic,
            r.joint_states_key(),
            r.trajectory_topic,
            r.trajectory_key(),
            r.state_timeout.as_millis(),
            STARTUP_GRACE.as_secs(),
        ));
    }
    out.push_str("joints (bridge limits: position, velocity, acceleration):\n");
    for (k, (name, l)) in c.joint_names.iter().zip(&c.limits).enumerate() {
        out.push_str(&format!(
            "  {name}: [{:.4}, {:.4}], {:.4}/s, {:.3}/s²",
            l.lower, l.upper, l.velocity, l.acceleration
        ));
        match p.initial_joints.get(k) {
            Some(q0) if !ros2 => out.push_str(&format!(", starts at {q0:.6}\n")),
            _ => out.push('\n'),
        }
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

/// The longest the ros2 backend may take to send its last trajectory after the arm stopped.
const FINISH_LIMIT: Duration = Duration::from_secs(1);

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
        faults = counters.faults,
        rss_kb = memory,
        "summary: dropped by reason {}; backend {}",
        serde_json::to_string(&counters.dropped).unwrap_or_default(),
        serde_json::to_string(&counters.backend).unwrap_or_default()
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
    tokio::pin!(signal);
    let prepared = prepare(&cli)?;
    let simulated = match prepared.settings.backend {
        BackendKind::Simulated => Some(
            simulated_backend(&prepared.model, &prepared.initial_joints)
                .map_err(|e| usage(e.to_string()))?,
        ),
        BackendKind::Ros2 => None,
    };
    let session = cli
        .zenoh
        .open(&DefaultEndpoints::spoke())
        .await
        .map_err(transport)?;
    let result = match simulated {
        Some(backend) => {
            serve(
                &session,
                &prepared,
                backend,
                signal.as_mut(),
                std::future::ready(()),
            )
            .await
        }
        None => serve_ros2(&session, &prepared, signal.as_mut()).await,
    };
    if let Err(e) = session.close().await {
        tracing::warn!("closing the zenoh session: {e}");
    }
    result
}

/// Prints the counters line the tests and operators read at exit.
fn print_counters(robot_id: &str, counters: &Counters) {
    let memory = memory_kb(None);
    let summary = serde_json::json!({
        "robot_id": robot_id,
        "counters": counters,
        "vm_rss_kb": memory.map(|m| m.0),
        "vm_hwm_kb": memory.map(|m| m.1),
    });
    println!("counters {summary}");
}

/// Runs the bridge over `backend` on `session` until it has stopped after a signal; then
/// awaits `finish` (what the backend must still do) and reports the counters.
async fn serve<B: Backend + 'static>(
    session: &Session,
    p: &Prepared,
    backend: B,
    signal: impl Future<Output = Shutdown>,
    finish: impl Future<Output = ()>,
) -> Result<Counters, RunError> {
    let robot_id = p.config.robot_id.clone();
    let tick = Duration::from_secs_f64(p.config.tick_s);
    let bridge = Bridge::new(p.config.clone(), backend).map_err(|e| RunError::Failure(e.into()))?;
    let bridge = Arc::new(Mutex::new(bridge));
    let wiring = declare(session, &p.keys, &robot_id, &bridge).await?;
    tick_loop(&bridge, &wiring.state, tick, signal).await;
    drop(wiring);
    finish.await;
    let counters = lock(&bridge).counters();
    print_counters(&robot_id, &counters);
    Ok(counters)
}

/// The ros2 backend: declares it on the session, waits for the controller's first joint
/// state (up to [`STARTUP_GRACE`]; the bridge starts from it), then serves.
async fn serve_ros2<S: Future<Output = Shutdown>>(
    session: &Session,
    p: &Prepared,
    mut signal: Pin<&mut S>,
) -> Result<Counters, RunError> {
    let config = &p.ros2;
    let (backend, link) = Ros2Backend::connect(session, config, p.config.joint_names.clone())
        .await
        .map_err(|e| RunError::Failure(e.into()))?;
    tracing::info!(
        "waiting up to {} s for the first joint state on {} ({})",
        STARTUP_GRACE.as_secs(),
        config.joint_states_topic,
        config.joint_states_key()
    );
    tokio::select! {
        waited = backend.wait_for_state(STARTUP_GRACE) => {
            waited.map_err(|e| RunError::Failure(e.into()))?;
        }
        signal = &mut signal => {
            tracing::info!("{}: exit before the first joint state; nothing was driven", signal.name());
            let counters = Counters {
                accepted: 0,
                superseded: 0,
                dropped_total: 0,
                dropped: DropCounts::default(),
                ticks: 0,
                faults: 0,
                mode: sightline_schemas::BridgeMode::Stopped.name().to_owned(),
                reason: format!("{}: shut down before the first joint state", signal.name()),
                backend: backend.counters(),
            };
            link.finish(FINISH_LIMIT).await;
            print_counters(&p.config.robot_id, &counters);
            return Ok(counters);
        }
    }
    serve(session, p, backend, signal, link.finish(FINISH_LIMIT)).await
}
