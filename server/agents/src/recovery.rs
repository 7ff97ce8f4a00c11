//! What a start makes of a run the last server left `running` (it crashed or was killed):
//! a recording finished with its results gives the run those results (it was killed between
//! recording and storing them); otherwise the run is `interrupted`, its crash-left
//! `.mcap.part` repaired into a readable, partial file, and its end time taken from when the
//! recording last grew, not from the restart. A run queued again keeps the files of the
//! attempt that was cut off in `runs/ID/attempt-N/` ([`keep_attempt`]).

use live::time::now_ms;
use std::path::{Path, PathBuf};
use store::{ArtifactRow, FinishedRun, RunStatus, status_event};

/// Relative path of a run's folder under the data folder.
pub fn run_dir(id: i64) -> PathBuf {
    Path::new("runs").join(id.to_string())
}

/// Moves the files attempt `attempt` of run `id` left in its folder into `attempt-N/` (the
/// next attempt writes its own recording; the cut-off one stays readable).
pub fn keep_attempt(data: &Path, id: i64, attempt: i64) -> std::io::Result<()> {
    let dir = data.join(run_dir(id));
    let Ok(entries) = std::fs::read_dir(&dir) else { return Ok(()) };
    let keep = dir.join(format!("attempt-{attempt}"));
    for e in entries.flatten() {
        if e.file_type().is_ok_and(|t| t.is_file()) {
            std::fs::create_dir_all(&keep)?;
            std::fs::rename(e.path(), keep.join(e.file_name()))?;
        }
    }
    Ok(())
}

/// The recording a run left in its folder: the finished `.mcap`, else the `.mcap.part`.
pub fn find_recording(data: &Path, id: i64) -> Option<ArtifactRow> {
    let dir = data.join(run_dir(id));
    let mut found: Vec<(bool, PathBuf, u64)> = std::fs::read_dir(&dir)
        .ok()?
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            // A repaired recording (`.partial.mcap`) reads whole but holds only part of the run.
            let complete = name.ends_with(".mcap") && !name.ends_with(".partial.mcap");
            (name.ends_with(".mcap") || name.ends_with(".mcap.part"))
                .then(|| (complete, e.path(), e.metadata().map_or(0, |m| m.len())))
        })
        .collect();
    found.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    let (complete, path, bytes) = found.into_iter().next()?;
    let rel = path.strip_prefix(data).map_or(path.clone(), Path::to_path_buf);
    Some(ArtifactRow {
        kind: "mcap".into(),
        path: rel.to_string_lossy().into_owned(),
        bytes: bytes as i64,
        complete,
        created_at: now_ms(),
    })
}

/// The recovered state of one run.
#[derive(Debug)]
pub enum Recovery {
    /// The recording holds the run's results: store them (status, verdict, metrics).
    Results(Box<FinishedRun>),
    /// The run stopped early: its recording (repaired when it was a `.part`) and when it stopped.
    Interrupted { artifact: Option<ArtifactRow>, stopped_at: Option<i64> },
}

/// When a file was last written, ms since the epoch.
fn modified_ms(path: &Path) -> Option<i64> {
    let t = std::fs::metadata(path).ok()?.modified().ok()?;
    t.duration_since(std::time::UNIX_EPOCH).ok().map(|d| d.as_millis() as i64)
}

