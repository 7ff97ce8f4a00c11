//! Where a report came from: the hssv version, the git commit it was built from (given by the
//! caller: `chart::GIT_COMMIT`), the host, and UTC times, for JUnit, HTML and `/metrics`.

use std::time::{SystemTime, UNIX_EPOCH};

/// The hssv version.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// Now, ms since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as i64)
}

/// This machine's host name (the kernel's), or "unknown".
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// The civil date (year, month, day) of a day count since 1970-01-01 (Howard Hinnant's algorithm).
pub fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

/// `2026-01-02T03:04:05` (UTC, whole seconds, no zone: JUnit's `timestamp`) of ms since the epoch.
pub fn utc_seconds(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let (days, sod) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, d) = civil_from_days(days);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}", sod / 3600, sod / 60 % 60, sod % 60)
}

/// What a suite report records about its making.
#[derive(Clone, Debug, PartialEq)]
pub struct Provenance {
    /// When the suite was judged (its end), ms since the epoch.
    pub judged_ms: i64,
    pub hostname: String,
    pub version: String,
    pub commit: String,
    /// `sha256:…` of the baseline file as read, or "none" when there was none.
    pub baseline_hash: String,
}

impl Provenance {
    /// This build (`commit`) on this host, judged now, with the baseline file's hash.
    pub fn here(commit: &str, baseline_hash: String) -> Self {
        Self {
            judged_ms: now_ms(),
            hostname: hostname(),
            version: VERSION.into(),
            commit: commit.into(),
            baseline_hash,
        }
    }

    /// The hash of the baseline file at `path` (its bytes), or "none" if it cannot be read.
    pub fn baseline_hash_of(path: &std::path::Path) -> String {
        std::fs::read(path)
            .map(|b| crate::hash::source_hash(&String::from_utf8_lossy(&b)))
            .unwrap_or_else(|_| "none".into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_times_are_civil_dates() {
        assert_eq!(utc_seconds(0), "1970-01-01T00:00:00");
        assert_eq!(utc_seconds(951_782_400_000 + 3_723_456), "2000-02-29T01:02:03");
        assert_eq!(utc_seconds(-1), "1969-12-31T23:59:59");
        assert!(!hostname().is_empty());
    }
}
