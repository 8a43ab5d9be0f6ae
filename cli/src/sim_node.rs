//! `sightline sim-node`: the simulator as a real-time node. It runs one scenario case on
//! the wall clock: steps the world (target and obstacles), publishes its ground truth as
//! `WorldState`, listens to the arm's `JointState`, the planner's `PlannerStatus` and the
//! cameras' `MarkerDetections`, and scores the run live with the simulator's ground-truth
//! metrics ([`score`]). A status line shows the run as it goes; the metrics are printed at
//! the end and, with `--json`, written as JSON.
//!
//! Nothing it listens to has to be there: without a joint state it scores nothing and says
//! so, without a planner every step's IK counts as not run.

mod score;

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use anyhow::{Context, anyhow};
use serde::Serialize;
use sightline_eval::quantile;
use sightline_schemas::keys::Role;
use sightline_schemas::{Header, Keys, WireMessage};
use sightline_sim::{Case, ScenarioFile, SimOptions, Simulation, World};
use sightline_transport::zenoh::qos::Priority;
use sightline_transport::{ZenohArgs, now_ns, stream_publisher};
use sightline_wire::WORLD_FRAME;
use sightline_wire::sim::world_state_from_world;

use crate::exit::CliError;
use score::{LiveScorer, LiveView, Score};

/// When the world starts moving.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Start {
    /// At once.
    Now,
    /// At the arm's first joint state.
    Arm,
    /// At the planner's first status.
    Planner,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scenario file [default: the shipped scenarios/paper.toml].
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// The case: s1-0, s1-1, s1-2 (scenario 1 with 0, 1, 2 obstacles), s2-stop, s2-move.
    #[arg(long, default_value = "s1-1")]
    case: String,
    /// The seed of the world's random motions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Seconds of world time to run [default: the scenario's test length, 5 s].
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// How often the world is stepped and published (Hz).
    #[arg(long, default_value_t = 100.0)]
    rate_hz: f64,
    /// Deployment prefix of every key.
    #[arg(long, default_value = Keys::DEFAULT_PREFIX)]
    prefix: String,
    /// The robot whose joint state is scored.
    #[arg(long, default_value = "iiwa")]
    robot_id: String,
    /// This node's id (its liveliness token <prefix>/alive/simulator/<id>).
    #[arg(long, default_value = "sim")]
    id: String,
    /// When the world starts moving: now, at the arm's first joint state, or at the
    /// planner's first status. Until then the world holds at t = 0 (and is published).
    #[arg(long, value_enum, default_value = "now")]
    start: Start,
    /// The longest wait for --start arm|planner before starting anyway (s).
    #[arg(long, default_value_t = 30.0)]
    start_timeout_s: f64,
    /// A joint state older than this counts as stale (ms).
    #[arg(long, default_value_t = 250)]
    stale_after_ms: u64,
    /// Seconds between status lines (0: none).
    #[arg(long, default_value_t = 1.0)]
    status_every_s: f64,
    /// Also write the final report as JSON to this file.
    #[arg(long, value_name = "OUT")]
    json: Option<PathBuf>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// The final report, as `--json` writes it.
#[derive(Debug, Serialize)]
pub struct Report {
    pub case: String,
    pub seed: u64,
    pub scenario: String,
    /// The world time asked for, and the world time run (less when interrupted).
    pub duration_s: f64,
    pub world_time_s: f64,
    pub rate_hz: f64,
    pub start: Start,
    /// Seconds waited for the start condition; true when the wait timed out.
    pub waited_s: f64,
    pub start_timed_out: bool,
    /// Stopped by a signal before the duration.
    pub interrupted: bool,
    pub world_states_published: u64,
    pub publish_errors: u64,
    /// Peak resident memory of the node (MB).
    pub peak_rss_mb: Option<f64>,
    /// CPU time of one world tick (advance in substeps, collision checks, scoring, encoding
    /// and publishing the `WorldState`), median and p99 (µs).
    pub tick_us_median: f64,
    pub tick_us_p99: f64,
    #[serde(flatten)]
    pub score: Score,
}

struct Checked {
    file: ScenarioFile,
    case: Case,
    keys: Keys,
    duration_s: f64,
}

