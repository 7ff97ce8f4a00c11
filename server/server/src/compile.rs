//! From a submitted script to plans the queue can run, under the server's rules: the
//! script compiles in the runner's sandbox (imports only from the configured library),
//! the request's backend and overrides apply, vehicles must be presets and controllers
//! presets or uploaded ones (the server never reads a path a client names), and the plan
//! must be within its limits. Errors carry line and column, as `hssv check` prints them.

use crate::error::{ApiError, ApiResult, ScriptError};
use crate::store::Store;
use plan::{Backend, Plan, PlanLimits};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Longest scenario name; names become file names of recordings.
const NAME_MAX: usize = 100;

/// A compiled, checked plan and what the script printed.
#[derive(Clone, Debug)]
pub struct Checked {
    pub plan: Plan,
    pub log: Vec<String>,
    /// The controller as the script named it (the plan may name its stored file instead).
    pub controller: String,
}

/// What a request may change on a compiled plan.
#[derive(Clone, Debug, Default)]
pub struct Adjust {
    /// Backend to run on instead of the script's.
    pub backend: Option<String>,
    /// Dotted-name overrides (`vehicle.*`, `controller.*`, `backend.*`) and `seed`, `tunnel_speed`.
    pub overrides: BTreeMap<String, Value>,
}

/// Checks a scenario name: it names recordings on disk, so letters, digits, `-`, `_`, `.` only.
pub fn check_name(name: &str) -> ApiResult<()> {
    check_named("scenario", name)
}

/// The one rule for stored names (scenarios, controllers): 1 to 100 letters, digits, `-`,
/// `_` or `.`, not starting with `.`; `what` names the kind in the error.
pub fn check_named(what: &str, name: &str) -> ApiResult<()> {
    let ok_chars = name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if name.is_empty() || name.len() > NAME_MAX || !ok_chars || name.starts_with('.') {
        return Err(ApiError::invalid(format!(
            "{what} name '{name}' must be 1 to {NAME_MAX} letters, digits, '-', '_' or '.' (not starting with '.')"
        )));
    }
    Ok(())
}

fn script_error(e: &scenario::Error) -> ScriptError {
    match e {
        scenario::Error::Script { line, column, message } => {
            ScriptError { line: Some(*line), column: Some(*column), message: message.clone() }
        }
        other => ScriptError { line: None, column: None, message: other.to_string() },
    }
}

/// Compiles `source` as scenario `name` within `memory_mb` MiB (blocking: run it off the
/// async workers).
pub fn compile(source: &str, name: &str, lib: Option<&Path>, memory_mb: usize) -> ApiResult<Checked> {
    let limits = scenario::ScriptLimits {
        max_memory_bytes: memory_mb.saturating_mul(1024 * 1024),
        ..Default::default()
    };
    let options = scenario::ScenarioOptions { lib_dir: lib.map(Path::to_path_buf), limits };
    match scenario::compile_str(source, name, &options) {
        Ok(c) => {
            let controller = c.plan.config.controller.clone();
            Ok(Checked { plan: c.plan, log: c.log, controller })
        }
        Err(e) => Err(ApiError::script(format!("the script does not compile: {e}"), vec![script_error(&e)])),
    }
}

/// 422 `invalid_override`: which overrides a plan takes depends on the scenario and its
/// vehicle, which no schema of the request can say.
fn invalid_override(message: String) -> ApiError {
    ApiError::new(axum::http::StatusCode::UNPROCESSABLE_ENTITY, "invalid_override", message)
}

/// Applies a request's backend and overrides to a compiled plan.
pub fn adjust(plan: &mut Plan, adjust: &Adjust) -> ApiResult<()> {
    if let Some(b) = &adjust.backend {
        plan.config.backend = Backend::parse(b).map_err(|e| ApiError::invalid(format!("backend: {e}")))?;
    }
    for (name, value) in &adjust.overrides {
        match name.as_str() {
            "seed" => {
                plan.config.seed = value.as_u64().ok_or_else(|| {
                    invalid_override(format!("seed must be a whole number >= 0, got {value}"))
                })?;
            }
            "tunnel_speed" => {
                let v = value.as_f64().filter(|v| v.is_finite() && *v > 0.0);
                plan.config.tunnel_speed_m_s =
                    Some(v.ok_or_else(|| {
                        invalid_override(format!("tunnel_speed must be > 0 m/s, got {value}"))
                    })?);
            }
            _ => {
                plan::check_override(name, value)
                    .map_err(|e| invalid_override(format!("override {name}: {e}")))?;
                plan.config.overrides.insert(name.clone(), value.clone());
            }
        }
    }
    Ok(())
}

