//! The cell grid: an axis-aligned box of cubic cells in the robot's base frame.

use nalgebra::{Point3, Vector3};

/// Cells of side `resolution_m`; cell `(i, j, k)` has its centre at
/// `min_corner + (i + ½, j + ½, k + ½)·resolution`. A map's value at a cell is the value
/// of the pose at its centre; between centres it is interpolated trilinearly, and beyond
/// the outermost centres it falls to 0 over half a cell (cells outside the box count 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub min_corner_in_base: Point3<f64>,
    pub resolution_m: f64,
    /// Cells along x, y, z.
    pub dims: [usize; 3],
}

/// The eight cells around a point and their trilinear weights.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Corners {
    /// Cell indices; `usize::MAX` for a corner outside the grid (it counts 0).
    pub cells: [usize; 8],
    pub weights: [f64; 8],
    /// ∂weight/∂p, per metre.
    pub d_weights: [Vector3<f64>; 8],
}

impl Grid {
    /// A cube of side `2·half_extent_m` centred on `center_in_base`, with as many whole
    /// cells as fit (at least one) and centred on it.
    pub fn cube(center_in_base: Point3<f64>, half_extent_m: f64, resolution_m: f64) -> Self {
        let n = ((2.0 * half_extent_m / resolution_m).round() as usize).max(1);
        let half = 0.5 * n as f64 * resolution_m;
        Self {
            min_corner_in_base: center_in_base - Vector3::repeat(half),
            resolution_m,
            dims: [n, n, n],
        }
    }

