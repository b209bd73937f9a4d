//! Rate-limited warnings for bad input: a misconfigured camera sends the same bad message 30
//! times a second, and the log should say so once, with a count, not flood.

use std::time::{Duration, Instant};

pub struct LogLimiter {
    period: Duration,
    last: Option<Instant>,
    suppressed: u64,
}

impl LogLimiter {
    pub fn new(period: Duration) -> Self {
        LogLimiter { period, last: None, suppressed: 0 }
    }

    /// Returns `Some(suppressed_since_last)` when a message may be logged now.
    pub fn allow(&mut self, now: Instant) -> Option<u64> {
        match self.last {
            Some(t) if now.duration_since(t) < self.period => {
                self.suppressed += 1;
                None
            }
            _ => {
                self.last = Some(now);
                Some(std::mem::take(&mut self.suppressed))
            }
        }
    }

    /// Logs `msg` as a warning if allowed, noting how many were suppressed.
    pub fn warn(&mut self, msg: impl FnOnce() -> String) {
        if let Some(n) = self.allow(Instant::now()) {
            if n > 0 {
                log::warn!("{} ({n} similar messages suppressed)", msg());
            } else {
                log::warn!("{}", msg());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_and_counts() {
        let mut l = LogLimiter::new(Duration::from_secs(5));
        let t0 = Instant::now();
        assert_eq!(l.allow(t0), Some(0));
        assert_eq!(l.allow(t0 + Duration::from_secs(1)), None);
        assert_eq!(l.allow(t0 + Duration::from_secs(2)), None);
        assert_eq!(l.allow(t0 + Duration::from_secs(6)), Some(2));
    }
}
