//! The configuration part of a plan: what runs (vehicle, controller, backend) and
//! with which settings (seed, recording rate, trim mode, dotted-name overrides).

use crate::overrides::{Overrides, apply_overrides, strip_prefix};
use model::error::Result;
use model::trim::TrimMode;
use model::vehicle::VehicleConfig;
use serde::{Deserialize, Serialize};

/// The vehicle preset used when a scenario names none.
pub const DEFAULT_VEHICLE: &str = "tunnel-scale-2015";
/// The controller preset used when a scenario names none.
pub const DEFAULT_CONTROLLER: &str = "reference";
/// The recording rate used when a scenario sets none, Hz.
pub const DEFAULT_RECORD_RATE_HZ: f64 = 200.0;
/// The seed used when a scenario sets none.
pub const DEFAULT_SEED: u64 = 1;

/// Where the transducer samples come from (design decision 2 (ARCHITECTURE.md)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The simulated transducer of docs/model.md §8 (the default, and the nightly suite's).
    #[default]
    Sim,
    /// The nonlinear model of docs/model.md §3 integrated directly: the prediction.
    Nonlinear,
    /// The real rig in the tunnel (exclusive; safety checks apply).
    Rig,
}

impl Backend {
    /// The names a scenario may use, for error messages.
    pub const NAMES: &'static [&'static str] = &["sim", "nonlinear", "rig"];

    /// Parses `sim`, `nonlinear` or `rig`.
    pub fn parse(name: &str) -> std::result::Result<Self, crate::PlanError> {
        match name {
            "sim" => Ok(Self::Sim),
            "nonlinear" => Ok(Self::Nonlinear),
            "rig" => Ok(Self::Rig),
            _ => Err(crate::PlanError::UnknownBackend(name.to_string())),
        }
    }

    /// The name as written in a scenario.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Nonlinear => "nonlinear",
            Self::Rig => "rig",
        }
    }
}

/// Which runs keep their MCAP recording. Metrics, checks and the verdict are kept for every
/// run whatever the policy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum RecordPolicy {
    /// Every run is recorded (the default for a single run).
    #[default]
    All,
    /// Only runs whose verdict is not a pass (fail, inconclusive, aborted, error).
    Failures,
    /// No run is recorded.
    None,
}

impl RecordPolicy {
    /// The names a scenario or a command line may use, for error messages.
    pub const NAMES: &'static [&'static str] = &["all", "failures", "none"];

    /// Parses `all`, `failures` or `none`.
    pub fn parse(name: &str) -> std::result::Result<Self, crate::UnknownName> {
        match name {
            "all" => Ok(Self::All),
            "failures" => Ok(Self::Failures),
            "none" => Ok(Self::None),
            _ => Err(crate::UnknownName { what: "recording policy", name: name.into(), known: Self::NAMES }),
        }
    }

    /// The name as written in a scenario.
    pub fn name(self) -> &'static str {
        match self {
            Self::All => "all",
            Self::Failures => "failures",
            Self::None => "none",
        }
    }

    /// Whether a run that ended with `passed` keeps its recording.
    pub fn keeps(self, passed: bool) -> bool {
        match self {
            Self::All => true,
            Self::Failures => !passed,
            Self::None => false,
        }
    }
}

/// A sweep of more points than this records only its failures and its first point unless
/// the scenario or the submission names a recording policy.
pub const RECORD_ALL_MAX_POINTS: usize = 100;

