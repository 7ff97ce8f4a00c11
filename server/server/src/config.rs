//! The server's configuration: a TOML file (`hssv serve --config FILE`) whose values the
//! command-line flags override. Every field has a default, so no file is needed.

pub use crate::verification::{PromotionConfig, PromotionSuite};
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// Address `hssv serve` binds by default.
pub const DEFAULT_BIND: &str = "127.0.0.1:8080";
/// Data folder by default (the database and the recordings).
pub const DEFAULT_DATA: &str = "./data";
/// Largest request body by default, bytes (1 MiB).
pub const DEFAULT_BODY_LIMIT: usize = 1 << 20;
/// Live telemetry rate when a client asks for none, Hz.
pub const DEFAULT_LIVE_RATE_HZ: f64 = 50.0;

/// Everything `hssv serve` can be told.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Address to listen on; port 0 picks a free one (printed on the first line of stdout).
    pub bind: String,
    /// Folder of the database (`hssv.db`), the recordings (`runs/ID/`) and uploaded controllers.
    pub data: PathBuf,
    /// Simulated runs at once (0: one per core). The rig always runs one at a time.
    pub sim_slots: usize,
    /// Largest request body, bytes.
    pub body_limit_bytes: usize,
    /// The scenario library `import` reads from (default: `scenarios/lib` under the current
    /// folder when it exists; none otherwise).
    pub scenario_lib: Option<PathBuf>,
    /// Live telemetry rate when a client asks for none, Hz.
    pub live_default_rate_hz: f64,
    /// Highest live telemetry rate a client may ask for, Hz.
    pub live_max_rate_hz: f64,
    /// How long a stop (SIGTERM, Ctrl-C) lets simulated runs finish before it stops them
    /// (stored `interrupted`), s. Rig runs are stopped at once.
    pub shutdown_grace_s: f64,
    /// What one client may ask for (`[limits]`).
    pub limits: Limits,
    /// Serve without tokens, everyone an operator (`--no-auth`); refused unless the bind
    /// address is loopback.
    pub no_auth: bool,
    /// Host names besides loopback ones (`localhost`, 127.0.0.1, ::1) a `--no-auth` server
    /// answers to, e.g. the machine's name in a lab's DNS.
    pub allowed_hosts: Vec<String>,
    /// The nightly suite's schedule (`[schedule]`); none: suites run only when asked.
    pub schedule: Option<ScheduleConfig>,
    /// Keep the schedule on a test clock that only `POST /api/v1/test/clock` moves (tests only).
    pub test_clock: bool,
    /// The rig (`[rig]`, the `RigConfig` TOML of docs/rig-protocol.md): transducer and link
    /// addresses, limits, watchdogs, gate floors. Without it rig runs end in error.
    pub rig: Option<rig::RigConfig>,
    /// The store (`[database]`); without a URL, SQLite in the data folder.
    pub database: DatabaseConfig,
    /// Remote agents (`[agents]`): leases, attempts, what the server's own workers fly.
    pub agents: AgentsConfig,
    /// The log lines (`[log]`); `--log-format` overrides its format.
    pub log: LogConfig,
    /// The verification suites (`[promotion]`): the only suites whose runs move a controller's
    /// state; none: no suite verifies or revokes anything.
    pub promotion: PromotionConfig,
}

/// `[log]`: how the server writes its log to stderr (the filter is `HSSV_LOG`'s).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// `text` (the default) or `json`, one object per event for Loki or Elasticsearch.
    pub format: crate::logging::LogFormat,
}

/// `[agents]`: the coordinator's (`agents::AgentsConfig`).
pub use agents::AgentsConfig;

/// `[database]`: where the store lives.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatabaseConfig {
    /// `postgres://USER[:PASSWORD]@HOST:PORT/DB` (a lab's shared PostgreSQL) or `sqlite:PATH`;
    /// none: `hssv.db` in the data folder.
    pub url: Option<String>,
}

