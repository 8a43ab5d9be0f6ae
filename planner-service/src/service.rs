//! The planner service: Zenoh in, [`Planner::step`] at a fixed rate, Zenoh out.
//!
//! Zenoh callbacks decode and store what arrives ([`Inputs`]); the control loop runs on
//! its own thread. Between steps it fuses each new depth frame into the map as it arrives
//! ([`Planner::integrate`]), as many as fit before the next step and one at least per step
//! (a frame left is replaced by its camera's next one and counted); at each step it takes
//! the newest joint state and target sighting, plans ([`Planner::step`], with no frames left
//! to fuse), and publishes a
//! `JointCommand` (real-time priority, express, dropped on congestion) and a
//! `PlannerStatus`. The lock-step evaluation calls the same two functions in one step.
//!
//! With `[view] map_rate_hz` above 0 (the default 2) the map's occupied voxels go out on
//! `<prefix>/planner/<planner_id>/map` for viewers and recorders ([`crate::map_view`]): the
//! control thread copies the distance field's occupancy, a thread of its own makes and
//! sends the message.
//!
//! With `[ros2] enabled` (the default) each step's camera goal and target are also shown on
//! the ROS 2 graph as `geometry_msgs/msg/PoseStamped` (node `sightline_planner`, rmw_zenoh's
//! keys): the control thread hands them to a task through a latest-wins channel and never
//! waits on the network for them.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::Context;
use nalgebra::{Isometry3, Point3};
use sightline_planner::{
    Command, FusionCost, MapUpdate, Planner, ReachabilityScore, RealTimeConfig, StatusSummary,
    StepClock, StepInput, StepOutput, TargetSighting, UConfiguration, hold_command,
};
use sightline_reach::{BuildConfig, ChainId, PlacedMap, Progress, cache};
use sightline_robot::{LoadOptions, RobotConfig, RobotModel, iiwa14};
use sightline_schemas::keys::Role;
use sightline_schemas::{
    Header, JointCommand, Keys, ObjectiveTerms, PlannerStatus, StageTimings, WireMessage,
};
use sightline_transport::process::{PerKind, shutdown_signal};
use sightline_transport::ros2::{Qos, Ros2Node, Ros2Publisher};
use sightline_transport::zenoh::Session;
use sightline_transport::zenoh::Wait;
use sightline_transport::zenoh::liveliness::LivelinessToken;
use sightline_transport::zenoh::pubsub::{Publisher, Subscriber};
use sightline_transport::zenoh::qos::Priority;
use sightline_transport::{
    DefaultEndpoints, ZenohArgs, command_publisher, now_ns, stream_publisher,
};
use sightline_wire::ros2::msg::{Header as RosHeader, Point, Pose, PoseStamped, Time};
use sightline_wire::{depth_input, ik_outcome_to_wire};
use tokio::sync::watch;
use tracing::{info, warn};

use crate::inputs::{ArmState, Inputs, TakenFrame};
use crate::map_view::MapView;
use crate::settings::{Ros2Output, Settings, SettingsError};

/// The `planner-service` command line.
#[derive(Debug, clap::Parser)]
#[command(name = "planner-service", version, about = "Sightline planner service")]
pub struct Args {
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Sightline settings (TOML) over the defaults in planner-service/config/default.toml.
    #[arg(short = 's', long)]
    pub settings: Option<PathBuf>,
    /// Deployment prefix of every key expression.
    #[arg(long, default_value = Keys::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Override the settings' planner id.
    #[arg(long)]
    pub planner_id: Option<String>,
    /// Override the settings' configuration of U: track_occl, track_occl_col,
    /// track_occl_reach or all.
    #[arg(long)]
    pub u: Option<String>,
    /// Exit after this many seconds (for tests and the demo).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Override the settings' ROS 2 domain (`[ros2] domain`) of the PoseStamped outputs.
    #[arg(long)]
    pub ros_domain: Option<u32>,
}

/// Why the service stopped with an error; the binary maps these to exit statuses.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// Bad settings, flags or robot description: exit 2.
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error("{0:#}")]
    Input(anyhow::Error),
    /// The service failed while running: exit 1.
    #[error("{0:#}")]
    Runtime(anyhow::Error),
}

impl ServiceError {
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Settings(_) | Self::Input(_) => 2,
            Self::Runtime(_) => 1,
        }
    }
}

