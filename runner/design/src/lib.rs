//! Controller design for hssv: H∞ mixed-sensitivity synthesis of the cascade's inner
//! (pitch-rate) loop from a vehicle and a weights file, the loop analysis of the result on
//! the exact delay (docs/model.md §10), its predicted paper maneuver (§11), and an offline
//! HTML report.

pub mod error;
pub mod hinf;
pub mod lti;
pub mod plant;
mod report;
pub mod riccati;
pub mod weights;

pub use error::{DesignError, Result};
pub use weights::Weights;

use hinf::{GammaSearch, GeneralizedPlant, Synthesis};
use lti::Lti;
use model::analysis::{LoopReport, LoopSetup, analyze_loop};
use model::controller::{Controller, InnerForm, StateSpace};
use model::linearize::linearize;
use model::trim::{TrimMode, trim};
use model::vehicle::Vehicle;
use nalgebra::Complex;
use serde::{Deserialize, Serialize};

/// The paper's Fig. 12 maneuver, flown on the nonlinear model to predict the design's response.
const MANEUVER: &str = include_str!("../../../scenarios/paper/fig12_tracking_and_gust.rhai");

/// What to design for: the vehicle, the weights and the names that go into the provenance.
pub struct DesignInput<'a> {
    pub vehicle: &'a Vehicle,
    /// How the vehicle was named (preset, file or stored name@version).
    pub vehicle_label: String,
    pub weights: &'a Weights,
    /// Where the weights came from (a file path, or "request").
    pub weights_label: String,
    /// Fly the paper maneuver on the nonlinear model (about a tenth of a second in release).
    pub predict_maneuver: bool,
}

/// The loop figures of the designed controller (docs/model.md §10), on the exact delay.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct DesignMargins {
    pub inner_stable: bool,
    pub inner_gain_margin: Option<f64>,
    pub inner_phase_margin_deg: Option<f64>,
    pub inner_gain_crossover_rad_s: Option<f64>,
    pub sensitivity_peak: f64,
    pub outer_stable: bool,
    pub outer_gain_margin: Option<f64>,
    pub outer_phase_margin_deg: Option<f64>,
    pub outer_gain_crossover_rad_s: Option<f64>,
}

/// The predicted paper maneuver (Fig. 12) on the nonlinear model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ManeuverPrediction {
    pub overshoot_pct: Option<f64>,
    pub rise_time_s: Option<f64>,
    pub gust_pitch_rms_deg: Option<f64>,
}

/// |S|, |T| and |KS| of the discrete loop against the inverse weights, over frequency.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct DesignCurves {
    pub freq_rad_s: Vec<f64>,
    pub sensitivity: Vec<f64>,
    pub complementary: Vec<f64>,
    pub control_sensitivity: Vec<f64>,
    /// 1/|W1(jω)| (absent without W1).
    pub inv_w1: Option<Vec<f64>>,
    pub inv_w2: Option<Vec<f64>>,
    pub inv_w3: Option<Vec<f64>>,
}

/// The figures of a design, for JSON output and the API.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct DesignSummary {
    /// Controller name.
    pub controller: String,
    /// Content hash of its discrete dynamics.
    pub controller_hash: String,
    /// The H∞ norm bound achieved (the smallest feasible γ found).
    pub gamma: f64,
    /// The largest γ found infeasible; the optimum lies between it and `gamma`.
    pub gamma_infeasible: f64,
    /// The γ the central controller was built at (`gamma` × controller_gamma_factor).
    pub controller_gamma: f64,
    /// Relative width of the γ bracket the bisection stopped at.
    pub gamma_tolerance: f64,
    /// Feasibility tests of the γ-iteration.
    pub iterations: usize,
    /// States of the design plant G (servo, vehicle, Padé).
    pub plant_order: usize,
    /// States of the controller.
    pub controller_order: usize,
    /// Loop delay analysed exactly, s.
    pub delay_s: f64,
    pub margins: DesignMargins,
    pub maneuver: Option<ManeuverPrediction>,
}

/// A finished design.
pub struct Design {
    pub summary: DesignSummary,
    /// The controller, discretised with Tustin, with its provenance, as read back from `json`.
    pub controller: Controller,
    /// The controller file's text (the project's controller JSON).
    pub json: String,
    /// The continuous central controller.
    pub continuous: Lti,
    pub loop_report: LoopReport,
    pub curves: DesignCurves,
}

/// The servo the design uses: the vehicle's identified one or the default.
pub fn actuator_of(vehicle: &Vehicle) -> model::actuator::ActuatorConfig {
    vehicle.config.actuator.unwrap_or_default()
}