fn check(args: &Args) -> Result<Checked, CliError> {
    let file = match &args.scenario {
        Some(path) => ScenarioFile::load(path).map_err(CliError::usage)?,
        None => ScenarioFile::paper(),
    };
    let case = Case::parse(&args.case).map_err(CliError::usage)?;
    let keys = Keys::new(&args.prefix).map_err(CliError::usage)?;
    for (what, id) in [("--robot-id", &args.robot_id), ("--id", &args.id)] {
        sightline_schemas::keys::check_id(id)
            .map_err(|reason| CliError::usage(anyhow!("{what} {id:?} {reason}")))?;
    }
    if !(args.rate_hz.is_finite() && (1.0..=1000.0).contains(&args.rate_hz)) {
        return Err(CliError::usage(anyhow!(
            "--rate-hz {} is not in [1, 1000]",
            args.rate_hz
        )));
    }
    let duration_s = args.duration.unwrap_or_else(|| file.duration_s());
    if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= 24.0 * 3600.0) {
        return Err(CliError::usage(anyhow!(
            "--duration {duration_s} is not in (0, 86400] s"
        )));
    }
    for (what, v) in [
        ("--start-timeout-s", args.start_timeout_s),
        ("--status-every-s", args.status_every_s),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(CliError::usage(anyhow!(
                "{what} {v} must be finite and >= 0"
            )));
        }
    }
    args.zenoh
        .to_config(&edge_camera::agent::default_endpoints())
        .map_err(CliError::usage)?;
    Ok(Checked {
        file,
        case,
        keys,
        duration_s,
    })
}

pub fn run(args: Args) -> Result<(), CliError> {
    let checked = check(&args)?;
    let sim = Simulation::new(
        &checked.file,
        checked.case,
        args.seed,
        SimOptions::default(),
    )
    .map_err(CliError::usage)?;
    let world = sim.world().clone();
    let scorer = LiveScorer::new(
        &checked.file,
        sim.model().clone(),
        i64::try_from(args.stale_after_ms.saturating_mul(1_000_000)).unwrap_or(i64::MAX),
    )
    .map_err(CliError::usage)?;
    drop(sim);
    let runtime = sightline_transport::process::runtime()
        .context("starting the runtime")
        .map_err(CliError::failure)?;
    let report = runtime.block_on(serve(&args, checked, world, scorer))?;
    print_report(&report);
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)
            .context("serialising the report")
            .map_err(CliError::failure)?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("writing {}", path.display()))
            .map_err(CliError::failure)?;
    }
    Ok(())
}

/// The scorer, shared between the subscriber callbacks and the world loop.
struct Shared(Mutex<LiveScorer>);

impl Shared {
    fn lock(&self) -> MutexGuard<'_, LiveScorer> {
        // Every update is complete before it unlocks: a poisoned lock is still consistent.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The status line.
struct StatusLine {
    terminal: bool,
    every: Option<Duration>,
    last: Option<tokio::time::Instant>,
}

impl StatusLine {
    fn show(&mut self, text: &str, now: tokio::time::Instant) {
        let Some(every) = self.every else { return };
        if self.last.is_some_and(|at| now.duration_since(at) < every) {
            return;
        }
        self.last = Some(now);
        let mut err = std::io::stderr().lock();
        // A failed write to stderr has nowhere to be reported.
        let _ = if self.terminal {
            write!(err, "\r\x1b[2K{text}")
        } else {
            writeln!(err, "{text}")
        };
        let _ = err.flush();
    }

