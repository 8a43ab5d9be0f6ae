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

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use sightline_perception::{DepthCodec as MapCodec, PinholeIntrinsics, RangeLimits};
use sightline_planner::{
    CameraMount, Command, DepthInput, MapUpdate, Planner, ReachabilityScore, StepIkOutcome,
    StepInput, StepOutput, TargetSighting, UConfiguration,
};
use sightline_reach::{BuildConfig, ChainId, PlacedMap, Progress, ReachabilityMap, cache};
use sightline_robot::{JointLimit, LoadOptions, RobotModel, iiwa14};
use sightline_schemas::keys::Role;
use sightline_schemas::{
    DepthCodec, DepthFrame, Header, IkOutcome, JointCommand, Keys, ObjectiveTerms, PlannerStatus,
    StageTimings, WireMessage,
};
use sightline_transport::zenoh::Wait;
use sightline_transport::zenoh::qos::Priority;
use sightline_transport::{
    DefaultEndpoints, ZenohArgs, command_publisher, now_ns, stream_publisher,
};
use tracing::{info, warn};

use crate::inputs::Inputs;
use crate::settings::{Settings, SettingsError, Trigger};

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
    Ok(Settings::from_overlay(&table.to_string(), &name)?)
}

/// The robot model the settings describe, placed in the world.
pub fn robot_model(settings: &Settings) -> Result<RobotModel, ServiceError> {
    let robot = &settings.robot;
    let mut model = if robot.urdf.is_empty() {
        let mut model = iiwa14::model().map_err(input_error)?;
        if robot.base_link != iiwa14::BASE_LINK || robot.tip_link != iiwa14::CAMERA_OPTICAL_FRAME {
            let options = LoadOptions {
                config: iiwa14::config().map_err(input_error)?,
                ..LoadOptions::chain(&robot.base_link, &robot.tip_link)
            };
            model = RobotModel::from_urdf_str(
                iiwa14::URDF,
                "robots/iiwa14/iiwa14.urdf",
                None,
                &options,
            )
            .map_err(input_error)?;
        }
        model
    } else {
        let options = LoadOptions {
            package_paths: robot.package_paths.clone(),
            ..LoadOptions::chain(&robot.base_link, &robot.tip_link)
        };
        RobotModel::load(std::path::Path::new(&robot.urdf), &options)
            .with_context(|| format!("robot.urdf {}", robot.urdf))
            .map_err(input_error)?
    };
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
    let urdf_text = if settings.robot.urdf.is_empty() {
        iiwa14::URDF.to_owned()
    } else {
        std::fs::read_to_string(&settings.robot.urdf)
            .with_context(|| format!("robot.urdf {}", settings.robot.urdf))
            .map_err(input_error)?
    };
    let chain = ChainId::new(&urdf_text, model);
    let started = Instant::now();
    let map = if settings.reachability.map.is_empty() {
        let config = BuildConfig::default();
        let path = cache::cached_path(None, &chain, &config);
        if !path.is_file() {
            info!(
                "building the reachability map for {} ({} → {}) into {}; about a minute on 2 cores, once",
                chain.robot_name,
                chain.base_link,
                chain.tip_link,
                path.display()
            );
        }
        cache::load_or_build(None, model, &chain, &config, Progress::Hidden)
            .context("the cached reachability map")
            .map_err(input_error)?
    } else {
        ReachabilityMap::load(
            std::path::Path::new(&settings.reachability.map),
            Some(&chain),
        )
        .with_context(|| format!("reachability.map {}", settings.reachability.map))
        .map_err(input_error)?
    };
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

fn wire_codec(codec: DepthCodec) -> MapCodec {
    match codec {
        DepthCodec::Raw => MapCodec::Raw,
        DepthCodec::Rvl => MapCodec::Rvl,
        DepthCodec::Zstd => MapCodec::Zstd,
        DepthCodec::RvlZstd => MapCodec::RvlZstd,
    }
}

fn depth_input<'a>(stamp_ns: i64, frame: &'a DepthFrame, mount: &'a CameraMount) -> DepthInput<'a> {
    DepthInput {
        camera_id: &frame.camera_id,
        stamp_ns,
        intrinsics: PinholeIntrinsics {
            width: frame.intrinsics.width,
            height: frame.intrinsics.height,
            fx: frame.intrinsics.fx,
            fy: frame.intrinsics.fy,
            cx: frame.intrinsics.cx,
            cy: frame.intrinsics.cy,
        },
        depth_scale_m: frame.depth_scale_m,
        range: RangeLimits {
            min_m: f64::from(frame.min_range_m),
            max_m: f64::from(frame.max_range_m),
        },
        codec: wire_codec(frame.codec),
        payload: &frame.payload,
        mount,
    }
}

fn wire_ik(outcome: StepIkOutcome) -> IkOutcome {
    use sightline_ik::IkOutcome as Ik;
    match outcome {
        StepIkOutcome::NotRun => IkOutcome::NotRun,
        StepIkOutcome::Ran(Ik::Ok) => IkOutcome::Ok,
        StepIkOutcome::Ran(Ik::Unreachable) => IkOutcome::Unreachable,
        StepIkOutcome::Ran(Ik::Collision(_)) => IkOutcome::Collision,
        StepIkOutcome::Ran(Ik::JointLimit { .. }) => IkOutcome::JointLimit,
        StepIkOutcome::Ran(Ik::DidNotConverge) => IkOutcome::DidNotConverge,
    }
}

fn status_of(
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
        ik_outcome: wire_ik(out.ik),
        target_seen: out.target_seen,
        nearest_obstacle_m: out.nearest_obstacle_m,
        frames_fused: u32::try_from(out.frames_fused).unwrap_or(u32::MAX),
        newest_frame_age_ms,
    }
}

