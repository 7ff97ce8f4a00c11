//! How a run's end becomes stored rows, one way for the server's own workers and for agents'
//! reports: its status from how it stopped, its verdict, metrics, checks (with their
//! evidence), events, recording and measured conditions; and a campaign's statistics once
//! its last run has ended, however it was flown.

use api::RunStatus;
use campaign::RunResult;
use plan::Plan;
use sim::verdict::Verdict;
use std::path::Path;
use store::{ArtifactRow, CheckRow, EventRow, FinishedRun, Store, StoreResult, status_event};

/// The runner's verdict of an API verdict.
pub fn runner_verdict(v: api::Verdict) -> Verdict {
    match v {
        api::Verdict::NotSet => Verdict::NotSet,
        api::Verdict::Pass => Verdict::Pass,
        api::Verdict::Inconclusive => Verdict::Inconclusive,
        api::Verdict::Fail => Verdict::Fail,
        api::Verdict::Aborted => Verdict::Aborted,
        api::Verdict::Error => Verdict::Error,
    }
}

/// After a run of `campaign` ended, however it was flown (here, by an agent, or lost
/// with its lease): once none is left queued or running, its statistics and campaign
/// checks are computed and stored.
pub async fn campaign_run_ended(store: &Store, campaign: i64, run: i64) -> StoreResult<()> {
    if store.campaign_pending(campaign).await? {
        return Ok(());
    }
    store_campaign_stats(store, campaign, run).await
}

/// Computes and stores the statistics of a campaign whose last run (`run`) has ended,
/// with the script's campaign checks judged on them (every run's plan holds them).
/// The statistics merged batch by batch serve when they count every ended run and no
/// campaign check compares points; else every point's rows are read.
pub async fn store_campaign_stats(store: &Store, campaign: i64, run: i64) -> StoreResult<()> {
    let plan = store.run_plan(run).await?.and_then(|j| Plan::from_json(&j).ok());
    let checks = plan.map(|p| p.campaign).unwrap_or_default();
    let merged = match campaign::merged::needs_points(&checks) {
        true => None,
        false => store.campaign_merged(campaign).await?,
    };
    let mut stats = match merged {
        Some(m) => m.stats(),
        None => campaign::stats::stats_of(&store.campaign_observed(campaign).await?.0),
    };
    campaign::judge::add_judged(&mut stats, &checks);
    let text = serde_json::to_string(&stats).unwrap_or_else(|_| "null".into());
    store.set_campaign_stats(campaign, &text).await?;
    tracing::info!(campaign, runs = stats.runs, passed = stats.passed.passed, "campaign statistics stored");
    Ok(())
}

/// A runner's error class as the API spells it.
pub fn api_error_class(c: model::error::ErrorClass) -> api::ErrorClass {
    match c {
        model::error::ErrorClass::Input => api::ErrorClass::Input,
        model::error::ErrorClass::Environment => api::ErrorClass::Environment,
    }
}

/// The API's error class as the runner's (the inverse of [`api_error_class`]).
pub fn model_error_class(c: api::ErrorClass) -> model::error::ErrorClass {
    match c {
        api::ErrorClass::Input => model::error::ErrorClass::Input,
        api::ErrorClass::Environment => model::error::ErrorClass::Environment,
    }
}

