//! Tunnel sessions against the real `hssv serve`, on both stores: opened and closed by an
//! operator through `hssv session`, runs queued while open belong to it, a note written during
//! a run is attached to that run and shown in its detail, a run with a controller off the open
//! session's list is refused, a session stays open over a restart, closing twice is a 409,
//! and every bad field is a 4xx naming it; and a whole session flown against the emulator
//! process, its report read in headless Chromium (`tests/dashboard/report.mjs`).

use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{Server, assert_problem, fresh_dir, hssv_token, run_id};
use std::process::Command;
use std::time::Duration;

/// `hssv session ARGS --server URL` with `token`; its stdout, or the failure with stderr.
fn session_cli(url: &str, token: &str, args: &[&str]) -> Result<String, (i32, String)> {
    let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .arg("session")
        .args(args)
        .args(["--server", url])
        .env("HSSV_TOKEN", token)
        .output()
        .unwrap();
    if out.status.success() {
        Ok(String::from_utf8(out.stdout).unwrap())
    } else {
        Err((out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned()))
    }
}

/// Everything in an HTML page that would make a browser fetch something: an element that loads
/// (script, link, img, iframe, object, embed), a `src`, a CSS `url(` or `@import`, and every
/// `href` that is not an anchor in the page.
fn outside_references(page: &str) -> Vec<String> {
    let lower = page.to_lowercase();
    let mut found: Vec<String> =
        ["<script", "<link", "<img", "<iframe", "<object", "<embed", "url(", "@import"]
            .iter()
            .filter(|t| lower.contains(*t))
            .map(|t| t.to_string())
            .collect();
    for attr in ["src=\"", "href=\""] {
        for (at, _) in lower.match_indices(attr) {
            let value = &page[at + attr.len()..];
            let value = &value[..value.find('"').unwrap_or(value.len())];
            if attr == "src=\"" || !value.starts_with('#') {
                found.push(format!("{attr}{value}\""));
            }
        }
    }
    found
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_holds_its_runs_and_notes_survives_a_restart_and_closes_once() {
    let dir = fresh_dir("sessions-lifecycle");
    let (s, admin) = Server::start_auth_in(&dir, &[]);
    let data = dir.join("data");
    let engineer = hssv_token(&data, &["create", "--role", "engineer", "--name", "eng"]);
    let viewer = hssv_token(&data, &["create", "--role", "viewer", "--name", "look"]);

    // A run before the session belongs to none.
    let before = run_id(&s.submit("before", server_support::SHORT, json!({})).await);

    // Only an operator opens one; the CLI prints its facts, JSON on request.
    let open = ["open", "--tunnel", "T-1 water tunnel", "--vehicle", "tunnel-scale-2015", "--controller", "reference",
        "--crew", "ana", "--crew", "ben", "--purpose", "pitch steps at 4.4 m/s", "--json"];
    let (code, err) = session_cli(&s.url, &engineer, &open).unwrap_err();
    assert!(code != 0 && err.contains("403"), "{code}: {err}");
    let opened: Value = serde_json::from_str(&session_cli(&s.url, &admin, &open).unwrap()).unwrap();
    let id = opened["id"].as_i64().unwrap();
    assert_eq!((opened["open"].as_bool(), opened["opened_by"].as_str()), (Some(true), Some("admin")), "{opened}");
    assert_eq!(opened["crew"], json!(["ana", "ben"]));
    let again = s.client.post("/api/v1/sessions", &json!({"tunnel": "T-2", "vehicle": "tunnel-scale-2015", "purpose": "x"})).await.unwrap();
    let p = assert_problem(&again, 409, "session_open");
    assert!(p["message"].as_str().unwrap().contains(&format!("session {id}")), "{p}");

    // Every bad field is refused naming it.
    for (body, field) in [
        (json!({"tunnel": "", "vehicle": "tunnel-scale-2015", "purpose": "x"}), "tunnel"),
        (json!({"tunnel": "T", "vehicle": "no-such-vehicle", "purpose": "x"}), "vehicle"),
        (json!({"tunnel": "T", "vehicle": "tunnel-scale-2015", "purpose": "a\u{7}b"}), "purpose"),
        (json!({"tunnel": "T", "vehicle": "tunnel-scale-2015", "purpose": "x", "crew": ["ok", ""]}), "crew[1]"),
        (json!({"tunnel": "T", "vehicle": "tunnel-scale-2015", "purpose": "x", "weather": "fine"}), "weather"),
    ] {
        let r = s.client.post("/api/v1/sessions", &body).await.unwrap();
        assert_eq!(r.status, 422, "{body}: {}", r.text());
        assert!(r.problem().contains(field), "{body}: {}", r.problem());
    }

    // The session's controllers list is enforced: a stored controller not on it is refused,
    // naming the controller and the session.
    let text = std::fs::read_to_string(server_support::root().join("runner/model/presets/controllers/reference.json")).unwrap();
    let mut stiffer: Value = serde_json::from_str(&text).unwrap();
    stiffer["name"] = json!("stiffer");
    stiffer["outer_kp"] = json!(2.4);
    let up = s.post("/api/v1/controllers", &stiffer).await;
    assert_eq!(up.status, 201, "{}", up.text());
    let off_list = format!("controller(\"stiffer\"); {}", server_support::SHORT);
    let r = s.post("/api/v1/runs", &json!({"name": "off-list", "source": off_list})).await;
    let p = assert_problem(&r, 422, "controller_not_in_session");
    let m = p["message"].as_str().unwrap();
    assert!(m.contains("'stiffer'") && m.contains(&format!("session {id}")) && m.contains("reference"), "{p}");

    // A run flown in real time is running while the engineer writes; the note is attached to it.
    let during = run_id(&s.submit("during", "settle(0.5); pitch_to(deg(2.0)); hold(20.0);", json!({"realtime": true})).await);
    s.wait_run(during, Duration::from_secs(30), |v| v["status"] == "running").await;
    let eng = s.client_with(&engineer);
    let note = eng.note(id, "cavity steady, ventilation 2 l/min\nsecond line").await.unwrap();
    assert_eq!(note.status, 201, "{}", note.text());
    let note: api::Note = note.parse().unwrap();
    assert_eq!((note.run_id, note.author.as_str()), (Some(during), "eng"));
    assert_eq!(s.client_with(&viewer).note(id, "a viewer reads").await.unwrap().status, 403);
    let bad = eng.note(id, "").await.unwrap();
    assert!(assert_problem(&bad, 422, "invalid_note")["message"].as_str().unwrap().contains("text"));
    let cancel = s.post(&format!("/api/v1/runs/{during}/cancel"), &json!({"reason": "enough"})).await;
    assert_eq!(cancel.status, 202, "{}", cancel.text());
    s.wait_final(during, Duration::from_secs(30)).await;
    let between = session_cli(&s.url, &engineer, &["note", &id.to_string(), "flow off"]).unwrap();
    assert!(between.contains("eng: flow off"), "{between}");
    // The run's detail carries the note written while it ran, and not the one after it.
    let detail: api::RunDetails = s.client.get(&format!("/api/v1/runs/{during}")).await.unwrap().parse().unwrap();
    let texts: Vec<_> = detail.notes.iter().map(|n| (n.author.as_str(), n.text.as_str())).collect();
    assert_eq!(texts, [("eng", "cavity steady, ventilation 2 l/min\nsecond line")]);

    // Open over a restart stays open, with its runs and notes.
    drop(s);
    let (s, admin) = Server::start_auth_in(&dir, &[]);
    let eng = s.client_with(&engineer);
    let got: api::Session = s.client.session(id).await.unwrap().parse().unwrap();
    assert!(got.open, "{got:?}");
    assert_eq!((got.runs.clone(), got.notes), (vec![during], 2), "the run before the session is not its own");
    assert!(!got.runs.contains(&before));

    // Closed once; a second close and a late note are 409s saying who closed it.
    let closed = session_cli(&s.url, &admin, &["close", &id.to_string()]).unwrap();
    assert!(closed.contains("closed by admin"), "{closed}");
    let twice = s.client.close_session(id).await.unwrap();
    assert!(assert_problem(&twice, 409, "session_closed")["message"].as_str().unwrap().contains("admin"));
    assert_problem(&eng.note(id, "late").await.unwrap(), 409, "session_closed");
    assert_problem(&s.client.close_session(id + 100).await.unwrap(), 404, "not_found");

    // A run after the session belongs to none, and works as before.
    // ...and a closed session's list no longer holds.
    let after = run_id(&s.submit("after", &off_list, json!({})).await);
    assert_eq!(s.wait_final(after, Duration::from_secs(60)).await["status"], "done");
    let report: Value =
        serde_json::from_str(&session_cli(&s.url, &engineer, &["report", &id.to_string(), "--json"]).unwrap()).unwrap();
    assert_eq!(report["session"]["runs"], json!([during]), "{report}");
    assert_eq!(report["runs"].as_array().unwrap().iter().map(|r| r["id"].as_i64().unwrap()).collect::<Vec<_>>(), [during]);
    assert_eq!(report["scenarios"], json!([{"scenario": "during", "runs": 1, "passed": 0, "failed": 0, "other": 1}]), "{report}");
    let notes: Vec<_> = report["notes"].as_array().unwrap().iter().map(|n| n["text"].as_str().unwrap()).collect();
    assert_eq!(notes, ["cavity steady, ventilation 2 l/min\nsecond line", "flow off"]);
    let text = session_cli(&s.url, &engineer, &["report", &id.to_string()]).unwrap();
    assert!(text.contains("during") && text.contains("flow off") && text.contains("closed by admin"), "{text}");
    // The same report as one offline page: every run and note, nothing from outside the page.
    let file = dir.join("report.html");
    let said = session_cli(&s.url, &engineer, &["report", &id.to_string(), "--html", file.to_str().unwrap()]).unwrap();
    assert!(said.contains("report.html"), "{said}");
    let page = std::fs::read_to_string(&file).unwrap();
    let served = s.client.session_report_html(id).await.unwrap();
    assert_eq!((served.status, served.text()), (200, page.clone()), "the CLI writes what the server serves");
    for r in &report["runs"].as_array().unwrap()[..] {
        assert!(page.contains(&format!("id=\"run-{}\"", r["id"])), "run {} missing: {page}", r["id"]);
    }
    for n in notes {
        assert!(page.contains(n), "note {n:?} missing: {page}");
    }
    let counts = "<tr><td>during</td><td class=\"n\">1</td><td class=\"n\">0</td><td class=\"n\">0</td><td class=\"n\">1</td></tr>";
    assert!(page.contains(counts), "the per-scenario counts: {page}");
    assert_eq!(outside_references(&page), Vec::<String>::new(), "{page}");
    assert_eq!(outside_references("<img src=\"https://x/a.png\"><a href=\"#run-1\">"), ["<img", "src=\"https://x/a.png\""]);
    let list: api::SessionList = s.client.get("/api/v1/sessions").await.unwrap().parse().unwrap();
    assert_eq!(list.sessions.iter().map(|x| (x.id, x.open)).collect::<Vec<_>>(), vec![(id, false)]);
}
}