/// The generalised plant of `weights` on `vehicle` at its supported trim (docs/model.md §4–§5).
pub fn generalized_plant(vehicle: &Vehicle, weights: &Weights) -> Result<(Lti, GeneralizedPlant)> {
    let t = trim(vehicle, TrimMode::Supported)?;
    let lin = linearize(vehicle, &t);
    let g = plant::design_plant(&lin, &actuator_of(vehicle), weights.delay_s, weights.pade_order);
    let p = plant::augment(&g, weights);
    Ok((g, p))
}

/// The γ search a weights file asks for.
fn search(w: &Weights) -> GammaSearch {
    GammaSearch {
        tolerance: w.gamma_tolerance,
        controller_factor: w.controller_gamma_factor,
        ..GammaSearch::default()
    }
}

/// The γ-iteration alone (what the benchmark times).
pub fn synthesize(vehicle: &Vehicle, weights: &Weights) -> Result<Synthesis> {
    let (_, p) = generalized_plant(vehicle, weights)?;
    hinf::synthesize(&p, &search(weights))
}

/// Designs, discretises, analyses and (optionally) flies the controller.
pub fn design(input: &DesignInput) -> Result<Design> {
    let w = input.weights;
    w.validate(&input.weights_label)?;
    let (g, p) = generalized_plant(input.vehicle, w)?;
    let syn = hinf::synthesize(&p, &search(w))?;
    let k = &syn.controller;
    let inner = StateSpace {
        a: k.a.clone(),
        b: k.b.column(0).into_owned(),
        c: k.c.row(0).into_owned(),
        d: k.d[(0, 0)],
    };
    let name = w.name.clone().unwrap_or_else(|| format!("hinf-{}", input.vehicle.config.name));
    let mut controller = Controller::new(&name, w.sample_time_s, w.outer_kp, inner, InnerForm::Continuous)?;
    controller.description = Some(format!(
        "Cascade pitch controller designed by hssv design: continuous H-infinity mixed-sensitivity \
         pitch-rate controller (optimal gamma {:.4}, central controller at {:.4}) on the servo, the linear model of {} and a ({n},{n}) Padé \
         approximant of the {} s loop delay, discretised with Tustin at {} s; outer gain {}.",
        syn.gamma,
        syn.controller_gamma,
        input.vehicle.config.name,
        w.delay_s,
        w.sample_time_s,
        w.outer_kp,
        n = w.pade_order
    ));
    let setup = LoopSetup { actuator: actuator_of(input.vehicle), delay_s: w.delay_s };
    let t = trim(input.vehicle, TrimMode::Supported)?;
    let lin = linearize(input.vehicle, &t);
    let report = analyze_loop(&lin, &controller, &setup)?;
    let margins = DesignMargins {
        inner_stable: report.inner.stable,
        inner_gain_margin: report.inner.margins.gain_margin,
        inner_phase_margin_deg: report.inner.margins.phase_margin_deg,
        inner_gain_crossover_rad_s: report.inner.margins.phase_margin_rad_s,
        sensitivity_peak: report.inner.sensitivity_peak,
        outer_stable: report.outer.stable,
        outer_gain_margin: report.outer.margins.gain_margin,
        outer_phase_margin_deg: report.outer.margins.phase_margin_deg,
        outer_gain_crossover_rad_s: report.outer.margins.phase_margin_rad_s,
    };
    let curves = curves(&controller, &report, w);
    let maneuver = if input.predict_maneuver { Some(predict(input.vehicle, &controller)?) } else { None };
    let summary = DesignSummary {
        controller: controller.name.clone(),
        controller_hash: controller.content_hash(),
        gamma: syn.gamma,
        gamma_infeasible: syn.gamma_infeasible,
        controller_gamma: syn.controller_gamma,
        gamma_tolerance: w.gamma_tolerance,
        iterations: syn.iterations,
        plant_order: g.order(),
        controller_order: k.order(),
        delay_s: w.delay_s,
        margins,
        maneuver,
    };
    let mut expected = serde_json::Map::new();
    let mut put = |k: &str, v: Option<f64>| {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            expected.insert(k.to_string(), serde_json::json!(round4(v)));
        }
    };
    put("inner_gain_margin", margins.inner_gain_margin);
    put("inner_phase_margin_deg", margins.inner_phase_margin_deg);
    put("inner_gain_crossover_rad_s", margins.inner_gain_crossover_rad_s);
    put("sensitivity_peak", Some(margins.sensitivity_peak));
    put("outer_gain_margin", margins.outer_gain_margin);
    put("outer_phase_margin_deg", margins.outer_phase_margin_deg);
    put("outer_gain_crossover_rad_s", margins.outer_gain_crossover_rad_s);
    // The delay these margins hold at: the loop is analysed at it by default (docs/model.md §9).
    put("delay_s", Some(w.delay_s));
    expected.insert(
        "note".into(),
        serde_json::json!(format!(
            "computed by hssv design on the discrete loop with the exact {} s delay",
            w.delay_s
        )),
    );
    controller.expected = expected;
    controller.provenance = provenance(input, &syn);
    // As every loader will read it (the JSON text's numbers), so the hash is the one stored.
    let json = serde_json::to_string_pretty(&controller.to_json()).expect("a JSON value always serialises");
    let controller = Controller::from_json(&json, &name)?;
    let summary = DesignSummary { controller_hash: controller.content_hash(), ..summary };
    Ok(Design { summary, controller, json, continuous: syn.controller, loop_report: report, curves })
}

