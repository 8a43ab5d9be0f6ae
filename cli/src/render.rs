//! `sightline render`: a colour picture of one moment of a lock-step test.
//!
//! Runs the test exactly as `sightline eval` runs it (the same scenario, simulator options
//! and controller: the planner with the configuration of U asked for, or the arm held
//! still) up to the step asked for, then draws the world at that moment with
//! `sightline_sim::colour`: floor, pedestal, people, the tagged target, the arm's collision
//! capsules and the wrist camera's view cone to the target, from a third-person overview,
//! the external camera or the wrist camera. Written as a PNG.

use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use nalgebra::Point3;
use sightline_eval::{ControllerFactory, HoldStillFactory, PlannerFactory, TestSpec};
use sightline_planner::config::UConfiguration;
use sightline_reach::ReachQueryConfig;
use sightline_sim::colour::{
    ColourOptions, ColourRenderer, ColourScene, OVERVIEW_HFOV_DEG, ViewCone, overview_pose,
    square_pixel_intrinsics,
};
use sightline_sim::scenario::MountSpec;
use sightline_sim::{Case, DetectionMode, ScenarioFile, SimOptions, Simulation};

use crate::exit::CliError;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A scenario file instead of the shipped scenarios/paper.toml.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// The case: s1-0, s1-1, s1-2 (scenario 1 with 0, 1, 2 people), s2-stop, s2-move.
    #[arg(long, default_value = "s1-2")]
    case: String,
    /// The test's seed (the world's random motions), as `sightline eval --seeds`.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The moment: after this many control steps (0 = the start). A test that ends
    /// earlier (a collision) is drawn at its end.
    #[arg(long, default_value_t = 0)]
    step: u32,
    /// The picture's size, WxH.
    #[arg(long, default_value = "960x540")]
    size: String,
    /// The viewpoint: `overview` (third person: the arm, the people and the target),
    /// `external` (the external depth camera's pose and horizontal field of view) or
    /// `wrist` (the wrist camera's).
    #[arg(long, default_value = "overview")]
    from: String,
    /// With `--from overview`: the picture's eye instead of the default overview's, world
    /// metres `X,Y,Z` (with `--look-at`).
    #[arg(long, requires = "look_at", allow_hyphen_values = true)]
    eye: Option<String>,
    /// With `--eye`: the point the picture looks at, world metres `X,Y,Z`.
    #[arg(long, requires = "eye", allow_hyphen_values = true)]
    look_at: Option<String>,
    /// With `--from overview`: the picture's horizontal field of view, degrees.
    #[arg(long, default_value_t = OVERVIEW_HFOV_DEG)]
    hfov: f64,
    /// What drives the arm up to that moment: `planner` (the control step, as `sightline
    /// eval` runs it) or `still` (the arm held at its start; also `hold`).
    #[arg(long, default_value = "planner")]
    controller: String,
    /// The planner's configuration of U: track_occl, track_occl_col, track_occl_reach or
    /// all (the paper's method).
    #[arg(long, default_value = "all")]
    config: String,
    /// Both simulated depth cameras' resolution (what the planner sees), as `sightline
    /// eval --resolution`.
    #[arg(long, default_value = "640x480")]
    resolution: String,
    /// How the wrist camera detects the target: geometric or rendered, as `sightline eval
    /// --detection`.
    #[arg(long, default_value = "geometric")]
    detection: String,
    /// A reachability map file instead of the cached one (configurations with F_reach).
    #[arg(long)]
    reach_map: Option<PathBuf>,
    /// Rays per pixel side (1 to 4): smoother edges, slower.
    #[arg(long, default_value_t = 2)]
    supersampling: u32,
    /// Draw the target as a plain cube, without its AprilTag faces.
    #[arg(long)]
    no_tags: bool,
    /// Leave out the wrist camera's view cone.
    #[arg(long)]
    no_cone: bool,
    /// The PNG to write.
    #[arg(short = 'o', long)]
    output: PathBuf,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

/// Where the picture is taken from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Viewpoint {
    Overview,
    External,
    Wrist,
}

fn parse_viewpoint(text: &str) -> anyhow::Result<Viewpoint> {
    match text.trim() {
        "overview" => Ok(Viewpoint::Overview),
        "external" => Ok(Viewpoint::External),
        "wrist" => Ok(Viewpoint::Wrist),
        other => Err(anyhow!(
            "--from {other:?}: expected overview, external or wrist"
        )),
    }
}

