//! The one error type of the runner: every message names the bad value and why.

use thiserror::Error;

/// What can go wrong in the runner. Every variant is a user's mistake or an
/// impossible request, reported with a message an engineer can act on.
#[derive(Debug, Error)]
pub enum Error {
    /// A configuration file or value is missing, unknown, malformed or non-physical.
    #[error("{0}")]
    Config(String),
    /// The requested trim cannot be reached within the surface limits (docs/model.md §4).
    #[error("trim infeasible: {0}")]
    Trim(String),
    /// A numerical step failed (e.g. a singular matrix); names what and where.
    #[error("numerical failure: {0}")]
    Numeric(String),
    /// The flown state stopped being finite (the model diverged): when, and the state then.
    #[error(
        "the state is not finite at t = {t_s:.3} s ({state}): the model diverged; check the vehicle's \
         values and the step"
    )]
    NonFinite { t_s: f64, state: String },
    /// A scenario script is wrong at a known place (1-based line and column).
    #[error("line {line}, column {column}: {message}")]
    Scenario { line: usize, column: usize, message: String },
    /// A recording could not be written or read (other than an I/O error); names the file.
    #[error("recording: {0}")]
    Record(String),
    /// Reading a file failed.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// An error of a crate above this one (a plan's, a suite's), kept whole: its message
    /// and its source chain are the inner error's.
    #[error(transparent)]
    Layer(Box<dyn std::error::Error + Send + Sync + 'static>),
}

/// Shorthand for results of the runner.
pub type Result<T> = std::result::Result<T, Error>;

/// Builds a configuration error from anything printable.
pub fn config_err(msg: impl Into<String>) -> Error {
    Error::Config(msg.into())
}