/// How a run ended, as stored: status from how it stopped, the result's verdict, metrics,
/// checks and artifact, the loop's markers and a final status event.
pub fn finished(
    outcome: Result<RunResult, String>,
    loop_events: &[(f64, sim::engine::Level, String)],
    at: i64,
    cancelled: bool,
    shutting_down: bool,
    data: &Path,
) -> FinishedRun {
    let mut events: Vec<EventRow> = loop_events
        .iter()
        .map(|(t, level, m)| EventRow {
            at,
            t_s: t.is_finite().then_some(*t),
            kind: if t.is_finite() { "loop" } else { "live" }.into(),
            message: m.clone(),
            level: level.name().into(),
        })
        .collect();
    let r = match outcome {
        Ok(r) => r,
        Err(message) => {
            events.push(status_event(at, format!("error: {message}")));
            return FinishedRun {
                status: if shutting_down { RunStatus::Interrupted } else { RunStatus::Done },
                verdict: Some(Verdict::Error.name().into()),
                error: Some(message),
                error_class: None,
                vehicle: None,
                controller: None,
                controller_hash: None,
                seed: None,
                steps_json: None,
                metrics: Vec::new(),
                checks: Vec::new(),
                events,
                artifact: None,
                finished_at: at,
                conditions: None,
            };
        }
    };
    let (status, verdict, error) = if let Some(reason) = &r.abort_reason {
        // A rig run stopped by a trip, the operator (cancel) or the server's shutdown: the
        // surfaces went to neutral either way; the run is `aborted` with its reason.
        let reason = match reason.strip_prefix("operator abort") {
            Some(rest) if shutting_down && !cancelled => format!("the server shut down: stopped{rest}"),
            _ => reason.clone(),
        };
        (RunStatus::Aborted, Verdict::Aborted, Some(reason))
    } else if cancelled {
        let note = r.error.clone().unwrap_or_else(|| "cancelled during the real-time replay".into());
        (RunStatus::Cancelled, Verdict::Aborted, Some(format!("cancelled: {note}")))
    } else if shutting_down && r.verdict == Verdict::Aborted {
        (
            RunStatus::Interrupted,
            r.verdict,
            Some(format!("the server shut down: {}", r.error.clone().unwrap_or_default())),
        )
    } else {
        (RunStatus::Done, r.verdict, r.error.clone())
    };
    events.push(status_event(at, format!("{}: verdict {}", status.as_str(), verdict.name())));
    let artifact = r.artifact.as_ref().map(|p| {
        let rel = p.strip_prefix(data).map_or(p.clone(), Path::to_path_buf);
        ArtifactRow {
            kind: "mcap".into(),
            path: rel.to_string_lossy().into_owned(),
            bytes: std::fs::metadata(p).map_or(0, |m| m.len() as i64),
            // Complete: the file is finished and the run flew to its end (not stopped or tripped).
            complete: !p.to_string_lossy().ends_with(".part")
                && r.error.is_none()
                && r.abort_reason.is_none(),
            created_at: at,
        }
    });
    FinishedRun {
        status,
        verdict: Some(verdict.name().into()),
        error,
        error_class: r.error_class.filter(|_| verdict == Verdict::Error).map(api_error_class),
        vehicle: Some(r.vehicle.clone()),
        controller: Some(r.controller.clone()),
        controller_hash: (!r.controller_hash.is_empty()).then(|| r.controller_hash.clone()),
        seed: i64::try_from(r.seed).ok(),
        steps_json: serde_json::to_string(&r.steps).ok(),
        metrics: r.metrics.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        checks: r.checks.iter().map(check_row).collect(),
        events,
        artifact,
        finished_at: at,
        conditions: r.conditions.as_ref().map(conditions_row),
    }
}

/// A run's measured conditions as stored.
fn conditions_row(c: &campaign::conditions::RunConditions) -> store::RunConditionsRow {
    let row = |r: &rig::conditions::Reading| store::ConditionsRow {
        at: r.at_unix_ms,
        speed_m_s: r.conditions.speed_m_s,
        static_pressure_pa: r.conditions.static_pressure_pa,
        water_temp_c: r.conditions.water_temp_c,
        cavity_pressure_pa: r.conditions.cavity_pressure_pa,
        sigma: r.sigma,
        cavity_established: Some(r.conditions.cavity_established),
        ventilated: Some(r.conditions.ventilated),
    };
    store::RunConditionsRow {
        start: row(&c.start),
        file_speed_m_s: c.file_speed_m_s,
        file_sigma: c.file_sigma,
        samples: c.samples.iter().map(row).collect(),
    }
}

/// A run's check as stored, its evidence (bound, margin, step) as fields.
pub fn check_row(c: &sim::verdict::Check) -> CheckRow {
    CheckRow {
        name: c.name.clone(),
        kind: c.kind.clone(),
        verdict: api_verdict(c.verdict),
        measured: c.measured,
        bound: c.bound.clone(),
        first_failure_s: c.first_failure_s,
        at: c.at.as_ref().map(plan::Loc::short),
        message: c.message.clone(),
        limit: c.limit.as_ref().map(check_limit),
        margin: c.margin,
        step: c.step.and_then(|s| Some(api::CheckStep { index: u32::try_from(s.index).ok()?, t_s: s.t_s })),
        bound_from: c.bound_from.map(bound_from),
    }
}

/// The runner's verdict as the API's.
pub fn api_verdict(v: sim::verdict::Verdict) -> api::Verdict {
    use sim::verdict::Verdict as V;
    match v {
        V::NotSet => api::Verdict::NotSet,
        V::Pass => api::Verdict::Pass,
        V::Inconclusive => api::Verdict::Inconclusive,
        V::Fail => api::Verdict::Fail,
        V::Aborted => api::Verdict::Aborted,
        V::Error => api::Verdict::Error,
    }
}

/// Where a bound came from, as the API names it.
pub fn bound_from(s: plan::EnvelopeSource) -> api::BoundFrom {
    match s {
        plan::EnvelopeSource::Script => api::BoundFrom::Script,
        plan::EnvelopeSource::Vehicle => api::BoundFrom::Vehicle,
        plan::EnvelopeSource::Rig => api::BoundFrom::Rig,
        plan::EnvelopeSource::BuiltIn => api::BoundFrom::BuiltIn,
    }
}