fn zenoh_error(e: Box<dyn std::error::Error + Send + Sync>) -> anyhow::Error {
    anyhow::anyhow!("zenoh: {e}")
}

fn input_error(e: impl Into<anyhow::Error>) -> ServiceError {
    ServiceError::Input(e.into())
}

fn runtime_error(e: impl Into<anyhow::Error>) -> ServiceError {
    ServiceError::Runtime(e.into())
}

/// Settings with the command line's overrides applied.
pub fn settings_from(args: &Args) -> Result<Settings, ServiceError> {
    let mut overlay = String::new();
    if let Some(id) = &args.planner_id {
        overlay.push_str(&format!("planner_id = {id:?}\n"));
    }
    if let Some(u) = &args.u {
        overlay.push_str(&format!("u = {u:?}\n"));
    }
    let base = match &args.settings {
        Some(path) => std::fs::read_to_string(path).map_err(|e| SettingsError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?,
        None => String::new(),
    };
    let name = args
        .settings
        .as_ref()
        .map_or("the command line".to_owned(), |p| p.display().to_string());
    // The file first, then the flags over it: merge by parsing both as one overlay.
    let mut table: toml::Table =
        base.parse()
            .map_err(|e: toml::de::Error| SettingsError::Parse {
                source_name: name.clone(),
                reason: e.to_string(),
            })?;
    let flags: toml::Table =
        overlay
            .parse()
            .map_err(|e: toml::de::Error| SettingsError::Parse {
                source_name: "the command line".into(),
                reason: e.to_string(),
            })?;
    table.extend(flags);
    if let Some(domain) = args.ros_domain {
        // One key of the [ros2] table, the rest of it kept from the file.
        let ros2 = table
            .entry("ros2")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let toml::Value::Table(ros2) = ros2 {
            ros2.insert("domain".into(), toml::Value::Integer(i64::from(domain)));
        }
    }
    Ok(Settings::from_overlay(&table.to_string(), &name)?)
}

/// The robot model the settings describe, placed in the world: the shipped arm (with its
/// robot config) when `robot.urdf` is empty.
pub fn robot_model(settings: &Settings) -> Result<RobotModel, ServiceError> {
    let robot = &settings.robot;
    let urdf = Path::new(&robot.urdf);
    let config = if robot.urdf.is_empty() {
        iiwa14::config().map_err(input_error)?
    } else {
        RobotConfig::default()
    };
    let options = LoadOptions {
        config,
        package_paths: robot.package_paths.clone(),
        ..LoadOptions::chain(&robot.base_link, &robot.tip_link)
    };
    let mut model = iiwa14::load_or_shipped(urdf, &options)
        .with_context(|| format!("robot.urdf {:?}", robot.urdf))
        .map_err(input_error)?;
    model.set_world_from_base(robot.world_from_base());
    Ok(model)
}

/// The reachability score F_reach reads, when the configuration of U uses it: the map file
/// `reachability.map`, or (empty) the cached map of this robot and chain, built on first
/// use, placed at the robot's base and answering as `reachability.query` says.
pub fn reachability(
    settings: &Settings,
    model: &RobotModel,
) -> Result<Option<Box<dyn ReachabilityScore + Send>>, ServiceError> {
    if !matches!(
        settings.u,
        UConfiguration::TrackOcclReach | UConfiguration::All
    ) {
        return Ok(None);
    }
    let urdf_text = iiwa14::urdf_text_or_shipped(Path::new(&settings.robot.urdf))
        .with_context(|| format!("robot.urdf {}", settings.robot.urdf))
        .map_err(input_error)?;
    let chain = ChainId::new(&urdf_text, model);
    let started = Instant::now();
    let file =
        (!settings.reachability.map.is_empty()).then(|| Path::new(&settings.reachability.map));
    let cached = cache::cached_path(None, &chain, &BuildConfig::default());
    if file.is_none() && !cached.is_file() {
        info!(
            "building the reachability map for {} ({} → {}) into {}; about a minute on 2 cores, once",
            chain.robot_name,
            chain.base_link,
            chain.tip_link,
            cached.display()
        );
    }
    let map = cache::load_map(model, &chain, file, Progress::Hidden)
        .with_context(|| match file {
            Some(path) => format!("reachability.map {}", path.display()),
            None => "the cached reachability map".to_owned(),
        })
        .map_err(input_error)?;
    info!(
        "reachability map ready in {:.1} s ({:?} query)",
        started.elapsed().as_secs_f64(),
        settings.reachability.query.mode
    );
    let placed = PlacedMap::new(
        Arc::new(map),
        *model.world_from_base(),
        &settings.reachability.query,
    );
    Ok(Some(Box::new(placed)))
}

/// The `PlannerStatus` of a step: its timings, terms and IK verdict, its camera goal and
/// the target estimate (position only: the identity orientation). Public so that a
/// lock-step re-run of the planner (a replay) reports its steps as the service does.
pub fn status_of(
    planner_id: &str,
    seq: u64,
    now: i64,
    out: &StepOutput,
    newest_frame_age_ms: f32,
) -> PlannerStatus {
    let t = &out.timings;
    let terms = out
        .terms
        .map_or_else(ObjectiveTerms::default, |v| ObjectiveTerms {
            f_track: v.track,
            f_occl: v.occlusion,
            f_col: v.collision,
            f_reach: v.reach,
            total: v.total,
            target_distance_m: v.distance_to_target_m,
            target_angle_rad: v.view_angle_rad,
            occlusion_distance_m: v.occlusion_distance_m.unwrap_or(0.0),
            collision_distance_m: v.collision_distance_m.unwrap_or(0.0),
            reachability: v.reach_score.unwrap_or(0.0),
        });
    PlannerStatus {
        header: Header::new(now, seq, "world"),
        planner_id: planner_id.to_owned(),
        step: out.step,
        timings: StageTimings {
            decode_us: t.decode_us as f32,
            fusion_us: t.fusion_us as f32,
            sdf_us: t.sdf_us as f32,
            optimize_us: t.optimize_us as f32,
            ik_us: t.ik_us as f32,
            total_us: t.total_us as f32,
        },
        terms,
        ik_outcome: ik_outcome_to_wire(out.ik.kind()),
        target_seen: out.target_seen,
        nearest_obstacle_m: out.nearest_obstacle_m,
        frames_fused: u32::try_from(out.frames_fused).unwrap_or(u32::MAX),
        newest_frame_age_ms,
        world_from_camera_goal: out.world_from_camera_goal,
        // The planner tracks the target's position only: the identity orientation.
        world_from_target: out
            .target_in_world
            .map(|p| Isometry3::translation(p.x, p.y, p.z)),
    }
}

/// The node name the planner has on the ROS 2 graph.
pub const ROS2_NODE: &str = "sightline_planner";

/// The ROS frame of both poses: Sightline's world frame.
pub const ROS2_FRAME: &str = "world";

/// What one step shows on the ROS 2 graph.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosPoses {
    /// The camera pose the step's command reaches (`None` while the arm holds).
    pub camera_goal: Option<PoseStamped>,
    /// The target position the step tracked, with the identity orientation (`None` with no
    /// target, or one held past `target_hold_s`).
    pub target: Option<PoseStamped>,
}

