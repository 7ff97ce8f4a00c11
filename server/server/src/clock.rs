//! Wall-clock times: stored as integer ms since the Unix epoch, shown as RFC 3339 (UTC);
//! parsed from what a request or a file gives; the schedule's [`Clock`]. The stamps
//! themselves are the live fan-out's (`live::time`), shared by every layer above it.

use std::sync::Arc;

pub use live::time::{now_ms, now_us, rfc3339};

/// Days since 1970-01-01 of a civil date (Howard Hinnant's algorithm).
pub(crate) fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The civil date of a day count since 1970-01-01 (one implementation, the runner's).
pub(crate) use model::provenance::civil_from_days;

/// A text that is not a time.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("'{0}' is not a time: use RFC 3339 (2026-01-02T03:04:05Z) or ms since the epoch")]
pub struct BadTime(pub String);

/// Why a clock cannot move so.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ClockError {
    #[error("the system clock cannot be set or advanced")]
    SystemClock,
    #[error("a clock advances by >= 0 ms, not {0}; set it to go back")]
    Backwards(i64),
}

/// Parses a time given as integer ms since the epoch, as RFC 3339 with its offset
/// (`2026-01-02T03:04:05.678Z`, `…+01:00`) or as a bare date `YYYY-MM-DD` (midnight UTC), by
/// `jiff`: an impossible date or time (February 31st, second 60) is an error, never a panic.
pub fn parse_time(s: &str) -> Result<i64, BadTime> {
    let s = s.trim();
    if let Ok(ms) = s.parse::<i64>() {
        return Ok(ms);
    }
    let bad = || BadTime(s.to_string());
    let is_date = s.len() == 10 && s.bytes().all(|c| c.is_ascii_digit() || c == b'-');
    let ts = if is_date {
        let d: jiff::civil::Date = s.parse().map_err(|_| bad())?;
        d.to_zoned(jiff::tz::TimeZone::UTC).map_err(|_| bad())?.timestamp()
    } else {
        // jiff reads a leap second as :59; a stored time cannot hold it, so it is refused.
        if s.get(16..19) == Some(":60") {
            return Err(bad());
        }
        s.parse::<jiff::Timestamp>().map_err(|_| bad())?
    };
    Ok(ts.as_millisecond())
}

/// A test clock's reading: the time, and how many times it was set (a jump, not a passage).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Reading {
    pub now_ms: i64,
    pub jumps: u64,
}

/// The time the suite schedule keeps: the system clock, or (with `test_clock = true`) a
/// clock that stands still until `POST /api/v1/test/clock` sets or advances it, so a test
/// can pass a scheduled time without waiting for it. Cheap to clone.
#[derive(Clone, Debug)]
pub struct Clock {
    test: Option<Arc<tokio::sync::watch::Sender<Reading>>>,
    /// The last reading the schedule has acted on (so a test knows it has looked).
    seen: Arc<std::sync::Mutex<Option<Reading>>>,
}

impl Clock {
    /// The system clock.
    pub fn system() -> Self {
        Self { test: None, seen: Arc::default() }
    }

    /// A test clock standing at `now_ms`.
    pub fn test(now_ms: i64) -> Self {
        let tx = tokio::sync::watch::Sender::new(Reading { now_ms, jumps: 0 });
        Self { test: Some(Arc::new(tx)), seen: Arc::default() }
    }

    /// Records that the schedule has acted on `r` (fired or not).
    pub fn mark_seen(&self, r: Reading) {
        *self.seen.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(r);
    }

    /// The last reading the schedule has acted on.
    pub fn seen(&self) -> Option<Reading> {
        *self.seen.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Whether this is a test clock.
    pub fn is_test(&self) -> bool {
        self.test.is_some()
    }

    /// The current reading (the system clock never jumps).
    pub fn read(&self) -> Reading {
        match &self.test {
            Some(t) => *t.borrow(),
            None => Reading { now_ms: now_ms(), jumps: 0 },
        }
    }

    /// Now, ms since the epoch.
    pub fn now_ms(&self) -> i64 {
        self.read().now_ms
    }

    /// Changes of a test clock (`None` for the system clock).
    pub fn watch(&self) -> Option<tokio::sync::watch::Receiver<Reading>> {
        self.test.as_ref().map(|t| t.subscribe())
    }

    /// Sets a test clock to `ms` (a jump: scheduled times it skips do not fire).
    pub fn set(&self, ms: i64) -> Result<Reading, ClockError> {
        let t = self.test.as_ref().ok_or(ClockError::SystemClock)?;
        t.send_modify(|r| *r = Reading { now_ms: ms, jumps: r.jumps + 1 });
        Ok(*t.borrow())
    }

    /// Moves a test clock forward by `ms` >= 0 (time passes: a scheduled time passed fires).
    pub fn advance(&self, ms: i64) -> Result<Reading, ClockError> {
        let t = self.test.as_ref().ok_or(ClockError::SystemClock)?;
        if ms < 0 {
            return Err(ClockError::Backwards(ms));
        }
        t.send_modify(|r| r.now_ms = r.now_ms.saturating_add(ms));
        Ok(*t.borrow())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_round_trip_through_rfc3339() {
        for ms in [0, 1_700_000_000_123, 951_782_400_000, -86_400_000] {
            assert_eq!(parse_time(&rfc3339(ms)), Ok(ms), "{}", rfc3339(ms));
        }
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(parse_time("2024-02-29"), Ok(1_709_164_800_000));
        assert_eq!(parse_time("2024-02-29T01:00:00+01:00"), Ok(1_709_164_800_000));
        assert_eq!(parse_time("12345"), Ok(12345));
    }

    #[test]
    fn impossible_or_malformed_times_are_errors_not_panics() {
        for bad in [
            "2026-01-01T00:00:00+0\u{e9}00",
            "2026-02-31",
            "2026-01-01T00:00:60Z",
            "2026-13-01",
            "2026-01-01T24:00:00Z",
            "2026-01-01T00:00:00",
            "\u{e9}\u{e9}\u{e9}\u{e9}-\u{e9}\u{e9}-\u{e9}\u{e9}",
            "",
        ] {
            assert!(parse_time(bad).is_err(), "{bad}");
        }
        assert!(parse_time("yesterday").is_err());
        assert!(parse_time("2024-13-01").is_err());
    }
}
