//! The builder: which (cell, orientation) poses IK can reach, for any robot model.
//!
//! A pose counts as reachable when the IK ([`sightline_ik::RestartIk`], damped least
//! squares with the joint limits enforced) brings the tip within the configured tolerance
//! of it, inside the joint limits, free of self-collision. Doing that with a plain
//! random-restart IK for all ~110k cells × 64 orientations of the default map would take
//! far longer than the 2-minute target (unreachable poses are the expensive ones: a
//! random-restart solver only gives up when its budget runs out), so the builder:
//!
//! 1. **Skips cells provably out of reach**: a cell centre farther from the shoulder than
//!    the chain's length ([`ReachBound`]) scores 0 without any IK.
//! 2. **Samples forward**: random joint configurations inside the limits; each one's tip
//!    pose falls in a (cell, nearest orientation) bin, and the self-collision-free sample
//!    nearest the bin's pose is kept as that bin's seed. (Kept with an atomic minimum over
//!    `(distance, sample id)`, so the result does not depend on thread timing.)
//! 3. **Seeds IK from the samples**: one bounded local solve (no restarts) per seeded bin
//!    from its seed, or, for a bin without one, from its face neighbours' seeds.
//! 4. **Propagates solutions**: a bin still unsolved is tried from the solutions of the
//!    same orientation in its face-neighbour cells solved in the previous pass, for a
//!    configured number of passes (each pass reads only the previous one, so the map is
//!    the same whatever the thread count).
//! 5. Optionally, a few random restarts for every bin still unsolved (off by default).
//!
//! What this costs in accuracy against a plain random-restart IK per (cell, orientation)
//! is measured by [`crate::check::compare_with_restart_ik`] (see docs/PERFORMANCE.md).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Isometry3, Point3, Translation3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sightline_ik::{RestartIk, RestartIkConfig};
use sightline_robot::{Capsule, RobotModel};

use crate::ReachError;
use crate::chain::{ChainId, Fnv64, ReachBound};
use crate::grid::Grid;
use crate::map::{OrientationSet, ReachabilityMap};
use crate::orientation;

/// Bump when the builder's algorithm changes what it produces (invalidates cached maps).
pub const BUILDER_VERSION: u64 = 1;

/// The builder's parameters, with documented defaults. Unknown keys are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BuildConfig {
    /// Cell side, metres. Default 0.05.
    pub resolution_m: f64,
    /// Half the side of the cube of cells, metres. Default 1.2 (a 2.4 m cube).
    pub half_extent_m: f64,
    /// The cube's centre in the base frame; default (`None`): the shoulder (for the iiwa
    /// 0.36 m above the base), so the cube holds the whole reach.
    pub center_in_base: Option<[f64; 3]>,
    /// Orientations per cell (super-Fibonacci set), at least 50. Default 64.
    pub orientations: usize,
    /// A pose is reached within this distance, metres. Default 0.001.
    pub position_tolerance_m: f64,
    /// ... and this angle, radians. Default 0.01.
    pub rotation_tolerance_rad: f64,
    /// Self-collision margin between capsule pairs, metres. Default 0.0.
    pub self_margin_m: f64,
    /// Iterations of one local IK solve. Default 30.
    pub max_iterations_per_solve: usize,
    /// A solve is abandoned when its error has not halved in this many iterations.
    /// Default 6.
    pub stall_iterations: usize,
    /// Forward samples per in-reach (cell, orientation) bin. Default 2.0.
    pub forward_samples_per_bin: f64,
    /// Passes propagating solutions to neighbouring cells. Default 12.
    pub propagation_passes: usize,
    /// Most seeds tried per bin per pass. Default 2.
    pub seeds_per_pass: usize,
    /// Random restarts for each bin still unsolved at the end. Default 0.
    pub random_restarts: usize,
    /// Seed of the forward samples and restarts. Default 0.
    pub seed: u64,
}

impl Default for BuildConfig {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            half_extent_m: 1.2,
            center_in_base: None,
            orientations: 64,
            position_tolerance_m: 1e-3,
            rotation_tolerance_rad: 1e-2,
            self_margin_m: 0.0,
            max_iterations_per_solve: 30,
            stall_iterations: 6,
            forward_samples_per_bin: 2.0,
            propagation_passes: 12,
            seeds_per_pass: 2,
            random_restarts: 0,
            seed: 0,
        }
    }
}