/// A step's camera goal and target as `PoseStamped` in the world frame, stamped `stamp_ns`
/// (the step's time, as its command and status).
pub fn ros_poses(out: &StepOutput, stamp_ns: i64) -> RosPoses {
    let header = || RosHeader {
        stamp: Time::from_ns(stamp_ns),
        frame_id: ROS2_FRAME.to_owned(),
    };
    RosPoses {
        camera_goal: out.world_from_camera_goal.map(|goal| PoseStamped {
            header: header(),
            pose: Pose::from_isometry(&goal),
        }),
        target: out.target_in_world.map(|p| PoseStamped {
            header: header(),
            pose: Pose {
                position: Point {
                    x: p.x,
                    y: p.y,
                    z: p.z,
                },
                ..Pose::default()
            },
        }),
    }
}

/// The planner's ROS 2 node and its two publishers.
struct RosOutput {
    _node: Ros2Node,
    camera_goal: Ros2Publisher<PoseStamped>,
    target: Ros2Publisher<PoseStamped>,
}

/// Declares the node and its publishers (reliable, keep last 10: what RViz's pose display
/// asks for by default).
async fn declare_ros2(session: &Session, settings: &Ros2Output) -> anyhow::Result<RosOutput> {
    let node = Ros2Node::new(session, &settings.node_settings(), ROS2_NODE).await?;
    let camera_goal = node
        .publisher::<PoseStamped>(&settings.camera_goal_topic, Qos::DEFAULT)
        .await?;
    let target = node
        .publisher::<PoseStamped>(&settings.target_pose_topic, Qos::DEFAULT)
        .await?;
    Ok(RosOutput {
        _node: node,
        camera_goal,
        target,
    })
}

