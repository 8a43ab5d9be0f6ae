//! The paper's cubic rescale function, G_w(x) = w0 (w1 x + w2)^3 (Section IV-B, eq. 3).

use serde::{Deserialize, Serialize};

/// The weights `w = (w0, w1, w2)` of G_w(x) = w0 (w1 x + w2)^3.
///
/// With Table III's weights the cubic's triple root `x = -w2 / w1` sits exactly at the
/// term's deactivation threshold (0.3 m for occlusion, 1.0 m for collision, 0.5 for
/// reachability), so a term switched off past its threshold is still continuous with its
/// first and second derivatives there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Cubic(pub [f64; 3]);

impl Cubic {
    /// G_w(x).
    pub fn value(&self, x: f64) -> f64 {
        let [w0, w1, w2] = self.0;
        let inner = w1 * x + w2;
        w0 * inner * inner * inner
    }

    /// dG_w/dx = 3 w0 w1 (w1 x + w2)^2.
    pub fn derivative(&self, x: f64) -> f64 {
        let [w0, w1, w2] = self.0;
        let inner = w1 * x + w2;
        3.0 * w0 * w1 * inner * inner
    }

    /// Whether every weight is a finite number.
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|w| w.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_matches_hand_computed_values() {
        // Table III's occlusion weights: G(x) = -(5x - 1.5)^3.
        let g = Cubic([-1.0, 5.0, -1.5]);
        assert!((g.value(0.3)).abs() < 1e-12);
        assert!((g.value(0.1) - 1.0).abs() < 1e-12); // -(0.5 - 1.5)^3 = 1
        assert!((g.value(-0.1) - 8.0).abs() < 1e-12); // -(-0.5 - 1.5)^3 = 8
        assert!((g.derivative(0.1) - (-15.0)).abs() < 1e-12); // 3 * -1 * 5 * 1
    }

    #[test]
    fn derivative_matches_central_difference() {
        let g = Cubic([7.5, 1.5, 0.0]);
        for x in [-1.0, 0.0, 0.3, 2.0] {
            let h = 1e-6;
            let fd = (g.value(x + h) - g.value(x - h)) / (2.0 * h);
            assert!((fd - g.derivative(x)).abs() < 1e-5, "x = {x}");
        }
    }
}