fn invalid(field: &'static str, reason: impl Into<String>) -> ReachError {
    ReachError::InvalidConfig {
        field,
        reason: reason.into(),
    }
}

impl BuildConfig {
    /// The least orientation count the issue allows.
    pub const MIN_ORIENTATIONS: usize = 50;

    pub fn validate(&self) -> Result<(), ReachError> {
        let positive = |field, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(field, format!("{v} is not a positive number")))
            }
        };
        positive("resolution_m", self.resolution_m)?;
        positive("half_extent_m", self.half_extent_m)?;
        positive("position_tolerance_m", self.position_tolerance_m)?;
        positive("rotation_tolerance_rad", self.rotation_tolerance_rad)?;
        if self.half_extent_m / self.resolution_m > 1024.0 {
            return Err(invalid("resolution_m", "more than 2048 cells a side"));
        }
        if let Some(c) = self.center_in_base
            && !c.iter().all(|v| v.is_finite())
        {
            return Err(invalid("center_in_base", format!("{c:?} is not finite")));
        }
        if !(Self::MIN_ORIENTATIONS..=4096).contains(&self.orientations) {
            return Err(invalid(
                "orientations",
                format!(
                    "{} is outside {}..=4096",
                    self.orientations,
                    Self::MIN_ORIENTATIONS
                ),
            ));
        }
        if !self.self_margin_m.is_finite() {
            return Err(invalid("self_margin_m", "not finite"));
        }
        if self.max_iterations_per_solve == 0 {
            return Err(invalid("max_iterations_per_solve", "must be at least 1"));
        }
        if self.stall_iterations == 0 {
            return Err(invalid("stall_iterations", "must be at least 1"));
        }
        if !(self.forward_samples_per_bin.is_finite()
            && (0.0..=1000.0).contains(&self.forward_samples_per_bin))
        {
            return Err(invalid(
                "forward_samples_per_bin",
                format!("{} is outside [0, 1000]", self.forward_samples_per_bin),
            ));
        }
        if self.seeds_per_pass == 0 {
            return Err(invalid("seeds_per_pass", "must be at least 1"));
        }
        if self.propagation_passes > 200 {
            return Err(invalid("propagation_passes", "at most 200"));
        }
        Ok(())
    }

    /// A hash of everything that changes the map (and of [`BUILDER_VERSION`]).
    pub fn hash(&self) -> u64 {
        let mut h = Fnv64::default();
        h.field(b"sightline-reach build")
            .u64(BUILDER_VERSION)
            .f64(self.resolution_m)
            .f64(self.half_extent_m);
        match self.center_in_base {
            Some(c) => h.u64(1).f64(c[0]).f64(c[1]).f64(c[2]),
            None => h.u64(0),
        };
        h.u64(self.orientations as u64)
            .f64(self.position_tolerance_m)
            .f64(self.rotation_tolerance_rad)
            .f64(self.self_margin_m)
            .u64(self.max_iterations_per_solve as u64)
            .u64(self.stall_iterations as u64)
            .f64(self.forward_samples_per_bin)
            .u64(self.propagation_passes as u64)
            .u64(self.seeds_per_pass as u64)
            .u64(self.random_restarts as u64)
            .u64(self.seed);
        h.finish()
    }

    /// The IK the builder uses for one local solve from a seed (no restarts).
    pub fn local_ik_config(&self) -> RestartIkConfig {
        RestartIkConfig {
            position_tolerance_m: self.position_tolerance_m,
            rotation_tolerance_rad: self.rotation_tolerance_rad,
            max_iterations_per_attempt: self.max_iterations_per_solve,
            stall_iterations: self.stall_iterations,
            max_attempts: 1,
            // Never the budget: the result must not depend on the machine's load.
            time_budget_s: 3600.0,
            check_self_collision: true,
            self_margin_m: self.self_margin_m,
            ..RestartIkConfig::default()
        }
    }
}

/// Whether to draw progress bars (on stderr; indicatif hides them when stderr is not a
/// terminal).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    Hidden,
    Bars,
}

impl Progress {
    fn bar(&self, len: u64, prefix: String) -> ProgressBar {
        match self {
            Progress::Hidden => ProgressBar::hidden(),
            Progress::Bars => {
                let bar = ProgressBar::new(len);
                let style = ProgressStyle::with_template(
                    "{prefix:>22} [{bar:32}] {pos}/{len} {elapsed_precise} ETA {eta}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> ");
                bar.set_style(style);
                bar.set_prefix(prefix);
                bar
            }
        }
    }
}

