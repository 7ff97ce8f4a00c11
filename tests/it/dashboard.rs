//! The dashboard against the real `hssv serve`: its JSON endpoints (series,
//! loop-analysis plots, trends, the backend filter, the static files), then the pages in
//! Debian's headless Chromium driven by playwright-core (`tests/dashboard/e2e.mjs`): log in,
//! submit the paper scenario from the editor, watch the live charts move, see the verdict,
//! open the run detail with the prediction overlay, download the MCAP; an invalid script's
//! error at its line; a viewer without submit/abort controls; the Live page's session
//! (`live.mjs`), its truth through run changes, a server restart and a slow link
//! (`truth.mjs`), and the pages read at a glance (`glance.mjs`). Screenshots are kept under
//! `target/dashboard-artifacts/`.

use crate::support::last_lines;
use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{SHORT, Server, assert_problem, hssv_token, root, run_id};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);
/// The whole browser run: a 14 s real-time run plus page loads on a loaded 2-core machine.
const BROWSER_DEADLINE: Duration = Duration::from_secs(240);

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_endpoints_serve_plot_data_and_the_page_its_files() {
    let s = Server::start("dashboard_api");
    let page = s.get("/").await;
    assert_eq!(page.status, 200);
    assert!(
        page.text().contains("/ui/app.js") && page.text().contains("uPlot.iife.min.js"),
        "{}",
        page.text()
    );
    let js = s.get("/ui/pages/live.js").await;
    assert_eq!(js.status, 200);
    assert!(js.text().contains("liveSocket"), "{}", js.text());
    let uplot = s.get("/ui/vendor/uplot/uPlot.iife.min.js").await;
    assert!(uplot.status == 200 && uplot.text().len() > 40_000, "{}", uplot.status);
    assert_problem(&s.get("/ui/nothing.js").await, 404, "not_found");

    let src = format!("{SHORT}\nexpect(\"overshoot_pct_max\", \"<\", 50.0);");
    let a = run_id(&s.submit("trend-me", &src, json!({})).await);
    let b = run_id(&s.submit("trend-me", &src, json!({"overrides": {"seed": 7}})).await);
    let nl = run_id(&s.submit("trend-me", &src, json!({"backend": "nonlinear"})).await);
    let set_src = format!("set(\"controller.outer_kp\", 3.0);\n{SHORT}");
    let scripted = run_id(&s.submit("settings", &set_src, json!({})).await);
    let swept = s.submit("settings", &format!("{SHORT}\nsweep(\"controller.outer_kp\", [1.5, 2.5]);"), json!({})).await;
    let swept = swept["runs"][1]["id"].as_i64().unwrap();
    for id in [a, b, nl, scripted, swept] {
        let r = s.wait_final(id, WAIT).await;
        assert_eq!(r["status"], "done", "{r}");
    }

    // Every setting of a run with where it came from: the script, an override, a sweep point.
    let setting = |r: &Value, name: &str| {
        r["settings"].as_array().unwrap().iter().find(|x| x["name"] == name).cloned().unwrap_or(Value::Null)
    };
    let rb = s.get(&format!("/api/v1/runs/{b}")).await.json().unwrap();
    assert_eq!(setting(&rb, "seed"), json!({"name": "seed", "value": 7, "source": "override"}), "{rb}");
    let rs = s.get(&format!("/api/v1/runs/{scripted}")).await.json().unwrap();
    assert_eq!(setting(&rs, "controller.outer_kp")["value"], 3.0, "{rs}");
    assert_eq!(setting(&rs, "controller.outer_kp")["source"], "script", "{rs}");
    assert_eq!(setting(&rs, "seed")["source"], "script", "{rs}");
    let rw = s.get(&format!("/api/v1/runs/{swept}")).await.json().unwrap();
    assert_eq!(setting(&rw, "controller.outer_kp"), json!({"name": "controller.outer_kp", "value": 2.5, "source": "sweep"}), "{rw}");

    // The CSV by default: every sample field, each predicted one right beside its measured one.
    let csv = s.get(&format!("/api/v1/runs/{a}/csv")).await;
    assert_eq!(csv.status, 200, "{}", csv.text());
    let text = csv.text();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    for f in ["theta_deg", "q_deg_s", "cav_deg", "cav_n", "fin_n"] {
        let i = header.iter().position(|h| *h == format!("/sample.{f}")).unwrap_or_else(|| panic!("{header:?}"));
        assert_eq!(header[i + 1], format!("/prediction.{f}"), "{header:?}");
    }
    assert!(!header.contains(&"/prediction.t_s"), "one time column: {header:?}");
    let row: Vec<&str> = text.lines().nth(150).unwrap().split(',').collect();
    let p = header.iter().position(|h| *h == "/prediction.theta_deg").unwrap();
    assert!(row[p].parse::<f64>().is_ok_and(f64::is_finite), "predicted θ in row 150: {row:?}");

    // Series: 1.5 s decimated to 20 Hz is 30 or 31 samples, with the prediction beside them.
    let series = s.get(&format!("/api/v1/runs/{a}/series?rate_hz=20")).await.json().unwrap();
    let t = series["sample"]["t_s"].as_array().unwrap();
    assert!((30..=31).contains(&t.len()), "{} samples", t.len());
    let dt = t[1].as_f64().unwrap() - t[0].as_f64().unwrap();
    assert!((dt - 0.05).abs() < 1e-6, "dt {dt}");
    assert_eq!(series["sample"]["theta_deg"].as_array().unwrap().len(), t.len());
    let last_ref = series["sample"]["theta_ref_deg"].as_array().unwrap().last().unwrap().as_f64().unwrap();
    assert!((last_ref - 2.0).abs() < 1e-9, "θ_ref ends at {last_ref}° (the script's 2°)");
    let pred = series["prediction"]["theta_deg"].as_array().unwrap();
    assert!(pred.len() >= 30 && pred.iter().all(Value::is_number), "{pred:?}");
    assert!(series["sample"].get("fx_counts").is_none(), "raw counts are not plot data");
    assert_problem(&s.get(&format!("/api/v1/runs/{a}/series?rate_hz=0")).await, 400, "invalid_request");
    assert_problem(&s.get(&format!("/api/v1/runs/{a}/series?rate=5")).await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/runs/999/series").await, 404, "not_found");

    // Backend filter of the runs list.
    let listed = s.get("/api/v1/runs?backend=nonlinear").await.json().unwrap();
    let ids: Vec<i64> =
        listed["runs"].as_array().unwrap().iter().map(|r| r["id"].as_i64().unwrap()).collect();
    assert_eq!(ids, vec![nl]);

    // Trends: the metric of each finished run, oldest first, and the names to choose from.
    let tr = s.get("/api/v1/trends?scenario=trend-me&metric=tracking_rms_deg").await.json().unwrap();
    let pts = tr["points"].as_array().unwrap();
    let mut ids: Vec<i64> = pts.iter().map(|p| p["run_id"].as_i64().unwrap()).collect();
    let times: Vec<&str> = pts.iter().map(|p| p["t"].as_str().unwrap()).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "oldest first: {tr}");
    ids.sort();
    assert_eq!(ids, vec![a, b, nl], "{tr}");
    let run_a = s.get(&format!("/api/v1/runs/{a}")).await.json().unwrap();
    let pa = pts.iter().find(|p| p["run_id"] == a).unwrap();
    assert_eq!(pa["value"], run_a["metrics"]["tracking_rms_deg"]);
    assert_eq!(pa["verdict"], "pass");
    assert_eq!(pa["bounds"], json!([]), "no check on tracking_rms_deg: {pa}");
    assert_eq!(tr["baseline"], Value::Null, "a server without a suite has no baseline: {tr}");
    let over = s.get("/api/v1/trends?scenario=trend-me&metric=overshoot_pct_max").await.json().unwrap();
    for p in over["points"].as_array().unwrap() {
        assert_eq!(p["bounds"], json!([{"op": "<", "value": 50.0}]), "each run's own bound: {p}");
    }
    assert!(tr["metrics"].as_array().unwrap().iter().any(|m| m == "overshoot_pct_max"), "{tr}");
    let none = s.get("/api/v1/trends?scenario=nobody&metric=tracking_rms_deg").await.json().unwrap();
    assert_eq!(none["points"], json!([]));
    assert_problem(&s.get("/api/v1/trends?metric=x").await, 400, "invalid_request");

    // Loop analysis as plot data (Fig. 11): the curves agree with the controller's report.
    let an = s.get("/api/v1/controllers/reference/analysis?points=200").await.json().unwrap();
    let f = an["freq_hz"].as_array().unwrap();
    assert!((200..=202).contains(&f.len()), "{} points", f.len());
    assert!(f.windows(2).all(|w| w[0].as_f64() < w[1].as_f64()), "frequencies increase");
    let nyquist_hz = 1.0 / (2.0 * an["report"]["sample_time_s"].as_f64().unwrap());
    assert!((f.last().unwrap().as_f64().unwrap() - nyquist_hz).abs() < 1e-9);
    let s_mag: Vec<f64> =
        an["inner"]["sensitivity"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let peak = s_mag.iter().cloned().fold(0.0, f64::max);
    let reported = an["report"]["inner"]["sensitivity_peak"].as_f64().unwrap();
    assert!(peak <= reported + 1e-9 && peak > 0.95 * reported, "plotted peak {peak} vs reported {reported}");
    let specs: Vec<&str> =
        an["spec"].as_array().unwrap().iter().map(|x| x["name"].as_str().unwrap()).collect();
    assert_eq!(specs.len(), 3, "{specs:?}");
    assert!(an["report"]["outer"]["phase_margin_deg"].is_number(), "{}", an["report"]);
    assert_problem(&s.get("/api/v1/controllers/nobody/analysis").await, 404, "not_found");
    // One display name: the controllers list names a preset as its analysis does.
    let list = s.get("/api/v1/controllers").await.json().unwrap();
    let reference = list["controllers"].as_array().unwrap().iter().find(|c| c["name"] == "reference").unwrap();
    assert_eq!(reference["display_name"], an["controller"], "{reference}");
    assert_problem(&s.get("/api/v1/controllers/reference/analysis?points=1").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/controllers/reference/analysis?vehicle=x").await, 404, "not_found");
}
}

/// `target/dashboard-artifacts`, beside the build (CARGO_TARGET_DIR when set).
fn artifacts_dir() -> PathBuf {
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| root().join("target"));
    // The PostgreSQL instance of a test runs beside the SQLite one: its own folder.
    let dir = match server_support::db() {
        server_support::Db::Sqlite => target.join("dashboard-artifacts"),
        server_support::Db::Postgres(_) => target.join("dashboard-artifacts-postgres"),
    };
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A browser script's own fresh folder `target/dashboard-NAME` (e2e.mjs's test clears
/// `dashboard-artifacts` when it starts, perhaps while another runs), and the artifacts folder
/// its screenshots are copied to at the end; each with `-postgres` on PostgreSQL.
pub(crate) fn own_artifacts(name: &str) -> (PathBuf, PathBuf) {
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| root().join("target"));
    let pg = if matches!(server_support::db(), server_support::Db::Postgres(_)) { "-postgres" } else { "" };
    let (out, shots) =
        (target.join(format!("dashboard-{name}{pg}")), target.join(format!("dashboard-artifacts{pg}")));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    (out, shots)
}

