//! The `hssv serve`, `hssv submit` and `hssv runs` commands; `src/main.rs` parses the
//! arguments and calls these. Each builds its own Tokio runtime.

use crate::exit::{self, CommandError};
use api::enums::Verdict;
use client::{Client, Reply};
use serde_json::{Value, json};
use server::config::Config;
use server::store::RunStatus;
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::PathBuf;

/// The server `submit` and `runs` talk to when neither `--server` nor `HSSV_SERVER` says.
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:8080";

/// Exit code of a run that passed.
pub const EXIT_PASS: u8 = exit::PASS;
/// Exit code of a run that failed (or was inconclusive).
pub const EXIT_FAIL: u8 = exit::FAIL;
/// Exit code of a run that errored or did not finish.
pub const EXIT_ERROR: u8 = exit::BAD_INPUT;

/// `hssv serve` options; unset ones come from the file or the defaults.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct ServeArgs {
    /// A TOML configuration file (bind, data, sim_slots, body_limit_bytes, scenario_lib, …).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Address to listen on (default 127.0.0.1:8080; port 0 picks a free one).
    #[arg(long)]
    pub bind: Option<String>,
    /// Folder of the database and the recordings (default ./data).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The store: postgres://USER@HOST:PORT/DB (a lab's shared database) or sqlite:PATH
    /// (default: SQLite in the data folder, or the config's `[database] url`).
    #[arg(long)]
    pub database: Option<String>,
    /// Serve without API tokens, everyone an operator (refused unless --bind is loopback).
    #[arg(long)]
    pub no_auth: bool,
    /// How log lines are written to stderr: text for a person, json (one object per event,
    /// the request and run spans as fields) for Loki or Elasticsearch (default: the config's
    /// `[log] format`, else text). HSSV_LOG filters them (e.g. debug).
    #[arg(long, value_enum, value_name = "FORMAT")]
    pub log_format: Option<server::logging::LogFormat>,
}

fn runtime() -> Result<tokio::runtime::Runtime, CommandError> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| CommandError::Environment(format!("cannot start: {e}")))
}

/// The server a client command talks to: the flag, else `HSSV_SERVER`, else the default.
pub fn server_url(flag: Option<String>) -> String {
    flag.or_else(|| std::env::var("HSSV_SERVER").ok().filter(|s| !s.is_empty()))
        .unwrap_or_else(|| DEFAULT_SERVER.into())
}

/// Runs the server until Ctrl-C or SIGTERM. The first line on stdout is
/// `listening on http://ADDR` (the real port when `--bind` asked for port 0).
pub fn serve(args: ServeArgs) -> Result<(), CommandError> {
    let mut cfg = config_of(args.config.as_deref(), args.data, args.database)?;
    if let Some(b) = args.bind {
        cfg.bind = b;
    }
    cfg.no_auth |= args.no_auth;
    server::logging::init(args.log_format.unwrap_or(cfg.log.format))
        .map_err(|e| CommandError::Input(e.to_string()))?;
    runtime()?.block_on(async move {
        let running = server::start(cfg).await?;
        let mut out = std::io::stdout();
        let _ = writeln!(out, "listening on http://{}", running.addr);
        let _ = out.flush();
        Ok(running.wait().await?)
    })
}

/// `hssv submit` options.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct SubmitArgs {
    /// The scenario (.rhai) file; its stem names the scenario on the server.
    pub file: PathBuf,
    /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
    #[arg(long)]
    pub server: Option<String>,
    /// Backend instead of the script's backend(...).
    #[arg(long, value_enum)]
    pub backend: Option<api::enums::Backend>,
    /// Override a parameter, e.g. --set controller.outer_kp=2.5 (repeatable); the value is
    /// read as JSON when it parses, else as text.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// Follow the runs and print the verdict.
    #[arg(long)]
    pub watch: bool,
    /// Higher runs first (FIFO within a priority).
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub priority: i64,
    /// Publish live telemetry at wall-clock pace.
    #[arg(long)]
    pub realtime: bool,
    /// Which runs keep their recording on the server (default: the script's record(...);
    /// all, or for a sweep of more than 100 points its failures and first point).
    #[arg(long, value_enum, value_name = "POLICY")]
    pub record: Option<plan::RecordPolicy>,
}

