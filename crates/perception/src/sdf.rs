//! The signed distance field over the map's occupied cells.
//!
//! # What it stores
//!
//! One `f32` per cell of the map's grid (dense over the workspace box: 1 MiB at 5 cm for
//! the scenario box), at the cell's centre:
//! - a free or unknown cell: the exact Euclidean distance from its centre to the nearest
//!   occupied cell's centre, minus half a voxel (so that the zero level sits on the faces
//!   of the occupied cells), clamped to [`SdfConfig::max_distance_m`];
//! - an occupied cell: minus the distance to the nearest non-occupied cell's centre, plus
//!   half a voxel (the penetration depth), exact up to
//!   [`SdfConfig::max_penetration_voxels`] and clamped beyond.
//!
//! Unknown cells count as free. A depth camera sees surfaces, so what lies behind them is
//! unknown; counting unknown as an obstacle would wrap every seen object in a shadow that
//! reaches to the box's walls, and the eye-in-hand camera, which looks where the arm goes,
//! plus the external camera, which watches the arm's surroundings, keep the space the arm
//! moves through observed. The planner's thresholds (u_col = 1.0 m, u_occl = 0.3 m) are
//! below the default 2 m truncation.
//!
//! # How it is computed
//!
//! Exact squared Euclidean distance transform (Felzenszwalb & Huttenlocher 2012): a
//! linear two-sweep pass along x, then the lower envelope of parabolas along y and z.
//! Lines with no occupied cell in reach are skipped. Penetration depths come from a search
//! of a precomputed, distance-sorted ball of offsets around each occupied cell.
//!
//! Queries interpolate trilinearly between cell centres and return the analytic gradient
//! of the interpolant. Outside the box the field continues with the distance to the box
//! (the map knows nothing there).

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use sightline_robot::DistanceField;

use crate::PerceptionError;
use crate::map::OccupancyMap;

/// The field's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SdfConfig {
    /// Distances are exact up to this and clamped beyond it. Default 2.0 m (the planner's
    /// u_col is 1.0 m, u_occl 0.3 m).
    pub max_distance_m: f64,
    /// Penetration depth inside occupied cells is exact up to this many voxels and clamped
    /// beyond. Default 4 (20 cm at 5 cm voxels).
    pub max_penetration_voxels: u32,
}

impl Default for SdfConfig {
    fn default() -> Self {
        Self {
            max_distance_m: 2.0,
            max_penetration_voxels: 4,
        }
    }
}

/// A cone of sight: apex at the camera, base a disc (or sphere) of `base_radius_m` around
/// the target's centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewCone {
    pub apex_in_world: Point3<f64>,
    pub base_center_in_world: Point3<f64>,
    pub base_radius_m: f64,
}

/// The signed clearance between a view cone and the occupied cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConeClearance {
    /// Minimum over the cone's axis samples of `sdf(p(t)) − t·base_radius_m`: the distance
    /// from the ball of the local cone radius around each axis point to the nearest
    /// obstacle. Negative when an obstacle cuts into the cone.
    pub distance_m: f64,
    /// d distance / d apex (the camera's position), the target held fixed.
    pub gradient_wrt_apex: Vector3<f64>,
    /// d distance / d base centre (the target's position), the camera held fixed.
    pub gradient_wrt_base_center: Vector3<f64>,
    /// The axis sample where the minimum is, and its fraction `t` from apex (0) to base (1).
    pub closest_axis_point_in_world: Point3<f64>,
    pub axis_fraction: f64,
}

const FAR: f32 = 1.0e20;

/// The most cells the dense field takes (about 290 MiB): the scenario box at 1 cm is 31.5 M.
pub const MAX_CELLS: usize = 1 << 25;

