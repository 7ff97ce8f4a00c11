//! The baseline file (`DIR/baseline.json`): per scenario and sweep point the expected
//! metrics with their tolerances and a decimated θ trace; per scenario the trace
//! tolerance, model-agreement floors and a robustness entry. Written by
//! `hssv regress --update-baseline`; tolerances, floors and robustness are the engineer's
//! and survive an update.
//!
//! ```json
//! { "format": "hssv-regression-baseline", "version": 1,
//!   "defaults": {
//!     "tolerances": { "overshoot_pct_max": {"abs": 3.0, "rel": 0.15}, "*": {"abs": 0.0, "rel": 0.05} },
//!     "trace": {"abs_deg": 0.5, "rel": 0.1, "lag_s": 0.1, "rate_hz": 20.0},
//!     "agreement": {"fit_theta_pct": 80.0, "fit_theta_linear_pct": 80.0} },
//!   "scenarios": {
//!     "steps": {
//!       "trace": {"abs_deg": 0.3},                          // optional, over the defaults
//!       "agreement": {"fit_q_pct": 40.0, "fit_theta_pct": null},   // null drops a default floor
//!       "robust": {"seeds": 8, "perturb": {"vehicle.fin_cl_alpha": "uniform_rel(0.1)"}, "judge": "p95"},
//!       "points": { "0": {
//!         "params": {}, "seed": 1,
//!         "metrics": { "overshoot_pct_max": {"value": 16.4855, "abs": 3.0, "rel": 0.15} },
//!         "robust": { "overshoot_pct_max": {"worst": 25.4, "p50": 18.2, "p95": 24.6, "abs": 3.0, "rel": 0.15} },
//!         "theta": { "rate_hz": 20.0, "theta_deg": [0.0, 0.0012, ...] } } } } } }
//! ```
//!
//! A metric passes when |measured − value| ≤ max(abs, rel·|value|), or when it moved past that
//! the better way (an improvement, reported): `"worse": "higher" | "lower" | "either"` on an
//! entry or a default tolerance says which way fails (by default higher for the stored metrics,
//! lower for fit and margins, either for other names). θ passes when some
//! shift within ±lag_s keeps every baseline sample inside max(abs_deg, rel·|θ|).

pub use super::tolerances::Tolerance;
use super::tolerances::default_tolerances;
use model::error::{Error, Result, config_err};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// The `format` field every baseline file carries.
pub const FORMAT: &str = "hssv-regression-baseline";
/// The version of the format this build reads and writes.
pub const VERSION: u32 = 1;

/// How a θ trace is compared: the band max(abs_deg, rel·|θ_baseline|), a time shift of
/// up to ±lag_s, and the rate the baseline is stored at.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TraceSettings {
    pub abs_deg: f64,
    pub rel: f64,
    pub lag_s: f64,
    pub rate_hz: f64,
}

impl Default for TraceSettings {
    fn default() -> Self {
        Self { abs_deg: 0.5, rel: 0.1, lag_s: 0.1, rate_hz: 20.0 }
    }
}

impl TraceSettings {
    /// These settings with a scenario's overrides applied.
    pub fn with(&self, o: Option<&TraceOverride>) -> Self {
        let Some(o) = o else { return *self };
        Self {
            abs_deg: o.abs_deg.unwrap_or(self.abs_deg),
            rel: o.rel.unwrap_or(self.rel),
            lag_s: o.lag_s.unwrap_or(self.lag_s),
            rate_hz: self.rate_hz,
        }
    }

    pub(super) fn check(&self, at: &str) -> Result<()> {
        let fields = [("abs_deg", self.abs_deg), ("rel", self.rel), ("lag_s", self.lag_s)];
        for (name, v) in fields {
            if !v.is_finite() || v < 0.0 {
                return Err(config_err(format!("{at}.{name} must be a number >= 0, got {v}")));
            }
        }
        if self.lag_s > 10.0 {
            return Err(config_err(format!("{at}.lag_s must be at most 10 s, got {}", self.lag_s)));
        }
        if !(self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(config_err(format!("{at}.rate_hz must be in (0, 1000] Hz, got {}", self.rate_hz)));
        }
        Ok(())
    }
}