fn parse_configuration(text: &str) -> anyhow::Result<UConfiguration> {
    serde_json::from_value(serde_json::Value::String(text.trim().to_owned())).map_err(|_| {
        anyhow!("--config {text:?}: expected track_occl, track_occl_col, track_occl_reach or all")
    })
}

/// A world point `X,Y,Z` (metres).
fn parse_point(text: &str) -> anyhow::Result<Point3<f64>> {
    let values = text
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| anyhow!("{v:?} is not a finite number"))
        })
        .collect::<anyhow::Result<Vec<f64>>>()?;
    match values[..] {
        [x, y, z] => Ok(Point3::new(x, y, z)),
        _ => Err(anyhow!("expected X,Y,Z, got {text:?}")),
    }
}

/// The controller `sightline eval` runs by default: the planner with Table III's
/// parameters (the reachability map loaded when the configuration has F_reach).
fn planner_factory(
    args: &Args,
    scenario: &ScenarioFile,
    configuration: UConfiguration,
) -> Result<PlannerFactory, CliError> {
    let needs_reach = matches!(
        configuration,
        UConfiguration::TrackOcclReach | UConfiguration::All
    );
    let reach = needs_reach
        .then(|| {
            crate::eval::scenario_reach(
                scenario,
                args.reach_map.as_deref(),
                args.quiet,
                ReachQueryConfig::default(),
            )
        })
        .transpose()?;
    Ok(PlannerFactory::new(reach))
}

/// Writes an RGB8 image as a PNG.
fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> anyhow::Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .with_context(|| format!("writing {}", path.display()))?;
    writer
        .write_image_data(rgb)
        .with_context(|| format!("writing {}", path.display()))?;
    writer
        .finish()
        .with_context(|| format!("writing {}", path.display()))
}