/// What a build did and how long each phase took.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BuildReport {
    pub cells: usize,
    /// Cells within the reach bound (the rest scored 0 without IK).
    pub cells_in_reach: usize,
    /// In-reach (cell, orientation) bins.
    pub bins: usize,
    pub forward_samples: u64,
    /// Bins a forward sample landed in.
    pub seeded_bins: usize,
    /// Bins solved in the seeding pass, then in each propagation pass, then by restarts.
    pub solved_per_pass: Vec<usize>,
    pub solved_by_restarts: usize,
    pub reachable_bins: usize,
    /// Local IK solves started, and the IK iterations they took (a machine-independent
    /// measure of the work).
    pub ik_solves: u64,
    pub ik_iterations: u64,
    pub sampling_s: f64,
    pub seeding_s: f64,
    pub propagation_s: f64,
    pub restarts_s: f64,
    pub total_s: f64,
    /// CPU seconds (user + system, all threads) the process used during the build, where
    /// the OS tells (Linux): on a shared machine the load-independent figure.
    pub cpu_s: Option<f64>,
    pub threads: usize,
}

/// The process's CPU time so far (user + system), from `/proc/self/stat` (Linux; its
/// fields 14 and 15, in clock ticks of 1/100 s).
pub fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) may hold spaces; the fields after it follow its `)`.
    let rest = stat.get(stat.rfind(')')? + 2..)?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

const UNSOLVED: u8 = u8::MAX;

/// SplitMix64: a counter-based generator, so sample `i` can be made again from `i` alone.
fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

struct Context<'a> {
    model: &'a RobotModel,
    config: &'a BuildConfig,
    grid: Grid,
    set: OrientationSet,
    /// In-reach cell ids, and each cell's index among them (`u32::MAX` if out of reach).
    in_reach: Vec<u32>,
    compact: Vec<u32>,
    /// Sampling ranges per joint.
    ranges: Vec<(f64, f64)>,
}

impl Context<'_> {
    fn n(&self) -> usize {
        self.set.len()
    }

    /// Forward sample `id`: joints uniform in their ranges.
    fn sample(&self, id: u64, q: &mut [f64]) {
        let dof = q.len() as u64;
        for (j, (v, (lo, hi))) in q.iter_mut().zip(&self.ranges).enumerate() {
            let bits = splitmix64(self.config.seed ^ splitmix64(id * dof + j as u64));
            let u = (bits >> 11) as f64 / (1u64 << 53) as f64;
            *v = lo + (hi - lo) * u;
        }
    }

    fn goal(&self, cell: usize, k: usize) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.grid.center(cell).coords),
            self.set.quaternions[k],
        )
    }

    /// Compact indices of a compact cell's in-reach face neighbours.
    fn neighbours(&self, ci: usize, scratch: &mut Vec<usize>, out: &mut Vec<usize>) {
        self.grid
            .face_neighbours(self.in_reach[ci] as usize, scratch);
        out.clear();
        out.extend(
            scratch
                .iter()
                .map(|&c| self.compact[c])
                .filter(|&c| c != u32::MAX)
                .map(|c| c as usize),
        );
    }
}

