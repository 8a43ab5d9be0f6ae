//! How far the camera must go to see round scenario 2's person: for each seed, the nearest
//! camera position (to the camera's start) from which the target can be read once the
//! person has stopped, with an arm configuration that reaches it.
//!
//! ```text
//! cargo run --release -p sightline-eval --example s2_feasibility -- [seeds=0-49|0,2,5] [step=0.05] \
//!     [min_v=0.45]
//! ```
//!
//! `min_v`: only viewpoints where F_reach's V(p) is at least this (Table III's F_reach is
//! 0 at V = 0.5 and 625 at V = 0.45, so the paper's planner does not go below about 0.45).
//!
//! A candidate camera position is on a grid of `step` metres, looks straight at the target
//! (rolls in steps of 45° about its axis), and counts when the random-restart IK reaches
//! that pose exactly with every movable link clear of the person, the pedestal and the
//! floor and no self-collision, and the ground-truth detection of the simulator reads the
//! target from there with that arm in place (`target_visibility`: in the image, in range,
//! a face within 60°, no body or link on the line of sight). Candidates are tried nearest
//! first, so the first one found is the nearest feasible viewpoint on the grid.
//!
//! This measures the scene, not the planner: it says how much of scenario 2 any local
//! method limited to 5 cm per step can win back, and how soon.

mod common;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use sightline_ik::{RestartIk, RestartIkConfig};
use sightline_planner::ReachabilityScore;
use sightline_robot::{Capsule, DistanceField};
use sightline_sim::detect::{CameraView, DetectorInput, target_visibility};
use sightline_sim::render::look_at;
use sightline_sim::{Body, Case, DepthSensor, ScenarioFile, SimOptions, Simulation};

/// The true world's signed distance: floor, pedestal and the person.
struct TrueField {
    bodies: Vec<Body>,
    floor_z_m: f64,
}

impl DistanceField for TrueField {
    fn distance_m(&self, p: &Point3<f64>) -> f64 {
        self.bodies
            .iter()
            .map(|b| b.signed_distance_to_point_m(p))
            .fold(p.z - self.floor_z_m, f64::min)
    }

    fn distance_and_gradient(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let h = 1e-4;
        let d = self.distance_m(p);
        let mut g = Vector3::zeros();
        for axis in 0..3 {
            let mut a = *p;
            a[axis] += h;
            let mut b = *p;
            b[axis] -= h;
            g[axis] = (self.distance_m(&a) - self.distance_m(&b)) / (2.0 * h);
        }
        (d, g)
    }

    fn max_range_m(&self) -> f64 {
        10.0
    }
}

/// The target off the image's centre: rotations of the camera about its x and y axes,
/// radians, within the detection's field of view (70 x 55 degrees, less the margin).
const TILTS: [(f64, f64); 5] = [
    (0.0, 0.0),
    (0.0, 0.3),
    (0.0, -0.3),
    (0.22, 0.0),
    (-0.22, 0.0),
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = common::args()?;
    let seeds = common::seeds(args.get("seeds").map_or("0-49", String::as_str))?;
    let grid: f64 = args.get("step").map_or(Ok(0.05), |s| s.parse())?;
    let min_v: f64 = args.get("min_v").map_or(Ok(0.0), |s| s.parse())?;
    let scenario = ScenarioFile::paper().with_resolution(320, 240)?;
    let sensor = DepthSensor::from_spec(&scenario.wrist_camera);
    let mut ik_config = RestartIkConfig {
        check_self_collision: true,
        environment_margin_m: 0.02,
        time_budget_s: 0.005,
        ..RestartIkConfig::default()
    };
    ik_config.position_tolerance_m = 1e-4;
    ik_config.rotation_tolerance_rad = 1e-3;
    println!(
        "seed | person (x, y, r, h) | nearest viewpoint | from start | d to target | candidates tried"
    );
    // F_reach's V(p) at each viewpoint found (the cached map of the shipped arm).
    let model = Simulation::new(&scenario, Case::Scenario2Stop, 0, SimOptions::default())?
        .model()
        .clone();
    let provider = common::shipped_reach_provider(&model)?;
    let rows: Vec<Result<(String, Option<f64>), String>> = seeds
        .par_iter()
        .copied()
        .map(|seed| {
            let reach = provider();
            probe(&scenario, &sensor, &ik_config, (grid, min_v), seed, &*reach)
                .map_err(|e| e.to_string())
        })
        .collect();
    let mut distances = Vec::new();
    for row in rows {
        let (line, from) = row?;
        println!("{line}");
        distances.extend(from);
    }
    distances.sort_by(f64::total_cmp);
    if !distances.is_empty() {
        let median = distances[distances.len() / 2];
        println!(
            "feasible in {} of {} seeds; nearest viewpoint from the start: median {median:.2} m, max {:.2} m",
            distances.len(),
            seeds.len(),
            distances[distances.len() - 1]
        );
    }
    Ok(())
}

