//! The occupancy map and the fusion of depth frames into it.
//!
//! # Layout: hashed voxel blocks under a direct block index
//!
//! The workspace box is cut into blocks of 8×8×8 voxels. A dense table over the box's
//! blocks (the "index": one `u32` per block, 576 entries for the scenario box at 5 cm,
//! 7 942 at 2 cm) points into a pool of allocated blocks; a block is allocated the first
//! time a ray or an endpoint touches it, so memory follows the observed space, free or
//! occupied, not the box's volume. The index is a perfect hash: the box is bounded, so a
//! block's slot is computed from its coordinates with two multiply-adds and no probing.
//!
//! Why not a Morton-keyed linear octree: ray clearing touches some 10^5 voxels per frame,
//! and each touch here is an index load plus an offset into a 1 KiB block, where an
//! octree pays a descent (or a sorted-key search) per voxel and an insertion that moves
//! memory. Blocks also give the per-frame scratch bits (below) a home that is
//! allocated with the data, and give the signed distance field a cheap dense read-out.
//!
//! # Voxels
//!
//! Each voxel holds a log-odds occupancy in fixed point (`i16`, 1/1000 per unit), or
//! "unknown" (never observed). Hits add [`MapConfig::log_odds_hit`], misses add
//! [`MapConfig::log_odds_miss`], and the value is clamped to
//! `[log_odds_min, log_odds_max]`, so that a cell that was occupied for a long time turns
//! free after a bounded number of misses ([`OccupancyMap::misses_to_free`]). A voxel is
//! occupied when its log-odds is above [`MapConfig::occupied_above`], free when it was
//! observed and is not; unknown stays [`Occupancy::Unknown`], never free.
//!
//! # Fusion of one frame
//!
//! 1. **Hits, from points.** Every pixel is back-projected and placed in the world with the
//!    frame's `world_from_camera`. Points on the robot's capsules (plus a margin) or inside
//!    the target's exclusion sphere are dropped. The rest are bundled per voxel: one hit
//!    per distinct voxel per frame, found with a per-block bitset stamped with the frame
//!    number (no hashing), and cheap repeats skipped by comparing with the previous
//!    pixel's and the pixel above's voxel.
//! 2. **Misses, by projecting voxels into the image.** Clearing along every ray is the
//!    same as asking, for every voxel in the view, whether the ray through it ended behind
//!    it. So each voxel of the view's bounding box is projected to its pixel (camera
//!    coordinates stepped incrementally, in `f32`), and if the voxel's far corner lies in
//!    front of that pixel's depth it gets a miss, unless it holds a hit of this frame.
//!    Invalid (zero) and beyond-range pixels clear up to the range limit; readings nearer
//!    than the minimum range clear nothing; robot and target pixels clear up to the robot
//!    or target.
//!
//! Why projection and not ray walking: SuperRay and Voxblox's fast integrator bundle rays
//! per endpoint voxel and stop a ray at the first voxel another ray of the frame already
//! cleared. That stop leaves holes: two rays that merge near their endpoints part again
//! nearer the camera, and the voxels only the stopped ray would have crossed get no miss
//! this frame, so how long a cell an obstacle left stays occupied has no bound. Projection
//! visits every voxel of the view once, each in a few multiply-adds with no branching on
//! neighbours, which is both exact (each voxel seen in front of a surface gets exactly one
//! miss per frame, hence [`OccupancyMap::misses_to_free`] is a hard bound) and, at 5 cm,
//! cheaper than walking the rays. The ray is sampled at the voxel's centre only, so a
//! voxel whose far corner is within a voxel diagonal of a surface is not cleared by it.

use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use sightline_robot::Capsule;

use crate::PerceptionError;
use crate::camera::{DepthImage, PinholeIntrinsics, RangeLimits};

/// Voxels per block side.
pub const BLOCK_SIDE: u32 = 8;
const BLOCK_VOXELS: usize = 512;
const UNKNOWN: i16 = i16::MIN;
const LOG_ODDS_SCALE: f32 = 1000.0;
const NO_BLOCK: u32 = u32::MAX;
/// The most blocks a box may span (a 64 MiB index; about 200 m³ at 2 cm).
pub const MAX_BLOCKS: usize = 1 << 24;
/// A packed voxel key (x | y << 16 | z << 32) that no voxel has.
const NO_KEY: u64 = u64::MAX;

