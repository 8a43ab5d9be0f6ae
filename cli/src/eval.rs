//! `sightline eval`: the paper's lock-step evaluation (Tables I and II), a thin shell over
//! `sightline-eval`.

use std::path::PathBuf;

use anyhow::{Context, anyhow};
use sightline_eval::{
    ControllerFactory, EvalPlan, HoldStillFactory, PlannerFactory, RunOptions,
    ScriptedSweepFactory, format_stages, format_tables, run_plan, summarize, write_report,
};
use sightline_perception::DepthCodec;
use sightline_planner::config::UConfiguration;
use sightline_sim::scenario::{Overrides, Range};
use sightline_sim::{Case, ScenarioFile};

use crate::exit::CliError;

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
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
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

fn parse_resolution(text: &str) -> anyhow::Result<(u32, u32)> {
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

fn factory(name: &str) -> Result<Box<dyn ControllerFactory>, CliError> {
    match name {
        "hold" => Ok(Box::new(HoldStillFactory)),
        "scripted" => Ok(Box::new(ScriptedSweepFactory::default())),
        // No reachability map is wired in yet: F_reach configurations report that clearly.
        "planner" => Ok(Box::new(PlannerFactory::new(None))),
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
    let factory = factory(&args.controller)?;
    if args.controller == "planner"
        && configurations
            .iter()
            .any(|c| matches!(c, UConfiguration::TrackOcclReach | UConfiguration::All))
    {
        return Err(CliError::usage(anyhow!(
            "F_reach needs a reachability map, which `sightline eval` does not load yet; \
             run --config track_occl,track_occl_col"
        )));
    }
    let mut plan = EvalPlan {
        cases,
        configurations,
        seeds,
        ..EvalPlan::paper(scenario)
    };
    plan.sim_options.codec = codec;
    plan.sim_options.camera_dropout = args.camera_dropout.unwrap_or(0.0);
    let run = run_plan(
        &plan,
        factory.as_ref(),
        RunOptions {
            threads: args.threads,
            progress: !args.quiet,
        },
    )
    .map_err(CliError::failure)?;
    let summary = summarize(&run, factory.name(), [width, height], &plan.seeds);
    print!("{}", format_tables(&summary));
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