/// The signed distance field. Build with [`SignedDistanceField::new`], refresh each step
/// with [`SignedDistanceField::update`], query through [`DistanceField`].
#[derive(Clone)]
pub struct SignedDistanceField {
    config: SdfConfig,
    resolution_m: f64,
    inv_resolution: f64,
    /// World position of cell (0, 0, 0)'s centre.
    first_center_m: Vector3<f64>,
    /// World position of the last cell's centre.
    last_center_m: Vector3<f64>,
    dims: [usize; 3],
    distance_m: Vec<f32>,
    occupied: Vec<u8>,
    squared: Vec<f32>,
    inside_offsets: Vec<(isize, [i32; 3], f32)>,
    occupied_cells: usize,
    line_f: Vec<f32>,
    line_h: Vec<f32>,
    line_v: Vec<u32>,
    line_z: Vec<f32>,
}

impl std::fmt::Debug for SignedDistanceField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SignedDistanceField")
            .field("config", &self.config)
            .field("dims", &self.dims)
            .field("occupied_cells", &self.occupied_cells)
            .finish_non_exhaustive()
    }
}

impl SignedDistanceField {
    /// A field over `map`'s grid, empty (every distance at the clamp) until updated.
    pub fn new(map: &OccupancyMap, config: SdfConfig) -> Result<Self, PerceptionError> {
        if !(config.max_distance_m.is_finite() && config.max_distance_m > 0.0) {
            return Err(PerceptionError::InvalidConfig {
                field: "max_distance_m",
                reason: format!("{} is not positive", config.max_distance_m),
            });
        }
        if config.max_penetration_voxels == 0 || config.max_penetration_voxels > 32 {
            return Err(PerceptionError::InvalidConfig {
                field: "max_penetration_voxels",
                reason: "must be within 1..=32".into(),
            });
        }
        let d = map.dims();
        let dims = [d[0] as usize, d[1] as usize, d[2] as usize];
        let cells = dims[0] * dims[1] * dims[2];
        if cells > MAX_CELLS {
            return Err(PerceptionError::InvalidConfig {
                field: "resolution_m",
                reason: format!(
                    "a dense field over {}×{}×{} cells is over the limit of {MAX_CELLS}; use a \
                     coarser map or a smaller box",
                    dims[0], dims[1], dims[2]
                ),
            });
        }
        let r = map.resolution_m();
        let box_min_m = map.origin_m().coords;
        let box_max_m =
            box_min_m + Vector3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) * r;
        let reach = config.max_penetration_voxels as i32;
        let mut inside_offsets = Vec::new();
        for z in -reach..=reach {
            for y in -reach..=reach {
                for x in -reach..=reach {
                    let len2 = x * x + y * y + z * z;
                    if len2 == 0 || len2 > reach * reach {
                        continue;
                    }
                    let linear = x as isize
                        + dims[0] as isize * (y as isize + dims[1] as isize * z as isize);
                    inside_offsets.push((linear, [x, y, z], (len2 as f32).sqrt()));
                }
            }
        }
        inside_offsets.sort_by(|a, b| a.2.total_cmp(&b.2));
        let longest = dims.iter().copied().max().unwrap_or(1);
        Ok(Self {
            resolution_m: r,
            inv_resolution: 1.0 / r,
            first_center_m: box_min_m + Vector3::repeat(r / 2.0),
            last_center_m: box_max_m - Vector3::repeat(r / 2.0),
            dims,
            distance_m: vec![config.max_distance_m as f32; cells],
            occupied: vec![0; cells],
            squared: vec![FAR; cells],
            inside_offsets,
            occupied_cells: 0,
            line_f: vec![0.0; longest],
            line_h: vec![0.0; longest],
            line_v: vec![0; longest],
            line_z: vec![0.0; longest + 1],
            config,
        })
    }

    pub fn config(&self) -> &SdfConfig {
        &self.config
    }

    /// Occupied cells at the last update.
    pub fn occupied_cells(&self) -> usize {
        self.occupied_cells
    }

    /// Cells along x, y, z: the map's grid.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Cell edge (m): the map's resolution.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// World position of cell (0, 0, 0)'s centre.
    pub fn first_center_m(&self) -> Vector3<f64> {
        self.first_center_m
    }

    /// The map's occupancy at the last update, one byte a cell (1 occupied, 0 not), x
    /// fastest: cell (x, y, z) is at `x + nx * (y + ny * z)`. A dense copy that a caller
    /// can take in one `memcpy` and read elsewhere (the planner service's map view).
    pub fn occupied_grid(&self) -> &[u8] {
        &self.occupied
    }

    /// Bytes held (field, occupancy copy and scratch).
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.distance_m.capacity() * 4
            + self.squared.capacity() * 4
            + self.occupied.capacity()
            + self.inside_offsets.capacity() * std::mem::size_of::<(isize, [i32; 3], f32)>()
            + (self.line_f.capacity() + self.line_h.capacity() + self.line_z.capacity()) * 4
            + self.line_v.capacity() * 4
    }

    /// Recomputes the whole field from `map`'s occupied cells.
    pub fn update(&mut self, map: &OccupancyMap) -> Result<(), PerceptionError> {
        let d = map.dims();
        if [d[0] as usize, d[1] as usize, d[2] as usize] != self.dims {
            return Err(PerceptionError::SizeMismatch {
                what: "map cells against field cells",
                expected: self.distance_m.len(),
                actual: d.iter().map(|&v| v as usize).product(),
            });
        }
        map.write_occupied_dense(&mut self.occupied);
        self.occupied_cells = self.occupied.iter().filter(|&&o| o != 0).count();
        self.transform();
        self.finish();
        Ok(())
    }

    /// Squared distances (in cells²) from every cell centre to the nearest occupied one.
    fn transform(&mut self) {
        let [nx, ny, nz] = self.dims;
        // Pass 1, along x: two sweeps per row.
        for row in 0..ny * nz {
            let occ = &self.occupied[row * nx..(row + 1) * nx];
            let out = &mut self.squared[row * nx..(row + 1) * nx];
            let mut last: Option<usize> = None;
            for x in 0..nx {
                if occ[x] != 0 {
                    last = Some(x);
                }
                out[x] = last.map_or(FAR, |l| ((x - l) * (x - l)) as f32);
            }
            let mut next: Option<usize> = None;
            for x in (0..nx).rev() {
                if occ[x] != 0 {
                    next = Some(x);
                }
                if let Some(n) = next {
                    let d = ((n - x) * (n - x)) as f32;
                    if d < out[x] {
                        out[x] = d;
                    }
                }
            }
        }
        // Pass 2, along y (stride nx); pass 3, along z (stride nx·ny).
        for z in 0..nz {
            for x in 0..nx {
                let base = x + nx * ny * z;
                self.envelope_line(base, nx, ny);
            }
        }
        for y in 0..ny {
            for x in 0..nx {
                let base = x + nx * y;
                self.envelope_line(base, nx * ny, nz);
            }
        }
    }

    /// Felzenszwalb–Huttenlocher lower envelope along one strided line, in place.
    fn envelope_line(&mut self, base: usize, stride: usize, n: usize) {
        let f = &mut self.line_f[..n];
        let mut first = usize::MAX;
        for (q, slot) in f.iter_mut().enumerate() {
            *slot = self.squared[base + q * stride];
            if *slot < FAR && first == usize::MAX {
                first = q;
            }
        }
        if first == usize::MAX {
            return;
        }
        // h[q] = f[q] + q², the parabola's height term; v the envelope's parabolas, z the
        // boundaries between them (z[k + 1] = +∞ is the sentinel after the last).
        let h = &mut self.line_h[..n];
        for (q, (h, &f)) in h.iter_mut().zip(f.iter()).enumerate() {
            *h = f + (q * q) as f32;
        }
        let v = &mut self.line_v[..n];
        let z = &mut self.line_z[..n + 1];
        let mut k = 0usize;
        v[0] = first as u32;
        z[0] = f32::NEG_INFINITY;
        z[1] = f32::INFINITY;
        for q in first + 1..n {
            if f[q] >= FAR {
                continue;
            }
            let hq = h[q];
            loop {
                let p = v[k] as usize;
                let s = (hq - h[p]) / (2 * (q - p)) as f32;
                if s > z[k] {
                    k += 1;
                    v[k] = q as u32;
                    z[k] = s;
                    z[k + 1] = f32::INFINITY;
                    break;
                }
                // z[0] is −∞, so k > 0 here.
                k -= 1;
            }
        }
        let mut k = 0usize;
        for q in 0..n {
            let qf = q as f32;
            while z[k + 1] < qf {
                k += 1;
            }
            let p = v[k] as usize;
            let dq = q.abs_diff(p);
            self.squared[base + q * stride] = (dq * dq) as f32 + f[p];
        }
    }

    /// Turns squared cell distances into signed metres, adds penetration depths.
    fn finish(&mut self) {
        let r = self.resolution_m as f32;
        let half = r / 2.0;
        let max = self.config.max_distance_m as f32;
        for (out, &sq) in self.distance_m.iter_mut().zip(&self.squared) {
            *out = if sq >= FAR {
                max
            } else {
                (sq.sqrt() * r - half).min(max)
            };
        }
        if self.occupied_cells == 0 {
            return;
        }
        let [nx, ny, nz] = self.dims;
        let deepest = -((self.config.max_penetration_voxels as f32 + 0.5) * r);
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let i = x + nx * (y + ny * z);
                    if self.occupied[i] == 0 {
                        continue;
                    }
                    let mut depth = deepest;
                    for &(linear, [ox, oy, oz], len) in &self.inside_offsets {
                        let (qx, qy, qz) = (x as i32 + ox, y as i32 + oy, z as i32 + oz);
                        let outside = qx < 0
                            || qy < 0
                            || qz < 0
                            || qx >= nx as i32
                            || qy >= ny as i32
                            || qz >= nz as i32;
                        if outside || self.occupied[(i as isize + linear) as usize] == 0 {
                            depth = -(len * r - half);
                            break;
                        }
                    }
                    self.distance_m[i] = depth;
                }
            }
        }
    }

    /// The stored value at a cell centre (for tests and tools).
    pub fn cell_value_m(&self, x: usize, y: usize, z: usize) -> Option<f64> {
        let [nx, ny, nz] = self.dims;
        (x < nx && y < ny && z < nz).then(|| f64::from(self.distance_m[x + nx * (y + ny * z)]))
    }

    /// Trilinear value and gradient inside the grid of centres; the point is clamped to it.
    fn interpolate(&self, g: [f64; 3]) -> (f64, Vector3<f64>) {
        let [nx, ny, _] = self.dims;
        let mut i0 = [0usize; 3];
        let mut i1 = [0usize; 3];
        let mut t = [0.0f64; 3];
        for axis in 0..3 {
            let n = self.dims[axis];
            let c = g[axis].clamp(0.0, (n - 1) as f64);
            let lo = (c.floor() as usize).min(n.saturating_sub(2));
            i0[axis] = lo;
            i1[axis] = (lo + 1).min(n - 1);
            t[axis] = if i1[axis] == lo { 0.0 } else { c - lo as f64 };
        }
        let at = |x: usize, y: usize, z: usize| f64::from(self.distance_m[x + nx * (y + ny * z)]);
        let c000 = at(i0[0], i0[1], i0[2]);
        let c100 = at(i1[0], i0[1], i0[2]);
        let c010 = at(i0[0], i1[1], i0[2]);
        let c110 = at(i1[0], i1[1], i0[2]);
        let c001 = at(i0[0], i0[1], i1[2]);
        let c101 = at(i1[0], i0[1], i1[2]);
        let c011 = at(i0[0], i1[1], i1[2]);
        let c111 = at(i1[0], i1[1], i1[2]);
        let [tx, ty, tz] = t;
        let c00 = c000 + (c100 - c000) * tx;
        let c10 = c010 + (c110 - c010) * tx;
        let c01 = c001 + (c101 - c001) * tx;
        let c11 = c011 + (c111 - c011) * tx;
        let c0 = c00 + (c10 - c00) * ty;
        let c1 = c01 + (c11 - c01) * ty;
        let value = c0 + (c1 - c0) * tz;
        let dx0 = (c100 - c000) + ((c110 - c010) - (c100 - c000)) * ty;
        let dx1 = (c101 - c001) + ((c111 - c011) - (c101 - c001)) * ty;
        let dx = dx0 + (dx1 - dx0) * tz;
        let dy = (c10 - c00) + ((c11 - c01) - (c10 - c00)) * tz;
        let dz = c1 - c0;
        // Flat along an axis of a single cell.
        let mask = |axis: usize, v: f64| if i1[axis] == i0[axis] { 0.0 } else { v };
        let gradient = Vector3::new(mask(0, dx), mask(1, dy), mask(2, dz)) * self.inv_resolution;
        (value, gradient)
    }

    fn sample(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let max = self.config.max_distance_m;
        if !p.coords.iter().all(|v| v.is_finite()) {
            return (max, Vector3::zeros());
        }
        let g = (p.coords - self.first_center_m) * self.inv_resolution;
        let (mut value, mut gradient) = self.interpolate([g.x, g.y, g.z]);
        // Outside the cell centres' box: the distance to it combines with the field there.
        let clamped = p.coords.sup(&self.first_center_m).inf(&self.last_center_m);
        let outward = p.coords - clamped;
        let out = outward.norm();
        if out > 0.0 {
            if value > 0.0 {
                let total = (value * value + out * out).sqrt();
                gradient = (gradient * value + outward) / total;
                value = total;
            } else {
                value += out;
                gradient = outward / out;
            }
        }
        if value >= max {
            (max, Vector3::zeros())
        } else {
            (value, gradient)
        }
    }

    /// The signed clearance between `cone` and the occupied cells: samples the cone's axis
    /// every half voxel and subtracts the local cone radius from the field there.
    pub fn cone_clearance(&self, cone: &ViewCone) -> ConeClearance {
        let axis = cone.base_center_in_world - cone.apex_in_world;
        let length = axis.norm();
        let samples = if length.is_finite() {
            ((length / (self.resolution_m / 2.0)).ceil() as usize).clamp(1, 10_000) + 1
        } else {
            1
        };
        let radius = if cone.base_radius_m.is_finite() {
            cone.base_radius_m.max(0.0)
        } else {
            0.0
        };
        let mut best = ConeClearance {
            distance_m: f64::INFINITY,
            gradient_wrt_apex: Vector3::zeros(),
            gradient_wrt_base_center: Vector3::zeros(),
            closest_axis_point_in_world: cone.apex_in_world,
            axis_fraction: 0.0,
        };
        for i in 0..samples {
            let t = if samples == 1 {
                0.0
            } else {
                i as f64 / (samples - 1) as f64
            };
            let p = cone.apex_in_world + axis * t;
            let (d, grad) = self.sample(&p);
            let clearance = d - t * radius;
            if clearance < best.distance_m {
                best = ConeClearance {
                    distance_m: clearance,
                    gradient_wrt_apex: grad * (1.0 - t),
                    gradient_wrt_base_center: grad * t,
                    closest_axis_point_in_world: p,
                    axis_fraction: t,
                };
            }
        }
        if !best.distance_m.is_finite() {
            best.distance_m = self.config.max_distance_m;
        }
        best
    }
}

impl DistanceField for SignedDistanceField {
    fn distance_m(&self, point_in_world: &Point3<f64>) -> f64 {
        self.sample(point_in_world).0
    }

    fn distance_and_gradient(&self, point_in_world: &Point3<f64>) -> (f64, Vector3<f64>) {
        self.sample(point_in_world)
    }

    fn max_range_m(&self) -> f64 {
        self.config.max_distance_m
    }
}
