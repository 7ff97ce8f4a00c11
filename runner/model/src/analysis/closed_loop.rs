//! Closed-loop poles of a sampled plant under the inner controller (docs/model.md §10): the
//! loop is stable when every pole lies strictly inside the unit circle.

use super::minimal::minimal;
use crate::controller::StateSpace;
use crate::error::{Error, Result};
use nalgebra::{DMatrix, DVector, RowDVector, linalg::Schur};

/// Largest |pole| of the loop e = −y, δc = K(z) e, y = G(z) δc, with G = (A, B, C)
/// reduced to the states the loop sees.
pub fn max_pole_modulus(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    c: &RowDVector<f64>,
    k: &StateSpace,
) -> Result<f64> {
    let (a, b, c) = minimal(a, b, c);
    let (ng, nk) = (a.nrows(), k.order());
    // x_g⁺ = (A − B D_k C) x_g + B C_k x_k,  x_k⁺ = −B_k C x_g + A_k x_k.
    let mut m = DMatrix::zeros(ng + nk, ng + nk);
    m.view_mut((0, 0), (ng, ng)).copy_from(&(&a - &b * &c * k.d));
    m.view_mut((0, ng), (ng, nk)).copy_from(&(&b * &k.c));
    m.view_mut((ng, 0), (nk, ng)).copy_from(&(-&k.b * &c));
    m.view_mut((ng, ng), (nk, nk)).copy_from(&k.a);
    if m.nrows() == 0 {
        return Ok(0.0);
    }
    let schur = Schur::try_new(m, f64::EPSILON, 100_000)
        .ok_or_else(|| Error::Numeric("closed-loop eigenvalues did not converge".into()))?;
    Ok(schur.complex_eigenvalues().iter().fold(0.0f64, |r, l| r.max(l.norm())))
}
