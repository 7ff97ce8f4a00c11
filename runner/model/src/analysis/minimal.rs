//! The part of a single-input single-output plant the loop can see (docs/model.md §10): states
//! that are unreachable from the input or invisible at the output (e.g. θ in the
//! pitch-rate loop, whose integrator pole at z = 1 is not a pole of that loop) are removed.

use nalgebra::{DMatrix, DVector, RowDVector};

/// A Krylov vector smaller than this fraction of ‖A‖ (plus 1) ends the reachable subspace.
const BREAKDOWN: f64 = 1e-10;

/// (A, B, C) restricted to its reachable and observable subspace by orthogonal projections.
pub fn minimal(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    c: &RowDVector<f64>,
) -> (DMatrix<f64>, DVector<f64>, RowDVector<f64>) {
    let v = krylov(a, b);
    let (a1, b1, c1) = (v.transpose() * a * &v, v.transpose() * b, c * &v);
    let w = krylov(&a1.transpose(), &c1.transpose());
    (w.transpose() * &a1 * &w, w.transpose() * b1, c1 * w)
}

/// An orthonormal basis (columns) of span{v, Av, A²v, …}, by Arnoldi with reorthogonalisation.
fn krylov(a: &DMatrix<f64>, v: &DVector<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let scale = a.norm() + 1.0;
    let mut basis: Vec<DVector<f64>> = Vec::with_capacity(n);
    let (mut next, mut size) = (v.clone(), v.norm());
    if size == 0.0 || !size.is_finite() {
        return DMatrix::zeros(n, 0);
    }
    loop {
        basis.push(next / size);
        if basis.len() == n {
            break;
        }
        next = a * basis.last().expect("just pushed");
        for _ in 0..2 {
            for q in &basis {
                let p = q.dot(&next);
                next.axpy(-p, q, 1.0);
            }
        }
        size = next.norm();
        if size <= BREAKDOWN * scale {
            break;
        }
    }
    DMatrix::from_columns(&basis)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drops_an_unobservable_integrator_and_keeps_the_rest() {
        // x1' = 0.5 x1 + u, x2' = x2 + x1 (integrator of x1), y = x1: x2 is invisible.
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 1.0, 1.0]);
        let b = DVector::from_row_slice(&[1.0, 0.0]);
        let (ar, br, cr) = minimal(&a, &b, &RowDVector::from_row_slice(&[1.0, 0.0]));
        assert_eq!(ar.nrows(), 1);
        assert!((ar[(0, 0)] - 0.5).abs() < 1e-15 && (br[0] * cr[0] - 1.0).abs() < 1e-15);
        // Seen through y = x2 both states matter.
        let (ar, _, _) = minimal(&a, &b, &RowDVector::from_row_slice(&[0.0, 1.0]));
        assert_eq!(ar.nrows(), 2);
    }
}