/// The exit code a finished run's status and verdict stand for (an unknown one, as the
/// server spelled it, is an error).
pub fn exit_code(status: Option<RunStatus>, verdict: Option<Verdict>) -> u8 {
    match (status, verdict) {
        (Some(RunStatus::Done), Some(Verdict::Pass)) => EXIT_PASS,
        (Some(RunStatus::Done), Some(Verdict::Fail | Verdict::Inconclusive)) => EXIT_FAIL,
        _ => EXIT_ERROR,
    }
}

/// [`exit_code`] of the status and verdict as the API spells them.
fn exit_code_of(status: &str, verdict: Option<&str>) -> u8 {
    exit_code(RunStatus::parse(status), verdict.and_then(Verdict::parse))
}

fn parse_set(items: &[String]) -> Result<BTreeMap<String, Value>, String> {
    let mut out = BTreeMap::new();
    for item in items {
        let (k, v) = item.split_once('=').ok_or_else(|| format!("--set {item}: write name=value"))?;
        let k = k.trim();
        if k.is_empty() {
            return Err(format!("--set {item}: the name is empty"));
        }
        let value = serde_json::from_str(v.trim()).unwrap_or_else(|_| Value::String(v.to_string()));
        out.insert(k.to_string(), value);
    }
    Ok(out)
}

/// Submits a scenario file; with `watch`, follows its runs and returns the exit code of
/// the worst verdict (0 pass, 1 fail, 2 error). Messages go to stderr, results to stdout.
pub fn submit(args: SubmitArgs) -> Result<u8, CommandError> {
    runtime()?.block_on(submit_async(args))
}

async fn submit_async(args: SubmitArgs) -> Result<u8, CommandError> {
    let source = std::fs::read_to_string(&args.file).map_err(|e| format!("{}: {e}", args.file.display()))?;
    let name = args.file.file_stem().map_or("inline".into(), |s| s.to_string_lossy().into_owned());
    let overrides = parse_set(&args.set)?;
    let client = Client::new(&server_url(args.server.clone()))?;
    let mut req = json!({"source": source, "name": name, "overrides": overrides, "priority": args.priority});
    if let Some(b) = &args.backend {
        req["backend"] = json!(b);
    }
    if let Some(r) = args.record {
        req["record"] = json!(r.name());
    }
    if args.realtime {
        req["realtime"] = json!(true);
    }
    let reply = client.post_json("/api/v1/runs", &req).await?;
    if reply.status != 201 {
        return Err(CommandError::answer(
            reply.status,
            format!("{}: {}", args.file.display(), reply.problem()),
        ));
    }
    let v = reply.json()?;
    let ids: Vec<i64> = v["runs"].as_array().into_iter().flatten().filter_map(|r| r["id"].as_i64()).collect();
    let scenario = format!("{} v{}", v["scenario"]["name"].as_str().unwrap_or("?"), v["scenario"]["version"]);
    match v["campaign"]["id"].as_i64() {
        Some(c) => println!("campaign {c}: {} runs of {scenario} queued on {}", ids.len(), client.url()),
        None => {
            println!("run {} of {scenario} queued on {}", ids.first().copied().unwrap_or(0), client.url())
        }
    }
    if !args.watch {
        return Ok(EXIT_PASS);
    }
    let duration = v["plan"]["duration_s"].as_f64().unwrap_or(0.0);
    match v["campaign"]["id"].as_i64() {
        Some(c) => watch_campaign(&client, c, ids.len()).await,
        None => watch(&client, &ids, duration).await,
    }
}