/// The map's configuration. Every field has a documented default (`MapConfig::default()`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// Lower corner of the workspace box in the world frame. Default (−2.5, −0.5, 0.0).
    pub workspace_min_m: [f64; 3],
    /// Upper corner of the workspace box. Default (0.5, 3.0, 3.0).
    pub workspace_max_m: [f64; 3],
    /// Voxel edge. Default 0.05 m.
    pub resolution_m: f64,
    /// Log-odds added per hit. Default 0.85 (p = 0.7, OctoMap's).
    pub log_odds_hit: f32,
    /// Log-odds added per miss. Default −0.6 (p ≈ 0.35).
    pub log_odds_miss: f32,
    /// Lower clamp. Default −2.0 (p ≈ 0.12, OctoMap's).
    pub log_odds_min: f32,
    /// Upper clamp. Default 1.7 (p ≈ 0.85: two hits). Low, so that a cell an obstacle left
    /// turns free after three misses (see [`OccupancyMap::misses_to_free`]).
    pub log_odds_max: f32,
    /// A voxel is occupied when its log-odds is above this. Default 0.0 (p = 0.5).
    pub occupied_above: f32,
    /// Whether invalid (zero) pixels clear free space up to the range limit. Default true.
    pub clear_invalid_pixels: bool,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            workspace_min_m: [-2.5, -0.5, 0.0],
            workspace_max_m: [0.5, 3.0, 3.0],
            resolution_m: 0.05,
            log_odds_hit: 0.85,
            log_odds_miss: -0.6,
            log_odds_min: -2.0,
            log_odds_max: 1.7,
            occupied_above: 0.0,
            clear_invalid_pixels: true,
        }
    }
}

impl MapConfig {
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let bad = |field, reason: String| Err(PerceptionError::InvalidConfig { field, reason });
        if !(self.resolution_m.is_finite() && self.resolution_m > 0.0) {
            return bad(
                "resolution_m",
                format!("{} is not positive", self.resolution_m),
            );
        }
        for axis in 0..3 {
            let (lo, hi) = (self.workspace_min_m[axis], self.workspace_max_m[axis]);
            if !(lo.is_finite() && hi.is_finite() && hi > lo) {
                return bad(
                    "workspace_max_m",
                    format!("axis {axis}: {lo} .. {hi} is empty"),
                );
            }
            let voxels = ((hi - lo) / self.resolution_m).ceil();
            if voxels > 16_384.0 {
                return bad(
                    "resolution_m",
                    format!("axis {axis} would need {voxels} voxels (at most 16384)"),
                );
            }
        }
        let blocks: f64 = (0..3)
            .map(|axis| {
                let extent = self.workspace_max_m[axis] - self.workspace_min_m[axis];
                ((extent / self.resolution_m) / f64::from(BLOCK_SIDE)).ceil()
            })
            .product();
        if blocks > MAX_BLOCKS as f64 {
            return bad(
                "resolution_m",
                format!("the box would need {blocks} blocks of 8³ voxels (at most {MAX_BLOCKS})"),
            );
        }
        let in_range = |v: f32| v.is_finite() && v.abs() < 30.0;
        if !(in_range(self.log_odds_hit) && self.log_odds_hit > 0.0) {
            return bad("log_odds_hit", "must be positive and below 30".into());
        }
        if !(in_range(self.log_odds_miss) && self.log_odds_miss < 0.0) {
            return bad("log_odds_miss", "must be negative and above -30".into());
        }
        if !(in_range(self.log_odds_min)
            && in_range(self.log_odds_max)
            && self.log_odds_min < self.occupied_above
            && self.occupied_above < self.log_odds_max)
        {
            return bad(
                "log_odds_min",
                "need log_odds_min < occupied_above < log_odds_max, all within ±30".into(),
            );
        }
        Ok(())
    }
}

/// A voxel's coordinates in the map's grid (0-based from the box's lower corner).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VoxelKey {
    pub x: u32,
    pub y: u32,
    pub z: u32,
}

/// What the map knows of a voxel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Occupancy {
    /// Never observed, or outside the workspace box.
    Unknown,
    Free,
    Occupied,
}

/// A sphere in the world frame (the target's exclusion sphere).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub center_in_world: Point3<f64>,
    pub radius_m: f64,
}

/// What to keep out of the map: the robot's own collision capsules (world frame, at the
/// frame's stamp) grown by `robot_margin_m`, and the target's exclusion sphere.
#[derive(Debug, Clone, Copy, Default)]
pub struct Exclusion<'a> {
    pub robot_capsules_in_world: &'a [Capsule],
    pub robot_margin_m: f64,
    pub target: Option<Sphere>,
}

/// One camera's depth frame, placed in the world.
#[derive(Debug, Clone, Copy)]
pub struct CameraFrame<'a> {
    pub depth: &'a DepthImage,
    pub intrinsics: &'a PinholeIntrinsics,
    /// The camera's optical frame at the frame's stamp (for an eye-in-hand camera: FK of
    /// the joint state at that stamp, which the caller computes).
    pub world_from_camera: Isometry3<f64>,
    pub range: RangeLimits,
}

/// Counts from one integration (summed over the frames given).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct IntegrationStats {
    /// Pixels that gave a point within range.
    pub points: usize,
    /// Points dropped as robot or target.
    pub points_excluded: usize,
    /// Distinct voxels that got a hit.
    pub hit_voxels: usize,
    /// Voxels of the view's bounding box in front of the camera that were projected.
    pub voxels_checked: usize,
    /// Voxels that got a miss.
    pub voxels_cleared: usize,
}

struct Block {
    log_odds: [i16; BLOCK_VOXELS],
    /// The frame whose scratch bits below are valid.
    stamp: u32,
    /// Voxels that hold a point of the frame `stamp`.
    hit: [u64; 8],
}

impl Block {
    fn new() -> Self {
        Self {
            log_odds: [UNKNOWN; BLOCK_VOXELS],
            stamp: 0,
            hit: [0; 8],
        }
    }
}

