//! One test, step by step: what the planner asked for and what the IK made of it.
//!
//! ```text
//! cargo run --release -p sightline-eval --example step_trace -- \
//!     case=s1-0 config=track_occl seed=0 resolution=320x240 [planner=FILE.toml] \
//!     [command=ramp|target] [backoff=on|off]
//! ```
//!
//! Prints one line per step: detection, the IK's verdict on the full step and after the
//! back-off, the fraction commanded, |Δp| and |Δφ|, the terms, d and θ, the nearest obstacle,
//! then a summary of the outcomes.

use std::collections::BTreeMap;

use sightline_eval::{CommandMode, Controller, PlannerController, TestSpec};
use sightline_planner::config::UConfiguration;
use sightline_planner::step::{Planner, PlannerConfig, StepIkOutcome};
use sightline_sim::{Case, ScenarioFile, SimOptions, Simulation};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args: BTreeMap<String, String> = BTreeMap::new();
    for a in std::env::args().skip(1) {
        let (k, v) = a
            .split_once('=')
            .ok_or(format!("expected key=value, got {a}"))?;
        args.insert(k.to_owned(), v.to_owned());
    }
    let get = |k: &str, d: &str| args.get(k).cloned().unwrap_or_else(|| d.to_owned());
    let case = Case::parse(&get("case", "s1-0"))?;
    let configuration: UConfiguration =
        serde_json::from_str(&format!("\"{}\"", get("config", "track_occl")))?;
    let seed: u64 = get("seed", "0").parse()?;
    let (w, h) = get("resolution", "320x240")
        .split_once('x')
        .map(|(a, b)| (a.parse::<u32>(), b.parse::<u32>()))
        .ok_or("resolution WxH")?;
    let mut scenario = ScenarioFile::paper().with_resolution(w?, h?)?;
    if let Some(path) = args.get("scenario") {
        scenario = ScenarioFile::load(std::path::Path::new(path))?.with_resolution(
            scenario.wrist_camera.width_px,
            scenario.wrist_camera.height_px,
        )?;
    }
    let mut config: PlannerConfig = match args.get("planner") {
        Some(path) => toml::from_str(&std::fs::read_to_string(path)?)?,
        None => PlannerConfig::default(),
    };
    config.optimizer.set_configuration(configuration);
    config.step_s = scenario.timing.step_s;
    match get("backoff", "on").as_str() {
        "off" => config.backoff.enabled = false,
        _ => config.backoff.enabled = true,
    }
    let command_mode = match get("command", "ramp").as_str() {
        "target" => CommandMode::Target,
        _ => CommandMode::Ramp,
    };
    let mut sim = Simulation::new(&scenario, case, seed, SimOptions::default())?;
    let planner = Planner::new(sim.model().clone(), config, None)?;
    let spec = TestSpec {
        case,
        configuration,
        seed,
    };
    let mut controller = PlannerController::new(planner, spec, command_mode);
    let mut outcomes: BTreeMap<String, u32> = BTreeMap::new();
    println!("step det ik_full ik frac |dp| |dphi| track occl col d theta nearest q");
    while !sim.finished() {
        let q: Vec<f64> = sim.joint_positions().to_vec();
        let observation = sim.observe()?;
        let detected = observation.detection.detection.target_found;
        let out = controller.step(observation)?;
        let last = controller.last_output().ok_or("no output")?;
        let name = |o: &StepIkOutcome| match o {
            StepIkOutcome::NotRun => "not_run".to_owned(),
            StepIkOutcome::Ran(r) => serde_json::to_string(r).unwrap_or_default(),
        };
        *outcomes.entry(name(&last.ik)).or_default() += 1;
        let (dp, dphi) = last.delta.map_or((0.0, 0.0), |d| {
            (
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
                (d[3] * d[3] + d[4] * d[4] + d[5] * d[5]).sqrt(),
            )
        });
        let t = last.terms;
        let record = sim.apply(&out.command, out.report)?.clone();
        println!(
            "{:3} {} {:40} {:40} {:4} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {} [{}]",
            record.step,
            u8::from(detected),
            name(&last.ik_full_step),
            name(&last.ik),
            last.step_fraction
                .map_or("-".to_owned(), |f| format!("{f}")),
            dp,
            dphi,
            t.map_or(0.0, |t| t.track),
            t.map_or(0.0, |t| t.occlusion),
            t.map_or(0.0, |t| t.collision),
            record.target_distance_m,
            record.target_angle_rad,
            record
                .nearest_obstacle_m
                .map_or("-".to_owned(), |d| format!("{d:.3}")),
            q.iter()
                .map(|v| format!("{v:.3}"))
                .collect::<Vec<_>>()
                .join(",")
        );
    }
    let m = sim.metrics();
    println!("{outcomes:?}");
    println!(
        "collided {} at {:?}, elapsed {}, ik failure {:.3}, tracking {:.3}",
        m.collided, m.collision_step, m.elapsed_steps, m.ik_failure_rate, m.tracking_rate
    );
    Ok(())
}
