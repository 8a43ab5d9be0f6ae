//! The orientation set: a deterministic, near-uniform sampling of SO(3).
//!
//! The set is Alexa's super-Fibonacci spiral (M. Alexa, "Super-Fibonacci Spirals: Fast,
//! Low-Discrepancy Sampling of SO(3)", CVPR 2022): for `i = 0..n`, with `s = i + ½`,
//! `t = s/n`, `φ = √2` and `ψ ≈ 1.5337511687552043` (the real root of `ψ⁴ = ψ + 4`),
//!
//! ```text
//! q_i = (w, x, y, z) = (√(1−t) cos(2πs/ψ), √t sin(2πs/φ), √t cos(2πs/φ), √(1−t) sin(2πs/ψ))
//! ```
//!
//! a unit quaternion. Any count works and the points are spread evenly for every count,
//! which is why it is used here rather than a Hopf-fibration grid (whose sizes come in
//! steps). The map file stores the quaternions themselves, and the loader checks they are
//! the generator's.
//!
//! Distances between rotations are the geodesic angle `θ = 2 acos |⟨q, q_k⟩|`. The
//! orientation-aware score weighs the set's members with a compact kernel in
//! `s = 1 − ⟨q, q_k⟩² = sin²(θ/2)`, smooth in `q` (see [`OrientationKernel`]).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// ψ of the super-Fibonacci spiral: the real root of ψ⁴ = ψ + 4.
pub const SUPER_FIBONACCI_PSI: f64 = 1.533_751_168_755_204_3;

/// Probes used to estimate a set's covering radius (a super-Fibonacci set of this size,
/// offset from the set itself by construction of its different count).
const COVERING_PROBES: usize = 20_000;

/// The `n` super-Fibonacci rotations (see the module documentation).
pub fn super_fibonacci(n: usize) -> Vec<UnitQuaternion<f64>> {
    let phi = std::f64::consts::SQRT_2;
    let tau = std::f64::consts::TAU;
    (0..n)
        .map(|i| {
            let s = i as f64 + 0.5;
            let t = s / n as f64;
            let r = t.sqrt();
            let big_r = (1.0 - t).sqrt();
            let alpha = tau * s / phi;
            let beta = tau * s / SUPER_FIBONACCI_PSI;
            UnitQuaternion::new_normalize(Quaternion::new(
                big_r * beta.cos(),
                r * alpha.sin(),
                r * alpha.cos(),
                big_r * beta.sin(),
            ))
        })
        .collect()
}

/// The geodesic angle between two rotations, radians in [0, π].
pub fn rotation_angle(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    let d = a.coords.dot(&b.coords).abs().min(1.0);
    2.0 * d.acos()
}

/// The index of the member of `set` nearest to `q` (largest |⟨q, q_k⟩|).
pub fn nearest(set: &[[f64; 4]], q: &UnitQuaternion<f64>) -> (usize, f64) {
    let c = q.coords; // (x, y, z, w)
    let mut best = (0, -1.0);
    for (k, m) in set.iter().enumerate() {
        let d = (m[0] * c.x + m[1] * c.y + m[2] * c.z + m[3] * c.w).abs();
        if d > best.1 {
            best = (k, d);
        }
    }
    best
}

/// The largest angle from any rotation to its nearest member of `set`, estimated over a
/// fixed probe set (deterministic).
pub fn covering_radius(set: &[UnitQuaternion<f64>]) -> f64 {
    let packed = pack(set);
    super_fibonacci(COVERING_PROBES)
        .iter()
        .map(|p| {
            let (_, d) = nearest(&packed, p);
            2.0 * d.min(1.0).acos()
        })
        .fold(0.0, f64::max)
}

/// Quaternions as `[x, y, z, w]`, the order nalgebra stores them in.
pub fn pack(set: &[UnitQuaternion<f64>]) -> Vec<[f64; 4]> {
    set.iter()
        .map(|q| [q.coords.x, q.coords.y, q.coords.z, q.coords.w])
        .collect()
}

/// The kernel that spreads a query orientation over the set: `w_k = (1 − s_k/s_h)³` for
/// `s_k < s_h`, else 0, with `s_k = 1 − ⟨q, q_k⟩²` and `s_h = sin²(h/2)` for the support
/// radius `h`. `w` is C² in `s` at the support's edge and `s` is smooth in `q`, so a
/// kernel-weighted mean of per-orientation values is smooth in the rotation wherever some
/// member lies within `h` (always, when `h` exceeds the set's covering radius).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationKernel {
    radius_rad: f64,
    s_h: f64,
}

/// One member's weight and its derivative with respect to a left rotation of the query
/// (`q ↦ exp(δω/2) q`, δω in the frame the quaternions are in).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KernelWeight {
    pub index: usize,
    pub weight: f64,
    pub d_weight_d_rotation: Vector3<f64>,
}

impl OrientationKernel {
    /// A kernel of support radius `radius_rad` (clamped to (0, π]).
    pub fn new(radius_rad: f64) -> Self {
        let h = if radius_rad.is_finite() && radius_rad > 0.0 {
            radius_rad.min(std::f64::consts::PI)
        } else {
            std::f64::consts::PI
        };
        let s_h = (0.5 * h).sin().powi(2).max(1e-12);
        Self { radius_rad: h, s_h }
    }

