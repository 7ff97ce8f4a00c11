//! Where in a scenario script something was written, for messages that point at it.

use serde::{Deserialize, Serialize};
use std::fmt;

/// A line and column in the scenario (1-based), and the library module when not the script itself.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Loc {
    pub line: usize,
    pub column: usize,
    /// The library module (e.g. `paper`) when the call was made inside one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub module: Option<String>,
}

impl fmt::Display for Loc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.module {
            Some(m) => write!(f, "line {}, column {} of module '{m}'", self.line, self.column),
            None => write!(f, "line {}, column {}", self.line, self.column),
        }
    }
}

impl Loc {
    /// `line:column`, or `module:line:column` inside a library module: the stored form.
    pub fn short(&self) -> String {
        match &self.module {
            Some(m) => format!("{m}:{}:{}", self.line, self.column),
            None => format!("{}:{}", self.line, self.column),
        }
    }
}

/// "line L, column C: " when the place is known, else nothing; a prefix for messages.
pub fn at_prefix(at: &Option<Loc>) -> String {
    at.as_ref().map(|l| format!("{l}: ")).unwrap_or_default()
}