/// A warning at most once per `every` for each kind.
struct RateLimited {
    last: std::collections::HashMap<&'static str, Instant>,
    every: Duration,
}

impl RateLimited {
    fn new(every: Duration) -> Self {
        Self {
            last: Default::default(),
            every,
        }
    }

    fn ready(&mut self, kind: &'static str) -> bool {
        let now = Instant::now();
        match self.last.get(kind) {
            Some(t) if now.duration_since(*t) < self.every => false,
            _ => {
                self.last.insert(kind, now);
                true
            }
        }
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
    let base_link = model.base_link().to_owned();
    let mut planner = Planner::new(model, settings.planner.clone(), reach).map_err(input_error)?;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(runtime_error)?;
    let session = runtime
        .block_on(args.zenoh.open(&DefaultEndpoints::hub()))
        .map_err(input_error)?;

    let inputs = Arc::new(Mutex::new(Inputs::new(joint_names.clone())));
    let new_frame = Arc::new(Condvar::new());
    let stop = Arc::new(AtomicBool::new(false));

    let (_depth_sub, _markers_sub, _state_sub, _token, commands, status) = runtime
        .block_on(async {
            let depth = {
                let inputs = inputs.clone();
                let new_frame = new_frame.clone();
                session
                    .declare_subscriber(keys.all_camera_depth())
                    .callback(move |sample| {
                        let received = now_ns();
                        let bytes = sample.payload().to_bytes();
                        let Ok(mut guard) = inputs.lock() else { return };
                        if let Err(e) = guard.on_depth(&bytes, received) {
                            tracing::debug!("dropped a depth frame on {}: {e}", sample.key_expr());
                        }
                        drop(guard);
                        new_frame.notify_all();
                    })
                    .await
                    .map_err(zenoh_error)?
            };
            let markers = {
                let inputs = inputs.clone();
                session
                    .declare_subscriber(keys.all_camera_markers())
                    .callback(move |sample| {
                        let received = now_ns();
                        let bytes = sample.payload().to_bytes();
                        if let Ok(mut guard) = inputs.lock()
                            && let Err(e) = guard.on_markers(&bytes, received)
                        {
                            tracing::debug!(
                                "dropped marker detections on {}: {e}",
                                sample.key_expr()
                            );
                        }
                    })
                    .await
                    .map_err(zenoh_error)?
            };
            let state = {
                let inputs = inputs.clone();
                session
                    .declare_subscriber(keys.robot_state(&settings.robot_id)?)
                    .callback(move |sample| {
                        let received = now_ns();
                        let bytes = sample.payload().to_bytes();
                        if let Ok(mut guard) = inputs.lock()
                            && let Err(e) = guard.on_joint_state(&bytes, received)
                        {
                            tracing::debug!("dropped a joint state: {e}");
                        }
                    })
                    .await
                    .map_err(zenoh_error)?
            };
            let token = session
                .liveliness()
                .declare_token(keys.alive(Role::Planner, &settings.planner_id)?)
                .await
                .map_err(zenoh_error)?;
            let commands =
                command_publisher(&session, keys.robot_command(&settings.robot_id)?).await?;
            let status = stream_publisher(
                &session,
                keys.planner_status(&settings.planner_id)?,
                Priority::Data,
            )
            .await?;
            anyhow::Ok((depth, markers, state, token, commands, status))
        })
        .map_err(runtime_error)?;

    // Stop on SIGINT or SIGTERM.
    {
        let stop = stop.clone();
        runtime.spawn(async move {
            let mut terminate =
                match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                    Ok(s) => s,
                    Err(e) => {
                        warn!("cannot watch SIGTERM: {e}");
                        return;
                    }
                };
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {},
                _ = terminate.recv() => {},
            }
            stop.store(true, Ordering::SeqCst);
        });
    }

    // Ask every camera that sends frames for its CameraInfo until it answers.
    {
        let inputs = inputs.clone();
        let session = session.clone();
        let keys = keys.clone();
        let stop = stop.clone();
        runtime.spawn(async move {
            while !stop.load(Ordering::SeqCst) {
                let missing = inputs
                    .lock()
                    .map(|g| g.cameras_without_mount())
                    .unwrap_or_default();
                for camera in missing {
                    let Ok(key) = keys.camera_info(&camera) else {
                        continue;
                    };
                    let Ok(replies) = session.get(key).timeout(Duration::from_millis(500)).await
                    else {
                        continue;
                    };
                    while let Ok(reply) = replies.recv_async().await {
                        if let Ok(sample) = reply.result() {
                            let bytes = sample.payload().to_bytes();
                            match inputs.lock().map(|mut g| g.on_camera_info(&bytes)) {
                                Ok(Ok(id)) => {
                                    info!("camera `{id}`: mount known, fusing its frames")
                                }
                                Ok(Err(e)) => warn!("camera `{camera}` sent bad CameraInfo: {e}"),
                                Err(_) => return,
                            }
                        }
                    }
                }
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
        });
    }

    info!(
        "planner `{}` for robot `{}` under `{}`: u = {}, {} Hz, trigger {:?}",
        settings.planner_id,
        settings.robot_id,
        keys.prefix(),
        settings.u.label(),
        settings.rate_hz,
        settings.trigger
    );

    let period = Duration::from_secs_f64(1.0 / settings.rate_hz);
    let deadline = args
        .duration_s
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let max_frame_age_ns = (settings.max_frame_age_ms * 1e6) as i64;
    let max_state_age_ns = (settings.max_joint_state_age_ms * 1e6) as i64;
    let max_ahead_ns = (settings.max_clock_ahead_ms * 1e6) as i64;
    let validity_ns = (settings.command_validity_ms * 1e6) as i64;
    let mut warn = RateLimited::new(Duration::from_secs(2));
    let mut seq: u64 = 0;
    let mut next_tick = Instant::now();
    let mut last_step = Instant::now() - period;
    let mut summary = Summary::default();
    let mut last_summary = Instant::now();
    // The map is updated as frames arrive, between steps, so that a step only plans: its
    // command leaves within a millisecond of the step's start instead of after the fusion
    // and the distance field. A frame that arrives just before a step is fused first and
    // the step follows it (late by at most one fusion): deferring it instead would have the
    // step plan on a map a whole period older, since the cameras' frames keep their phase.
    let mut since_step = MapUpdate::default();
    let mut newest_fused_stamp = 0i64;
    // What fusing one frame costs (a moving average of the measured times), so that the loop
    // fuses only what fits before the next step. On a loaded machine a frame can take longer
    // than a period: fusing every fresh frame first would then halve the step rate and let the
    // joint state age past the bridge's watchdog. At least one frame is fused per step, so
    // the map still follows the cameras; the frames left are replaced by their cameras' next
    // ones and counted (`superseded_frames`).
    let mut fusion_cost = FusionCost::default();

    // When the next step is due: on the clock, or (frame trigger) half a period after the
    // last one once a frame has been fused since, and a period after it at the latest.
    let step_at = |next_tick: Instant, last_step: Instant, fused_since: bool| match settings.trigger
    {
        Trigger::Clock => next_tick,
        Trigger::Frame if fused_since => last_step + period / 2,
        Trigger::Frame => last_step + period,
    };

    while !stop.load(Ordering::SeqCst) && deadline.is_none_or(|d| Instant::now() < d) {
        // Wait for the step, or for a frame; then take the joint states and any frames.
        let due_at = step_at(next_tick, last_step, since_step.frames_fused > 0);
        let (states, latest, frames) = {
            let guard = inputs
                .lock()
                .map_err(|_| runtime_error(anyhow::anyhow!("inputs poisoned")))?;
            let wait = due_at.saturating_duration_since(Instant::now());
            let fused_since_step = since_step.frames_fused > 0;
            let fit =
                |now: Instant| fusion_cost.frames_that_fit(now, due_at, period, fused_since_step);
            let (mut g, _) = new_frame
                .wait_timeout_while(guard, wait, |g| {
                    !(g.any_frame_fresh() && fit(Instant::now()) > 0)
                })
                .map_err(|_| runtime_error(anyhow::anyhow!("inputs poisoned")))?;
            let limit = fit(Instant::now());
            let frames =
                (g.any_frame_fresh() && limit > 0).then(|| g.take_frames(max_ahead_ns, limit));
            (
                std::mem::take(&mut g.new_states),
                g.latest_state.clone(),
                frames,
            )
        };
        // Joint states first: a frame is fused at the camera's pose at its own stamp.
        // They are placed on our clock by their arrival (the bridge publishes at 250 Hz over
        // a millisecond-latency link, so this costs well under a step).
        for state in &states {
            planner.record_joint_state(state.received_ns, &state.positions);
        }

        if let Some((frames, without_info)) = frames {
            let now = now_ns();
            for camera in &without_info {
                if warn.ready("no camera info") {
                    warn!(
                        "camera `{camera}` sends frames but has not answered its CameraInfo query yet: frames not fused"
                    );
                }
            }
            let mut usable = Vec::with_capacity(frames.len());
            for taken in &frames {
                let age = now - taken.stamp_ns;
                if age > max_frame_age_ns {
                    if let Ok(mut g) = inputs.lock() {
                        g.counters.stale_frames += 1;
                    }
                    if warn.ready("stale frame") {
                        warn!(
                            "camera `{}`: frame is {} ms old (limit {} ms); not fused. A clock behind ours or a slow link.",
                            taken.frame.camera_id,
                            age / 1_000_000,
                            settings.max_frame_age_ms
                        );
                    }
                    continue;
                }
                if taken.corrected && warn.ready("clock ahead") {
                    warn!(
                        "camera `{}`: its clock runs ahead of ours; stamps moved back by the estimated offset",
                        taken.frame.camera_id
                    );
                }
                usable.push(depth_input(taken.stamp_ns, &taken.frame, &taken.mount));
            }
            if !usable.is_empty() {
                let fusing = Instant::now();
                let fused = planner.integrate(&usable);
                fusion_cost.observe(fusing.elapsed(), usable.len());
                match fused {
                    Ok(update) => {
                        for (camera, why) in &update.rejected_frames {
                            if warn.ready("rejected frame") {
                                warn!("camera `{camera}`: frame not fused: {why:?}");
                            }
                        }
                        let fused = usable.iter().filter(|f| {
                            !update.rejected_frames.iter().any(|(c, _)| c == f.camera_id)
                        });
                        for frame in fused {
                            newest_fused_stamp = newest_fused_stamp.max(frame.stamp_ns);
                            summary.fused_from(frame.camera_id);
                        }
                        since_step.merge(update);
                    }
                    Err(e) => {
                        if warn.ready("fusion failed") {
                            warn!("fusing frames failed: {e}");
                        }
                    }
                }
            }
        }

        // Step now? (A fusion may have made a frame-triggered step due sooner.)
        let now_instant = Instant::now();
        if now_instant < step_at(next_tick, last_step, since_step.frames_fused > 0) {
            continue;
        }
        if settings.trigger == Trigger::Clock {
            next_tick += period;
            if next_tick < now_instant {
                next_tick = now_instant + period;
            }
        }
        last_step = now_instant;
        // The joint states again: a fusion above can take tens of milliseconds on a loaded
        // machine, and the step must plan from (and judge the age of) the newest state, not
        // the one taken before the fusion.
        let latest = {
            let mut g = inputs
                .lock()
                .map_err(|_| runtime_error(anyhow::anyhow!("inputs poisoned")))?;
            for state in std::mem::take(&mut g.new_states) {
                planner.record_joint_state(state.received_ns, &state.positions);
            }
            g.latest_state.clone().or(latest)
        };
        let now = now_ns();
        let update = std::mem::take(&mut since_step);

        let Some(latest) = latest else {
            if warn.ready("no joint state") {
                warn!(
                    "no joint state from robot `{}` yet: not planning",
                    settings.robot_id
                );
            }
            continue;
        };
        if now - latest.received_ns > max_state_age_ns {
            if warn.ready("stale joint state") {
                warn!(
                    "newest joint state is {} ms old: not commanding (the bridge's watchdog stops the arm)",
                    (now - latest.received_ns) / 1_000_000
                );
            }
            continue;
        }
        let sighting = inputs
            .lock()
            .map_err(|_| runtime_error(anyhow::anyhow!("inputs poisoned")))?
            .take_sighting(max_ahead_ns);
        let target = sighting.as_ref().map(|s| TargetSighting {
            stamp_ns: s.stamp_ns,
            camera_from_target: s.camera_from_target,
            mount: &s.mount,
            reprojection_error_px: s.reprojection_error_px,
        });
        let mut out = match planner.step(&StepInput {
            stamp_ns: latest.received_ns,
            joint_positions: &latest.positions,
            frames: &[],
            target,
        }) {
            Ok(out) => out,
            Err(e) => {
                if warn.ready("step failed") {
                    warn!("planner step failed: {e}");
                }
                continue;
            }
        };

        if let Some(why) = &out.target_rejected
            && warn.ready("target rejected")
        {
            warn!(
                "target sighting rejected: {why} ({} rejected since the last status line)",
                summary.rejected + 1
            );
        }

        // A hold is a command too: stop where braking at the acceleration limit ends, at
        // rest. Sending nothing would leave the bridge's watchdog to stop the arm and make
        // the next move pass its resume check; the lock-step simulator's arm holds the
        // same way (`ArmCommand::Hold`).
        let held;
        let command = match &out.command {
            Command::Move {
                positions,
                velocities,
            } => (positions, velocities),
            Command::Hold => {
                held = hold_command(
                    &latest.positions,
                    &latest.velocities,
                    planner.model().joint_limits(),
                );
                (&held.0, &held.1)
            }
        };
        {
            let (positions, velocities) = command;
            let command = JointCommand {
                header: Header::new(now, seq, base_link.as_str()),
                planner_id: settings.planner_id.clone(),
                joint_names: joint_names.clone(),
                positions: positions.clone(),
                velocities: velocities.clone(),
                valid_until_ns: now + validity_ns,
                step: out.step,
                newest_frame_stamp_ns: newest_fused_stamp,
            };
            if let Err(e) = commands.put(command.encode()).wait() {
                warn!("publishing a command failed: {e}");
            }
        }
        // The status reports the map updates since the last step beside the step's own
        // timings (`total_us` is the step's: target, optimisation and IK).
        out.set_map_update(update);
        summary.add(&out);
        let age_ms = if newest_fused_stamp > 0 {
            ((now - newest_fused_stamp) as f32 / 1e6).max(0.0)
        } else {
            0.0
        };
        let status_msg = status_of(&settings.planner_id, seq, now, &out, age_ms);
        if let Err(e) = status.put(status_msg.encode()).wait() {
            warn!("publishing the status failed: {e}");
        }
        seq += 1;

        if last_summary.elapsed() >= Duration::from_secs(5) {
            let counters = inputs.lock().map(|g| g.counters).unwrap_or_default();
            info!("{summary}; dropped inputs: {counters:?}");
            summary = Summary::default();
            last_summary = Instant::now();
        }
    }
    info!("planner `{}` stopping", settings.planner_id);
    drop(commands);
    drop(status);
    runtime
        .block_on(async { session.close().await })
        .map_err(|e| runtime_error(anyhow::anyhow!("{e}")))?;
    Ok(())
}

