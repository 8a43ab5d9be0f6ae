//! The optimisation variable Δx_ee and how it composes with the current camera pose.
//!
//! Δx_ee = (Δp, Δφ) ∈ R⁶, the paper's "position plus Euler XYZ" parameterisation:
//!
//! - **Position**: `Δp` is a translation **in the world frame**:
//!   `p_goal = p_current + Δp`. Table III's bounds (±0.05 m per step) are the end-effector's
//!   speed limit "in each spatial axis" (1 m/s at 50 ms, Section V-B), which are world axes,
//!   and the obstacles and the target move in the world.
//! - **Rotation**: `Δφ = (φx, φy, φz)` are Euler XYZ angles (extrinsic X, then Y, then Z:
//!   `R(Δφ) = Rz(φz) Ry(φy) Rx(φx)`, nalgebra's `from_euler_angles`, scipy's `"xyz"`)
//!   applied **in the camera frame**: `R_goal = R_current · R(Δφ)`. Applied on the right,
//!   the increment is independent of where the camera happens to point: φx and φy tilt and
//!   pan the optical axis (camera z), φz rolls about it, and ±0.2 rad bounds the same
//!   motion whatever the current orientation. Because the increment is taken about the
//!   identity, the Euler chart is used only within ±0.2 rad of its origin, far from its
//!   singularity at |φy| = π/2, so the 6-D parameterisation is smooth and well conditioned
//!   over the whole box.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// The first derivative of a scalar function of a camera pose.
///
/// For a small translation `δp` (world frame) and a small rotation `δω` (a rotation vector
/// in the world frame, applied on the left: `R ↦ exp([δω]×) R`), the function changes by
/// `position · δp + rotation_in_world · δω`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseGradient {
    pub position: Vector3<f64>,
    pub rotation_in_world: Vector3<f64>,
}

impl PoseGradient {
    pub fn zeros() -> Self {
        Self::default()
    }

    /// `self * factor`.
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            position: self.position * factor,
            rotation_in_world: self.rotation_in_world * factor,
        }
    }

    /// `self + other * factor`, in place.
    pub fn add_scaled(&mut self, other: &PoseGradient, factor: f64) {
        self.position += other.position * factor;
        self.rotation_in_world += other.rotation_in_world * factor;
    }

    pub fn is_finite(&self) -> bool {
        self.position
            .iter()
            .chain(self.rotation_in_world.iter())
            .all(|v| v.is_finite())
    }
}

/// The camera pose reached by applying `delta = [Δpx, Δpy, Δpz, φx, φy, φz]` to
/// `world_from_camera` (see the module documentation for the convention).
pub fn apply_delta(world_from_camera: &Isometry3<f64>, delta: &[f64; 6]) -> Isometry3<f64> {
    let translation =
        world_from_camera.translation.vector + Vector3::new(delta[0], delta[1], delta[2]);
    let rotation = world_from_camera.rotation
        * UnitQuaternion::from_euler_angles(delta[3], delta[4], delta[5]);
    Isometry3::from_parts(Translation3::from(translation), rotation)
}

/// The matrix `M` with `ω_world = M · dφ`: the world-frame angular velocity of the goal
/// orientation `R_current · R(φ)` per unit rate of the Euler angles at `φ`.
///
/// For `R(φ) = Rz(φz) Ry(φy) Rx(φx)` the angular velocity in the frame `R(φ)` is applied
/// from is `e_z φ̇z + Rz e_y φ̇y + Rz Ry e_x φ̇x`; `R_current` carries it into the world.
pub fn euler_rate_to_world_angular_velocity(
    world_from_camera: &Isometry3<f64>,
    euler_xyz: &[f64; 3],
) -> Matrix3<f64> {
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), euler_xyz[2]);
    let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), euler_xyz[1]);
    let column_x = rz * (ry * Vector3::x());
    let column_y = rz * Vector3::y();
    let column_z = Vector3::z();
    world_from_camera.rotation.to_rotation_matrix().matrix()
        * Matrix3::from_columns(&[column_x, column_y, column_z])
}

/// Chains a pose gradient (taken at the goal pose) into the gradient with respect to
/// `delta`.
pub fn gradient_in_delta(
    world_from_camera: &Isometry3<f64>,
    delta: &[f64; 6],
    gradient: &PoseGradient,
) -> [f64; 6] {
    let m =
        euler_rate_to_world_angular_velocity(world_from_camera, &[delta[3], delta[4], delta[5]]);
    let rotation = m.transpose() * gradient.rotation_in_world;
    [
        gradient.position.x,
        gradient.position.y,
        gradient.position.z,
        rotation.x,
        rotation.y,
        rotation.z,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn some_pose() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 1.1),
            UnitQuaternion::from_euler_angles(0.4, -0.7, 2.0),
        )
    }

    #[test]
    fn delta_translates_in_world_and_rotates_in_camera_frame() {
        let pose = some_pose();
        let goal = apply_delta(&pose, &[0.01, 0.02, -0.03, 0.0, 0.0, 0.1]);
        assert!(
            (goal.translation.vector - pose.translation.vector - Vector3::new(0.01, 0.02, -0.03))
                .norm()
                < 1e-12
        );
        // A pure φz increment rolls about the camera's own z axis: the axis is unchanged.
        let z_before = pose.rotation * Vector3::z();
        let z_after = goal.rotation * Vector3::z();
        assert!((z_before - z_after).norm() < 1e-12);
        assert!((goal.rotation.angle_to(&pose.rotation) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn euler_rate_matrix_matches_finite_differences() {
        let pose = some_pose();
        let phi = [0.1, -0.15, 0.05];
        let m = euler_rate_to_world_angular_velocity(&pose, &phi);
        let base = apply_delta(&pose, &[0.0, 0.0, 0.0, phi[0], phi[1], phi[2]]).rotation;
        for k in 0..3 {
            let h = 1e-7;
            let mut p = phi;
            p[k] += h;
            let moved = apply_delta(&pose, &[0.0, 0.0, 0.0, p[0], p[1], p[2]]).rotation;
            // moved = exp([ω h]×) base → ω = log(moved base⁻¹) / h
            let omega = (moved * base.inverse()).scaled_axis() / h;
            assert!(
                (omega - m.column(k)).norm() < 1e-6,
                "column {k}: {omega} vs {}",
                m.column(k)
            );
        }
    }
}
