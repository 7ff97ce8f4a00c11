//! The nightly regression suite (local half): every scenario of a folder, and
//! every sweep point, runs on this machine in parallel; each run is judged by its own
//! checks, compared with a stored baseline (metrics with abs/rel tolerances, the θ trace
//! with a signal tolerance and a lead/lag allowance), checked for model agreement with
//! the nonlinear and the linear prediction, and — where the baseline asks — repeated over
//! seeds and parameter perturbations. Reports: text, JUnit XML and a self-contained HTML page.
//!
//! Flow: [`Suite::load`] → [`Baseline::load`] → [`execute`] → ([`Baseline::updated`]) →
//! [`judge`] → [`SuiteReport`] → [`junit::render`], [`html::render`].

mod agreement;
mod baseline;
mod compare;
mod exec;
pub mod html;
mod json_fmt;
mod judge;
pub mod junit;
mod outcome;
mod robust;
mod signal;
mod suite;
mod tolerances;
mod trace;
mod update;
mod validate;

#[cfg(test)]
mod tests;

pub use agreement::{AGREEMENT_METRICS, linear_prediction};
pub use baseline::{
    Baseline, Defaults, Judge, MetricBaseline, PointBaseline, RobustSpec, ScenarioBaseline, StatBaseline,
    Tolerance, TraceBaseline, TraceOverride, TraceSettings,
};
pub use compare::{MetricComparison, compare_metrics};
pub use exec::{Executed, Job, JobKey, Jobs, execute, execute_into, finish, jobs};
pub use judge::judge;
pub use outcome::{CaseKind, CaseReport, Finding, FindingKind, FloorCheck, PlotData, RobustRow, SuiteReport};
pub use robust::{Stat, check_perturb_name, robust_points, stat};
pub use signal::{TraceComparison, compare_trace};
pub use suite::{ContentFiles, Scenario, Suite, baseline_path, content_hash};
pub use tolerances::{Change, Worse, default_tolerance, default_worse, higher_is_worse};
pub use trace::Trace;