/// Builds the map of `model` (its own tip link; poses in its base frame, whatever its
/// `world_from_base`) for the chain `chain`.
pub fn build(
    model: &RobotModel,
    chain: ChainId,
    config: &BuildConfig,
    progress: Progress,
) -> Result<(ReachabilityMap, BuildReport), ReachError> {
    config.validate()?;
    let started = Instant::now();
    let cpu_at_start = process_cpu_s();
    let mut model = model.clone();
    model.set_world_from_base(Isometry3::identity());
    let bound = ReachBound::of(&model);
    let center = config
        .center_in_base
        .map(Point3::from)
        .unwrap_or(bound.shoulder_in_base);
    let grid = Grid::cube(center, config.half_extent_m, config.resolution_m);
    let set = OrientationSet::super_fibonacci(config.orientations);
    let n = set.len();
    let mut compact = vec![u32::MAX; grid.num_cells()];
    let mut in_reach = Vec::new();
    for (cell, slot) in compact.iter_mut().enumerate() {
        if (grid.center(cell) - bound.shoulder_in_base).norm() <= bound.reach_m + 1e-9 {
            *slot = in_reach.len() as u32;
            in_reach.push(cell as u32);
        }
    }
    let ranges = model
        .joint_limits()
        .iter()
        .map(|l| {
            if l.lower.is_finite() && l.upper.is_finite() {
                (l.lower, l.upper)
            } else {
                (-std::f64::consts::PI, std::f64::consts::PI)
            }
        })
        .collect();
    let ctx = Context {
        model: &model,
        config,
        grid,
        set,
        in_reach,
        compact,
        ranges,
    };
    let bins = ctx.in_reach.len() * n;
    let local = RestartIk::new(model.clone(), config.local_ik_config())?;
    let threads = rayon::current_num_threads();

    // 2. Forward sampling.
    let t = Instant::now();
    let samples =
        ((config.forward_samples_per_bin * bins as f64).ceil() as u64).min(u32::MAX as u64 - 1);
    let best: Vec<AtomicU64> = (0..bins).map(|_| AtomicU64::new(u64::MAX)).collect();
    forward_sample(&ctx, samples, &best, progress)?;
    let seeds: Vec<u32> = best
        .iter()
        .map(|b| {
            let v = b.load(Ordering::Relaxed);
            if v == u64::MAX {
                u32::MAX
            } else {
                (v & 0xffff_ffff) as u32
            }
        })
        .collect();
    drop(best);
    let seeded_bins = seeds.iter().filter(|&&s| s != u32::MAX).count();
    let sampling_s = t.elapsed().as_secs_f64();

    let dof = model.dof();
    let mut solutions = vec![0.0f32; bins * dof];
    let mut solved = vec![UNSOLVED; bins];
    let solves = AtomicU64::new(0);
    let iterations = AtomicU64::new(0);
    let solve = |goal: &Isometry3<f64>, q_seed: &[f64], ik: &RestartIk, seed: u64| {
        let out = ik.solve(goal, q_seed, seed, None)?;
        solves.fetch_add(out.attempts as u64, Ordering::Relaxed);
        iterations.fetch_add(out.iterations as u64, Ordering::Relaxed);
        Ok::<_, ReachError>(out.q)
    };
    let mut solved_per_pass = Vec::new();

    // 3. Seeding pass.
    let t = Instant::now();
    let bar = progress.bar(ctx.in_reach.len() as u64, "IK from samples".into());
    let found = over_cells(&ctx, &bar, |ci, neighbours, q_seed, out| {
        for k in 0..n {
            let own = seeds[ci * n + k];
            let candidates = std::iter::once(own).chain(
                neighbours
                    .iter()
                    .map(|&nb| seeds[nb * n + k])
                    .filter(|_| own == u32::MAX),
            );
            let goal = ctx.goal(ctx.in_reach[ci] as usize, k);
            let tries = candidates
                .filter(|&s| s != u32::MAX)
                .take(config.seeds_per_pass);
            for id in tries {
                ctx.sample(u64::from(id), q_seed);
                if let Some(q) = solve(&goal, q_seed, &local, 0)? {
                    out.push((k, q));
                    break;
                }
            }
        }
        Ok(())
    })?;
    solved_per_pass.push(apply(&found, n, dof, 0, &mut solutions, &mut solved));
    let seeding_s = t.elapsed().as_secs_f64();

    // 4. Propagation passes.
    let t = Instant::now();
    for pass in 1..=config.propagation_passes {
        let previous = (pass - 1) as u8;
        let bar = progress.bar(
            ctx.in_reach.len() as u64,
            format!("propagate {pass}/{}", config.propagation_passes),
        );
        let found = over_cells(&ctx, &bar, |ci, neighbours, q_seed, out| {
            for k in 0..n {
                if solved[ci * n + k] != UNSOLVED {
                    continue;
                }
                let goal = ctx.goal(ctx.in_reach[ci] as usize, k);
                let fresh = neighbours
                    .iter()
                    .filter(|&&nb| solved[nb * n + k] == previous)
                    .take(config.seeds_per_pass);
                for &nb in fresh {
                    let from = &solutions[(nb * n + k) * dof..(nb * n + k + 1) * dof];
                    for (s, v) in q_seed.iter_mut().zip(from) {
                        *s = f64::from(*v);
                    }
                    if let Some(q) = solve(&goal, q_seed, &local, 0)? {
                        out.push((k, q));
                        break;
                    }
                }
            }
            Ok(())
        })?;
        let count = apply(&found, n, dof, pass as u8, &mut solutions, &mut solved);
        solved_per_pass.push(count);
        if count == 0 {
            break;
        }
    }
    let propagation_s = t.elapsed().as_secs_f64();

    // 5. Random restarts for what is left.
    let t = Instant::now();
    let mut solved_by_restarts = 0;
    if config.random_restarts > 0 {
        let restart = RestartIk::new(
            model.clone(),
            RestartIkConfig {
                max_attempts: config.random_restarts,
                ..config.local_ik_config()
            },
        )?;
        let bar = progress.bar(ctx.in_reach.len() as u64, "random restarts".into());
        let found = over_cells(&ctx, &bar, |ci, _, q_seed, out| {
            for k in 0..n {
                let bin = ci * n + k;
                if solved[bin] != UNSOLVED {
                    continue;
                }
                let goal = ctx.goal(ctx.in_reach[ci] as usize, k);
                let seed = splitmix64(config.seed ^ splitmix64(bin as u64 ^ 0x5eed));
                ctx.sample(u64::from(u32::MAX) + bin as u64, q_seed);
                if let Some(q) = solve(&goal, q_seed, &restart, seed)? {
                    out.push((k, q));
                }
            }
            Ok(())
        })?;
        solved_by_restarts = apply(&found, n, dof, 254, &mut solutions, &mut solved);
    }
    let restarts_s = t.elapsed().as_secs_f64();

    let words = n.div_ceil(64);
    let mut bits = vec![0u64; ctx.grid.num_cells() * words];
    let mut reachable_bins = 0;
    for (ci, &cell) in ctx.in_reach.iter().enumerate() {
        for k in 0..n {
            if solved[ci * n + k] != UNSOLVED {
                bits[cell as usize * words + k / 64] |= 1 << (k % 64);
                reachable_bins += 1;
            }
        }
    }
    let report = BuildReport {
        cells: ctx.grid.num_cells(),
        cells_in_reach: ctx.in_reach.len(),
        bins,
        forward_samples: samples,
        seeded_bins,
        solved_per_pass,
        solved_by_restarts,
        reachable_bins,
        ik_solves: solves.load(Ordering::Relaxed),
        ik_iterations: iterations.load(Ordering::Relaxed),
        sampling_s,
        seeding_s,
        propagation_s,
        restarts_s,
        total_s: started.elapsed().as_secs_f64(),
        cpu_s: process_cpu_s()
            .zip(cpu_at_start)
            .map(|(end, start)| end - start),
        threads,
    };
    let map = ReachabilityMap::from_parts(
        chain,
        config.hash(),
        ctx.grid.clone(),
        ctx.set.clone(),
        bits,
    )?;
    Ok((map, report))
}

