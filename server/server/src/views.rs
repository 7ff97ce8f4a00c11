//! Stored rows as the API's types (`server/api`): the one place a row becomes an answer,
//! for the HTTP handlers and for the server's own readers (the suite).

use crate::clock::rfc3339;
use crate::store::{
    ArtifactRow, CampaignRow, CheckRow, ControllerRow, EventRow, RunRow, ScenarioRow, SuiteRow, TokenRow,
    VehicleRow,
};
use crate::store::{Store, StoreResult};
use api::{Backend, Origin, Role, RunStatus, SuiteStatus, SuiteTrigger, Verdict};
use serde_json::Value;

/// A stored JSON text as a value (`null` when it does not parse).
pub(crate) fn json_text(s: &str) -> Value {
    serde_json::from_str(s).unwrap_or(Value::Null)
}

/// A run as listed.
pub(crate) fn run(r: &RunRow) -> api::RunSummary {
    let status = r.status();
    api::RunSummary {
        id: r.id,
        scenario: api::ScenarioVersionRef {
            id: r.scenario_id,
            name: r.scenario_name.clone(),
            version: r.scenario_version,
            content_hash: None,
        },
        campaign_id: r.campaign_id,
        sweep_index: r.sweep_index,
        params: json_text(&r.params_json),
        overrides: json_text(&r.overrides_json),
        backend: Backend::parse(&r.backend).unwrap_or(Backend::Sim),
        priority: r.priority,
        realtime: r.realtime,
        status,
        verdict: r.verdict,
        error: r.error.clone(),
        error_class: r.error_class,
        abort_reason: if status == RunStatus::Aborted { r.error.clone() } else { None },
        cancelled_by: r.cancelled_by.clone(),
        cancel_reason: r.cancel_reason.clone(),
        vehicle: r.vehicle.clone(),
        controller: r.controller.clone(),
        controller_hash: r.controller_hash.clone(),
        seed: r.seed,
        submitted_at: rfc3339(r.submitted_at),
        started_at: r.started_at.map(rfc3339),
        finished_at: r.finished_at.map(rfc3339),
        owner: r.owner.clone(),
        url: format!("/api/v1/runs/{}", r.id),
    }
}

pub(crate) fn check(c: &CheckRow) -> api::RunCheck {
    c.clone()
}

pub(crate) fn event(e: &EventRow) -> api::RunEvent {
    api::RunEvent {
        at: rfc3339(e.at),
        t_s: e.t_s,
        kind: e.kind.clone(),
        level: e.level.clone(),
        message: e.message.clone(),
    }
}

pub(crate) fn artifact(id: i64, a: &ArtifactRow) -> api::RunArtifact {
    let file = std::path::Path::new(&a.path).file_name().map(|f| f.to_string_lossy().into_owned());
    api::RunArtifact {
        kind: a.kind.clone(),
        file,
        bytes: a.bytes,
        complete: a.complete,
        url: format!("/api/v1/runs/{id}/mcap"),
        csv_url: format!("/api/v1/runs/{id}/csv"),
    }
}

pub(crate) fn scenario(s: &ScenarioRow) -> api::Scenario {
    api::Scenario {
        id: s.id,
        name: s.name.clone(),
        version: s.latest_version,
        content_hash: s.latest_hash.clone(),
        versions: s.versions,
        created_at: rfc3339(s.created_at),
        updated_at: rfc3339(s.updated_at),
        url: format!("/api/v1/scenarios/{}", s.id),
    }
}

/// The worst verdict first: a campaign's verdict once all its runs have ended.
const WORST_FIRST: [Verdict; 6] =
    [Verdict::Error, Verdict::Aborted, Verdict::Fail, Verdict::Inconclusive, Verdict::Pass, Verdict::NotSet];

pub(crate) fn campaign(c: &CampaignRow) -> api::Campaign {
    let done: i64 = c.by_status.iter().filter(|(s, _)| RunStatus::is_final_text(s)).map(|(_, n)| n).sum();
    let worst = WORST_FIRST.into_iter().find(|v| c.by_verdict.contains_key(v.as_str()));
    api::Campaign {
        id: c.id,
        name: c.name.clone(),
        scenario: api::CampaignScenario { id: c.scenario_id, version: c.scenario_version },
        axes: json_text(&c.axes_json),
        run_count: c.run_count,
        finished: done,
        by_status: c.by_status.clone(),
        by_verdict: c.by_verdict.clone(),
        verdict: if done == c.run_count { campaign_verdict(c, worst) } else { None },
        judged: c.stats_json.is_some(),
        created_at: rfc3339(c.created_at),
        runs_url: format!("/api/v1/runs?campaign={}", c.id),
    }
}