/// A scenario's changes to the trace settings (absent fields keep the defaults).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraceOverride {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub abs_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rel: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lag_s: Option<f64>,
}

/// What applies to every scenario unless it says otherwise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Defaults {
    /// Tolerances new metric entries get, by metric name (`"*"`: any other metric).
    #[serde(default = "default_tolerances")]
    pub tolerances: BTreeMap<String, Tolerance>,
    #[serde(default)]
    pub trace: TraceSettings,
    /// Model-agreement floors, fit % by metric (see `AGREEMENT_METRICS`).
    #[serde(default = "default_floors")]
    pub agreement: BTreeMap<String, f64>,
}

fn default_floors() -> BTreeMap<String, f64> {
    BTreeMap::from([("fit_theta_pct".into(), 80.0), ("fit_theta_linear_pct".into(), 80.0)])
}

impl Default for Defaults {
    fn default() -> Self {
        Self {
            tolerances: default_tolerances(),
            trace: TraceSettings::default(),
            agreement: default_floors(),
        }
    }
}

/// One expected metric.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricBaseline {
    pub value: f64,
    #[serde(default)]
    pub abs: f64,
    #[serde(default)]
    pub rel: f64,
    /// Which way is worse (`higher`, `lower`, `either`); absent: the metric's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worse: Option<super::tolerances::Worse>,
}

impl MetricBaseline {
    /// Its tolerance.
    pub fn tolerance(&self) -> Tolerance {
        Tolerance { abs: self.abs, rel: self.rel, worse: self.worse }
    }
}

/// θ − θ0 in degrees, sampled at `rate_hz` from t = 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraceBaseline {
    pub rate_hz: f64,
    pub theta_deg: Vec<f64>,
}

impl TraceBaseline {
    /// Time of sample `i`, s.
    pub fn t(&self, i: usize) -> f64 {
        i as f64 / self.rate_hz
    }
}

/// Robustness statistics of one metric over the robust runs, with the tolerance the judged one gets.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatBaseline {
    pub worst: f64,
    pub p50: f64,
    pub p95: f64,
    #[serde(default)]
    pub abs: f64,
    #[serde(default)]
    pub rel: f64,
}

impl StatBaseline {
    /// The statistic `judge` names.
    pub fn judged(&self, judge: Judge) -> f64 {
        match judge {
            Judge::Worst => self.worst,
            Judge::P95 => self.p95,
            Judge::P50 => self.p50,
        }
    }
}

/// The baseline of one run (one sweep point, or the scenario without a sweep).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointBaseline {
    /// The swept values of the point (empty without a sweep).
    #[serde(default)]
    pub params: BTreeMap<String, Value>,
    pub seed: u64,
    pub metrics: BTreeMap<String, MetricBaseline>,
    /// The robustness statistics of this point, by metric (when the scenario has `robust`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub robust: BTreeMap<String, StatBaseline>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub theta: Option<TraceBaseline>,
}

/// Which statistic over the robust runs is judged.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Judge {
    /// The worst run; every run must pass its checks.
    #[default]
    Worst,
    /// The 95th percentile towards worse; up to 5% of the runs may fail a check.
    P95,
    /// The median; up to half of the runs may fail a check.
    P50,
}

impl Judge {
    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Worst => "worst",
            Self::P95 => "p95",
            Self::P50 => "p50",
        }
    }

    /// How many of `n` runs may fail a check.
    pub fn allowed_failures(self, n: usize) -> usize {
        match self {
            Self::Worst => 0,
            Self::P95 => n / 20,
            Self::P50 => n / 2,
        }
    }
}

/// Repeat a scenario as a Monte Carlo: `seeds` samples drawn exactly as the language's
/// `monte_carlo(seeds, #{ name: distribution, … })` draws them (scenarios/README.md, "Monte
/// Carlo"): each sample with a seed of its own drawn from the point's seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustSpec {
    /// Number of samples (runs).
    pub seeds: usize,
    /// Setting (`vehicle.*`, `backend.*`, `controller.outer_kp`, `tunnel_speed`) → its
    /// distribution as a script writes it: `"uniform_rel(0.1)"`, `"normal_rel(0.05)"`,
    /// `"uniform(4.2, 4.6)"`, `"normal(2.5, 0.1)"`.
    #[serde(default)]
    pub perturb: BTreeMap<String, Perturb>,
    #[serde(default)]
    pub judge: Judge,
}

