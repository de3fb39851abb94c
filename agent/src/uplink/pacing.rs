//! When, and how often, the uplink talks to the server: the exchange owed
//! next, the page budget of a decision, the retry and resync backoffs, and
//! the log lines kept sparse.

use std::error::Error;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use lcx_proto::agent_api::ServerCondition;
use tokio::sync::watch;

use super::{PAGE_REFILL, PAGES_PER_DECISION, STOPPING_RETRY, Shared, UplinkConfig, UplinkError};
use crate::backoff::{Backoff, Sparse};
use crate::metrics::AgentMetrics;

/// The next exchange the uplink owes the server.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Job {
    /// Rebuild the replica from version 0.
    Resync,
    /// Send the outbox.
    Flush,
    /// Pull the next page after the replica's version.
    Page,
    /// Hand peers' observations to the server (radio mode).
    Relay,
}

/// What is owed, if anything. While stopping only the outbox counts (a
/// resync only where the outbox cannot be sent without one). Nothing while
/// the server is out of reach.
pub(super) fn next_job(shared: &Shared, stopping: bool) -> Option<Job> {
    if !shared.reachable.load(Relaxed) {
        return None;
    }
    let ob = shared.outbox();
    let pending = ob.pending_len() > 0;
    if stopping && !pending {
        None
    } else if ob.needs_resync() {
        Some(Job::Resync)
    } else if pending {
        Some(Job::Flush)
    } else if !shared.relay().waiting.is_empty() {
        Some(Job::Relay)
    } else if ob.is_behind() && !stopping {
        Some(Job::Page)
    } else {
        None
    }
}

/// Pages pulled at one decision of the driving loop.
#[derive(Debug)]
pub(super) struct PageBudget {
    step: u64,
    /// When the budget was last renewed.
    renewed: Instant,
    used: u32,
}

impl PageBudget {
    fn new() -> Self {
        Self {
            step: 0,
            renewed: Instant::now(),
            used: 0,
        }
    }

    /// Takes one page at decision `step`; false when its budget is spent.
    pub(super) fn take(&mut self, step: u64) -> bool {
        if step != self.step || self.renewed.elapsed() >= PAGE_REFILL {
            self.step = step;
            self.renewed = Instant::now();
            self.used = 0;
        }
        if self.used >= PAGES_PER_DECISION {
            return false;
        }
        self.used += 1;
        true
    }
}

/// When the uplink may next talk to the server, and what it logs.
pub(super) struct Pacing {
    /// Retries of failed exchanges; reset by any success.
    backoff: Backoff,
    retry_at: Option<Instant>,
    /// Resyncs; reset only by an ack that applied cleanly.
    resync_backoff: Backoff,
    /// When the resync now owed is due (set when it is first owed).
    resync_at: Option<Instant>,
    pub(super) pages: PageBudget,
    resync_log: Sparse,
    refused_log: Sparse,
}

impl Pacing {
    pub(super) fn new(config: &UplinkConfig) -> Self {
        Self {
            backoff: Backoff::new(config.backoff_base, config.backoff_max),
            retry_at: None,
            resync_backoff: Backoff::new(config.backoff_base, config.backoff_max),
            resync_at: None,
            pages: PageBudget::new(),
            resync_log: Sparse::default(),
            refused_log: Sparse::default(),
        }
    }

    /// When `job` may go (`None`: now). A resync first owed now is given
    /// its backoff window. While stopping, a retry is due within
    /// [`STOPPING_RETRY`] (until the final flush's deadline); a resync keeps
    /// its window.
    pub(super) fn due(&mut self, job: Job, stopping: bool) -> Option<Instant> {
        let now = Instant::now();
        if job == Job::Resync && self.resync_at.is_none() {
            self.resync_at = Some(now + self.resync_backoff.fail());
        }
        let resync_at = self.resync_at.filter(|_| job == Job::Resync);
        let retry_at = match self.retry_at {
            Some(at) if stopping => Some(at.min(now + STOPPING_RETRY)),
            at => at,
        };
        retry_at.max(resync_at)
    }
}

