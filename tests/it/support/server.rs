//! Shared by the `server_*` tests: start the real `hssv serve` on an ephemeral port with
//! a fresh data folder, talk to it with `server::client`, poll with deadlines.

use serde_json::{Value, json};
use server::client::{Client, Reply};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use tokio::time::Instant;

/// A short run that passes: 1.5 s of simulated time.
pub const SHORT: &str = "settle(0.5); pitch_to(deg(2.0)); hold(1.0);";

/// The repository root (the server's working folder, so `scenarios/lib` is its library).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The store a test's servers use: SQLite in the data folder, or a database of its own in
/// the PostgreSQL cluster at this admin URL (`HSSV_TEST_PG`, see `scripts/pg-test-cluster`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Db {
    Sqlite,
    Postgres(String),
}

tokio::task_local! {
    /// The backend of the test running in this task (set by [`both!`]).
    static DB: Db;
}

/// The backend of the running test (SQLite outside [`both!`]).
pub fn db() -> Db {
    DB.try_with(Db::clone).unwrap_or(Db::Sqlite)
}

/// Runs a test body with its servers on `db`.
pub async fn on<F: std::future::Future<Output = ()>>(db: Db, body: F) {
    DB.scope(db, body).await
}

/// Runs a synchronous test body with its servers on `db`.
pub fn on_sync(db: Db, body: impl FnOnce()) {
    DB.sync_scope(db, body)
}

/// The PostgreSQL backend when `HSSV_TEST_PG` names a cluster. Without one a test is
/// skipped with a message, except in CI (`CI=true`), where a missing cluster fails it.
pub fn postgres(test: &str) -> Option<Db> {
    match std::env::var("HSSV_TEST_PG").ok().filter(|u| !u.is_empty()) {
        Some(url) => Some(Db::Postgres(url)),
        None if std::env::var("CI").is_ok_and(|c| c == "true") => {
            panic!(
                "{test}: CI runs every server test on PostgreSQL too, but HSSV_TEST_PG is not set (scripts/pg-test-cluster)"
            )
        }
        None => {
            super::skipped(
                &format!("{test} on PostgreSQL"),
                "HSSV_TEST_PG is not set (e.g. scripts/pg-test-cluster run cargo test)",
            );
            None
        }
    }
}