pub fn run(args: Args) -> Result<(), CliError> {
    let scenario = match &args.scenario {
        Some(path) => ScenarioFile::load(path).map_err(CliError::usage)?,
        None => ScenarioFile::paper(),
    };
    let (width, height) =
        crate::eval::parse_resolution(&args.resolution).map_err(CliError::usage)?;
    let scenario = scenario
        .with_resolution(width, height)
        .map_err(CliError::usage)?;
    let case = Case::parse(&args.case).map_err(CliError::usage)?;
    let (picture_width, picture_height) = crate::eval::parse_resolution(&args.size)
        .with_context(|| format!("--size {:?}", args.size))
        .map_err(CliError::usage)?;
    let viewpoint = parse_viewpoint(&args.from).map_err(CliError::usage)?;
    let configuration = parse_configuration(&args.config).map_err(CliError::usage)?;
    let detection: DetectionMode = args
        .detection
        .parse()
        .map_err(|e: String| CliError::usage(anyhow!(e)))?;
    if args.step > scenario.timing.steps {
        return Err(CliError::usage(anyhow!(
            "--step {} is past the test's last step ({})",
            args.step,
            scenario.timing.steps
        )));
    }
    let options = ColourOptions {
        supersampling: args.supersampling,
        tag_textures: !args.no_tags,
        ..ColourOptions::default()
    };
    // The picture's camera, checked before the test runs.
    let hfov_deg = match viewpoint {
        Viewpoint::Overview => {
            if !(args.hfov.is_finite() && args.hfov > 1.0 && args.hfov < 170.0) {
                return Err(CliError::usage(anyhow!(
                    "--hfov {} outside 1..170 degrees",
                    args.hfov
                )));
            }
            args.hfov
        }
        Viewpoint::External => scenario.external_camera.hfov_deg,
        Viewpoint::Wrist => scenario.wrist_camera.hfov_deg,
    };
    let intrinsics = square_pixel_intrinsics(picture_width, picture_height, hfov_deg);
    let mut renderer = ColourRenderer::new(intrinsics, options).map_err(CliError::usage)?;

    // A viewpoint fixed in the world, checked before the test runs (the wrist camera's is
    // known only at the moment).
    let fixed_pose = match viewpoint {
        Viewpoint::Overview => Some(match (&args.eye, &args.look_at) {
            (Some(eye), Some(at)) => {
                let eye = parse_point(eye).context("--eye").map_err(CliError::usage)?;
                let at = parse_point(at)
                    .context("--look-at")
                    .map_err(CliError::usage)?;
                if (at - eye).norm() < 1e-6 {
                    return Err(CliError::usage(anyhow!(
                        "--eye and --look-at are the same point"
                    )));
                }
                sightline_sim::render::look_at(&eye, &at)
            }
            _ => overview_pose(&scenario),
        }),
        Viewpoint::Wrist => None,
        Viewpoint::External => match &scenario.external_camera.mount {
            MountSpec::World {
                position_m,
                look_at_m,
            } => Some(sightline_sim::render::look_at(
                &Point3::from(*position_m),
                &Point3::from(*look_at_m),
            )),
            MountSpec::RobotLink { link } => {
                return Err(CliError::usage(anyhow!(
                    "--from external: the scenario's external camera rides on link {link:?}, not fixed in the world"
                )));
            }
        },
    };

    let factory: Box<dyn ControllerFactory> = match args.controller.trim() {
        "planner" => Box::new(planner_factory(&args, &scenario, configuration)?),
        "still" | "hold" => Box::new(HoldStillFactory),
        other => {
            return Err(CliError::usage(anyhow!(
                "--controller {other:?}: expected planner or still"
            )));
        }
    };

    // The test, as `sightline eval` runs it (sightline_eval::run_test), to the step.
    let sim_options = SimOptions {
        detection,
        ..SimOptions::default()
    };
    let spec = TestSpec {
        case,
        configuration,
        seed: args.seed,
    };
    let mut sim = Simulation::new(&scenario, case, args.seed, sim_options)
        .context("starting the simulation")
        .map_err(CliError::failure)?;
    let mut controller = factory
        .make(&spec, &sim)
        .context("making the controller")
        .map_err(CliError::failure)?;
    while sim.step() < args.step && !sim.finished() {
        let step = sim.step();
        let observation = sim
            .observe()
            .with_context(|| format!("observing step {step}"))
            .map_err(CliError::failure)?;
        let output = controller.step(observation).map_err(CliError::failure)?;
        sim.apply(&output.command, output.report)
            .context("applying the command")
            .map_err(CliError::failure)?;
    }
    let collided = sim.metrics().collided;
    if sim.step() < args.step {
        eprintln!(
            "render: the test ended at step {} ({}); drawing that moment",
            sim.step(),
            if collided { "a collision" } else { "its end" }
        );
    }

    let mut scene = ColourScene::from_simulation(&sim).map_err(CliError::failure)?;
    let world_from_wrist = sim.world_from_wrist_camera();
    if !args.no_cone && viewpoint != Viewpoint::Wrist {
        scene.view_cone = Some(ViewCone {
            apex: Point3::from(world_from_wrist.translation.vector),
            base_centre: sim.world().target.position_in_world,
            base_radius_m: sightline_planner::PlannerConfig::default()
                .optimizer
                .occlusion
                .cone_base_radius_m,
        });
    }
    let world_from_camera = fixed_pose.unwrap_or(world_from_wrist);
    let image = renderer
        .render(&world_from_camera, &scene)
        .map_err(CliError::failure)?;
    write_png(&args.output, image.width(), image.height(), image.rgb())
        .map_err(CliError::failure)?;
    if !args.quiet {
        println!(
            "wrote {} ({}x{}, {} seed {} step {} at t = {:.2} s, {}, from {}{})",
            args.output.display(),
            image.width(),
            image.height(),
            case,
            args.seed,
            sim.step(),
            sim.world().time_s,
            match args.controller.trim() {
                "planner" => format!("planner, U = {}", configuration.label()),
                _ => "arm held still".to_owned(),
            },
            args.from.trim(),
            if collided { ", after a collision" } else { "" }
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viewpoints_and_configurations_parse() {
        assert_eq!(
            parse_viewpoint("overview").expect("ok"),
            Viewpoint::Overview
        );
        assert_eq!(parse_viewpoint("wrist").expect("ok"), Viewpoint::Wrist);
        assert!(parse_viewpoint("above").is_err());
        assert_eq!(parse_configuration("all").expect("ok"), UConfiguration::All);
        assert_eq!(
            parse_configuration("track_occl_col").expect("ok"),
            UConfiguration::TrackOcclCol
        );
        assert!(parse_configuration("everything").is_err());
        assert_eq!(
            parse_point("-1,2.5, 0").expect("ok"),
            Point3::new(-1.0, 2.5, 0.0)
        );
        assert!(parse_point("1,2").is_err());
        assert!(parse_point("1,2,nan").is_err());
    }
}