/// One seed: its table row, and the nearest viewpoint's distance from the start.
fn probe(
    scenario: &ScenarioFile,
    sensor: &DepthSensor,
    ik_config: &RestartIkConfig,
    (grid, min_v): (f64, f64),
    seed: u64,
    reach: &dyn ReachabilityScore,
) -> Result<(String, Option<f64>), Box<dyn std::error::Error>> {
    {
        let mut sim = Simulation::new(scenario, Case::Scenario2Stop, seed, SimOptions::default())?;
        let model = sim.model().clone();
        let q0 = sim.joint_positions().to_vec();
        let start_pose = sim.world_from_wrist_camera();
        let start = Point3::from(start_pose.translation.vector);
        for _ in 0..300 {
            sim.world_mut().advance(0.01);
        }
        let world = sim.world().clone();
        let person = &world.obstacles[0].body;
        let (radius, half_length) = match person.shape {
            sightline_sim::Shape::Capsule {
                radius_m,
                half_length_m,
            } => (radius_m, half_length_m),
            _ => (0.0, 0.0),
        };
        let pc = person.world_from_body.translation.vector;
        let field = TrueField {
            bodies: world.bodies_but_target().collect(),
            floor_z_m: world.floor_z_m,
        };
        let target = world.target.position_in_world;
        let ik = RestartIk::new(model.clone(), ik_config.clone())?;
        let shoulder = model.world_from_base() * Point3::new(0.0, 0.0, 0.36);
        // Candidates: within the arm's reach of the shoulder, line of sight clear of the
        // person (a quick test before the IK), nearest to the camera's start first.
        let mut candidates: Vec<Point3<f64>> = Vec::new();
        let n = |a: f64, b: f64| ((b - a) / grid).round() as i32;
        for i in 0..=n(-2.1, 0.1) {
            for j in 0..=n(-0.2, 1.9) {
                for k in 0..=n(0.6, 2.5) {
                    let p = Point3::new(
                        -2.1 + f64::from(i) * grid,
                        -0.2 + f64::from(j) * grid,
                        0.6 + f64::from(k) * grid,
                    );
                    if (p - shoulder).norm() > 1.05 || (p - target).norm() < 0.3 {
                        continue;
                    }
                    let sight = Capsule {
                        a: p,
                        b: target,
                        radius_m: 0.0,
                    };
                    if person.distance_to_capsule_m(&sight) <= 0.0 {
                        continue;
                    }
                    if min_v > 0.0 && reach.score(&look_at(&p, &target)) < min_v {
                        continue;
                    }
                    candidates.push(p);
                }
            }
        }
        candidates.sort_by(|a, b| (a - start).norm().total_cmp(&(b - start).norm()));
        let mut found = None;
        let mut tried = 0;
        'search: for p in &candidates {
            tried += 1;
            let upright = look_at(p, &target);
            for (roll, &(tilt_x, tilt_y)) in (0..8).flat_map(|r| TILTS.iter().map(move |t| (r, t)))
            {
                let r = UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    f64::from(roll) * std::f64::consts::FRAC_PI_4,
                ) * UnitQuaternion::from_euler_angles(tilt_x, tilt_y, 0.0);
                let goal = Isometry3::from_parts(upright.translation, upright.rotation * r);
                let out = ik.solve(&goal, &q0, seed * 1000 + tried as u64, Some(&field))?;
                let Some(q) = out.q else { continue };
                let capsules = model.capsules_in_world(&q)?;
                let input = DetectorInput {
                    camera: CameraView::of(sensor, goal),
                    world: &world,
                    arm_capsules: &capsules,
                    occluder_depth_m: None,
                };
                if target_visibility(&scenario.detection, &input).is_ok() {
                    found = Some((*p, reach.score(&goal)));
                    break 'search;
                }
            }
            if tried >= 4000 {
                break;
            }
        }
        let person_text = format!(
            "({:.2}, {:.2}, {:.2}, {:.2})",
            pc.x,
            pc.y,
            radius,
            2.0 * (half_length + radius)
        );
        Ok(match found {
            Some((p, v_goal)) => {
                let from = (p - start).norm();
                (
                    format!(
                        "{seed:4} | {person_text} | ({:.2}, {:.2}, {:.2}) | {from:.2} m | {:.2} m | {tried} | V {v_goal:.2} (at start {:.2})",
                        p.x,
                        p.y,
                        p.z,
                        (p - target).norm(),
                        reach.score(&start_pose)
                    ),
                    Some(from),
                )
            }
            None => (
                format!("{seed:4} | {person_text} | none | - | - | {tried}"),
                None,
            ),
        })
    }
}
