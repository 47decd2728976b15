//! The continuous Lyapunov equation `A^T P + P A = -Q`, solved with nalgebra.

use nalgebra::{DMatrix, DVector};

/// Solves `A^T P + P A = -Q` for P (n x n, row-major slices of length n*n) through its Kronecker
/// form `(I (x) A^T + A^T (x) I) vec(P) = -vec(Q)` and an LU decomposition. Returns `None` when the
/// system is singular or the solution is not symmetric positive definite (A not Hurwitz for a
/// positive-definite Q).
pub fn solve_lyapunov(a: &[f64], q: &[f64], n: usize) -> Option<Vec<f64>> {
    if a.len() != n * n || q.len() != n * n || n == 0 {
        return None;
    }
    let a = DMatrix::from_row_slice(n, n, a);
    let q = DMatrix::from_row_slice(n, n, q);
    let at = a.transpose();
    let eye = DMatrix::<f64>::identity(n, n);
    // Column-major vec: vec(A^T P) = (I (x) A^T) vec(P), vec(P A) = (A^T (x) I) vec(P).
    let k = eye.kronecker(&at) + at.kronecker(&eye);
    let rhs = -DVector::from_column_slice(q.as_slice());
    let x = k.lu().solve(&rhs)?;
    let p = DMatrix::from_column_slice(n, n, x.as_slice());
    let p = (&p + p.transpose()) * 0.5;
    p.clone().cholesky()?;
    Some(p.transpose().as_slice().to_vec())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn residual(a: &[f64], p: &[f64], q: &[f64], n: usize) -> f64 {
        let a = DMatrix::from_row_slice(n, n, a);
        let p = DMatrix::from_row_slice(n, n, p);
        let q = DMatrix::from_row_slice(n, n, q);
        (a.transpose() * &p + &p * a + q).abs().max()
    }

    #[test]
    fn solution_satisfies_the_equation() {
        // The augmented error dynamics of a channel: r_dot = -k r - kc eta, eta_dot = r - a eta.
        let a = [-200.0, -50.0, 1.0, -0.5];
        let q = [1.0, 0.0, 0.0, 1.0];
        let p = solve_lyapunov(&a, &q, 2).unwrap();
        assert!(residual(&a, &p, &q, 2) < 1e-10, "residual");
        assert!((p[1] - p[2]).abs() < 1e-15, "symmetric");
        assert!(
            p[0] > 0.0 && p[0] * p[3] - p[1] * p[2] > 0.0,
            "positive definite"
        );
    }

    #[test]
    fn three_by_three_with_a_non_diagonal_q() {
        let a = [-1.0, 2.0, 0.0, -3.0, -4.0, 1.0, 0.5, 0.0, -2.0];
        let q = [2.0, 0.5, 0.0, 0.5, 1.0, 0.1, 0.0, 0.1, 3.0];
        let p = solve_lyapunov(&a, &q, 3).unwrap();
        assert!(residual(&a, &p, &q, 3) < 1e-10);
    }

    #[test]
    fn unstable_matrix_has_no_positive_definite_solution() {
        let a = [1.0, 0.0, 0.0, -1.0];
        let q = [1.0, 0.0, 0.0, 1.0];
        assert!(solve_lyapunov(&a, &q, 2).is_none());
    }
}
