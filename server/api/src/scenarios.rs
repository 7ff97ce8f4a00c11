//! Scenarios and their versions; checking a script.

use crate::{Backend, PlanBrief};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use utoipa::{IntoParams, ToSchema};

/// `POST /api/v1/validate` and `POST /api/v1/scenarios`: a script and optional adjustments
/// (`name` is required to store a scenario).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ScriptRequest {
    /// The Rhai script.
    pub source: String,
    #[schema(pattern = "^[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}$")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backend: Option<Backend>,
    /// Overrides by dotted name, plus `seed` and `tunnel_speed`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub overrides: BTreeMap<String, Value>,
}

/// `POST /api/v1/scenarios`: a named script to store.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewScenario {
    pub source: String,
    #[schema(pattern = "^[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}$")]
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backend: Option<Backend>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub overrides: BTreeMap<String, Value>,
}

/// A stored scenario as listed: its newest version.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Scenario {
    #[schema(minimum = 1)]
    pub id: i64,
    pub name: String,
    /// The newest version.
    #[schema(minimum = 1)]
    pub version: i64,
    pub content_hash: String,
    /// How many versions there are.
    pub versions: i64,
    #[schema(format = DateTime)]
    pub created_at: String,
    #[schema(format = DateTime)]
    pub updated_at: String,
    pub url: String,
}

/// One version of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ScenarioVersion {
    #[schema(minimum = 1)]
    pub version: i64,
    pub content_hash: String,
    #[schema(format = DateTime)]
    pub created_at: String,
}

/// A scenario with its versions and the source of one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ScenarioDetails {
    #[serde(flatten)]
    pub scenario: Scenario,
    pub source: String,
    pub source_version: i64,
    pub source_hash: String,
    pub all_versions: Vec<ScenarioVersion>,
    pub runs_url: String,
}

/// `GET /api/v1/scenarios/{id}`: which version's source.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ScenarioQuery {
    #[param(minimum = 1, maximum = 9_007_199_254_740_991_i64)]
    pub version: Option<i64>,
}

/// A stored scenario version (`created`: it is new).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ScenarioStored {
    #[schema(minimum = 1)]
    pub id: i64,
    pub name: String,
    #[schema(minimum = 1)]
    pub version: i64,
    pub content_hash: String,
    pub created: bool,
    pub plan: PlanBrief,
    pub url: String,
}

/// A script that checks: its plan, in brief and in full.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Validated {
    pub valid: bool,
    pub plan: PlanBrief,
    /// The plan's timeline as text.
    pub summary: String,
    pub content_hash: String,
    /// The compiled plan.
    pub plan_json: Value,
}
