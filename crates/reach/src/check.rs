//! Checks of a built map against IK it did not see.
//!
//! - [`independent_check`]: random poses (positions uniform in the map's box, orientations
//!   uniform on SO(3), neither on the map's grid nor in its orientation set), each solved
//!   by a plain random-restart IK with its own seeds; the success rate among poses whose
//!   score is high (≥ 0.8) should be far above the rate among poses whose score is low
//!   (≤ 0.2). Reported for `V(p)` and for `V(p, R)`.
//! - [`compare_with_restart_ik`]: for a sample of in-reach cells, every orientation of the
//!   set solved by a plain random-restart IK, compared bit by bit with the map: what the
//!   builder's shortcuts cost in accuracy, and what the plain IK would have cost in time.

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;
use sightline_ik::{RestartIk, RestartIkConfig};
use sightline_robot::RobotModel;

use crate::ReachError;
use crate::build::BuildConfig;
use crate::chain::ReachBound;
use crate::map::ReachabilityMap;

/// A uniformly random rotation (Shoemake's method).
pub fn random_rotation(rng: &mut impl Rng) -> UnitQuaternion<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    UnitQuaternion::new_normalize(Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    ))
}

/// The plain random-restart IK both checks use: the builder's tolerances and collision
/// rules, `attempts` attempts from random joints, never stopped by the clock.
pub fn plain_ik(
    model: &RobotModel,
    build: &BuildConfig,
    attempts: usize,
) -> Result<RestartIk, ReachError> {
    let mut model = model.clone();
    model.set_world_from_base(Isometry3::identity());
    Ok(RestartIk::new(
        model,
        RestartIkConfig {
            position_tolerance_m: build.position_tolerance_m,
            rotation_tolerance_rad: build.rotation_tolerance_rad,
            max_attempts: attempts.max(1),
            time_budget_s: 3600.0,
            check_self_collision: true,
            self_margin_m: build.self_margin_m,
            ..RestartIkConfig::default()
        },
    )?)
}

/// Successes out of trials.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Rate {
    pub successes: usize,
    pub trials: usize,
}

impl Rate {
    pub fn rate(&self) -> f64 {
        if self.trials == 0 {
            f64::NAN
        } else {
            self.successes as f64 / self.trials as f64
        }
    }

    fn add(&mut self, success: bool) {
        self.trials += 1;
        self.successes += usize::from(success);
    }
}

/// IK success rates of random poses grouped by their score.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct IndependentCheck {
    pub poses: usize,
    /// By `V(p)`: poses with V ≥ 0.8, with V ≤ 0.2, and with V ≤ 0.2 inside the reach bound
    /// (where IK does not fail trivially).
    pub position_high: Rate,
    pub position_low: Rate,
    pub position_low_in_reach: Rate,
    /// The same by `V(p, R)` (the map's default kernel).
    pub pose_high: Rate,
    pub pose_low: Rate,
    pub pose_low_in_reach: Rate,
    /// All poses inside the reach bound.
    pub in_reach: Rate,
}

/// Runs `poses` random poses through the plain IK with `attempts` restarts each.
pub fn independent_check(
    map: &ReachabilityMap,
    model: &RobotModel,
    build: &BuildConfig,
    poses: usize,
    attempts: usize,
    seed: u64,
) -> Result<IndependentCheck, ReachError> {
    let ik = plain_ik(model, build, attempts)?;
    let bound = ReachBound::of(model);
    let kernel = map.orientations().default_kernel();
    let lo = map.grid().min_corner_in_base;
    let hi = map.grid().max_corner_in_base();
    let results: Vec<(f64, f64, bool, bool)> = (0..poses)
        .into_par_iter()
        .map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (0x1d_e9e7 + i as u64));
            let p = Point3::new(
                rng.random_range(lo.x..hi.x),
                rng.random_range(lo.y..hi.y),
                rng.random_range(lo.z..hi.z),
            );
            let r = random_rotation(&mut rng);
            let pose = Isometry3::from_parts(Translation3::from(p.coords), r);
            let v = map.value(&p);
            let vr = map.pose_value(&pose, &kernel);
            let in_reach = (p - bound.shoulder_in_base).norm() <= bound.reach_m;
            let success = if in_reach {
                let q0 = ik.random_configuration(&mut rng);
                ik.solve(&pose, &q0, rng.random(), None)?.q.is_some()
            } else {
                false // provably out of reach
            };
            Ok((v, vr, in_reach, success))
        })
        .collect::<Result<_, ReachError>>()?;
    let mut out = IndependentCheck {
        poses,
        ..IndependentCheck::default()
    };
    for (v, vr, in_reach, success) in results {
        if in_reach {
            out.in_reach.add(success);
        }
        if v >= 0.8 {
            out.position_high.add(success);
        }
        if v <= 0.2 {
            out.position_low.add(success);
            if in_reach {
                out.position_low_in_reach.add(success);
            }
        }
        if vr >= 0.8 {
            out.pose_high.add(success);
        }
        if vr <= 0.2 {
            out.pose_low.add(success);
            if in_reach {
                out.pose_low_in_reach.add(success);
            }
        }
    }
    Ok(out)
}