#[inline(always)]
fn test_and_set(bits: &mut [u64; 8], voxel: usize) -> bool {
    let (word, bit) = (voxel >> 6, 1u64 << (voxel & 63));
    let was = bits[word] & bit != 0;
    bits[word] |= bit;
    was
}

#[inline(always)]
fn test(bits: &[u64; 8], voxel: usize) -> bool {
    bits[voxel >> 6] & (1u64 << (voxel & 63)) != 0
}

/// Block storage: the direct index over the box's blocks and the pool.
struct Storage {
    dims: [u32; 3],
    block_dims: [u32; 3],
    index: Vec<u32>,
    blocks: Vec<Block>,
    block_coords: Vec<[u32; 3]>,
}

impl Storage {
    #[inline(always)]
    fn slot(&self, x: u32, y: u32, z: u32) -> (usize, usize) {
        let b = (x >> 3) + self.block_dims[0] * ((y >> 3) + self.block_dims[1] * (z >> 3));
        let v = (x & 7) | ((y & 7) << 3) | ((z & 7) << 6);
        (b as usize, v as usize)
    }

    #[inline(always)]
    fn get(&self, x: u32, y: u32, z: u32) -> Option<(&Block, usize)> {
        let (b, v) = self.slot(x, y, z);
        let pool = self.index[b];
        (pool != NO_BLOCK).then(|| (&self.blocks[pool as usize], v))
    }

    /// The pool slot of block `(bx, by, bz)`, allocated if need be, its scratch valid for
    /// `stamp`.
    fn block_slot_for_frame(&mut self, bx: u32, by: u32, bz: u32, stamp: u32) -> usize {
        let b = (bx + self.block_dims[0] * (by + self.block_dims[1] * bz)) as usize;
        let mut pool = self.index[b];
        if pool == NO_BLOCK {
            pool = self.blocks.len() as u32;
            self.index[b] = pool;
            self.blocks.push(Block::new());
            self.block_coords.push([bx, by, bz]);
        }
        let block = &mut self.blocks[pool as usize];
        if block.stamp != stamp {
            block.stamp = stamp;
            block.hit = [0; 8];
        }
        pool as usize
    }

    /// The block holding the voxel, allocated if need be, its scratch valid for `stamp`.
    #[inline(always)]
    fn get_for_frame(&mut self, x: u32, y: u32, z: u32, stamp: u32) -> (&mut Block, usize) {
        let (b, v) = self.slot(x, y, z);
        let mut pool = self.index[b];
        if pool == NO_BLOCK {
            pool = self.blocks.len() as u32;
            self.index[b] = pool;
            self.blocks.push(Block::new());
            self.block_coords.push([x >> 3, y >> 3, z >> 3]);
        }
        let block = &mut self.blocks[pool as usize];
        if block.stamp != stamp {
            block.stamp = stamp;
            block.hit = [0; 8];
        }
        (block, v)
    }
}

/// Precomputed, cheap robot/target membership test for points.
struct ExclusionTest {
    aabb_min: Vector3<f64>,
    aabb_max: Vector3<f64>,
    capsules: Vec<(Vector3<f64>, Vector3<f64>, f64, f64)>,
    target: Option<(Vector3<f64>, f64)>,
}

impl ExclusionTest {
    /// The test in grid units: world point p ↦ (p − origin) · inv_resolution.
    fn new(exclusion: &Exclusion<'_>, origin_m: &Vector3<f64>, inv_resolution: f64) -> Self {
        let to_grid = |p: &Point3<f64>| (p.coords - origin_m) * inv_resolution;
        let mut aabb_min = Vector3::repeat(f64::INFINITY);
        let mut aabb_max = Vector3::repeat(f64::NEG_INFINITY);
        let mut capsules = Vec::with_capacity(exclusion.robot_capsules_in_world.len());
        for capsule in exclusion.robot_capsules_in_world {
            let grow = (capsule.radius_m + exclusion.robot_margin_m.max(0.0)) * inv_resolution;
            let (a, b) = (to_grid(&capsule.a), to_grid(&capsule.b));
            if !(a.iter().chain(b.iter()).all(|v| v.is_finite()) && grow.is_finite()) {
                continue;
            }
            aabb_min = aabb_min.inf(&(a.inf(&b) - Vector3::repeat(grow)));
            aabb_max = aabb_max.sup(&(a.sup(&b) + Vector3::repeat(grow)));
            let ab = b - a;
            let len2 = ab.norm_squared();
            let inv = if len2 > f64::EPSILON { 1.0 / len2 } else { 0.0 };
            capsules.push((a, ab, inv, grow * grow));
        }
        let target = exclusion
            .target
            .filter(|s| {
                s.radius_m.is_finite() && s.center_in_world.coords.iter().all(|v| v.is_finite())
            })
            .map(|s| {
                let r = s.radius_m * inv_resolution;
                (to_grid(&s.center_in_world), r * r)
            });
        Self {
            aabb_min,
            aabb_max,
            capsules,
            target,
        }
    }

