//! The reachability map and its queries.
//!
//! Per cell the map keeps one bit per member of the orientation set: whether IK reached
//! the pose (cell centre, that orientation) inside the joint limits and free of
//! self-collision. From the bits:
//!
//! - `V(p)` (the paper's): the share of the set reachable at a cell, trilinearly
//!   interpolated between cell centres, with its (piecewise-constant-in-cell) gradient.
//! - `V(p, R)` (orientation-aware): per cell, a kernel-weighted share over the members
//!   near `R` ([`OrientationKernel`]), `Σ_k w_k(R) b_k / Σ_k w_k(R)`, trilinearly
//!   interpolated between cell centres; smooth in `R`, with an analytic gradient in both
//!   position and rotation.
//!
//! Both are in [0, 1] and never NaN. Map queries take base-frame poses; [`PlacedMap`]
//! takes world-frame poses through a `world_from_base` and returns world-frame gradients.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::ReachError;
use crate::chain::ChainId;
use crate::grid::Grid;
use crate::orientation::{self, OrientationKernel};

/// The kernel's default support radius as a multiple of the set's covering radius.
pub const DEFAULT_KERNEL_RADIUS_FACTOR: f64 = 1.25;

/// The orientation set a map was built over.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationSet {
    /// The members, as rotations `base_from_tip` (the tip's orientation in the base).
    pub quaternions: Vec<UnitQuaternion<f64>>,
    /// The same as `[x, y, z, w]`.
    pub(crate) packed: Vec<[f64; 4]>,
    /// The same by component, in blocks of 64 (padded with zero quaternions, which never
    /// fall inside a kernel), for the query's vectorised dot products.
    pub(crate) blocks: Vec<[[f64; 64]; 4]>,
    /// The largest angle from any rotation to its nearest member, radians (estimated over
    /// a fixed probe set).
    pub covering_radius_rad: f64,
}

impl OrientationSet {
    /// The super-Fibonacci set of `count` members (see [`crate::orientation`]).
    pub fn super_fibonacci(count: usize) -> Self {
        let quaternions = orientation::super_fibonacci(count);
        let covering_radius_rad = orientation::covering_radius(&quaternions);
        Self::from_parts(quaternions, covering_radius_rad)
    }

    pub(crate) fn from_parts(
        quaternions: Vec<UnitQuaternion<f64>>,
        covering_radius_rad: f64,
    ) -> Self {
        let packed = orientation::pack(&quaternions);
        let mut blocks = vec![[[0.0; 64]; 4]; packed.len().div_ceil(64)];
        for (k, q) in packed.iter().enumerate() {
            for (c, v) in q.iter().enumerate() {
                blocks[k / 64][c][k % 64] = *v;
            }
        }
        Self {
            quaternions,
            packed,
            blocks,
            covering_radius_rad,
        }
    }

    pub fn len(&self) -> usize {
        self.quaternions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.quaternions.is_empty()
    }

    /// The member nearest to `rotation` and the angle to it.
    pub fn nearest(&self, rotation: &UnitQuaternion<f64>) -> (usize, f64) {
        let (k, d) = orientation::nearest(&self.packed, rotation);
        (k, 2.0 * d.min(1.0).acos())
    }

    /// The default kernel for `V(p, R)`: support radius 1.25 × the covering radius, so
    /// every rotation has members within it and a few share its weight (about 7 of 64).
    pub fn default_kernel(&self) -> OrientationKernel {
        OrientationKernel::new(DEFAULT_KERNEL_RADIUS_FACTOR * self.covering_radius_rad)
    }
}

/// A reachability map: the identity it was built for, the grid, the orientation set and
/// one bit per (cell, orientation).
#[derive(Debug, Clone)]
pub struct ReachabilityMap {
    pub(crate) chain: ChainId,
    pub(crate) build_hash: u64,
    pub(crate) grid: Grid,
    pub(crate) orientations: OrientationSet,
    pub(crate) words_per_cell: usize,
    pub(crate) bits: Vec<u64>,
    /// Derived: the share of the set reachable per cell.
    pub(crate) scores: Vec<f32>,
}