/// Attempts of one request answered 429 before `--watch` gives up.
const RATE_LIMITED_TRIES: u32 = 30;
/// The longest wait between two attempts, s.
const BACKOFF_MAX_S: f64 = 30.0;

/// GET `path` as JSON; a 429 is waited out (its `Retry-After`, else a doubling backoff) and
/// tried again, any other failure is an error naming `what`.
async fn get_json(client: &Client, path: &str, what: &str) -> Result<Value, CommandError> {
    let mut backoff = 0.5_f64;
    for _ in 0..RATE_LIMITED_TRIES {
        let r = client.get(path).await?;
        match r.status {
            200 => return Ok(r.json()?),
            429 => {
                let wait = r
                    .header("retry-after")
                    .and_then(|h| h.trim().parse::<f64>().ok())
                    .filter(|w| w.is_finite() && *w >= 0.0)
                    .unwrap_or(backoff)
                    .clamp(0.05, BACKOFF_MAX_S);
                backoff = (backoff * 2.0).min(BACKOFF_MAX_S);
                tokio::time::sleep(std::time::Duration::from_secs_f64(wait)).await;
            }
            _ => return Err(CommandError::answer(r.status, format!("{what}: {}", r.problem()))),
        }
    }
    Err(CommandError::Environment(format!(
        "{what}: still rate limited (429) after {RATE_LIMITED_TRIES} attempts"
    )))
}

async fn run_state(client: &Client, id: i64) -> Result<Value, CommandError> {
    get_json(client, &format!("/api/v1/runs/{id}"), &format!("run {id}")).await
}

/// Follows a sweep as one campaign: the live status stream for progress, and the campaign
/// itself (one request, polled with a growing interval and whenever the stream says a run
/// ended) for when every run has ended. Exits by the campaign's verdict, which its campaign
/// checks decide when the script has them: 0 pass, 1 fail or inconclusive, 2 otherwise.
async fn watch_campaign(client: &Client, campaign: i64, total: usize) -> Result<u8, CommandError> {
    use std::time::Duration;
    let gone = |m: &str| CommandError::Environment(m.to_string());
    let mut live = client.live("status=true").await?;
    loop {
        match live.next().await? {
            Some(m) if m["type"] == "subscribed" => break,
            Some(m) if m["type"] == "error" => return Err(gone(&format!("live: {}", m["message"]))),
            Some(_) => {}
            None => return Err(gone("the server closed the live connection")),
        }
    }
    let path = format!("/api/v1/campaigns/{campaign}");
    let what = format!("campaign {campaign}");
    let mut every = Duration::from_millis(500);
    let mut seen = 0usize;
    let mut unjudged = 0;
    let c = loop {
        // Subscribed first, then read: no run can end unseen between the two.
        let c = get_json(client, &path, &what).await?;
        // The verdict is final once the statistics are stored, a moment after the last run
        // ended (a campaign from before they were kept never gets them: a few polls suffice).
        if c["verdict"].is_string() {
            if c["judged"] == true || unjudged >= 3 {
                break c;
            }
            unjudged += 1;
        }
        let mut ended = false;
        let deadline = tokio::time::Instant::now() + every;
        while let Ok(next) = tokio::time::timeout_at(deadline, live.next()).await {
            let Some(m) = next? else { return Err(gone("the server closed the live connection")) };
            if m["type"] == "status"
                && m["campaign"] == campaign
                && RunStatus::is_final_text(m["status"].as_str().unwrap_or(""))
            {
                seen += 1;
                eprintln!(
                    "[{}/{total}] run {}: {}{}",
                    seen.min(total),
                    m["run"],
                    m["status"].as_str().unwrap_or(""),
                    m["verdict"].as_str().map(|v| format!(", verdict {v}")).unwrap_or_default()
                );
                ended = true;
            }
        }
        // Poll again soon after runs ended, otherwise less and less often.
        every = if ended || c["verdict"].is_string() {
            Duration::from_millis(500)
        } else {
            (every * 2).min(Duration::from_secs(10))
        };
    };
    live.close().await;
    let counts: Vec<String> =
        c["by_verdict"].as_object().into_iter().flatten().map(|(k, n)| format!("{k} {n}")).collect();
    let verdict = c["verdict"].as_str().unwrap_or("error");
    println!("campaign {campaign}: {total} runs: {}; verdict {verdict}", counts.join(", "));
    Ok(exit_code(Some(RunStatus::Done), Verdict::parse(verdict)))
}

