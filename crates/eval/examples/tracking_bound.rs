//! An upper bound on the tracking rate any controller can reach in the paper's cases,
//! from the scripted motion of the people and the target alone.
//!
//! ```text
//! cargo run --release -p sightline-eval --example tracking_bound -- \
//!     [cases=s1-0,s1-1,s1-2,s2-stop,s2-move] [seeds=0-49|0,2,5] [min_v=0.45] [grid=0.05]
//! ```
//!
//! The people and the target move as scripted, whatever the arm does, so the best a camera
//! could do is a shortest-path problem. The camera is a point on a grid of `grid` metres
//! (default 5 cm, one step of Table III's box per axis); from its start it moves at most one
//! cell per axis per step (the box's ±0.05 m), never into a person (5 cm margin), and only
//! where F_reach's V(p) is at least `min_v` (Table III's F_reach is 0 at V = 0.5 and 625 at
//! 0.45: the paper's planner does not go below about 0.45; `min_v=0` lifts it, leaving the
//! arm's reach as the only bound, cells within 1.0 m of the shoulder). A step counts as
//! tracked when the segment from the camera to the target's centre misses every person,
//! the pedestal and the floor, within the camera's range. Dynamic programming over the
//! 100 steps gives the most tracked steps of any such path.
//!
//! What it leaves out makes it an upper bound: the camera always points at the target (no
//! 0.2 rad limit, no field of view), the arm's joint speeds, its IK and its own links (which
//! neither block the view nor collide), and tests ending at a collision. `hold` is the same
//! count for a camera that never moves (compare with `sightline eval --controller hold`:
//! equal but for the arm's own links and collisions).

use std::collections::BTreeMap;

use nalgebra::Point3;
use rayon::prelude::*;
use sightline_planner::ReachabilityScore;
use sightline_robot::Capsule;
use sightline_sim::render::look_at;
use sightline_sim::{Case, ScenarioFile, SimOptions, Simulation};

mod common;

/// The candidate camera cells of one scene: positions and, per cell, its neighbours.
struct Grid {
    cells: Vec<Point3<f64>>,
    neighbours: Vec<Vec<u32>>,
    start: usize,
}

fn build_grid(
    start: &Point3<f64>,
    shoulder: &Point3<f64>,
    step: f64,
    min_v: f64,
    reach: &dyn ReachabilityScore,
    target: &Point3<f64>,
) -> Grid {
    // A lattice through the camera's start.
    let span = [(-1.2, 1.2), (-1.2, 0.9), (-0.9, 1.0)];
    let n: Vec<(i32, i32)> = span
        .iter()
        .map(|(lo, hi)| ((lo / step).round() as i32, (hi / step).round() as i32))
        .collect();
    let mut index: BTreeMap<(i32, i32, i32), u32> = BTreeMap::new();
    let mut cells = Vec::new();
    for i in n[0].0..=n[0].1 {
        for j in n[1].0..=n[1].1 {
            for k in n[2].0..=n[2].1 {
                let p = start + nalgebra::Vector3::new(i, j, k).cast::<f64>() * step;
                let keep = (i, j, k) == (0, 0, 0)
                    || ((p - shoulder).norm() <= 1.0
                        && p.z > 0.05
                        && (min_v <= 0.0 || reach.score(&look_at(&p, target)) >= min_v));
                if keep {
                    index.insert((i, j, k), cells.len() as u32);
                    cells.push(p);
                }
            }
        }
    }
    let mut neighbours = vec![Vec::new(); cells.len()];
    for (&(i, j, k), &c) in &index {
        for di in -1..=1 {
            for dj in -1..=1 {
                for dk in -1..=1 {
                    if let Some(&o) = index.get(&(i + di, j + dj, k + dk)) {
                        neighbours[c as usize].push(o);
                    }
                }
            }
        }
    }
    let start = index[&(0, 0, 0)] as usize;
    Grid {
        cells,
        neighbours,
        start,
    }
}

