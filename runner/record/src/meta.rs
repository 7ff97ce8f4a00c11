//! Run-level facts stored as MCAP `Metadata` records: `run` when the file is opened,
//! `results` when it is finished.

use std::collections::BTreeMap;

/// Name of the metadata record written when a run starts.
pub const RUN: &str = "run";
/// Name of the metadata record written when a run is finished.
pub const RESULTS: &str = "results";

/// Key of the `run` record holding the run's start, ns since the Unix epoch. Files without it
/// (older recordings) count log time from zero.
pub const START_NS: &str = "start_time_unix_ns";

/// UTC date and time of `ns` since the Unix epoch, RFC 3339 with milliseconds.
pub fn rfc3339(ns: u64) -> String {
    let (secs, ms) = (ns / 1_000_000_000, (ns / 1_000_000) % 1000);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    let (h, m, s) = (rem / 3600, (rem / 60) % 60, rem % 60);
    format!("{year:04}-{month:02}-{day:02}T{h:02}:{m:02}:{s:02}.{ms:03}Z")
}

/// What identifies a run, written as the `run` metadata record before any sample.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunInfo {
    /// Scenario name or path, as the engineer knows it.
    pub scenario: String,
    /// Hash of the scenario source the plan was compiled from.
    pub scenario_hash: String,
    /// The compiled plan, as JSON.
    pub plan_json: String,
    /// The run's parameters (overrides, swept values), as JSON.
    pub parameters_json: String,
    pub seed: u64,
    /// `sim`, `rig` or `nonlinear`.
    pub backend: String,
    pub controller_id: String,
    pub controller_hash: String,
    pub vehicle: String,
    /// Wall-clock time of the run's start (t = 0), ns since the Unix epoch: every message's
    /// log time is this plus its time from the start.
    pub start_unix_ns: u64,
    /// Further facts (e.g. sweep index, tunnel session); must not reuse the keys above.
    pub extra: BTreeMap<String, String>,
}

/// What a finished run concluded, written as the `results` metadata record.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Results {
    /// The run's verdict (`pass`, `fail`, `inconclusive`, `aborted`, `error`).
    pub verdict: String,
    /// Metric name → value, already formatted.
    pub metrics: BTreeMap<String, String>,
}

impl Results {
    /// Results from numeric metrics, formatted as shortest round-trip decimals.
    pub fn from_values(verdict: &str, values: &BTreeMap<String, f64>) -> Self {
        let metrics = values.iter().map(|(k, v)| (k.clone(), format_metric(*v))).collect();
        Self { verdict: verdict.into(), metrics }
    }
}

/// A metric value as text: shortest form that parses back to the same f64; `NaN`/`inf` as words.
fn format_metric(v: f64) -> String {
    if v.is_finite() { zmij::Buffer::new().format_finite(v).to_owned() } else { v.to_string() }
}

/// The `run` record's map: every field of `info` plus the software version.
pub fn run_map(info: &RunInfo) -> BTreeMap<String, String> {
    let mut m = info.extra.clone();
    let mut put = |k: &str, v: &str| {
        m.insert(k.into(), v.into());
    };
    put("scenario", &info.scenario);
    put("scenario_hash", &info.scenario_hash);
    put("plan", &info.plan_json);
    put("parameters", &info.parameters_json);
    put("seed", &info.seed.to_string());
    put("backend", &info.backend);
    put("controller_id", &info.controller_id);
    put("controller_hash", &info.controller_hash);
    put("vehicle", &info.vehicle);
    put(START_NS, &info.start_unix_ns.to_string());
    put("start_time", &rfc3339(info.start_unix_ns));
    put("software_version", env!("CARGO_PKG_VERSION"));
    m
}

/// The `results` record's map: `verdict` plus one `metric.NAME` key per metric.
pub fn results_map(r: &Results, samples: u64) -> BTreeMap<String, String> {
    let mut m: BTreeMap<String, String> =
        r.metrics.iter().map(|(k, v)| (format!("metric.{k}"), v.clone())).collect();
    m.insert("verdict".into(), r.verdict.clone());
    m.insert("samples".into(), samples.to_string());
    m
}

#[cfg(test)]
mod tests {
    #[test]
    fn start_times_are_written_as_utc_dates() {
        assert_eq!(super::rfc3339(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(super::rfc3339(951_782_400_123_000_000), "2000-02-29T00:00:00.123Z");
        assert_eq!(super::rfc3339(1_797_465_600_000_000_000), "2026-12-17T00:00:00.000Z");
    }
}