    fn finish(&mut self) {
        if self.terminal && self.last.is_some() {
            eprintln!();
        }
    }
}

fn describe(view: &LiveView, duration_s: f64) -> String {
    let arm = match view.joint_age_s {
        None => "no joint state yet".to_owned(),
        Some(age) if age > 0.25 => format!("joint state stale ({age:.1} s)"),
        Some(_) => "arm ok".to_owned(),
    };
    let planner = match view.planner_age_s {
        None => "no planner status yet".to_owned(),
        Some(age) if age > 0.25 => format!("planner silent ({age:.1} s)"),
        Some(_) => "planner ok".to_owned(),
    };
    let sees = match view.visible {
        None => "target: ?".to_owned(),
        Some(Ok(())) => "target in view".to_owned(),
        Some(Err(miss)) => format!("target not seen ({miss:?})"),
    };
    let collided = view.collided_at.map_or("no collision".to_owned(), |k| {
        format!("COLLIDED at step {k}")
    });
    let nearest = view
        .nearest_obstacle_m
        .map_or(String::new(), |d| format!(" | nearest {d:.2} m"));
    format!(
        "t {:.1}/{duration_s:.1} s | {} steps | tracking {:.2} | IK fail {:.2} | {collided}{nearest} | {arm} | {planner} | {sees}",
        view.world_time_s, view.scored_steps, view.tracking_rate, view.ik_failure_rate
    )
}

async fn serve(
    args: &Args,
    checked: Checked,
    mut world: World,
    scorer: LiveScorer,
) -> Result<Report, CliError> {
    let Checked {
        file,
        case,
        keys,
        duration_s,
    } = checked;
    let session = args
        .zenoh
        .open(&edge_camera::agent::default_endpoints())
        .await
        .map_err(CliError::failure)?;
    let shared = Arc::new(Shared(Mutex::new(scorer)));
    let state_key = keys.robot_state(&args.robot_id).map_err(CliError::usage)?;
    let mut subscribers = Vec::new();
    for (key, stream) in [
        (state_key, 0u8),
        (keys.all_planner_status(), 1),
        (keys.all_camera_markers(), 2),
    ] {
        let shared = Arc::clone(&shared);
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let mut scorer = shared.lock();
                match stream {
                    0 => scorer.on_joint_state(&bytes, now_ns()),
                    1 => scorer.on_planner_status(&bytes, now_ns()),
                    _ => scorer.on_detections(&bytes),
                }
            })
            .await
            .map_err(|e| CliError::failure(anyhow!("subscribing to {key}: {e}")))?;
        subscribers.push(subscriber);
    }
    let world_key = keys.world_state();
    let publisher = stream_publisher(&session, world_key, Priority::DataHigh)
        .await
        .map_err(CliError::failure)?;
    let alive_key = keys
        .alive(Role::Simulator, &args.id)
        .map_err(CliError::usage)?;
    let token = session
        .liveliness()
        .declare_token(alive_key.clone())
        .await
        .map_err(|e| CliError::failure(anyhow!("declaring {alive_key}: {e}")))?;

    let case_name = case.name();
    let mut status = StatusLine {
        terminal: std::io::stderr().is_terminal(),
        every: (args.status_every_s > 0.0).then(|| Duration::from_secs_f64(args.status_every_s)),
        last: None,
    };
    eprintln!(
        "sim-node: case {case_name}, seed {}, {duration_s} s at {} Hz, world on {} (start: {:?})",
        args.seed,
        args.rate_hz,
        keys.world_state(),
        args.start
    );
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let step_s = file.timing.step_s;
    let substep_s = step_s / f64::from(file.timing.substeps.max(1));
    let shutdown = sightline_transport::process::shutdown_signal();
    tokio::pin!(shutdown);
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut published = 0u64;
    let mut publish_errors = 0u64;
    let mut interrupted = false;
    let publish = |world: &World, stamp_ns: i64, published: &mut u64| {
        let state = world_state_from_world(
            world,
            Header::new(stamp_ns, *published, WORLD_FRAME),
            &case_name,
            args.seed,
            *published,
        );
        *published += 1;
        publisher.put(state.encode())
    };

    // Hold at t = 0 until the start condition (or its timeout).
    let waiting_since = tokio::time::Instant::now();
    let mut start_timed_out = false;
    loop {
        let ready = {
            let scorer = shared.lock();
            let view = scorer.live(0.0, now_ns());
            match args.start {
                Start::Now => true,
                Start::Arm => view.joint_age_s.is_some(),
                Start::Planner => view.planner_age_s.is_some(),
            }
        };
        let waited = waiting_since.elapsed().as_secs_f64();
        if ready {
            break;
        }
        if waited >= args.start_timeout_s {
            eprintln!(
                "sim-node: no {} after {waited:.1} s; starting anyway",
                if args.start == Start::Arm {
                    "joint state"
                } else {
                    "planner status"
                }
            );
            start_timed_out = true;
            break;
        }
        if publish(&world, now_ns(), &mut published).await.is_err() {
            publish_errors += 1;
        }
        status.show(
            &format!("waiting to start ({:?}): {waited:.1} s", args.start),
            tokio::time::Instant::now(),
        );
        tokio::select! {
            _ = ticker.tick() => {}
            _ = &mut shutdown => { interrupted = true; break; }
        }
    }
    let waited_s = waiting_since.elapsed().as_secs_f64();

    let start_ns = now_ns();
    let mut t = 0.0f64;
    let mut step = 0u32;
    shared.lock().begin_step(0, &world, start_ns);
    let mut tick_us = Vec::new();
    while !interrupted {
        let tick_started = std::time::Instant::now();
        let now = now_ns();
        let target_t = ((now - start_ns) as f64 * 1e-9).min(duration_s);
        {
            let mut scorer = shared.lock();
            // In chunks of at most a substep, stopping at every step boundary.
            while t < target_t {
                let boundary = f64::from(step + 1) * step_s;
                let chunk_end = target_t.min(boundary).min(t + substep_s);
                world.advance(chunk_end - t);
                t = chunk_end;
                scorer.check_collisions(&world);
                if t >= boundary - 1e-9 {
                    scorer.end_step();
                    step += 1;
                    t = t.max(boundary);
                    if t < duration_s - 1e-9 {
                        scorer.begin_step(step, &world, now);
                    }
                }
            }
        }
        let stamp_ns = start_ns.saturating_add((t * 1e9).round() as i64);
        if publish(&world, stamp_ns, &mut published).await.is_err() {
            publish_errors += 1;
        }
        tick_us.push(tick_started.elapsed().as_secs_f64() * 1e6);
        let view = shared.lock().live(t, now_ns());
        status.show(&describe(&view, duration_s), tokio::time::Instant::now());
        if t >= duration_s - 1e-9 {
            break;
        }
        tokio::select! {
            _ = ticker.tick() => {}
            _ = &mut shutdown => interrupted = true,
        }
    }
    status.finish();
    drop(token);
    drop(subscribers);
    if let Err(e) = session.close().await {
        eprintln!("sim-node: closing the zenoh session: {e}");
    }
    let score = shared.lock().score();
    tick_us.sort_by(f64::total_cmp);
    Ok(Report {
        case: case.name(),
        seed: args.seed,
        scenario: args.scenario.as_ref().map_or_else(
            || "scenarios/paper.toml".to_owned(),
            |p| p.display().to_string(),
        ),
        duration_s,
        world_time_s: t,
        rate_hz: args.rate_hz,
        start: args.start,
        waited_s,
        start_timed_out,
        interrupted,
        world_states_published: published,
        publish_errors,
        peak_rss_mb: sightline_transport::process::memory_mb(None).map(|(_, peak)| peak),
        tick_us_median: quantile(&tick_us, 0.5),
        tick_us_p99: quantile(&tick_us, 0.99),
        score,
    })
}

