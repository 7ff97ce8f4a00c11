//! The model's error type, the one the crates above wrap in their own: every message names
//! the bad value and why.

use thiserror::Error;

/// What can go wrong in the model's computations and files. Every variant is a user's mistake or an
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
    /// Reading a file failed.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// Shorthand for results of the runner.
pub type Result<T> = std::result::Result<T, Error>;

/// Builds a configuration error from anything printable.
pub fn config_err(msg: impl Into<String>) -> Error {
    Error::Config(msg.into())
}

/// Whose fault a failure is, as the exit codes tell them apart (docs/commands.md): the
/// input's (a file, value, scenario or request that cannot be used) or the environment's (a
/// socket, server, database or rig that cannot be reached or bound).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorClass {
    Input,
    Environment,
}

impl ErrorClass {
    /// A socket's failure (an address in use, a refused, lost or timed-out connection) is the
    /// environment's; any other I/O error (a missing or unreadable file) the input's.
    pub fn of_io(e: &std::io::Error) -> Self {
        use std::io::ErrorKind as K;
        match e.kind() {
            K::AddrInUse
            | K::AddrNotAvailable
            | K::ConnectionRefused
            | K::ConnectionReset
            | K::ConnectionAborted
            | K::NotConnected
            | K::HostUnreachable
            | K::NetworkUnreachable
            | K::NetworkDown
            | K::TimedOut => Self::Environment,
            _ => Self::Input,
        }
    }
}

impl Error {
    /// Whose fault this error is: a socket's I/O failure is the environment's, the rest the input's.
    pub fn class(&self) -> ErrorClass {
        match self {
            Self::Io { source, .. } => ErrorClass::of_io(source),
            _ => ErrorClass::Input,
        }
    }
}