/// Run configuration: presets by name (or file path), settings, and overrides by dotted name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Vehicle preset name or TOML file path.
    #[serde(default = "default_vehicle")]
    pub vehicle: String,
    /// Controller preset name or JSON file path.
    #[serde(default = "default_controller")]
    pub controller: String,
    /// Transducer backend.
    #[serde(default)]
    pub backend: Backend,
    /// Tunnel speed, m/s; when given it replaces the vehicle's `speed`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tunnel_speed_m_s: Option<f64>,
    /// Seed of every random generator of the run (same seed, same run).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Telemetry recording rate, Hz.
    #[serde(default = "default_record_rate")]
    pub record_rate_hz: f64,
    /// How the trim point is held (docs/model.md §4); `supported` for the tunnel.
    #[serde(default = "default_trim", with = "trim_mode_serde")]
    pub trim: TrimMode,
    /// Dotted name (`vehicle.fin_cl_alpha`, `backend.delay_s`, `controller.outer_kp`) → value.
    #[serde(default)]
    pub overrides: Overrides,
    /// Which runs keep their recording; unset: all of a single run or a sweep of up to
    /// [`RECORD_ALL_MAX_POINTS`] points, else the failures and the first point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<RecordPolicy>,
    /// The backend the scenario is for (`requires("rig")`): validation refuses to fly it
    /// on another.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub requires: Option<Requires>,
}

/// What a scenario declares it needs, and where it said so.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Requires {
    pub backend: Backend,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<crate::Loc>,
}

fn default_vehicle() -> String {
    DEFAULT_VEHICLE.to_string()
}
fn default_controller() -> String {
    DEFAULT_CONTROLLER.to_string()
}
fn default_seed() -> u64 {
    DEFAULT_SEED
}
fn default_record_rate() -> f64 {
    DEFAULT_RECORD_RATE_HZ
}
fn default_trim() -> TrimMode {
    TrimMode::Supported
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            vehicle: default_vehicle(),
            controller: default_controller(),
            backend: Backend::Sim,
            tunnel_speed_m_s: None,
            seed: DEFAULT_SEED,
            record_rate_hz: DEFAULT_RECORD_RATE_HZ,
            trim: TrimMode::Supported,
            overrides: Overrides::new(),
            record: None,
            requires: None,
        }
    }
}

impl RunConfig {
    /// The recording policy of one concrete run (see [`RunConfig::record`]).
    pub fn record_policy(&self) -> RecordPolicy {
        self.record.unwrap_or_default()
    }

    /// The overrides under `prefix` (e.g. `"backend."`), with the prefix removed.
    pub fn overrides_for(&self, prefix: &str) -> Overrides {
        strip_prefix(&self.overrides, prefix)
    }

    /// The vehicle to run: the preset or file, with the `vehicle.*` overrides and the
    /// tunnel speed applied (reads the file when `vehicle` is a path).
    pub fn vehicle_config(&self) -> Result<VehicleConfig> {
        let base = VehicleConfig::load(&self.vehicle)?;
        self.apply_vehicle(&base)
    }

    /// Applies the `vehicle.*` overrides and the tunnel speed to an already loaded vehicle.
    pub fn apply_vehicle(&self, base: &VehicleConfig) -> Result<VehicleConfig> {
        // The vehicle's envelope is the judge's default: a script changes it only through
        // `envelope(#{ … })`, where relaxing needs a reason (docs/model.md §12).
        if let Some(name) = self.overrides.keys().find(|k| k.starts_with("vehicle.envelope")) {
            return Err(model::error::config_err(format!(
                "override {name} cannot apply: the vehicle's envelope is changed with envelope(#{{ … }}) \
                 in the script, where a limit wider than the vehicle's needs a reason"
            )));
        }
        let mut v = apply_overrides(base, "vehicle.", &self.overrides)?;
        if let Some(speed) = self.tunnel_speed_m_s {
            // The tunnel speed replaces the vehicle's: an override of that speed could not apply.
            if let Some(o) = self.overrides.get("vehicle.speed")
                && o.as_f64() != Some(speed)
            {
                return Err(model::error::config_err(format!(
                    "override vehicle.speed = {o} cannot apply: the plan sets the tunnel speed to {speed} m/s \
                     (tunnel_speed), which replaces the vehicle's speed; override tunnel_speed instead"
                )));
            }
            v.speed = speed;
        }
        Ok(v)
    }
}

/// `TrimMode` is serialised by its own lowercase name and parsed back with `FromStr`.
mod trim_mode_serde {
    use model::trim::TrimMode;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(mode: &TrimMode, s: S) -> Result<S::Ok, S::Error> {
        mode.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<TrimMode, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}
