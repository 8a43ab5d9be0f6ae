//! Builds the shipped iiwa's map with the default configuration (overridable with
//! `key=value` arguments, e.g. `resolution_m=0.1`), prints the build report, then the
//! comparison with a plain random-restart IK on a sample of cells and the independent
//! check; `out=PATH` also saves the map.
//! `cargo run --release -p sightline-reach --example iiwa_map -- [key=value ...]`

use sightline_reach::check::{compare_with_restart_ik, independent_check};
use sightline_reach::{BuildConfig, ChainId, Progress, build};
use sightline_robot::iiwa14;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut config = BuildConfig::default();
    let mut compare_cells = 100;
    let mut check_poses = 4000;
    let mut attempts = 50;
    let mut out = None;
    for arg in std::env::args().skip(1) {
        let Some((key, value)) = arg.split_once('=') else {
            return Err(format!("expected key=value, got {arg}").into());
        };
        match key {
            "resolution_m" => config.resolution_m = value.parse()?,
            "orientations" => config.orientations = value.parse()?,
            "forward_samples_per_bin" => config.forward_samples_per_bin = value.parse()?,
            "propagation_passes" => config.propagation_passes = value.parse()?,
            "seeds_per_pass" => config.seeds_per_pass = value.parse()?,
            "random_restarts" => config.random_restarts = value.parse()?,
            "max_iterations_per_solve" => config.max_iterations_per_solve = value.parse()?,
            "stall_iterations" => config.stall_iterations = value.parse()?,
            "compare_cells" => compare_cells = value.parse()?,
            "check_poses" => check_poses = value.parse()?,
            "attempts" => attempts = value.parse()?,
            "out" => out = Some(std::path::PathBuf::from(value)),
            _ => return Err(format!("unknown key {key}").into()),
        }
    }
    let model = iiwa14::model()?;
    let chain = ChainId::iiwa14(&model);
    let (map, report) = build(&model, chain, &config, Progress::Bars)?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    if let Some(path) = out {
        map.save(&path)?;
    }
    if compare_cells > 0 {
        let c = compare_with_restart_ik(&map, &model, &config, compare_cells, attempts, 7)?;
        println!("{}", serde_json::to_string_pretty(&c)?);
    }
    if check_poses > 0 {
        let c = independent_check(&map, &model, &config, check_poses, attempts, 11)?;
        println!("{}", serde_json::to_string_pretty(&c)?);
    }
    Ok(())
}
