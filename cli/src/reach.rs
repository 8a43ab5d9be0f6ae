//! `sightline reachability`: build, inspect, query, render and check reachability maps.
//!
//! A thin shell over `sightline-reach`. Maps are in the chain's base frame: `--point` and
//! `--orientation` are the tip's (e.g. `camera_optical_frame`'s) position and orientation
//! in the base link's frame, and `show --z` is a height in that frame.
//!
//! The map the evaluation and the planner service use is the shipped iiwa's with the
//! default build configuration, cached by chain and configuration hash (see
//! `sightline_reach::cache`); `build --cache` makes it ahead of time:
//!
//! ```text
//! sightline reachability build --urdf robots/iiwa14/iiwa14.urdf \
//!     --base-link iiwa_link_0 --tip-link camera_optical_frame --cache
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, anyhow};
use clap::Subcommand;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use serde::Serialize;
use sightline_reach::check::{compare_with_restart_ik, independent_check};
use sightline_reach::render::{LayerScore, write_layer_png};
use sightline_reach::{
    BuildConfig, ChainId, PlacedMap, Progress, ReachError, ReachMode, ReachQueryConfig,
    ReachabilityMap, cache,
};
use sightline_robot::{CollisionRequirement, RobotModel};

use crate::exit::CliError;
use crate::model_args::ModelArgs;

/// `sightline reachability ...`
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: ReachCommand,
}

#[derive(Debug, Subcommand)]
pub enum ReachCommand {
    /// Build a map: which tip poses IK reaches, per cell and orientation.
    Build(BuildArgs),
    /// Print a map's header: robot, chain, grid, orientation set, scores.
    Info(InfoArgs),
    /// V(p) (and V(p, R) with --orientation) at a base-frame tip pose.
    Query(QueryArgs),
    /// Render one layer of V(p) (or V(p, R)) as a PNG heat map.
    Show(ShowArgs),
    /// Check a map against a plain random-restart IK it did not see.
    Check(CheckArgs),
}

#[derive(Debug, clap::Args)]
pub struct BuildArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Cell side, metres.
    #[arg(long, default_value_t = 0.05)]
    pub resolution: f64,
    /// Orientations per cell (super-Fibonacci set), at least 50.
    #[arg(long, default_value_t = 64)]
    pub orientations: usize,
    /// Half the side of the cube of cells around the shoulder, metres.
    #[arg(long, default_value_t = 1.2)]
    pub half_extent: f64,
    /// A TOML file of build parameters (`sightline_reach::BuildConfig`); the flags above
    /// override its resolution, orientations and half extent when given.
    #[arg(long, value_name = "FILE")]
    pub build_config: Option<PathBuf>,
    /// Where to write the map.
    #[arg(
        long,
        value_name = "MAP",
        required_unless_present = "cache",
        conflicts_with = "cache"
    )]
    pub out: Option<PathBuf>,
    /// Write the map into the cache the planner and the evaluation read
    /// (`$SIGHTLINE_REACH_CACHE`, else `$XDG_CACHE_HOME/sightline/reach`, else
    /// `~/.cache/sightline/reach`), under its chain and configuration hashes.
    #[arg(long)]
    pub cache: bool,
    /// Print the build report as JSON.
    #[arg(long)]
    pub json: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    pub map: PathBuf,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
pub struct QueryArgs {
    pub map: PathBuf,
    /// The tip's position in the base frame, metres.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub point: String,
    /// The tip's orientation in the base frame, a quaternion (normalised here).
    #[arg(long, value_name = "QX,QY,QZ,QW", allow_hyphen_values = true)]
    pub orientation: Option<String>,
    /// Support radius of the orientation kernel of V(p, R), radians (default: 1.25 × the
    /// orientation set's covering radius).
    #[arg(long)]
    pub kernel_radius: Option<f64>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    pub map: PathBuf,
    /// The layer's height in the base frame, metres.
    #[arg(long, allow_hyphen_values = true)]
    pub z: f64,
    #[arg(long, value_name = "OUT.png")]
    pub png: PathBuf,
    /// Show V(p, R) for this base-frame tip orientation instead of V(p).
    #[arg(long, value_name = "QX,QY,QZ,QW", allow_hyphen_values = true)]
    pub orientation: Option<String>,
}

#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    pub map: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Random poses for the independent check.
    #[arg(long, default_value_t = 4000)]
    pub poses: usize,
    /// Random in-reach cells compared, every orientation, with the plain IK.
    #[arg(long, default_value_t = 100)]
    pub cells: usize,
    /// Random restarts of the plain IK per pose.
    #[arg(long, default_value_t = 50)]
    pub attempts: usize,
    /// The build parameters the map was made with (tolerances); default: the defaults.
    #[arg(long, value_name = "FILE")]
    pub build_config: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<(), CliError> {
    match args.command {
        ReachCommand::Build(a) => build(a),
        ReachCommand::Info(a) => info(a),
        ReachCommand::Query(a) => query(a),
        ReachCommand::Show(a) => show(a),
        ReachCommand::Check(a) => check(a),
    }
}