/// New solutions per in-reach cell: `(orientation, joints)`.
type Found = Vec<Vec<(usize, Vec<f64>)>>;

/// Runs `per_cell(cell, its in-reach face neighbours, a seed buffer, its new solutions)`
/// over every in-reach cell on the rayon pool, ticking `bar`; the result is in cell order
/// whatever the threads did.
fn over_cells<F>(ctx: &Context<'_>, bar: &ProgressBar, per_cell: F) -> Result<Found, ReachError>
where
    F: Fn(usize, &[usize], &mut [f64], &mut Vec<(usize, Vec<f64>)>) -> Result<(), ReachError>
        + Sync,
{
    let found = (0..ctx.in_reach.len())
        .into_par_iter()
        .map(|ci| {
            let mut scratch = Vec::new();
            let mut neighbours = Vec::new();
            ctx.neighbours(ci, &mut scratch, &mut neighbours);
            let mut q_seed = vec![0.0; ctx.model.dof()];
            let mut out = Vec::new();
            per_cell(ci, &neighbours, &mut q_seed, &mut out)?;
            bar.inc(1);
            Ok(out)
        })
        .collect::<Result<_, ReachError>>()?;
    bar.finish_and_clear();
    Ok(found)
}

/// Records new solutions (marked with `pass`); returns how many.
fn apply(
    found: &Found,
    n: usize,
    dof: usize,
    pass: u8,
    solutions: &mut [f32],
    solved: &mut [u8],
) -> usize {
    let mut count = 0;
    for (ci, list) in found.iter().enumerate() {
        for (k, q) in list {
            let bin = ci * n + k;
            solved[bin] = pass;
            for (s, v) in solutions[bin * dof..(bin + 1) * dof].iter_mut().zip(q) {
                *s = *v as f32;
            }
            count += 1;
        }
    }
    count
}

fn forward_sample(
    ctx: &Context<'_>,
    samples: u64,
    best: &[AtomicU64],
    progress: Progress,
) -> Result<(), ReachError> {
    const CHUNK: u64 = 1 << 14;
    let chunks = samples.div_ceil(CHUNK);
    let bar = progress.bar(samples, "forward samples".into());
    let model = ctx.model;
    let n = ctx.n();
    let res = ctx.grid.resolution_m;
    let angular = ctx.set.covering_radius_rad.max(1e-6);
    let tip = model.tip_index();
    (0..chunks).into_par_iter().try_for_each(|chunk| {
        let mut q = vec![0.0; model.dof()];
        let mut poses = vec![Isometry3::identity(); model.num_links()];
        let mut posed = vec![
            Capsule {
                a: Point3::origin(),
                b: Point3::origin(),
                radius_m: 0.0,
            };
            model.num_capsules()
        ];
        let end = ((chunk + 1) * CHUNK).min(samples);
        for id in chunk * CHUNK..end {
            ctx.sample(id, &mut q);
            let base_from_tip = model.fk(&q, tip)?;
            let p = Point3::from(base_from_tip.translation.vector);
            let Some(cell) = ctx.grid.cell_of(&p) else {
                continue;
            };
            let ci = ctx.compact[cell];
            if ci == u32::MAX {
                continue;
            }
            let (k, d) = orientation::nearest(&ctx.set.packed, &base_from_tip.rotation);
            let angle = 2.0 * d.min(1.0).acos();
            let score = (p - ctx.grid.center(cell)).norm() / res + angle / angular;
            let key = (u64::from((score as f32).to_bits()) << 32) | id;
            let slot = &best[ci as usize * n + k];
            if key >= slot.load(Ordering::Relaxed) {
                continue;
            }
            model.fk_all(&q, &mut poses)?;
            model.pose_capsules(&poses, &mut posed)?;
            if model.in_self_collision(&posed, ctx.config.self_margin_m) {
                continue;
            }
            slot.fetch_min(key, Ordering::Relaxed);
        }
        bar.inc(end - chunk * CHUNK);
        Ok::<_, ReachError>(())
    })?;
    bar.finish_and_clear();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configuration_is_validated() {
        assert!(BuildConfig::default().validate().is_ok());
        let few = BuildConfig {
            orientations: 49,
            ..BuildConfig::default()
        };
        assert!(few.validate().is_err());
        let nan = BuildConfig {
            resolution_m: f64::NAN,
            ..BuildConfig::default()
        };
        assert!(nan.validate().is_err());
        let text = "resolution_m = 0.1\nunknown = 3\n";
        assert!(toml::from_str::<BuildConfig>(text).is_err());
    }

    #[test]
    fn the_hash_follows_every_parameter_that_changes_the_map() {
        let base = BuildConfig::default();
        let variants = [
            BuildConfig {
                seed: 1,
                ..base.clone()
            },
            BuildConfig {
                resolution_m: 0.04,
                ..base.clone()
            },
            BuildConfig {
                orientations: 80,
                ..base.clone()
            },
            BuildConfig {
                center_in_base: Some([0.0, 0.0, 0.36]),
                ..base.clone()
            },
            BuildConfig {
                position_tolerance_m: 2e-3,
                ..base.clone()
            },
            BuildConfig {
                propagation_passes: 3,
                ..base.clone()
            },
        ];
        for v in &variants {
            assert_ne!(v.hash(), base.hash(), "{v:?}");
        }
        assert_eq!(base.hash(), BuildConfig::default().hash());
    }

    #[test]
    fn process_cpu_time_is_read_and_grows() {
        let Some(start) = process_cpu_s() else {
            return; // not Linux
        };
        let mut x = 0u64;
        let t = Instant::now();
        while t.elapsed().as_millis() < 100 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        std::hint::black_box(x);
        let end = process_cpu_s().unwrap();
        assert!(end >= start);
    }
}
