//! Helpers shared by the integration tests.

#![allow(dead_code)] // each test binary uses a subset of the helpers

use sightline_robot::RobotModel;

/// A small deterministic generator (no external dependency): uniform in [0, 1).
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A configuration uniform within the position limits (unbounded joints within ±π).
    pub fn q(&mut self, model: &RobotModel) -> Vec<f64> {
        let pi = std::f64::consts::PI;
        model
            .joint_limits()
            .iter()
            .map(|l| {
                let (lo, hi) = (l.lower.max(-pi), l.upper.min(pi));
                lo + (hi - lo) * self.next()
            })
            .collect()
    }
}