/// Recovers run `id` from its folder under `data` (blocking: reads and writes files).
pub fn recover(data: &Path, id: i64) -> Recovery {
    let Some(mut artifact) = find_recording(data, id) else {
        return Recovery::Interrupted { artifact: None, stopped_at: None };
    };
    let path = data.join(&artifact.path);
    let stopped_at = modified_ms(&path);
    if artifact.path.ends_with(".mcap.part") {
        match record::repair(&path, "the server stopped while the run was recording") {
            Ok(r) => {
                let _ = std::fs::remove_file(&path);
                let rel = r.path.strip_prefix(data).unwrap_or(&r.path);
                artifact.path = rel.to_string_lossy().into_owned();
                artifact.bytes = std::fs::metadata(&r.path).map_or(0, |m| m.len() as i64);
                tracing::warn!(run = id, messages = r.messages, "repaired its crash-left recording");
            }
            Err(e) => tracing::warn!(run = id, "its crash-left recording could not be repaired: {e}"),
        }
        artifact.complete = false;
        return Recovery::Interrupted { artifact: Some(artifact), stopped_at };
    }
    if !artifact.complete {
        return Recovery::Interrupted { artifact: Some(artifact), stopped_at };
    }
    // A finished recording: the results it holds are the run's.
    let rec = match record::read(&path) {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(run = id, "its recording does not read: {e}");
            artifact.complete = false;
            return Recovery::Interrupted { artifact: Some(artifact), stopped_at };
        }
    };
    let Some(results) = rec.metadata.get(record::RESULTS) else {
        artifact.complete = false;
        return Recovery::Interrupted { artifact: Some(artifact), stopped_at };
    };
    let verdict = results.get("verdict").cloned().unwrap_or_else(|| "error".into());
    let metrics: Vec<(String, f64)> = results
        .iter()
        .filter_map(|(k, v)| Some((k.strip_prefix("metric.")?.to_string(), v.parse::<f64>().ok()?)))
        .collect();
    let run = rec.metadata.get(record::RUN);
    let get = |k: &str| run.and_then(|m| m.get(k)).cloned();
    let at = stopped_at.unwrap_or_else(now_ms);
    let stopped = verdict == "aborted";
    artifact.complete = !stopped;
    let status = if stopped { RunStatus::Interrupted } else { RunStatus::Done };
    let note = "results recovered from its recording after a restart (checks were not stored)";
    Recovery::Results(Box::new(FinishedRun {
        status,
        verdict: Some(verdict.clone()),
        error: stopped.then(|| "the server stopped while the run was storing its results".to_string()),
        error_class: None,
        vehicle: get("vehicle"),
        controller: get("controller_id"),
        controller_hash: get("controller_hash"),
        seed: get("seed").and_then(|s| s.parse().ok()),
        steps_json: None,
        metrics,
        checks: Vec::new(),
        events: vec![status_event(at, format!("{}: verdict {verdict}; {note}", status.as_str()))],
        artifact: Some(artifact),
        finished_at: at,
        conditions: None,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use record::{Recorder, Results, RunInfo};
    use sim::engine::Telemetry;
    use std::collections::BTreeMap;

    fn folder(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("hssv-recovery-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("runs").join("7")).unwrap();
        d
    }

    fn recorder(data: &Path) -> Recorder {
        let info = RunInfo {
            scenario: "s".into(),
            vehicle: "tunnel-scale-2015".into(),
            seed: 3,
            ..RunInfo::default()
        };
        let mut rec = Recorder::new(data.join("runs/7/s.mcap"), &info).unwrap();
        for i in 0..50 {
            rec.sample(&sim::engine::Sample { t: i as f64 * 0.005, ..Default::default() });
        }
        rec
    }

    #[test]
    fn a_run_killed_after_its_recording_gets_the_recorded_results() {
        let data = folder("results");
        let metrics =
            BTreeMap::from([("overshoot_pct_max".to_string(), 11.25), ("fit_theta_pct".to_string(), 97.5)]);
        recorder(&data).finish(Some(&Results::from_values("pass", &metrics))).unwrap();
        let Recovery::Results(f) = recover(&data, 7) else { panic!("no results recovered") };
        assert_eq!(f.status, RunStatus::Done);
        assert_eq!(f.verdict.as_deref(), Some("pass"));
        assert_eq!(f.metrics, vec![("fit_theta_pct".into(), 97.5), ("overshoot_pct_max".into(), 11.25)]);
        assert_eq!(f.seed, Some(3));
        assert!(f.artifact.as_ref().is_some_and(|a| a.complete));
        assert!(f.events[0].message.contains("results recovered from its recording"), "{:?}", f.events);
        std::fs::remove_dir_all(&data).unwrap();
    }

    #[test]
    fn a_crash_left_part_is_repaired_and_dated_by_its_last_write() {
        let data = folder("part");
        let mut rec = recorder(&data);
        rec.flush();
        let part = rec.part_path().to_path_buf();
        let image = std::fs::read(&part).unwrap();
        drop(rec);
        std::fs::remove_file(&part).unwrap();
        std::fs::write(&part, image).unwrap();
        let written = modified_ms(&part).unwrap();
        let Recovery::Interrupted { artifact: Some(a), stopped_at } = recover(&data, 7) else {
            panic!("not interrupted with an artifact")
        };
        assert!(a.path.ends_with("s.partial.mcap") && !a.complete, "{a:?}");
        assert_eq!(stopped_at, Some(written));
        assert!(!part.exists(), "the repaired file replaces the part");
        assert_eq!(record::read(data.join(&a.path)).unwrap().topic("/sample").len(), 50);
        std::fs::remove_dir_all(&data).unwrap();
    }
}