/// `[limits]`: each answered by a clear 4xx. Per-token limits (rate, queued runs) apply when
/// auth is on; without auth there is one local user.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest scenario script, bytes (413 `script_too_large`).
    pub script_bytes: usize,
    /// Most runs one submission may make (a sweep's points; 422 `sweep_too_large`).
    pub sweep_points: usize,
    /// Most runs one token may have queued at once (429 `queue_limit`).
    pub queued_runs_per_token: usize,
    /// Most subscriptions one live WebSocket may hold (error `too_many_subscriptions`).
    pub ws_subscriptions: usize,
    /// Most samples a live run keeps for clients that join late (at `live_default_rate_hz`;
    /// a longer run keeps every other one, at half the rate, each time it would pass this).
    pub live_history_samples: usize,
    /// Most expectations (`expect`, `settles_within`, …) one plan may hold (422 `plan_too_large`).
    pub expectations: usize,
    /// Most assertions (signal bounds over windows) one plan may hold (422 `plan_too_large`).
    pub assertions: usize,
    /// Most timeline events (steps, ramps, gust switches, segments, surface commands) of one plan.
    pub events: usize,
    /// Most named segments of one plan.
    pub segments: usize,
    /// Most dotted-name overrides of one plan (the script's and the request's).
    pub overrides: usize,
    /// Most axes of one plan's sweep.
    pub sweep_axes: usize,
    /// Most memory one script's compilation may hold, MiB (a located 422 past it).
    pub compile_memory_mb: usize,
    /// Most scripts compiling at once (0: half the cores, at least 1); the others wait their
    /// turn. Bounds the compilers' memory (`compiles` × `compile_memory_mb`) and keeps cores
    /// for the rest of the server while scripts that run to the sandbox's limits are compiled.
    pub compiles: usize,
    /// Requests per second one token may make on average (429 `rate_limited`, `Retry-After`).
    pub rate_per_s: f64,
    /// Requests one token may make in a burst above the average.
    pub rate_burst: f64,
    /// Longest wait for a whole request head, s, and for the next one on an idle kept-alive
    /// connection (the connection is closed).
    pub header_timeout_s: f64,
    /// Longest a request body may send nothing, s (408 `request_timeout`).
    pub body_timeout_s: f64,
    /// Most connections one client address may hold at once, WebSockets included (503 and closed).
    pub connections_per_ip: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            script_bytes: 256 * 1024,
            sweep_points: 1000,
            queued_runs_per_token: 5000,
            ws_subscriptions: 32,
            live_history_samples: 36_000,
            expectations: 200,
            assertions: 200,
            events: 10_000,
            segments: 1000,
            overrides: 200,
            sweep_axes: 8,
            compile_memory_mb: 256,
            compiles: 0,
            rate_per_s: 50.0,
            rate_burst: 200.0,
            header_timeout_s: 10.0,
            body_timeout_s: 10.0,
            connections_per_ip: 256,
        }
    }
}

