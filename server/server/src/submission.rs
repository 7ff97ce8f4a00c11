//! Submissions: a script (stored or inline) becomes checked plans, a stored scenario
//! version, a campaign for a sweep, and one queued run per point. Compilation and plan
//! validation are CPU work and run on blocking threads.

use crate::App;
use crate::auth::Caller;
use crate::clock::now_ms;
use crate::compile::{self, Adjust, Checked};
use crate::error::{ApiError, ApiResult};
use crate::store::{NewCampaign, NewRun, Submission, VersionRow};
use api::{InlineRunRequest, PlanBrief, RunRequest, StoredRunRequest, Submitted};
use axum::http::StatusCode;
use serde_json::Value;

pub use api::PRIORITY_MAX;

/// A `POST /api/v1/runs` body as its typed request: exactly one of `scenario_id` and
/// `source` picks the variant, whose fields are then checked by name (400 for neither or
/// both, 422 for a field of the wrong shape or one the variant does not take).
pub fn run_request(v: Value) -> ApiResult<RunRequest> {
    let Some(o) = v.as_object() else {
        return Err(ApiError::invalid(format!("the body must be a JSON object, got {v}")));
    };
    let shape = |e: serde_json::Error| {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_request", format!("request body: {e}"))
    };
    match (o.contains_key("scenario_id"), o.contains_key("source")) {
        (true, true) => Err(ApiError::invalid("give either scenario_id or source, not both")),
        (false, false) => Err(ApiError::invalid("give scenario_id (a stored scenario) or source (inline)")),
        (true, false) => serde_json::from_value(v).map(RunRequest::Stored).map_err(shape),
        (false, true) => serde_json::from_value(v).map(RunRequest::Inline).map_err(shape),
    }
}

/// Compiles, adjusts, resolves and validates a script the way a run would be.
pub async fn check(app: &App, source: String, name: String, adjust: Adjust) -> ApiResult<Checked> {
    let limits = &app.config.limits;
    if source.len() > limits.script_bytes {
        return Err(ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "script_too_large",
            format!(
                "the script is {} bytes; the most is {} (limits.script_bytes)",
                source.len(),
                limits.script_bytes
            ),
        ));
    }
    compile::check_name(&name)?;
    let (lib, memory_mb) = (app.config.scenario_lib.clone(), limits.compile_memory_mb);
    let turn = compile_turn(app).await?;
    let mut checked = tokio::task::spawn_blocking(move || {
        let _turn = turn;
        let mut c = compile::compile(&source, &name, lib.as_deref(), memory_mb)?;
        compile::adjust(&mut c.plan, &adjust)?;
        c.controller = c.plan.config.controller.clone();
        Ok::<_, ApiError>(c)
    })
    .await
    .map_err(|e| ApiError::internal(format!("the compiler thread failed: {e}")))??;
    check_size(&checked.plan, limits)?;
    compile::resolve(&mut checked.plan, &app.store, &app.config.data).await?;
    let sweep_points = limits.sweep_points;
    tokio::task::spawn_blocking(move || compile::validate(&checked.plan, sweep_points).map(|()| checked))
        .await
        .map_err(|e| ApiError::internal(format!("the validation thread failed: {e}")))?
}

/// 422 `sweep_too_large` past `limits.sweep_points` runs, and `plan_too_large` when a
/// per-plan collection is beyond its `[limits]` cap, naming both.
fn check_size(plan: &plan::Plan, limits: &crate::config::Limits) -> ApiResult<()> {
    let points = plan.run_count();
    if points > limits.sweep_points {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "sweep_too_large",
            format!(
                "the plan makes {points} runs; the most one submission may make is {} (limits.sweep_points)",
                limits.sweep_points
            ),
        ));
    }
    for (name, n) in plan.collection_sizes() {
        if let Some(cap) = limits.plan_cap(name)
            && n > cap
        {
            return Err(ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "plan_too_large",
                format!("the plan has {n} {name}; the most one plan may have is {cap} (limits.{name})"),
            ));
        }
    }
    Ok(())
}

