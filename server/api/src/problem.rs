//! Every error response: a stable code to branch on, a message a person can act on, and a
//! script's located errors.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A located script error (1-based line and column when known).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ScriptError {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub column: Option<usize>,
    pub message: String,
}

/// An error response.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Problem {
    /// A stable code to branch on, e.g. `not_found`, `forbidden`, `rate_limited`.
    pub code: String,
    /// What went wrong, for a person.
    pub message: String,
    /// A script's located errors (`invalid_script`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<ScriptError>,
}
