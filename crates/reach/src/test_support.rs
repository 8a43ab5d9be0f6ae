//! Synthetic maps for unit tests and benchmarks (a ball of reachable cells whose
//! reachable orientations thin out with distance, from a fixed pseudo-random pattern).

use nalgebra::{Isometry3, Point3, Translation3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::check::random_rotation;

use crate::chain::{ChainId, Fnv64};
use crate::grid::Grid;
use crate::map::{OrientationSet, ReachabilityMap};

/// A synthetic map around the iiwa's shoulder (0, 0, 0.36): cube of half-extent 1.2 m.
pub fn synthetic_map(resolution_m: f64, orientations: usize, seed: u64) -> ReachabilityMap {
    let grid = Grid::cube(Point3::new(0.0, 0.0, 0.36), 1.2, resolution_m);
    let set = OrientationSet::super_fibonacci(orientations);
    let words = orientations.div_ceil(64);
    let mut bits = vec![0u64; grid.num_cells() * words];
    for cell in 0..grid.num_cells() {
        let d = (grid.center(cell) - Point3::new(0.0, 0.0, 0.36)).norm();
        let share = (1.0 - d).clamp(0.0, 1.0);
        for k in 0..orientations {
            let h = Fnv64::default()
                .u64(seed)
                .u64(cell as u64)
                .u64(k as u64)
                .finish();
            if (h >> 11) as f64 / (1u64 << 53) as f64 <= share {
                bits[cell * words + k / 64] |= 1 << (k % 64);
            }
        }
    }
    let chain = ChainId {
        robot_name: "synthetic".into(),
        base_link: "base".into(),
        tip_link: "tip".into(),
        hash: 42,
    };
    ReachabilityMap::from_parts(chain, seed, grid, set, bits).unwrap_or_else(|e| {
        panic!("synthetic map: {e}") // a bug in this helper
    })
}

/// `n` poses with positions in the iiwa's reach around its shoulder and uniformly random
/// orientations (the query benchmarks' inputs).
pub fn poses_in_reach(n: usize, seed: u64) -> Vec<Isometry3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let p = Point3::new(
                rng.random_range(-0.9..0.9),
                rng.random_range(-0.9..0.9),
                rng.random_range(-0.4..1.2),
            );
            Isometry3::from_parts(Translation3::from(p.coords), random_rotation(&mut rng))
        })
        .collect()
}
