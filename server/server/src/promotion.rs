//! Controller promotion: which controller versions may fly the rig. A version is `draft`
//! when stored, `verified` once a verification suite passed with exactly it, `approved` once
//! an operator approved a verified one, `failed_verification` when a verification suite failed
//! with it (until one passes again) and `retired` for good. A preset ships approved by
//! configuration until a verification suite fails with it. Only a suite named in
//! `[promotion] suites`, judged with exactly the scenarios and baseline its hash pins, moves a
//! state; any other suite run is stored as evidence (docs/verdicts.md). Rig runs are checked at
//! submit and again at the rig's gate.

use crate::App;
use crate::clock::rfc3339;
use crate::error::{ApiError, ApiResult};
use crate::store::{ControllerStateRow, Store, StoreResult};
use crate::verification::Standing;
use axum::http::StatusCode;
use model::controller::Controller;
use serde::{Deserialize, Serialize};

/// The states, in promotion order.
pub const STATES: [&str; 5] = ["draft", "verified", "approved", "failed_verification", "retired"];

/// Who approved a preset that has no stored state.
pub const BY_CONFIGURATION: &str = "configuration (a preset)";

/// A controller version and its promotion state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ControllerVersion {
    /// The controller's name.
    pub name: String,
    /// Its number among the versions stored under that name (0 for a preset).
    pub version: i64,
    /// NAME@VERSION, or the preset's name.
    pub id: String,
    /// Content hash of the dynamics: exactly this version.
    pub hash: String,
    /// `preset` or `stored`.
    pub origin: String,
    /// draft, verified, approved, failed_verification or retired.
    pub state: String,
    /// The suite run that last passed with exactly this version, and its suite's name.
    pub verified_suite_id: Option<i64>,
    pub verified_suite: Option<String>,
    /// The content hash (scenarios and baseline) of the suite that verified it.
    #[serde(default)]
    pub verified_suite_hash: Option<String>,
    pub verified_at: Option<String>,
    /// Who approved it for the rig, and when.
    pub approved_by: Option<String>,
    pub approved_at: Option<String>,
    /// The suite run that last failed with it.
    pub failed_suite_id: Option<i64>,
    pub failed_at: Option<String>,
    pub retired_by: Option<String>,
    pub retired_at: Option<String>,
    /// Whether a rig run may fly it without an override.
    pub rig_ready: bool,
    /// What it still needs before it may fly the rig (absent when it may).
    pub missing: Option<String>,
}

/// Every controller version with its state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ControllerVersionList {
    pub controllers: Vec<ControllerVersion>,
}

/// What a version in `state` still needs to fly the rig, None when it may.
pub fn missing(state: &str, id: &str, failed_suite: Option<i64>) -> Option<String> {
    let verify = format!(
        "a verification suite ([promotion] suites) passed with exactly this version (hssv controller verify {id})"
    );
    let approve = format!("an operator's approval (hssv controller approve {id})");
    match state {
        "approved" => None,
        "draft" => Some(format!("{verify}, then {approve}")),
        "verified" => Some(approve),
        "failed_verification" => Some(format!(
            "a passing suite run again (suite run {} failed with it), then {approve}",
            failed_suite.map_or_else(|| "?".to_string(), |s| s.to_string())
        )),
        _ => Some("nothing: a retired version never flies again; design or upload a new one".into()),
    }
}

