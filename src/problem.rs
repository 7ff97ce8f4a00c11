//! `check --json` and `run --json` errors: the API's `Problem` (a stable code, the message,
//! the script's located errors) printed on stdout, so a script reads one JSON document
//! whether the command worked or not; the exit code is the error's as without `--json`.

use crate::exit::CommandError;
use api::problem::{Problem, ScriptError};

/// An error of a command that reads a scenario, with the script's places it names.
#[derive(Debug)]
pub struct Failure {
    pub error: CommandError,
    /// Every located error (line and column when the script's compiler or the plan's
    /// limits know them).
    pub errors: Vec<ScriptError>,
}

impl Failure {
    /// An error of the scenario `file`: the message names the file, the location is kept
    /// (a file that cannot be read is no script error).
    pub fn in_file(file: &std::path::Path, e: impl Into<scenario::Error>) -> Self {
        let e = e.into();
        let errors = if matches!(e, scenario::Error::Model(model::Error::Io { .. })) {
            Vec::new()
        } else {
            vec![located(&e)]
        };
        Self { error: CommandError::Input(format!("{}: {e}", file.display())), errors }
    }

    /// An error of the scenario `file` with no place in it (a plan a run refuses).
    pub fn unplaced(file: &std::path::Path, e: impl std::fmt::Display) -> Self {
        let message = e.to_string();
        let errors = vec![ScriptError { line: None, column: None, message: message.clone() }];
        Self { error: CommandError::Input(format!("{}: {message}", file.display())), errors }
    }

    /// A plan outside its limits: every violation with its place in the script.
    pub fn limits(
        file: &std::path::Path,
        plan: &plan::Plan,
        limits: &plan::PlanLimits,
        e: impl std::fmt::Display,
    ) -> Self {
        let errors = server::compile::script_errors(&plan.violations(limits));
        Self { error: CommandError::Input(format!("{}: {e}", file.display())), errors }
    }

    /// The problem as the API would answer it. A script's errors are `invalid_script`;
    /// other bad input `invalid_request`; a broken environment `unavailable`; a judged
    /// failure `failed`.
    pub fn problem(&self) -> Problem {
        let code = match &self.error {
            CommandError::Input(_) if !self.errors.is_empty() => "invalid_script",
            CommandError::Input(_) => "invalid_request",
            CommandError::Environment(_) => "unavailable",
            CommandError::Failed(_) => "failed",
        };
        Problem { code: code.into(), message: self.error.to_string(), errors: self.errors.clone() }
    }

    /// The problem as one line of JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(&self.problem()).unwrap_or_else(|_| String::from("{}"))
    }
}

impl From<model::Error> for Failure {
    fn from(e: model::Error) -> Self {
        Self { error: e.into(), errors: Vec::new() }
    }
}

/// A script compiler's error keeps its place.
impl From<scenario::Error> for Failure {
    fn from(e: scenario::Error) -> Self {
        let errors = match &e {
            scenario::Error::Script { .. } => vec![located(&e)],
            scenario::Error::Model(_) => Vec::new(),
        };
        Self { error: e.into(), errors }
    }
}

impl From<campaign::Error> for Failure {
    fn from(e: campaign::Error) -> Self {
        Self { error: e.into(), errors: Vec::new() }
    }
}

impl From<CommandError> for Failure {
    fn from(error: CommandError) -> Self {
        Self { error, errors: Vec::new() }
    }
}

/// A scenario's error as a script error: placed when it is the script compiler's.
fn located(e: &scenario::Error) -> ScriptError {
    match e {
        scenario::Error::Script { line, column, message } => {
            ScriptError { line: Some(*line), column: Some(*column), message: message.clone() }
        }
        other => ScriptError { line: None, column: None, message: other.to_string() },
    }
}
