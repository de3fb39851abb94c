//! [`Faults`]: the shared, changeable fault setting, the seeded random
//! source every decision is drawn from, and the counters of what was done.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError, RwLock};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use lcx_proto::faults_api::{Counters, FaultConfig, FaultConfigError, FaultsStatus};

/// A cheaply clonable handle on the proxy's faults: every clone sees and
/// changes the same setting, random source and counters. The proxy reads
/// the setting once per request, so a change applies from the next request
/// on (requests already past their decision are not affected).
#[derive(Clone, Debug)]
pub struct Faults {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    config: RwLock<FaultConfig>,
    rng: Mutex<ChaCha8Rng>,
    seed: u64,
    counts: Counts,
}

#[derive(Debug, Default)]
struct Counts {
    requests: AtomicU64,
    too_large: AtomicU64,
    resets: AtomicU64,
    dropped_requests: AtomicU64,
    forwarded: AtomicU64,
    duplicates: AtomicU64,
    delayed: AtomicU64,
    dropped_responses: AtomicU64,
    upstream_errors: AtomicU64,
    answered: AtomicU64,
}

/// One counter of [`Counters`], for the proxy to add to.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Count {
    Requests,
    TooLarge,
    Resets,
    DroppedRequests,
    Forwarded,
    Duplicates,
    Delayed,
    DroppedResponses,
    UpstreamErrors,
    Answered,
}

/// What happens to one request, drawn all at once when it arrives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Decision {
    pub reset: bool,
    pub drop_req: bool,
    pub delay: Duration,
    pub duplicate: bool,
    pub drop_resp: bool,
}

impl Faults {
    /// A handle starting with `config`, its random source seeded with
    /// `seed`: the same seed and the same order of requests give the same
    /// faults.
    pub fn new(config: FaultConfig, seed: u64) -> Result<Self, FaultConfigError> {
        config.validate()?;
        Ok(Self {
            inner: Arc::new(Inner {
                config: RwLock::new(config),
                rng: Mutex::new(ChaCha8Rng::seed_from_u64(seed)),
                seed,
                counts: Counts::default(),
            }),
        })
    }

    /// The setting in force.
    pub fn config(&self) -> FaultConfig {
        *self
            .inner
            .config
            .read()
            .unwrap_or_else(PoisonError::into_inner)
    }

    /// Replaces the setting (from the next request on) and logs the change;
    /// returns the setting it replaced.
    pub fn set(&self, config: FaultConfig) -> Result<FaultConfig, FaultConfigError> {
        config.validate()?;
        let mut current = self
            .inner
            .config
            .write()
            .unwrap_or_else(PoisonError::into_inner);
        let before = std::mem::replace(&mut *current, config);
        drop(current);
        tracing::info!(from = %before, to = %config, "faults changed");
        Ok(before)
    }

    /// The seed the random source started from.
    pub fn seed(&self) -> u64 {
        self.inner.seed
    }

    /// What `GET /faults` answers now: the setting, the seed, the counters.
    pub fn status(&self) -> FaultsStatus {
        FaultsStatus {
            config: self.config().to_string(),
            seed: self.seed(),
            counters: self.counters(),
        }
    }

    /// The counters so far (each read on its own: a snapshot taken while
    /// requests are in flight may be a request apart between counters).
    pub fn counters(&self) -> Counters {
        let c = &self.inner.counts;
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        Counters {
            requests: get(&c.requests),
            too_large: get(&c.too_large),
            resets: get(&c.resets),
            dropped_requests: get(&c.dropped_requests),
            forwarded: get(&c.forwarded),
            duplicates: get(&c.duplicates),
            delayed: get(&c.delayed),
            dropped_responses: get(&c.dropped_responses),
            upstream_errors: get(&c.upstream_errors),
            answered: get(&c.answered),
        }
    }

    pub(crate) fn count(&self, which: Count) {
        let c = &self.inner.counts;
        let counter = match which {
            Count::Requests => &c.requests,
            Count::TooLarge => &c.too_large,
            Count::Resets => &c.resets,
            Count::DroppedRequests => &c.dropped_requests,
            Count::Forwarded => &c.forwarded,
            Count::Duplicates => &c.duplicates,
            Count::Delayed => &c.delayed,
            Count::DroppedResponses => &c.dropped_responses,
            Count::UpstreamErrors => &c.upstream_errors,
            Count::Answered => &c.answered,
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// Draws one request's fate from the setting in force. Always five
    /// draws, whatever the setting, so that request `n` meets the same
    /// random numbers whichever faults were on for the requests before it.
    pub(crate) fn decide(&self) -> Decision {
        let config = self.config();
        let mut rng = self
            .inner
            .rng
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let draws: [f64; 5] = std::array::from_fn(|_| rng.random::<f64>());
        drop(rng);
        Decision {
            reset: draws[0] < config.reset,
            drop_req: draws[1] < config.drop_req,
            delay: config.delay + config.jitter.mul_f64(draws[2]),
            duplicate: draws[3] < config.duplicate,
            drop_resp: draws[4] < config.drop_resp,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn faults(spec: &str, seed: u64) -> Faults {
        Faults::new(spec.parse().unwrap(), seed).unwrap()
    }

    #[test]
    fn the_same_seed_draws_the_same_decisions() {
        let spec = "drop-req=0.3,drop-resp=0.3,delay=20ms,jitter=10ms,reset=0.05,dup=0.1";
        let (a, b) = (faults(spec, 7), faults(spec, 7));
        let first: Vec<Decision> = (0..100).map(|_| a.decide()).collect();
        let second: Vec<Decision> = (0..100).map(|_| b.decide()).collect();
        assert_eq!(first, second);
        let other: Vec<Decision> = (0..100).map(|_| faults(spec, 8).decide()).collect();
        assert_ne!(first, other);
        assert!(
            first
                .iter()
                .all(|d| d.delay >= Duration::from_millis(20)
                    && d.delay <= Duration::from_millis(30))
        );
    }

    #[test]
    fn probabilities_zero_and_one_never_and_always_happen() {
        let always = faults("drop-req=1,drop-resp=1,reset=1,dup=1", 1);
        let never = faults("none", 1);
        for _ in 0..1000 {
            let d = always.decide();
            assert!(d.reset && d.drop_req && d.duplicate && d.drop_resp);
            let d = never.decide();
            assert!(!(d.reset || d.drop_req || d.duplicate || d.drop_resp));
            assert_eq!(d.delay, Duration::ZERO);
        }
    }

    #[test]
    fn a_change_applies_to_the_next_decision_and_is_seen_by_clones() {
        let f = faults("none", 3);
        let clone = f.clone();
        assert!(!f.decide().drop_req);
        let before = clone.set("drop-req=1".parse().unwrap()).unwrap();
        assert!(before.is_none());
        assert!(f.decide().drop_req);
        assert_eq!(f.config().to_string(), "drop-req=1");
        assert!(
            f.set(FaultConfig {
                reset: 2.0,
                ..FaultConfig::NONE
            })
            .is_err()
        );
        assert_eq!(f.config().to_string(), "drop-req=1");
    }

    #[test]
    fn counters_count_per_kind() {
        let f = faults("none", 0);
        f.count(Count::Requests);
        f.count(Count::Requests);
        f.count(Count::Forwarded);
        let c = f.counters();
        assert_eq!((c.requests, c.forwarded, c.answered), (2, 1, 0));
    }
}