/// A value and its gradient with respect to the tip's pose (position per metre, rotation
/// per radian of a left-applied rotation vector `R ↦ exp([δω]×) R`), both in the frame
/// the query was made in.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ScoreGradient {
    pub value: f64,
    pub position: Vector3<f64>,
    pub rotation: Vector3<f64>,
}

impl ReachabilityMap {
    /// A map from its parts (the builder and the loader use this; tests use it to make
    /// synthetic maps). `bits` holds `ceil(|orientations| / 64)` words per cell, cell by
    /// cell in grid order, member `k` at bit `k % 64` of word `k / 64`.
    pub fn from_parts(
        chain: ChainId,
        build_hash: u64,
        grid: Grid,
        orientations: OrientationSet,
        bits: Vec<u64>,
    ) -> Result<Self, ReachError> {
        let n = orientations.len();
        if n == 0 {
            return Err(ReachError::Corrupt {
                reason: "the orientation set is empty".into(),
            });
        }
        let words_per_cell = n.div_ceil(64);
        let expected = grid.num_cells() * words_per_cell;
        if bits.len() != expected {
            return Err(ReachError::Corrupt {
                reason: format!("expected {expected} words of cell data, got {}", bits.len()),
            });
        }
        let spare = words_per_cell * 64 - n;
        if spare > 0 {
            let mask = !0u64 << (64 - spare);
            if bits
                .chunks(words_per_cell)
                .any(|cell| cell[words_per_cell - 1] & mask != 0)
            {
                return Err(ReachError::Corrupt {
                    reason: "cell data sets bits beyond the orientation set".into(),
                });
            }
        }
        let scale = 1.0 / n as f64;
        let scores = bits
            .chunks(words_per_cell)
            .map(|cell| {
                let count: u32 = cell.iter().map(|w| w.count_ones()).sum();
                (f64::from(count) * scale) as f32
            })
            .collect();
        Ok(Self {
            chain,
            build_hash,
            grid,
            orientations,
            words_per_cell,
            bits,
            scores,
        })
    }

    pub fn chain(&self) -> &ChainId {
        &self.chain
    }

    /// The hash of the build configuration the map was made with.
    pub fn build_hash(&self) -> u64 {
        self.build_hash
    }

    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    pub fn orientations(&self) -> &OrientationSet {
        &self.orientations
    }

    /// An error unless the map was built for `expected` (same robot, same chain hash).
    pub fn check_chain(&self, expected: &ChainId) -> Result<(), ReachError> {
        let found = &self.chain;
        if found.robot_name != expected.robot_name {
            return Err(ReachError::WrongRobot {
                map_robot: found.robot_name.clone(),
                expected_robot: expected.robot_name.clone(),
            });
        }
        if found.hash != expected.hash
            || found.base_link != expected.base_link
            || found.tip_link != expected.tip_link
        {
            return Err(ReachError::WrongChain {
                robot: found.robot_name.clone(),
                map_chain: format!(
                    "{} → {} (hash {:016x})",
                    found.base_link, found.tip_link, found.hash
                ),
                expected_chain: format!(
                    "{} → {} (hash {:016x})",
                    expected.base_link, expected.tip_link, expected.hash
                ),
            });
        }
        Ok(())
    }

    /// Whether member `k` of the orientation set is reachable at cell `cell`.
    #[inline]
    pub fn reachable(&self, cell: usize, k: usize) -> bool {
        let word = self.bits[cell * self.words_per_cell + k / 64];
        (word >> (k % 64)) & 1 == 1
    }

    /// The share of the orientation set reachable at a cell (the paper's cell value).
    #[inline]
    pub fn cell_score(&self, cell: usize) -> f64 {
        f64::from(self.scores[cell])
    }

    /// The raw cell data (`words_per_cell` words per cell).
    pub fn bits(&self) -> &[u64] {
        &self.bits
    }

    pub fn words_per_cell(&self) -> usize {
        self.words_per_cell
    }

