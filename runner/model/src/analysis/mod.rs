//! Loop analysis of docs/model.md §10 on the discrete loop with the exact delay:
//! L(z) = K_q(z) · ZOH[Act(s) P_q(s)](z) · z^{−d}, its margins and sensitivities, and
//! the outer loop broken at θ.

mod closed_loop;
mod margins;
pub mod minimal;
mod resolvent;
mod sampled;
mod search;
mod sensitivity;
mod sweep;
mod text;

pub use margins::Margins;
pub use sampled::{SampledPlant, sample};
pub use sweep::{Curves, FrequencyResponse, LoopEval, Point};

use crate::actuator::ActuatorConfig;
use crate::controller::Controller;
use crate::error::{Result, config_err};
use crate::linearize::LinearModel;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// |S| is reported at this frequency (`sensitivity_low`), rad/s (docs/model.md §10).
pub const SENSITIVITY_LOW_RAD_S: f64 = 0.01;
/// max |T| is reported above this frequency (`complementary_max_above_6hz`), Hz (docs/model.md §10).
pub const COMPLEMENTARY_ABOVE_HZ: f64 = 6.0;
/// The sweep starts here, rad/s, and runs log-spaced to the Nyquist frequency.
pub const SWEEP_LOW_RAD_S: f64 = 1e-3;
/// Number of sweep frequencies (dense enough for the lightly damped short-period mode).
pub const SWEEP_POINTS: usize = 4000;

/// What the controller's loop contains besides the controller and the plant (docs/model.md §8).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopSetup {
    /// The cavitator servo.
    #[serde(default)]
    pub actuator: ActuatorConfig,
    /// Total loop delay, s (default 0.1, the paper's); need not be whole samples.
    #[serde(default = "default_delay_s")]
    pub delay_s: f64,
}

fn default_delay_s() -> f64 {
    0.1
}

impl Default for LoopSetup {
    fn default() -> Self {
        Self { actuator: ActuatorConfig::default(), delay_s: default_delay_s() }
    }
}

/// The inner (pitch-rate) loop's figures.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct InnerLoopReport {
    /// Every closed-loop pole the loop sees strictly inside the unit circle (plant states
    /// invisible at q, such as the θ integrator, are not poles of this loop).
    pub stable: bool,
    #[serde(flatten)]
    pub margins: Margins,
    /// max |S|, S = 1/(1 + L).
    pub sensitivity_peak: f64,
    /// |S| at [`SENSITIVITY_LOW_RAD_S`].
    pub sensitivity_low: f64,
    /// The first frequency where |S| reaches 1, Hz.
    pub sensitivity_crossing_hz: Option<f64>,
    /// max |T| above [`COMPLEMENTARY_ABOVE_HZ`] up to Nyquist, T = L/(1 + L).
    pub complementary_max_above_6hz: Option<f64>,
}

/// The outer (pitch) loop broken at θ, inner loop closed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OuterLoopReport {
    /// The whole cascade's closed-loop poles strictly inside the unit circle.
    pub stable: bool,
    #[serde(flatten)]
    pub margins: Margins,
}

/// The loop analysis of one controller on one linear model (docs/model.md §10).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LoopReport {
    /// Controller name.
    pub controller: String,
    /// The controller's content hash: exactly which dynamics were analysed.
    pub controller_hash: String,
    /// Controller sample time, s.
    pub sample_time_s: f64,
    /// Loop delay analysed, s.
    pub delay_s: f64,
    /// Delay-line length ℓ = ⌈delay / T⌉ in the sampled plant.
    pub delay_samples: usize,
    /// Servo dynamics analysed.
    pub actuator: ActuatorConfig,
    /// Largest closed-loop pole modulus of the inner loop (behind `inner.stable`).
    pub inner_pole_modulus_max: f64,
    /// Largest closed-loop pole modulus of the cascade (behind `outer.stable`).
    pub outer_pole_modulus_max: f64,
    /// Pitch-rate loop figures.
    pub inner: InnerLoopReport,
    /// Pitch loop figures.
    pub outer: OuterLoopReport,
    /// The sweep behind the figures (left out of the JSON report: plots ask for it).
    #[serde(skip)]
    pub response: FrequencyResponse,
}

/// Analyses `controller` on the cavitator → pitch channel of `linear` (state
/// [u, w, q, θ], input column 0) with the servo and delay of `setup`.
pub fn analyze_loop(linear: &LinearModel, controller: &Controller, setup: &LoopSetup) -> Result<LoopReport> {
    let t = controller.sample_time_s;
    let plant = sample(linear, &setup.actuator, t, setup.delay_s)?;
    let nyquist = PI / t;
    if nyquist <= SWEEP_LOW_RAD_S * 10.0 {
        return Err(config_err(format!(
            "sample time {t} s is too long for a loop analysis (Nyquist {nyquist} rad/s)"
        )));
    }
    let kp = controller.outer_kp;
    let ws = sweep::grid(SWEEP_LOW_RAD_S, nyquist, SWEEP_POINTS);
    let mut ev = LoopEval::new(&plant, controller);
    let pts: Vec<Point> = ws.iter().map(|&w| ev.at(w)).collect();
    let li: Vec<_> = pts.iter().map(Point::inner).collect();
    let lo: Vec<_> = pts.iter().map(|p| p.outer(kp)).collect();

    let inner_margins = margins::margins(&ws, &li, &mut |w| ev.at(w).inner());
    let outer_margins = margins::margins(&ws, &lo, &mut |w| ev.at(w).outer(kp));
    let fig = sensitivity::figures(
        &ws,
        &li,
        &mut |w| ev.at(w).inner(),
        SENSITIVITY_LOW_RAD_S,
        COMPLEMENTARY_ABOVE_HZ,
    );
    let inner_pole = closed_loop::max_pole_modulus(&plant.a, &plant.b, &plant.c_q, &controller.inner)?;
    let c_outer = &plant.c_q + &plant.c_theta * kp;
    let outer_pole = closed_loop::max_pole_modulus(&plant.a, &plant.b, &c_outer, &controller.inner)?;
    Ok(LoopReport {
        controller: controller.name.clone(),
        controller_hash: controller.content_hash(),
        sample_time_s: t,
        delay_s: setup.delay_s,
        delay_samples: plant.delay_samples,
        actuator: setup.actuator,
        inner_pole_modulus_max: inner_pole,
        outer_pole_modulus_max: outer_pole,
        inner: InnerLoopReport {
            stable: inner_pole < 1.0,
            margins: inner_margins,
            sensitivity_peak: fig.peak,
            sensitivity_low: fig.low,
            sensitivity_crossing_hz: fig.crossing_hz,
            complementary_max_above_6hz: fig.complementary_max,
        },
        outer: OuterLoopReport { stable: outer_pole < 1.0, margins: outer_margins },
        response: FrequencyResponse { inner: Curves::of(&li), outer: Curves::of(&lo), freq_rad_s: ws },
    })
}

#[cfg(test)]
mod tests;
