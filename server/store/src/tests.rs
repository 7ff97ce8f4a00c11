//! The store on a real SQLite file: migrations apply once, a newer schema is refused,
//! a submission and its end are stored whole.

use super::*;

fn temp_db(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("hssv-store-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("hssv.db")
}

/// Where a test's store lives on `backend`: a fresh SQLite file, or a fresh database in the
/// cluster of `HSSV_TEST_PG` (None: no cluster here, the PostgreSQL half is skipped; in CI
/// that is a failure).
/// A queued simulated run of vehicle `v` and controller `c` with these swept values.
fn sim_run(sweep_index: Option<i64>, params_json: &str) -> NewRun {
    NewRun {
        sweep_index,
        params_json: params_json.into(),
        overrides_json: "{}".into(),
        plan_json: "{}".into(),
        backend: "sim".into(),
        priority: 0,
        realtime: false,
        vehicle: "v".into(),
        controller: "c".into(),
    }
}

async fn location(backend: Backend, name: &str) -> Option<Location> {
    match backend {
        Backend::Sqlite => Some(Location::Sqlite(temp_db(name))),
        Backend::Postgres => match std::env::var("HSSV_TEST_PG").ok().filter(|u| !u.is_empty()) {
            Some(admin) => {
                let db = format!("hssv_unit_{name}_{}", std::process::id());
                Some(Location::Postgres(create_database(&admin, &db).await.unwrap()))
            }
            None => {
                assert!(std::env::var("CI").map_or(true, |c| c != "true"), "CI needs HSSV_TEST_PG");
                eprintln!("SKIPPED: store {name} on PostgreSQL: HSSV_TEST_PG is not set");
                None
            }
        },
    }
}

#[tokio::test]
async fn opening_twice_migrates_once_and_a_newer_schema_is_refused() {
    for backend in [Backend::Sqlite, Backend::Postgres] {
        let Some(at) = location(backend, "schema").await else { continue };
        let store = Store::open_at(&at).await.unwrap();
        assert_eq!(store.backend(), backend);
        assert_eq!(store.schema_version().await.unwrap(), schema_version_known());
        store.close().await;
        let again = Store::open_at(&at).await.unwrap();
        assert_eq!(again.schema_version().await.unwrap(), schema_version_known());
        // A later hssv added migration 99.
        let checksum = if backend == Backend::Sqlite { "x'00'" } else { "'\\x00'::bytea" };
        sqlx::query(sqlx::AssertSqlSafe(format!(
            "INSERT INTO _sqlx_migrations (version, description, installed_on, success, checksum, execution_time) \
             VALUES (99, 'from the future', CURRENT_TIMESTAMP, true, {checksum}, 0)"
        )))
        .execute(&again.writer)
        .await
        .unwrap();
        again.close().await;
        let err = Store::open_at(&at).await.unwrap_err();
        assert!(matches!(err, StoreError::SchemaTooNew { found: 99, .. }), "{err}");
        let msg = err.to_string();
        assert!(msg.contains("schema version 99") && msg.contains("newer hssv"), "{msg}");
    }
}

#[tokio::test]
async fn a_wrong_or_unreachable_database_url_is_a_clear_error() {
    let err = Location::parse("mysql://u@h/db").unwrap_err().to_string();
    assert!(err.contains("mysql://u@h/db") && err.contains("postgres://"), "{err}");
    let err = Location::parse("postgres://ana:secret@127.0.0.1:1/db?sslmode=bogus").unwrap_err().to_string();
    assert!(err.contains("ana:***@") && !err.contains("secret"), "the password stays hidden: {err}");
    // Nothing listens on port 1: refused at once, naming the URL (without its password).
    let at = Location::parse("postgres://ana:secret@127.0.0.1:1/db").unwrap();
    let err = Store::open_at(&at).await.unwrap_err();
    assert!(matches!(err, StoreError::Unreachable { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("postgres://ana:***@127.0.0.1:1/db") && msg.contains("refused"), "{msg}");
    if let Ok(admin) = std::env::var("HSSV_TEST_PG") {
        let base = admin.rsplit_once('/').unwrap().0;
        let err = Store::open_at(&Location::Postgres(format!("{base}/no_such_db"))).await.unwrap_err();
        assert!(err.to_string().contains("\"no_such_db\" does not exist"), "{err}");
    }
    // A folder is no SQLite file.
    let dir = temp_db("notafile");
    std::fs::create_dir_all(&dir).unwrap();
    let err = Store::open(&dir).await.unwrap_err();
    assert!(err.to_string().contains(&dir.display().to_string()), "{err}");
}

#[tokio::test]
async fn a_submission_and_its_end_are_stored_whole() {
    for backend in [Backend::Sqlite, Backend::Postgres] {
        let Some(at) = location(backend, "submit").await else { continue };
        submission_round_trip(Store::open_at(&at).await.unwrap()).await;
    }
}

async fn submission_round_trip(store: Store) {
    let (v, created) = store.add_scenario_version("s", "hold(1.0);", "sha256:aa", 1).await.unwrap();
    assert!(created);
    let (same, created) = store.add_scenario_version("s", "hold(1.0);", "sha256:aa", 2).await.unwrap();
    assert!(!created);
    assert_eq!(same.id, v.id);
    let run = sim_run(Some(0), "{\"seed\":1}");
    let sub = Submission {
        scenario_version_id: v.id,
        campaign: Some(NewCampaign { name: "s".into(), axes_json: "[]".into() }),
        runs: vec![run.clone(), NewRun { sweep_index: Some(1), ..run }],
        now: 10,
        owner: Some("ana".into()),
    };
    let done = store.submit(&sub).await.unwrap();
    assert_eq!(done.run_ids.len(), 2);
    let queued = store.queued_runs().await.unwrap();
    assert_eq!(queued.iter().map(|r| r.id).collect::<Vec<_>>(), done.run_ids);
    assert!(store.mark_running(done.run_ids[0], 11).await.unwrap());
    assert!(!store.mark_running(done.run_ids[0], 12).await.unwrap(), "only a queued run starts");
    let f = FinishedRun {
        status: RunStatus::Done,
        verdict: Some("pass".into()),
        error: None,
        error_class: None,
        vehicle: None,
        controller: Some("ctrl".into()),
        controller_hash: Some("fnv1a64:00".into()),
        seed: Some(1),
        steps_json: Some("[]".into()),
        metrics: vec![("a".into(), 1.5), ("nan".into(), f64::NAN)],
        checks: Vec::new(),
        events: vec![status_event(13, "done")],
        artifact: None,
        finished_at: 13,
        conditions: None,
    };
    store.finish_run(done.run_ids[0], &f).await.unwrap();
    let r = store.run(done.run_ids[0]).await.unwrap().unwrap();
    assert_eq!(
        (r.status(), r.verdict.map(api::Verdict::as_str), r.vehicle.as_str()),
        (RunStatus::Done, Some("pass"), "v")
    );
    let d = store.run_details(done.run_ids[0]).await.unwrap().unwrap();
    assert_eq!(d.metrics, vec![("a".to_string(), Some(1.5)), ("nan".to_string(), None)]);
    assert_eq!(d.events.len(), 3);
    assert!(store.cancel_queued(done.run_ids[1], 14).await.unwrap());
    let c = store.campaign(done.campaign_id.unwrap()).await.unwrap().unwrap();
    assert_eq!(c.by_status.get("done"), Some(&1));
    assert_eq!(c.by_status.get("cancelled"), Some(&1));
    let filter = RunFilter { status: Some(RunStatus::Cancelled), ..RunFilter::default() };
    let (rows, total) = store.list_runs(&filter, Page { limit: 10, offset: 0 }).await.unwrap();
    assert_eq!((rows.len(), total), (1, 1));
}

#[tokio::test]
async fn one_session_is_open_at_a_time_it_stays_open_over_a_reopen_and_closes_once() {
    for backend in [Backend::Sqlite, Backend::Postgres] {
        let Some(at) = location(backend, "sessions").await else { continue };
        let store = Store::open_at(&at).await.unwrap();
        let new = NewSession {
            tunnel: "T1".into(),
            vehicle: "tunnel-scale-2015".into(),
            controllers_json: "[\"reference\"]".into(),
            crew_json: "[\"ana\"]".into(),
            purpose: "steps".into(),
            preconditions_json: None,
            opened_by: "op".into(),
            opened_at: 1000,
        };
        let s = store.put_session(&new).await.unwrap().unwrap();
        assert!(store.put_session(&new).await.unwrap().is_none(), "a second open session is refused");
        let note = store.add_note(s.id, "eng", 1500, "cavity steady").await.unwrap().unwrap();
        assert_eq!((note.run_id, note.author.as_str()), (None, "eng"));
        store.close().await;

        let store = Store::open_at(&at).await.unwrap();
        assert_eq!(store.open_session().await.unwrap().map(|o| o.id), Some(s.id), "open after a reopen");
        let Closed::Now(closed) = store.close_session(s.id, "op", 2000).await.unwrap() else {
            panic!("the first close closes")
        };
        assert_eq!((closed.closed_at, closed.closed_by.as_deref()), (Some(2000), Some("op")));
        assert!(
            matches!(store.close_session(s.id, "op", 3000).await.unwrap(), Closed::Already(r) if r.closed_at == Some(2000))
        );
        assert!(matches!(store.close_session(s.id + 1, "op", 3000).await.unwrap(), Closed::Missing));
        assert!(matches!(
            store.add_note(s.id, "eng", 2500, "late").await.unwrap(),
            Err(NoteRefused::Closed(_))
        ));
        assert_eq!(store.session_notes(s.id).await.unwrap(), vec![note]);
        let again = store.put_session(&NewSession { opened_at: 4000, ..new }).await.unwrap().unwrap();
        assert_eq!(
            store.list_sessions(10).await.unwrap().iter().map(|r| r.id).collect::<Vec<_>>(),
            vec![again.id, s.id]
        );
        assert_eq!(store.session_note_count(s.id).await.unwrap(), 1);
        assert!(store.session_run_ids(&closed).await.unwrap().is_empty());
        store.close().await;
    }
}

#[tokio::test]
async fn a_campaigns_statistics_merged_per_report_equal_those_of_all_its_points() {
    for backend in [Backend::Sqlite, Backend::Postgres] {
        let Some(at) = location(backend, "merged").await else { continue };
        merged_statistics(Store::open_at(&at).await.unwrap()).await;
    }
}

/// 2,500 points (past `campaign::merged::EXACT_MAX`, so the quantiles come from the sketch)
/// reported in batches of 300 with three metrics and two checks each.
async fn merged_statistics(store: Store) {
    use campaign::merged::ALPHA;
    use campaign::stats::stats_of;
    let (v, _) = store.add_scenario_version("m", "hold(1.0);", "sha256:bb", 1).await.unwrap();
    let points = 2_500;
    let run = |i: usize| sim_run(Some(i as i64), &format!("{{\"seed\":{i}}}"));
    let sub = Submission {
        scenario_version_id: v.id,
        campaign: Some(NewCampaign { name: "m".into(), axes_json: "[]".into() }),
        runs: (0..points).map(run).collect(),
        now: 10,
        owner: None,
    };
    let done = store.submit(&sub).await.unwrap();
    let campaign = done.campaign_id.unwrap();
    let new =
        NewAgent { name: "a".into(), token_name: None, sim_slots: 1000, rig: None, rig_json: None, now: 11 };
    let agent = store.register_agent(&new).await.unwrap();
    let mut rng = Normalish(0x9e37_79b9_7f4a_7c15);
    let mut claimed = 0;
    while claimed < points {
        let c = Claim {
            agent,
            agent_name: "a",
            sim: 300,
            rig: None,
            now: 12,
            lease_until: 1_000_000,
            running_event: None,
        };
        let runs = store.claim(&c).await.unwrap();
        assert!(!runs.is_empty());
        claimed += runs.len();
        let reports: Vec<(i64, FinishedRun)> = runs
            .iter()
            .map(|r| {
                let x = 3.0 + 0.5 * rng.normal();
                let y = if r.id % 53 == 0 { f64::NAN } else { -40.0 * rng.normal().abs() };
                let check = |name: &str, kind: &str, ok: bool| CheckRow {
                    name: name.into(),
                    kind: kind.into(),
                    verdict: if ok { api::Verdict::Pass } else { api::Verdict::Fail },
                    measured: None,
                    bound: String::new(),
                    first_failure_s: None,
                    at: Some("3:1".into()),
                    message: String::new(),
                    limit: None,
                    margin: None,
                    step: None,
                    bound_from: None,
                };
                let pass = x < 3.9;
                let f = FinishedRun {
                    status: RunStatus::Done,
                    verdict: Some(if pass { "pass" } else { "fail" }.into()),
                    error: None,
                    error_class: None,
                    vehicle: None,
                    controller: None,
                    controller_hash: None,
                    seed: Some(r.id),
                    steps_json: None,
                    metrics: vec![("x".into(), x), ("y".into(), y), ("zero".into(), 0.0)],
                    checks: vec![
                        check(&format!("x < {} deg", 3 + r.id % 3), "metric", pass),
                        check("noted", "report", false),
                    ],
                    events: Vec::new(),
                    artifact: None,
                    finished_at: 13,
                    conditions: None,
                };
                (r.id, f)
            })
            .collect();
        assert!(store.finish_held(agent, &reports).await.unwrap().iter().all(|t| *t));
    }
    let merged = store.campaign_merged(campaign).await.unwrap().expect("every ended run counted").stats();
    let observed = store.campaign_observed(campaign).await.unwrap().0;
    let all = stats_of(&observed);
    assert_eq!((merged.runs, merged.passed.passed), (all.runs, all.passed.passed));
    assert_eq!(merged.runs, points);
    assert_eq!(merged.checks, all.checks, "the report is no check; the per-point bound is one row");
    assert_eq!(merged.metrics.keys().collect::<Vec<_>>(), all.metrics.keys().collect::<Vec<_>>());
    for (k, a) in &all.metrics {
        let b = &merged.metrics[k];
        assert_eq!((b.count, b.non_finite, b.min, b.max), (a.count, a.non_finite, a.min, a.max), "{k}");
        let rel = |p: f64, q: f64| (p - q).abs() <= 1e-12 * p.abs().max(q.abs()).max(1e-300);
        assert!(rel(a.mean, b.mean) && (a.std - b.std).abs() <= 1e-10 * a.std.max(1e-300), "{k}");
        // Within the sketch's bound: ALPHA of the larger of the two order statistics around it.
        let mut v: Vec<f64> = observed.iter().map(|o| o.metrics[k]).filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        for (q, est, exact) in [(0.05, b.p5, a.p5), (0.5, b.p50, a.p50), (0.95, b.p95, a.p95)] {
            let h = (v.len() - 1) as f64 * q;
            let scale = v[h.floor() as usize].abs().max(v[h.ceil() as usize].abs());
            assert!((est - exact).abs() <= ALPHA * scale + 1e-12, "{k} p{q}: {est} vs {exact}");
        }
    }
    // A run that ends another way (a cancel) is not in the merged figures: they stand aside.
    let more = Submission { runs: vec![run(0)], ..sub };
    let one = store.submit(&more).await.unwrap();
    assert!(store.cancel_queued(one.run_ids[0], 20).await.unwrap());
    assert!(store.campaign_merged(one.campaign_id.unwrap()).await.unwrap().is_none());
}

/// A seeded, roughly normal generator (xorshift64, twelve uniforms), for report values
/// that repeat from run to run.
struct Normalish(u64);

impl Normalish {
    fn normal(&mut self) -> f64 {
        let mut sum = 0.0;
        for _ in 0..12 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            sum += (self.0 >> 11) as f64 / (1u64 << 53) as f64;
        }
        sum - 6.0
    }
}

/// A run whose stored status, verdict or error class is outside its closed list is an error
/// naming the row and the value, never a panic nor a silent default.
#[tokio::test]
async fn a_stored_name_outside_its_closed_list_is_an_error_naming_the_row() {
    for backend in [Backend::Sqlite, Backend::Postgres] {
        let Some(at) = location(backend, "closed").await else { continue };
        let store = Store::open_at(&at).await.unwrap();
        let (v, _) = store.add_scenario_version("s", "hold(1.0);", "sha256:aa", 1).await.unwrap();
        let run = sim_run(None, "{}");
        let sub =
            Submission { scenario_version_id: v.id, campaign: None, runs: vec![run], now: 10, owner: None };
        let id = store.submit(&sub).await.unwrap().run_ids[0];
        assert_eq!(store.run(id).await.unwrap().map(|r| r.status), Some(RunStatus::Queued));
        for (column, value) in [("status", "finished"), ("verdict", "ok"), ("error_class", "network")] {
            let sql = format!("UPDATE runs SET {column} = $1 WHERE id = $2");
            sqlx::query(sqlx::AssertSqlSafe(sql)).bind(value).bind(id).execute(&store.writer).await.unwrap();
            let e = store.run(id).await.unwrap_err().to_string();
            assert!(e.contains(&format!("row {id}")) && e.contains(value) && e.contains(column), "{e}");
            let restore = if column == "status" { "'queued'" } else { "NULL" };
            let sql = format!("UPDATE runs SET {column} = {restore} WHERE id = $1");
            sqlx::query(sqlx::AssertSqlSafe(sql)).bind(id).execute(&store.writer).await.unwrap();
            assert!(store.run(id).await.is_ok(), "{column} restored");
        }
        store.close().await;
    }
}