/// A moving average of what fusing one depth frame takes, and how many frames fit before a
/// step.
#[derive(Debug, Default, Clone, Copy)]
struct FusionCost {
    /// Seconds per frame; zero until the first fusion (everything fits).
    per_frame_s: f64,
}

impl FusionCost {
    /// The weight of the newest measurement.
    const WEIGHT: f64 = 0.2;

    fn observe(&mut self, took: Duration, frames: usize) {
        if frames == 0 {
            return;
        }
        let sample = took.as_secs_f64() / frames as f64;
        self.per_frame_s = if self.per_frame_s == 0.0 {
            sample
        } else {
            (1.0 - Self::WEIGHT) * self.per_frame_s + Self::WEIGHT * sample
        };
    }

    /// How many frames to fuse at `now` with the next step due at `due_at`: those that end
    /// by then, a step being allowed to slip a quarter of a period for them; and at least
    /// one when none has been fused since the last step.
    fn frames_that_fit(
        &self,
        now: Instant,
        due_at: Instant,
        period: Duration,
        fused_since_step: bool,
    ) -> usize {
        let budget_s = ((due_at + period / 4).saturating_duration_since(now)).as_secs_f64();
        let fit = if self.per_frame_s > 0.0 {
            (budget_s / self.per_frame_s).floor() as usize
        } else {
            usize::MAX
        };
        if fused_since_step { fit } else { fit.max(1) }
    }
}

