//! The uplink task: flushes the [`Outbox`] to the server and keeps its
//! replica in step, in the background of the driving loop.
//!
//! - One request in flight at a time; it carries every pending observation
//!   (`POST /v1/observations`), and what is queued meanwhile goes with the
//!   next one.
//! - Every request has a timeout; failures back off exponentially with
//!   jitter ([`Backoff`](crate::backoff::Backoff)) and are retried, and the driving loop never waits
//!   for the network (it only takes the outbox lock to encode and to push).
//! - A replica marked stale is rebuilt from `GET /complex?since=0`. Rebuilds
//!   back off too (a backoff of their own, reset only by an ack that applies
//!   cleanly), so a server that answers 409 `ahead_of_server` forever, or
//!   whose every delta is wrong, costs one rebuild per backoff window.
//! - An answer carries at most `MAX_DELTA_SIMPLICES` simplices; when the
//!   server says `more`, the rest is pulled page by page with
//!   `GET /complex?since=V`, at most [`PAGES_PER_DECISION`] pages per
//!   decision of the driving loop (the rest at the next), so a server that
//!   always says `more` cannot keep the uplink, or a settling lockstep
//!   decision, busy.
//! - No answer is read past [`crate::answer::MAX_ANSWER_BYTES`]; an answer
//!   the agent cannot take (too large, not the JSON it should be, counts
//!   that do not add up, a `more` that brings nothing) fails its exchange,
//!   which is retried with backoff, and acknowledges nothing.

use std::error::Error;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lcx_proto::agent_api::ServerCondition;
use lcx_proto::complex::{ComplexError, LandmarkId};
use lcx_proto::team::TeamObservation;
use tokio::sync::{Notify, watch};

use crate::answer::AnswerError;
use crate::auth::SharedToken;
use crate::metrics::AgentMetrics;
use crate::outbox::{Outbox, PushOutcome};

mod exchange;
mod pacing;

use pacing::{Job, Pacing, after_exchange, next_job, retry_due};

/// Most `GET /complex?since=V` pages after the replica's version the
/// uplink pulls per decision of the driving loop: 4 pages of
/// `MAX_DELTA_SIMPLICES`, 65,536 simplices (a 395,000-simplex complex
/// arrives within 7 decisions); past that the rest waits for the next
/// decision, or for [`PAGE_REFILL`] without one. (A resync's first page is
/// paced by the resync backoff instead.)
pub const PAGES_PER_DECISION: u32 = 4;

/// How long a spent page budget lasts without a new decision (an uplink
/// with no loop deciding, or a decision that holds for long): then it is
/// renewed, so paging goes on at [`PAGES_PER_DECISION`] a second at most.
pub const PAGE_REFILL: Duration = Duration::from_secs(1);

/// While stopping, the longest wait of a retry: the final flush tries
/// again this often until its deadline.
const STOPPING_RETRY: Duration = Duration::from_millis(100);

/// How often an uplink whose page budget is spent looks whether the driving
/// loop has decided again (a settling decision wakes it at once).
const PAGE_POLL: Duration = Duration::from_millis(20);

/// Settings of the uplink.
#[derive(Clone, Debug)]
pub struct UplinkConfig {
    /// Server base URL, e.g. `http://127.0.0.1:7700`.
    pub server: String,
    /// Sent with every request when set.
    pub token: SharedToken,
    /// Timeout of each request.
    pub request_timeout: Duration,
    /// First wait of a retry, and of a resync after the first.
    pub backoff_base: Duration,
    /// Longest wait of a retry or a resync.
    pub backoff_max: Duration,
    /// Where each acknowledgement is appended as an [`AckRecord`] line the
    /// moment it arrives (unbuffered: a SIGKILL right after keeps it), so a
    /// checker can tell acknowledged observations from unacknowledged ones
    /// after the agent died.
    ///
    /// [`AckRecord`]: lcx_proto::agent_api::AckRecord
    pub acks_log: Option<Arc<Mutex<std::fs::File>>>,
}

impl UplinkConfig {
    pub fn new(server: impl Into<String>) -> Self {
        Self {
            server: server.into().trim_end_matches('/').to_string(),
            token: SharedToken::default(),
            request_timeout: Duration::from_secs(2),
            backoff_base: Duration::from_millis(50),
            backoff_max: Duration::from_secs(5),
            acks_log: None,
        }
    }
}