    /// `V(p)` for a tip position in the base frame.
    pub fn value(&self, p_in_base: &Point3<f64>) -> f64 {
        if !finite_point(p_in_base) {
            return 0.0;
        }
        let (cells, weights) = self.grid.corner_weights(p_in_base);
        let mut v = 0.0;
        for (&cell, weight) in cells.iter().zip(&weights) {
            if cell != usize::MAX {
                v += weight * self.cell_score(cell);
            }
        }
        v.clamp(0.0, 1.0)
    }

    /// `V(p)` and its gradient (base frame, per metre; zero rotation part).
    pub fn value_and_gradient(&self, p_in_base: &Point3<f64>) -> ScoreGradient {
        if !finite_point(p_in_base) {
            return ScoreGradient::default();
        }
        let c = self.grid.corners(p_in_base);
        let mut out = ScoreGradient::default();
        for i in 0..8 {
            if c.cells[i] != usize::MAX {
                let s = self.cell_score(c.cells[i]);
                out.value += c.weights[i] * s;
                out.position += c.d_weights[i] * s;
            }
        }
        out.value = out.value.clamp(0.0, 1.0);
        out
    }

    /// `V(p, R)` for a tip pose `base_from_tip`.
    pub fn pose_value(&self, base_from_tip: &Isometry3<f64>, kernel: &OrientationKernel) -> f64 {
        self.pose_query(base_from_tip, kernel, false).value
    }

    /// `V(p, R)` and its gradient (base frame).
    pub fn pose_value_and_gradient(
        &self,
        base_from_tip: &Isometry3<f64>,
        kernel: &OrientationKernel,
    ) -> ScoreGradient {
        self.pose_query(base_from_tip, kernel, true)
    }

    // Indexed loops over fixed-size arrays: they vectorise, where iterator adapters here
    // were left as calls.
    #[allow(clippy::needless_range_loop)]
    fn pose_query(
        &self,
        base_from_tip: &Isometry3<f64>,
        kernel: &OrientationKernel,
        gradient: bool,
    ) -> ScoreGradient {
        let p = Point3::from(base_from_tip.translation.vector);
        let q = &base_from_tip.rotation;
        if !finite_point(&p) || !q.coords.iter().all(|v| v.is_finite()) {
            return ScoreGradient::default();
        }
        let c = self.grid.corners(&p);
        // The corners' cell data offsets; corners outside the grid have weight 0 and read
        // an all-zero word.
        let mut offsets = [usize::MAX; 8];
        for i in 0..8 {
            if c.cells[i] != usize::MAX {
                offsets[i] = c.cells[i] * self.words_per_cell;
            }
        }
        // V = Σ_k w_k a_k / Σ_k w_k with a_k = Σ_corners t_c b_ck, over the set in blocks
        // of 64: kernel weights for the whole block (branch-free), then only the members
        // inside the kernel's support (a bit mask) and reachable at a corner are summed.
        let mut num = 0.0;
        let mut den = 0.0;
        let mut d_num_p = [0.0; 3];
        let mut d_num_r = Vector3::zeros();
        let mut d_den_r = Vector3::zeros();
        let qc = q.coords;
        let (qx, qy, qz, qw) = (qc.x, qc.y, qc.z, qc.w);
        let qv = Vector3::new(qx, qy, qz);
        let inv = 1.0 / kernel.support_s();
        let mut dots = [0.0f64; 64];
        let mut weights = [0.0f64; 64];
        for (b, block) in self.orientations.blocks.iter().enumerate() {
            let mut support = 0u64;
            for j in 0..64 {
                let d = block[0][j] * qx + block[1][j] * qy + block[2][j] * qz + block[3][j] * qw;
                let x = (1.0 - (1.0 - d * d) * inv).max(0.0);
                dots[j] = d;
                weights[j] = x * x * x;
                support |= u64::from(x > 0.0) << j;
            }
            if support == 0 {
                continue;
            }
            let mut words = [0u64; 8];
            for i in 0..8 {
                if offsets[i] != usize::MAX {
                    words[i] = self.bits[offsets[i] + b] & support;
                }
            }
            let mut m = support;
            while m != 0 {
                den += weights[m.trailing_zeros() as usize];
                m &= m - 1;
            }
            for i in 0..8 {
                let mut sum = 0.0;
                let mut m = words[i];
                while m != 0 {
                    sum += weights[m.trailing_zeros() as usize];
                    m &= m - 1;
                }
                num += c.weights[i] * sum;
                if gradient {
                    for a in 0..3 {
                        d_num_p[a] += c.d_weights[i][a] * sum;
                    }
                }
            }
            if gradient {
                let mut m = support;
                while m != 0 {
                    let j = m.trailing_zeros() as usize;
                    m &= m - 1;
                    let mut a = 0.0;
                    for i in 0..8 {
                        a += c.weights[i] * ((words[i] >> j) & 1) as f64;
                    }
                    // ∂w/∂δω = (∂w/∂s)(∂s/∂d)(∂d/∂δω) = (−3x²/s_h)(−2d)·½(w v_k − w_k v + v × v_k).
                    let m_k = &self.orientations.packed[b * 64 + j];
                    let vk = Vector3::new(m_k[0], m_k[1], m_k[2]);
                    let d = dots[j];
                    let x = 1.0 - (1.0 - d * d) * inv;
                    let dd = 0.5 * (vk * qw - qv * m_k[3] + qv.cross(&vk));
                    let dw = dd * (6.0 * d * x * x * inv);
                    d_num_r += dw * a;
                    d_den_r += dw;
                }
            }
        }
        let d_num_p = Vector3::from(d_num_p);
        if den <= 0.0 {
            // The kernel is narrower than the set's gaps here: use the nearest member.
            let (k, _) = self.orientations.nearest(q);
            let (word, bit) = (k / 64, k % 64);
            let mut out = ScoreGradient::default();
            for i in 0..8 {
                if offsets[i] != usize::MAX && (self.bits[offsets[i] + word] >> bit) & 1 == 1 {
                    out.value += c.weights[i];
                    out.position += c.d_weights[i];
                }
            }
            out.value = out.value.clamp(0.0, 1.0);
            return out;
        }
        let value = num / den;
        let mut out = ScoreGradient {
            value: value.clamp(0.0, 1.0),
            ..ScoreGradient::default()
        };
        if gradient {
            out.position = d_num_p / den;
            out.rotation = (d_num_r - d_den_r * value) / den;
        }
        out
    }
}