/// Bad input (a file that is not a usable map) exits 2; an I/O failure writing exits 1.
fn map_error(e: ReachError) -> CliError {
    match e.root() {
        ReachError::Io { .. } | ReachError::Png(_) => CliError::failure(e),
        ReachError::Ik(_) | ReachError::Robot(_) => CliError::failure(e),
        _ => CliError::usage(e),
    }
}

fn load_map(path: &Path) -> Result<ReachabilityMap, CliError> {
    ReachabilityMap::load(path, None).map_err(|e| match e {
        ReachError::Io { .. } => CliError::usage(e),
        e => map_error(e),
    })
}

fn load_model(model: &ModelArgs) -> Result<(RobotModel, ChainId), CliError> {
    let text = std::fs::read_to_string(&model.urdf)
        .with_context(|| format!("reading {}", model.urdf.display()))
        .map_err(CliError::usage)?;
    let loaded = model.load(CollisionRequirement::Required)?;
    let chain = ChainId::new(&text, &loaded);
    Ok((loaded, chain))
}

fn build_config(path: Option<&Path>) -> Result<BuildConfig, CliError> {
    let Some(path) = path else {
        return Ok(BuildConfig::default());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading {}", path.display()))
        .map_err(CliError::usage)?;
    toml::from_str(&text)
        .with_context(|| format!("parsing {}", path.display()))
        .map_err(CliError::usage)
}

fn parse_numbers<const N: usize>(text: &str, what: &str) -> Result<[f64; N], CliError> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| CliError::usage(anyhow!("{what} `{text}`: {e}")))?;
    let array: [f64; N] = values.try_into().map_err(|_| {
        CliError::usage(anyhow!(
            "{what} `{text}`: expected {N} comma-separated numbers"
        ))
    })?;
    if !array.iter().all(|v| v.is_finite()) {
        return Err(CliError::usage(anyhow!("{what} `{text}` is not finite")));
    }
    Ok(array)
}

