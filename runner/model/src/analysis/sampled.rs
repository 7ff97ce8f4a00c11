//! The plant the discrete controller sees (docs/model.md §10): servo and linear model sampled
//! with a zero-order hold, the input delayed by the loop delay exactly, including a
//! delay that is not a whole number of samples (state augmentation).

use crate::actuator::ActuatorConfig;
use crate::error::{Result, config_err};
use crate::linearize::LinearModel;
use nalgebra::{DMatrix, DVector, RowDVector};

/// States of the continuous part: δ, δ̇ (servo), u, w, q, θ.
const CONTINUOUS: usize = 6;
/// Index of q and θ in the sampled state.
const Q: usize = 4;
const THETA: usize = 5;
/// A delay within this fraction of a sample of a whole number of samples is whole.
const WHOLE_SAMPLE_TOL: f64 = 1e-9;
/// Longest delay line accepted, in samples (a bound on memory, far beyond any rig's delay).
pub const MAX_DELAY_SAMPLES: usize = 1000;

/// x[k+1] = A x[k] + B δc[k], q[k] = C_q x[k], θ[k] = C_θ x[k]; state [δ, δ̇, u, w, q, θ,
/// δc[k−1], …, δc[k−ℓ]] with ℓ = ⌈delay / T⌉.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledPlant {
    /// Transition matrix of the augmented state.
    pub a: DMatrix<f64>,
    /// Input column of the augmented state (into the delay line, or the plant when ℓ = 0).
    pub b: DVector<f64>,
    /// Output row picking q, rad/s.
    pub c_q: RowDVector<f64>,
    /// Output row picking θ, rad.
    pub c_theta: RowDVector<f64>,
    /// ℓ, the number of delay-line states.
    pub delay_samples: usize,
    /// The part of the last delay sample not used, ℓT − delay, s (0 for a whole delay).
    pub delay_advance_s: f64,
    /// The same system unaugmented: x⁺ = Φ x + Σ Γ_i δc[k − lag_i] on the first six states.
    pub phi: DMatrix<f64>,
    /// The held-input terms Γ_i with their lags.
    pub inputs: Vec<DelayedInput>,
}

/// One held-input term of the sampled plant: Γ δc[k − lag].
#[derive(Clone, Debug, PartialEq)]
pub struct DelayedInput {
    /// Γ on the six continuous-part states.
    pub gamma: DVector<f64>,
    /// Samples of delay of this term.
    pub lag: usize,
}

/// Samples servo + plant (cavitator column of `linear.b`) at `t` with the input delayed by `delay_s`.
pub fn sample(linear: &LinearModel, act: &ActuatorConfig, t: f64, delay_s: f64) -> Result<SampledPlant> {
    act.validate()?;
    if !(delay_s.is_finite() && delay_s >= 0.0) {
        return Err(config_err(format!("loop delay must be a finite number of seconds ≥ 0, got {delay_s}")));
    }
    if !(t.is_finite() && t > 0.0) {
        return Err(config_err(format!("sample time must be positive and finite, got {t}")));
    }
    let mut ac = DMatrix::zeros(CONTINUOUS, CONTINUOUS);
    ac[(0, 1)] = 1.0;
    let (w, z) = (act.omega_rad_s, act.zeta);
    ac[(1, 0)] = -w * w;
    ac[(1, 1)] = -2.0 * z * w;
    ac.view_mut((2, 2), (4, 4)).copy_from(&linear.a);
    ac.view_mut((2, 0), (4, 1)).copy_from(&linear.b.column(0));
    let mut bc = DVector::zeros(CONTINUOUS);
    bc[1] = w * w;

    let ratio = delay_s / t;
    if ratio > MAX_DELAY_SAMPLES as f64 {
        return Err(config_err(format!(
            "loop delay {delay_s} s is {ratio:.0} samples of {t} s; at most {MAX_DELAY_SAMPLES} are supported"
        )));
    }
    let (ell, advance) = if (ratio - ratio.round()).abs() < WHOLE_SAMPLE_TOL {
        (ratio.round() as usize, 0.0)
    } else {
        let ell = ratio.ceil();
        (ell as usize, ell * t - delay_s)
    };
    let (phi, gamma) = zoh(&ac, &bc, t)?;
    // Over [kT, (k+1)T) the delayed input is δc[k−ℓ] for T − ε, then δc[k−ℓ+1] for ε.
    let inputs = if advance == 0.0 {
        vec![DelayedInput { gamma, lag: ell }]
    } else {
        let (phi_e, gamma_e) = zoh(&ac, &bc, advance)?;
        let (_, gamma_rest) = zoh(&ac, &bc, t - advance)?;
        vec![
            DelayedInput { gamma: phi_e * gamma_rest, lag: ell },
            DelayedInput { gamma: gamma_e, lag: ell - 1 },
        ]
    };
    let n = CONTINUOUS + ell;
    let mut a = DMatrix::zeros(n, n);
    let mut b = DVector::zeros(n);
    a.view_mut((0, 0), (CONTINUOUS, CONTINUOUS)).copy_from(&phi);
    for DelayedInput { gamma, lag } in &inputs {
        if *lag == 0 {
            let mut head = b.rows_mut(0, CONTINUOUS);
            head += gamma;
        } else {
            let mut col = a.view_mut((0, CONTINUOUS + lag - 1), (CONTINUOUS, 1));
            col += gamma;
        }
    }
    if ell > 0 {
        b[CONTINUOUS] = 1.0;
        for j in 1..ell {
            a[(CONTINUOUS + j, CONTINUOUS + j - 1)] = 1.0;
        }
    }
    let unit = |i: usize| RowDVector::from_fn(n, |_, j| if j == i { 1.0 } else { 0.0 });
    Ok(SampledPlant {
        a,
        b,
        c_q: unit(Q),
        c_theta: unit(THETA),
        delay_samples: ell,
        delay_advance_s: advance,
        phi,
        inputs,
    })
}