/// Checks a compiled plan the way [`check`] checks a script's: adjusted, resolved against
/// the server's presets and uploads (no paths), and within the limits.
pub async fn check_plan(
    app: &App,
    plan: Value,
    source: String,
    name: String,
    adjust: Adjust,
) -> ApiResult<Checked> {
    compile::check_name(&name)?;
    let invalid = |m: String| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_plan", m);
    let mut plan: plan::Plan =
        serde_json::from_value(plan).map_err(|e| invalid(format!("plan: not a compiled plan: {e}")))?;
    // The stored source is the run's provenance: the plan must be one of its runs.
    let limits = &app.config.limits;
    if source.len() > limits.script_bytes {
        return Err(invalid(format!(
            "the source is {} bytes; the most is {} (limits.script_bytes)",
            source.len(),
            limits.script_bytes
        )));
    }
    let (lib, memory_mb) = (app.config.scenario_lib.clone(), limits.compile_memory_mb);
    let turn = compile_turn(app).await?;
    let (sent, compiled_name) = (plan.clone(), name.clone());
    tokio::task::spawn_blocking(move || {
        let _turn = turn;
        let compiled = compile::compile(&source, &compiled_name, lib.as_deref(), memory_mb).map_err(|e| {
            invalid(format!("plan: its source does not compile here, so it cannot be checked: {}", e.message))
        })?;
        derived_from(&sent, &compiled.plan)
            .map_err(|why| invalid(format!("plan: not a run of its source: {why}")))
    })
    .await
    .map_err(|e| ApiError::internal(format!("the compiler thread failed: {e}")))??;
    compile::adjust(&mut plan, &adjust)?;
    check_size(&plan, &app.config.limits)?;
    let controller = plan.config.controller.clone();
    compile::resolve(&mut plan, &app.store, &app.config.data).await?;
    let checked = Checked { plan, log: Vec::new(), controller };
    let sweep_points = app.config.limits.sweep_points;
    tokio::task::spawn_blocking(move || compile::validate(&checked.plan, sweep_points).map(|()| checked))
        .await
        .map_err(|e| ApiError::internal(format!("the validation thread failed: {e}")))?
}

/// Whether `sent` is one run of `compiled` (its source compiled here): equal to one of its
/// points in everything but what a suite may choose per case (the vehicle and controller it
/// flies, the recording policy, the seed and tunnel speed, and overrides a robust run
/// perturbs, `regress::check_perturb_name`). Err names what differs.
fn derived_from(sent: &plan::Plan, compiled: &plan::Plan) -> Result<(), String> {
    if sent.sweep.is_some() {
        return Err("it is a sweep; a suite sends one run of it at a time".into());
    }
    let points = compiled.points();
    let mut closest = None;
    for q in &points {
        let mut s = sent.clone();
        s.name.clone_from(&q.name);
        s.point.clone_from(&q.point);
        s.warnings.clone_from(&q.warnings);
        let (c, qc) = (&mut s.config, &q.config);
        c.vehicle.clone_from(&qc.vehicle);
        c.controller.clone_from(&qc.controller);
        c.record = qc.record;
        c.seed = qc.seed;
        c.tunnel_speed_m_s = qc.tunnel_speed_m_s;
        let extra = sent.config.overrides.iter().find(|(k, v)| match qc.overrides.get(k.as_str()) {
            Some(own) => own != *v,
            None => regress::check_perturb_name(k).is_err(),
        });
        if let Some((k, v)) = extra {
            closest.get_or_insert_with(|| format!("its override {k} = {v} is not the source's"));
            continue;
        }
        c.overrides.clone_from(&qc.overrides);
        if &s == q {
            return Ok(());
        }
        closest.get_or_insert_with(|| {
            let differs = [
                ("timeline", s.timeline != q.timeline),
                ("expectations", s.expectations != q.expectations),
                ("assertions", s.assertions != q.assertions),
                ("campaign checks", s.campaign != q.campaign),
                ("parameters", s.params != q.params),
                ("configuration", s.config != q.config),
                ("description", s.description != q.description),
            ];
            let names: Vec<&str> = differs.iter().filter(|(_, d)| *d).map(|(n, _)| *n).collect();
            format!("its {} differ from every run of the source's", names.join(", "))
        });
    }
    Err(closest.unwrap_or_else(|| "the source makes no run".into()))
}