    pub fn num_cells(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    pub fn index(&self, ijk: [usize; 3]) -> usize {
        (ijk[2] * self.dims[1] + ijk[1]) * self.dims[0] + ijk[0]
    }

    pub fn coords(&self, index: usize) -> [usize; 3] {
        let i = index % self.dims[0];
        let j = (index / self.dims[0]) % self.dims[1];
        let k = index / (self.dims[0] * self.dims[1]);
        [i, j, k]
    }

    pub fn center(&self, index: usize) -> Point3<f64> {
        let [i, j, k] = self.coords(index);
        self.min_corner_in_base
            + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * self.resolution_m
    }

    /// The far corner of the box.
    pub fn max_corner_in_base(&self) -> Point3<f64> {
        self.min_corner_in_base
            + Vector3::new(
                self.dims[0] as f64,
                self.dims[1] as f64,
                self.dims[2] as f64,
            ) * self.resolution_m
    }

    /// The cell containing `p`, if any.
    pub fn cell_of(&self, p: &Point3<f64>) -> Option<usize> {
        let u = (p - self.min_corner_in_base) / self.resolution_m;
        let mut ijk = [0usize; 3];
        for a in 0..3 {
            let f = u[a].floor();
            if !(f >= 0.0 && f < self.dims[a] as f64) {
                return None;
            }
            ijk[a] = f as usize;
        }
        Some(self.index(ijk))
    }

    /// The 6 face neighbours of a cell that lie in the grid, into `out`.
    pub fn face_neighbours(&self, index: usize, out: &mut Vec<usize>) {
        out.clear();
        let c = self.coords(index);
        for a in 0..3 {
            if c[a] > 0 {
                let mut n = c;
                n[a] -= 1;
                out.push(self.index(n));
            }
            if c[a] + 1 < self.dims[a] {
                let mut n = c;
                n[a] += 1;
                out.push(self.index(n));
            }
        }
    }

    /// Per axis of `p` (finite): the lower corner's index, the lower and upper corners'
    /// weights, and whether each lies in the grid; and the lower corner's cell index
    /// (which may be off the grid) with the eight corners' offsets from it.
    #[inline]
    #[allow(clippy::needless_range_loop)] // fixed-size index loops, unrolled
    fn stencil(&self, p: &Point3<f64>) -> Stencil {
        let inv = 1.0 / self.resolution_m;
        let mut lower = [0i64; 3];
        let mut w = [[0.0; 2]; 3];
        let mut inside = [[false; 2]; 3];
        for a in 0..3 {
            // Clamp far-away points so the index arithmetic stays in range; such points
            // have every corner outside and score 0 anyway.
            let ua = ((p[a] - self.min_corner_in_base[a]) * inv - 0.5)
                .clamp(-2.0, self.dims[a] as f64 + 1.0);
            let f = ua.floor();
            let i = f as i64;
            lower[a] = i;
            w[a] = [1.0 - (ua - f), ua - f];
            let n = self.dims[a] as i64;
            inside[a] = [i >= 0 && i < n, i + 1 >= 0 && i + 1 < n];
        }
        let sy = self.dims[0] as i64;
        let sz = (self.dims[0] * self.dims[1]) as i64;
        Stencil {
            inv,
            w,
            inside,
            base: lower[0] + lower[1] * sy + lower[2] * sz,
            offsets: [0, 1, sy, sy + 1, sz, sz + 1, sz + sy, sz + sy + 1],
        }
    }

    /// The trilinear stencil of `p` (finite) without derivatives: the corner cells
    /// (`usize::MAX` outside the grid) and their weights, as [`Grid::corners`] orders them.
    #[inline]
    pub(crate) fn corner_weights(&self, p: &Point3<f64>) -> ([usize; 8], [f64; 8]) {
        let s = self.stencil(p);
        let mut cells = [usize::MAX; 8];
        let mut weights = [0.0; 8];
        for c in 0..8 {
            let (bx, by, bz) = (c & 1, (c >> 1) & 1, c >> 2);
            if s.inside[0][bx] && s.inside[1][by] && s.inside[2][bz] {
                cells[c] = (s.base + s.offsets[c]) as usize;
                weights[c] = s.w[0][bx] * s.w[1][by] * s.w[2][bz];
            }
        }
        (cells, weights)
    }

    /// The trilinear stencil of `p` (finite), with weight derivatives. Corner `c` is
    /// offset by `(c & 1, (c >> 1) & 1, (c >> 2) & 1)` cells from the lower one.
    #[inline]
    pub(crate) fn corners(&self, p: &Point3<f64>) -> Corners {
        let s = self.stencil(p);
        let signs = [-s.inv, s.inv];
        let mut corners = Corners {
            cells: [usize::MAX; 8],
            weights: [0.0; 8],
            d_weights: [Vector3::zeros(); 8],
        };
        for c in 0..8 {
            let (bx, by, bz) = (c & 1, (c >> 1) & 1, c >> 2);
            if !(s.inside[0][bx] && s.inside[1][by] && s.inside[2][bz]) {
                continue;
            }
            let (wx, wy, wz) = (s.w[0][bx], s.w[1][by], s.w[2][bz]);
            corners.cells[c] = (s.base + s.offsets[c]) as usize;
            corners.weights[c] = wx * wy * wz;
            corners.d_weights[c] = Vector3::new(
                signs[bx] * wy * wz,
                wx * signs[by] * wz,
                wx * wy * signs[bz],
            );
        }
        corners
    }
}

/// What both stencils share (see [`Grid::stencil`]).
struct Stencil {
    inv: f64,
    w: [[f64; 2]; 3],
    inside: [[bool; 2]; 3],
    base: i64,
    offsets: [i64; 8],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_of_the_issue_has_48_cells_a_side() {
        let g = Grid::cube(Point3::new(0.0, 0.0, 0.36), 1.2, 0.05);
        assert_eq!(g.dims, [48, 48, 48]);
        assert_eq!(g.num_cells(), 110_592);
        assert!((g.min_corner_in_base - Point3::new(-1.2, -1.2, -0.84)).norm() < 1e-12);
    }

    #[test]
    fn index_coords_and_centres_round_trip() {
        let g = Grid::cube(Point3::new(0.1, -0.2, 0.3), 0.5, 0.1);
        for idx in 0..g.num_cells() {
            assert_eq!(g.index(g.coords(idx)), idx);
            assert_eq!(g.cell_of(&g.center(idx)), Some(idx));
        }
        assert_eq!(g.cell_of(&Point3::new(10.0, 0.0, 0.0)), None);
    }

    #[test]
    fn trilinear_weights_sum_to_one_inside_and_reproduce_centres() {
        let g = Grid::cube(Point3::origin(), 0.5, 0.1);
        let c = g.corners(&Point3::new(0.013, -0.071, 0.22));
        let (cells, weights) = g.corner_weights(&Point3::new(0.013, -0.071, 0.22));
        assert_eq!((cells, weights), (c.cells, c.weights));
        let sum: f64 = c.weights.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12);
        let d: Vector3<f64> = c.d_weights.iter().sum();
        assert!(d.norm() < 1e-9);
        let at = g.corners(&g.center(17));
        let hit = at.cells.iter().zip(at.weights).find(|(c, _)| **c == 17);
        assert!((hit.unwrap().1 - 1.0).abs() < 1e-12);
    }
}
