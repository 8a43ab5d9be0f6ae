//! Finds the scenario's start configuration (see `sightline_eval::start`) and prints it
//! beside the scenario file's, with each one's score.
//!
//! ```text
//! cargo run --release -p sightline-eval --example start_configuration [-- seeds=64 kappa=0.1]
//! ```

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use sightline_eval::start::{StartSearch, find_start_configuration, start_score};
use sightline_sim::{ScenarioFile, simulation::load_robot};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut search = StartSearch::default();
    for a in std::env::args().skip(1) {
        match a.split_once('=') {
            Some(("seeds", v)) => search.seeds = v.parse()?,
            Some(("kappa", v)) => search.limit_weight = v.parse()?,
            Some(("seed", v)) => search.seed = v.parse()?,
            _ => return Err(format!("unknown argument {a}").into()),
        }
    }
    let file = ScenarioFile::paper();
    let model = load_robot(&file, std::path::Path::new("."))?;
    // The camera 1 m in front of the target's start, looking at it along +y, image upright
    // (camera x = world +x, y = world −z, z = world +y).
    let target = file.target_start();
    let camera = Point3::new(target.x, target.y - 1.0, target.z);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
        Vector3::x(),
        -Vector3::z(),
        Vector3::y(),
    ]));
    let goal = Isometry3::from_parts(
        Translation3::from(camera.coords),
        UnitQuaternion::from_rotation_matrix(&rotation),
    );
    let found = find_start_configuration(&model, &goal, &search)?.ok_or("no start found")?;
    let fmt = |q: &[f64]| {
        q.iter()
            .map(|v| format!("{v:.6}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!("camera pose: {goal}");
    println!("found:   [{}]", fmt(&found.q));
    println!("  {:?}", found.score);
    let current = &file.robot.initial_joints_rad;
    println!("in file: [{}]", fmt(current));
    println!("  {:?}", start_score(&model, current, &search)?);
    println!("local maxima ({}):", found.local_maxima.len());
    for (q, v) in found.local_maxima.iter().take(12) {
        println!("  {v:8.4}  [{}]", fmt(q));
    }
    Ok(())
}
