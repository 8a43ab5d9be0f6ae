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
//! # Fusion of one frame (the SuperRay / Voxblox "fast" idea)
//!
//! 1. Every pixel is back-projected and placed in the world with the frame's
//!    `world_from_camera`. Points on the robot's capsules (plus a margin) or inside the
//!    target's exclusion sphere add no hit, but still clear the space in front of them.
//!    Invalid (zero) and beyond-range pixels clear up to the range limit and add no hit.
//!    Readings nearer than the minimum range are skipped.
//! 2. Endpoints are bundled per voxel: one ray per distinct endpoint voxel per frame
//!    (a per-block bitset stamped with the frame number dedupes them with no hashing).
//! 3. Each ray is walked voxel by voxel (Amanatides–Woo) from its endpoint back towards the
//!    camera, applying a miss to each voxel, and stops at the first voxel that an earlier
//!    ray of this frame already cleared: rays converge on the camera, so the walk near the
//!    camera is shared. A voxel that holds an endpoint of this frame never gets a miss from
//!    this frame.
//! 4. Endpoint voxels get a hit.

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
    /// Distinct rays cast (one per endpoint voxel, hits and clear-only rays together).
    pub rays: usize,
    /// Voxel visits while clearing (after early stops).
    pub voxels_walked: usize,
}

struct Block {
    log_odds: [i16; BLOCK_VOXELS],
    /// The frame whose scratch bits below are valid.
    stamp: u32,
    hit: [u64; 8],
    cleared: [u64; 8],
    ray_end: [u64; 8],
}