fn parse_orientation(text: &str) -> Result<UnitQuaternion<f64>, CliError> {
    let [x, y, z, w] = parse_numbers::<4>(text, "orientation")?;
    let q = Quaternion::new(w, x, y, z);
    if q.norm() < 1e-9 {
        return Err(CliError::usage(anyhow!(
            "orientation `{text}` is the zero quaternion"
        )));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

fn build(a: BuildArgs) -> Result<(), CliError> {
    let (model, chain) = load_model(&a.model)?;
    let mut config = build_config(a.build_config.as_deref())?;
    config.resolution_m = a.resolution;
    config.orientations = a.orientations;
    config.half_extent_m = a.half_extent;
    config.validate().map_err(CliError::usage)?;
    let out = match (&a.out, a.cache) {
        (Some(out), _) => out.clone(),
        (None, _) => cache::cached_path(None, &chain, &config),
    };
    let progress = if a.quiet {
        Progress::Hidden
    } else {
        Progress::Bars
    };
    let (map, report) =
        sightline_reach::build(&model, chain, &config, progress).map_err(map_error)?;
    map.save(&out).map_err(map_error)?;
    if a.json {
        let json = serde_json::json!({ "map": out, "report": report });
        println!("{json}");
    } else {
        println!("map: {}", out.display());
        println!(
            "cells: {} ({} within reach), orientations: {}, reachable poses: {} of {} ({:.1}%)",
            report.cells,
            report.cells_in_reach,
            config.orientations,
            report.reachable_bins,
            report.bins,
            100.0 * report.reachable_bins as f64 / report.bins.max(1) as f64
        );
        println!(
            "time: {:.1} s on {} threads{} (sampling {:.1} s, IK from samples {:.1} s, propagation {:.1} s, restarts {:.1} s), {} IK solves, {} iterations",
            report.total_s,
            report.threads,
            report
                .cpu_s
                .map(|c| format!(", {c:.1} s of CPU"))
                .unwrap_or_default(),
            report.sampling_s,
            report.seeding_s,
            report.propagation_s,
            report.restarts_s,
            report.ik_solves,
            report.ik_iterations
        );
    }
    Ok(())
}

#[derive(Serialize)]
struct Info<'a> {
    robot: &'a str,
    base_link: &'a str,
    tip_link: &'a str,
    chain_hash: String,
    build_hash: String,
    resolution_m: f64,
    min_corner_in_base: [f64; 3],
    max_corner_in_base: [f64; 3],
    dims: [usize; 3],
    orientations: usize,
    covering_radius_rad: f64,
    cells_with_any_reachable: usize,
    mean_score_of_those: f64,
    max_score: f64,
}

fn info(a: InfoArgs) -> Result<(), CliError> {
    let map = load_map(&a.map)?;
    let grid = map.grid();
    let scores: Vec<f64> = (0..grid.num_cells()).map(|c| map.cell_score(c)).collect();
    let live: Vec<f64> = scores.iter().copied().filter(|s| *s > 0.0).collect();
    let chain = map.chain();
    let info = Info {
        robot: &chain.robot_name,
        base_link: &chain.base_link,
        tip_link: &chain.tip_link,
        chain_hash: format!("{:016x}", chain.hash),
        build_hash: format!("{:016x}", map.build_hash()),
        resolution_m: grid.resolution_m,
        min_corner_in_base: grid.min_corner_in_base.coords.into(),
        max_corner_in_base: grid.max_corner_in_base().coords.into(),
        dims: grid.dims,
        orientations: map.orientations().len(),
        covering_radius_rad: map.orientations().covering_radius_rad,
        cells_with_any_reachable: live.len(),
        mean_score_of_those: live.iter().sum::<f64>() / live.len().max(1) as f64,
        max_score: scores.iter().copied().fold(0.0, f64::max),
    };
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&info).map_err(CliError::failure)?
        );
    } else {
        println!(
            "robot: {} ({} → {}), chain hash {}",
            info.robot, info.base_link, info.tip_link, info.chain_hash
        );
        println!("build hash: {}", info.build_hash);
        let [x0, y0, z0] = info.min_corner_in_base;
        let [x1, y1, z1] = info.max_corner_in_base;
        println!(
            "grid: {}×{}×{} cells of {} m, x {x0:.3}..{x1:.3}, y {y0:.3}..{y1:.3}, z {z0:.3}..{z1:.3} m (base frame)",
            info.dims[0], info.dims[1], info.dims[2], info.resolution_m
        );
        println!(
            "orientations: {} (super-Fibonacci, covering radius {:.3} rad)",
            info.orientations, info.covering_radius_rad
        );
        println!(
            "cells with a reachable orientation: {}, their mean V {:.3}, largest V {:.3}",
            info.cells_with_any_reachable, info.mean_score_of_those, info.max_score
        );
    }
    Ok(())
}

#[derive(Serialize)]
struct QueryOutput {
    point: [f64; 3],
    v: f64,
    v_gradient: [f64; 3],
    cell: Option<usize>,
    cell_v: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pose: Option<PoseOutput>,
}

#[derive(Serialize)]
struct PoseOutput {
    orientation_xyzw: [f64; 4],
    v: f64,
    v_gradient_position: [f64; 3],
    v_gradient_rotation: [f64; 3],
    kernel_radius_rad: f64,
    nearest_orientation: usize,
    nearest_angle_rad: f64,
    nearest_reachable: Option<bool>,
}

fn query(a: QueryArgs) -> Result<(), CliError> {
    let map = Arc::new(load_map(&a.map)?);
    let [x, y, z] = parse_numbers::<3>(&a.point, "point")?;
    let p = Point3::new(x, y, z);
    let orientation = a
        .orientation
        .as_deref()
        .map(parse_orientation)
        .transpose()?;
    let g = map.value_and_gradient(&p);
    let cell = map.grid().cell_of(&p);
    let mut out = QueryOutput {
        point: [x, y, z],
        v: g.value,
        v_gradient: g.position.into(),
        cell,
        cell_v: cell.map(|c| map.cell_score(c)),
        pose: None,
    };
    if let Some(r) = orientation {
        if let Some(k) = a.kernel_radius
            && !(k.is_finite() && k > 0.0)
        {
            return Err(CliError::usage(anyhow!(
                "--kernel-radius {k} is not a positive number"
            )));
        }
        let placed = PlacedMap::new(
            map.clone(),
            Isometry3::identity(),
            &ReachQueryConfig {
                mode: ReachMode::Pose,
                kernel_radius_rad: a.kernel_radius,
            },
        );
        let pose = Isometry3::from_parts(Translation3::new(x, y, z), r);
        let gp = placed.score_and_gradient(&pose);
        let (k, angle) = map.orientations().nearest(&r);
        let c = r.coords;
        out.pose = Some(PoseOutput {
            orientation_xyzw: [c.x, c.y, c.z, c.w],
            v: gp.value,
            v_gradient_position: gp.position.into(),
            v_gradient_rotation: gp.rotation.into(),
            kernel_radius_rad: placed.kernel().radius_rad(),
            nearest_orientation: k,
            nearest_angle_rad: angle,
            nearest_reachable: cell.map(|c| map.reachable(c, k)),
        });
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&out).map_err(CliError::failure)?
        );
        return Ok(());
    }
    let [gx, gy, gz] = out.v_gradient;
    println!(
        "V(p) = {:.4}   ∇ = ({gx:.4}, {gy:.4}, {gz:.4}) per m",
        out.v
    );
    match (out.cell, out.cell_v) {
        (Some(c), Some(v)) => println!("cell {c}: {v:.4} of the orientations reachable"),
        _ => println!("outside the map's grid (V = 0)"),
    }
    if let Some(p) = out.pose {
        println!(
            "V(p, R) = {:.4}   ∇p = ({:.4}, {:.4}, {:.4}) per m   ∇R = ({:.4}, {:.4}, {:.4}) per rad (kernel {:.3} rad)",
            p.v,
            p.v_gradient_position[0],
            p.v_gradient_position[1],
            p.v_gradient_position[2],
            p.v_gradient_rotation[0],
            p.v_gradient_rotation[1],
            p.v_gradient_rotation[2],
            p.kernel_radius_rad
        );
        let reach = match p.nearest_reachable {
            Some(true) => "reachable",
            Some(false) => "not reachable",
            None => "outside the grid",
        };
        println!(
            "nearest orientation of the set: {} ({:.3} rad away), {reach} in this cell",
            p.nearest_orientation, p.nearest_angle_rad
        );
    }
    Ok(())
}