/// Why one exchange with the server failed.
#[derive(Debug, thiserror::Error)]
pub enum UplinkError {
    #[error(transparent)]
    Http(#[from] reqwest::Error),
    #[error("cannot read the server's answer")]
    Answer(#[from] AnswerError),
    #[error("server answered {status}: {body}")]
    Status { status: u16, body: String },
    #[error("cannot parse the server's answer")]
    Parse(#[from] serde_json::Error),
    #[error("the server's snapshot has no update")]
    NoUpdate,
    /// The ack's counts do not account for the observations sent: nothing
    /// of the request is taken as acknowledged.
    #[error(
        "the server's ack counts {accepted} accepted and {duplicates} duplicates of {sent} observations sent"
    )]
    Inconsistent {
        accepted: u64,
        duplicates: u64,
        sent: usize,
    },
    /// A page says `more` but brings nothing past the replica's version.
    #[error("the server says it has more after version {version} but sent nothing new")]
    NoProgress { version: u64 },
    #[error("cannot rebuild the replica")]
    Replica(#[from] ComplexError),
    /// A 409 `seq_conflict`, or a 401/403 for the token: resending cannot help.
    #[error("the server refused the observations: {0}")]
    Refused(String),
}

impl UplinkError {
    /// The condition of an answer the agent would not take, if this is one.
    fn refused_answer(&self) -> Option<ServerCondition> {
        match self {
            UplinkError::Answer(AnswerError::TooLarge { .. }) => {
                Some(ServerCondition::AnswerTooLarge)
            }
            UplinkError::Parse(_) | UplinkError::NoUpdate | UplinkError::Inconsistent { .. } => {
                Some(ServerCondition::BadAnswer)
            }
            UplinkError::NoProgress { .. } => Some(ServerCondition::NoProgress),
            UplinkError::Replica(_) => Some(ServerCondition::BadDelta),
            _ => None,
        }
    }
}

struct Shared {
    outbox: Mutex<Outbox>,
    notify: Notify,
    metrics: Arc<AgentMetrics>,
    /// Set when the server refused the observations for good; the task
    /// has stopped and the run must end as an error.
    refused: Mutex<Option<String>>,
    /// Bumped after every exchange with the server (answered or failed),
    /// when the uplink starts a backoff wait or stops paging for a decision,
    /// and when the task ends: [`Uplink::settle`] re-checks the outbox then.
    exchanged: watch::Sender<u64>,
    /// The uplink is waiting out a backoff (the last exchange failed, or a
    /// resync waits its turn): settling is pointless until it is over, so
    /// [`Uplink::settle`] does not wait.
    failing: AtomicBool,
    /// One more than the decision count at which the page budget was spent
    /// (0: never): the replica is as far as it gets at that decision.
    pages_spent_at: AtomicU64,
    /// The server can be reached (always in global mode; in radio mode
    /// while the base station is in reach). Out of reach the uplink starts
    /// no exchange and there is nothing to settle.
    reachable: AtomicBool,
    /// Radio mode: peers' observations to hand to the server
    /// (`POST /v1/relay`), after this agent's own.
    relay: Mutex<RelayQueue>,
}

/// Peers' observations waiting for the server, and what became of those sent.
#[derive(Debug, Default)]
pub(crate) struct RelayQueue {
    pub(crate) waiting: std::collections::VecDeque<TeamObservation>,
    /// Stored by the server as new.
    pub(crate) accepted: u64,
    /// Refused by the server (a tag that is not the maker's, a conflict,
    /// a batch it would not take).
    pub(crate) refused: u64,
    /// Not sent: the base's complex held every face already.
    pub(crate) skipped: u64,
}

/// Most peers' observations waiting for the server; past it the oldest are
/// dropped (they stay in the team replica and travel on by radio).
pub const MAX_RELAY_WAITING: usize = 1 << 20;

impl Shared {
    fn outbox(&self) -> std::sync::MutexGuard<'_, Outbox> {
        self.outbox.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn relay(&self) -> std::sync::MutexGuard<'_, RelayQueue> {
        self.relay.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn bump(&self) {
        self.exchanged.send_modify(|n| *n = n.wrapping_add(1));
    }

    /// Marks the replica for a rebuild and records why.
    fn mark_resync(&self, cause: ServerCondition) {
        self.outbox().mark_resync(cause);
        self.metrics.note_condition(cause);
    }
}

/// The background task that flushes the outbox, and the handle to it.
pub struct Uplink {
    shared: Arc<Shared>,
    stop: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl Uplink {
    /// Starts the task (on the current tokio runtime).
    pub fn start(outbox: Outbox, config: UplinkConfig, metrics: Arc<AgentMetrics>) -> Self {
        let shared = Arc::new(Shared {
            outbox: Mutex::new(outbox),
            notify: Notify::new(),
            metrics,
            refused: Mutex::new(None),
            exchanged: watch::channel(0).0,
            failing: AtomicBool::new(false),
            pages_spent_at: AtomicU64::new(0),
            reachable: AtomicBool::new(true),
            relay: Mutex::new(RelayQueue::default()),
        });
        let (stop, stop_rx) = watch::channel(false);
        let client = reqwest::Client::builder()
            // below the server's idle timeout (10 s by default), so the
            // agent never reuses a connection the server is closing
            .pool_idle_timeout(Duration::from_secs(5))
            .build()
            .unwrap_or_else(|_| reqwest::Client::new());
        let task = tokio::spawn(run_uplink(shared.clone(), config, client, stop_rx));
        Self { shared, stop, task }
    }

    /// Why the server refused the observations for good, once it has.
    pub fn refused(&self) -> Option<String> {
        self.shared
            .refused
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Runs `f` on the outbox (briefly; never across an await).
    pub fn with_outbox<R>(&self, f: impl FnOnce(&mut Outbox) -> R) -> R {
        f(&mut self.shared.outbox())
    }

    /// Whether the server can be reached (radio mode: the base station is in
    /// reach). Coming into reach wakes the task to flush what waited.
    pub fn set_reachable(&self, reachable: bool) {
        if !self.shared.reachable.swap(reachable, Relaxed) && reachable {
            self.shared.notify.notify_one();
        }
    }

    /// Queues peers' observations for the server (radio mode); they go once
    /// the server is in reach and this agent's own are sent.
    pub fn queue_relay(&self, items: Vec<TeamObservation>) {
        if items.is_empty() {
            return;
        }
        let mut relay = self.shared.relay();
        relay.waiting.extend(items);
        while relay.waiting.len() > MAX_RELAY_WAITING {
            relay.waiting.pop_front();
        }
        drop(relay);
        self.shared.notify.notify_one();
    }

    /// Peers' observations the server stored as new, those it refused, and
    /// those not sent because the base's complex held them already.
    pub fn relay_counts(&self) -> [u64; 3] {
        let relay = self.shared.relay();
        [relay.accepted, relay.refused, relay.skipped]
    }

    /// Offers an observation and wakes the task to flush it.
    pub fn push(&self, landmarks: &[LandmarkId]) -> PushOutcome {
        self.push_at(landmarks, None)
    }

    /// [`Uplink::push`] of an observation made at sim tick `tick`.
    pub fn push_at(&self, landmarks: &[LandmarkId], tick: Option<u64>) -> PushOutcome {
        let out = self.with_outbox(|ob| {
            let o = ob.push_at(landmarks, tick);
            self.shared
                .metrics
                .pending
                .store(ob.pending_len() as u64, Relaxed);
            o
        });
        let m = &self.shared.metrics;
        match &out {
            PushOutcome::Queued(_) => {
                AgentMetrics::add(&m.observations, 1);
                self.shared.notify.notify_one();
            }
            PushOutcome::Redundant => AgentMetrics::add(&m.observations_dropped_redundant, 1),
            PushOutcome::Full => AgentMetrics::add(&m.observations_refused_full, 1),
            PushOutcome::Invalid(e) => {
                tracing::warn!(error = e as &dyn Error, "observation not queued: invalid")
            }
        }
        out
    }

    /// Waits until every queued observation is acknowledged and the replica
    /// holds every change the answers announced (or all this decision's
    /// page budget pulled), at most `limit`. True when settled; false on the
    /// limit, at once while the uplink waits out a backoff (an outage costs
    /// one `limit`, not one per decision), or when the task stopped
    /// (refused, shut down) with something still pending. True at once
    /// while the server is out of reach: nothing can be exchanged.
    ///
    /// A lockstep agent settles before it acts, so its next decision sees
    /// the server's answer to everything it sent before.
    pub async fn settle(&self, limit: Duration) -> bool {
        if !self.shared.reachable.load(Relaxed) {
            return true;
        }
        let mut changed = self.shared.exchanged.subscribe();
        // a new decision: a page budget spent at the last one is renewed
        self.shared.notify.notify_one();
        let settled = || {
            let step = self.shared.metrics.decisions.load(Relaxed);
            let spent = self.shared.pages_spent_at.load(Relaxed) == step.wrapping_add(1);
            let ob = self.shared.outbox();
            let relayed = self.shared.relay().waiting.is_empty();
            ob.pending_len() == 0 && relayed && !ob.needs_resync() && (!ob.is_behind() || spent)
        };
        let waited = tokio::time::timeout(limit, async {
            loop {
                changed.borrow_and_update();
                if settled()
                    || self.shared.failing.load(Relaxed)
                    || self.refused().is_some()
                    || self.task.is_finished()
                {
                    return;
                }
                if changed.changed().await.is_err() {
                    return;
                }
            }
        })
        .await;
        waited.is_ok() && settled()
    }

    /// Stops the task after a last flush attempt that gives up at `deadline`.
    /// Returns the observations still pending (not acknowledged).
    pub async fn shutdown(mut self, deadline: Duration) -> usize {
        self.shutdown_keep(deadline).await
    }

    /// [`Uplink::shutdown`] that keeps the handle, so the outbox and replica
    /// can still be read (pushes are no longer sent).
    pub async fn shutdown_keep(&mut self, deadline: Duration) -> usize {
        let _ = self.stop.send(true);
        self.shared.notify.notify_one();
        if !self.task.is_finished()
            && tokio::time::timeout(deadline, &mut self.task)
                .await
                .is_err()
        {
            self.task.abort();
            let _ = (&mut self.task).await;
        }
        self.shared.outbox().pending_len()
    }
}

async fn run_uplink(
    shared: Arc<Shared>,
    config: UplinkConfig,
    client: reqwest::Client,
    mut stop: watch::Receiver<bool>,
) {
    let mut pace = Pacing::new(&config);
    let mut batch_no = 0u64;
    loop {
        // a dropped handle stops the task as a shutdown would
        let stopping = *stop.borrow() || stop.has_changed().is_err();
        let Some(job) = next_job(&shared, stopping) else {
            if stopping {
                return;
            }
            tokio::select! {
                _ = shared.notify.notified() => {}
                _ = stop.changed() => {}
            }
            continue;
        };
        let due = pace.due(job, stopping);
        if due.is_some_and(|at| at > Instant::now()) && !shared.failing.swap(true, Relaxed) {
            shared.bump();
        }
        if !retry_due(due, &mut stop).await {
            continue;
        }
        let step = shared.metrics.decisions.load(Relaxed);
        if job == Job::Page && !pace.pages.take(step) {
            wait_for_next_decision(&shared, step, &mut stop).await;
            continue;
        }
        let cause = shared.outbox().resync_cause();
        let result = match job {
            Job::Resync => exchange::pull_page(&shared, &config, &client, true).await,
            Job::Flush => {
                batch_no += 1;
                exchange::flush_once(&shared, &config, &client, batch_no).await
            }
            Job::Page => exchange::pull_page(&shared, &config, &client, false).await,
            Job::Relay => exchange::relay_once(&shared, &config, &client).await,
        };
        shared.failing.store(result.is_err(), Relaxed);
        shared.bump();
        if let Err(message) = after_exchange(&shared, &mut pace, (job, cause), result) {
            tracing::error!(
                error = %message,
                "the server refused this agent's observations; they are not acknowledged, and the run ends"
            );
            *shared.refused.lock().unwrap_or_else(|e| e.into_inner()) = Some(message);
            shared.bump();
            return;
        }
    }
}

/// The page budget of decision `step` is spent: says so (once per
/// decision), then waits for the next decision, a push, or `stop`.
async fn wait_for_next_decision(shared: &Shared, step: u64, stop: &mut watch::Receiver<bool>) {
    if shared.pages_spent_at.swap(step.wrapping_add(1), Relaxed) != step.wrapping_add(1) {
        AgentMetrics::add(&shared.metrics.pages_deferred, 1);
        tracing::debug!(
            step,
            pages = PAGES_PER_DECISION,
            "page budget of this decision spent; the rest follows at the next"
        );
        shared.bump();
    }
    tokio::select! {
        _ = shared.notify.notified() => {}
        _ = stop.changed() => {}
        _ = tokio::time::sleep(PAGE_POLL) => {}
    }
}
