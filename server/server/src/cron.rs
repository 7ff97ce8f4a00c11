//! Cron expressions for the suite schedule: the classic five fields
//! `minute hour day-of-month month day-of-week`, in UTC. Each field is `*`, a number, a
//! range `a-b`, a step `*/n` or `a-b/n`, or a comma list of those; months and weekdays
//! also by name (`jan`, `mon`); weekday 0 and 7 are Sunday. The two day fields combine as
//! in Vixie cron and cronie: when either field's text starts with `*` (`*`, `*/2`, `*,5`) a
//! day must match both; only when neither does (both restricted) may either one match.

use crate::clock::{civil_from_days, days_from_civil};

/// A parsed schedule.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Cron {
    text: String,
    minute: u64,
    hour: u64,
    dom: u64,
    month: u64,
    dow: u64,
    /// The day-of-month field's text starts with `*` (Vixie cron's DOM_STAR).
    dom_star: bool,
    /// The day-of-week field's text starts with `*` (DOW_STAR).
    dow_star: bool,
}

const MONTHS: [&str; 12] =
    ["jan", "feb", "mar", "apr", "may", "jun", "jul", "aug", "sep", "oct", "nov", "dec"];
const DAYS: [&str; 7] = ["sun", "mon", "tue", "wed", "thu", "fri", "sat"];
const MINUTE_MS: i64 = 60_000;
/// How far ahead a next time is looked for (a 29 February on a Monday is 28 years away at most).
const HORIZON_DAYS: i64 = 366 * 30;