/// Books the outcome of one exchange: resets or advances the backoffs, logs
/// (sparingly), counts. `Err` with the server's message when it refused the
/// observations for good.
/// `cause` is why a resync was owed, for its log line.
pub(super) fn after_exchange(
    shared: &Shared,
    pace: &mut Pacing,
    (job, cause): (Job, Option<ServerCondition>),
    result: Result<(), UplinkError>,
) -> Result<(), String> {
    match result {
        Ok(()) => {
            pace.backoff.reset();
            pace.retry_at = None;
            if job == Job::Resync {
                pace.resync_at = None;
                log_resync(shared, &mut pace.resync_log, cause);
            }
            if job == Job::Flush && !shared.outbox().needs_resync() {
                pace.resync_backoff.reset();
            }
            Ok(())
        }
        Err(UplinkError::Refused(message)) => Err(message),
        Err(e) => {
            if let Some(condition) = e.refused_answer() {
                AgentMetrics::add(&shared.metrics.answers_refused, 1);
                shared.metrics.note_condition(condition);
                if let Some(n) = pace.refused_log.note() {
                    tracing::warn!(
                        error = &e as &dyn Error,
                        %condition,
                        refused = n,
                        "refused the server's answer; retrying with backoff"
                    );
                }
            }
            pace.retry_at = Some(Instant::now() + note_failure(shared, &mut pace.backoff, &e));
            Ok(())
        }
    }
}

/// The line of a resync, logged sparingly (the 1st, 2nd, 4th, 8th, ... and
/// at least once a minute while they go on).
fn log_resync(shared: &Shared, log: &mut Sparse, cause: Option<ServerCondition>) {
    let resyncs = shared.metrics.resyncs.load(Relaxed);
    if log.note().is_none() {
        return;
    }
    let (version, behind) = {
        let ob = shared.outbox();
        (ob.replica().version(), ob.is_behind())
    };
    tracing::info!(
        version,
        more = behind,
        resyncs,
        cause = cause.map_or("", ServerCondition::as_str),
        "replica resynced from version 0"
    );
}

/// Waits for the time `at`, if one is set and not reached, or for `stop`
/// to change; true when the next exchange is due now.
pub(super) async fn retry_due(at: Option<Instant>, stop: &mut watch::Receiver<bool>) -> bool {
    let Some(at) = at else {
        return true;
    };
    if Instant::now() >= at {
        return true;
    }
    tokio::select! {
        _ = tokio::time::sleep_until(at.into()) => {}
        _ = stop.changed() => {}
    }
    Instant::now() >= at
}

/// Counts a failed exchange and logs it (a warning at the fifth failure in
/// a row); returns how long to wait before the next.
fn note_failure(shared: &Shared, backoff: &mut Backoff, e: &UplinkError) -> Duration {
    AgentMetrics::add(&shared.metrics.retries, 1);
    let wait = backoff.fail();
    tracing::debug!(
        error = e as &dyn Error,
        wait_ms = wait.as_millis() as u64,
        failures = backoff.failures(),
        "server exchange failed; retrying"
    );
    if backoff.failures() == 5 {
        tracing::warn!(
            error = e as &dyn Error,
            "server unreachable or failing; observations are kept and resent"
        );
    }
    wait
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_budget_is_per_decision() {
        let mut b = PageBudget::new();
        let taken = (0..10).filter(|_| b.take(7)).count();
        assert_eq!(taken, PAGES_PER_DECISION as usize);
        assert!(b.take(8), "a new decision renews it");
    }

    #[test]
    fn resyncs_back_off_and_keep_their_window_while_stopping() {
        let mut config = UplinkConfig::new("http://127.0.0.1:9");
        config.backoff_base = Duration::from_millis(100);
        config.backoff_max = Duration::from_secs(10);
        let mut pace = Pacing::new(&config);
        let mut waits = Vec::new();
        for _ in 0..4 {
            let t = Instant::now();
            waits.push(pace.due(Job::Resync, false).unwrap() - t);
            // the resync happened
            pace.resync_at = None;
        }
        // 100 ms doubling, jitter x [0.5, 1]
        for (k, w) in waits.iter().enumerate() {
            let full = Duration::from_millis(100 << k);
            assert!(
                *w >= full / 2 - Duration::from_millis(5) && *w <= full,
                "{k}: {w:?}"
            );
        }
        // a flush is not held back by a resync window
        pace.resync_at = Some(Instant::now() + Duration::from_secs(9));
        assert_eq!(pace.due(Job::Flush, false), None);
        // while stopping a retry is due soon; a resync keeps its window
        pace.retry_at = Some(Instant::now() + Duration::from_secs(9));
        assert!(pace.due(Job::Flush, true).unwrap() <= Instant::now() + STOPPING_RETRY);
        assert!(pace.due(Job::Resync, true).unwrap() > Instant::now() + Duration::from_secs(8));
    }
}
