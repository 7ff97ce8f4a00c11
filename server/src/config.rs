//! The server's configuration: a TOML file (`hssv serve --config FILE`) whose values the
//! command-line flags override. Every field has a default, so no file is needed.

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
    /// The rig (`[rig]`, the `RigConfig` TOML of docs/rig-protocol.md): transducer and link
    /// addresses, limits, watchdogs, gate floors. Without it rig runs end in error.
    pub rig: Option<runner::rig::RigConfig>,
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
            rig: None,
        }
    }
}

impl Config {
    /// Reads a TOML file; an unknown key or a bad value is an error naming it.
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| format!("{}: {}", path.display(), e.message()))
    }

    /// Checks the values and fills the derived defaults (slots from the cores, the library).
    pub fn resolved(mut self) -> Result<Self, String> {
        self.bind_addr()?;
        if self.sim_slots == 0 {
            self.sim_slots = std::thread::available_parallelism().map_or(1, |n| n.get());
        }
        if self.body_limit_bytes < 1024 {
            return Err(format!("body_limit_bytes must be at least 1024, got {}", self.body_limit_bytes));
        }
        let rate_ok = |r: f64| r.is_finite() && r > 0.0;
        if !rate_ok(self.live_default_rate_hz) || !rate_ok(self.live_max_rate_hz) {
            return Err(format!(
                "live_default_rate_hz and live_max_rate_hz must be > 0, got {} and {}",
                self.live_default_rate_hz, self.live_max_rate_hz
            ));
        }
        if let Some(rig) = &self.rig {
            rig.validate().map_err(|e| format!("[rig]: {e}"))?;
        }
        if self.scenario_lib.is_none() {
            let lib = PathBuf::from("scenarios/lib");
            if lib.is_dir() {
                self.scenario_lib = lib.canonicalize().ok();
            }
        } else if let Some(lib) = &self.scenario_lib
            && !lib.is_dir()
        {
            return Err(format!("scenario_lib {} is not a folder", lib.display()));
        }
        Ok(self)
    }

    /// The bind address, parsed.
    pub fn bind_addr(&self) -> Result<SocketAddr, String> {
        self.bind
            .parse()
            .map_err(|e| format!("bind address '{}': {e} (write e.g. 127.0.0.1:8080)", self.bind))
    }

    /// Path of the database file.
    pub fn db_path(&self) -> PathBuf {
        self.data.join("hssv.db")
    }
}