    pub fn radius_rad(&self) -> f64 {
        self.radius_rad
    }

    /// `sin²(h/2)`: the kernel's support in `s = 1 − ⟨q, q_k⟩²`.
    pub(crate) fn support_s(&self) -> f64 {
        self.s_h
    }

    /// The members of `set` with a non-zero weight for `q`, into `out` (cleared first);
    /// with `gradients`, each weight's derivative too (else zeros).
    pub fn weights(
        &self,
        set: &[[f64; 4]],
        q: &UnitQuaternion<f64>,
        gradients: bool,
        out: &mut Vec<KernelWeight>,
    ) {
        out.clear();
        let c = q.coords;
        let (w, v) = (c.w, Vector3::new(c.x, c.y, c.z));
        let inv = 1.0 / self.s_h;
        for (k, m) in set.iter().enumerate() {
            let d = m[0] * c.x + m[1] * c.y + m[2] * c.z + m[3] * c.w;
            let s = 1.0 - d * d;
            if s >= self.s_h {
                continue;
            }
            let x = 1.0 - s * inv;
            let weight = x * x * x;
            let d_weight_d_rotation = if gradients {
                // q' = ½ (0, δω) ⊗ q, so ∂d/∂δω = ½ (w v_k − w_k v + v × v_k);
                // ∂s/∂δω = −2 d ∂d/∂δω; ∂w/∂s = −3 x² / s_h.
                let vk = Vector3::new(m[0], m[1], m[2]);
                let dd = 0.5 * (vk * w - v * m[3] + v.cross(&vk));
                dd * (-2.0 * d) * (-3.0 * x * x * inv)
            } else {
                Vector3::zeros()
            };
            out.push(KernelWeight {
                index: k,
                weight,
                d_weight_d_rotation,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn super_fibonacci_is_unit_and_spread() {
        let set = super_fibonacci(64);
        assert_eq!(set.len(), 64);
        for q in &set {
            assert!((q.coords.norm() - 1.0).abs() < 1e-12);
        }
        // No two members (as rotations) nearly coincide.
        let mut min_angle = f64::INFINITY;
        for i in 0..set.len() {
            for j in i + 1..set.len() {
                min_angle = min_angle.min(rotation_angle(&set[i], &set[j]));
            }
        }
        assert!(min_angle > 0.3, "closest pair {min_angle} rad");
        // 64 balls of radius θ cover SO(3) only if 64 (θ − sin θ)/π ≥ 1, so θ ≥ 0.67 rad;
        // a well-spread set comes within about 1.6 times that.
        let r = covering_radius(&set);
        assert!(r > 0.67 && r < 1.1, "covering radius {r}");
    }

    #[test]
    fn super_fibonacci_is_uniform_on_so3() {
        // The mean rotation matrix of a uniform sample vanishes; the mean of the trace
        // is 0 too (E[1 + 2 cos θ] = 0 under Haar measure).
        let set = super_fibonacci(2000);
        let mut mean = nalgebra::Matrix3::zeros();
        for q in &set {
            mean += q.to_rotation_matrix().matrix();
        }
        mean /= set.len() as f64;
        assert!(mean.abs().max() < 0.02, "mean rotation {mean}");
    }

    #[test]
    fn nearest_finds_the_member_itself() {
        let set = super_fibonacci(50);
        let packed = pack(&set);
        for (k, q) in set.iter().enumerate() {
            assert_eq!(nearest(&packed, q).0, k);
            // q and −q are the same rotation.
            let neg = UnitQuaternion::new_unchecked(-q.into_inner());
            assert_eq!(nearest(&packed, &neg).0, k);
        }
    }

    #[test]
    fn kernel_weight_gradient_matches_finite_differences() {
        let set = pack(&super_fibonacci(64));
        let kernel = OrientationKernel::new(1.2);
        let q = UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1);
        let mut base = Vec::new();
        kernel.weights(&set, &q, true, &mut base);
        assert!(base.len() > 2);
        let weight_of = |q: &UnitQuaternion<f64>, k: usize| {
            let mut out = Vec::new();
            kernel.weights(&set, q, false, &mut out);
            out.iter().find(|w| w.index == k).map_or(0.0, |w| w.weight)
        };
        let h = 1e-6;
        for w in &base {
            for axis in 0..3 {
                let mut e = Vector3::zeros();
                e[axis] = h;
                let plus = UnitQuaternion::from_scaled_axis(e) * q;
                let minus = UnitQuaternion::from_scaled_axis(-e) * q;
                let fd = (weight_of(&plus, w.index) - weight_of(&minus, w.index)) / (2.0 * h);
                assert!(
                    (fd - w.d_weight_d_rotation[axis]).abs() < 1e-6,
                    "member {} axis {axis}: fd {fd} analytic {}",
                    w.index,
                    w.d_weight_d_rotation[axis]
                );
            }
        }
    }
}