fn print_report(r: &Report) {
    let m = &r.score.metrics;
    println!(
        "sim-node: case {} seed {}: {:.2} s of world time{}",
        r.case,
        r.seed,
        r.world_time_s,
        if r.interrupted { " (interrupted)" } else { "" }
    );
    println!(
        "  failure by collision  {}",
        match m.collision_step {
            Some(k) => format!("yes, at step {k}"),
            None => "no".to_owned(),
        }
    );
    println!("  elapsed steps         {}", m.elapsed_steps);
    println!("  IK failure rate       {:.3}", m.ik_failure_rate);
    println!("  tracking rate         {:.3}", m.tracking_rate);
    if let Some(d) = m.min_obstacle_distance_m {
        println!("  nearest obstacle      {d:.3} m");
    }
    let s = &r.score;
    println!(
        "  steps: {} scored, {} before the arm, {} with a stale arm, {} without a planner status, {} in contact",
        s.scored_steps,
        s.steps_before_arm,
        s.steps_with_stale_arm,
        s.steps_without_planner,
        s.steps_in_contact
    );
    println!(
        "  inputs: joint states {} ok / {} malformed / {} unusable; planner statuses {} ok / {} malformed; detections malformed {}",
        s.joint_states.ok,
        s.joint_states.malformed,
        s.joint_states.unusable,
        s.planner_statuses.ok,
        s.planner_statuses.malformed,
        s.detections_malformed
    );
    for (camera, c) in &s.cameras {
        println!(
            "  camera {camera}: {} detections, {} found the target",
            c.messages, c.target_found
        );
    }
    println!(
        "  world states published: {} ({} errors); tick {:.0} µs median, {:.0} µs p99",
        r.world_states_published, r.publish_errors, r.tick_us_median, r.tick_us_p99
    );
}