impl Block {
    fn new() -> Box<Self> {
        Box::new(Self {
            log_odds: [UNKNOWN; BLOCK_VOXELS],
            stamp: 0,
            hit: [0; 8],
            cleared: [0; 8],
            ray_end: [0; 8],
        })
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
    blocks: Vec<Box<Block>>,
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
        (pool != NO_BLOCK).then(|| (&*self.blocks[pool as usize], v))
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
        let block = &mut *self.blocks[pool as usize];
        if block.stamp != stamp {
            block.stamp = stamp;
            block.hit = [0; 8];
            block.cleared = [0; 8];
            block.ray_end = [0; 8];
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
    fn new(exclusion: &Exclusion<'_>) -> Self {
        let mut aabb_min = Vector3::repeat(f64::INFINITY);
        let mut aabb_max = Vector3::repeat(f64::NEG_INFINITY);
        let mut capsules = Vec::with_capacity(exclusion.robot_capsules_in_world.len());
        for capsule in exclusion.robot_capsules_in_world {
            let grow = capsule.radius_m + exclusion.robot_margin_m.max(0.0);
            let (a, b) = (capsule.a.coords, capsule.b.coords);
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
            .map(|s| (s.center_in_world.coords, s.radius_m * s.radius_m));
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
    clear_ends: Vec<[u16; 3]>,
    column_factor: Vec<f64>,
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

    /// Heap and inline bytes the map holds now: blocks, index and scratch.
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.storage.index.capacity() * 4
            + self.storage.blocks.capacity() * std::mem::size_of::<Box<Block>>()
            + self.storage.blocks.len() * std::mem::size_of::<Block>()
            + self.storage.block_coords.capacity() * 12
            + (self.scratch.hits.capacity() + self.scratch.clear_ends.capacity()) * 6
            + self.scratch.column_factor.capacity() * 8
    }

    /// Forgets everything (keeps the allocation of the index).
    pub fn clear(&mut self) {
        self.storage.index.fill(NO_BLOCK);
        self.storage.blocks.clear();
        self.storage.block_coords.clear();
    }

    /// Fuses each frame in turn, with the same exclusion (robot and target at the frames'
    /// common stamp). Clearing is per frame: each frame's rays stop only at voxels that
    /// the same frame already cleared.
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
            total.rays += stats.rays;
            total.voxels_walked += stats.voxels_walked;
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
        let exclusion = ExclusionTest::new(exclusion);

        // Work in grid units: world point p ↦ (p − origin) / resolution.
        let inv_r = self.inv_resolution;
        let rotation = pose.rotation.to_rotation_matrix().into_inner() * inv_r;
        let origin_g = (pose.translation.vector - self.origin_m) * inv_r;
        let (col_x, col_y, col_z) = (
            rotation.column(0).into_owned(),
            rotation.column(1).into_owned(),
            rotation.column(2).into_owned(),
        );
        let k = frame.intrinsics;
        let (width, height) = (k.width as usize, k.height as usize);
        self.scratch.column_factor.clear();
        self.scratch
            .column_factor
            .extend((0..width).map(|u| (u as f64 - k.cx) / k.fx));
        self.scratch.hits.clear();
        self.scratch.clear_ends.clear();

        let scale = frame.depth.depth_scale_m_per_unit();
        let (min_z, max_z) = (frame.range.min_m, frame.range.max_m);
        let dims = self.storage.dims;
        let dims_f = [f64::from(dims[0]), f64::from(dims[1]), f64::from(dims[2])];
        let inside = |g: &Vector3<f64>| {
            g.x >= 0.0
                && g.y >= 0.0
                && g.z >= 0.0
                && g.x < dims_f[0]
                && g.y < dims_f[1]
                && g.z < dims_f[2]
        };
        let stamp = self.stamp;
        let pixels = frame.depth.pixels();
        let clear_invalid = self.config.clear_invalid_pixels;
        let origin_m = self.origin_m;
        let r_m = self.config.resolution_m;

        // The voxel of the previous pixel's endpoint, to skip repeats cheaply.
        let mut last_hit = [u16::MAX; 3];
        let mut last_clear = [u16::MAX; 3];
        for v in 0..height {
            let row_factor = (v as f64 - k.cy) / k.fy;
            let row_dir = col_y * row_factor + col_z;
            let row = &pixels[v * width..(v + 1) * width];
            for (u, &raw) in row.iter().enumerate() {
                let dir = row_dir + col_x * self.scratch.column_factor[u];
                let z = f64::from(raw) * scale;
                let clear_to = if raw == 0 {
                    if !clear_invalid {
                        continue;
                    }
                    max_z
                } else if z < min_z {
                    continue;
                } else if z > max_z {
                    stats.points += 1;
                    max_z
                } else {
                    stats.points += 1;
                    let g = origin_g + dir * z;
                    let world = g * r_m + origin_m;
                    if exclusion.excludes(&world) {
                        stats.points_excluded += 1;
                        z
                    } else if inside(&g) {
                        let key = [g.x as u16, g.y as u16, g.z as u16];
                        if key != last_hit {
                            last_hit = key;
                            let (block, vi) = self.storage.get_for_frame(
                                u32::from(key[0]),
                                u32::from(key[1]),
                                u32::from(key[2]),
                                stamp,
                            );
                            if !test_and_set(&mut block.hit, vi) {
                                self.scratch.hits.push(key);
                            }
                        }
                        continue;
                    } else {
                        z
                    }
                };
                // A clear-only ray from the camera to depth `clear_to`, clipped to the box.
                let end = origin_g + dir * clear_to;
                let Some(key) = clip_end(&origin_g, &end, dims_f) else {
                    continue;
                };
                if key != last_clear {
                    last_clear = key;
                    let (block, vi) = self.storage.get_for_frame(
                        u32::from(key[0]),
                        u32::from(key[1]),
                        u32::from(key[2]),
                        stamp,
                    );
                    if !test_and_set(&mut block.ray_end, vi) {
                        self.scratch.clear_ends.push(key);
                    }
                }
            }
        }

        stats.hit_voxels = self.scratch.hits.len();
        stats.rays = self.scratch.hits.len() + self.scratch.clear_ends.len();
        let origin = [origin_g.x, origin_g.y, origin_g.z];
        let miss = self.miss;
        let min = self.min;
        let mut walked = 0usize;
        for (list, skip_first) in [
            (&self.scratch.hits, true),
            (&self.scratch.clear_ends, false),
        ] {
            for &start in list.iter() {
                walked += walk_and_clear(
                    &mut self.storage,
                    start,
                    origin,
                    skip_first,
                    stamp,
                    miss,
                    min,
                );
            }
        }
        stats.voxels_walked = walked;

        let (hit, max) = (self.hit, self.max);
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
}

/// The voxel where the segment from `origin` to `end` (grid units) last lies in the grid,
/// or `None` if the segment misses the grid.
fn clip_end(origin: &Vector3<f64>, end: &Vector3<f64>, dims: [f64; 3]) -> Option<[u16; 3]> {
    let d = end - origin;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for axis in 0..3 {
        let (o, dv, hi) = (origin[axis], d[axis], dims[axis]);
        if dv.abs() < 1e-12 {
            if o < 0.0 || o >= hi {
                return None;
            }
            continue;
        }
        let (mut ta, mut tb) = ((0.0 - o) / dv, (hi - o) / dv);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
        if t0 > t1 {
            return None;
        }
    }
    let p = origin + d * t1;
    let key = |v: f64, hi: f64| v.clamp(0.0, hi - 1.0) as u16;
    Some([key(p.x, dims[0]), key(p.y, dims[1]), key(p.z, dims[2])])
}

/// Walks from the centre of voxel `start` towards `origin` (grid units), applying a miss to
/// each voxel, and stops at the first voxel already cleared this frame, at the origin's
/// voxel, or at the grid's edge. Voxels holding a hit of this frame get no miss. Returns
/// the number of voxels visited.
fn walk_and_clear(
    storage: &mut Storage,
    start: [u16; 3],
    origin: [f64; 3],
    skip_first: bool,
    stamp: u32,
    miss: i16,
    min: i16,
) -> usize {
    let mut cell = [
        i32::from(start[0]),
        i32::from(start[1]),
        i32::from(start[2]),
    ];
    let dims = [
        storage.dims[0] as i32,
        storage.dims[1] as i32,
        storage.dims[2] as i32,
    ];
    let mut step = [0i32; 3];
    let mut t_max = [f64::INFINITY; 3];
    let mut t_delta = [f64::INFINITY; 3];
    for axis in 0..3 {
        let p0 = f64::from(cell[axis]) + 0.5;
        let d = origin[axis] - p0;
        if d > 0.0 {
            step[axis] = 1;
            t_delta[axis] = 1.0 / d;
            t_max[axis] = 0.5 * t_delta[axis];
        } else if d < 0.0 {
            step[axis] = -1;
            t_delta[axis] = -1.0 / d;
            t_max[axis] = 0.5 * t_delta[axis];
        }
    }
    let mut visited = 0usize;
    let mut first = true;
    loop {
        let (block, vi) =
            storage.get_for_frame(cell[0] as u32, cell[1] as u32, cell[2] as u32, stamp);
        if test_and_set(&mut block.cleared, vi) {
            break;
        }
        visited += 1;
        if !(first && skip_first) && !test(&block.hit, vi) {
            let value = &mut block.log_odds[vi];
            let base = if *value == UNKNOWN { 0 } else { *value };
            *value = base.saturating_add(miss).max(min);
        }
        first = false;
        let axis = if t_max[0] < t_max[1] {
            if t_max[0] < t_max[2] { 0 } else { 2 }
        } else if t_max[1] < t_max[2] {
            1
        } else {
            2
        };
        if t_max[axis] > 1.0 {
            break;
        }
        cell[axis] += step[axis];
        if cell[axis] < 0 || cell[axis] >= dims[axis] {
            break;
        }
        t_max[axis] += t_delta[axis];
    }
    visited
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

    #[test]
    fn clip_end_finds_the_last_voxel_in_the_grid() {
        let dims = [10.0, 10.0, 10.0];
        let o = Vector3::new(5.5, 5.5, 5.5);
        assert_eq!(
            clip_end(&o, &Vector3::new(25.0, 5.5, 5.5), dims),
            Some([9, 5, 5])
        );
        assert_eq!(
            clip_end(&o, &Vector3::new(7.5, 5.5, 5.5), dims),
            Some([7, 5, 5])
        );
        let outside = Vector3::new(-5.0, -5.0, 20.0);
        assert_eq!(
            clip_end(&outside, &Vector3::new(-5.0, -1.0, 30.0), dims),
            None
        );
    }
}