/// Publishes the newest poses the control loop handed over, until the loop drops its
/// sender. Poses the loop replaced before this task took them are not sent (latest wins);
/// failures are counted and logged at most every 5 s.
async fn publish_ros2(output: RosOutput, mut poses: watch::Receiver<RosPoses>) {
    let mut failures = 0u64;
    let mut warn = PerKind::new(Duration::from_secs(5));
    while poses.changed().await.is_ok() {
        let newest = poses.borrow_and_update().clone();
        for (publisher, pose) in [
            (&output.camera_goal, newest.camera_goal),
            (&output.target, newest.target),
        ] {
            let Some(pose) = pose else { continue };
            if let Err(e) = publisher.publish(&pose).await {
                failures += 1;
                if warn.ready("ros2 publish") {
                    warn!("ROS 2: {e} ({failures} failed so far)");
                }
            }
        }
    }
}

/// What the Zenoh callbacks share with the control loop.
#[derive(Clone)]
struct Shared {
    inputs: Arc<Mutex<Inputs>>,
    /// Notified when a depth frame arrives.
    new_frame: Arc<Condvar>,
    stop: Arc<AtomicBool>,
}

impl Shared {
    fn lock(&self) -> Result<MutexGuard<'_, Inputs>, ServiceError> {
        self.inputs
            .lock()
            .map_err(|_| runtime_error(anyhow::anyhow!("inputs poisoned")))
    }
}

/// The service's Zenoh declarations, kept alive while it runs.
struct Wiring {
    _subscribers: Vec<Subscriber<()>>,
    _token: LivelinessToken,
    commands: Publisher<'static>,
    status: Publisher<'static>,
    /// The map's publisher (`None` with `[view] map_rate_hz = 0`), for the map thread.
    map: Option<Publisher<'static>>,
}

/// A subscriber that hands each sample's bytes and arrival time to `on`.
async fn subscribe(
    session: &Session,
    key: String,
    on: impl Fn(&[u8], i64, &str) + Send + Sync + 'static,
) -> anyhow::Result<Subscriber<()>> {
    session
        .declare_subscriber(key)
        .callback(move |sample| {
            let received = now_ns();
            on(
                &sample.payload().to_bytes(),
                received,
                sample.key_expr().as_str(),
            );
        })
        .await
        .map_err(zenoh_error)
}

/// Declares the subscribers, the liveliness token and the publishers.
async fn declare(
    session: &Session,
    keys: &Keys,
    settings: &Settings,
    shared: &Shared,
) -> anyhow::Result<Wiring> {
    let (inputs, new_frame) = (shared.inputs.clone(), shared.new_frame.clone());
    let depth = subscribe(
        session,
        keys.all_camera_depth(),
        move |bytes, received, key| {
            let Ok(mut guard) = inputs.lock() else { return };
            if let Err(e) = guard.on_depth(bytes, received) {
                tracing::debug!("dropped a depth frame on {key}: {e}");
            }
            drop(guard);
            new_frame.notify_all();
        },
    )
    .await?;
    let inputs = shared.inputs.clone();
    let markers = subscribe(
        session,
        keys.all_camera_markers(),
        move |bytes, received, key| {
            if let Ok(mut guard) = inputs.lock()
                && let Err(e) = guard.on_markers(bytes, received)
            {
                tracing::debug!("dropped marker detections on {key}: {e}");
            }
        },
    )
    .await?;
    let inputs = shared.inputs.clone();
    let state = subscribe(
        session,
        keys.robot_state(&settings.robot_id)?,
        move |bytes, received, _| {
            if let Ok(mut guard) = inputs.lock()
                && let Err(e) = guard.on_joint_state(bytes, received)
            {
                tracing::debug!("dropped a joint state: {e}");
            }
        },
    )
    .await?;
    let token = session
        .liveliness()
        .declare_token(keys.alive(Role::Planner, &settings.planner_id)?)
        .await
        .map_err(zenoh_error)?;
    let commands = command_publisher(session, keys.robot_command(&settings.robot_id)?).await?;
    let status = stream_publisher(
        session,
        keys.planner_status(&settings.planner_id)?,
        Priority::Data,
    )
    .await?;
    let map = match settings.view.map_period() {
        Some(_) => Some(
            stream_publisher(
                session,
                keys.planner_map(&settings.planner_id)?,
                Priority::DataLow,
            )
            .await?,
        ),
        None => None,
    };
    Ok(Wiring {
        _subscribers: vec![depth, markers, state],
        _token: token,
        commands,
        status,
        map,
    })
}

