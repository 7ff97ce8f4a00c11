//! Per-token request rate: a token bucket per token, refilled at
//! `limits.rate_per_s` up to `limits.rate_burst`. A request that finds the bucket empty is
//! answered 429 with how long to wait. The other limits are checked where their input is
//! read (script and sweep size in `submission`, subscriptions in `live`).

use std::collections::HashMap;
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

/// Buckets by token id.
#[derive(Debug)]
pub struct RateLimiter {
    per_s: f64,
    burst: f64,
    buckets: Mutex<HashMap<i64, (f64, Instant)>>,
}

impl RateLimiter {
    /// A limiter of `per_s` requests a second on average, `burst` at once.
    pub fn new(per_s: f64, burst: f64) -> Self {
        Self { per_s, burst, buckets: Mutex::new(HashMap::new()) }
    }

    /// Takes one request from `token`'s bucket, or says how long until one is there.
    pub fn take(&self, token: i64) -> Result<(), Duration> {
        self.take_at(token, Instant::now())
    }

    fn take_at(&self, token: i64, now: Instant) -> Result<(), Duration> {
        let mut buckets = self.buckets.lock().unwrap_or_else(PoisonError::into_inner);
        let (level, at) = buckets.entry(token).or_insert((self.burst, now));
        let elapsed = now.saturating_duration_since(*at).as_secs_f64();
        *level = (*level + elapsed * self.per_s).min(self.burst);
        *at = now;
        if *level >= 1.0 {
            *level -= 1.0;
            Ok(())
        } else {
            Err(Duration::from_secs_f64((1.0 - *level) / self.per_s))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bucket_allows_its_burst_then_the_rate() {
        let r = RateLimiter::new(2.0, 3.0);
        let t0 = Instant::now();
        for _ in 0..3 {
            assert!(r.take_at(1, t0).is_ok());
        }
        let wait = r.take_at(1, t0).unwrap_err();
        assert!((wait.as_secs_f64() - 0.5).abs() < 1e-9, "{wait:?}");
        assert!(r.take_at(2, t0).is_ok(), "each token has its own bucket");
        assert!(r.take_at(1, t0 + Duration::from_millis(500)).is_ok(), "refilled at 2/s");
        assert!(r.take_at(1, t0 + Duration::from_millis(500)).is_err());
    }
}
