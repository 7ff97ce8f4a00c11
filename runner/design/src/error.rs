//! The design crate's error type: every message names the field, value or assumption at fault.

use thiserror::Error;

/// What can go wrong in a design.
#[derive(Debug, Error)]
pub enum DesignError {
    /// The weights file is malformed, or one of its values is out of range.
    #[error("weights {origin}: {message}")]
    Weights { origin: String, message: String },
    /// Reading a file failed.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The vehicle, its trim, the loop analysis or the maneuver prediction failed.
    #[error(transparent)]
    Model(#[from] model::Error),
    /// The design maneuver's scenario did not compile.
    #[error(transparent)]
    Scenario(#[from] scenario::Error),
    /// The augmented plant violates an assumption of the two-Riccati synthesis.
    #[error("synthesis assumption violated: {assumption}: {detail}")]
    Assumption { assumption: &'static str, detail: String },
    /// No γ up to the search's ceiling admits a stabilising controller.
    #[error("no H-infinity controller with gamma <= {gamma_max:e} exists: {reason}")]
    Infeasible { gamma_max: f64, reason: String },
    /// A numerical step failed (singular matrix, Riccati residual too large…).
    #[error("numerical failure: {0}")]
    Numeric(String),
}

/// One γ at which no stabilising controller exists, and the existence condition that fails.
#[derive(Debug, Error)]
#[error("gamma = {gamma:e} is infeasible: {reason}")]
pub struct InfeasibleAt {
    pub gamma: f64,
    pub reason: String,
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, DesignError>;