/// A configuration the server cannot run with; each names the key or file and keeps its source.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: String, message: String, source: Box<toml::de::Error> },
    #[error("bind address '{bind}': {source} (write e.g. 127.0.0.1:8080)")]
    Bind { bind: String, source: std::net::AddrParseError },
    /// A value out of its range or a refused combination: the message names the key and the value.
    #[error("{0}")]
    Invalid(String),
    #[error("[schedule] {0}")]
    Cron(#[from] crate::cron::CronError),
    #[error("[schedule] {what} {path}: {source}")]
    Path { what: &'static str, path: String, source: std::io::Error },
    #[error("[rig]: {0}")]
    Rig(#[from] model::Error),
    #[error(transparent)]
    Agents(#[from] agents::InvalidAgents),
}

/// The command line reports a configuration error as its message.
impl From<ConfigError> for String {
    fn from(e: ConfigError) -> Self {
        e.to_string()
    }
}

impl Limits {
    /// The cap of each per-plan collection, by the name [`plan::Plan::collection_sizes`] uses.
    pub fn plan_cap(&self, name: &str) -> Option<usize> {
        Some(match name {
            "expectations" => self.expectations,
            "assertions" => self.assertions,
            "events" => self.events,
            "segments" => self.segments,
            "overrides" => self.overrides,
            "sweep_axes" => self.sweep_axes,
            _ => return None,
        })
    }

    fn check(&self) -> Result<(), ConfigError> {
        let positive = [
            ("script_bytes", self.script_bytes),
            ("sweep_points", self.sweep_points),
            ("queued_runs_per_token", self.queued_runs_per_token),
            ("ws_subscriptions", self.ws_subscriptions),
            ("live_history_samples", self.live_history_samples),
            ("expectations", self.expectations),
            ("assertions", self.assertions),
            ("events", self.events),
            ("segments", self.segments),
            ("overrides", self.overrides),
            ("sweep_axes", self.sweep_axes),
            ("compile_memory_mb", self.compile_memory_mb),
            ("connections_per_ip", self.connections_per_ip),
        ];
        for (name, v) in positive {
            if v == 0 {
                return Err(ConfigError::Invalid(format!("limits.{name} must be at least 1, got 0")));
            }
        }
        if !(self.rate_per_s.is_finite() && self.rate_per_s > 0.0) {
            return Err(ConfigError::Invalid(format!(
                "limits.rate_per_s must be > 0, got {}",
                self.rate_per_s
            )));
        }
        if !(self.rate_burst.is_finite() && self.rate_burst >= 1.0) {
            return Err(ConfigError::Invalid(format!(
                "limits.rate_burst must be >= 1, got {}",
                self.rate_burst
            )));
        }
        for (name, v) in
            [("header_timeout_s", self.header_timeout_s), ("body_timeout_s", self.body_timeout_s)]
        {
            if !(v.is_finite() && (0.01..=3600.0).contains(&v)) {
                return Err(ConfigError::Invalid(format!("limits.{name} must be 0.01 to 3600 s, got {v}")));
            }
        }
        Ok(())
    }

    /// The connection limits the listener applies.
    pub fn connections(&self) -> crate::listen::ConnLimits {
        crate::listen::ConnLimits {
            header_timeout: std::time::Duration::from_secs_f64(self.header_timeout_s),
            body_timeout: std::time::Duration::from_secs_f64(self.body_timeout_s),
            per_ip: self.connections_per_ip,
        }
    }
}

/// `[schedule]`: when the regression suite runs by itself, and on what.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Five-field cron expression in UTC, e.g. `0 2 * * *` (02:00 every night).
    pub cron: String,
    /// The suite folder (default `scenarios/regression`).
    #[serde(default = "default_suite")]
    pub suite: PathBuf,
    /// The baseline file (default SUITE/baseline.json).
    pub baseline: Option<PathBuf>,
    /// Folder for each suite run's JUnit XML and HTML report (none: not written).
    pub report: Option<PathBuf>,
}

fn default_suite() -> PathBuf {
    PathBuf::from("scenarios/regression")
}

impl ScheduleConfig {
    /// The parsed cron expression.
    pub fn cron(&self) -> Result<crate::cron::Cron, ConfigError> {
        Ok(crate::cron::Cron::parse(&self.cron)?)
    }

    /// The baseline file: as given, or SUITE/baseline.json.
    pub fn baseline_path(&self) -> PathBuf {
        self.baseline.clone().unwrap_or_else(|| self.suite.join("baseline.json"))
    }

    /// Checks the expression and the paths, and makes them absolute (the server may change folder).
    fn resolved(mut self) -> Result<Self, ConfigError> {
        self.cron()?;
        let abs = |p: &Path, what: &'static str| {
            p.canonicalize().map_err(|source| ConfigError::Path {
                what,
                path: p.display().to_string(),
                source,
            })
        };
        if !self.suite.is_dir() {
            return Err(ConfigError::Invalid(format!(
                "[schedule] suite {} is not a folder of scenarios",
                self.suite.display()
            )));
        }
        let baseline = self.baseline_path();
        if !baseline.is_file() {
            return Err(ConfigError::Invalid(format!(
                "[schedule] baseline {} does not exist (write it with hssv regress {} --update-baseline)",
                baseline.display(),
                self.suite.display()
            )));
        }
        self.baseline = Some(abs(&baseline, "baseline")?);
        self.suite = abs(&self.suite, "suite")?;
        if let Some(r) = &self.report {
            std::fs::create_dir_all(r).map_err(|source| ConfigError::Path {
                what: "report",
                path: r.display().to_string(),
                source,
            })?;
            self.report = Some(abs(r, "report")?);
        }
        Ok(self)
    }
}

impl Default for Config {
    fn default() -> Self {
        Self {
            bind: DEFAULT_BIND.into(),
            data: DEFAULT_DATA.into(),
            sim_slots: 0,
            body_limit_bytes: DEFAULT_BODY_LIMIT,
            scenario_lib: None,
            live_default_rate_hz: DEFAULT_LIVE_RATE_HZ,
            live_max_rate_hz: 1000.0,
            shutdown_grace_s: 10.0,
            limits: Limits::default(),
            no_auth: false,
            allowed_hosts: Vec::new(),
            schedule: None,
            test_clock: false,
            rig: None,
            database: DatabaseConfig::default(),
            agents: AgentsConfig::default(),
            log: LogConfig::default(),
            promotion: PromotionConfig::default(),
        }
    }
}

impl Config {
    /// Reads a TOML file; an unknown key or a bad value is an error naming it.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let shown = || path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: shown(), source })?;
        toml::from_str(&text).map_err(|source| ConfigError::Parse {
            path: shown(),
            message: source.message().to_string(),
            source: Box::new(source),
        })
    }

    /// Parses TOML text; `origin` names it in the error.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: origin.to_string(),
            message: source.message().to_string(),
            source: Box::new(source),
        })
    }

    /// Checks the values and fills the derived defaults (slots from the cores, the library).
    pub fn resolved(mut self) -> Result<Self, ConfigError> {
        let addr = self.bind_addr()?;
        if self.no_auth && !addr.ip().is_loopback() {
            return Err(ConfigError::Invalid(format!(
                "--no-auth is refused on {addr}: without tokens anyone who reaches the address may run \
                 the rig; bind a loopback address (127.0.0.1) or create tokens with `hssv token create`"
            )));
        }
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        if self.sim_slots == 0 {
            self.sim_slots = cores;
        }
        if self.limits.compiles == 0 {
            self.limits.compiles = (cores / 2).max(1);
        }
        if self.body_limit_bytes < 1024 {
            return Err(ConfigError::Invalid(format!(
                "body_limit_bytes must be at least 1024, got {}",
                self.body_limit_bytes
            )));
        }
        let rate_ok = |r: f64| r.is_finite() && r > 0.0;
        if !rate_ok(self.live_default_rate_hz) || !rate_ok(self.live_max_rate_hz) {
            return Err(ConfigError::Invalid(format!(
                "live_default_rate_hz and live_max_rate_hz must be > 0, got {} and {}",
                self.live_default_rate_hz, self.live_max_rate_hz
            )));
        }
        if !(self.shutdown_grace_s.is_finite() && self.shutdown_grace_s >= 0.0) {
            return Err(ConfigError::Invalid(format!(
                "shutdown_grace_s must be >= 0, got {}",
                self.shutdown_grace_s
            )));
        }
        self.limits.check()?;
        self.agents.check()?;
        if let Some(rig) = &self.rig {
            rig.validate()?;
        }
        if self.scenario_lib.is_none() {
            let lib = PathBuf::from("scenarios/lib");
            if lib.is_dir() {
                self.scenario_lib = lib.canonicalize().ok();
            }
        } else if let Some(lib) = &self.scenario_lib
            && !lib.is_dir()
        {
            return Err(ConfigError::Invalid(format!("scenario_lib {} is not a folder", lib.display())));
        }
        self.schedule = self.schedule.take().map(ScheduleConfig::resolved).transpose()?;
        self.promotion = std::mem::take(&mut self.promotion).resolved().map_err(ConfigError::Invalid)?;
        Ok(self)
    }

    /// The bind address, parsed.
    pub fn bind_addr(&self) -> Result<SocketAddr, ConfigError> {
        self.bind.parse().map_err(|source| ConfigError::Bind { bind: self.bind.clone(), source })
    }

    /// Path of the SQLite database file in the data folder (the default store).
    pub fn db_path(&self) -> PathBuf {
        self.data.join("hssv.db")
    }

    /// Where the store lives: `[database] url` (or `--database`) when set, else [`Config::db_path`].
    pub fn db_location(&self) -> Result<crate::store::Location, crate::store::StoreError> {
        match &self.database.url {
            Some(url) => crate::store::Location::parse(url),
            None => Ok(crate::store::Location::Sqlite(self.db_path())),
        }
    }
}
