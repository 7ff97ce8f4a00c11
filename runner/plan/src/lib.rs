//! The plan a scenario compiles to (design decision 1 (ARCHITECTURE.md)): pure data — configuration, a
//! timeline of events, expectations and, for a sweep, its points. Angles in radians,
//! times in seconds; metric limits in the metric's own unit. The hard loop executes a
//! plan and never calls script code.

mod config;
mod envelope;
mod error;
mod expect;
mod judge;
mod limits;
mod loc;
mod metrics;
mod overrides;
mod summary;
mod sweep;
mod timeline;

pub use config::{
    Backend, DEFAULT_CONTROLLER, DEFAULT_RECORD_RATE_HZ, DEFAULT_SEED, DEFAULT_VEHICLE,
    RECORD_ALL_MAX_POINTS, RecordPolicy, Requires, RunConfig,
};
pub use envelope::{
    ENVELOPE_LIMITS, Envelope, EnvelopeChange, EnvelopeDefaults, EnvelopeError, EnvelopeLimit,
    EnvelopeSource, RigEnvelope,
};
pub use error::{PlanError, UnknownName};
pub use expect::{
    Assertion, BoundOp, COMPARISON_OPS, Comparison, Expectation, Interval, Limit, Scope, Signal, SignalBound,
    Tolerance, Window, bound_text,
};
pub use judge::{CampaignExpectation, CampaignJudge, CampaignStat, TrendDirection};
pub use limits::{PlanLimits, Violation, violations};
pub use loc::{Loc, at_prefix, deserialize_loc_opt};
pub use metrics::{METRIC_NAMES, MetricInfo, is_predicted, metric_info, metric_name_list};
pub use overrides::{
    BACKEND_KEYS, CONTROLLER_KEYS, OVERRIDE_PREFIXES, Overrides, apply_overrides, check_override, scale_of,
    scaled, strip_prefix,
};
pub use sweep::{
    SWEEP_CONFIG_KEYS, Sweep, SweepAxis, SweepPoint, SweepTable, TableKind, Variant, in_order, is_param_name,
};
pub use timeline::{
    Action, Cursor, Event, Gust, RefState, Segment, SettlingBand, Step, SurfaceName, TIME_EPS_S, Timeline,
};

use model::error::{Result, config_err};
use serde::{Deserialize, Serialize};

/// A compiled scenario: what to run, what happens when, and what must hold.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// The scenario's name (its file stem unless the caller gave one).
    pub name: String,
    /// One line a script may give with `describe(...)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    #[serde(default)]
    pub config: RunConfig,
    pub timeline: Timeline,
    /// Checks of stored metrics.
    #[serde(default)]
    pub expectations: Vec<Expectation>,
    /// Bounds on signals over windows.
    #[serde(default)]
    pub assertions: Vec<Assertion>,
    /// Checks of the whole campaign, judged on its statistics (a sweep only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub campaign: Vec<CampaignExpectation>,
    /// Present on a plan that has not been expanded into its points yet.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<Sweep>,
    /// Present on a concrete plan expanded from a sweep: which point it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub point: Option<SweepPoint>,
    /// The script's parameters (`param(name, default)`) and the values this plan was
    /// built with: the defaults, or a sweep point's.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub params: std::collections::BTreeMap<String, serde_json::Value>,
    /// What compiled but looks like a mistake (a radian value that reads like degrees, a
    /// gust left on, …): shown by `check` and `run`, stored with the plan.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<Violation>,
}

impl Plan {
    /// Total duration of one run, s.
    pub fn duration(&self) -> f64 {
        self.timeline.duration_s
    }

    /// The size of each per-plan collection, by its `[limits]` name: what a server caps.
    pub fn collection_sizes(&self) -> [(&'static str, usize); 6] {
        [
            ("expectations", self.expectations.len()),
            ("assertions", self.assertions.len()),
            ("events", self.timeline.events.len()),
            ("segments", self.timeline.segments.len()),
            ("overrides", self.config.overrides.len()),
            ("sweep_axes", self.sweep.as_ref().map_or(0, |s| s.axes.len())),
        ]
    }

    /// How many runs the plan stands for (1 without a sweep).
    pub fn run_count(&self) -> usize {
        self.sweep.as_ref().map_or(1, |s| s.points.len())
    }

    /// One concrete plan per sweep point, each with its swept values applied (as
    /// overrides, to `seed` / `tunnel_speed`, or as parameters with the point's own
    /// timeline and checks) and recorded in `point`; without a sweep, the plan itself.
    pub fn points(&self) -> Vec<Plan> {
        let Some(sweep) = &self.sweep else { return vec![self.clone()] };
        let base = Plan { sweep: None, ..self.clone() };
        let large = sweep.points.len() > RECORD_ALL_MAX_POINTS;
        sweep
            .points
            .iter()
            .map(|p| {
                let mut plan = Plan { point: Some(p.clone()), ..base.clone() };
                if let Some(v) = p.variant.and_then(|i| sweep.variants.get(i)) {
                    plan.timeline = v.timeline.clone();
                    plan.expectations = v.expectations.clone();
                    plan.assertions = v.assertions.clone();
                    plan.config.overrides.extend(v.overrides.iter().map(|(k, x)| (k.clone(), x.clone())));
                }
                if large && plan.config.record.is_none() {
                    // A large sweep keeps its first point (a reference) and its failures.
                    let first = p.index == 0;
                    plan.config.record = Some(if first { RecordPolicy::All } else { RecordPolicy::Failures });
                }
                for (name, v) in &p.values {
                    match name.as_str() {
                        "seed" => plan.config.seed = v.as_u64().unwrap_or(plan.config.seed),
                        "tunnel_speed" => plan.config.tunnel_speed_m_s = v.as_f64(),
                        n if sweep::is_param_name(n) => {
                            plan.params.insert(name.clone(), v.clone());
                        }
                        _ => {
                            plan.config.overrides.insert(name.clone(), v.clone());
                        }
                    }
                }
                plan
            })
            .collect()
    }

    /// Every violation of the limits (see [`violations`]).
    pub fn violations(&self, limits: &PlanLimits) -> Vec<Violation> {
        violations(self, limits)
    }

    /// Checks the plan against the limits; the error lists every violation, one a line.
    pub fn validate(&self, limits: &PlanLimits) -> Result<()> {
        let v = self.violations(limits);
        if v.is_empty() {
            return Ok(());
        }
        let lines: Vec<String> = v.iter().map(ToString::to_string).collect();
        Err(config_err(format!("plan '{}' breaks its limits:\n  {}", self.name, lines.join("\n  "))))
    }

    /// The plan as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }

    /// A plan from its JSON form.
    pub fn from_json(text: &str) -> Result<Self> {
        serde_json::from_str(text).map_err(|e| config_err(format!("plan JSON: {e}")))
    }
}
