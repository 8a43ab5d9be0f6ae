//! `sightline eval`: the paper's lock-step evaluation (Tables I and II), a thin shell over
//! `sightline-eval`.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use sightline_eval::{
    CommandMode, ControllerFactory, EvalPlan, HoldStillFactory, MethodSettings, ObserverFactory,
    PlannerFactory, ReachProvider, RunOptions, ScriptedSweepFactory, format_detection,
    format_diagnostics, format_stages, format_tables, load_reach_map, reach_provider,
    run_plan_observed, summarize, write_report,
};
use sightline_perception::DepthCodec;
use sightline_planner::BackoffConfig;
use sightline_planner::config::{Penetration, UConfiguration};
use sightline_reach::{Progress, ReachMode, ReachQueryConfig};
use sightline_robot::iiwa14;
use sightline_sim::scenario::{Overrides, Range};
use sightline_sim::simulation::load_robot;
use sightline_sim::{Case, DetectionMode, ScenarioFile};

use crate::exit::CliError;
use crate::replay::lockstep::{EvalRecordings, PlannerSetup, RecordingSetup};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Cases, comma-separated: s1-0, s1-1, s1-2, s2-stop, s2-move (default: all five).
    #[arg(long, value_delimiter = ',')]
    case: Vec<String>,
    /// Configurations of U, comma-separated: track_occl, track_occl_col, track_occl_reach,
    /// all (default: all four).
    #[arg(long, value_delimiter = ',')]
    config: Vec<String>,
    /// Seeds: a range `A-B` (inclusive) or a list `1,5,9`.
    #[arg(long, default_value = "0-49")]
    seeds: String,
    /// Write the numbers as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write SVG plots (tracking rate, IK failure rate, collisions, one trace) into this folder.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Worker threads, one test each (default: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Both cameras' resolution, keeping their fields of view.
    #[arg(long, default_value = "640x480")]
    resolution: String,
    /// A scenario file instead of the shipped scenarios/paper.toml.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// What drives the arm: the planner's control step, or a baseline (hold, scripted).
    #[arg(long, default_value = "planner")]
    controller: String,
    /// Depth codec of the simulated frames: raw, rvl, zstd, rvl_zstd.
    #[arg(long, default_value = "rvl")]
    codec: String,
    /// How the wrist camera detects the target: `geometric` (decided from geometry with
    /// pose noise; fast) or `rendered` (the AprilTag detector on a rendered intensity image
    /// of the tagged cube, `[detection.rendered]` of the scenario file; slower).
    #[arg(long, default_value = "geometric")]
    detection: String,
    /// Harder: run scenario 1 with this many obstacles instead of 0, 1 and 2.
    #[arg(long)]
    obstacles: Option<u32>,
    /// Harder: obstacle speed range `MIN-MAX` in m/s (paper: 0.8-1.2).
    #[arg(long)]
    obstacle_speed: Option<String>,
    /// Harder: multiply both cameras' depth noise.
    #[arg(long)]
    depth_noise: Option<f64>,
    /// Harder: target speed in m/s (paper: 0.5).
    #[arg(long)]
    target_speed: Option<f64>,
    /// Harder: probability that a camera's frame is lost in a step.
    #[arg(long)]
    camera_dropout: Option<f64>,
    /// Which score F_reach reads: `position` (V(p), the paper's) or `pose` (V(p, R), the
    /// orientation-aware one).
    #[arg(long, default_value = "position")]
    reach_mode: String,
    /// A reachability map file instead of the cached one (`sightline reachability build`).
    /// Default: the shipped chain's map with the default build parameters, built on first
    /// use (about a minute on 2 cores) and cached under `$SIGHTLINE_REACH_CACHE` or
    /// `~/.cache/sightline/reach`.
    #[arg(long)]
    reach_map: Option<PathBuf>,
    /// The paper's behaviour: hold whenever the IK fails the optimiser's full step (no
    /// back-off along Δ).
    #[arg(long)]
    no_backoff: bool,
    /// With the back-off on: hold when no fraction of Δ is met, instead of sending the
    /// arm to the closest configuration the IK reached (when that lowers U).
    #[arg(long)]
    no_closest: bool,
    /// The pose optimiser reads the distance field predicted this many seconds ahead from
    /// its change over the last 0.2 s (0: the current field, the paper's).
    #[arg(long, default_value_t = 0.0)]
    prediction_horizon: f64,
    /// What d_Λ is where an obstacle cuts the view cone: `lateral` (the sideways
    /// translation that clears the cone) or `field` (the distance field's own value inside
    /// the mapped shell).
    #[arg(long, default_value = "lateral")]
    occlusion_penetration: String,
    /// How joint commands reach the simulated arm: `ramp` (as the robot bridge follows
    /// them: from the measured joints to the commanded ones in one step) or `target`
    /// (the commanded joints as the arm's target at once, velocities fed forward on top).
    #[arg(long, default_value = "ramp")]
    command: String,
    /// Record each test as an MCAP file in this folder (`s1-1_all_seed007.mcap`): its
    /// depth frames, detections, joint states, commands, the planner's status, the world's
    /// ground truth and the channels for people, with what rebuilds the planner
    /// (`sightline replay FILE --lockstep` re-runs it).
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
    /// With --record: keep only the recordings of failed tests (a collision or an IK
    /// failure).
    #[arg(long, requires = "record")]
    record_failures: bool,
    /// With --record: leave the channels for people out (wire channels only).
    #[arg(long, requires = "record")]
    record_no_people: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