/// Where the arm comes to rest braking at each joint's acceleration limit from `q` at
/// `qd` (inside the position limits), at zero velocity.
fn hold_command(q: &[f64], qd: &[f64], limits: &[JointLimit]) -> (Vec<f64>, Vec<f64>) {
    let positions = q
        .iter()
        .zip(qd)
        .zip(limits)
        .map(|((&p, &v), l)| {
            let a = l.acceleration;
            let braking = if a > 0.0 {
                v * v.abs() / (2.0 * a)
            } else {
                0.0
            };
            (p + braking).clamp(l.lower.min(p), l.upper.max(p))
        })
        .collect();
    (positions, vec![0.0; q.len()])
}

/// Counts over a few seconds of steps, for the log.
#[derive(Debug, Default)]
struct Summary {
    steps: u64,
    moves: u64,
    ik_failures: u64,
    seen: u64,
    /// Sightings the target gate turned away.
    rejected: u64,
    /// Frames fused per camera (their sum is the line's total).
    by_camera: std::collections::BTreeMap<String, u64>,
    total_us: Vec<f64>,
}

impl Summary {
    fn add(&mut self, out: &StepOutput) {
        self.steps += 1;
        self.moves += u64::from(matches!(out.command, Command::Move { .. }));
        self.ik_failures += u64::from(matches!(out.ik, StepIkOutcome::Ran(o) if !o.is_ok()));
        self.seen += u64::from(out.target_seen);
        self.rejected += u64::from(out.target_rejected.is_some());
        self.total_us.push(out.timings.total_us);
    }