    #[inline(always)]
    fn excludes(&self, p: &Vector3<f64>) -> bool {
        if let Some((c, r2)) = self.target
            && (p - c).norm_squared() < r2
        {
            return true;
        }
        if p.x < self.aabb_min.x
            || p.y < self.aabb_min.y
            || p.z < self.aabb_min.z
            || p.x > self.aabb_max.x
            || p.y > self.aabb_max.y
            || p.z > self.aabb_max.z
        {
            return false;
        }
        self.capsules.iter().any(|(a, ab, inv, r2)| {
            let ap = p - a;
            let t = (ap.dot(ab) * inv).clamp(0.0, 1.0);
            (ap - ab * t).norm_squared() < *r2
        })
    }
}

/// Per-frame scratch kept between frames so that the hot path does not allocate.
#[derive(Default)]
struct Scratch {
    hits: Vec<[u16; 3]>,
    /// Per pixel, the depth (m) in front of which pass 2 clears; 0 for none.
    clear_depth: Vec<f32>,
    column_factor: Vec<f32>,

    /// Per column, the packed hit voxel key of the pixel above.
    above: Vec<u64>,
}

/// The occupancy map over the workspace box. See the module documentation.
pub struct OccupancyMap {
    config: MapConfig,
    origin_m: Vector3<f64>,
    inv_resolution: f64,
    storage: Storage,
    hit: i16,
    miss: i16,
    min: i16,
    max: i16,
    occupied_above: i16,
    stamp: u32,
    scratch: Scratch,
}

impl std::fmt::Debug for OccupancyMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OccupancyMap")
            .field("config", &self.config)
            .field("dims", &self.storage.dims)
            .field("allocated_blocks", &self.storage.blocks.len())
            .finish_non_exhaustive()
    }
}

fn fixed(value: f32) -> i16 {
    (value * LOG_ODDS_SCALE).round() as i16
}

impl OccupancyMap {
    pub fn new(config: MapConfig) -> Result<Self, PerceptionError> {
        config.validate()?;
        let mut dims = [0u32; 3];
        let mut block_dims = [0u32; 3];
        for axis in 0..3 {
            let extent = config.workspace_max_m[axis] - config.workspace_min_m[axis];
            // A hair under the exact quotient so that 3.0 / 0.05 is 60 voxels, not 61.
            dims[axis] = ((extent / config.resolution_m) - 1e-9).ceil().max(1.0) as u32;
            block_dims[axis] = dims[axis].div_ceil(BLOCK_SIDE);
        }
        let block_count = block_dims.iter().map(|&d| d as usize).product();
        Ok(Self {
            origin_m: Vector3::from(config.workspace_min_m),
            inv_resolution: 1.0 / config.resolution_m,
            storage: Storage {
                dims,
                block_dims,
                index: vec![NO_BLOCK; block_count],
                blocks: Vec::new(),
                block_coords: Vec::new(),
            },
            hit: fixed(config.log_odds_hit),
            miss: fixed(config.log_odds_miss),
            min: fixed(config.log_odds_min),
            max: fixed(config.log_odds_max),
            occupied_above: fixed(config.occupied_above),
            stamp: 0,
            scratch: Scratch::default(),
            config,
        })
    }

    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    pub fn resolution_m(&self) -> f64 {
        self.config.resolution_m
    }

    /// Voxels along x, y, z.
    pub fn dims(&self) -> [u32; 3] {
        self.storage.dims
    }

    /// The lower corner of the grid (the workspace box's lower corner).
    pub fn origin_m(&self) -> Point3<f64> {
        Point3::from(self.origin_m)
    }

    /// How many consecutive misses turn a voxel at the upper clamp free: the bound on how
    /// many frames that see through a cell an obstacle left it stays occupied.
    pub fn misses_to_free(&self) -> u32 {
        let span = i32::from(self.max) - i32::from(self.occupied_above);
        (span as f64 / -f64::from(self.miss)).floor() as u32 + 1
    }

    /// The voxel holding `point_in_world`, if it is inside the box.
    pub fn key_of(&self, point_in_world: &Point3<f64>) -> Option<VoxelKey> {
        let g = (point_in_world.coords - self.origin_m) * self.inv_resolution;
        let dims = self.storage.dims;
        let in_axis = |v: f64, d: u32| v >= 0.0 && v < f64::from(d);
        (in_axis(g.x, dims[0]) && in_axis(g.y, dims[1]) && in_axis(g.z, dims[2])).then(|| {
            VoxelKey {
                x: g.x as u32,
                y: g.y as u32,
                z: g.z as u32,
            }
        })
    }

    /// The centre of a voxel in the world frame.
    pub fn center_of(&self, key: VoxelKey) -> Point3<f64> {
        let r = self.config.resolution_m;
        Point3::from(
            self.origin_m
                + Vector3::new(
                    (f64::from(key.x) + 0.5) * r,
                    (f64::from(key.y) + 0.5) * r,
                    (f64::from(key.z) + 0.5) * r,
                ),
        )
    }

    fn in_grid(&self, key: VoxelKey) -> bool {
        let d = self.storage.dims;
        key.x < d[0] && key.y < d[1] && key.z < d[2]
    }