fn parse_penetration(text: &str) -> anyhow::Result<Penetration> {
    match text.trim() {
        "lateral" => Ok(Penetration::Lateral),
        "field" => Ok(Penetration::Field),
        other => anyhow::bail!("--occlusion-penetration {other:?}: expected lateral or field"),
    }
}

fn parse_seeds(text: &str) -> anyhow::Result<Vec<u64>> {
    if let Some((a, b)) = text.split_once('-') {
        let a: u64 = a
            .trim()
            .parse()
            .with_context(|| format!("seed range start {a:?}"))?;
        let b: u64 = b
            .trim()
            .parse()
            .with_context(|| format!("seed range end {b:?}"))?;
        if a > b {
            return Err(anyhow!("seed range {text:?} is empty"));
        }
        return Ok((a..=b).collect());
    }
    text.split(',')
        .map(|s| {
            s.trim()
                .parse::<u64>()
                .with_context(|| format!("seed {s:?}"))
        })
        .collect()
}

fn parse_range(text: &str) -> anyhow::Result<Range> {
    let (a, b) = text
        .split_once('-')
        .ok_or_else(|| anyhow!("expected MIN-MAX, got {text:?}"))?;
    Ok(Range::new(a.trim().parse()?, b.trim().parse()?))
}

pub(crate) fn parse_resolution(text: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| anyhow!("expected WxH, got {text:?}"))?;
    let (w, h): (u32, u32) = (w.trim().parse()?, h.trim().parse()?);
    if w < 8 || h < 8 || w > 4096 || h > 4096 {
        return Err(anyhow!("resolution {w}x{h} outside 8x8..4096x4096"));
    }
    Ok((w, h))
}

fn parse_config(text: &str) -> anyhow::Result<UConfiguration> {
    match text.trim() {
        "track_occl" | "baseline" => Ok(UConfiguration::TrackOccl),
        "track_occl_col" | "col" => Ok(UConfiguration::TrackOcclCol),
        "track_occl_reach" | "reach" => Ok(UConfiguration::TrackOcclReach),
        "all" => Ok(UConfiguration::All),
        other => Err(anyhow!(
            "unknown configuration {other:?} (expected track_occl, track_occl_col, track_occl_reach or all)"
        )),
    }
}

fn parse_reach_mode(text: &str) -> anyhow::Result<ReachMode> {
    match text.trim() {
        "position" | "p" => Ok(ReachMode::Position),
        "pose" | "p_r" => Ok(ReachMode::Pose),
        other => Err(anyhow!(
            "unknown reach mode {other:?} (expected position or pose)"
        )),
    }
}

fn parse_command_mode(text: &str) -> anyhow::Result<CommandMode> {
    match text.trim() {
        "ramp" => Ok(CommandMode::Ramp),
        "target" => Ok(CommandMode::Target),
        other => Err(anyhow!(
            "unknown command mode {other:?} (expected ramp or target)"
        )),
    }
}

/// The URDF text the scenario's robot was loaded from (part of the map's chain identity).
pub(crate) fn urdf_text(scenario: &ScenarioFile) -> anyhow::Result<String> {
    if scenario.robot.urdf == iiwa14::URDF_PATH {
        return Ok(iiwa14::URDF.to_owned());
    }
    std::fs::read_to_string(&scenario.robot.urdf)
        .with_context(|| format!("reading {}", scenario.robot.urdf))
}

