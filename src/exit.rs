//! How `hssv` ends: one exit code per kind of outcome, the same for every command (the
//! table in docs/commands.md, summed up by `hssv --help`).

use client::ClientError;
use server::store::StoreError;

/// Exit code of a command that succeeded, or of runs that passed.
pub const PASS: u8 = 0;
/// Exit code of runs (or a suite) that failed or were inconclusive.
pub const FAIL: u8 = 1;
/// Exit code of bad input: arguments, files, a scenario or a request the server refused,
/// and of a run that errored or did not finish.
pub const BAD_INPUT: u8 = 2;
/// Exit code of a broken environment: the server, the database or the rig's sockets
/// unreachable (or failing on their side), a folder that cannot be written.
pub const ENVIRONMENT: u8 = 3;

/// The `--help` text on exit codes.
pub const HELP: &str = "Exit codes: 0 pass (or done), 1 fail or inconclusive, 2 bad input (arguments, \
files, a scenario or request refused; a run that errored), 3 environment (the server, the database or \
the rig's sockets unreachable or failing). The table: docs/commands.md.";

/// Why a command failed, knowing its exit code.
#[derive(Debug, thiserror::Error)]
pub enum CommandError {
    /// What was judged did not pass (exit 1), e.g. a suite a controller was verified with.
    #[error("{0}")]
    Failed(String),
    /// The user's input cannot be used (exit 2).
    #[error("{0}")]
    Input(String),
    /// Something the command needs is unreachable or failing (exit 3).
    #[error("{0}")]
    Environment(String),
}

impl CommandError {
    /// The process's exit code for this failure.
    pub fn code(&self) -> u8 {
        match self {
            Self::Failed(_) => FAIL,
            Self::Input(_) => BAD_INPUT,
            Self::Environment(_) => ENVIRONMENT,
        }
    }

    /// A server's answer with a problem: its own failure (5xx) is the environment's, a
    /// refusal (4xx) the input's.
    pub fn answer(status: u16, message: String) -> Self {
        if status >= 500 { Self::Environment(message) } else { Self::Input(message) }
    }
}

impl From<String> for CommandError {
    fn from(e: String) -> Self {
        Self::Input(e)
    }
}

impl From<server::config::ConfigError> for CommandError {
    fn from(e: server::config::ConfigError) -> Self {
        Self::Input(e.to_string())
    }
}

impl CommandError {
    /// The runner's error by its class: a socket that cannot be bound or reached (an address
    /// in use, a refused, lost or silent connection) is the environment's, the rest the input's.
    pub fn of_class(class: model::error::ErrorClass, message: String) -> Self {
        match class {
            model::error::ErrorClass::Input => Self::Input(message),
            model::error::ErrorClass::Environment => Self::Environment(message),
        }
    }
}

impl From<model::Error> for CommandError {
    fn from(e: model::Error) -> Self {
        Self::of_class(e.class(), e.to_string())
    }
}

impl From<scenario::Error> for CommandError {
    fn from(e: scenario::Error) -> Self {
        match e {
            scenario::Error::Model(m) => m.into(),
            scenario::Error::Script { .. } => Self::Input(e.to_string()),
        }
    }
}

impl From<campaign::Error> for CommandError {
    fn from(e: campaign::Error) -> Self {
        Self::of_class(e.class(), e.to_string())
    }
}

impl From<identify::Error> for CommandError {
    fn from(e: identify::Error) -> Self {
        match e {
            identify::Error::Model(m) => m.into(),
            identify::Error::Record(record::Error::Model(m)) => m.into(),
            _ => Self::Input(e.to_string()),
        }
    }
}

/// A bad URL or token is the input's; no connection or a broken answer the environment's.
impl From<ClientError> for CommandError {
    fn from(e: ClientError) -> Self {
        match e {
            ClientError::BadUrl { .. } | ClientError::Token(_) | ClientError::Body { .. } => {
                Self::Input(e.to_string())
            }
            ClientError::Refused { status, .. } => Self::answer(status, e.to_string()),
            _ => Self::Environment(e.to_string()),
        }
    }
}

/// A bad URL or a database newer than this binary is the input's; an unreachable or
/// failing database the environment's.
impl From<StoreError> for CommandError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::BadUrl { .. } | StoreError::SchemaTooNew { .. } => Self::Input(e.to_string()),
            _ => Self::Environment(e.to_string()),
        }
    }
}

/// A server that could not start: its configuration is the input's; its folder, database
/// or address the environment's.
impl From<server::ServeError> for CommandError {
    fn from(e: server::ServeError) -> Self {
        match e {
            server::ServeError::Config(_) => Self::Input(e.to_string()),
            server::ServeError::Store(s) => s.into(),
            _ => Self::Environment(e.to_string()),
        }
    }
}

/// A suite on a server: its files are the input's, the server's failures the environment's.
impl From<server::suite::SuiteError> for CommandError {
    fn from(e: server::suite::SuiteError) -> Self {
        use server::suite::SuiteError as S;
        match e {
            S::Client(c) => c.into(),
            S::Store(s) => s.into(),
            S::Load(_) | S::Source { .. } | S::Plan { .. } | S::Refused { .. } => Self::Input(e.to_string()),
            S::Io { .. } | S::Task { .. } | S::Gone(_) => Self::Environment(e.to_string()),
        }
    }
}