fn view(row: Option<&ControllerStateRow>, name: &str, hash: &str, preset: bool) -> ControllerVersion {
    let state = row.map_or("approved", |r| r.state.as_str()).to_string();
    let version = row.map_or(0, |r| r.version);
    let id = if preset { name.to_string() } else { format!("{name}@{version}") };
    let t = |v: Option<i64>| v.map(rfc3339);
    ControllerVersion {
        name: name.to_string(),
        version,
        hash: hash.to_string(),
        origin: if preset { "preset" } else { "stored" }.into(),
        verified_suite_id: row.and_then(|r| r.verified_suite_id),
        verified_suite: row.and_then(|r| r.verified_suite.clone()),
        verified_suite_hash: row.and_then(|r| r.verified_suite_hash.clone()),
        verified_at: t(row.and_then(|r| r.verified_at)),
        approved_by: match row {
            Some(r) => r.approved_by.clone(),
            None => Some(BY_CONFIGURATION.into()),
        },
        approved_at: t(row.and_then(|r| r.approved_at)),
        failed_suite_id: row.and_then(|r| r.failed_suite_id),
        failed_at: t(row.and_then(|r| r.failed_at)),
        retired_by: row.and_then(|r| r.retired_by.clone()),
        retired_at: t(row.and_then(|r| r.retired_at)),
        rig_ready: state == "approved",
        missing: missing(&state, &id, row.and_then(|r| r.failed_suite_id)),
        state,
        id,
    }
}

/// The preset whose dynamics have this hash, if any.
fn preset_of_hash(hash: &str) -> Option<String> {
    Controller::preset_names()
        .find(|n| Controller::preset(n).is_ok_and(|c| c.content_hash() == hash))
        .map(String::from)
}

/// The version of a stored or preset controller with this hash (stored ones get a draft row if missing).
pub async fn version_of_hash(store: &Store, hash: &str) -> StoreResult<Option<ControllerVersion>> {
    if let Some(row) = store.controller_state(hash).await? {
        let preset = preset_of_hash(hash).is_some_and(|p| p == row.name);
        return Ok(Some(view(Some(&row), &row.name.clone(), hash, preset)));
    }
    if let Some(p) = preset_of_hash(hash) {
        return Ok(Some(view(None, &p, hash, true)));
    }
    match store.controller(hash).await? {
        Some(c) if c.hash == hash => {
            let row = store.ensure_controller_state(hash, &c.name, "draft", crate::clock::now_ms()).await?;
            Ok(Some(view(Some(&row), &c.name, hash, false)))
        }
        _ => Ok(None),
    }
}

/// A version by NAME@VERSION, a preset's name, a content hash, or a stored name (its newest version).
pub async fn resolve(store: &Store, id: &str) -> ApiResult<ControllerVersion> {
    let not_found = || {
        ApiError::not_found(format!(
            "no controller version '{id}': give NAME@VERSION, a preset's name, a content hash or a stored name"
        ))
    };
    if let Some((name, v)) = id.rsplit_once('@') {
        let v: i64 = v
            .parse()
            .map_err(|_| ApiError::invalid(format!("'{id}': the version after @ must be a whole number")))?;
        let row = store.controller_state_at(name, v).await?.ok_or_else(not_found)?;
        return Ok(view(Some(&row), name, &row.hash.clone(), false));
    }
    if Controller::preset_names().any(|n| n == id) {
        let hash = Controller::preset(id).map_err(|e| ApiError::internal(e.to_string()))?.content_hash();
        let row = store.controller_state(&hash).await?;
        return Ok(view(row.as_ref(), id, &hash, true));
    }
    let c = store.controller(id).await?.ok_or_else(not_found)?;
    version_of_hash(store, &c.hash).await?.ok_or_else(not_found)
}

/// The preset's state row, created as approved by configuration, so that an event can change it.
async fn ensure_row(store: &Store, v: &ControllerVersion, now: i64) -> StoreResult<()> {
    if v.origin == "preset" && store.controller_state(&v.hash).await?.is_none() {
        store.ensure_controller_state(&v.hash, &v.name, "approved", now).await?;
    }
    Ok(())
}

/// The 422 a rig run gets for a version that may not fly.
pub fn refusal(v: &ControllerVersion) -> ApiError {
    let hint = if v.state == "verified" {
        " An operator may override with controller_override_reason."
    } else {
        " An override flies only a verified version."
    };
    ApiError::new(
        StatusCode::UNPROCESSABLE_ENTITY,
        "controller_not_approved",
        format!(
            "controller {} ({}) is {}: a rig run needs an approved controller; missing: {}.{hint}",
            v.id,
            v.hash,
            v.state,
            v.missing.clone().unwrap_or_default()
        ),
    )
}