/// Instantiates a test twice, as `NAME::sqlite` and `NAME::postgres`: the same body, its
/// servers on each backend (see [`Db`]).
macro_rules! both {
    ($(#[$meta:meta])* async fn $name:ident() $body:block) => {
        mod $name {
            #[allow(unused_imports)]
            use super::*;
            $(#[$meta])*
            async fn sqlite() {
                crate::support::server::on(crate::support::server::Db::Sqlite, async move $body).await
            }
            $(#[$meta])*
            async fn postgres() {
                if let Some(db) = crate::support::server::postgres(stringify!($name)) {
                    crate::support::server::on(db, async move $body).await
                }
            }
        }
    };
    ($(#[$meta:meta])* fn $name:ident() $body:block) => {
        mod $name {
            #[allow(unused_imports)]
            use super::*;
            $(#[$meta])*
            fn sqlite() {
                crate::support::server::on_sync(crate::support::server::Db::Sqlite, || $body)
            }
            $(#[$meta])*
            fn postgres() {
                if let Some(db) = crate::support::server::postgres(stringify!($name)) {
                    crate::support::server::on_sync(db, || $body)
                }
            }
        }
    };
}
pub(crate) use both;

/// The database URL of a test folder's servers (`None` on SQLite): on PostgreSQL a database
/// made for this folder on first use (`DIR/database.url` keeps it across restarts).
pub fn database_url(dir: &Path) -> Option<String> {
    let Db::Postgres(admin) = db() else { return None };
    let saved = dir.join("database.url");
    if let Ok(url) = std::fs::read_to_string(&saved) {
        return Some(url);
    }
    static SEQ: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = format!("hssv_t{}_{n}", std::process::id());
    // Its own thread and runtime: callers are inside a test's runtime and may not block it.
    let url = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(server::store::create_database(&admin, &name))
    })
    .join()
    .unwrap()
    .unwrap_or_else(|e| panic!("create the test database: {e}"));
    std::fs::write(&saved, &url).unwrap();
    Some(url)
}

/// The options of a library agent (`client::agent::serve`) for the tests: `slots` runs at once,
/// four leased a slot, back once idle for 1 s, recordings under `dir/work` (made here).
pub fn idle_agent(name: &str, slots: usize, dir: &Path) -> client::agent::AgentOptions {
    let work = dir.join("work");
    std::fs::create_dir_all(&work).unwrap();
    client::agent::AgentOptions {
        name: name.into(),
        slots,
        rig: None,
        batch: 4,
        exit_when_idle: Some(Duration::from_secs(1)),
        work,
    }
}

/// A fresh folder for one test under the target's temporary folder (one per backend).
pub fn fresh_dir(name: &str) -> PathBuf {
    let name = match db() {
        Db::Sqlite => name.to_string(),
        Db::Postgres(_) => format!("{name}-pg"),
    };
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("server_tests").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A running `hssv serve`; killed when dropped.
pub struct Server {
    child: Child,
    pub url: String,
    pub client: Client,
    pub data: PathBuf,
    stderr: PathBuf,
}

impl Server {
    /// Starts a server with a fresh data folder named after the test.
    pub fn start(name: &str) -> Self {
        let dir = fresh_dir(name);
        Self::start_in(&dir, &[])
    }

    /// Starts a server on `dir/data`, with `config` lines written to `dir/hssv.toml`,
    /// without auth (`--no-auth`: every request is the local operator).
    pub fn start_in(dir: &Path, config: &[&str]) -> Self {
        Self::spawn(dir, config, true)
    }

    /// Starts a server with auth on and a fresh data folder named after the test; its client
    /// carries the returned operator token (named `admin`).
    pub fn start_auth(name: &str) -> (Self, String) {
        let dir = fresh_dir(name);
        Self::start_auth_in(&dir, &[])
    }

    /// [`Server::start_in`] with auth on: creates the operator token `admin` first (with
    /// `hssv token create`, unless `dir/admin.token` holds one from an earlier start).
    pub fn start_auth_in(dir: &Path, config: &[&str]) -> (Self, String) {
        let saved = dir.join("admin.token");
        let token = match std::fs::read_to_string(&saved) {
            Ok(t) => t,
            Err(_) => {
                let t = hssv_token(&dir.join("data"), &["create", "--role", "operator", "--name", "admin"]);
                std::fs::write(&saved, &t).unwrap();
                t
            }
        };
        let mut s = Self::spawn(dir, config, false);
        s.client = Client::with_token(&s.url, &token).unwrap();
        (s, token)
    }

    /// A client of this server sending `token` (none for `""`).
    pub fn client_with(&self, token: &str) -> Client {
        Client::with_token(&self.url, token).unwrap()
    }

    /// Starts a server on `dir` listening on `bind` (e.g. the address a restarted server had,
    /// or an address agents in a network namespace reach); auth on when `token` is given
    /// (made as in [`Server::start_auth_in`] when empty).
    pub fn start_bound(dir: &Path, config: &[&str], bind: &str, auth: bool) -> (Self, String) {
        let token = if auth {
            let saved = dir.join("admin.token");
            match std::fs::read_to_string(&saved) {
                Ok(t) => t,
                Err(_) => {
                    let t =
                        hssv_token(&dir.join("data"), &["create", "--role", "operator", "--name", "admin"]);
                    std::fs::write(&saved, &t).unwrap();
                    t
                }
            }
        } else {
            String::new()
        };
        let mut s = Self::spawn_on(dir, config, !auth, bind);
        s.client = Client::with_token(&s.url, &token).unwrap();
        (s, token)
    }

    fn spawn(dir: &Path, config: &[&str], no_auth: bool) -> Self {
        Self::spawn_on(dir, config, no_auth, "127.0.0.1:0")
    }

    fn spawn_on(dir: &Path, config: &[&str], no_auth: bool, bind: &str) -> Self {
        let data = dir.join("data");
        let cfg = dir.join("hssv.toml");
        std::fs::write(&cfg, config.join("\n")).unwrap();
        let stderr = dir.join(format!("stderr-{}.txt", std::process::id()));
        let err_file = std::fs::OpenOptions::new().create(true).append(true).open(&stderr).unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_hssv"))
            .args(["serve", "--bind", bind, "--config"])
            .arg(&cfg)
            .arg("--data")
            .arg(&data)
            .args(no_auth.then_some("--no-auth"))
            .args(database_url(dir).map(|u| ["--database".to_string(), u]).into_iter().flatten())
            .env_remove("HSSV_TOKEN")
            .current_dir(root())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(err_file))
            .spawn()
            .expect("start hssv serve");
        let mut line = String::new();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        out.read_line(&mut line).unwrap();
        let url = line.trim().strip_prefix("listening on ").map(str::to_string).unwrap_or_else(|| {
            let _ = child.kill();
            panic!("serve did not start: {line:?}\n{}", std::fs::read_to_string(&stderr).unwrap_or_default())
        });
        // Keep the pipe open for the server's whole life.
        std::thread::spawn(move || {
            let mut sink = String::new();
            while out.read_line(&mut sink).map(|n| n > 0).unwrap_or(false) {
                sink.clear();
            }
        });
        let client = Client::with_token(&url, "").unwrap();
        Self { child, url, client, data, stderr }
    }

    /// Kills the server at once (SIGKILL), as a crash would.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Asks the server to stop (SIGTERM) and waits for it, failing after `within`.
    pub fn terminate(&mut self, within: Duration) -> std::process::ExitStatus {
        let _ = Command::new("kill").arg("-TERM").arg(self.child.id().to_string()).status();
        self.wait_exit(within)
    }

    /// Waits for the server to exit, failing after `within` (scaled by `HSSV_TEST_SLACK`).
    pub fn wait_exit(&mut self, within: Duration) -> std::process::ExitStatus {
        let within = super::budget(within);
        let deadline = std::time::Instant::now() + within;
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            assert!(std::time::Instant::now() < deadline, "serve did not stop within {within:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// What the server wrote to stderr.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    pub async fn get(&self, path: &str) -> Reply {
        self.client.get(path).await.unwrap()
    }

    pub async fn post(&self, path: &str, body: &Value) -> Reply {
        self.client.post_json(path, body).await.unwrap()
    }

    /// Submits an inline scenario; returns the response (status 201 expected).
    pub async fn submit(&self, name: &str, source: &str, extra: Value) -> Value {
        let mut body = json!({"name": name, "source": source});
        if let Value::Object(m) = extra {
            for (k, v) in m {
                body[k] = v;
            }
        }
        let r = self.post("/api/v1/runs", &body).await;
        assert_eq!(r.status, 201, "{}", r.text());
        r.json().unwrap()
    }

    /// Polls a run until `done(run)` holds, failing at the deadline (`within` scaled by
    /// `HSSV_TEST_SLACK`, like every wait here) with the last state.
    pub async fn wait_run(&self, id: i64, within: Duration, done: impl Fn(&Value) -> bool) -> Value {
        let within = super::budget(within);
        let deadline = Instant::now() + within;
        loop {
            let r = self.get(&format!("/api/v1/runs/{id}")).await;
            assert_eq!(r.status, 200, "{}", r.text());
            let v = r.json().unwrap();
            if done(&v) {
                return v;
            }
            assert!(Instant::now() < deadline, "run {id} did not get there within {within:?}: {v}");
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
    }

    /// Waits until the run's partial recording has grown past `bytes` on disk.
    pub async fn wait_part(&self, id: i64, bytes: u64, within: Duration) {
        let dir = self.data.join("runs").join(id.to_string());
        let deadline = Instant::now() + super::budget(within);
        loop {
            let size = std::fs::read_dir(&dir)
                .ok()
                .and_then(|d| d.flatten().find(|e| e.file_name().to_string_lossy().ends_with(".mcap.part")))
                .and_then(|e| e.metadata().ok())
                .map_or(0, |m| m.len());
            if size > bytes {
                return;
            }
            assert!(Instant::now() < deadline, "no partial recording of run {id} in {dir:?}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Polls `/metrics` until the sample `name` (no labels) satisfies `ok`, failing at the
    /// deadline with its last value.
    pub async fn wait_metric(&self, name: &str, within: Duration, ok: impl Fn(f64) -> bool) -> f64 {
        let within = super::budget(within);
        let deadline = Instant::now() + within;
        loop {
            let r = self.get("/metrics").await;
            assert_eq!(r.status, 200, "{}", r.text());
            let value = r.text().lines().find_map(|l| {
                let (n, v) = l.split_once(' ')?;
                (n == name).then(|| v.trim().parse::<f64>().ok()).flatten()
            });
            if let Some(v) = value.filter(|v| ok(*v)) {
                return v;
            }
            assert!(Instant::now() < deadline, "{name} did not get there within {within:?}: {value:?}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Polls until the run has ended (a final status, by the API's own list).
    pub async fn wait_final(&self, id: i64, within: Duration) -> Value {
        self.wait_run(id, within, is_final).await
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs `hssv token ARGS --data DATA` and returns its stdout (trimmed), failing on an error.
pub fn hssv_token(data: &Path, args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .arg("token")
        .args(args)
        .arg("--data")
        .arg(data)
        .args(
            data.parent().and_then(database_url).map(|u| ["--database".to_string(), u]).into_iter().flatten(),
        )
        .output()
        .expect("run hssv token");
    assert!(out.status.success(), "hssv token {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

/// Asserts a problem response: status, code, and a non-empty message.
pub fn assert_problem(r: &Reply, status: u16, code: &str) -> Value {
    let v = r.json().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status, status, "{v}");
    assert_eq!(v["code"], code, "{v}");
    assert!(v["message"].as_str().is_some_and(|m| !m.is_empty()), "{v}");
    v
}

/// The first run id of a submission response.
pub fn run_id(submitted: &Value) -> i64 {
    submitted["runs"][0]["id"].as_i64().unwrap()
}

/// The ids of a submission response's runs.
pub fn run_ids(submitted: &Value) -> Vec<i64> {
    submitted["runs"].as_array().unwrap().iter().map(|r| r["id"].as_i64().unwrap()).collect()
}

/// A stored run's event messages, oldest first.
pub fn messages(run: &Value) -> Vec<String> {
    run["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["message"].as_str().unwrap_or("").to_string())
        .collect()
}

/// Waits for `child` up to `limit`, polling; past it the child is killed and `None` returned
/// (a browser or fuzzer run that hangs fails its test instead of stalling CI).
pub fn wait_child(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let deadline = std::time::Instant::now() + super::budget(limit);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status);
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Whether a run (or a status message) has a status it never leaves: the API's own
/// predicate, so a status added to the API is final here too.
pub fn is_final(v: &Value) -> bool {
    api::enums::RunStatus::is_final_text(v["status"].as_str().unwrap_or(""))
}
