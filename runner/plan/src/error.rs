//! What a plan cannot hold: each variant names the field or value and what is allowed.

use crate::{Backend, BoundOp, COMPARISON_OPS, OVERRIDE_PREFIXES, Signal};

/// A name or value refused while building or changing a plan.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("unknown backend '{0}' (use one of: {list})", list = Backend::NAMES.join(", "))]
    UnknownBackend(String),
    #[error("unknown comparison '{0}' (use one of {list}, or expect_near)", list = COMPARISON_OPS.join(" "))]
    UnknownComparison(String),
    #[error("unknown signal '{0}' (use one of: {list})", list = Signal::NAMES.join(", "))]
    UnknownSignal(String),
    #[error("unknown operator '{0}' (use one of: {list})", list = BoundOp::NAMES.join(" "))]
    UnknownOperator(String),
    #[error("sweep of '{0}' has no values")]
    EmptySweep(String),
    #[error("'{0}' is swept twice")]
    SweptTwice(String),
    #[error("the sweep has {count} points, more than the limit of {max}")]
    TooManyPoints { count: usize, max: usize },
    #[error("the table of '{0}' has no rows")]
    EmptyTable(String),
    #[error("row {row} of the table of '{name}' has the wrong number of values")]
    RaggedRow { row: usize, name: String },
    #[error("'{0}' names no vehicle field")]
    NoVehicleField(String),
    #[error("unknown override '{name}': names start with {list}", list = prefixes())]
    UnknownOverride { name: String },
    #[error("unknown {group} setting '{name}' (known: {known})")]
    UnknownSetting { group: &'static str, name: String, known: String },
    #[error("{name} must be a number, a bool or a list of numbers, got {got}")]
    OverrideType { name: String, got: &'static str },
    #[error(transparent)]
    Envelope(#[from] crate::EnvelopeError),
    /// A vehicle override the vehicle's own validation refused.
    #[error(transparent)]
    Vehicle(#[from] model::Error),
}

/// A name outside a closed list (a recording policy, a trend, a statistic): the name, and
/// every name the list holds.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} '{name}' (use one of: {list})", list = known.join(", "))]
pub struct UnknownName {
    /// What the list names, e.g. "recording policy".
    pub what: &'static str,
    pub name: String,
    pub known: &'static [&'static str],
}

/// A script's builder reports an unknown name as text at the script's line.
impl From<UnknownName> for String {
    fn from(e: UnknownName) -> String {
        e.to_string()
    }
}

fn prefixes() -> String {
    OVERRIDE_PREFIXES.iter().map(|p| format!("'{p}'")).collect::<Vec<_>>().join(", ")
}

/// A script's builder reports plan errors as text at the script's line.
impl From<PlanError> for String {
    fn from(e: PlanError) -> String {
        e.to_string()
    }
}
