//! One test, step by step: what the planner asked for and what the IK made of it.
//!
//! ```text
//! cargo run --release -p sightline-eval --example step_trace -- \
//!     case=s1-0 config=track_occl seed=0 resolution=320x240 [planner=FILE.toml] \
//!     [command=ramp|target] [backoff=on|off] [penetration=lateral|field] [cone=STEP]
//! ```
//!
//! Prints one line per step: detection, the IK's verdict on the full step and after the
//! back-off, the fraction commanded, |Δp| and |Δφ|, the terms, d and θ, the nearest obstacle,
//! then a summary of the outcomes.

use std::collections::BTreeMap;

use sightline_eval::{CommandMode, Controller, PlannerController, TestSpec};
use sightline_planner::config::UConfiguration;
use sightline_planner::{Planner, PlannerConfig, StepIkOutcome};
use sightline_sim::{Case, ScenarioFile, SimOptions, Simulation};

mod common;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = common::args()?;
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
    config.optimizer.occlusion.penetration = match get("penetration", "lateral").as_str() {
        "field" => sightline_planner::config::Penetration::Field,
        _ => sightline_planner::config::Penetration::Lateral,
    };
    match get("backoff", "on").as_str() {
        "off" => config.backoff.enabled = false,
        _ => config.backoff.enabled = true,
    }
    let command_mode = match get("command", "ramp").as_str() {
        "target" => CommandMode::Target,
        _ => CommandMode::Ramp,
    };
    let mut sim = Simulation::new(&scenario, case, seed, SimOptions::default())?;
    // F_reach reads the cached reachability map of the shipped arm (built on first use).
    let mut reach_for_dump = None;
    let reach = if config.optimizer.reach.enabled {
        let provider = common::shipped_reach_provider(sim.model())?;
        reach_for_dump = Some(provider());
        Some(provider())
    } else {
        None
    };
    let planner = Planner::new(sim.model().clone(), config, reach)?;
    let spec = TestSpec {
        case,
        configuration,
        seed,
    };
    let mut controller = PlannerController::new(planner, spec, command_mode);
    let cone_dump: Option<u64> = args.get("cone").map(|v| v.parse()).transpose()?;
    let solve_dump: Option<u64> = args.get("solve").map(|v| v.parse()).transpose()?;
    let mut outcomes: BTreeMap<String, u32> = BTreeMap::new();
    println!("step det ik_full ik frac |dp| |dphi| track occl col reach d theta nearest q");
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
        if let (Some(dump), Some(target)) = (cone_dump, last.target_in_world)
            && dump == last.step
        {
            dump_cone(&controller, &sim, &q, &target)?;
        }
        if let (Some(dump), Some(target)) = (solve_dump, last.target_in_world)
            && dump == last.step
        {
            dump_solve(&controller, &sim, &q, &target, reach_for_dump.as_deref())?;
        }
        let record = sim.apply(&out.command, out.report)?.clone();
        println!(
            "{:3} {} {:40} {:40} {:4} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {} [{}]",
            record.step,
            u8::from(detected),
            name(&last.ik_full_step),
            name(&last.ik),
            last.step_fraction.map_or(
                if last.closest_commanded { "c" } else { "-" }.to_owned(),
                |f| format!("{f}")
            ),
            dp,
            dphi,
            t.map_or(0.0, |t| t.track),
            t.map_or(0.0, |t| t.occlusion),
            t.map_or(0.0, |t| t.collision),
            t.map_or(0.0, |t| t.reach),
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

/// The optimiser's solve at the step's measured joints with the run's full configuration:
/// its status, Δ, U before and after, and each term's value and gradient at Δ = 0
/// (`solve=STEP`).
fn dump_solve(
    controller: &PlannerController,
    sim: &Simulation,
    q: &[f64],
    target: &nalgebra::Point3<f64>,
    reach: Option<&(dyn sightline_planner::ReachabilityScore + Send)>,
) -> Result<(), Box<dyn std::error::Error>> {
    let model = sim.model();
    let mut poses = vec![nalgebra::Isometry3::identity(); model.num_links()];
    model.fk_all_in_world(q, &mut poses)?;
    let pose = poses[model.tip_index()];
    let sdf = controller.planner().sdf();
    let full = controller.planner().config().optimizer.clone();
    let reach = reach.map(|r| r as &dyn sightline_planner::ReachabilityScore);
    let optimizer = sightline_planner::Optimizer::new(full.clone())?;
    let solved = optimizer.solve(&pose, target, sdf, reach)?;
    println!(
        "solve at {:?}: {:?} after {} iterations ({} evaluations), delta {:?}, U {:.3} -> {:.3}",
        pose.translation.vector.as_slice(),
        solved.status,
        solved.iterations,
        solved.evaluations,
        solved.delta.map(|v| (v * 1000.0).round() / 1000.0),
        solved.terms_at_start.total,
        solved.terms.total
    );
    for (name, keep) in [("track", 0), ("occl", 1), ("col", 2), ("reach", 3)] {
        let mut one = full.clone();
        one.track.enabled = keep == 0;
        one.occlusion.enabled = keep == 1;
        one.collision.enabled = keep == 2;
        one.reach.enabled = keep == 3 && full.reach.enabled;
        if !(keep == 0 && full.track.enabled
            || keep == 1 && full.occlusion.enabled
            || keep == 2 && full.collision.enabled
            || keep == 3 && full.reach.enabled)
        {
            continue;
        }
        let o = sightline_planner::Optimizer::new(one)?;
        let objective = o.objective(&pose, target, sdf, reach)?;
        let (t, g) = objective.evaluate(&[0.0; 6]);
        println!(
            "  {name}: U {:.3} grad {:?}",
            t.total,
            g.map(|v| (v * 100.0).round() / 100.0)
        );
    }
    Ok(())
}

/// The view cone's axis at the step's measured joints: each sample's field value, the cone's
/// radius there, and the field's gradient (`cone=STEP`).
fn dump_cone(
    controller: &PlannerController,
    sim: &Simulation,
    q: &[f64],
    target: &nalgebra::Point3<f64>,
) -> Result<(), Box<dyn std::error::Error>> {
    use sightline_robot::DistanceField;
    let model = sim.model();
    let mut poses = vec![nalgebra::Isometry3::identity(); model.num_links()];
    model.fk_all_in_world(q, &mut poses)?;
    let camera = nalgebra::Point3::from(poses[model.tip_index()].translation.vector);
    let sdf = controller.planner().sdf();
    let radius = controller
        .planner()
        .config()
        .optimizer
        .occlusion
        .cone_base_radius_m;
    println!("cone from {camera:?} to {target:?}");
    let occlusion = &controller.planner().config().optimizer.occlusion;
    let mut no_reach = controller.planner().config().optimizer.clone();
    no_reach.reach.enabled = false;
    let optimizer = sightline_planner::Optimizer::new(no_reach)?;
    let pose = poses[model.tip_index()];
    let solved = optimizer.solve(&pose, target, sdf, None)?;
    println!(
        "  optimiser without F_reach: {:?} after {} iterations, delta {:?}, U {:.3} -> {:.3}",
        solved.status,
        solved.iterations,
        solved.delta.map(|v| (v * 1000.0).round() / 1000.0),
        solved.terms_at_start.total,
        solved.terms.total
    );
    let objective = optimizer.objective(&pose, target, sdf, None)?;
    for k in [-0.05, -0.025, 0.0, 0.025, 0.05] {
        let (t, g) = objective.evaluate(&[k, 0.0, 0.0, 0.0, 0.0, 0.0]);
        println!(
            "  dx {k:+.3}: {t} grad {:?}",
            g.map(|v| (v * 100.0).round() / 100.0)
        );
    }
    for axis in 0..3 {
        let line: Vec<String> = (-4..=4)
            .map(|k| {
                let mut p = camera;
                p[axis] += f64::from(k) * 0.05;
                let (d, g) = sightline_planner::terms::cone_distance(occlusion, &p, target, sdf);
                format!("{d:+.3}/{:+.2}", g[axis])
            })
            .collect();
        println!(
            "  d_cone along {} -0.2..0.2: {}",
            ["x", "y", "z"][axis],
            line.join(" ")
        );
    }
    for i in 0..24 {
        let s = f64::from(i) / 23.0;
        let c = camera + (target - camera) * s;
        let (phi, g) = sdf.distance_and_gradient(&c);
        println!(
            "  s={s:.3} c=({:.3},{:.3},{:.3}) phi={phi:.3} value={:.3} grad=({:.2},{:.2},{:.2})",
            c.x,
            c.y,
            c.z,
            phi - s * radius,
            g.x,
            g.y,
            g.z
        );
    }
    Ok(())
}