/// The approval check of a rig run at submit: Ok(None) when its controller is approved,
/// Ok(Some(version, reason)) when an operator overrides, else the 422 naming the state.
async fn rig_admission(
    app: &App,
    plan: &plan::Plan,
    reason: Option<&str>,
) -> ApiResult<Option<(crate::promotion::ControllerVersion, String)>> {
    let plan = plan.clone();
    let hash = tokio::task::spawn_blocking(move || crate::promotion::plan_hash(&plan))
        .await
        .map_err(|e| ApiError::internal(format!("the controller check failed unexpectedly: {e}")))?
        .map_err(|e| ApiError::invalid(e.to_string()))?;
    let v = crate::promotion::version_of_hash(&app.store, &hash).await?.ok_or_else(|| {
        ApiError::invalid(format!("controller {hash} is not a preset or a stored controller"))
    })?;
    if v.rig_ready {
        return Ok(None);
    }
    match reason.map(str::trim) {
        Some(r) if !r.is_empty() => match crate::promotion::override_refusal(&v) {
            None => Ok(Some((v, r.to_string()))),
            Some(why) => Err(ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "controller_not_approved", why)),
        },
        Some(_) => Err(ApiError::invalid("controller_override_reason must not be empty")),
        None => Err(crate::promotion::refusal(&v)),
    }
}

/// While a session is open with a non-empty `controllers` list, a run flies only a controller
/// on it; otherwise the 422 `controller_not_in_session` names the controller, the session and
/// its list (docs/operations.md, "Tunnel sessions").
async fn session_admission(app: &App, controller: &str) -> ApiResult<()> {
    let Some(session) = app.store.open_session().await? else { return Ok(()) };
    let allowed: Vec<String> = serde_json::from_str(&session.controllers_json).map_err(|e| {
        ApiError::internal(format!("session {}'s stored controllers list is not JSON: {e}", session.id))
    })?;
    if allowed.is_empty() || session_allows(&allowed, controller) {
        return Ok(());
    }
    Err(ApiError::new(
        StatusCode::UNPROCESSABLE_ENTITY,
        "controller_not_in_session",
        format!(
            "controller '{controller}' is not among the controllers session {} at {} allows ({}); \
             fly one of those, or close the session",
            session.id,
            session.tunnel,
            allowed.join(", ")
        ),
    ))
}

/// Whether a session's `allowed` list admits `controller` as the run names it: the same
/// reference, or a list entry without a version (`NAME`) admitting every `NAME@N`.
fn session_allows(allowed: &[String], controller: &str) -> bool {
    let name = controller.split_once('@').map_or(controller, |(n, _)| n);
    allowed.iter().any(|a| a == controller || (!a.contains('@') && a == name))
}

/// A short description of a checked plan for responses.
pub fn plan_brief(c: &Checked) -> PlanBrief {
    PlanBrief {
        name: c.plan.name.clone(),
        description: c.plan.description.clone(),
        run_count: c.plan.run_count() as i64,
        duration_s: c.plan.duration(),
        backend: api::Backend::parse(c.plan.config.backend.name()).unwrap_or(api::Backend::Sim),
        vehicle: c.plan.config.vehicle.clone(),
        controller: c.controller.clone(),
        log: c.log.clone(),
    }
}