/// The map against a plain random-restart IK on every orientation of sampled cells.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Comparison {
    pub cells: usize,
    pub problems: usize,
    /// Reachable by both; by neither.
    pub both: usize,
    pub neither: usize,
    /// The map says reachable, the plain IK found nothing (the plain IK gave up early).
    pub map_only: usize,
    /// The plain IK found a solution the map missed (the builder's shortcuts' cost).
    pub plain_only: usize,
    /// Mean and largest |V_map − V_plain| over the sampled cells.
    pub mean_abs_score_difference: f64,
    pub max_abs_score_difference: f64,
    /// Mean V over the sampled cells, by the map and by the plain IK.
    pub mean_map_score: f64,
    pub mean_plain_score: f64,
    /// Seconds the plain IK took per problem (summed over threads: on a loaded machine
    /// this includes time the threads waited for a core).
    pub plain_s_per_problem: f64,
    /// IK iterations the plain IK took per problem (machine-independent).
    pub plain_iterations_per_problem: f64,
}

/// Compares the map with a plain IK of `attempts` restarts on `cells` random in-reach
/// cells (every orientation of the set).
pub fn compare_with_restart_ik(
    map: &ReachabilityMap,
    model: &RobotModel,
    build: &BuildConfig,
    cells: usize,
    attempts: usize,
    seed: u64,
) -> Result<Comparison, ReachError> {
    let ik = plain_ik(model, build, attempts)?;
    let bound = ReachBound::of(model);
    let grid = map.grid();
    let in_reach: Vec<usize> = (0..grid.num_cells())
        .filter(|&c| (grid.center(c) - bound.shoulder_in_base).norm() <= bound.reach_m)
        .collect();
    if in_reach.is_empty() {
        return Ok(Comparison::default());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let picked: Vec<usize> = (0..cells)
        .map(|_| in_reach[rng.random_range(0..in_reach.len())])
        .collect();
    let n = map.orientations().len();
    // Per cell: (in the map, found by the plain IK) per orientation, seconds, iterations.
    type CellResult = (Vec<(bool, bool)>, f64, usize);
    let per_cell: Vec<CellResult> = picked
        .par_iter()
        .enumerate()
        .map(|(i, &cell)| {
            let started = Instant::now();
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (0xc0ffee + i as u64));
            let mut out = Vec::with_capacity(n);
            let mut iterations = 0;
            for k in 0..n {
                let goal = Isometry3::from_parts(
                    Translation3::from(grid.center(cell).coords),
                    map.orientations().quaternions[k],
                );
                let q0 = ik.random_configuration(&mut rng);
                let solved = ik.solve(&goal, &q0, rng.random(), None)?;
                iterations += solved.iterations;
                out.push((map.reachable(cell, k), solved.q.is_some()));
            }
            Ok((out, started.elapsed().as_secs_f64(), iterations))
        })
        .collect::<Result<_, ReachError>>()?;
    let mut c = Comparison {
        cells,
        problems: cells * n,
        ..Comparison::default()
    };
    let mut seconds_total = 0.0;
    let mut iterations_total = 0;
    for (list, seconds, iterations) in &per_cell {
        seconds_total += seconds;
        iterations_total += iterations;
        let (mut m, mut p) = (0usize, 0usize);
        for &(in_map, plain) in list {
            m += usize::from(in_map);
            p += usize::from(plain);
            match (in_map, plain) {
                (true, true) => c.both += 1,
                (false, false) => c.neither += 1,
                (true, false) => c.map_only += 1,
                (false, true) => c.plain_only += 1,
            }
        }
        let (vm, vp) = (m as f64 / n as f64, p as f64 / n as f64);
        let d = (vm - vp).abs();
        c.mean_abs_score_difference += d / cells as f64;
        c.max_abs_score_difference = c.max_abs_score_difference.max(d);
        c.mean_map_score += vm / cells as f64;
        c.mean_plain_score += vp / cells as f64;
    }
    c.plain_s_per_problem = seconds_total / c.problems.max(1) as f64;
    c.plain_iterations_per_problem = iterations_total as f64 / c.problems.max(1) as f64;
    Ok(c)
}