/// Replaces the plan's controller by the stored file of an uploaded one when it names one
/// (by hash or name), and refuses names that are paths on the server.
pub async fn resolve(plan: &mut Plan, store: &Store, data: &Path) -> ApiResult<()> {
    let vehicle = plan.config.vehicle.clone();
    if !model::vehicle::VehicleConfig::preset_names().any(|n| n == vehicle) {
        // A stored vehicle (uploaded or identified), by name or name@version: its stored file.
        match store.vehicle(&vehicle).await? {
            Some(row) => plan.config.vehicle = controller_file(data, &row.file).display().to_string(),
            None => {
                let known: Vec<_> = model::vehicle::VehicleConfig::preset_names().collect();
                return Err(ApiError::invalid(format!(
                    "vehicle '{vehicle}' is neither a preset of this server (known: {}) nor a stored vehicle \
                     (POST /api/v1/vehicles or /api/v1/identify); the server does not read vehicle files",
                    known.join(", ")
                )));
            }
        }
    }
    let controller = plan.config.controller.clone();
    if model::controller::Controller::preset_names().any(|n| n == controller) {
        return Ok(());
    }
    // NAME@VERSION names one stored version by its promotion record.
    let by_version = match controller.rsplit_once('@') {
        Some((name, v)) => match v.parse::<i64>() {
            Ok(v) => store.controller_state_at(name, v).await?.map(|s| s.hash),
            Err(_) => None,
        },
        None => None,
    };
    match store.controller(by_version.as_deref().unwrap_or(&controller)).await? {
        Some(row) => {
            plan.config.controller = controller_file(data, &row.file).display().to_string();
            Ok(())
        }
        None => {
            let known: Vec<_> = model::controller::Controller::preset_names().collect();
            Err(ApiError::invalid(format!(
                "controller '{controller}' is neither a preset (known: {}) nor an uploaded controller's name or hash; \
                 upload it with POST /api/v1/controllers",
                known.join(", ")
            )))
        }
    }
}

/// The absolute path of a stored controller (or vehicle) file.
pub fn controller_file(data: &Path, file: &str) -> PathBuf {
    let p = data.join(file);
    p.canonicalize().unwrap_or(p)
}

/// Checks the plan against the limits (blocking: it loads the vehicle and controller);
/// every violation becomes a located error. The sweep may have as many points as the
/// server's `[limits] sweep_points` allows (a lab's campaigns are large).
pub fn validate(plan: &Plan, sweep_points: usize) -> ApiResult<()> {
    let defaults = PlanLimits::default();
    let limits = PlanLimits { sweep_points_max: sweep_points.max(defaults.sweep_points_max), ..defaults };
    let violations = plan.violations(&limits);
    if violations.is_empty() {
        // Within its limits: each point must also pass what its run checks before flying.
        let errors = campaign::preflight_errors(plan);
        if errors.is_empty() {
            return Ok(());
        }
        let located =
            errors.iter().map(|m| ScriptError { line: None, column: None, message: m.clone() }).collect();
        return Err(ApiError::script(
            format!("plan '{}' cannot run: {}", plan.name, errors.join("; ")),
            located,
        ));
    }
    let errors = script_errors(&violations);
    let lines: Vec<String> = violations.iter().map(ToString::to_string).collect();
    Err(ApiError::script(format!("plan '{}' breaks its limits: {}", plan.name, lines.join("; ")), errors))
}

/// A plan's limit violations as the API's script errors, each at its place in the script.
pub fn script_errors(violations: &[plan::Violation]) -> Vec<ScriptError> {
    violations
        .iter()
        .map(|v| ScriptError {
            line: v.at.as_ref().map(|l| l.line),
            column: v.at.as_ref().map(|l| l.column),
            message: v.message.clone(),
        })
        .collect()
}