/// What is wrong with one field of a cron expression.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FieldError {
    #[error("{field} '{text}' is not a number")]
    NotANumber { field: &'static str, text: String },
    #[error("{field} {value} is outside {lo}-{hi}")]
    Outside { field: &'static str, value: u32, lo: u32, hi: u32 },
    #[error("{field} step '{text}' is not a number")]
    StepNotANumber { field: &'static str, text: String },
    #[error("{field} step must be at least 1")]
    ZeroStep { field: &'static str },
    #[error("{field} range {from}-{to} runs backwards")]
    Backwards { field: &'static str, from: u32, to: u32 },
    #[error("has {0} fields, not 5")]
    FieldCount(usize),
}

/// A cron expression that does not parse, with the reason.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("cron '{text}': {source} (fields: minute hour day-of-month month day-of-week)")]
pub struct CronError {
    pub text: String,
    pub source: FieldError,
}

/// One field: the allowed values as a bit set, and whether its text starts with `*`.
fn field(
    text: &str,
    name: &'static str,
    lo: u32,
    hi: u32,
    names: &[&str],
    base: u32,
) -> Result<(u64, bool), FieldError> {
    let value = |s: &str| -> Result<u32, FieldError> {
        let lower = s.to_ascii_lowercase();
        if let Some(i) = names.iter().position(|n| *n == lower) {
            return Ok(i as u32 + base);
        }
        let v: u32 = s.parse().map_err(|_| FieldError::NotANumber { field: name, text: s.to_string() })?;
        if v < lo || v > hi {
            return Err(FieldError::Outside { field: name, value: v, lo, hi });
        }
        Ok(v)
    };
    let mut bits = 0u64;
    for part in text.split(',') {
        let (range, step) = match part.split_once('/') {
            Some((r, s)) => {
                let n: u32 =
                    s.parse().map_err(|_| FieldError::StepNotANumber { field: name, text: s.to_string() })?;
                if n == 0 {
                    return Err(FieldError::ZeroStep { field: name });
                }
                (r, n)
            }
            None => (part, 1),
        };
        let (a, b) = match range {
            "*" => (lo, hi),
            r => match r.split_once('-') {
                Some((a, b)) => (value(a)?, value(b)?),
                // `5/15` means from 5 to the end in steps of 15.
                None if step > 1 => (value(r)?, hi),
                None => {
                    let v = value(r)?;
                    (v, v)
                }
            },
        };
        if a > b {
            return Err(FieldError::Backwards { field: name, from: a, to: b });
        }
        for v in (a..=b).step_by(step as usize) {
            bits |= 1 << v;
        }
    }
    Ok((bits, text.starts_with('*')))
}

impl Cron {
    /// Parses five fields; the error names the field and what is wrong with it.
    pub fn parse(text: &str) -> Result<Self, CronError> {
        let fields: Vec<&str> = text.split_whitespace().collect();
        let bad = |source: FieldError| CronError { text: text.to_string(), source };
        if fields.len() != 5 {
            return Err(bad(FieldError::FieldCount(fields.len())));
        }
        let (minute, _) = field(fields[0], "minute", 0, 59, &[], 0).map_err(bad)?;
        let (hour, _) = field(fields[1], "hour", 0, 23, &[], 0).map_err(bad)?;
        let (dom, dom_star) = field(fields[2], "day of month", 1, 31, &[], 0).map_err(bad)?;
        let (month, _) = field(fields[3], "month", 1, 12, &MONTHS, 1).map_err(bad)?;
        let (mut dow, dow_star) = field(fields[4], "day of week", 0, 7, &DAYS, 0).map_err(bad)?;
        if dow & (1 << 7) != 0 {
            dow |= 1;
        }
        Ok(Self { text: fields.join(" "), minute, hour, dom, month, dow, dom_star, dow_star })
    }

    /// The expression as written (single spaces).
    pub fn text(&self) -> &str {
        &self.text
    }

    fn day_matches(&self, dom: i64, weekday: i64) -> bool {
        let d = self.dom & (1 << dom) != 0;
        let w = self.dow & (1 << weekday) != 0;
        // Vixie cron's entry.c/cron.c: (DOM_STAR || DOW_STAR) ? dom && dow : dom || dow.
        if self.dom_star || self.dow_star { d && w } else { d || w }
    }

    /// The first scheduled minute strictly after `after_ms` (ms since the epoch, UTC);
    /// `None` when the expression never matches (e.g. 31 February).
    pub fn next_after(&self, after_ms: i64) -> Option<i64> {
        let first_minute = after_ms.div_euclid(MINUTE_MS) + 1;
        let mut day = first_minute.div_euclid(1440);
        let mut minute_of_day = first_minute.rem_euclid(1440);
        let last_day = day + HORIZON_DAYS;
        while day <= last_day {
            let (_, m, d) = civil_from_days(day);
            let weekday = (day + 4).rem_euclid(7);
            if self.month & (1 << m) != 0 && self.day_matches(d, weekday) {
                for mod_ in minute_of_day..1440 {
                    if self.hour & (1 << (mod_ / 60)) != 0 && self.minute & (1 << (mod_ % 60)) != 0 {
                        return Some((day * 1440 + mod_) * MINUTE_MS);
                    }
                }
            }
            day += 1;
            minute_of_day = 0;
        }
        None
    }
}

/// The first minute of a civil date, ms (for tests and messages).
pub fn date_ms(y: i64, m: i64, d: i64, hour: i64, minute: i64) -> i64 {
    (days_from_civil(y, m, d) * 1440 + hour * 60 + minute) * MINUTE_MS
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::rfc3339;

    fn next(expr: &str, after: &str) -> String {
        let c = Cron::parse(expr).unwrap();
        let t = crate::clock::parse_time(after).unwrap();
        rfc3339(c.next_after(t).unwrap())
    }

    #[test]
    fn nightly_at_two_fires_the_next_two_oclock_strictly_after() {
        assert_eq!(next("0 2 * * *", "2026-12-15T01:59:59Z"), "2026-12-15T02:00:00.000Z");
        assert_eq!(next("0 2 * * *", "2026-12-15T02:00:00Z"), "2026-12-16T02:00:00.000Z");
        assert_eq!(next("0 2 * * *", "2026-12-31T03:00:00Z"), "2027-01-01T02:00:00.000Z");
        assert_eq!(next("30 23 * * *", "2026-12-15T23:30:00.001Z"), "2026-12-16T23:30:00.000Z");
    }

    #[test]
    fn steps_ranges_lists_and_names() {
        assert_eq!(next("*/15 * * * *", "2026-12-15T10:07:00Z"), "2026-12-15T10:15:00.000Z");
        assert_eq!(next("5/20 * * * *", "2026-12-15T10:26:00Z"), "2026-12-15T10:45:00.000Z");
        assert_eq!(next("0 9-17/4 * * *", "2026-12-15T13:01:00Z"), "2026-12-15T17:00:00.000Z");
        assert_eq!(next("0 0 1,15 * *", "2026-12-02T00:00:00Z"), "2026-12-15T00:00:00.000Z");
        // 2026-12-15 is a Tuesday.
        assert_eq!(next("0 3 * * mon-fri", "2026-12-18T04:00:00Z"), "2026-12-21T03:00:00.000Z");
        assert_eq!(next("0 3 * * 7", "2026-12-15T00:00:00Z"), "2026-12-20T03:00:00.000Z");
        assert_eq!(next("0 0 * feb *", "2026-12-15T00:00:00Z"), "2027-02-01T00:00:00.000Z");
        assert_eq!(next("0 0 29 2 *", "2026-12-15T00:00:00Z"), "2028-02-29T00:00:00.000Z");
    }

    #[test]
    fn both_day_fields_restricted_match_either() {
        // The 1st of the month or any Friday: Friday 2026-12-18 comes first.
        assert_eq!(next("0 0 1 * fri", "2026-12-15T00:00:00Z"), "2026-12-18T00:00:00.000Z");
        assert_eq!(next("0 0 1 * fri", "2026-12-26T00:00:00Z"), "2027-01-01T00:00:00.000Z");
    }

    #[test]
    fn a_day_field_starting_with_a_star_makes_the_two_combine_with_and() {
        // Vixie cron / cronie: `*/2` is star-prefixed, so an odd day AND a Monday:
        // not Tuesday 2026-12-01, but Monday 2026-12-07.
        assert_eq!(next("0 3 */2 * mon", "2026-11-30T04:00:00Z"), "2026-12-07T03:00:00.000Z");
        // The star in the day-of-week field: a 1st that is a Sun, Tue, Thu or Sat (0, 2, 4, 6);
        // 2027-01-01 is a Friday, February and March start on Mondays, 2027-04-01 is a Thursday.
        assert_eq!(next("0 0 1 * */2", "2026-12-15T00:00:00Z"), "2027-04-01T00:00:00.000Z");
        // `*,5` starts with a star too (Vixie cron looks at the first character only).
        assert_eq!(next("0 0 *,5 * fri", "2026-12-15T00:00:00Z"), "2026-12-18T00:00:00.000Z");
        // Both plain stars: every day; one restricted, the other `*`: that one alone.
        assert_eq!(next("0 0 * * *", "2026-12-15T00:00:00Z"), "2026-12-16T00:00:00.000Z");
        assert_eq!(next("0 0 10 * *", "2026-12-15T00:00:00Z"), "2027-01-10T00:00:00.000Z");
        assert_eq!(next("0 0 * * sat", "2026-12-15T00:00:00Z"), "2026-12-19T00:00:00.000Z");
        // Both restricted without a star: either (OR), a range too.
        assert_eq!(next("0 0 1-2 * fri", "2026-12-15T00:00:00Z"), "2026-12-18T00:00:00.000Z");
    }

    #[test]
    fn bad_expressions_say_which_field_is_wrong() {
        for (expr, says) in [
            ("0 2 * *", "4 fields"),
            ("61 2 * * *", "minute 61 is outside 0-59"),
            ("0 24 * * *", "hour 24"),
            ("0 2 0 * *", "day of month 0"),
            ("0 2 * 13 *", "month 13"),
            ("0 2 * * 8", "day of week 8"),
            ("*/0 * * * *", "step must be at least 1"),
            ("0 5-2 * * *", "runs backwards"),
            ("x 2 * * *", "minute 'x' is not a number"),
        ] {
            let e = Cron::parse(expr).unwrap_err().to_string();
            assert!(e.contains(says), "{expr}: {e}");
        }
        assert_eq!(Cron::parse("0 0 31 2 *").unwrap().next_after(0), None, "31 February never comes");
    }

    #[test]
    fn date_ms_agrees_with_the_clock() {
        assert_eq!(rfc3339(date_ms(2026, 12, 15, 2, 0)), "2026-12-15T02:00:00.000Z");
    }
}