/// Stores the script as a scenario version, returning the version and whether it is new.
pub async fn store_version(app: &App, name: &str, source: &str) -> ApiResult<(VersionRow, bool)> {
    let hash = model::hash::source_hash(source);
    Ok(app.store.add_scenario_version(name, source, &hash, now_ms()).await?)
}

/// Runs a submission for the server itself (no per-token limits; see [`submit_as`]).
pub async fn submit(app: &App, req: RunRequest) -> ApiResult<Submitted> {
    submit_as(app, req, &Caller::local()).await
}

/// Runs a submission: checks it, stores the scenario version, the campaign and the runs
/// (owned by the caller), and queues them. A rig run needs an operator; a token may hold
/// `limits.queued_runs_per_token` queued runs. Returns the response body.
pub async fn submit_as(app: &App, req: RunRequest, caller: &Caller) -> ApiResult<Submitted> {
    if app.queue.is_shutting_down() {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "shutting_down",
            "the server is stopping and takes no new runs; submit again after it restarts",
        ));
    }
    let (backend, overrides, priority, realtime, override_reason, record) = match &req {
        RunRequest::Stored(r) => (
            r.backend,
            r.overrides.clone(),
            r.priority,
            r.realtime,
            r.controller_override_reason.clone(),
            r.record.clone(),
        ),
        RunRequest::Inline(r) => (
            r.backend,
            r.overrides.clone(),
            r.priority,
            r.realtime,
            r.controller_override_reason.clone(),
            r.record.clone(),
        ),
    };
    if !(-PRIORITY_MAX..=PRIORITY_MAX).contains(&priority) {
        return Err(ApiError::invalid(format!("priority must be within ±{PRIORITY_MAX}, got {priority}")));
    }
    let (source, name, stored, plan) = match req {
        RunRequest::Stored(StoredRunRequest { scenario_id: id, version, .. }) => {
            if !(1..=api::ID_MAX).contains(&id) || version.is_some_and(|v| !(1..=api::ID_MAX).contains(&v)) {
                return Err(ApiError::invalid("scenario_id and version must be positive integers"));
            }
            let v = app.store.scenario_version(id, version).await?.ok_or_else(|| match version {
                Some(n) => ApiError::not_found(format!("scenario {id} has no version {n}")),
                None => ApiError::not_found(format!("scenario {id} does not exist")),
            })?;
            (v.source.clone(), v.name.clone(), Some(v), None)
        }
        RunRequest::Inline(InlineRunRequest { source, name, plan, .. }) => {
            (source, name.unwrap_or_else(|| "inline".into()), None, plan)
        }
    };
    let record = record
        .as_deref()
        .map(plan::RecordPolicy::parse)
        .transpose()
        .map_err(|e| ApiError::invalid(format!("record: {e}")))?;
    let adjust = Adjust { backend: backend.map(|b| b.as_str().to_string()), overrides: overrides.clone() };
    let mut checked = match plan {
        Some(plan) => check_plan(app, plan, source.clone(), name.clone(), adjust).await?,
        None => check(app, source.clone(), name.clone(), adjust).await?,
    };
    if record.is_some() {
        checked.plan.config.record = record;
    }
    // Who may queue this, before anything is stored.
    let plan = &checked.plan;
    let mut overridden = None;
    if plan.config.backend.name() == "rig" {
        caller.require(crate::auth::RIG_RUN_ROLE, "a run on the rig")?;
        overridden = rig_admission(app, plan, override_reason.as_deref()).await?;
    } else if override_reason.is_some() {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
            "controller_override_reason goes with a rig run only",
        ));
    }
    session_admission(app, &checked.controller).await?;
    if caller.auth {
        let limit = app.config.limits.queued_runs_per_token;
        let queued = app.store.queued_by(&caller.name).await?.max(0) as usize;
        if queued + plan.run_count() > limit {
            return Err(ApiError::new(
                StatusCode::TOO_MANY_REQUESTS,
                "queue_limit",
                format!(
                    "token '{}' has {queued} runs queued; {} more would pass the {limit} allowed \
                     (limits.queued_runs_per_token): wait for some to start",
                    caller.name,
                    plan.run_count()
                ),
            ));
        }
    }
    let version = match stored {
        Some(v) => v,
        None => store_version(app, &name, &source).await?.0,
    };
    let campaign = plan.sweep.as_ref().map(|s| NewCampaign {
        name: plan.name.clone(),
        axes_json: serde_json::to_string(&s.axes).unwrap_or_else(|_| "[]".into()),
    });
    let overrides_json = serde_json::to_string(&overrides).unwrap_or_else(|_| "{}".into());
    let points = plan.points();
    let runs: Vec<NewRun> = points
        .iter()
        .map(|p| NewRun {
            sweep_index: p.point.as_ref().map(|x| x.index as i64),
            params_json: p.point.as_ref().map_or_else(
                || "{}".into(),
                |x| serde_json::to_string(&x.values).unwrap_or_else(|_| "{}".into()),
            ),
            overrides_json: overrides_json.clone(),
            plan_json: serde_json::to_string(p).unwrap_or_default(),
            backend: p.config.backend.name().into(),
            priority,
            realtime,
            vehicle: p.config.vehicle.clone(),
            controller: checked.controller.clone(),
        })
        .collect();
    let owner = Some(caller.name.clone());
    let sub = Submission { scenario_version_id: version.id, campaign, runs, now: now_ms(), owner };
    let done = app.queue.submit(&sub).await?;
    if let Some((v, reason)) = overridden {
        for id in &done.run_ids {
            let o = crate::store::RunOverrideRow {
                run_id: *id,
                controller_hash: v.hash.clone(),
                controller_state: v.state.clone(),
                operator: caller.name.clone(),
                reason: reason.clone(),
                created_at: now_ms(),
            };
            app.store.put_run_override(&o).await?;
        }
    }
    let runs = done
        .run_ids
        .iter()
        .zip(&points)
        .map(|(id, p)| api::QueuedRunRef {
            id: *id,
            index: p.point.as_ref().map(|x| x.index as i64),
            params: p.point.as_ref().map(|x| x.values.clone().into_iter().collect()).unwrap_or_default(),
            status: api::RunStatus::Queued,
            url: format!("/api/v1/runs/{id}"),
        })
        .collect();
    Ok(Submitted {
        scenario: api::ScenarioVersionRef {
            id: version.scenario_id,
            name: version.name.clone(),
            version: version.version,
            content_hash: Some(version.content_hash.clone()),
        },
        campaign: done.campaign_id.map(|id| api::CampaignRef { id, url: format!("/api/v1/campaigns/{id}") }),
        plan: plan_brief(&checked),
        runs,
    })
}

/// A turn among `limits.compiles`, to be held by the compiling thread (a request that goes
/// away does not stop it): a script may run to the sandbox's time and memory limits.
async fn compile_turn(app: &App) -> Result<tokio::sync::OwnedSemaphorePermit, ApiError> {
    app.compiles
        .clone()
        .acquire_owned()
        .await
        .map_err(|e| ApiError::internal(format!("the compilers are closed: {e}")))
}

#[cfg(test)]
mod tests {
    use super::session_allows;

    #[test]
    fn a_session_list_admits_the_same_reference_or_any_version_of_a_bare_name() {
        let allowed = ["reference".to_string(), "stiffer".to_string(), "hinf@2".to_string()];
        for ok in ["reference", "stiffer", "stiffer@3", "hinf@2"] {
            assert!(session_allows(&allowed, ok), "{ok}");
        }
        for refused in ["hinf", "hinf@1", "hinf@20", "stiff", "reference2", "other@1"] {
            assert!(!session_allows(&allowed, refused), "{refused}");
        }
    }
}
