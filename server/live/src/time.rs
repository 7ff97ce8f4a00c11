//! The wall-clock stamps the fan-out's messages carry and the server's layers share: integer
//! ms or µs since the Unix epoch, shown as RFC 3339 (UTC).

use std::time::{SystemTime, UNIX_EPOCH};

/// Now, ms since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as i64)
}

/// Now, µs since the Unix epoch (telemetry timestamps for latency measurements).
pub fn now_us() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_micros() as i64)
}

/// `2026-01-02T03:04:05.678Z` for a time in ms since the epoch.
pub fn rfc3339(ms: i64) -> String {
    let (secs, milli) = (ms.div_euclid(1000), ms.rem_euclid(1000));
    let (days, sod) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, d) = model::provenance::civil_from_days(days);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{milli:03}Z", sod / 3600, sod / 60 % 60, sod % 60)
}