/// (best tracked steps of any path, tracked steps of the still camera, steps).
fn bound(
    scenario: &ScenarioFile,
    case: Case,
    seed: u64,
    step: f64,
    min_v: f64,
    reach: &dyn ReachabilityScore,
) -> Result<(u32, u32, u32), String> {
    let mut sim =
        Simulation::new(scenario, case, seed, SimOptions::default()).map_err(|e| e.to_string())?;
    let model = sim.model().clone();
    let start = Point3::from(sim.world_from_wrist_camera().translation.vector);
    let shoulder = model.world_from_base() * Point3::new(0.0, 0.0, 0.36);
    let target0 = sim.world().target.position_in_world;
    let grid = build_grid(&start, &shoulder, step, min_v, reach, &target0);
    let camera = &scenario.wrist_camera;
    let (min_range, max_range) = (camera.min_range_m, camera.max_range_m);
    let steps = scenario.timing.steps;
    let substeps = scenario.timing.substeps;
    let dt = scenario.timing.step_s / f64::from(substeps);
    const UNREACHED: i32 = i32::MIN;
    let mut value = vec![UNREACHED; grid.cells.len()];
    let mut hold = 0;
    for t in 0..steps {
        let world = sim.world();
        let target = world.target.position_in_world;
        let floor = world.floor_z_m;
        let blockers: Vec<_> = world.bodies_but_target().collect();
        let people: Vec<_> = world.obstacles.iter().map(|o| &o.body).collect();
        let visible = |p: &Point3<f64>| {
            let d = (target - p).norm();
            if d < min_range || d > max_range || p.z <= floor {
                return false;
            }
            let sight = Capsule {
                a: *p,
                b: target,
                radius_m: 0.0,
            };
            blockers
                .iter()
                .all(|b| b.distance_to_capsule_m(&sight) > 0.0)
        };
        let free = |p: &Point3<f64>| {
            people
                .iter()
                .all(|b| b.signed_distance_to_point_m(p) > 0.05)
        };
        // Where the camera can be at step t, and the most tracked steps to get there.
        let previous = value.clone();
        for (c, (slot, p)) in value.iter_mut().zip(&grid.cells).enumerate() {
            let best = if t == 0 {
                if c == grid.start { 0 } else { UNREACHED }
            } else {
                grid.neighbours[c]
                    .iter()
                    .map(|&o| previous[o as usize])
                    .max()
                    .unwrap_or(UNREACHED)
            };
            *slot = if best == UNREACHED || !free(p) {
                UNREACHED
            } else {
                best + i32::from(visible(p))
            };
        }
        hold += u32::from(visible(&start));
        for _ in 0..substeps {
            sim.world_mut().advance(dt);
        }
    }
    let best = value.iter().copied().max().unwrap_or(0).max(0) as u32;
    Ok((best, hold, steps))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = common::args()?;
    let cases: Vec<Case> = args
        .get("cases")
        .map_or("s1-0,s1-1,s1-2,s2-stop,s2-move", String::as_str)
        .split(',')
        .map(Case::parse)
        .collect::<Result<_, _>>()?;
    let seeds_text = args.get("seeds").map_or("0-49", String::as_str);
    let seeds = common::seeds(seeds_text)?;
    let min_v: f64 = args.get("min_v").map_or(Ok(0.45), |s| s.parse())?;
    let step: f64 = args.get("grid").map_or(Ok(0.05), |s| s.parse())?;
    let scenario = ScenarioFile::paper().with_resolution(320, 240)?;
    let model = Simulation::new(&scenario, Case::Scenario2Stop, 0, SimOptions::default())?
        .model()
        .clone();
    let provider = common::shipped_reach_provider(&model)?;
    println!(
        "Tracking-rate bound: camera point, ±{step} m per axis per step, V(p) >= {min_v}, seeds {seeds_text}"
    );
    println!(
        "{:<8} | {:>11} | {:>11} | {:>22}",
        "case", "bound", "still", "seeds with bound < 0.9"
    );
    for case in cases {
        let rows: Vec<Result<(u32, u32, u32), String>> = seeds
            .par_iter()
            .copied()
            .map(|seed| {
                let reach = provider();
                bound(&scenario, case, seed, step, min_v, &*reach)
            })
            .collect();
        let mut best = Vec::new();
        let mut still = Vec::new();
        for row in rows {
            let (b, h, n) = row?;
            best.push(f64::from(b) / f64::from(n));
            still.push(f64::from(h) / f64::from(n));
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        println!(
            "{:<8} | {:>11.3} | {:>11.3} | {:>22}",
            case.name(),
            mean(&best),
            mean(&still),
            best.iter().filter(|&&b| b < 0.9).count()
        );
    }
    Ok(())
}
