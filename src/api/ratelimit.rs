//! Per-clinic request rate limit: at most `limit` authenticated requests per
//! window (one minute by default, `QuotaSettings::rate_limit_window`) for each
//! clinic, whatever key of the clinic sends them.
//!
//! A fixed window that opens at the clinic's first request after the last
//! window closed (not at wall-clock minute boundaries, so `limit` requests in
//! quick succession always fill it). Over the limit the answer is a 429
//! problem body (`rate_limited`) whose `Retry-After` header is the number of
//! whole seconds until the window closes, rounded up: a retry after that is
//! admitted. The counters live in this process: with several `serve`
//! processes behind a balancer each enforces its own limit. Health and
//! metrics endpoints carry no key and are never limited.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Counters per clinic.
pub struct RateLimiter {
    limit: u32,
    window: Duration,
    windows: Mutex<HashMap<String, (Instant, u32)>>,
}

impl RateLimiter {
    /// `limit` requests per `window` per clinic; `limit == 0` turns it off.
    pub fn new(limit: u32, window: Duration) -> Self {
        RateLimiter { limit, window: window.max(Duration::from_millis(1)), windows: Mutex::default() }
    }

    /// Count one request of `clinic_id`: Ok when admitted, Err(seconds until
    /// the clinic's window closes, at least 1) when over the limit.
    pub fn admit(&self, clinic_id: &str) -> Result<(), u64> {
        self.admit_at(clinic_id, Instant::now())
    }

    fn admit_at(&self, clinic_id: &str, now: Instant) -> Result<(), u64> {
        if self.limit == 0 {
            return Ok(());
        }
        // A poisoned lock means a panic while counting; admitting is the safe side.
        let Ok(mut map) = self.windows.lock() else { return Ok(()) };
        if map.len() > 10_000 {
            // Bound memory: forget windows that have closed.
            map.retain(|_, (opened, _)| now.duration_since(*opened) < self.window);
        }
        let entry = map.entry(clinic_id.to_string()).or_insert((now, 0));
        if now.duration_since(entry.0) >= self.window {
            *entry = (now, 0);
        }
        if entry.1 >= self.limit {
            let left = self.window.saturating_sub(now.duration_since(entry.0));
            let secs = left.as_millis().div_ceil(1000).max(1);
            return Err(u64::try_from(secs).unwrap_or(u64::MAX));
        }
        entry.1 += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limit_per_clinic_and_window() {
        let rl = RateLimiter::new(2, Duration::from_secs(10));
        let t0 = Instant::now();
        assert_eq!(rl.admit_at("a", t0), Ok(()));
        assert_eq!(rl.admit_at("a", t0 + Duration::from_millis(10)), Ok(()));
        // Third in the window: refused until the window (opened at t0) closes.
        assert_eq!(rl.admit_at("a", t0 + Duration::from_millis(2500)), Err(8));
        assert_eq!(rl.admit_at("a", t0 + Duration::from_millis(9999)), Err(1));
        // Another clinic has its own window.
        assert_eq!(rl.admit_at("b", t0 + Duration::from_millis(2500)), Ok(()));
        // Refused requests do not extend the window; a new one opens at t0 + 10 s.
        assert_eq!(rl.admit_at("a", t0 + Duration::from_secs(10)), Ok(()));
        assert_eq!(rl.admit_at("a", t0 + Duration::from_secs(11)), Ok(()));
        assert_eq!(rl.admit_at("a", t0 + Duration::from_secs(12)), Err(8));
    }

    #[test]
    fn zero_is_unlimited() {
        let rl = RateLimiter::new(0, Duration::from_secs(60));
        let t0 = Instant::now();
        for _ in 0..1000 {
            assert_eq!(rl.admit_at("a", t0), Ok(()));
        }
    }
}