fn round4(v: f64) -> f64 {
    if v == 0.0 {
        return 0.0;
    }
    let mag = 10f64.powi(3 - v.abs().log10().floor() as i32);
    (v * mag).round() / mag
}

/// Tool, version, date, vehicle, weights and γ, as stored with the controller.
fn provenance(input: &DesignInput, syn: &Synthesis) -> serde_json::Map<String, serde_json::Value> {
    let mut m = serde_json::Map::new();
    m.insert("tool".into(), "hssv design".into());
    m.insert("hssv_version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert("date".into(), rfc3339_now().into());
    m.insert("vehicle".into(), input.vehicle_label.clone().into());
    m.insert("vehicle_name".into(), input.vehicle.config.name.clone().into());
    m.insert("weights_source".into(), input.weights_label.clone().into());
    m.insert("weights".into(), serde_json::to_value(input.weights).unwrap_or_default());
    m.insert("gamma".into(), syn.gamma.into());
    m.insert("controller_gamma".into(), syn.controller_gamma.into());
    m.insert(
        "method".into(),
        "two-Riccati central controller (Glover-Doyle), gamma bisection, Tustin".into(),
    );
    m
}

/// The current UTC time as RFC 3339, seconds precision.
fn rfc3339_now() -> String {
    let secs =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// |S|, |T|, |KS| on the analysis sweep, and the inverse weights at the same frequencies.
fn curves(c: &Controller, report: &LoopReport, w: &Weights) -> DesignCurves {
    let r = &report.response;
    let t = c.sample_time_s;
    let ks: Vec<f64> = r
        .freq_rad_s
        .iter()
        .zip(&r.inner.sensitivity)
        .map(|(&om, s)| c.inner.response(Complex::from_polar(1.0, om * t)).norm() * s)
        .collect();
    let inv = |l: Option<Lti>| {
        l.map(|l| r.freq_rad_s.iter().map(|&om| 1.0 / l.at(Complex::new(0.0, om))[(0, 0)].norm()).collect())
    };
    DesignCurves {
        freq_rad_s: r.freq_rad_s.clone(),
        sensitivity: r.inner.sensitivity.clone(),
        complementary: r.inner.complementary.clone(),
        control_sensitivity: ks,
        inv_w1: inv(w.w1.map(|x| x.lti())),
        inv_w2: inv(w.w2.map(|x| x.lti())),
        inv_w3: inv(w.w3.map(|x| x.lti())),
    }
}

/// Flies the paper maneuver with `controller` on the nonlinear model of `vehicle`.
pub fn predict(vehicle: &Vehicle, controller: &Controller) -> Result<ManeuverPrediction> {
    let compiled = scenario::compile_str(MANEUVER, "fig12", &scenario::ScenarioOptions::default())?;
    let plan = compiled
        .plan
        .points()
        .into_iter()
        .next()
        .ok_or_else(|| DesignError::Numeric("the paper maneuver compiled to no run".into()))?;
    let mut spec = campaign::run::RunSpec::from_plan(&plan)?;
    spec.vehicle = vehicle.clone();
    spec.sim = sim::transducer::sim::SimConfig::for_vehicle(&vehicle.config);
    spec.controller = controller.clone();
    spec.backend = plan::Backend::Nonlinear;
    let out = spec.run()?;
    let get = |k: &str| out.metrics.values.get(k).copied();
    Ok(ManeuverPrediction {
        overshoot_pct: get("overshoot_pct_max"),
        rise_time_s: get("rise_time_s_max"),
        gust_pitch_rms_deg: get("gust_pitch_rms_deg"),
    })
}

impl Design {
    /// The offline HTML report (inline SVG plots).
    pub fn html(&self, weights: &Weights) -> String {
        report::html(self, weights)
    }
}

#[cfg(test)]
mod tests;