/// The browser tools, or None (a local machine without them: the test says so and skips;
/// in CI, `scripts/test-all` installs them and a missing one fails).
pub(crate) fn browser_tools() -> Option<(PathBuf, PathBuf)> {
    let chromium =
        ["/usr/bin/chromium", "/usr/bin/chromium-browser"].iter().map(PathBuf::from).find(|p| p.exists());
    let node = Command::new("node").arg("--version").output().ok().filter(|o| o.status.success());
    let dir = root().join("tests/dashboard");
    if node.is_some() && !dir.join("node_modules/playwright-core").exists() {
        let ok = Command::new("npm").args(["ci", "--no-audit", "--no-fund"]).current_dir(&dir).status();
        assert!(
            ok.is_ok_and(|s| s.success()) || std::env::var_os("CI").is_none(),
            "npm ci in tests/dashboard failed"
        );
    }
    let have = chromium.is_some() && node.is_some() && dir.join("node_modules/playwright-core").exists();
    if !have {
        crate::support::tool_missing(
            "dashboard",
            "needs /usr/bin/chromium, node and `npm ci` in tests/dashboard (playwright-core)",
        );
        return None;
    }
    Some((chromium.unwrap(), dir.join("e2e.mjs")))
}

/// Runs the browser script `script` (node, `chromium`) against `s` with `env` beside the URL,
/// the artifacts folder `out` and the browser; its output goes to `out/STEM.out` and `.err`.
/// Panics with both and the server's stderr unless it exits 0 within `deadline` and prints `ok`.
pub(crate) fn run_node(
    s: &Server,
    script: &Path,
    chromium: &Path,
    out: &Path,
    env: &[(&str, &std::ffi::OsStr)],
    deadline: Duration,
    ok: &str,
) {
    let mut child = spawn_node(s, script, chromium, out, env);
    let status = server_support::wait_child(&mut child, deadline);
    node_passed(s, script, out, status, deadline, ok);
}

