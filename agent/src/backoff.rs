//! Exponential backoff with jitter, for retries against the sim and the
//! server, and [`Sparse`], which keeps a recurring log line sparse.

use std::time::{Duration, Instant};

use rand::Rng;

/// Exponential backoff with jitter.
#[derive(Clone, Debug)]
pub struct Backoff {
    pub base: Duration,
    pub max: Duration,
    failures: u32,
}

impl Backoff {
    pub fn new(base: Duration, max: Duration) -> Self {
        Self {
            base,
            max,
            failures: 0,
        }
    }
    /// The wait after one more failure: `min(max, base * 2^failures)`, scaled
    /// by a uniform factor in `[0.5, 1]`.
    pub fn fail(&mut self) -> Duration {
        let exp = self.base.saturating_mul(1u32 << self.failures.min(20));
        let d = exp.min(self.max);
        self.failures = self.failures.saturating_add(1);
        d.mul_f64(rand::rng().random_range(0.5..=1.0))
    }
    pub fn reset(&mut self) {
        self.failures = 0;
    }
    pub fn failures(&self) -> u32 {
        self.failures
    }
}

/// Keeps a recurring log line sparse: of a run of occurrences it lets
/// through the 1st, 2nd, 4th, 8th, ... and at least one every
/// [`Sparse::QUIET`] while they go on, so a condition that repeats without
/// end costs a few lines, each with the count so far.
#[derive(Clone, Debug, Default)]
pub struct Sparse {
    count: u64,
    last: Option<Instant>,
}

impl Sparse {
    /// The longest silence while occurrences go on.
    pub const QUIET: Duration = Duration::from_secs(60);

    /// Counts one occurrence; the count so far when this one is to be logged.
    pub fn note(&mut self) -> Option<u64> {
        self.count += 1;
        let now = Instant::now();
        let due = self.count.is_power_of_two() || self.last.is_none_or(|t| now - t >= Self::QUIET);
        if !due {
            return None;
        }
        self.last = Some(now);
        Some(self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparse_lets_through_powers_of_two() {
        let mut s = Sparse::default();
        let logged: Vec<u64> = (0..1000).filter_map(|_| s.note()).collect();
        assert_eq!(logged, [1, 2, 4, 8, 16, 32, 64, 128, 256, 512]);
    }

    #[test]
    fn backoff_grows_with_jitter_and_caps() {
        let mut b = Backoff::new(Duration::from_millis(100), Duration::from_secs(1));
        let d0 = b.fail();
        assert!(d0 >= Duration::from_millis(50) && d0 <= Duration::from_millis(100));
        let d1 = b.fail();
        assert!(d1 >= Duration::from_millis(100) && d1 <= Duration::from_millis(200));
        for _ in 0..30 {
            assert!(b.fail() <= Duration::from_secs(1));
        }
        b.reset();
        assert!(b.fail() <= Duration::from_millis(100));
    }
}
