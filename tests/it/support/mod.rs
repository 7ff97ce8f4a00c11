//! Shared by the integration tests: the real `hssv serve` ([`server`]) and the rig emulator
//! process ([`rig`]).

pub mod rig;
pub mod server;

use std::time::Duration;

/// The factor every fixed timing budget of the tests is multiplied by: `HSSV_TEST_SLACK`
/// (a number ≥ 1, e.g. 3 on a loaded machine), 1 when unset. A bad value fails loudly.
pub fn slack() -> f64 {
    match std::env::var("HSSV_TEST_SLACK") {
        Err(_) => 1.0,
        Ok(v) => match v.trim().parse::<f64>() {
            Ok(f) if f.is_finite() && f >= 1.0 => f,
            _ => panic!("HSSV_TEST_SLACK={v:?}: a number >= 1 is expected"),
        },
    }
}

/// Whether this is CI (`CI=true`), where a test never skips what `scripts/test-all` installs.
pub fn ci() -> bool {
    std::env::var("CI").is_ok_and(|c| c == "true")
}

/// Says a check was skipped, as the one line `scripts/test-all` counts and lists:
/// `SKIPPED: <test>: <why>`.
pub fn skipped(test: &str, why: &str) {
    eprintln!("SKIPPED: {test}: {why}");
}

/// A tool `scripts/test-all` installs is missing: a failure in CI, else a skip that says so.
pub fn tool_missing(test: &str, why: &str) {
    assert!(!ci(), "{test}: {why} (scripts/test-all installs it in CI)");
    skipped(test, why);
}

/// The last `n` lines of `text`: what a failure message quotes of a long log, so that the
/// message itself (the part a CI summary shows) stays short.
pub fn last_lines(text: &str, n: usize) -> &str {
    let start = text.trim_end().rmatch_indices('\n').nth(n.saturating_sub(1)).map_or(0, |(i, _)| i + 1);
    &text[start..]
}

/// `budget` scaled by [`slack`]: what a test may wait for something that should be fast.
pub fn budget(budget: Duration) -> Duration {
    budget.mul_f64(slack())
}