/// Starts `node script` against `s` (see [`run_node`]).
fn spawn_node(
    s: &Server,
    script: &Path,
    chromium: &Path,
    out: &Path,
    env: &[(&str, &std::ffi::OsStr)],
) -> std::process::Child {
    let (log, err) = node_logs(script, out);
    let file = |p: &Path| std::fs::File::create(p).unwrap();
    Command::new("node")
        .arg(script)
        .env("HSSV_URL", &s.url)
        .env("ARTIFACTS", out)
        .env("CHROMIUM", chromium)
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(file(&log))
        .stderr(file(&err))
        .spawn()
        .expect("node starts")
}

/// Where a browser script's stdout and stderr go: `out/STEM.out` and `out/STEM.err`.
fn node_logs(script: &Path, out: &Path) -> (PathBuf, PathBuf) {
    let stem = script.file_stem().and_then(|n| n.to_str()).unwrap_or("browser");
    (out.join(format!("{stem}.out")), out.join(format!("{stem}.err")))
}

/// Panics unless the script exited 0 and printed `ok`, with what failed first (the script's
/// stderr) and the ends of its output and of the server's stderr; the whole logs stay in `out`.
fn node_passed(
    s: &Server,
    script: &Path,
    out: &Path,
    status: Option<std::process::ExitStatus>,
    deadline: Duration,
    ok: &str,
) {
    let (log, err) = node_logs(script, out);
    let printed = std::fs::read_to_string(&log).unwrap_or_default();
    println!("{printed}");
    let thrown = std::fs::read_to_string(&err).unwrap_or_default();
    let thrown: String = thrown.lines().take(12).collect::<Vec<_>>().join("\n");
    assert!(
        status.is_some_and(|st| st.success()) && printed.contains(ok),
        "{status:?} (None: still running after {deadline:?})\n{thrown}\n--- its output, last lines:\n{}\n\
         --- server stderr, last lines:\n{}\n(whole logs in {})",
        last_lines(&printed, 12),
        last_lines(&s.stderr(), 12),
        out.display()
    );
}