/// Follows runs until all have ended, printing progress; returns the worst exit code.
async fn watch(client: &Client, ids: &[i64], duration: f64) -> Result<u8, CommandError> {
    let gone = |m: &str| CommandError::Environment(m.to_string());
    let single = ids.len() == 1;
    let query = if single { format!("status=true&run={}&rate_hz=1", ids[0]) } else { "status=true".into() };
    let mut live = client.live(&query).await?;
    let want_acks = if single { 2 } else { 1 };
    let mut acks = 0;
    let mut early = Vec::new();
    while acks < want_acks {
        match live.next().await? {
            Some(m) if m["type"] == "subscribed" => acks += 1,
            Some(m) if m["type"] == "error" => return Err(format!("live: {}", m["message"]).into()),
            Some(m) => early.push(m),
            None => return Err(gone("the server closed the live connection")),
        }
    }
    // Subscribed first, then read the state: no status change can fall between the two.
    let mut pending: BTreeSet<i64> = ids.iter().copied().collect();
    let mut results: BTreeMap<i64, (String, Option<String>)> = BTreeMap::new();
    for &id in ids {
        let r = run_state(client, id).await?;
        let status = r["status"].as_str().unwrap_or("").to_string();
        if RunStatus::is_final_text(&status) {
            pending.remove(&id);
            results.insert(id, (status, r["verdict"].as_str().map(String::from)));
        }
    }
    let total = ids.len();
    let mut queue_msgs = early.into_iter();
    while !pending.is_empty() {
        let m = match queue_msgs.next() {
            Some(m) => m,
            None => match live.next().await? {
                Some(m) => m,
                None => return Err(gone("the server closed the live connection before the runs ended")),
            },
        };
        match m["type"].as_str() {
            Some("status") => {
                let Some(id) = m["run"].as_i64().filter(|id| pending.contains(id)) else { continue };
                let status = m["status"].as_str().unwrap_or("").to_string();
                let verdict = m["verdict"].as_str().map(String::from);
                if RunStatus::is_final_text(&status) {
                    pending.remove(&id);
                    if !single {
                        eprintln!(
                            "[{}/{total}] run {id}: {status}{}",
                            total - pending.len(),
                            verdict.as_deref().map(|v| format!(", verdict {v}")).unwrap_or_default()
                        );
                    }
                    results.insert(id, (status, verdict));
                } else if single {
                    eprintln!("run {id}: {status}");
                }
            }
            Some("telemetry") if single => {
                let t = m["t"].as_f64().unwrap_or(0.0);
                eprintln!(
                    "  t = {t:6.1} s / {duration:.1} s   θ = {:+.2}°",
                    m["theta_deg"].as_f64().unwrap_or(f64::NAN)
                );
            }
            _ => {}
        }
    }
    live.close().await;
    let mut worst = EXIT_PASS;
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for (status, verdict) in results.values() {
        worst = worst.max(exit_code_of(status, verdict.as_deref()));
        *counts.entry(verdict.clone().unwrap_or_else(|| status.clone())).or_default() += 1;
    }
    // A run that errored because its rig or folder could not be reached is the environment's.
    for (id, (_, verdict)) in &results {
        if worst < exit::ENVIRONMENT && verdict.as_deref() == Some(Verdict::Error.as_str()) {
            let r = run_state(client, *id).await?;
            if r["error_class"].as_str().and_then(api::ErrorClass::parse)
                == Some(api::ErrorClass::Environment)
            {
                worst = exit::ENVIRONMENT;
            }
        }
    }
    if single {
        let r = run_state(client, ids[0]).await?;
        println!("{}", show_text(&r));
    } else {
        let summary: Vec<String> = counts.iter().map(|(k, n)| format!("{k} {n}")).collect();
        println!("{total} runs: {}", summary.join(", "));
    }
    Ok(worst)
}