    fn fused_from(&mut self, camera: &str) {
        *self.by_camera.entry(camera.to_owned()).or_default() += 1;
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut t = self.total_us.clone();
        t.sort_by(f64::total_cmp);
        let median = t.get(t.len() / 2).copied().unwrap_or(0.0);
        let by_camera: Vec<String> = self
            .by_camera
            .iter()
            .map(|(camera, n)| format!("{camera} {n}"))
            .collect();
        write!(
            f,
            "{} steps: {} moves, {} IK failures, target seen {} ({} sightings rejected), {} frames fused ({}), step median {:.1} ms",
            self.steps,
            self.moves,
            self.ik_failures,
            self.seen,
            self.rejected,
            self.by_camera.values().sum::<u64>(),
            if by_camera.is_empty() {
                "none".to_owned()
            } else {
                by_camera.join(", ")
            },
            median / 1000.0
        )
    }
}

#[cfg(test)]
mod tests {
    use sightline_robot::JointKind;

    use super::*;

    fn limit(lower: f64, upper: f64, acceleration: f64) -> JointLimit {
        JointLimit {
            joint: "j".into(),
            kind: JointKind::Revolute,
            lower,
            upper,
            velocity: 2.0,
            acceleration,
        }
    }

    /// Frames are fused as long as they end a quarter period after the step is due at the
    /// latest, and one is always fused after a step, however slow fusion has become.
    #[test]
    fn fusion_takes_what_fits_before_the_step_and_at_least_one_per_step() {
        let period = Duration::from_millis(50);
        let now = Instant::now();
        let due = now + Duration::from_millis(30);
        let mut cost = FusionCost::default();
        assert_eq!(cost.frames_that_fit(now, due, period, true), usize::MAX);
        cost.observe(Duration::from_millis(20), 2);
        // 30 ms to the step + 12.5 ms slip = 42.5 ms: four 10 ms frames.
        assert_eq!(cost.frames_that_fit(now, due, period, true), 4);
        for _ in 0..50 {
            cost.observe(Duration::from_millis(80), 1);
        }
        assert!((cost.per_frame_s - 0.080).abs() < 1e-3, "{cost:?}");
        assert_eq!(cost.frames_that_fit(now, due, period, true), 0);
        assert_eq!(cost.frames_that_fit(now, due, period, false), 1);
        // A step already late: nothing fits but the one owed.
        let late = now - Duration::from_millis(40);
        assert_eq!(cost.frames_that_fit(now, late, period, true), 0);
        cost.observe(Duration::ZERO, 0);
        assert!((cost.per_frame_s - 0.080).abs() < 1e-3);
    }

    /// A hold brakes to rest where v²/2a ends, in the direction of motion, inside the limits.
    #[test]
    fn a_hold_stops_where_braking_ends_inside_the_limits() {
        let limits = [
            limit(-1.0, 1.0, 10.0),
            limit(-1.0, 1.0, 10.0),
            limit(-1.0, 0.52, 10.0),
        ];
        let (q, qd) = hold_command(&[0.0, 0.5, 0.5], &[1.0, -2.0, 1.0], &limits);
        assert!((q[0] - 0.05).abs() < 1e-12, "{q:?}");
        assert!((q[1] - 0.3).abs() < 1e-12, "{q:?}");
        assert!((q[2] - 0.52).abs() < 1e-12, "{q:?}");
        assert_eq!(qd, vec![0.0; 3]);
    }
}