/// Runs the browser script against `s` with the given tokens; panics with its output on failure.
fn run_browser(s: &Server, operator_token: &str, viewer_token: &str) {
    let Some((chromium, script)) = browser_tools() else { return };
    let out = artifacts_dir();
    println!("dashboard screenshots: {}", out.display());
    let paper = root().join("scenarios/paper/fig12_tracking_and_gust.rhai");
    let env = [
        ("PAPER_SCENARIO", paper.as_os_str()),
        ("HSSV_TOKEN", operator_token.as_ref()),
        ("VIEWER_TOKEN", viewer_token.as_ref()),
    ];
    run_node(s, &script, &chromium, &out, &env, BROWSER_DEADLINE, "dashboard e2e: ok");
    let mut pages: Vec<String> = [
        "login",
        "scenarios-invalid",
        "scenarios",
        "live",
        "live-aborted",
        "runs",
        "run",
        "run-zoomed",
        "compare",
        "controllers",
        "trends",
        "trends-suite",
        "trends-one-point",
        "viewer-live",
    ]
    .map(String::from)
    .to_vec();
    // Every page at the two screen sizes (a control-room display and a phone), light and dark.
    for page in ["live", "runs", "run", "compare", "scenarios", "controllers", "trends", "campaign", "help"] {
        for size in ["1440x900", "390x844"] {
            pages.extend(["light", "dark"].map(|scheme| format!("{page}-{size}-{scheme}")));
        }
    }
    for page in pages {
        let png =
            std::fs::read(out.join(format!("{page}.png"))).unwrap_or_else(|e| panic!("{page}.png: {e}"));
        assert!(png.starts_with(b"\x89PNG"), "{page}.png is a PNG");
    }
    let csv = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(Result::ok)
        .find(|e| e.path().extension() == Some("csv".as_ref()));
    assert!(csv.is_some(), "the downloaded CSV is kept beside the screenshots");
}