/// A finished campaign's verdict: the worst run's, unless the script's campaign checks were
/// judged on its stored statistics; then they decide, and a run that could not complete
/// (aborted, error) still counts (`campaign::plan_verdict`).
fn campaign_verdict(c: &CampaignRow, worst: Option<Verdict>) -> Option<Verdict> {
    let judged = c
        .stats_json
        .as_deref()
        .and_then(|t| serde_json::from_str::<campaign::stats::CampaignStats>(t).ok())
        .filter(|s| !s.judged.is_empty())
        .and_then(|s| s.verdict)
        .and_then(|v| Verdict::parse(&v));
    match judged {
        Some(j) => Some(worst.filter(|w| *w >= Verdict::Aborted).map_or(j, |w| w.max(j))),
        None => worst,
    }
}

pub fn token(t: &TokenRow) -> api::TokenInfo {
    api::TokenInfo {
        id: t.id,
        name: t.name.clone(),
        role: Role::parse(&t.role).unwrap_or(Role::Viewer),
        created_at: rfc3339(t.created_at),
        revoked_at: t.revoked_at.map(rfc3339),
        last_used_at: t.last_used_at.map(rfc3339),
    }
}

pub(crate) fn stored_vehicle(r: &VehicleRow) -> api::VehicleItem {
    api::VehicleItem {
        name: r.name.clone(),
        origin: Origin::parse(&r.origin).unwrap_or(Origin::Uploaded),
        speed_m_s: None,
        version: Some(r.version),
        reference: Some(format!("{}@{}", r.name, r.version)),
        hash: Some(r.hash.clone()),
        created_at: Some(rfc3339(r.created_at)),
        url: format!("/api/v1/vehicles/{}@{}", r.name, r.version),
    }
}

pub(crate) fn uploaded_controller(r: &ControllerRow) -> api::ControllerItem {
    api::ControllerItem {
        name: r.name.clone(),
        display_name: r.name.clone(),
        hash: r.hash.clone(),
        description: r.description.clone(),
        origin: Origin::Uploaded,
        created_at: Some(rfc3339(r.created_at)),
        url: format!("/api/v1/controllers/{}", r.hash),
    }
}

pub(crate) fn suite_failure(f: &crate::store::SuiteFailure) -> api::SuiteFailure {
    api::SuiteFailure {
        scenario: f.scenario.clone(),
        kind: f.kind.clone(),
        metric: f.metric.clone(),
        measured: f.measured,
        baseline: f.baseline,
        bound: f.bound.clone(),
        message: f.message.clone(),
    }
}

pub fn suite_case(c: &crate::store::SuiteCase) -> api::SuiteCase {
    api::SuiteCase {
        name: c.name.clone(),
        scenario: c.scenario.clone(),
        kind: c.kind.clone(),
        verdict: Verdict::parse(&c.verdict).unwrap_or(Verdict::Error),
        time_s: c.time_s,
        metrics: c.metrics.clone(),
        run_ids: c.run_ids.iter().copied().map(api::RunId).collect(),
        failures: c.failures.iter().map(suite_failure).collect(),
    }
}

/// An API case as the store keeps it.
pub fn stored_case(c: &api::SuiteCase) -> crate::store::SuiteCase {
    crate::store::SuiteCase {
        name: c.name.clone(),
        scenario: c.scenario.clone(),
        kind: c.kind.clone(),
        verdict: c.verdict.as_str().into(),
        time_s: c.time_s,
        metrics: c.metrics.clone(),
        run_ids: c.run_ids.iter().map(|r| r.0).collect(),
        failures: c
            .failures
            .iter()
            .map(|f| crate::store::SuiteFailure {
                scenario: f.scenario.clone(),
                kind: f.kind.clone(),
                metric: f.metric.clone(),
                measured: f.measured,
                baseline: f.baseline,
                bound: f.bound.clone(),
                message: f.message.clone(),
            })
            .collect(),
    }
}

pub(crate) fn suite(s: &SuiteRow, failures: &[crate::store::SuiteFailure]) -> api::SuiteSummary {
    api::SuiteSummary {
        id: s.id,
        name: s.name.clone(),
        trigger: SuiteTrigger::parse(&s.trigger).unwrap_or(SuiteTrigger::Manual),
        status: SuiteStatus::parse(&s.status).unwrap_or(SuiteStatus::Error),
        scheduled_at: s.scheduled_at.map(rfc3339),
        started_at: rfc3339(s.started_at),
        finished_at: s.finished_at.map(rfc3339),
        total: s.total,
        failed: s.failed,
        errors: s.errors,
        error: s.error.clone(),
        failures: failures.iter().map(suite_failure).collect(),
        url: format!("/api/v1/suites/{}", s.id),
        content_hash: s.content_hash.clone(),
        promotes: s.promotes,
        promotion_note: s.promotion_note.clone(),
    }
}