fn show(a: ShowArgs) -> Result<(), CliError> {
    let map = load_map(&a.map)?;
    if !a.z.is_finite() {
        return Err(CliError::usage(anyhow!("--z {} is not finite", a.z)));
    }
    let score = match a.orientation.as_deref() {
        Some(text) => LayerScore::Pose(parse_orientation(text)?),
        None => LayerScore::Position,
    };
    let summary = write_layer_png(&map, a.z, score, &a.png).map_err(map_error)?;
    println!(
        "{}: {}×{} px, layer z = {:.3} m, V from {:.3} to {:.3}, mean {:.3}",
        a.png.display(),
        summary.width_px,
        summary.height_px,
        summary.z_m,
        summary.min,
        summary.max,
        summary.mean
    );
    Ok(())
}

fn check(a: CheckArgs) -> Result<(), CliError> {
    let map = load_map(&a.map)?;
    let (model, chain) = load_model(&a.model)?;
    map.check_chain(&chain).map_err(map_error)?;
    let config = build_config(a.build_config.as_deref())?;
    if config.hash() != map.build_hash() {
        eprintln!(
            "warning: the map was built with other parameters than these (build hash {:016x}, these {:016x}); the tolerances may differ",
            map.build_hash(),
            config.hash()
        );
    }
    let independent =
        independent_check(&map, &model, &config, a.poses, a.attempts, a.seed).map_err(map_error)?;
    let comparison = compare_with_restart_ik(&map, &model, &config, a.cells, a.attempts, a.seed)
        .map_err(map_error)?;
    if a.json {
        let json = serde_json::json!({ "independent": independent, "comparison": comparison });
        println!("{json}");
        return Ok(());
    }
    let rate = |r: &sightline_reach::check::Rate| {
        format!("{:.3} ({}/{})", r.rate(), r.successes, r.trials)
    };
    println!(
        "independent check: {} random poses, plain IK with {} restarts",
        independent.poses, a.attempts
    );
    println!(
        "  by V(p):    success where V >= 0.8: {}   where V <= 0.2: {}   (V <= 0.2 within reach: {})",
        rate(&independent.position_high),
        rate(&independent.position_low),
        rate(&independent.position_low_in_reach)
    );
    println!(
        "  by V(p, R): success where V >= 0.8: {}   where V <= 0.2: {}   (V <= 0.2 within reach: {})",
        rate(&independent.pose_high),
        rate(&independent.pose_low),
        rate(&independent.pose_low_in_reach)
    );
    let c = &comparison;
    println!(
        "against a plain IK on {} cells × every orientation ({} poses): both {}, neither {}, map only {}, plain IK only {}",
        c.cells, c.problems, c.both, c.neither, c.map_only, c.plain_only
    );
    println!(
        "  mean |ΔV| per cell {:.4} (largest {:.4}); mean V {:.4} (map) vs {:.4} (plain IK); plain IK {:.0} iterations, {:.2} ms per pose",
        c.mean_abs_score_difference,
        c.max_abs_score_difference,
        c.mean_map_score,
        c.mean_plain_score,
        c.plain_iterations_per_problem,
        c.plain_s_per_problem * 1e3
    );
    Ok(())
}