/// The reachability map of the scenario's arm (built and cached on first use), placed where
/// the scenario stands the arm: what F_reach reads in the evaluation and in `render`.
pub(crate) fn scenario_reach(
    scenario: &ScenarioFile,
    reach_map: Option<&Path>,
    quiet: bool,
    query: ReachQueryConfig,
) -> Result<ReachProvider, CliError> {
    let model = load_robot(scenario, Path::new(".")).map_err(CliError::usage)?;
    let text = urdf_text(scenario).map_err(CliError::usage)?;
    let progress = if quiet {
        Progress::Hidden
    } else {
        Progress::Bars
    };
    let map = load_reach_map(&model, &text, reach_map, progress)
        .context("the reachability map")
        .map_err(CliError::failure)?;
    Ok(reach_provider(map, *model.world_from_base(), query))
}

/// The planner factory: the configuration's switches, and a reachability map when a
/// configuration with F_reach is in the plan.
fn planner_factory(
    args: &Args,
    scenario: &ScenarioFile,
    configurations: &[UConfiguration],
    settings: &mut MethodSettings,
) -> Result<PlannerFactory, CliError> {
    let reach_mode = parse_reach_mode(&args.reach_mode).map_err(CliError::usage)?;
    let needs_reach = configurations
        .iter()
        .any(|c| matches!(c, UConfiguration::TrackOcclReach | UConfiguration::All));
    let reach = if needs_reach {
        settings.reach_mode = Some(
            match reach_mode {
                ReachMode::Position => "position",
                ReachMode::Pose => "pose",
            }
            .to_owned(),
        );
        Some(scenario_reach(
            scenario,
            args.reach_map.as_deref(),
            args.quiet,
            ReachQueryConfig {
                mode: reach_mode,
                kernel_radius_rad: None,
            },
        )?)
    } else {
        None
    };
    let mut factory = PlannerFactory::new(reach);
    factory.command_mode = parse_command_mode(&args.command).map_err(CliError::usage)?;
    if args.no_backoff {
        factory.config.backoff = BackoffConfig::paper();
    }
    if args.no_closest {
        factory.config.backoff.closest = false;
    }
    settings.closest = factory.config.backoff.enabled && factory.config.backoff.closest;
    factory.config.prediction_horizon_s = args.prediction_horizon;
    settings.prediction_horizon_s = args.prediction_horizon;
    settings.backoff_fractions = factory
        .config
        .backoff
        .enabled
        .then(|| factory.config.backoff.fractions.clone());
    settings.command_mode = Some(args.command.trim().to_owned());
    factory.config.optimizer.occlusion.penetration =
        parse_penetration(&args.occlusion_penetration).map_err(CliError::usage)?;
    settings.occlusion_penetration = Some(args.occlusion_penetration.trim().to_owned());
    Ok(factory)
}

/// The controller factory, and what a recording needs to rebuild it (the planner's).
fn factory(
    args: &Args,
    scenario: &ScenarioFile,
    configurations: &[UConfiguration],
    settings: &mut MethodSettings,
) -> Result<(Box<dyn ControllerFactory>, Option<PlannerSetup>), CliError> {
    match args.controller.as_str() {
        "hold" => Ok((Box::new(HoldStillFactory), None)),
        "scripted" => Ok((Box::new(ScriptedSweepFactory::default()), None)),
        "planner" => {
            let factory = planner_factory(args, scenario, configurations, settings)?;
            let needs_reach = configurations
                .iter()
                .any(|c| matches!(c, UConfiguration::TrackOcclReach | UConfiguration::All));
            let setup = PlannerSetup {
                config: factory.config.clone(),
                command_mode: factory.command_mode,
                reach_mode: needs_reach
                    .then(|| parse_reach_mode(&args.reach_mode))
                    .transpose()
                    .map_err(CliError::usage)?,
                reach_map: args.reach_map.clone(),
            };
            Ok((Box::new(factory), Some(setup)))
        }
        other => Err(CliError::usage(anyhow!(
            "unknown controller {other:?} (expected planner, hold or scripted)"
        ))),
    }
}

