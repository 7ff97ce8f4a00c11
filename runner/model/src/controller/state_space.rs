//! The inner pitch-rate controller as a single-input single-output state space
//! (docs/model.md §9), and the Tustin discretisation of a continuous one.

use crate::error::{Result, config_err};
use nalgebra::{Complex, DMatrix, DVector, RowDVector};

/// x⁺ = A x + B e, u = C x + D e: input the pitch-rate error (rad/s), output the
/// cavitator command (rad). Discrete (x⁺ = x[k+1]) or continuous (x⁺ = ẋ).
#[derive(Clone, Debug, PartialEq)]
pub struct StateSpace {
    /// n × n state matrix.
    pub a: DMatrix<f64>,
    /// Input column (n).
    pub b: DVector<f64>,
    /// Output row (n).
    pub c: RowDVector<f64>,
    /// Direct gain.
    pub d: f64,
}

impl StateSpace {
    /// Number of states.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// The bilinear (Tustin) map s = (2/T)(z − 1)/(z + 1) of this continuous system,
    /// without prewarping: with M = (I − AT/2)⁻¹, A_d = M(I + AT/2), B_d = T·M B,
    /// C_d = C M, D_d = D + (T/2) C M B.
    pub fn tustin(&self, t: f64) -> Result<StateSpace> {
        let n = self.order();
        let half = 0.5 * t;
        let id = DMatrix::<f64>::identity(n, n);
        let m = (&id - &self.a * half).try_inverse().ok_or_else(|| {
            config_err(format!(
                "the continuous inner controller has a pole at s = 2/T = {:.6} rad/s, where Tustin \
                 discretisation at T = {t} s is undefined",
                1.0 / half
            ))
        })?;
        let mb = &m * &self.b;
        let out = StateSpace {
            a: &m * (&id + &self.a * half),
            b: &mb * t,
            c: &self.c * &m,
            d: self.d + half * (&self.c * &mb)[0],
        };
        let finite = out.a.iter().chain(out.b.iter()).chain(out.c.iter()).all(|x| x.is_finite());
        if !finite || !out.d.is_finite() {
            return Err(config_err(format!(
                "Tustin discretisation of the continuous inner controller at T = {t} s is not finite \
                 (I − A·T/2 is numerically singular)"
            )));
        }
        Ok(out)
    }

    /// C (zI − A)⁻¹ B + D at a complex point (for checks; allocates).
    pub fn response(&self, z: Complex<f64>) -> Complex<f64> {
        let n = self.order();
        let m = DMatrix::<Complex<f64>>::from_fn(n, n, |i, j| {
            let diag = if i == j { z } else { Complex::new(0.0, 0.0) };
            diag - Complex::new(self.a[(i, j)], 0.0)
        });
        let b = DVector::<Complex<f64>>::from_fn(n, |i, _| Complex::new(self.b[i], 0.0));
        let x = m.lu().solve(&b).unwrap_or_else(|| DVector::from_element(n, Complex::new(f64::NAN, 0.0)));
        let cx: Complex<f64> = (0..n).map(|i| x[i] * self.c[i]).sum();
        cx + self.d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_order(a: f64, b: f64) -> StateSpace {
        // b/(s + a)
        StateSpace {
            a: DMatrix::from_element(1, 1, -a),
            b: DVector::from_element(1, b),
            c: RowDVector::from_element(1, 1.0),
            d: 0.0,
        }
    }

    #[test]
    fn tustin_of_a_first_order_lag_matches_the_closed_form() {
        let (a, b, t) = (3.0, 2.0, 0.025);
        let d = first_order(a, b).tustin(t).unwrap();
        // H(z) = bT(z + 1) / ((2 + aT) z − (2 − aT)).
        let pole = (2.0 - a * t) / (2.0 + a * t);
        assert!((d.a[(0, 0)] - pole).abs() < 1e-15, "{}", d.a[(0, 0)]);
        assert!((d.d - b * t / (2.0 + a * t)).abs() < 1e-15, "{}", d.d);
        for w in [0.0, 0.3, 5.0, 60.0, 125.0] {
            let z = Complex::new(0.0, w * t).exp();
            let want = b * t * (z + 1.0) / ((2.0 + a * t) * z - (2.0 - a * t));
            let got = d.response(z);
            assert!((got - want).norm() < 1e-13 * want.norm().max(1.0), "ω = {w}: {got} vs {want}");
            // And the continuous response at the warped frequency s = (2/T) j tan(ωT/2).
            let s = Complex::new(0.0, 2.0 / t * (0.5 * w * t).tan());
            assert!((got - b / (s + a)).norm() < 1e-12, "ω = {w}");
        }
    }

    #[test]
    fn tustin_rejects_a_pole_at_two_over_t() {
        let e = first_order(-80.0, 1.0).tustin(0.025).unwrap_err().to_string();
        assert!(e.contains("2/T = 80.000000 rad/s"), "{e}");
    }
}
