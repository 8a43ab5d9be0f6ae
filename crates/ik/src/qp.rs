//! A small dense convex QP: minimise ½ δᵀHδ + gᵀδ subject to Cδ ≤ d, H positive definite.
//!
//! Solved in the dual by Hildreth's coordinate ascent: with δ(y) = −H⁻¹(g + Cᵀy) the dual
//! is min_{y ≥ 0} ½ yᵀMy + hᵀy, M = C H⁻¹ Cᵀ, h = d + C H⁻¹ g, and each coordinate has a
//! closed-form update. It suits the IK's problems (7 variables, a few dozen rows, warm
//! from the unconstrained step) and needs no external solver. When the rows are
//! infeasible together it returns the best compromise it reached; the IK verifies every
//! result exactly anyway.

use nalgebra::{DMatrix, DVector};

/// The answer and how it was reached.
#[derive(Debug, Clone)]
pub struct QpSolution {
    pub delta: DVector<f64>,
    /// Coordinate sweeps used (0: the unconstrained minimiser was feasible).
    pub sweeps: usize,
}

/// Solves the QP. `rows` are the rows of C, `bounds` the entries of d.
/// Returns `None` only when H is not positive definite.
///
/// Rows enter lazily: first those the unconstrained minimiser violates, then any the
/// answer still violates, for a few rounds. Most IK steps touch one or two rows of their
/// dozen or more, so the dual stays tiny.
pub fn solve(
    hessian: &DMatrix<f64>,
    linear: &DVector<f64>,
    rows: &[DVector<f64>],
    bounds: &[f64],
    max_sweeps: usize,
) -> Option<QpSolution> {
    let cholesky = hessian.clone().cholesky()?;
    let unconstrained = -cholesky.solve(linear);
    let violated = |delta: &DVector<f64>, i: usize| rows[i].dot(delta) > bounds[i] + 1e-12;
    let mut active: Vec<usize> = (0..rows.len())
        .filter(|&i| violated(&unconstrained, i))
        .collect();
    if active.is_empty() {
        return Some(QpSolution {
            delta: unconstrained,
            sweeps: 0,
        });
    }
    let mut total_sweeps = 0;
    let mut delta = unconstrained.clone();
    for _ in 0..4 {
        let (d, sweeps) = hildreth(&cholesky, &unconstrained, rows, bounds, &active, max_sweeps);
        delta = d;
        total_sweeps += sweeps;
        let more: Vec<usize> = (0..rows.len())
            .filter(|i| !active.contains(i) && violated(&delta, *i))
            .collect();
        if more.is_empty() {
            break;
        }
        active.extend(more);
    }
    Some(QpSolution {
        delta,
        sweeps: total_sweeps,
    })
}

/// Hildreth's coordinate ascent on the dual restricted to the `active` rows.
fn hildreth(
    cholesky: &nalgebra::Cholesky<f64, nalgebra::Dyn>,
    unconstrained: &DVector<f64>,
    rows: &[DVector<f64>],
    bounds: &[f64],
    active: &[usize],
    max_sweeps: usize,
) -> (DVector<f64>, usize) {
    let m = active.len();
    // H⁻¹ cᵢ for each active row.
    let h_inv_rows: Vec<DVector<f64>> = active.iter().map(|&i| cholesky.solve(&rows[i])).collect();
    let mut dual_matrix = DMatrix::zeros(m, m);
    for a in 0..m {
        for b in a..m {
            let v = rows[active[a]].dot(&h_inv_rows[b]);
            dual_matrix[(a, b)] = v;
            dual_matrix[(b, a)] = v;
        }
    }
    // h = d + C H⁻¹ g = d − C δ_unconstrained.
    let dual_linear: Vec<f64> = active
        .iter()
        .map(|&i| bounds[i] - rows[i].dot(unconstrained))
        .collect();

    let mut y = vec![0.0; m];
    let mut sweeps = 0;
    for _ in 0..max_sweeps {
        sweeps += 1;
        let mut largest_change: f64 = 0.0;
        for a in 0..m {
            let diagonal = dual_matrix[(a, a)];
            if diagonal <= 1e-15 {
                continue;
            }
            let mut gradient = dual_linear[a];
            for (b, yb) in y.iter().enumerate() {
                gradient += dual_matrix[(a, b)] * yb;
            }
            let updated = (y[a] - gradient / diagonal).max(0.0);
            largest_change = largest_change.max((updated - y[a]).abs() * diagonal.sqrt());
            y[a] = updated;
        }
        if largest_change < 1e-12 {
            break;
        }
    }

    let mut delta = unconstrained.clone();
    for (ya, h_inv_row) in y.iter().zip(&h_inv_rows) {
        if *ya != 0.0 {
            delta -= h_inv_row * *ya;
        }
    }
    (delta, sweeps)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unconstrained_minimiser_when_feasible() {
        let h = DMatrix::from_diagonal(&DVector::from_vec(vec![2.0, 4.0]));
        let g = DVector::from_vec(vec![-2.0, -4.0]);
        let s = solve(&h, &g, &[DVector::from_vec(vec![1.0, 0.0])], &[5.0], 50).unwrap();
        assert!((&s.delta - DVector::from_vec(vec![1.0, 1.0])).norm() < 1e-12);
        assert_eq!(s.sweeps, 0);
    }

    #[test]
    fn active_constraint_is_met_with_the_kkt_solution() {
        // min (x−1)² + (y−1)² s.t. x + y ≤ 1 ⇒ (0.5, 0.5).
        let h = DMatrix::identity(2, 2) * 2.0;
        let g = DVector::from_vec(vec![-2.0, -2.0]);
        let rows = [
            DVector::from_vec(vec![1.0, 1.0]),
            DVector::from_vec(vec![-1.0, 0.0]),
        ];
        let s = solve(&h, &g, &rows, &[1.0, 10.0], 200).unwrap();
        assert!(
            (&s.delta - DVector::from_vec(vec![0.5, 0.5])).norm() < 1e-8,
            "{}",
            s.delta
        );
    }

    #[test]
    fn box_rows_clip_each_coordinate() {
        // min ½|δ − (3, −3, 0.5)|² with |δ_i| ≤ 1 ⇒ (1, −1, 0.5).
        let h = DMatrix::identity(3, 3);
        let g = DVector::from_vec(vec![-3.0, 3.0, -0.5]);
        let mut rows = Vec::new();
        let mut bounds = Vec::new();
        for i in 0..3 {
            let mut r = DVector::zeros(3);
            r[i] = 1.0;
            rows.push(r.clone());
            bounds.push(1.0);
            rows.push(-r);
            bounds.push(1.0);
        }
        let s = solve(&h, &g, &rows, &bounds, 200).unwrap();
        assert!(
            (&s.delta - DVector::from_vec(vec![1.0, -1.0, 0.5])).norm() < 1e-8,
            "{}",
            s.delta
        );
    }
}