/// A run in full, as `GET /api/v1/runs/{id}` shows it; `None` when there is no such run.
pub async fn run_details(store: &Store, id: i64) -> StoreResult<Option<api::RunDetails>> {
    let (Some(r), Some(d)) = (store.run(id).await?, store.run_details(id).await?) else { return Ok(None) };
    let conditions = store.run_conditions(id).await?;
    Ok(Some(api::RunDetails {
        run: run(&r),
        metrics: d.metrics.iter().cloned().collect(),
        steps: d.steps_json.as_deref().map_or(Value::Null, json_text),
        checks: d.checks.iter().map(check).collect(),
        events: d.events.iter().map(event).collect(),
        artifact: d.artifacts.last().map(|a| artifact(id, a)),
        plan: json_text(&d.plan_json),
        settings: with_measured(settings(&d.plan_json, &r.overrides_json), conditions.as_ref()),
        notes: store.run_notes(id).await?.iter().map(note).collect(),
        loop_limits: None,
        conditions: conditions.as_ref().map(run_conditions),
    }))
}

/// A run's settings with the speed and σ it was flown and predicted at, when measured
/// (docs/model.md §14): each in place of any other source, beside the vehicle file's value.
fn with_measured(
    mut all: Vec<api::RunSetting>,
    c: Option<&crate::store::RunConditionsRow>,
) -> Vec<api::RunSetting> {
    let Some(c) = c else { return all };
    for (name, measured, file) in [
        ("vehicle.sigma", c.start.sigma, c.file_sigma),
        ("vehicle.speed", c.start.speed_m_s, c.file_speed_m_s),
    ] {
        all.retain(|s| s.name != name);
        all.push(api::RunSetting {
            name: name.into(),
            value: Value::from(measured),
            source: api::SettingSource::Measured,
            file_value: Some(Value::from(file)),
        });
    }
    all.sort_by(|a, b| a.name.cmp(&b.name));
    all
}

/// A stored reading of the tunnel's conditions as the API answers it.
pub(crate) fn reading(c: &crate::store::ConditionsRow) -> api::ConditionsReading {
    api::ConditionsReading {
        at: rfc3339(c.at),
        speed_m_s: c.speed_m_s,
        static_pressure_pa: c.static_pressure_pa,
        water_temp_c: c.water_temp_c,
        cavity_pressure_pa: c.cavity_pressure_pa,
        sigma: c.sigma,
        cavity_established: c.cavity_established,
        ventilated: c.ventilated,
    }
}

/// A run's measured conditions as a rig agent reports them.
pub fn measured(c: &crate::store::RunConditionsRow) -> api::MeasuredConditions {
    let reading = |r: &crate::store::ConditionsRow| api::MeasuredReading {
        at_ms: r.at,
        speed_m_s: r.speed_m_s,
        static_pressure_pa: r.static_pressure_pa,
        water_temp_c: r.water_temp_c,
        cavity_pressure_pa: r.cavity_pressure_pa,
        sigma: r.sigma,
        cavity_established: r.cavity_established.unwrap_or(false),
        ventilated: r.ventilated.unwrap_or(false),
    };
    api::MeasuredConditions {
        start: reading(&c.start),
        file_speed_m_s: c.file_speed_m_s,
        file_sigma: c.file_sigma,
        samples: c.samples.iter().map(reading).collect(),
    }
}

/// A run's stored conditions as the API answers them.
pub(crate) fn run_conditions(c: &crate::store::RunConditionsRow) -> api::RunConditions {
    api::RunConditions {
        start: reading(&c.start),
        file_speed_m_s: c.file_speed_m_s,
        file_sigma: c.file_sigma,
    }
}

/// A stored note of a tunnel session as the API answers it.
pub(crate) fn note(n: &crate::store::NoteRow) -> api::Note {
    api::Note {
        id: n.id,
        session_id: n.session_id,
        run_id: n.run_id,
        author: n.author.clone(),
        at: rfc3339(n.at),
        text: n.text.clone(),
    }
}

/// Every setting a run was built with, read from its stored plan: the dotted overrides, the
/// script's parameters, the seed and the tunnel speed, each marked with where it came from
/// (the sweep point, else the submission's overrides, else the script). A plan that no
/// longer parses gives none rather than a wrong list.
pub(crate) fn settings(plan_json: &str, overrides_json: &str) -> Vec<api::RunSetting> {
    let Ok(plan) = serde_json::from_str::<plan::Plan>(plan_json) else { return Vec::new() };
    let submitted = json_text(overrides_json);
    let swept = plan.point.map(|p| p.values).unwrap_or_default();
    let mut all: std::collections::BTreeMap<String, Value> = plan.config.overrides;
    all.extend(plan.params);
    all.insert("seed".into(), Value::from(plan.config.seed));
    if let Some(speed) = plan.config.tunnel_speed_m_s {
        all.insert("tunnel_speed".into(), Value::from(speed));
    }
    all.into_iter()
        .map(|(name, value)| {
            let source = if swept.contains_key(&name) {
                api::SettingSource::Sweep
            } else if submitted.get(&name).is_some() {
                api::SettingSource::Override
            } else {
                api::SettingSource::Script
            };
            api::RunSetting { name, value, source, file_value: None }
        })
        .collect()
}
