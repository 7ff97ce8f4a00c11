//! The loop's frequency responses (docs/model.md §10): K_q(z), G_q(z) and G_θ(z) at z = e^{jωT},
//! the inner loop L = K G_q and the outer loop broken at θ, L_θ = K_θ K G_θ / (1 + K G_q).

use super::resolvent::Resolvent;
use super::sampled::SampledPlant;
use crate::controller::Controller;
use nalgebra::{Complex, DMatrix, DVector};
use serde::Serialize;

type C64 = Complex<f64>;

/// The three transfer functions at one frequency.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Inner controller K_q (rad per rad/s).
    pub k: C64,
    /// Sampled plant δc → q, delay included.
    pub g_q: C64,
    /// Sampled plant δc → θ, delay included.
    pub g_theta: C64,
}

impl Point {
    /// The inner loop broken at the cavitator command: L = K G_q.
    pub fn inner(&self) -> C64 {
        self.k * self.g_q
    }

    /// The outer loop broken at θ with the inner loop closed.
    pub fn outer(&self, outer_kp: f64) -> C64 {
        outer_kp * self.k * self.g_theta / (1.0 + self.k * self.g_q)
    }
}

/// Evaluates the loop at any frequency; allocation-free after construction.
#[derive(Clone, Debug)]
pub struct LoopEval {
    k: Resolvent,
    /// The six continuous-part states with the delayed inputs as B(z) z^{−ℓ}.
    g: Resolvent,
    delay_samples: f64,
    t: f64,
    out: [C64; 2],
}

impl LoopEval {
    /// Prepares the controller and the sampled plant for evaluation.
    pub fn new(plant: &SampledPlant, c: &Controller) -> Self {
        let s = &c.inner;
        let k = Resolvent::new(&s.a, std::slice::from_ref(&s.b), &k_rows(s), &[s.d]);
        // Σ Γ_i z^{−lag_i} = z^{−ℓ} Σ Γ_i z^{ℓ − lag_i}.
        let (n, ell) = (plant.phi.nrows(), plant.delay_samples);
        let mut b = vec![DVector::zeros(n); 1 + plant.inputs.iter().map(|i| ell - i.lag).max().unwrap_or(0)];
        for i in &plant.inputs {
            b[ell - i.lag] += &i.gamma;
        }
        let rows = DMatrix::from_rows(&[
            plant.c_q.columns(0, n).into_owned(),
            plant.c_theta.columns(0, n).into_owned(),
        ]);
        let g = Resolvent::new(&plant.phi, &b, &rows, &[0.0, 0.0]);
        Self { k, g, delay_samples: ell as f64, t: c.sample_time_s, out: [C64::default(); 2] }
    }

    /// K, G_q, G_θ at ω (rad/s).
    pub fn at(&mut self, w: f64) -> Point {
        let z = C64::from_polar(1.0, w * self.t);
        self.k.eval(z, &mut self.out[..1]);
        let k = self.out[0];
        self.g.eval(z, &mut self.out);
        let shift = C64::from_polar(1.0, -w * self.t * self.delay_samples);
        Point { k, g_q: self.out[0] * shift, g_theta: self.out[1] * shift }
    }
}

/// C of the controller as a one-row matrix.
fn k_rows(s: &crate::controller::StateSpace) -> DMatrix<f64> {
    DMatrix::from_row_slice(1, s.order(), s.c.as_slice())
}

/// `n` log-spaced frequencies from `lo` to `hi` inclusive.
pub fn grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let step = (hi / lo).ln() / (n.max(2) - 1) as f64;
    let mut w: Vec<f64> = (0..n).map(|i| lo * (step * i as f64).exp()).collect();
    if let Some(last) = w.last_mut() {
        *last = hi;
    }
    w
}

/// |L|, unwrapped phase, |S| = 1/|1 + L| and |T| = |L|/|1 + L| of one loop over the sweep.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Curves {
    /// |L|.
    pub magnitude: Vec<f64>,
    /// ∠L, degrees, unwrapped along the sweep.
    pub phase_deg: Vec<f64>,
    /// |S| = 1/|1 + L|.
    pub sensitivity: Vec<f64>,
    /// |T| = |L|/|1 + L|.
    pub complementary: Vec<f64>,
}

impl Curves {
    /// The curves of a loop sampled as `ls`.
    pub fn of(ls: &[C64]) -> Self {
        let mut phase_deg: Vec<f64> = Vec::with_capacity(ls.len());
        for l in ls {
            let mut p = l.arg().to_degrees();
            if let Some(prev) = phase_deg.last() {
                p += 360.0 * ((prev - p) / 360.0).round();
            }
            phase_deg.push(p);
        }
        Self {
            magnitude: ls.iter().map(|l| l.norm()).collect(),
            phase_deg,
            sensitivity: ls.iter().map(|l| 1.0 / (1.0 + l).norm()).collect(),
            complementary: ls.iter().map(|l| l.norm() / (1.0 + l).norm()).collect(),
        }
    }
}

/// The sweep behind a loop report, for plots: frequencies and both loops' curves.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FrequencyResponse {
    /// Sweep frequencies, rad/s, log-spaced up to Nyquist.
    pub freq_rad_s: Vec<f64>,
    /// The pitch-rate loop L = K G_q.
    pub inner: Curves,
    /// The pitch loop broken at θ.
    pub outer: Curves,
}