/// Why an operator's override may not fly `v` (None when it may): an override stands in
/// for the approval of a verified version only; a retired, draft or failed one never flies.
pub fn override_refusal(v: &ControllerVersion) -> Option<String> {
    if v.rig_ready || v.state == "verified" {
        return None;
    }
    let what = if v.state == "retired" {
        "a retired version never flies on the rig, override or not".to_string()
    } else {
        format!(
            "an override flies only a verified version; missing: {}",
            v.missing.clone().unwrap_or_default()
        )
    };
    Some(format!("controller {} ({}) is {}: {what}", v.id, v.hash, v.state))
}

/// The controller version a resolved plan flies (its preset name or stored file).
pub fn plan_hash(plan: &plan::Plan) -> model::Result<String> {
    Controller::load(&plan.config.controller).map(|c| c.content_hash())
}

/// The rig gate's approval check for a queued run: Ok(None) when approved, Ok(Some(warning))
/// when an operator overrode it, Err(why) when the run must not fly.
pub(crate) async fn rig_gate(
    store: &Store,
    plan: &plan::Plan,
    run_id: i64,
) -> Result<Option<String>, String> {
    let hash = plan_hash(plan).map_err(|e| e.to_string())?;
    let v = version_of_hash(store, &hash)
        .await
        .map_err(|e| e.to_string())?
        .ok_or_else(|| format!("controller {hash} is not a preset or a stored controller"))?;
    if v.rig_ready {
        return Ok(None);
    }
    let refused = override_refusal(&v);
    match store.run_override(run_id).await.map_err(|e| e.to_string())? {
        Some(_) if refused.is_some() => Err(format!("the rig gate refused: {}", refused.unwrap_or_default())),
        Some(o) => Ok(Some(format!(
            "controller {} is {} (missing: {}); flown on {}'s override: {}",
            v.id,
            v.state,
            v.missing.unwrap_or_default(),
            o.operator,
            o.reason
        ))),
        None => Err(format!(
            "the rig gate refused controller {} ({}): it is {}, not approved; missing: {}",
            v.id,
            v.hash,
            v.state,
            v.missing.unwrap_or_default()
        )),
    }
}

/// After a suite run: its standing is stored with it; when it promotes, a pass verifies and a
/// failure or error revokes every controller version it flew (the one it was asked to verify,
/// and those its runs used). A suite that does not promote changes no state.
pub async fn suite_finished(
    app: &App,
    suite_id: i64,
    suite: &str,
    status: &str,
    standing: &Standing,
) -> StoreResult<()> {
    app.store
        .set_suite_standing(
            suite_id,
            standing.content_hash.as_deref(),
            standing.promotes,
            standing.note.as_deref(),
        )
        .await?;
    let (true, Some(suite_hash)) = (standing.promotes, standing.content_hash.as_deref()) else {
        if let Some(note) = &standing.note {
            tracing::info!(suite_id, suite, "{note}");
        }
        return Ok(());
    };
    let now = app.clock.now_ms();
    let mut hashes: Vec<String> = app.store.suite_controller(suite_id).await?.into_iter().collect();
    for run in app.store.suite_run_ids(suite_id).await? {
        if let Some(r) = app.store.run(run).await?
            && let Some(h) = r.controller_hash
            && !hashes.contains(&h)
        {
            hashes.push(h);
        }
    }
    for h in hashes {
        let Some(v) = version_of_hash(&app.store, &h).await? else { continue };
        if status == "passed" {
            // A preset without a row stays approved by configuration.
            app.store.mark_verified(&h, suite_id, suite, suite_hash, now).await?;
        } else {
            ensure_row(&app.store, &v, now).await?;
            if app.store.mark_failed_verification(&h, suite_id, now).await? {
                tracing::warn!(controller = %v.id, suite_id, "a suite failed: the controller's approval is revoked");
            }
        }
    }
    Ok(())
}