fn finite_point(p: &Point3<f64>) -> bool {
    p.coords.iter().all(|v| v.is_finite())
}

/// Which score F_reach reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReachMode {
    /// `V(p)`: the share of all orientations reachable at the camera's position (the
    /// paper's). The default, to reproduce the paper.
    #[default]
    Position,
    /// `V(p, R)`: the share of orientations near the camera's own orientation.
    Pose,
}

/// How a [`PlacedMap`] answers. Unknown keys are rejected.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReachQueryConfig {
    /// Default `position`.
    pub mode: ReachMode,
    /// The kernel's support radius for `pose` mode, radians. Default: 1.25 × the map's
    /// orientation-set covering radius (1.05 rad for 64 orientations, so 1.31 rad).
    pub kernel_radius_rad: Option<f64>,
}

/// A map placed in the world: takes world-frame camera poses (`world_from_tip`, the tip
/// being the map's tip link, e.g. `camera_optical_frame`) and answers in the world frame.
/// Cheap to clone (the map is shared); `Send + Sync`.
#[derive(Debug, Clone)]
pub struct PlacedMap {
    map: Arc<ReachabilityMap>,
    base_from_world: Isometry3<f64>,
    world_from_base: Isometry3<f64>,
    mode: ReachMode,
    kernel: OrientationKernel,
}

impl PlacedMap {
    pub fn new(
        map: Arc<ReachabilityMap>,
        world_from_base: Isometry3<f64>,
        config: &ReachQueryConfig,
    ) -> Self {
        let kernel = match config.kernel_radius_rad {
            Some(r) => OrientationKernel::new(r),
            None => map.orientations.default_kernel(),
        };
        Self {
            base_from_world: world_from_base.inverse(),
            world_from_base,
            map,
            mode: config.mode,
            kernel,
        }
    }

    pub fn map(&self) -> &ReachabilityMap {
        &self.map
    }