/// The emulator process serves the tunnel's conditions over Modbus/TCP: they drift, step to a
/// written setpoint, and a source that has gone away is an error, never the last value.
#[test]
fn the_emulator_serves_measured_conditions_that_step_on_demand_and_fail_when_gone() {
    use rig::conditions::{ConditionsClient, Setpoint};
    let emu = crate::support::rig::emulator(&["--conditions-port", "0"]);
    let at = std::net::SocketAddr::from((
        [127, 0, 0, 1],
        emu.conditions_port.expect("the conditions port is printed"),
    ));
    let mut c = ConditionsClient::connect(at, Duration::from_secs(2), Duration::from_secs(1)).unwrap();
    let first = c.read().unwrap();
    assert!((first.speed_m_s - 4.39).abs() < 0.05 && first.cavity_established, "{first:?}");
    let sigma = first.sigma(1000.0).unwrap();
    assert!((0.05..0.15).contains(&sigma), "σ at the default tunnel: {sigma}");
    c.set(&Setpoint { speed_m_s: 4.0, static_pressure_pa: 1500.0, cavity_pressure_pa: 536.0, cavity: true })
        .unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let stepped = loop {
        let r = c.read().unwrap();
        if (r.speed_m_s - 4.0).abs() < 0.02 {
            break r;
        }
        assert!(std::time::Instant::now() < deadline, "the speed never stepped: {r:?}");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(stepped.sequence != first.sequence, "the acquisition updates");
    drop(emu);
    assert!(c.read().is_err(), "a source that went away is an error");
}

/// A short rig run: a pitch step of 2° held for 1.5 s.
const RIG_SHORT: &str = r#"backend("rig"); record_rate(200.0); settle(0.5); pitch_to(deg(2.0)); hold(1.5);"#;
/// A rig run long enough for a note to be written while it flies: the same step held for 6 s.
const RIG_NOTED: &str = r#"backend("rig"); record_rate(200.0); settle(0.5); pitch_to(deg(2.0)); hold(6.0);"#;

/// The emulated tunnel's static and cavity pressures, Pa: σ ≈ 0.10 at 4.39 m/s.
const TUNNEL_P: (f64, f64) = (1500.0, 536.0);

/// The crew sets the tunnel to `speed_m_s` (cavity established), then watches the acquisition
/// until it reads within 2 cm/s of it (the emulator's lag and its ±1 cm/s drift), bounded.
async fn set_tunnel(at: std::net::SocketAddr, speed_m_s: f64) {
    use rig::conditions::{ConditionsClient, Setpoint};
    tokio::task::spawn_blocking(move || {
        let mut tunnel =
            ConditionsClient::connect(at, Duration::from_secs(2), Duration::from_secs(1)).unwrap();
        let (static_pressure_pa, cavity_pressure_pa) = TUNNEL_P;
        tunnel.set(&Setpoint { speed_m_s, static_pressure_pa, cavity_pressure_pa, cavity: true }).unwrap();
        let deadline = std::time::Instant::now() + crate::support::budget(Duration::from_secs(20));
        loop {
            let r = tunnel.read().unwrap();
            if (r.speed_m_s - speed_m_s).abs() < 0.02 {
                return;
            }
            assert!(std::time::Instant::now() < deadline, "the tunnel never reached {speed_m_s} m/s: {r:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    })
    .await
    .unwrap();
}

/// The number written right after `key` in `text` (e.g. `speed 3.998 m/s`).
fn figure_after(text: &str, key: &str) -> f64 {
    let rest = &text[text.find(key).unwrap_or_else(|| panic!("{key:?} in {text}")) + key.len()..];
    let end = rest.find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-')).unwrap_or(rest.len());
    rest[..end].parse().unwrap_or_else(|e| panic!("{key:?} in {text}: {e}"))
}

/// A run's finished recording in the server's data folder.
fn recording(s: &Server, id: i64) -> record::Recording {
    let file = std::fs::read_dir(s.data.join("runs").join(id.to_string()))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .unwrap_or_else(|| panic!("run {id} has a recording"));
    record::read(&file).unwrap()
}

/// The nonlinear prediction of `script` flown by `hssv run --backend nonlinear` at the given
/// speed and σ: the `/prediction` channel of its recording, as (θ°, q°/s, N, N) per sample.
fn predicted_at(dir: &std::path::Path, script: &str, speed_m_s: f64, sigma: f64) -> Vec<[f64; 4]> {
    let out = dir.join(format!("predicted-{speed_m_s}-{sigma}"));
    let _ = std::fs::remove_dir_all(&out);
    let file = dir.join("script.rhai");
    std::fs::write(&file, script).unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .arg("run")
        .arg(&file)
        .args(["--backend", "nonlinear", "--record", "all", "--out"])
        .arg(&out)
        .args(["--set", &format!("vehicle.speed={speed_m_s}"), "--set", &format!("vehicle.sigma={sigma}")])
        .current_dir(server_support::root())
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let mcap = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"));
    prediction(&record::read(mcap.expect("hssv run records")).unwrap())
}

/// A recording's `/prediction` channel as (θ°, q°/s, cavitator N, fin N) per sample.
fn prediction(rec: &record::Recording) -> Vec<[f64; 4]> {
    rec.topic("/prediction")
        .iter()
        .map(|m| ["theta_deg", "q_deg_s", "cav_n", "fin_n"].map(|k| m.value[k].as_f64().unwrap()))
        .collect()
}

/// The RMS of the difference of two predictions over the samples both have, per field.
fn rms_apart(a: &[[f64; 4]], b: &[[f64; 4]]) -> [f64; 4] {
    let n = a.len().min(b.len());
    assert!(n > 100, "{} and {} predicted samples", a.len(), b.len());
    [0, 1, 2, 3].map(|k| {
        (a[..n].iter().zip(&b[..n]).map(|(x, y)| (x[k] - y[k]).powi(2)).sum::<f64>() / n as f64).sqrt()
    })
}

server_support::both! {
/// The issue's end-to-end session against the emulator process: opened with preconditions, a
/// run refused by the gate after waiting for conditions out of band, then three rig runs in band
/// (two at the vehicle file's 4.39 m/s, one at a measured 4.33 m/s, judged against the
/// prediction at 4.33 m/s), a note during one of them, the session closed, and its report read
/// in headless Chromium: every run present, its figures drawn, no request outside the page.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_tunnel_session_flies_end_to_end_against_the_emulator_and_its_report_reads_in_chromium() {
    let emu = crate::support::rig::emulator(&["--conditions-port", "0", "--exit-after-s", "900"]);
    let port = emu.conditions_port.expect("the conditions port is printed");
    let at = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let mut lines = emu.server_config();
    lines.extend(["[rig.conditions]".into(), "host = \"127.0.0.1\"".into(), format!("port = {port}"), "period_ms = 50".into()]);
    let refs: Vec<&str> = lines.iter().map(String::as_str).collect();
    let dir = fresh_dir("sessions-end-to-end");
    let s = Server::start_in(&dir, &refs);
    let ended = |v: &Value| matches!(v["status"].as_str(), Some("done" | "cancelled" | "interrupted" | "aborted"));
    let within = crate::support::budget(Duration::from_secs(180));

    // Open, with preconditions: a wrong band is refused naming it.
    let band = json!({"speed_m_s": {"min": 4.30, "max": 4.45}, "sigma": {"min": 0.05, "max": 0.15},
        "cavity_established": true, "steady_s": 0.5, "wait_s": 2.0});
    let bad = s.post("/api/v1/sessions", &json!({"tunnel": "T-1", "vehicle": "tunnel-scale-2015", "purpose": "x",
        "preconditions": {"speed_m_s": {"min": 5.0, "max": 4.0}}})).await;
    assert!(assert_problem(&bad, 422, "invalid_session")["message"].as_str().unwrap().contains("preconditions.speed_m_s"));
    let opened = s.post("/api/v1/sessions", &json!({"tunnel": "T-1 water tunnel", "vehicle": "tunnel-scale-2015",
        "controllers": ["reference"], "crew": ["ana", "ben"], "purpose": "pitch steps at two speeds", "preconditions": band})).await;
    assert_eq!(opened.status, 201, "{}", opened.text());
    let session: api::Session = opened.parse().unwrap();
    assert_eq!(session.preconditions.as_ref().and_then(|p| p.speed_m_s).map(|b| b.max), Some(4.45));

    // Conditions out of band (the flow at 4.0 m/s): the gate waits its 2 s, then refuses with the figures.
    set_tunnel(at, 4.0).await;
    let refused = run_id(&s.submit("out-of-band", RIG_SHORT, json!({})).await);
    let r = s.wait_run(refused, within, ended).await;
    let why = r["error"].as_str().unwrap_or_default();
    assert!(r["verdict"] == "error" && why.contains("not within the preconditions for 0.5 s")
        && why.contains("is outside 4.3–4.45 m/s") && why.contains("last reading: V = "), "{r}");
    let (waited, speed) = (figure_after(why, " s in "), figure_after(why, "speed "));
    assert!(waited >= 1.95 && (speed - 4.0).abs() < 0.05, "waited {waited} s, read {speed} m/s: {why}");

    // In band at the file's speed: two runs, a note written while the second flies.
    set_tunnel(at, 4.39).await;
    let first = run_id(&s.submit("steps", RIG_SHORT, json!({})).await);
    s.wait_run(first, within, ended).await;
    let noted = run_id(&s.submit("steps", RIG_NOTED, json!({})).await);
    s.wait_run(noted, within, |v| v["status"] == "running" || ended(v)).await;
    let mut live = s.client.live(&format!("run={noted}")).await.unwrap();
    let during = s.client.note(session.id, "cavity steady, ventilation 2 l/min").await.unwrap();
    assert_eq!(during.status, 201, "{}", during.text());
    let during: api::Note = during.parse().unwrap();
    assert_eq!(during.run_id, Some(noted), "written while run {noted} flew: {during:?}");
    // Its live viewers see it as it is written.
    let deadline = tokio::time::Instant::now() + crate::support::budget(Duration::from_secs(30));
    let shown = loop {
        let m = live.next_before(deadline).await.unwrap().expect("the note reaches the run's live viewers");
        if m["type"] == "event" && m["kind"] == "note" {
            break m;
        }
    };
    assert_eq!((shown["run"].as_i64(), shown["by"].as_str(), shown["text"].as_str()), (Some(noted), Some(during.author.as_str()), Some("cavity steady, ventilation 2 l/min")), "{shown}");
    assert_eq!(shown["id"].as_i64(), Some(during.id), "{shown}");
    live.close().await;
    s.wait_run(noted, within, ended).await;

    // The crew slows the tunnel to 4.33 m/s: the third run is flown, predicted and judged there.
    set_tunnel(at, 4.33).await;
    let slower = run_id(&s.submit("steps", RIG_SHORT, json!({})).await);
    s.wait_run(slower, within, ended).await;
    let after = s.client.note(session.id, "flow off").await.unwrap();
    assert_eq!(after.parse::<api::Note>().unwrap().run_id, None, "no run flies now");
    assert_eq!(s.client.close_session(session.id).await.unwrap().status, 200);

    let mut flown = Vec::new();
    for (id, speed) in [(first, 4.39), (noted, 4.39), (slower, 4.33)] {
        let detail: api::RunDetails = s.client.get(&format!("/api/v1/runs/{id}")).await.unwrap().parse().unwrap();
        // A loaded machine may trip the rig's timing monitors; the conditions hold either way.
        let timing_trip = detail.run.status == api::RunStatus::Aborted
            && !detail.run.abort_reason.as_deref().unwrap_or_default().contains("tunnel");
        assert!(timing_trip || (detail.run.status == api::RunStatus::Done && detail.run.error.is_none()), "{detail:?}");
        let c = detail.conditions.clone().expect("the run states its conditions");
        assert!((c.start.speed_m_s - speed).abs() < 0.02, "run {id} started at {speed} m/s: {c:?}");
        assert_eq!((c.file_speed_m_s, c.file_sigma), (4.39, 0.10), "{c:?}");
        assert_eq!((c.start.cavity_established, c.start.ventilated), (Some(true), Some(true)), "{c:?}");
        let sigma = (c.start.static_pressure_pa - c.start.cavity_pressure_pa) / (0.5 * 1000.0 * c.start.speed_m_s.powi(2));
        assert!((c.start.sigma - sigma).abs() < 1e-3 * sigma, "{c:?} against {sigma}");
        // Its settings show the measured speed and σ beside the vehicle file's.
        let setting = |name: &str| detail.settings.iter().find(|x| x.name == name).cloned().unwrap_or_else(|| panic!("{name}: {:?}", detail.settings));
        let v = setting("vehicle.speed");
        assert_eq!((v.source, v.value.as_f64(), v.file_value.clone()), (api::SettingSource::Measured, Some(c.start.speed_m_s), Some(json!(4.39))), "{v:?}");
        assert_eq!(setting("vehicle.sigma").value.as_f64(), Some(c.start.sigma));
        let said: Vec<&str> = detail.events.iter().map(|e| e.message.as_str()).collect();
        assert!(said.iter().any(|m| m.contains("tunnel conditions at the start") && m.contains(&format!("predicted at V = {:.3} m/s", c.start.speed_m_s))), "{said:#?}");
        let notes: Vec<&str> = detail.notes.iter().map(|n| n.text.as_str()).collect();
        assert_eq!(notes, if id == noted { vec!["cavity steady, ventilation 2 l/min"] } else { vec![] }, "run {id}");
        flown.push((id, c, timing_trip));
    }

    // The noted run's recording holds the note as a log message of its own channel, by its
    // author, stamped when it was written.
    let notes = recording(&s, noted).topic("/notes").to_vec();
    let said: Vec<_> = notes.iter().map(|m| (m.value["name"].as_str(), m.value["message"].as_str())).collect();
    assert_eq!(said, [(Some(during.author.as_str()), Some("cavity steady, ventilation 2 l/min"))], "{notes:?}");
    // (The log time the reader gives counts from the run's t = 0, which a note written while the
    // gate waited precedes; the message's own stamp is the wall clock.)
    let stamp = &notes[0].value["timestamp"];
    let written_ms = stamp["sec"].as_i64().unwrap() * 1000 + stamp["nsec"].as_i64().unwrap() / 1_000_000;
    let stamped = server::clock::parse_time(&during.at).unwrap();
    assert_eq!(written_ms, stamped, "stamped when written ({})", during.at);

    // The slower run: its recording holds the conditions at 4.33 m/s and the vehicle as flown,
    // and its prediction is the vehicle's at the measured speed and σ, not the file's.
    let (_, c, timing_trip) = &flown[2];
    let rec = recording(&s, slower);
    let readings = rec.topic("/conditions");
    assert!(readings.len() >= 10, "{} readings", readings.len());
    assert!(readings.iter().all(|m| (m.value["speed_m_s"].as_f64().unwrap() - 4.33).abs() < 0.05), "{:?}", readings[0].value);
    let stored = prediction(&rec);
    let at_measured = predicted_at(&dir, RIG_SHORT, c.start.speed_m_s, c.start.sigma);
    let at_file = predicted_at(&dir, RIG_SHORT, 4.39, 0.10);
    let (near, far) = (rms_apart(&stored, &at_measured), rms_apart(&stored, &at_file));
    println!("stored prediction against the nonlinear model at the measured conditions {near:?}, at the file's {far:?}");
    for k in 0..4 {
        assert!(near[k] <= 0.05 * far[k], "field {k}: {near:?} from the measured conditions' prediction, {far:?} from the file's");
    }
    if !timing_trip {
        let detail: api::RunDetails = s.client.get(&format!("/api/v1/runs/{slower}")).await.unwrap().parse().unwrap();
        assert!(detail.run.verdict.is_some_and(|v| v != api::Verdict::Error), "{detail:?}");
        assert!(detail.metrics.get("fit_theta_pct").copied().flatten().is_some(), "judged against its prediction: {:?}", detail.metrics);
    }

    // The report: every run in order, each flown one with its conditions, the notes, the day's conditions.
    let report: api::SessionReport = s.client.session_report(session.id).await.unwrap().parse().unwrap();
    let all = [refused, first, noted, slower];
    assert_eq!(report.runs.iter().map(|r| r.id).collect::<Vec<_>>(), all);
    assert_eq!(report.run_conditions.iter().map(|r| r.run_id).collect::<Vec<_>>(), [first, noted, slower]);
    assert!(report.conditions.len() >= 3 && report.conditions.iter().all(|c| c.cavity_established == Some(true)), "{:?}", report.conditions);
    assert_eq!(report.notes.iter().map(|n| (n.run_id, n.text.as_str())).collect::<Vec<_>>(),
        [(Some(noted), "cavity steady, ventilation 2 l/min"), (None, "flow off")]);
    assert!(!report.session.open);
    // Each flown run's pitch against its prediction, the refused one (no recording) without.
    assert_eq!(report.figures.iter().map(|f| f.run_id).collect::<Vec<_>>(), [first, noted, slower]);
    for f in &report.figures {
        assert!(f.t_s.len() > 20 && f.theta_deg.len() == f.t_s.len() && f.predicted_theta_deg.len() == f.t_s.len(), "run {}: {} times", f.run_id, f.t_s.len());
        let last = f.theta_ref_deg.last().copied().flatten();
        assert!(last.is_some_and(|d| (d - 2.0).abs() < 1e-6), "the step to 2° in run {}: {last:?}", f.run_id);
    }
    let page = s.client.session_report_html(session.id).await.unwrap().text();
    assert_eq!(outside_references(&page), Vec::<String>::new());
    let Some((chromium, e2e)) = crate::dashboard::browser_tools() else { return };
    let (out, _) = crate::dashboard::own_artifacts("session-report");
    let ids = |v: &[i64]| v.iter().map(i64::to_string).collect::<Vec<_>>().join(",");
    let env = [
        ("REPORT_URL", format!("{}/api/v1/sessions/{}/report.html", s.url, session.id)),
        ("RUNS", ids(&all)),
        ("CONDITIONED", ids(&[first, noted, slower])),
        ("NOTES", serde_json::to_string(&["cavity steady, ventilation 2 l/min", "flow off"]).unwrap()),
    ];
    let env: Vec<(&str, &std::ffi::OsStr)> = env.iter().map(|(k, v)| (*k, v.as_ref())).collect();
    let script = e2e.with_file_name("report.mjs");
    crate::dashboard::run_node(&s, &script, &chromium, &out, &env, Duration::from_secs(120), "session report: ok");
    let pdf = std::fs::read(out.join("session-report.pdf")).unwrap();
    assert!(pdf.starts_with(b"%PDF"), "the browser prints the report to PDF");
}
}

/// A child process killed when dropped (a test's agent).
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

server_support::both! {
/// A rig agent flying a session's rig run is given the session's preconditions: its own gate
/// waits for them on its own conditions source, then refuses with the figures.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_rig_agent_flying_a_sessions_run_waits_for_its_preconditions() {
    let emu = crate::support::rig::emulator(&["--conditions-port", "0"]);
    let port = emu.conditions_port.expect("the conditions port is printed");
    let dir = fresh_dir("sessions-agent");
    let mut config = emu.server_config();
    config.extend(["[agents]".to_string(), "remote_rig = true".into(), "embedded_sims = false".into()]);
    let refs: Vec<&str> = config.iter().map(String::as_str).collect();
    let (s, _) = Server::start_auth_in(&dir, &refs);
    let token = hssv_token(&dir.join("data"), &["create", "--role", "agent", "--name", "rig-agent"]);
    // The agent's rig file: the same rig and the tunnel's acquisition, its sections at the top level.
    let mut rig_toml: Vec<String> = emu.server_config().iter().map(|l| l.replace("[rig.", "[")).collect();
    rig_toml.extend(["[conditions]".into(), "host = \"127.0.0.1\"".into(), format!("port = {port}"), "period_ms = 50".into()]);
    let rig_file = dir.join("tunnel-1.toml");
    std::fs::write(&rig_file, rig_toml.join("\n")).unwrap();
    let log = dir.join("agent.log");
    let out = std::fs::File::create(&log).unwrap();
    let _agent = Killed(
        Command::new(env!("CARGO_BIN_EXE_hssv"))
            .args(["agent", "--server", &s.url, "--name", "rig", "--work-dir"])
            .arg(dir.join("work"))
            .arg("--rig")
            .arg(&rig_file)
            .env("HSSV_TOKEN", &token)
            .stdout(std::process::Stdio::from(out.try_clone().unwrap()))
            .stderr(std::process::Stdio::from(out))
            .spawn()
            .expect("start hssv agent"),
    );
    // The tunnel runs at the file's 4.39 m/s; the session needs 4.30–4.36.
    let band = json!({"speed_m_s": {"min": 4.30, "max": 4.36}, "cavity_established": true, "wait_s": 1.0});
    let opened = s.post("/api/v1/sessions", &json!({"tunnel": "T-1", "vehicle": "tunnel-scale-2015",
        "purpose": "a rig agent's run", "preconditions": band})).await;
    assert_eq!(opened.status, 201, "{}", opened.text());
    let id = run_id(&s.submit("agent-out-of-band", RIG_SHORT, json!({})).await);
    let ended = |v: &Value| matches!(v["status"].as_str(), Some("done" | "cancelled" | "interrupted" | "aborted"));
    let r = s.wait_run(id, crate::support::budget(Duration::from_secs(180)), ended).await;
    let why = r["error"].as_str().unwrap_or_default();
    let agent_log = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(r["verdict"] == "error" && why.contains("not within the preconditions") && why.contains("is outside 4.3–4.36 m/s"),
        "{r}\nagent:\n{agent_log}");
    assert!((figure_after(why, "speed ") - 4.39).abs() < 0.05 && figure_after(why, " s in ") >= 0.95, "{why}");

    // In band, the agent flies it and reports what it measured: stored with the run and the day.
    set_tunnel(std::net::SocketAddr::from(([127, 0, 0, 1], port)), 4.33).await;
    let flown = run_id(&s.submit("agent-in-band", RIG_SHORT, json!({})).await);
    let r = s.wait_run(flown, crate::support::budget(Duration::from_secs(180)), ended).await;
    let agent_log = std::fs::read_to_string(&log).unwrap_or_default();
    let timing_trip = r["status"] == "aborted" && !r["abort_reason"].as_str().unwrap_or_default().contains("tunnel");
    assert!(timing_trip || (r["status"] == "done" && r["error"].is_null()), "{r}\nagent:\n{agent_log}");
    let detail: api::RunDetails = s.client.get(&format!("/api/v1/runs/{flown}")).await.unwrap().parse().unwrap();
    let c = detail.conditions.expect("the agent's run states its conditions");
    assert!((c.start.speed_m_s - 4.33).abs() < 0.02 && c.start.cavity_established == Some(true), "{c:?}");
    assert_eq!((c.file_speed_m_s, c.file_sigma), (4.39, 0.10), "{c:?}");
    let report: api::SessionReport = s.client.session_report(opened.parse::<api::Session>().unwrap().id).await.unwrap().parse().unwrap();
    assert_eq!(report.run_conditions.iter().map(|r| r.run_id).collect::<Vec<_>>(), [flown]);
    assert!(!report.conditions.is_empty(), "the day's record holds the agent's readings");
}
}