    /// The voxel's log-odds, `None` when unknown (or outside the grid).
    pub fn log_odds(&self, key: VoxelKey) -> Option<f32> {
        if !self.in_grid(key) {
            return None;
        }
        let (block, v) = self.storage.get(key.x, key.y, key.z)?;
        let value = block.log_odds[v];
        (value != UNKNOWN).then(|| f32::from(value) / LOG_ODDS_SCALE)
    }

    /// What the map knows of the voxel `key`.
    pub fn occupancy_of(&self, key: VoxelKey) -> Occupancy {
        if !self.in_grid(key) {
            return Occupancy::Unknown;
        }
        match self.storage.get(key.x, key.y, key.z) {
            None => Occupancy::Unknown,
            Some((block, v)) => self.classify(block.log_odds[v]),
        }
    }

    /// What the map knows of the point's voxel (unknown outside the box).
    pub fn occupancy_at(&self, point_in_world: &Point3<f64>) -> Occupancy {
        self.key_of(point_in_world)
            .map_or(Occupancy::Unknown, |key| self.occupancy_of(key))
    }

    #[inline(always)]
    fn classify(&self, value: i16) -> Occupancy {
        if value == UNKNOWN {
            Occupancy::Unknown
        } else if value > self.occupied_above {
            Occupancy::Occupied
        } else {
            Occupancy::Free
        }
    }

    /// Calls `f` for every occupied voxel, block by block.
    pub fn for_each_occupied(&self, mut f: impl FnMut(VoxelKey)) {
        let dims = self.storage.dims;
        for (block, coords) in self.storage.blocks.iter().zip(&self.storage.block_coords) {
            for (v, &value) in block.log_odds.iter().enumerate() {
                if value != UNKNOWN && value > self.occupied_above {
                    let key = VoxelKey {
                        x: coords[0] * 8 + (v as u32 & 7),
                        y: coords[1] * 8 + ((v as u32 >> 3) & 7),
                        z: coords[2] * 8 + (v as u32 >> 6),
                    };
                    if key.x < dims[0] && key.y < dims[1] && key.z < dims[2] {
                        f(key);
                    }
                }
            }
        }
    }

    /// Every occupied voxel (allocates; for tests and tools).
    pub fn occupied_keys(&self) -> Vec<VoxelKey> {
        let mut keys = Vec::new();
        self.for_each_occupied(|key| keys.push(key));
        keys
    }

    /// Writes 1 for occupied, 0 otherwise into a dense x-fastest array of the grid.
    pub(crate) fn write_occupied_dense(&self, out: &mut [u8]) {
        let [nx, ny, _] = self.storage.dims;
        out.fill(0);
        self.for_each_occupied(|k| {
            out[k.x as usize + nx as usize * (k.y as usize + ny as usize * k.z as usize)] = 1;
        });
    }

    /// Allocated blocks (8³ voxels each).
    pub fn allocated_blocks(&self) -> usize {
        self.storage.blocks.len()
    }

    /// Bytes one allocated block costs (voxels, frame scratch bits, pool entry).
    pub const fn bytes_per_block() -> usize {
        std::mem::size_of::<Block>() + 12
    }

    /// Bytes the map's data holds now: the block index and the allocated blocks. This is
    /// what grows with the observed space.
    pub fn memory_bytes(&self) -> usize {
        self.storage.index.capacity() * 4 + self.storage.blocks.len() * Self::bytes_per_block()
    }

    /// Bytes of per-frame scratch kept between frames (sized by the camera, not the map).
    pub fn scratch_bytes(&self) -> usize {
        self.scratch.hits.capacity() * 6
            + self.scratch.clear_depth.capacity() * 4
            + self.scratch.column_factor.capacity() * 4
            + self.scratch.above.capacity() * 8
    }

    /// Applies one hit (`occupied`) or one miss to the voxel `key`, as a ray would. For
    /// ground-truth maps and tests; does nothing outside the grid.
    pub fn apply_observation(&mut self, key: VoxelKey, occupied: bool) {
        if !self.in_grid(key) {
            return;
        }
        let (block, vi) = self.storage.get_for_frame(key.x, key.y, key.z, self.stamp);
        let value = &mut block.log_odds[vi];
        let base = if *value == UNKNOWN { 0 } else { *value };
        *value = if occupied {
            base.saturating_add(self.hit).min(self.max)
        } else {
            base.saturating_add(self.miss).max(self.min)
        };
    }

    /// Forgets everything (keeps the allocation of the index).
    pub fn clear(&mut self) {
        self.storage.index.fill(NO_BLOCK);
        self.storage.blocks.clear();
        self.storage.block_coords.clear();
    }