/// One robust entry's distribution: the language's text, or the older `[-r, r]` relative
/// range, read as `uniform_rel(r)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Perturb {
    Dist(String),
    Range([f64; 2]),
}

impl Perturb {
    /// The distribution, or why there is none.
    pub fn dist(&self) -> std::result::Result<scenario::Dist, scenario::MonteCarloError> {
        match self {
            Self::Dist(text) => scenario::Dist::parse(text),
            Self::Range([lo, hi]) if *hi > 0.0 && (lo + hi).abs() < 1e-12 => {
                scenario::Dist::parse(&format!("uniform_rel({hi})"))
            }
            Self::Range([lo, hi]) => Err(scenario::MonteCarloError(format!(
                "[{lo}, {hi}] is not a symmetric relative range: write a distribution like \"uniform_rel(0.1)\" or \"uniform(lo, hi)\""
            ))),
        }
    }
}

/// Most robust runs one scenario may ask for.
pub const MAX_ROBUST_SEEDS: usize = 1000;

/// Everything the baseline holds about one scenario.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioBaseline {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace: Option<TraceOverride>,
    /// Agreement floors over the defaults' (null removes a default floor).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub agreement: BTreeMap<String, Option<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robust: Option<RobustSpec>,
    /// By sweep index (0 without a sweep).
    #[serde(default)]
    pub points: BTreeMap<usize, PointBaseline>,
}

impl ScenarioBaseline {
    /// The agreement floors that apply: the defaults with this scenario's changes.
    pub fn floors(&self, defaults: &Defaults) -> BTreeMap<String, f64> {
        let mut f = defaults.agreement.clone();
        for (k, v) in &self.agreement {
            match v {
                Some(x) => f.insert(k.clone(), *x),
                None => f.remove(k),
            };
        }
        f
    }
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    pub format: String,
    pub version: u32,
    /// The vehicle every case flew when it was recorded (a preset or NAME@VERSION), when the
    /// suite was flown on one (`hssv regress --vehicle`); absent: each scenario's own. A
    /// baseline never judges a suite flown on another vehicle ([`Baseline::check_vehicle`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle: Option<String>,
    #[serde(default)]
    pub defaults: Defaults,
    #[serde(default)]
    pub scenarios: BTreeMap<String, ScenarioBaseline>,
}

impl Default for Baseline {
    fn default() -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            vehicle: None,
            defaults: Defaults::default(),
            scenarios: BTreeMap::new(),
        }
    }
}

impl Baseline {
    /// Reads and validates a baseline file; every problem names the file and the field.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| Error::Io { path: format!("baseline {}", path.display()), source })?;
        Self::parse(&text).map_err(|e| config_err(format!("baseline {}: {e}", path.display())))
    }

    /// Parses and validates a baseline's text.
    pub fn parse(text: &str) -> Result<Self> {
        let b: Self =
            serde_json::from_str(text).map_err(|e| config_err(format!("not a valid baseline: {e}")))?;
        b.validate()?;
        Ok(b)
    }

    /// Refuses to judge a suite flown on `vehicle` (None: each scenario's own) with a baseline
    /// recorded on another one; `path` names the file in the error.
    pub fn check_vehicle(&self, vehicle: Option<&str>, path: &Path) -> Result<()> {
        if self.vehicle.as_deref() == vehicle {
            return Ok(());
        }
        let name = |v: Option<&str>| {
            v.map_or_else(|| "each scenario's own vehicle".to_string(), |v| format!("vehicle {v}"))
        };
        Err(config_err(format!(
            "baseline {} was recorded on {}, not {}: a baseline never judges another vehicle \
             (record one with --vehicle and --update-baseline)",
            path.display(),
            name(self.vehicle.as_deref()),
            name(vehicle)
        )))
    }

    /// Writes the file: pretty JSON with every list on one line (traces stay compact).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = super::json_fmt::to_string(self)?;
        let tmp = path.with_extension("json.part");
        let io = |source| Error::Io { path: path.display().to_string(), source };
        std::fs::write(&tmp, text + "\n").map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }
}