    pub fn mode(&self) -> ReachMode {
        self.mode
    }

    pub fn kernel(&self) -> &OrientationKernel {
        &self.kernel
    }

    pub fn world_from_base(&self) -> &Isometry3<f64> {
        &self.world_from_base
    }

    /// The configured score (`V(p)` or `V(p, R)`) of a world-frame tip pose. In [0, 1].
    pub fn score(&self, world_from_tip: &Isometry3<f64>) -> f64 {
        let base_from_tip = self.base_from_world * world_from_tip;
        match self.mode {
            ReachMode::Position => self
                .map
                .value(&Point3::from(base_from_tip.translation.vector)),
            ReachMode::Pose => self.map.pose_value(&base_from_tip, &self.kernel),
        }
    }

    /// The configured score and its gradient, in the world frame (the rotation part is
    /// per radian of a world-frame rotation vector applied on the left, as the planner's
    /// `PoseGradient` has it).
    pub fn score_and_gradient(&self, world_from_tip: &Isometry3<f64>) -> ScoreGradient {
        let base_from_tip = self.base_from_world * world_from_tip;
        let in_base = match self.mode {
            ReachMode::Position => self
                .map
                .value_and_gradient(&Point3::from(base_from_tip.translation.vector)),
            ReachMode::Pose => self
                .map
                .pose_value_and_gradient(&base_from_tip, &self.kernel),
        };
        // p_b = R_bw p_w + t and δω_b = R_bw δω_w, so ∇_w = R_wb ∇_b.
        let r = self.world_from_base.rotation;
        ScoreGradient {
            value: in_base.value,
            position: r * in_base.position,
            rotation: r * in_base.rotation,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::synthetic_map;

    #[test]
    fn values_stay_in_the_unit_interval_and_are_never_nan() {
        let map = synthetic_map(0.1, 64, 7);
        let kernel = map.orientations().default_kernel();
        let far = Point3::new(1e9, -1e9, 3.0);
        assert_eq!(map.value(&far), 0.0);
        assert_eq!(map.value(&Point3::new(f64::NAN, 0.0, 0.0)), 0.0);
        for i in 0..2000 {
            let t = i as f64 * 0.013;
            let p = Point3::new(t.sin() * 0.9, (1.7 * t).cos() * 0.9, 0.36 + (0.3 * t).sin());
            let v = map.value(&p);
            assert!((0.0..=1.0).contains(&v));
            let r = UnitQuaternion::from_euler_angles(t, 2.0 * t, -t);
            let pose = Isometry3::from_parts(p.coords.into(), r);
            let g = map.pose_value_and_gradient(&pose, &kernel);
            assert!((0.0..=1.0).contains(&g.value));
            assert!(
                g.position
                    .iter()
                    .chain(g.rotation.iter())
                    .all(|v| v.is_finite())
            );
            assert!((g.value - map.pose_value(&pose, &kernel)).abs() < 1e-12);
        }
    }

    #[test]
    fn position_value_is_the_cell_share_at_centres() {
        let map = synthetic_map(0.1, 64, 3);
        for cell in (0..map.grid().num_cells()).step_by(97) {
            let v = map.value(&map.grid().center(cell));
            assert!((v - map.cell_score(cell)).abs() < 1e-6);
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        let map = synthetic_map(0.1, 64, 11);
        let kernel = map.orientations().default_kernel();
        let placed = PlacedMap::new(
            Arc::new(map.clone()),
            Isometry3::from_parts(
                nalgebra::Translation3::new(-1.0, 0.5, 0.8),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
            ),
            &ReachQueryConfig {
                mode: ReachMode::Pose,
                kernel_radius_rad: None,
            },
        );
        let h = 1e-6;
        let mut checked = 0;
        for i in 0..200 {
            let t = i as f64 * 0.37;
            // Keep off cell-centre planes where the trilinear gradient jumps.
            let p = Point3::new(
                0.5 * t.sin() + 0.013,
                0.5 * (0.7 * t).cos() + 0.021,
                0.36 + 0.4 * (1.3 * t).sin(),
            );
            let r = UnitQuaternion::from_euler_angles(t, 0.5 * t, -0.3 * t);
            let pose = Isometry3::from_parts(p.coords.into(), r);
            let g = map.pose_value_and_gradient(&pose, &kernel);
            let gp = map.value_and_gradient(&p);
            for axis in 0..3 {
                let mut e = Vector3::zeros();
                e[axis] = h;
                let plus = Isometry3::from_parts((p.coords + e).into(), r);
                let minus = Isometry3::from_parts((p.coords - e).into(), r);
                let fd =
                    (map.pose_value(&plus, &kernel) - map.pose_value(&minus, &kernel)) / (2.0 * h);
                assert!(
                    (fd - g.position[axis]).abs() < 1e-4,
                    "position {axis}: {fd} vs {}",
                    g.position[axis]
                );
                let fdp = (map.value(&(p + e)) - map.value(&(p - e))) / (2.0 * h);
                assert!((fdp - gp.position[axis]).abs() < 1e-4);
                let plus =
                    Isometry3::from_parts(p.coords.into(), UnitQuaternion::from_scaled_axis(e) * r);
                let minus = Isometry3::from_parts(
                    p.coords.into(),
                    UnitQuaternion::from_scaled_axis(-e) * r,
                );
                let fd =
                    (map.pose_value(&plus, &kernel) - map.pose_value(&minus, &kernel)) / (2.0 * h);
                assert!(
                    (fd - g.rotation[axis]).abs() < 1e-4,
                    "rotation {axis}: {fd} vs {}",
                    g.rotation[axis]
                );
            }
            // World-frame gradient through the placement.
            let world_from_tip = placed.world_from_base() * pose;
            let gw = placed.score_and_gradient(&world_from_tip);
            assert!((gw.value - g.value).abs() < 1e-12);
            for axis in 0..3 {
                let mut e = Vector3::zeros();
                e[axis] = h;
                let mut plus = world_from_tip;
                plus.translation.vector += e;
                let mut minus = world_from_tip;
                minus.translation.vector -= e;
                let fd = (placed.score(&plus) - placed.score(&minus)) / (2.0 * h);
                assert!((fd - gw.position[axis]).abs() < 1e-4);
                let mut plus = world_from_tip;
                plus.rotation = UnitQuaternion::from_scaled_axis(e) * plus.rotation;
                let mut minus = world_from_tip;
                minus.rotation = UnitQuaternion::from_scaled_axis(-e) * minus.rotation;
                let fd = (placed.score(&plus) - placed.score(&minus)) / (2.0 * h);
                assert!((fd - gw.rotation[axis]).abs() < 1e-4);
            }
            if g.rotation.norm() > 1e-3 {
                checked += 1;
            }
        }
        assert!(
            checked > 20,
            "too few poses with a rotation gradient: {checked}"
        );
    }

    #[test]
    fn pose_value_follows_the_reachable_orientations() {
        // One cell where only member 5 is reachable: V(p, R) is high at member 5's
        // orientation and 0 far from it; V(p) is 1/64 everywhere in the cell.
        let mut map = synthetic_map(0.1, 64, 0);
        map.bits.iter_mut().for_each(|w| *w = 0);
        let cell = map.grid().cell_of(&Point3::new(0.0, 0.0, 0.36)).unwrap();
        map.bits[cell] = 1 << 5;
        let map = ReachabilityMap::from_parts(
            map.chain.clone(),
            0,
            map.grid.clone(),
            map.orientations.clone(),
            map.bits.clone(),
        )
        .unwrap();
        let kernel = map.orientations().default_kernel();
        let centre = map.grid().center(cell);
        let at = |r: UnitQuaternion<f64>| {
            map.pose_value(&Isometry3::from_parts(centre.coords.into(), r), &kernel)
        };
        let q5 = map.orientations().quaternions[5];
        assert!(at(q5) > 0.3, "{}", at(q5));
        let near = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.9) * q5;
        assert!(at(near) < at(q5));
        let far = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI) * q5;
        assert_eq!(at(far), 0.0);
        assert!((map.value(&centre) - 1.0 / 64.0).abs() < 1e-6);
    }
}
