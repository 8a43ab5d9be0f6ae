//! Small kinematic helpers both solvers share.

use nalgebra::{Isometry3, Matrix6, Matrix6xX, Vector3, Vector6};

use crate::IkError;

/// The error that takes `current` to `goal`, both world poses: the position difference
/// `p_goal − p` and the rotation vector `log(R_goal Rᵀ)`, both in the world frame.
pub fn pose_error(current: &Isometry3<f64>, goal: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let position = goal.translation.vector - current.translation.vector;
    let rotation = (goal.rotation * current.rotation.inverse()).scaled_axis();
    (position, rotation)
}

/// Scales the rotation rows (3–5) of a geometric Jacobian by `weight`, in place.
pub fn weight_rotation_rows(jacobian: &mut Matrix6xX<f64>, weight: f64) {
    for mut column in jacobian.column_iter_mut() {
        column[3] *= weight;
        column[4] *= weight;
        column[5] *= weight;
    }
}

/// `[e_p; w e_r]`.
pub fn weighted_error(
    position: &Vector3<f64>,
    rotation: &Vector3<f64>,
    weight: f64,
) -> Vector6<f64> {
    Vector6::new(
        position.x,
        position.y,
        position.z,
        rotation.x * weight,
        rotation.y * weight,
        rotation.z * weight,
    )
}

/// The gradient of log √det(J_w J_wᵀ) with respect to the joints, into `out`, for the
/// geometric Jacobian `jacobian` of a serial chain whose columns are in base-to-tip order
/// (unweighted), with the rotation rows weighted by `weight` in the measure.
///
/// ∂ log √det(A)/∂q_k = Σ_j (A⁻¹ J_w)_j · ∂(J_w)_j/∂q_k, with the Jacobian's derivative in
/// closed form: for k ≤ j, ∂J_j/∂q_k = (ω_k × v_j, ω_k × ω_j); for k > j,
/// ∂J_j/∂q_k = (ω_j × v_k, 0). Returns false (and zeros) when A is singular.
pub fn log_manipulability_gradient(
    jacobian: &Matrix6xX<f64>,
    weight: f64,
    out: &mut [f64],
) -> bool {
    out.iter_mut().for_each(|v| *v = 0.0);
    let n = jacobian.ncols().min(out.len());
    let mut weighted = jacobian.clone();
    weight_rotation_rows(&mut weighted, weight);
    let a: Matrix6<f64> = &weighted * weighted.transpose();
    let Some(cholesky) = a.cholesky() else {
        return false;
    };
    let b = cholesky.solve(&weighted); // A⁻¹ J_w, 6 × n
    let v = |j: usize| Vector3::new(jacobian[(0, j)], jacobian[(1, j)], jacobian[(2, j)]);
    let w = |j: usize| Vector3::new(jacobian[(3, j)], jacobian[(4, j)], jacobian[(5, j)]);
    for (k, slot) in out.iter_mut().enumerate().take(n) {
        let wk = w(k);
        let mut sum = 0.0;
        for j in 0..n {
            let (dv, dw) = if k <= j {
                (wk.cross(&v(j)), wk.cross(&w(j)))
            } else {
                (w(j).cross(&v(k)), Vector3::zeros())
            };
            sum += b[(0, j)] * dv.x + b[(1, j)] * dv.y + b[(2, j)] * dv.z;
            sum += weight * (b[(3, j)] * dw.x + b[(4, j)] * dw.y + b[(5, j)] * dw.z);
        }
        *slot = sum;
    }
    true
}

/// Checks a solver's inputs: `dof` finite joint values named `joints_name`, and a finite
/// goal pose named `goal_name`.
pub fn check_inputs(
    dof: usize,
    joints: &[f64],
    joints_name: &str,
    goal: &Isometry3<f64>,
    goal_name: &str,
) -> Result<(), IkError> {
    if joints.len() != dof {
        return Err(IkError::JointCount {
            expected: dof,
            got: joints.len(),
        });
    }
    if let Some(i) = joints.iter().position(|v| !v.is_finite()) {
        return Err(IkError::NonFinite {
            what: format!("{joints_name}[{i}]"),
        });
    }
    let goal_finite = goal.translation.vector.iter().all(|v| v.is_finite())
        && goal.rotation.coords.iter().all(|v| v.is_finite());
    if !goal_finite {
        return Err(IkError::NonFinite {
            what: goal_name.to_owned(),
        });
    }
    Ok(())
}