/// `hssv` with `args` and the token in `HSSV_TOKEN`; its exit code and output.
fn hssv(args: &[&str], token: &str) -> (Option<i32>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).env("HSSV_TOKEN", token).output().unwrap();
    (o.status.code(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

/// The suite folder `dir/suite` (one step scenario) with its baseline, written by
/// `hssv regress --update-baseline` on this machine: the server's `[schedule]` suite, so its
/// Trends page draws the baseline and its band.
fn write_suite(dir: &Path, token: &str) -> PathBuf {
    let dir = dir.join("suite");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("step.rhai"), SUITE_STEP).unwrap();
    std::fs::write(
        dir.join("baseline.json"),
        r#"{"format": "hssv-regression-baseline", "version": 1, "scenarios": {}}"#,
    )
    .unwrap();
    let (code, out) = hssv(&["regress", dir.to_str().unwrap(), "--update-baseline"], token);
    assert_eq!(code, Some(0), "{out}");
    dir
}

const SUITE_STEP: &str = "describe(\"one 5° step and back\");\nsettle(1.0);\npitch_to(deg(5.0));  hold(2.0);\n\
                          pitch_to(deg(0.0));  hold(1.0);\nexpect(\"overshoot_pct_max\", \"<\", 200.0);\n";

/// Two nightly suites stored through `hssv regress --server`: one passing, then one where a
/// tripled outer gain moves `overshoot_pct_max` past its baseline (for the Trends page).
fn store_suites(s: &Server, dir: &Path, token: &str) {
    let d = dir.to_str().unwrap();
    let (code, out) = hssv(&["regress", d, "--server", &s.url], token);
    assert_eq!(code, Some(0), "{out}");
    let worse = SUITE_STEP.replace("settle(1.0);", "set(\"controller.outer_kp\", 6.0);\nsettle(1.0);");
    std::fs::write(dir.join("step.rhai"), worse).unwrap();
    let (code, out) = hssv(&["regress", d, "--server", &s.url], token);
    assert_eq!(code, Some(1), "{out}");
}

server_support::both! {
/// With auth on: the operator signs in with its token; a viewer's token shows no controls.
/// The server keeps a `[schedule]` suite (on the test clock, so it never fires by itself)
/// whose baseline the Trends page draws.
#[test]
fn the_dashboard_drives_a_run_from_the_editor_to_its_recording_in_chromium() {
    let dir = server_support::fresh_dir("dashboard_browser");
    let suite = write_suite(&dir, "");
    let cfg = [
        "test_clock = true".to_string(),
        "[schedule]".into(),
        "cron = \"0 2 * * *\"".into(),
        format!("suite = {:?}", suite.to_str().unwrap()),
    ];
    let (s, operator) = Server::start_auth_in(&dir, &cfg.iter().map(String::as_str).collect::<Vec<_>>());
    let viewer = hssv_token(&s.data, &["create", "--role", "viewer", "--name", "wall-display"]);
    store_suites(&s, &suite, &operator);
    run_browser(&s, &operator, &viewer);
}
}

server_support::both! {
/// The Live page of a tunnel session in Chromium (`tests/dashboard/live.mjs`): a late joiner
/// and a reload get the run from t ≈ 0 with its events; pause, scrub and a linked zoom hold
/// the view while data arrives; a viewer sees no Validate, submit or abort; an engineer may
/// abort its own run only; the confirmation prompt names the run and the reason reaches the banner
/// and the stored events. Screenshots `live-*.png` at 1440×900 and 390×844.
#[test]
fn the_live_page_keeps_a_sessions_picture_through_joins_pauses_and_aborts_in_chromium() {
    let dir = server_support::fresh_dir("dashboard_live");
    let (s, operator) = Server::start_auth_in(&dir, &["sim_slots = 2"]);
    let viewer = hssv_token(&s.data, &["create", "--role", "viewer", "--name", "wall-display"]);
    let engineer = hssv_token(&s.data, &["create", "--role", "engineer", "--name", "eng-ann"]);
    let Some((chromium, e2e)) = browser_tools() else { return };
    let script = e2e.with_file_name("live.mjs");
    let (out, shots) = own_artifacts("live");
    let env = [
        ("HSSV_TOKEN", operator.as_ref()),
        ("VIEWER_TOKEN", viewer.as_ref()),
        ("ENGINEER_TOKEN", engineer.as_ref()),
    ];
    // About 90 s alone; several minutes on a loaded 2-core machine.
    run_node(&s, &script, &chromium, &out, &env, Duration::from_secs(420), "dashboard live: ok");
    for page in ["live-1440x900", "live-390x844", "live-viewer-390x844", "live-aborted-1440x900"] {
        let png =
            std::fs::read(out.join(format!("{page}.png"))).unwrap_or_else(|e| panic!("{page}.png: {e}"));
        assert!(png.starts_with(b"\x89PNG"), "{page}.png is a PNG");
        std::fs::create_dir_all(&shots).unwrap();
        std::fs::write(shots.join(format!("{page}.png")), png).unwrap();
    }
}
}

server_support::both! {
/// The Live page tells only what the server says (`tests/dashboard/truth.mjs`): moving to the
/// next run blanks every readout and legend; a run that ended before the page reached it shows
/// its data and its run detail's link; a server restart under the page (SIGTERM, then the same
/// address again: the script asks for it with `restart.request`, this answers with
/// `restart.done`) shows the run interrupted with its banner and no abort; on a throttled link
/// the page says how far behind live it is and shows the run's end from the server.
#[test]
fn the_live_page_shows_the_servers_truth_through_run_changes_restarts_and_a_slow_link_in_chromium() {
    let dir = server_support::fresh_dir("dashboard_truth");
    let cfg = ["sim_slots = 2", "shutdown_grace_s = 0.0"];
    let (mut s, operator) = Server::start_auth_in(&dir, &cfg);
    let Some((chromium, e2e)) = browser_tools() else { return };
    let script = e2e.with_file_name("truth.mjs");
    let (out, shots) = own_artifacts("truth");
    let env = [("HSSV_TOKEN", operator.as_ref())];
    let mut child = spawn_node(&s, &script, &chromium, &out, &env);
    // About 2 min alone; several minutes on a loaded 2-core machine.
    let deadline = Duration::from_secs(480);
    let until = std::time::Instant::now() + deadline;
    let bind = s.url.trim_start_matches("http://").to_string();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break Some(st);
        }
        if std::time::Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        if std::fs::remove_file(out.join("restart.request")).is_ok() {
            s.terminate(Duration::from_secs(60));
            // Down for longer than the page's reconnect interval (2 s), as a restart on a loaded
            // machine may be: the page's attempts in between fail, and that is no page error.
            std::thread::sleep(Duration::from_secs(5));
            s = Server::start_bound(&dir, &cfg, &bind, true).0;
            std::fs::write(out.join("restart.done"), "").unwrap();
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    node_passed(&s, &script, &out, status, deadline, "dashboard truth: ok");
    std::fs::create_dir_all(&shots).unwrap();
    for page in [
        "truth-next-run-1440x900",
        "truth-ended-390x844",
        "truth-interrupted-1440x900",
        "truth-interrupted-390x844",
        "truth-behind-1440x900",
        "truth-behind-ended-1440x900",
    ] {
        let png =
            std::fs::read(out.join(format!("{page}.png"))).unwrap_or_else(|e| panic!("{page}.png: {e}"));
        assert!(png.starts_with(b"\x89PNG"), "{page}.png is a PNG");
        std::fs::write(shots.join(format!("{page}.png")), png).unwrap();
    }
}
}

server_support::both! {
/// The dashboard reads at a glance (`tests/dashboard/glance.mjs`): metrics as words with units
/// and numbers by magnitude, legends to their axis with filled swatches, segment labels that
/// never overlap, the Live page's five charts on one 1440×900 screen (or fewer, taller ones),
/// a real-time loop's timing past the server's `[rig.limits]` in red on Live and the run detail,
/// and tabbing through the Scenarios page never editing the script; the run detail and
/// Scenarios at both sizes, light and dark (`glance-*.png`).
#[test]
fn the_dashboard_reads_at_a_glance_in_chromium() {
    let dir = server_support::fresh_dir("dashboard_glance");
    // A rig the test never flies, with a deadline no loop meets: the loop-timing colours.
    let rig = [
        "[rig]",
        "name = \"glance-rig\"",
        "[rig.transducer]",
        "host = \"127.0.0.1\"",
        "bind = \"127.0.0.1:0\"",
        "[rig.link]",
        "host = \"127.0.0.1\"",
        "port = 9",
        "bind = \"127.0.0.1:0\"",
        "[rig.limits]",
        "max_late_ms = 0.001",
    ];
    let (s, operator) = Server::start_auth_in(&dir, &rig);
    let Some((chromium, e2e)) = browser_tools() else { return };
    let script = e2e.with_file_name("glance.mjs");
    let (out, shots) = own_artifacts("glance");
    let env = [("HSSV_TOKEN", operator.as_ref())];
    run_node(&s, &script, &chromium, &out, &env, Duration::from_secs(300), "dashboard glance: ok");
    std::fs::create_dir_all(&shots).unwrap();
    for page in ["run", "scenarios"] {
        for size in ["1440x900", "390x844"] {
            for scheme in ["light", "dark"] {
                let name = format!("glance-{page}-{size}-{scheme}.png");
                let png = std::fs::read(out.join(&name)).unwrap_or_else(|e| panic!("{name}: {e}"));
                assert!(png.starts_with(b"\x89PNG"), "{name} is a PNG");
                std::fs::write(shots.join(&name), png).unwrap();
            }
        }
    }
    for name in [
        "glance-live-1440x900-five.png",
        "glance-live-1440x900-three.png",
        "glance-live-loop-timing-1440x900.png",
        "glance-run-loop-timing-1440x900.png",
    ] {
        let png = std::fs::read(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(png.starts_with(b"\x89PNG"), "{name} is a PNG");
        std::fs::write(shots.join(name), png).unwrap();
    }
}
}