/// A plan's bound as the API's numbers.
pub fn check_limit(l: &plan::Limit) -> api::CheckLimit {
    api::CheckLimit {
        op: l.op.clone(),
        value: l.value,
        unit: l.unit.clone(),
        tolerance: l.tolerance,
        tolerance_unit: l.tolerance_unit.clone(),
    }
}

/// A rig agent's measured conditions as stored, refused naming the field when there are more
/// readings than [`api::CONDITIONS_SAMPLES_MAX`], a number is not finite, or a time falls
/// outside `from_ms..=to_ms` (the run's lease).
pub(crate) fn measured_row(
    m: &api::MeasuredConditions,
    from_ms: i64,
    to_ms: i64,
) -> Result<store::RunConditionsRow, String> {
    if m.samples.len() > api::CONDITIONS_SAMPLES_MAX {
        return Err(format!(
            "conditions.samples holds {} readings; at most {}",
            m.samples.len(),
            api::CONDITIONS_SAMPLES_MAX
        ));
    }
    let row = |field: &str, r: &api::MeasuredReading| -> Result<store::ConditionsRow, String> {
        if !(from_ms..=to_ms).contains(&r.at_ms) {
            return Err(format!("{field}.at_ms {} is outside the run's lease", r.at_ms));
        }
        for (name, v) in [
            ("speed_m_s", r.speed_m_s),
            ("static_pressure_pa", r.static_pressure_pa),
            ("water_temp_c", r.water_temp_c),
            ("cavity_pressure_pa", r.cavity_pressure_pa),
            ("sigma", r.sigma),
        ] {
            if !v.is_finite() {
                return Err(format!("{field}.{name} is {v}, not a finite number"));
            }
        }
        Ok(store::ConditionsRow {
            at: r.at_ms,
            speed_m_s: r.speed_m_s,
            static_pressure_pa: r.static_pressure_pa,
            water_temp_c: r.water_temp_c,
            cavity_pressure_pa: r.cavity_pressure_pa,
            sigma: r.sigma,
            cavity_established: Some(r.cavity_established),
            ventilated: Some(r.ventilated),
        })
    };
    for (name, v) in [("file_speed_m_s", m.file_speed_m_s), ("file_sigma", m.file_sigma)] {
        if !v.is_finite() {
            return Err(format!("conditions.{name} is {v}, not a finite number"));
        }
    }
    Ok(store::RunConditionsRow {
        start: row("conditions.start", &m.start)?,
        file_speed_m_s: m.file_speed_m_s,
        file_sigma: m.file_sigma,
        samples: m
            .samples
            .iter()
            .enumerate()
            .map(|(i, r)| row(&format!("conditions.samples[{i}]"), r))
            .collect::<Result<_, _>>()?,
    })
}

#[cfg(test)]
mod tests {
    use super::measured_row;

    fn reading(at_ms: i64, speed_m_s: f64) -> api::MeasuredReading {
        api::MeasuredReading {
            at_ms,
            speed_m_s,
            static_pressure_pa: 1500.0,
            water_temp_c: 20.0,
            cavity_pressure_pa: 536.0,
            sigma: 0.1,
            cavity_established: true,
            ventilated: false,
        }
    }

    #[test]
    fn an_agents_measured_conditions_are_refused_naming_what_is_wrong() {
        let ms = 1_797_900_000_000;
        let good = api::MeasuredConditions {
            start: reading(ms, 4.33),
            file_speed_m_s: 4.39,
            file_sigma: 0.1,
            samples: vec![reading(ms + 1000, 4.34)],
        };
        let row = measured_row(&good, ms, ms + 2000).unwrap();
        assert_eq!(
            (row.start.at, row.samples[0].at, row.start.cavity_established),
            (ms, ms + 1000, Some(true))
        );
        let mut nan = good.clone();
        nan.samples[0].sigma = f64::NAN;
        assert_eq!(
            measured_row(&nan, ms, ms + 2000).unwrap_err(),
            "conditions.samples[0].sigma is NaN, not a finite number"
        );
        let late = measured_row(&good, ms, ms + 500).unwrap_err();
        assert!(
            late.contains("conditions.samples[0].at_ms") && late.contains("outside the run's lease"),
            "{late}"
        );
        let mut many = good.clone();
        many.samples = vec![reading(ms, 4.33); api::CONDITIONS_SAMPLES_MAX + 1];
        assert!(measured_row(&many, ms, ms + 2000).unwrap_err().contains("at most 65536"));
        let mut file = good;
        file.file_sigma = f64::INFINITY;
        assert_eq!(
            measured_row(&file, ms, ms + 2000).unwrap_err(),
            "conditions.file_sigma is inf, not a finite number"
        );
    }
}