pub fn run(args: Args) -> Result<(), CliError> {
    let scenario = match &args.scenario {
        Some(path) => ScenarioFile::load(path).map_err(CliError::usage)?,
        None => ScenarioFile::paper(),
    };
    let (width, height) = parse_resolution(&args.resolution).map_err(CliError::usage)?;
    let overrides = Overrides {
        obstacle_speed_m_per_s: args
            .obstacle_speed
            .as_deref()
            .map(parse_range)
            .transpose()
            .map_err(CliError::usage)?,
        target_speed_m_per_s: args.target_speed,
        depth_noise_scale: args.depth_noise,
        camera_dropout: args.camera_dropout,
    };
    let scenario = scenario
        .with_overrides(&overrides)
        .and_then(|s| s.with_resolution(width, height))
        .map_err(CliError::usage)?;
    let mut cases: Vec<Case> = if args.case.is_empty() {
        Case::PAPER.to_vec()
    } else {
        args.case
            .iter()
            .map(|c| Case::parse(c))
            .collect::<Result<_, _>>()
            .map_err(CliError::usage)?
    };
    if let Some(n) = args.obstacles {
        // Scenario 1 runs with the given count instead of the paper's.
        cases.retain(|c| !matches!(c, Case::Scenario1 { .. }));
        cases.insert(0, Case::Scenario1 { obstacles: n });
    }
    let configurations: Vec<UConfiguration> = if args.config.is_empty() {
        UConfiguration::ALL.to_vec()
    } else {
        args.config
            .iter()
            .map(|c| parse_config(c))
            .collect::<Result<_, _>>()
            .map_err(CliError::usage)?
    };
    let seeds = parse_seeds(&args.seeds).map_err(CliError::usage)?;
    let codec: DepthCodec = args.codec.parse().map_err(CliError::usage)?;
    let detection: DetectionMode = args
        .detection
        .parse()
        .map_err(|e: String| CliError::usage(anyhow!(e)))?;
    let mut method = MethodSettings {
        initial_joints_rad: scenario.robot.initial_joints_rad.clone(),
        ..MethodSettings::default()
    };
    let (factory, planner_setup) = factory(&args, &scenario, &configurations, &mut method)?;
    let mut plan = EvalPlan {
        cases,
        configurations,
        seeds,
        ..EvalPlan::paper(scenario)
    };
    plan.sim_options.codec = codec;
    plan.sim_options.detection = detection;
    plan.sim_options.camera_dropout = args.camera_dropout.unwrap_or(0.0);
    let recordings = match &args.record {
        Some(dir) => {
            let setup = RecordingSetup {
                scenario_source: args.scenario.as_ref().map_or_else(
                    || "scenarios/paper.toml (shipped)".to_owned(),
                    |p| p.display().to_string(),
                ),
                scenario: plan.scenario.clone(),
                sim_options: plan.sim_options.clone(),
                controller: factory.name().to_owned(),
                planner: planner_setup,
            };
            let recordings = EvalRecordings::new(dir, args.record_failures, setup)
                .with_context(|| format!("recording into {}", dir.display()))
                .map_err(CliError::usage)?;
            Some(if args.record_no_people {
                recordings.without_people_channels()
            } else {
                recordings
            })
        }
        None => None,
    };
    let run = run_plan_observed(
        &plan,
        factory.as_ref(),
        RunOptions {
            threads: args.threads,
            progress: !args.quiet,
        },
        recordings.as_ref().map(|r| r as &dyn ObserverFactory),
    )
    .map_err(CliError::failure)?;
    if let (Some(recordings), Some(dir)) = (&recordings, &args.record) {
        let recorded = recordings.recorded();
        let kept: Vec<_> = recorded.iter().filter(|t| t.kept).collect();
        let bytes: u64 = kept.iter().map(|t| t.summary.file_bytes).sum();
        println!(
            "Recorded {} of {} tests into {} ({} bytes{})",
            kept.len(),
            recorded.len(),
            dir.display(),
            bytes,
            if args.record_failures {
                ", failed tests only"
            } else {
                ""
            }
        );
        for t in &kept {
            println!(
                "  {}{}",
                t.path.display(),
                if t.failed { " (failed)" } else { "" }
            );
        }
    }
    let mut summary = summarize(&run, factory.name(), [width, height], &plan.seeds);
    summary.method = method;
    summary.detection = detection;
    println!("Detection: {detection}");
    print!("{}", format_tables(&summary));
    print!("{}", format_diagnostics(&summary));
    print!("{}", format_detection(&summary));
    print!("{}", format_stages(&summary));
    if let Some(path) = &args.json {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))
                .map_err(CliError::failure)?;
        }
        let text = serde_json::to_string_pretty(&summary).map_err(CliError::failure)?;
        std::fs::write(path, text)
            .with_context(|| format!("writing {}", path.display()))
            .map_err(CliError::failure)?;
    }
    if let Some(dir) = &args.report {
        let files = write_report(dir, &summary, &run, plan.scenario.duration_s())
            .map_err(CliError::failure)?;
        for f in files {
            println!("wrote {}", f.display());
        }
    }
    Ok(())
}
