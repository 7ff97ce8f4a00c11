//! Exact zero-order-hold discretisation (docs/model.md §7): x[k+1] = Φ x[k] + Γ u[k] with the
//! input held over the step, from one matrix exponential of the augmented system.

use crate::Result;
use nalgebra::{DMatrix, SMatrix};

/// Φ = e^{Ah}, Γ = ∫₀ʰ e^{Aτ} dτ B, for fixed sizes (N states, M inputs).
pub fn zoh<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    h: f64,
) -> Result<(SMatrix<f64, N, N>, SMatrix<f64, N, M>)> {
    let (phi, gamma) = zoh_dyn(
        &DMatrix::from_column_slice(N, N, a.as_slice()),
        &DMatrix::from_column_slice(N, M, b.as_slice()),
        h,
    )?;
    Ok((SMatrix::from_column_slice(phi.as_slice()), SMatrix::from_column_slice(gamma.as_slice())))
}

/// The same for matrices of any size: exp([[A, B], [0, 0]] h) = [[Φ, Γ], [0, I]]. A model
/// or step whose matrix is not finite or too large for the exponential is an error.
pub fn zoh_dyn(a: &DMatrix<f64>, b: &DMatrix<f64>, h: f64) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let (n, m) = (a.nrows(), b.ncols());
    let mut aug = DMatrix::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * h));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * h));
    let e = crate::numeric::expm(&aug, &format!("discretising the model at a step of {h} s"))?;
    Ok((e.view((0, 0), (n, n)).into_owned(), e.view((0, n), (n, m)).into_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix1, Matrix2, Matrix2x1};

    #[test]
    fn first_order_lag_matches_the_closed_form() {
        // ẋ = −a x + a u: Φ = e^{−ah}, Γ = 1 − e^{−ah}.
        let (a, h) = (3.0, 0.01);
        let (phi, gamma) = zoh(&Matrix1::new(-a), &Matrix1::new(a), h).unwrap();
        assert!((phi[0] - (-a * h).exp()).abs() < 1e-15);
        assert!((gamma[0] - (1.0 - (-a * h).exp())).abs() < 1e-15);
    }

    #[test]
    fn double_integrator_matches_the_closed_form() {
        let (phi, gamma) = zoh(&Matrix2::new(0.0, 1.0, 0.0, 0.0), &Matrix2x1::new(0.0, 1.0), 0.1).unwrap();
        assert!((phi - Matrix2::new(1.0, 0.1, 0.0, 1.0)).amax() < 1e-15);
        assert!((gamma - Matrix2x1::new(0.005, 0.1)).amax() < 1e-15);
    }

    #[test]
    fn an_overflowing_model_is_an_error_not_a_hang() {
        let e = zoh(&Matrix1::new(-1e300), &Matrix1::new(1e300), 1e-3).unwrap_err().to_string();
        assert!(e.contains("discretising") && e.contains("norm"), "{e}");
        let e = zoh(&Matrix1::new(f64::INFINITY), &Matrix1::new(1.0), 1e-3).unwrap_err().to_string();
        assert!(e.contains("non-finite"), "{e}");
    }
}