/// `hssv runs` subcommands.
#[derive(Clone, Debug, clap::Subcommand)]
pub enum RunsArgs {
    /// Runs, newest first, with optional filters.
    List {
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// Only runs in this status.
        #[arg(long, value_enum)]
        status: Option<RunStatus>,
        /// Only runs with this verdict.
        #[arg(long, value_enum)]
        verdict: Option<api::enums::Verdict>,
        /// Only the runs of this campaign (a sweep's id).
        #[arg(long)]
        campaign: Option<i64>,
        /// Only the runs of this stored scenario (its id).
        #[arg(long)]
        scenario: Option<i64>,
        /// At most this many runs.
        #[arg(long, default_value_t = 50)]
        limit: i64,
        /// Print the API's JSON page instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// One run: status, verdict, checks, metrics, recording.
    Show {
        /// The run's id.
        id: i64,
        /// The server (default $HSSV_SERVER or http://127.0.0.1:8080).
        #[arg(long)]
        server: Option<String>,
        /// Print the API's JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// Runs `hssv runs list|show`; the text (or JSON) to print, or the error.
pub fn runs(args: RunsArgs) -> Result<String, CommandError> {
    runtime()?.block_on(async move {
        match args {
            RunsArgs::List { server, status, verdict, campaign, scenario, limit, json } => {
                let client = Client::new(&server_url(server))?;
                let mut q = vec![format!("limit={limit}")];
                let status = status.map(RunStatus::as_str);
                for (k, v) in [("status", status), ("verdict", verdict.map(api::enums::Verdict::as_str))] {
                    if let Some(v) = v {
                        q.push(format!("{k}={v}"));
                    }
                }
                for (k, v) in [("campaign", campaign), ("scenario", scenario)] {
                    if let Some(v) = v {
                        q.push(format!("{k}={v}"));
                    }
                }
                let r = ok(client.get(&format!("/api/v1/runs?{}", q.join("&"))).await?)?;
                let v = r.json()?;
                Ok(if json { pretty(&v) } else { list_text(&v) })
            }
            RunsArgs::Show { server, id, json } => {
                let client = Client::new(&server_url(server))?;
                let v = ok(client.get(&format!("/api/v1/runs/{id}")).await?)?.json()?;
                Ok(if json { pretty(&v) } else { show_text(&v) })
            }
        }
    })
}

fn ok(r: Reply) -> Result<Reply, CommandError> {
    if (200..300).contains(&r.status) { Ok(r) } else { Err(CommandError::answer(r.status, r.problem())) }
}

fn pretty(v: &Value) -> String {
    serde_json::to_string_pretty(v).unwrap_or_default()
}

fn s(v: &Value) -> String {
    match v {
        Value::Null => "-".into(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn list_text(v: &Value) -> String {
    let mut out = format!(
        "{:>6}  {:<11}  {:<12}  {:<28}  {:<9}  {:<10}  {}\n",
        "ID", "STATUS", "VERDICT", "SCENARIO", "BACKEND", "CAMPAIGN", "SUBMITTED"
    );
    for r in v["runs"].as_array().into_iter().flatten() {
        let scenario = format!("{} v{}", s(&r["scenario"]["name"]), s(&r["scenario"]["version"]));
        let campaign = match r["campaign_id"].as_i64() {
            Some(c) => format!("{c}#{}", s(&r["sweep_index"])),
            None => "-".into(),
        };
        out.push_str(&format!(
            "{:>6}  {:<11}  {:<12}  {:<28}  {:<9}  {:<10}  {}\n",
            s(&r["id"]),
            s(&r["status"]),
            s(&r["verdict"]),
            scenario,
            s(&r["backend"]),
            campaign,
            s(&r["submitted_at"])
        ));
    }
    out.push_str(&format!("{} of {} runs", v["runs"].as_array().map_or(0, Vec::len), s(&v["total"])));
    out
}

/// A run for a person: what ran, how it ended, its checks and metrics.
pub fn show_text(r: &Value) -> String {
    let mut out = format!(
        "run {}  {} v{}  {}  verdict {}\n",
        s(&r["id"]),
        s(&r["scenario"]["name"]),
        s(&r["scenario"]["version"]),
        s(&r["status"]),
        s(&r["verdict"])
    );
    out.push_str(&format!(
        "  backend {}  vehicle {}  controller {} ({})  seed {}\n",
        s(&r["backend"]),
        s(&r["vehicle"]),
        s(&r["controller"]),
        s(&r["controller_hash"]),
        s(&r["seed"])
    ));
    if let Some(c) = r["campaign_id"].as_i64() {
        out.push_str(&format!("  campaign {c}, point {}  {}\n", s(&r["sweep_index"]), r["params"]));
    }
    out.push_str(&format!(
        "  submitted {}  started {}  finished {}\n",
        s(&r["submitted_at"]),
        s(&r["started_at"]),
        s(&r["finished_at"])
    ));
    if let Some(e) = r["error"].as_str() {
        out.push_str(&format!("  error: {e}\n"));
    }
    let checks = r["checks"].as_array().cloned().unwrap_or_default();
    if !checks.is_empty() {
        out.push_str("checks\n");
        for c in &checks {
            out.push_str(&format!(
                "  {:<12} {}  (measured {}, bound {}){}\n",
                s(&c["verdict"]),
                s(&c["name"]),
                s(&c["measured"]),
                s(&c["bound"]),
                c["at"].as_str().map(|a| format!(" at {a}")).unwrap_or_default()
            ));
        }
    }
    if let Some(m) = r["metrics"].as_object().filter(|m| !m.is_empty()) {
        out.push_str("metrics\n");
        for (k, v) in m {
            out.push_str(&format!("  {k:<32} {}\n", s(v)));
        }
    }
    if r["artifact"].is_object() {
        out.push_str(&format!(
            "recording {} ({} bytes{})\n",
            s(&r["artifact"]["url"]),
            s(&r["artifact"]["bytes"]),
            if r["artifact"]["complete"] == false { ", partial" } else { "" }
        ));
    }
    out.trim_end().to_string()
}

/// The configuration file (or the defaults) with `--data` applied.
fn config_of(
    file: Option<&std::path::Path>,
    data: Option<PathBuf>,
    database: Option<String>,
) -> Result<Config, CommandError> {
    let mut cfg = match file {
        Some(p) => Config::from_file(p).map_err(|e| CommandError::Input(e.to_string()))?,
        None => Config::default(),
    };
    if let Some(d) = data {
        cfg.data = d;
    }
    if database.is_some() {
        cfg.database.url = database;
    }
    Ok(cfg)
}

/// Where `hssv token` finds the database: the server's config file and data folder.
#[derive(Clone, Debug, clap::Args)]
pub struct DataArgs {
    /// The server's TOML configuration file (its `data` folder).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Folder of the database (default ./data, or the config's).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The server's database URL when it is not the data folder's SQLite file (postgres://…).
    #[arg(long)]
    pub database: Option<String>,
}

/// `hssv token` subcommands; each works on the data folder, whether a server runs on it or not.
#[derive(Clone, Debug, clap::Subcommand)]
pub enum TokenArgs {
    /// A new token for a role, printed once on stdout (only its hash is stored).
    Create {
        /// agent (the agent protocol only), viewer (reads), engineer (also queues and cancels
        /// its own runs), operator (also the rig, any run, tokens).
        #[arg(long, value_enum)]
        role: server::auth::Role,
        /// A name for the token (default ROLE-XXXXXX); runs it queues are owned by it.
        #[arg(long)]
        name: Option<String>,
        #[command(flatten)]
        at: DataArgs,
    },
    /// Every token: name, role, created, last used, revoked (never the tokens themselves).
    List {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        at: DataArgs,
    },
    /// Revoke a live token by name or id; it is refused from the next request on.
    Revoke {
        /// The token's name or id.
        name: String,
        #[command(flatten)]
        at: DataArgs,
    },
}

async fn open_store(
    config: Option<&std::path::Path>,
    data: Option<PathBuf>,
    database: Option<String>,
) -> Result<server::store::Store, CommandError> {
    let cfg = config_of(config, data, database)?;
    let location = cfg.db_location()?;
    if matches!(location, server::store::Location::Sqlite(_)) {
        std::fs::create_dir_all(&cfg.data)
            .map_err(|e| CommandError::Environment(format!("data folder {}: {e}", cfg.data.display())))?;
    }
    Ok(server::store::Store::open_at(&location).await?)
}

/// Runs `hssv token create|list|revoke`; the text to print, or the error.
pub fn token(args: TokenArgs) -> Result<String, CommandError> {
    runtime()?.block_on(async move {
        let out = match args {
            TokenArgs::Create { role, name, at } => {
                let store = open_store(at.config.as_deref(), at.data, at.database).await?;
                let made = server::auth::create_token(&store, role, name.as_deref()).await;
                store.close().await;
                let (row, token) = made.map_err(|e| CommandError::answer(e.status.as_u16(), e.message))?;
                eprintln!(
                    "token '{}' ({}) created; it is shown only now: give it as HSSV_TOKEN or \
                     'Authorization: Bearer <token>'",
                    row.name, row.role
                );
                token
            }
            TokenArgs::List { json, at } => {
                let store = open_store(at.config.as_deref(), at.data, at.database).await?;
                let rows = store.tokens().await;
                store.close().await;
                let rows = rows?;
                if json {
                    let v: Vec<Value> = rows
                        .iter()
                        .map(|t| serde_json::to_value(server::views::token(t)).unwrap_or_default())
                        .collect();
                    pretty(&Value::Array(v))
                } else {
                    let mut out = format!(
                        "{:>4}  {:<24}  {:<9}  {:<20}  {:<20}  {}\n",
                        "ID", "NAME", "ROLE", "CREATED", "LAST USED", "REVOKED"
                    );
                    for t in &rows {
                        let time = |ms: Option<i64>| ms.map_or("-".to_string(), server::clock::rfc3339);
                        out.push_str(&format!(
                            "{:>4}  {:<24}  {:<9}  {:<20}  {:<20}  {}\n",
                            t.id,
                            t.name,
                            t.role,
                            time(Some(t.created_at)),
                            time(t.last_used_at),
                            time(t.revoked_at)
                        ));
                    }
                    out.push_str(&format!(
                        "{} tokens, {} live",
                        rows.len(),
                        rows.iter().filter(|t| t.revoked_at.is_none()).count()
                    ));
                    out
                }
            }
            TokenArgs::Revoke { name, at } => {
                let store = open_store(at.config.as_deref(), at.data, at.database).await?;
                let row = store.revoke_token(&name, server::clock::now_ms()).await;
                store.close().await;
                match row? {
                    Some(t) => format!("token '{}' ({}, id {}) revoked", t.name, t.role, t.id),
                    None => return Err(format!("no live token named (or with id) '{name}'").into()),
                }
            }
        };
        Ok(out)
    })
}