    /// Fuses each frame in turn, with the same exclusion (robot and target at the frames'
    /// common stamp). Each frame gives each voxel at most one hit or one miss.
    pub fn integrate(
        &mut self,
        frames: &[CameraFrame<'_>],
        exclusion: &Exclusion<'_>,
    ) -> Result<IntegrationStats, PerceptionError> {
        let mut total = IntegrationStats::default();
        for frame in frames {
            let stats = self.integrate_frame(frame, exclusion)?;
            total.points += stats.points;
            total.points_excluded += stats.points_excluded;
            total.hit_voxels += stats.hit_voxels;
            total.voxels_checked += stats.voxels_checked;
            total.voxels_cleared += stats.voxels_cleared;
        }
        Ok(total)
    }

    /// Fuses one frame. See the module documentation for the steps.
    pub fn integrate_frame(
        &mut self,
        frame: &CameraFrame<'_>,
        exclusion: &Exclusion<'_>,
    ) -> Result<IntegrationStats, PerceptionError> {
        frame.depth.check_matches(frame.intrinsics)?;
        frame.range.validate()?;
        let pose = &frame.world_from_camera;
        let pose_finite = pose.translation.vector.iter().all(|v| v.is_finite())
            && pose.rotation.coords.iter().all(|v| v.is_finite());
        if !pose_finite {
            return Err(PerceptionError::NonFinitePose);
        }
        self.stamp = self.stamp.wrapping_add(1).max(1);
        let mut stats = IntegrationStats::default();
        self.mark_hits(frame, exclusion, &mut stats);
        self.carve_free_space(frame, &mut stats);
        stats.hit_voxels = self.scratch.hits.len();
        let (hit, max, stamp) = (self.hit, self.max, self.stamp);
        for &key in &self.scratch.hits {
            let (block, vi) = self.storage.get_for_frame(
                u32::from(key[0]),
                u32::from(key[1]),
                u32::from(key[2]),
                stamp,
            );
            let value = &mut block.log_odds[vi];
            let base = if *value == UNKNOWN { 0 } else { *value };
            *value = base.saturating_add(hit).min(max);
        }
        Ok(stats)
    }

    /// Pass 1: back-projects every pixel, drops robot and target points, and collects the
    /// distinct voxels that hold a point (marking them in the blocks' hit bits). Also
    /// writes, per pixel, the depth up to which pass 2 may clear.
    ///
    #[inline(never)]
    fn mark_hits(
        &mut self,
        frame: &CameraFrame<'_>,
        exclusion: &Exclusion<'_>,
        stats: &mut IntegrationStats,
    ) {
        let pose = &frame.world_from_camera;
        // Work in grid units: world point p ↦ (p − origin) / resolution.
        let inv_r = self.inv_resolution;
        let rotation = pose.rotation.to_rotation_matrix().into_inner() * inv_r;
        let origin_g = (pose.translation.vector - self.origin_m) * inv_r;
        let k = frame.intrinsics;
        let (width, height) = (k.width as usize, k.height as usize);
        let scratch = &mut self.scratch;
        scratch.column_factor.clear();
        scratch
            .column_factor
            .extend((0..width).map(|u| ((u as f64 - k.cx) / k.fx) as f32));
        scratch.above.clear();
        scratch.above.resize(width, NO_KEY);

        scratch.hits.clear();
        scratch.clear_depth.clear();
        scratch.clear_depth.resize(width * height, 0.0);

        let scale = frame.depth.depth_scale_m_per_unit() as f32;
        let (min_z, max_z) = (frame.range.min_m as f32, frame.range.max_m as f32);
        let invalid_clear = if self.config.clear_invalid_pixels {
            max_z
        } else {
            0.0
        };
        let dims = self.storage.dims;
        let [nx, ny, nz] = [dims[0] as f32, dims[1] as f32, dims[2] as f32];
        let stamp = self.stamp;
        let pixels = frame.depth.pixels();
        let exclusion = ExclusionTest::new(exclusion, &self.origin_m, inv_r);
        let screen_all = exclusion.target.is_some();
        let [amin_x, amin_y, amin_z] = exclusion.aabb_min.map(|v| v as f32).into();
        let [amax_x, amax_y, amax_z] = exclusion.aabb_max.map(|v| v as f32).into();
        let [ox, oy, oz] = [origin_g.x as f32, origin_g.y as f32, origin_g.z as f32];
        let [cxx, cxy, cxz] = [
            rotation[(0, 0)] as f32,
            rotation[(1, 0)] as f32,
            rotation[(2, 0)] as f32,
        ];
        let mut last_hit = NO_KEY;
        // The lower corner of `last_hit` in grid units; +∞ while there is none.
        let mut last_lo = [f32::INFINITY; 3];
        let mut measured_count = 0usize;
        for v in 0..height {
            let row_factor = (v as f64 - k.cy) / k.fy;
            let row_dir = rotation.column(1) * row_factor + rotation.column(2);
            let [rx, ry, rz] = [row_dir.x as f32, row_dir.y as f32, row_dir.z as f32];
            let row = &pixels[v * width..(v + 1) * width];
            let clear_row = &mut scratch.clear_depth[v * width..(v + 1) * width];
            for u in 0..width {
                let raw = row[u];
                if raw == 0 {
                    clear_row[u] = invalid_clear;
                    continue;
                }
                let z = f32::from(raw) * scale;
                if z < min_z {
                    continue;
                }
                measured_count += 1;
                if z > max_z {
                    clear_row[u] = max_z;
                    continue;
                }
                clear_row[u] = z;
                let f = scratch.column_factor[u];
                let gx = ox + (rx + cxx * f) * z;
                let gy = oy + (ry + cxy * f) * z;
                let gz = oz + (rz + cxz * f) * z;
                // Fast path: inside the voxel the previous pixel landed in (no conversions).
                if gx >= last_lo[0]
                    && gx < last_lo[0] + 1.0
                    && gy >= last_lo[1]
                    && gy < last_lo[1] + 1.0
                    && gz >= last_lo[2]
                    && gz < last_lo[2] + 1.0
                {
                    scratch.above[u] = last_hit;
                    continue;
                }
                if !(gx >= 0.0 && gy >= 0.0 && gz >= 0.0 && gx < nx && gy < ny && gz < nz) {
                    continue;
                }
                let key = u64::from(gx as u16)
                    | (u64::from(gy as u16) << 16)
                    | (u64::from(gz as u16) << 32);
                let corner = [
                    f32::from(key as u16),
                    f32::from((key >> 16) as u16),
                    f32::from((key >> 32) as u16),
                ];
                // Same voxel as the previous pixel or the pixel above: nothing new.
                if key == last_hit || key == scratch.above[u] {
                    last_hit = key;
                    last_lo = corner;
                    scratch.above[u] = key;
                    continue;
                }
                let screen = screen_all
                    || (gx >= amin_x
                        && gy >= amin_y
                        && gz >= amin_z
                        && gx <= amax_x
                        && gy <= amax_y
                        && gz <= amax_z);
                if screen {
                    let f = f64::from(f);
                    let g = origin_g + (row_dir + rotation.column(0) * f) * f64::from(z);
                    if exclusion.excludes(&g) {
                        stats.points_excluded += 1;
                        continue;
                    }
                }
                last_hit = key;
                last_lo = corner;
                scratch.above[u] = key;
                let [x, y, z] = [
                    key as u32 & 0xFFFF,
                    (key >> 16) as u32 & 0xFFFF,
                    (key >> 32) as u32,
                ];
                let (block, vi) = self.storage.get_for_frame(x, y, z, stamp);
                if !test_and_set(&mut block.hit, vi) {
                    scratch.hits.push([x as u16, y as u16, z as u16]);
                }
            }
        }
        stats.points += measured_count;
    }

    /// Pass 2: every voxel of the grid inside the camera's view is projected into the
    /// image; if its far corner lies in front of the depth measured at its centre's pixel,
    /// the ray through it saw free space and it gets a miss (unless it holds a hit of
    /// this frame).
    #[inline(never)]
    fn carve_free_space(&mut self, frame: &CameraFrame<'_>, stats: &mut IntegrationStats) {
        let k = frame.intrinsics;
        let (width, height) = (k.width as usize, k.height as usize);
        let r = self.config.resolution_m;
        let max_z = frame.range.max_m;
        // The view's bounding box in voxels: the camera and its image corners at max range.
        let pose = &frame.world_from_camera;
        let mut lo = pose.translation.vector;
        let mut hi = lo;
        for (u, v) in [
            (0.0, 0.0),
            (width as f64, 0.0),
            (0.0, height as f64),
            (width as f64, height as f64),
        ] {
            let corner = pose * Point3::from(k.ray_in_camera(u - 0.5, v - 0.5) * max_z);
            lo = lo.inf(&corner.coords);
            hi = hi.sup(&corner.coords);
        }
        let dims = self.storage.dims;
        let to_cell = |v: f64, axis: usize, round_up: bool| -> u32 {
            let g = (v - self.origin_m[axis]) * self.inv_resolution;
            let g = if round_up { g.ceil() } else { g.floor() };
            g.clamp(0.0, f64::from(dims[axis])) as u32
        };
        let lo_cell = [
            to_cell(lo.x, 0, false),
            to_cell(lo.y, 1, false),
            to_cell(lo.z, 2, false),
        ];
        let hi_cell = [
            to_cell(hi.x, 0, true),
            to_cell(hi.y, 1, true),
            to_cell(hi.z, 2, true),
        ];
        if (0..3).any(|a| lo_cell[a] >= hi_cell[a]) {
            return;
        }

        // Camera-frame coordinates of voxel centres, stepped incrementally (f32 is plenty:
        // the workspace is metres wide and the test has a margin of most of a voxel).
        let camera_from_world = pose.inverse();
        let step = camera_from_world.rotation.to_rotation_matrix().into_inner() * r;
        let [sxx, sxy, sxz] = [
            step[(0, 0)] as f32,
            step[(1, 0)] as f32,
            step[(2, 0)] as f32,
        ];
        let far_corner = (r * 3f64.sqrt() / 2.0) as f32;
        let (fx, fy) = (k.fx as f32, k.fy as f32);
        // Nearest pixel: index = floor(coordinate + 0.5).
        let (cx, cy) = (k.cx as f32 + 0.5, k.cy as f32 + 0.5);
        let (w_f, h_f) = (width as f32, height as f32);
        let clear_depth = &self.scratch.clear_depth;
        let (miss, min, stamp) = (self.miss, self.min, self.stamp);
        let mut checked = 0usize;
        let mut cleared = 0usize;
        let block_lo = [lo_cell[0] >> 3, lo_cell[1] >> 3, lo_cell[2] >> 3];
        let block_hi = [
            (hi_cell[0] - 1) >> 3,
            (hi_cell[1] - 1) >> 3,
            (hi_cell[2] - 1) >> 3,
        ];
        // Block culling: a block whose bounding sphere lies outside the view frustum (side
        // planes through the image's outer pixel edges, z > 0, z < max range) is skipped.
        let planes: Vec<Vector3<f64>> = [
            Vector3::new(1.0, 0.0, (0.5 + k.cx) / k.fx),
            Vector3::new(-1.0, 0.0, (width as f64 - 0.5 - k.cx) / k.fx),
            Vector3::new(0.0, 1.0, (0.5 + k.cy) / k.fy),
            Vector3::new(0.0, -1.0, (height as f64 - 0.5 - k.cy) / k.fy),
        ]
        .iter()
        .map(|n| n.normalize())
        .collect();
        let block_radius = 8.0 * r * 3f64.sqrt() / 2.0;
        for bz in block_lo[2]..=block_hi[2] {
            for by in block_lo[1]..=block_hi[1] {
                for bx in block_lo[0]..=block_hi[0] {
                    let block_center = self.origin_m
                        + Vector3::new(
                            (f64::from(bx) * 8.0 + 4.0) * r,
                            (f64::from(by) * 8.0 + 4.0) * r,
                            (f64::from(bz) * 8.0 + 4.0) * r,
                        );
                    let c = camera_from_world * Point3::from(block_center);
                    if c.z < -block_radius
                        || c.z > max_z + block_radius
                        || planes.iter().any(|n| n.dot(&c.coords) < -block_radius)
                    {
                        continue;
                    }
                    let x_range = (bx * 8).max(lo_cell[0])..(bx * 8 + 8).min(hi_cell[0]);
                    let y_range = (by * 8).max(lo_cell[1])..(by * 8 + 8).min(hi_cell[1]);
                    let z_range = (bz * 8).max(lo_cell[2])..(bz * 8 + 8).min(hi_cell[2]);
                    let mut block_slot: Option<usize> = None;
                    for z in z_range.clone() {
                        for y in y_range.clone() {
                            let x0 = x_range.start;
                            let center = self.origin_m
                                + Vector3::new(
                                    (f64::from(x0) + 0.5) * r,
                                    (f64::from(y) + 0.5) * r,
                                    (f64::from(z) + 0.5) * r,
                                );
                            let c = camera_from_world * Point3::from(center);
                            let (mut px, mut py, mut pz) = (c.x as f32, c.y as f32, c.z as f32);
                            for x in x_range.clone() {
                                let (hx, hy, hz) = (px, py, pz);
                                px += sxx;
                                py += sxy;
                                pz += sxz;
                                if hz <= 0.0 {
                                    continue;
                                }
                                checked += 1;
                                let inv_z = 1.0 / hz;
                                let u = fx * hx * inv_z + cx;
                                let v = fy * hy * inv_z + cy;
                                if !(u >= 0.0 && v >= 0.0 && u < w_f && v < h_f) {
                                    continue;
                                }
                                let depth = clear_depth[v as usize * width + u as usize];
                                if hz + far_corner >= depth {
                                    continue;
                                }
                                let slot = *block_slot.get_or_insert_with(|| {
                                    self.storage.block_slot_for_frame(bx, by, bz, stamp)
                                });
                                let block = &mut self.storage.blocks[slot];
                                let vi = ((x & 7) | ((y & 7) << 3) | ((z & 7) << 6)) as usize;
                                if test(&block.hit, vi) {
                                    continue;
                                }
                                let value = &mut block.log_odds[vi];
                                let base = if *value == UNKNOWN { 0 } else { *value };
                                *value = base.saturating_add(miss).max(min);
                                cleared += 1;
                            }
                        }
                    }
                }
            }
        }
        stats.voxels_checked += checked;
        stats.voxels_cleared += cleared;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_box_has_the_scenario_dimensions() {
        let map = OccupancyMap::new(MapConfig::default()).unwrap();
        assert_eq!(map.dims(), [60, 70, 60]);
        assert_eq!(map.allocated_blocks(), 0);
        assert_eq!(map.misses_to_free(), 3);
    }

    #[test]
    fn config_is_validated() {
        let mut config = MapConfig {
            resolution_m: 0.0,
            ..MapConfig::default()
        };
        assert!(OccupancyMap::new(config.clone()).is_err());
        config.resolution_m = 0.05;
        config.log_odds_miss = 0.3;
        assert!(OccupancyMap::new(config).is_err());
        let huge = MapConfig {
            workspace_min_m: [-100.0; 3],
            workspace_max_m: [100.0; 3],
            resolution_m: 0.02,
            ..MapConfig::default()
        };
        assert!(OccupancyMap::new(huge).is_err());
        let json = r#"{"resolution_m": 0.02, "bogus": 1}"#;
        assert!(serde_json::from_str::<MapConfig>(json).is_err());
    }

    #[test]
    fn unknown_outside_and_before_observation() {
        let map = OccupancyMap::new(MapConfig::default()).unwrap();
        assert_eq!(
            map.occupancy_at(&Point3::new(0.0, 0.0, 1.0)),
            Occupancy::Unknown
        );
        assert_eq!(
            map.occupancy_at(&Point3::new(9.0, 0.0, 1.0)),
            Occupancy::Unknown
        );
    }
}