/// Φ and Γ of a single-input system, by [`crate::discretize::zoh_dyn`].
fn zoh(a: &DMatrix<f64>, b: &DVector<f64>, h: f64) -> crate::Result<(DMatrix<f64>, DVector<f64>)> {
    let (phi, gamma) =
        crate::discretize::zoh_dyn(a, &DMatrix::from_column_slice(b.len(), 1, b.as_slice()), h)?;
    Ok((phi, gamma.column(0).into_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linearize::linearize;
    use crate::trim::{TrimMode, trim};
    use crate::vehicle::Vehicle;

    fn model() -> LinearModel {
        let v = Vehicle::load("tunnel-scale-2015").unwrap();
        linearize(&v, &trim(&v, TrimMode::Supported).unwrap())
    }

    /// θ samples of a plant driven by a held input sequence.
    fn simulate(p: &SampledPlant, input: impl Fn(usize) -> f64, steps: usize) -> Vec<f64> {
        let mut x = DVector::zeros(p.a.nrows());
        (0..steps)
            .map(|k| {
                let y = (&p.c_theta * &x)[0];
                x = &p.a * &x + &p.b * input(k);
                y
            })
            .collect()
    }

    #[test]
    fn a_fractional_delay_equals_a_whole_delay_on_a_finer_grid() {
        // T = 25 ms, delay 110 ms = 4.4 samples; on a 5 ms grid the delay is 22 whole samples.
        let (lin, act) = (model(), ActuatorConfig::default());
        let coarse = sample(&lin, &act, 0.025, 0.11).unwrap();
        assert_eq!(coarse.delay_samples, 5);
        assert!((coarse.delay_advance_s - 0.015).abs() < 1e-15);
        let fine = sample(&lin, &act, 0.005, 0.11).unwrap();
        assert_eq!((fine.delay_samples, fine.delay_advance_s), (22, 0.0));
        let u = |k: usize| ((k as f64) * 0.7).sin() * 0.01;
        let y_coarse = simulate(&coarse, u, 80);
        let y_fine = simulate(&fine, |k| u(k / 5), 400);
        let scale = y_fine.iter().fold(0.0f64, |m, y| m.max(y.abs()));
        for (k, y) in y_coarse.iter().enumerate() {
            assert!((y - y_fine[5 * k]).abs() < 1e-9 * scale, "k = {k}: {y} vs {}", y_fine[5 * k]);
        }
    }

    #[test]
    fn a_whole_delay_is_a_pure_shift() {
        let (lin, act) = (model(), ActuatorConfig::default());
        let none = sample(&lin, &act, 0.025, 0.0).unwrap();
        let four = sample(&lin, &act, 0.025, 0.1).unwrap();
        assert_eq!((none.a.nrows(), four.a.nrows(), four.delay_samples), (6, 10, 4));
        let u = |k: usize| if k % 13 < 6 { 0.02 } else { -0.01 };
        let y0 = simulate(&none, u, 60);
        let y4 = simulate(&four, u, 64);
        for k in 0..60 {
            assert!((y4[k + 4] - y0[k]).abs() < 1e-15, "k = {k}");
        }
        // Just short of a whole delay approaches it continuously.
        let near = sample(&lin, &act, 0.025, 0.1 - 1e-6).unwrap();
        assert_eq!(near.delay_samples, 4);
        let y_near = simulate(&near, u, 64);
        assert!(y_near.iter().zip(&y4).all(|(a, b)| (a - b).abs() < 1e-5), "continuity");
    }

    #[test]
    fn bad_setups_are_config_errors() {
        let lin = model();
        let e = sample(&lin, &ActuatorConfig::default(), 0.025, -0.1).unwrap_err().to_string();
        assert!(e.contains("loop delay"), "{e}");
        let e = sample(&lin, &ActuatorConfig::default(), 0.025, 1e6).unwrap_err().to_string();
        assert!(e.contains("at most 1000"), "{e}");
        let act = ActuatorConfig { omega_rad_s: 0.0, zeta: 0.7 };
        assert!(sample(&lin, &act, 0.025, 0.1).unwrap_err().to_string().contains("omega_rad_s"));
    }
}
