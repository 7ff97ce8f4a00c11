//! Ordinary least squares with standard errors: the fits of docs/model.md §3's coefficients and
//! of the servo's ARX model are all linear in their parameters.

use model::error::{Error, Result};
use nalgebra::{DMatrix, DVector};

/// A least-squares fit y ≈ X β: the parameters, their standard errors and the residual.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    pub params: Vec<f64>,
    /// Standard error of each parameter, σ̂ √((XᵀX)⁻¹)ᵢᵢ with σ̂² = RSS / (n − p), times
    /// √`inflation` when the residuals are correlated in time (see [`fit_in_time`]).
    pub std_err: Vec<f64>,
    /// Variance inflation for correlated residuals, 1 + 2 Σ ρ_k (1 for [`fit`]).
    pub inflation: f64,
    /// Residual standard deviation σ̂.
    pub residual_std: f64,
    /// Number of rows fitted.
    pub n: usize,
}

/// Fits `rows` (each the regressors of one observation) to `y`; `what` names the fit in
/// errors. The standard errors assume independent residuals.
pub fn fit(rows: &[Vec<f64>], y: &[f64], what: &str) -> Result<Fit> {
    solve(rows, y, what).map(|(f, _)| f)
}

/// The least-squares solution and its residuals.
fn solve(rows: &[Vec<f64>], y: &[f64], what: &str) -> Result<(Fit, Vec<f64>)> {
    let n = y.len();
    let p = rows.first().map_or(0, Vec::len);
    if p == 0 || rows.len() != n {
        return Err(Error::Numeric(format!("{what}: no regressors")));
    }
    if n < 3 * p + 10 {
        return Err(Error::Config(format!("{what}: {n} usable samples are too few for {p} parameters")));
    }
    // Columns are scaled to unit RMS before solving: δ³ is a thousand times smaller than 1.
    let x = DMatrix::from_fn(n, p, |i, j| rows[i][j]);
    let scale: Vec<f64> = (0..p).map(|j| (x.column(j).norm_squared() / n as f64).sqrt()).collect();
    if let Some(j) = scale.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(Error::Config(format!("{what}: regressor {j} is zero over every sample")));
    }
    let xs = DMatrix::from_fn(n, p, |i, j| x[(i, j)] / scale[j]);
    let yv = DVector::from_column_slice(y);
    let xtx = xs.transpose() * &xs;
    let inv = xtx.clone().try_inverse().filter(|m| m.iter().all(|v| v.is_finite())).ok_or_else(|| {
        Error::Config(format!("{what}: the data cannot separate the {p} parameters (singular regressors)"))
    })?;
    let cond = xtx.norm() * inv.norm();
    if !cond.is_finite() || cond >= 1e12 {
        return Err(Error::Config(format!(
            "{what}: the data hardly separate the {p} parameters (condition {cond:.1e})"
        )));
    }
    let beta_s = &inv * (xs.transpose() * &yv);
    let resid = &yv - &xs * &beta_s;
    let rss = resid.norm_squared();
    let sigma2 = rss / (n - p) as f64;
    let params: Vec<f64> = (0..p).map(|j| beta_s[j] / scale[j]).collect();
    let std_err: Vec<f64> = (0..p).map(|j| (sigma2 * inv[(j, j)]).sqrt() / scale[j]).collect();
    if params.iter().chain(&std_err).any(|v| !v.is_finite()) {
        return Err(Error::Numeric(format!("{what}: the fit is not finite")));
    }
    Ok((Fit { params, std_err, residual_std: sigma2.sqrt(), n, inflation: 1.0 }, resid.as_slice().to_vec()))
}

/// [`fit`] on rows in time order: the standard errors are widened by the residuals'
/// autocorrelation (1 + 2 Σ ρ_k summed up to the first lag where ρ ≤ 0, at most 500 lags),
/// so band-limited noise, whose neighbouring samples are not independent, is not mistaken
/// for many independent measurements.
pub fn fit_in_time(rows: &[Vec<f64>], y: &[f64], what: &str) -> Result<Fit> {
    let (mut f, r) = solve(rows, y, what)?;
    let n = r.len();
    let c0 = r.iter().map(|v| v * v).sum::<f64>() / n as f64;
    let mut inflation = 1.0;
    if c0 > 0.0 {
        for lag in 1..n.min(500) {
            let c = r[lag..].iter().zip(&r[..n - lag]).map(|(a, b)| a * b).sum::<f64>() / n as f64;
            let rho = c / c0;
            if rho <= 0.0 {
                break;
            }
            inflation += 2.0 * rho;
        }
    }
    f.inflation = inflation;
    for e in &mut f.std_err {
        *e *= inflation.sqrt();
    }
    Ok(f)
}

/// fit% = 100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖), docs/model.md §12's model-agreement measure.
pub fn fit_percent(y: &[f64], yhat: &[f64]) -> f64 {
    let n = y.len().max(1) as f64;
    let mean = y.iter().sum::<f64>() / n;
    let err: f64 = y.iter().zip(yhat).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
    let spread: f64 = y.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>().sqrt();
    if spread > 0.0 { 100.0 * (1.0 - err / spread) } else { f64::NAN }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_recovers_a_polynomial_with_honest_errors() {
        // y = 0.9 + 0.1 x² with a deterministic ±0.01 "noise".
        let xs: Vec<f64> = (0..400).map(|i| -0.2 + 0.4 * i as f64 / 399.0).collect();
        let noise = |i: usize| if i.is_multiple_of(2) { 0.01 } else { -0.01 };
        let y: Vec<f64> = xs.iter().enumerate().map(|(i, x)| 0.9 + 0.1 * x * x + noise(i)).collect();
        let rows: Vec<Vec<f64>> = xs.iter().map(|x| vec![1.0, x * x]).collect();
        let f = fit(&rows, &y, "test").unwrap();
        assert!((f.params[0] - 0.9).abs() < 3.0 * f.std_err[0], "{f:?}");
        assert!((f.params[1] - 0.1).abs() < 3.0 * f.std_err[1], "{f:?}");
        assert!((f.residual_std - 0.01).abs() < 1e-3, "{f:?}");
        // Alternating residuals are anti-correlated: no widening.
        assert_eq!(fit_in_time(&rows, &y, "test").unwrap().inflation, 1.0);
        // A slow wobble on top is correlated over many samples: the errors widen.
        let y2: Vec<f64> =
            xs.iter().enumerate().map(|(i, x)| 0.9 + 0.1 * x * x + 0.01 * (i as f64 / 20.0).sin()).collect();
        let (plain, wide) = (fit(&rows, &y2, "t").unwrap(), fit_in_time(&rows, &y2, "t").unwrap());
        assert!(wide.inflation > 5.0 && wide.std_err[0] > 2.0 * plain.std_err[0], "{wide:?}");
    }

    #[test]
    fn degenerate_data_is_refused_by_name() {
        let rows: Vec<Vec<f64>> = (0..100).map(|_| vec![1.0, 0.0]).collect();
        let e = fit(&rows, &vec![1.0; 100], "cavitator C_X").unwrap_err().to_string();
        assert!(e.contains("cavitator C_X") && e.contains("zero over every sample"), "{e}");
        let rows: Vec<Vec<f64>> = (0..100).map(|_| vec![1.0, 2.0]).collect();
        let e = fit(&rows, &vec![1.0; 100], "fin").unwrap_err().to_string();
        assert!(e.contains("cannot separate") || e.contains("hardly separate"), "{e}");
        let e = fit(&[vec![1.0]], &[1.0], "fin").unwrap_err().to_string();
        assert!(e.contains("too few"), "{e}");
    }
}