/// Asks every camera that sends frames for its `CameraInfo` until it answers.
async fn query_camera_infos(session: Session, keys: Keys, shared: Shared) {
    while !shared.stop.load(Ordering::SeqCst) {
        let missing = shared
            .inputs
            .lock()
            .map(|g| g.cameras_without_mount())
            .unwrap_or_default();
        for camera in missing {
            let Ok(key) = keys.camera_info(&camera) else {
                continue;
            };
            let Ok(replies) = session.get(key).timeout(Duration::from_millis(500)).await else {
                continue;
            };
            while let Ok(reply) = replies.recv_async().await {
                let Ok(sample) = reply.result() else { continue };
                let bytes = sample.payload().to_bytes();
                match shared.inputs.lock().map(|mut g| g.on_camera_info(&bytes)) {
                    Ok(Ok(id)) => info!("camera `{id}`: mount known, fusing its frames"),
                    Ok(Err(e)) => warn!("camera `{camera}` sent bad CameraInfo: {e}"),
                    Err(_) => return,
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

/// Runs the service until SIGINT/SIGTERM or `--duration-s`.
pub fn run(args: Args) -> Result<(), ServiceError> {
    if let Some(s) = args.duration_s
        && !(s.is_finite() && s > 0.0 && s < 1e9)
    {
        return Err(input_error(anyhow::anyhow!(
            "--duration-s {s}: must be a positive number of seconds"
        )));
    }
    let settings = settings_from(&args)?;
    let keys = Keys::new(&args.prefix).map_err(input_error)?;
    // Every flag is checked before the reachability map, whose first build takes a minute:
    // a bad endpoint or Zenoh config file fails at once.
    args.zenoh
        .to_config(&DefaultEndpoints::hub())
        .map_err(input_error)?;
    let model = robot_model(&settings)?;
    let reach = reachability(&settings, &model)?;
    let joint_names = model.dof_names();
    let planner = Planner::new(model, settings.planner.clone(), reach).map_err(input_error)?;

    let runtime = sightline_transport::process::runtime().map_err(runtime_error)?;
    let session = runtime
        .block_on(args.zenoh.open(&DefaultEndpoints::hub()))
        .map_err(input_error)?;
    let shared = Shared {
        inputs: Arc::new(Mutex::new(Inputs::new(joint_names))),
        new_frame: Arc::new(Condvar::new()),
        stop: Arc::new(AtomicBool::new(false)),
    };
    let mut wiring = runtime
        .block_on(declare(&session, &keys, &settings, &shared))
        .map_err(runtime_error)?;
    let arm_base = Point3::from(planner.model().world_from_base().translation.vector);
    let map_view = match wiring.map.take() {
        Some(publisher) => MapView::start(
            publisher,
            &settings.view,
            &settings.planner_id,
            arm_base,
            Instant::now(),
        )
        .context("starting the map thread")
        .map_err(runtime_error)?,
        None => None,
    };
    let ros2 = if settings.ros2.enabled {
        let output = runtime
            .block_on(declare_ros2(&session, &settings.ros2))
            .context("declaring the ROS 2 node")
            .map_err(runtime_error)?;
        info!(
            "ROS 2 (domain {}): node {ROS2_NODE} publishes geometry_msgs/msg/PoseStamped on {} and {}",
            settings.ros2.domain,
            output.camera_goal.topic(),
            output.target.topic()
        );
        let (sender, receiver) = watch::channel(RosPoses::default());
        Some((sender, runtime.spawn(publish_ros2(output, receiver))))
    } else {
        None
    };
    let (ros2_poses, ros2_task) = ros2.unzip();
    let stop = shared.stop.clone();
    runtime.spawn(async move {
        let signal = shutdown_signal().await;
        info!("{}: stopping", signal.name());
        stop.store(true, Ordering::SeqCst);
    });
    runtime.spawn(query_camera_infos(
        session.clone(),
        keys.clone(),
        shared.clone(),
    ));
    info!(
        "planner `{}` for robot `{}` under `{}`: u = {}, {} Hz, trigger {:?}",
        settings.planner_id,
        settings.robot_id,
        keys.prefix(),
        settings.u.label(),
        settings.rate_hz,
        settings.trigger
    );
    let deadline = args
        .duration_s
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let mut control = ControlLoop::new(planner, &settings, shared, wiring, ros2_poses, map_view);
    control.run(deadline)?;
    info!("planner `{}` stopping", settings.planner_id);
    if let Some(view) = control.map_view.take() {
        info!("map view: {}", view.stop());
    }
    // Dropping the loop drops the poses' sender: the ROS 2 task sends what it holds and
    // ends, undeclaring its node (a bound, not a wait: it never blocks on the network).
    drop(control);
    if let Some(task) = ros2_task {
        let _ =
            runtime.block_on(async { tokio::time::timeout(Duration::from_secs(2), task).await });
    }
    runtime
        .block_on(async { session.close().await })
        .map_err(|e| runtime_error(anyhow::anyhow!("{e}")))?;
    Ok(())
}

/// What one wait of the control loop took from the inputs.
struct Taken {
    states: Vec<ArmState>,
    latest: Option<ArmState>,
    /// Frames to fuse, and cameras whose frames came without a known mount.
    frames: Option<(Vec<TakenFrame>, Vec<String>)>,
}

/// The control loop: fuse frames as they arrive, as many as fit before the next step
/// ([`FusionCost`]); step on the [`StepClock`]; publish a command (a braking hold when the
/// planner holds) and a status.
///
/// The map is updated as frames arrive, between steps, so that a step only plans: its
/// command leaves within a millisecond of the step's start instead of after the fusion and
/// the distance field. A frame that arrives just before a step is fused first and the step
/// follows it (late by at most one fusion): deferring it instead would have the step plan
/// on a map a whole period older, since the cameras' frames keep their phase.
struct ControlLoop {
    planner: Planner,
    policy: RealTimeConfig,
    clock: StepClock,
    fusion_cost: FusionCost,
    planner_id: String,
    robot_id: String,
    base_link: String,
    joint_names: Vec<String>,
    shared: Shared,
    wiring: Wiring,
    warn: PerKind,
    /// Map updates since the last step (reported in its status).
    since_step: MapUpdate,
    newest_fused_stamp: i64,
    seq: u64,
    summary: StatusSummary,
    last_summary: Instant,
    /// Where each step's ROS 2 poses go (`None` with `[ros2] enabled = false`).
    ros2: Option<watch::Sender<RosPoses>>,
    /// The map for viewers (`None` with `[view] map_rate_hz = 0`).
    map_view: Option<MapView>,
}

impl ControlLoop {
    fn new(
        planner: Planner,
        settings: &Settings,
        shared: Shared,
        wiring: Wiring,
        ros2: Option<watch::Sender<RosPoses>>,
        map_view: Option<MapView>,
    ) -> Self {
        let policy = settings.real_time();
        Self {
            base_link: planner.model().base_link().to_owned(),
            joint_names: planner.model().dof_names(),
            planner,
            policy,
            clock: StepClock::new(policy.period, policy.trigger, Instant::now()),
            fusion_cost: FusionCost::default(),
            planner_id: settings.planner_id.clone(),
            robot_id: settings.robot_id.clone(),
            shared,
            wiring,
            warn: PerKind::new(Duration::from_secs(2)),
            since_step: MapUpdate::default(),
            newest_fused_stamp: 0,
            seq: 0,
            summary: StatusSummary::default(),
            last_summary: Instant::now(),
            ros2,
            map_view,
        }
    }

    fn run(&mut self, deadline: Option<Instant>) -> Result<(), ServiceError> {
        while !self.shared.stop.load(Ordering::SeqCst)
            && deadline.is_none_or(|d| Instant::now() < d)
        {
            let taken = self.wait()?;
            // Joint states first: a frame is fused at the camera's pose at its own stamp.
            // They are placed on our clock by their arrival (the bridge publishes at 250 Hz
            // over a millisecond-latency link, so this costs well under a step).
            for state in &taken.states {
                self.planner
                    .record_joint_state(state.received_ns, &state.positions);
            }
            if let Some((frames, without_info)) = taken.frames {
                self.fuse(&frames, &without_info);
            }
            // Step now? (A fusion may have made a frame-triggered step due sooner.)
            let fused_since = self.since_step.frames_fused > 0;
            if self.clock.start_step(Instant::now(), fused_since) {
                self.step(taken.latest)?;
                // After the step's command and status are out: at most a copy of the
                // occupancy, when a map is due.
                if let Some(view) = &mut self.map_view {
                    view.after_step(&self.planner, Instant::now(), now_ns());
                }
            }
        }
        Ok(())
    }

    /// Waits for the step, or for a frame that fits before it; then takes the joint states
    /// and any frames.
    fn wait(&mut self) -> Result<Taken, ServiceError> {
        let fused_since = self.since_step.frames_fused > 0;
        let due_at = self.clock.due_at(fused_since);
        let period = self.clock.period();
        let cost = self.fusion_cost;
        let fit = |now: Instant| cost.frames_that_fit(now, due_at, period, fused_since);
        let guard = self.shared.lock()?;
        let wait = due_at.saturating_duration_since(Instant::now());
        let (mut g, _) = self
            .shared
            .new_frame
            .wait_timeout_while(guard, wait, |g| {
                !(g.any_frame_fresh() && fit(Instant::now()) > 0)
            })
            .map_err(|_| runtime_error(anyhow::anyhow!("inputs poisoned")))?;
        let limit = fit(Instant::now());
        let max_ahead_ns = self.policy.max_clock_ahead_ns();
        let frames = (g.any_frame_fresh() && limit > 0).then(|| g.take_frames(max_ahead_ns, limit));
        Ok(Taken {
            states: std::mem::take(&mut g.new_states),
            latest: g.latest_state.clone(),
            frames,
        })
    }

    /// Fuses the fresh frames into the map, counting and reporting the stale ones.
    fn fuse(&mut self, frames: &[TakenFrame], without_info: &[String]) {
        let now = now_ns();
        for camera in without_info {
            if self.warn.ready("no camera info") {
                warn!(
                    "camera `{camera}` sends frames but has not answered its CameraInfo query yet: frames not fused"
                );
            }
        }
        let mut usable = Vec::with_capacity(frames.len());
        for taken in frames {
            if let Err(age) = self.policy.frame_fresh(now, taken.stamp_ns) {
                if let Ok(mut g) = self.shared.inputs.lock() {
                    g.counters.stale_frames += 1;
                }
                if self.warn.ready("stale frame") {
                    warn!(
                        "camera `{}`: frame is {} ms old (limit {} ms); not fused. A clock behind ours or a slow link.",
                        taken.frame.camera_id,
                        age / 1_000_000,
                        self.policy.max_frame_age_ms
                    );
                }
                continue;
            }
            if taken.corrected && self.warn.ready("clock ahead") {
                warn!(
                    "camera `{}`: its clock runs ahead of ours; stamps moved back by the estimated offset",
                    taken.frame.camera_id
                );
            }
            usable.push(depth_input(&taken.frame, taken.stamp_ns, &taken.mount));
        }
        if usable.is_empty() {
            return;
        }
        let fusing = Instant::now();
        let fused = self.planner.integrate(&usable);
        self.fusion_cost.observe(fusing.elapsed(), usable.len());
        let update = match fused {
            Ok(update) => update,
            Err(e) => {
                if self.warn.ready("fusion failed") {
                    warn!("fusing frames failed: {e}");
                }
                return;
            }
        };
        for (camera, why) in &update.rejected_frames {
            if self.warn.ready("rejected frame") {
                warn!("camera `{camera}`: frame not fused: {why:?}");
            }
        }
        let fused = usable
            .iter()
            .filter(|f| !update.rejected_frames.iter().any(|(c, _)| c == f.camera_id));
        for frame in fused {
            self.newest_fused_stamp = self.newest_fused_stamp.max(frame.stamp_ns);
            self.summary.fused_from(frame.camera_id);
        }
        self.since_step.merge(update);
    }

    /// One control step: plan from the newest joint state and sighting, publish.
    fn step(&mut self, latest: Option<ArmState>) -> Result<(), ServiceError> {
        // The joint states again: a fusion can take tens of milliseconds on a loaded
        // machine, and the step must plan from (and judge the age of) the newest state, not
        // the one taken before the fusion.
        let latest = {
            let mut g = self.shared.lock()?;
            for state in std::mem::take(&mut g.new_states) {
                self.planner
                    .record_joint_state(state.received_ns, &state.positions);
            }
            g.latest_state.clone().or(latest)
        };
        let now = now_ns();
        let update = std::mem::take(&mut self.since_step);
        let Some(latest) = latest else {
            if self.warn.ready("no joint state") {
                warn!(
                    "no joint state from robot `{}` yet: not planning",
                    self.robot_id
                );
            }
            return Ok(());
        };
        if let Err(age) = self.policy.joint_state_fresh(now, latest.received_ns) {
            if self.warn.ready("stale joint state") {
                warn!(
                    "newest joint state is {} ms old: not commanding (the bridge's watchdog stops the arm)",
                    age / 1_000_000
                );
            }
            return Ok(());
        }
        let sighting = self
            .shared
            .lock()?
            .take_sighting(self.policy.max_clock_ahead_ns());
        let target = sighting.as_ref().map(|s| TargetSighting {
            stamp_ns: s.stamp_ns,
            camera_from_target: s.camera_from_target,
            mount: &s.mount,
            reprojection_error_px: s.reprojection_error_px,
        });
        let mut out = match self.planner.step(&StepInput {
            stamp_ns: latest.received_ns,
            joint_positions: &latest.positions,
            frames: &[],
            target,
        }) {
            Ok(out) => out,
            Err(e) => {
                if self.warn.ready("step failed") {
                    warn!("planner step failed: {e}");
                }
                return Ok(());
            }
        };
        if let Some(why) = &out.target_rejected
            && self.warn.ready("target rejected")
        {
            warn!(
                "target sighting rejected: {why} ({} rejected since the last status line)",
                self.summary.rejected() + 1
            );
        }
        self.publish_command(&out, &latest, now);
        // The status reports the map updates since the last step beside the step's own
        // timings (`total_us` is the step's: target, optimisation and IK).
        out.set_map_update(update);
        self.publish_status(&out, now);
        if let Some(ros2) = &self.ros2 {
            // Never blocks: the task publishes, and a pose it has not taken yet is replaced.
            ros2.send_replace(ros_poses(&out, now));
        }
        Ok(())
    }

    /// The step's command; a hold is a command too: stop where braking at the acceleration
    /// limit ends, at rest (the lock-step simulator's arm holds the same way).
    fn publish_command(&mut self, out: &StepOutput, latest: &ArmState, now: i64) {
        let (positions, velocities) = match &out.command {
            Command::Move {
                positions,
                velocities,
            } => (positions.clone(), velocities.clone()),
            Command::Hold => hold_command(
                &latest.positions,
                &latest.velocities,
                self.planner.model().joint_limits(),
            ),
        };
        let command = JointCommand {
            header: Header::new(now, self.seq, self.base_link.as_str()),
            planner_id: self.planner_id.clone(),
            joint_names: self.joint_names.clone(),
            positions,
            velocities,
            valid_until_ns: now + self.policy.command_validity_ns(),
            step: out.step,
            newest_frame_stamp_ns: self.newest_fused_stamp,
        };
        if let Err(e) = self.wiring.commands.put(command.encode()).wait() {
            warn!("publishing a command failed: {e}");
        }
    }

    fn publish_status(&mut self, out: &StepOutput, now: i64) {
        self.summary.add(out);
        let age_ms = if self.newest_fused_stamp > 0 {
            ((now - self.newest_fused_stamp) as f32 / 1e6).max(0.0)
        } else {
            0.0
        };
        let status = status_of(&self.planner_id, self.seq, now, out, age_ms);
        if let Err(e) = self.wiring.status.put(status.encode()).wait() {
            warn!("publishing the status failed: {e}");
        }
        self.seq += 1;
        if self.last_summary.elapsed() >= Duration::from_secs(5) {
            let counters = self
                .shared
                .inputs
                .lock()
                .map(|g| g.counters)
                .unwrap_or_default();
            info!("{}; dropped inputs: {counters:?}", self.summary);
            self.summary = StatusSummary::default();
            self.last_summary = Instant::now();
        }
    }
}
