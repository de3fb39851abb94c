//! The uplink task: flushes the [`Outbox`] to the server and keeps its
//! replica in step, in the background of the driving loop.
//!
//! - One request in flight at a time; it carries every pending observation
//!   (`POST /v1/observations`), and what is queued meanwhile goes with the
//!   next one.
//! - Every request has a timeout; failures back off exponentially with
//!   jitter ([`Backoff`]) and are retried, and the driving loop never waits
//!   for the network (it only takes the outbox lock to encode and to push).
//! - A replica marked stale is rebuilt from `GET /complex?since=0`.
//! - An answer carries at most `MAX_DELTA_SIMPLICES` simplices; when the
//!   server says `more`, the rest is pulled page by page with
//!   `GET /complex?since=V`.

use std::error::Error;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lcx_proto::complex::{ComplexError, LandmarkId};
use lcx_proto::server_api::{CODE_SEQ_CONFLICT, ComplexSnapshot, ErrorBody, ObservationAck};
use tokio::sync::{Notify, watch};

use crate::auth::{SharedToken, with_token};
use crate::backoff::Backoff;
use crate::metrics::AgentMetrics;
use crate::outbox::{Outbox, PushOutcome};

/// Settings of the uplink.
#[derive(Clone, Debug)]
pub struct UplinkConfig {
    /// Server base URL, e.g. `http://127.0.0.1:7700`.
    pub server: String,
    /// Sent with every request when set.
    pub token: SharedToken,
    /// Timeout of each request.
    pub request_timeout: Duration,
    pub backoff_base: Duration,
    pub backoff_max: Duration,
}

impl UplinkConfig {
    pub fn new(server: impl Into<String>) -> Self {
        Self {
            server: server.into().trim_end_matches('/').to_string(),
            token: SharedToken::default(),
            request_timeout: Duration::from_secs(2),
            backoff_base: Duration::from_millis(50),
            backoff_max: Duration::from_secs(5),
        }
    }
}

/// Why one exchange with the server failed.
#[derive(Debug, thiserror::Error)]
pub enum UplinkError {
    #[error(transparent)]
    Http(#[from] reqwest::Error),
    #[error("server answered {status}: {body}")]
    Status { status: u16, body: String },
    #[error("cannot parse the server's answer")]
    Parse(#[from] serde_json::Error),
    #[error("the server's snapshot has no update")]
    NoUpdate,
    #[error("cannot rebuild the replica")]
    Replica(#[from] ComplexError),
    /// A 409 `seq_conflict`, or a 401/403 for the token: resending cannot help.
    #[error("the server refused the observations: {0}")]
    Refused(String),
}

struct Shared {
    outbox: Mutex<Outbox>,
    notify: Notify,
    metrics: Arc<AgentMetrics>,
    /// Set when the server refused the observations for good; the task
    /// has stopped and the run must end as an error.
    refused: Mutex<Option<String>>,
    /// Bumped after every exchange with the server (answered or failed) and
    /// when the task ends: [`Uplink::settle`] re-checks the outbox then.
    exchanged: watch::Sender<u64>,
    /// The last exchange failed (the uplink is backing off): settling is
    /// pointless until one succeeds again, so [`Uplink::settle`] does not wait.
    failing: std::sync::atomic::AtomicBool,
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
            failing: std::sync::atomic::AtomicBool::new(false),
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
        let mut ob = self.shared.outbox.lock().unwrap_or_else(|e| e.into_inner());
        f(&mut ob)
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
    /// holds every change the answers announced, at most `limit`. True when
    /// settled; false on the limit, at once while the server is failing (the
    /// last exchange failed: an outage costs one `limit`, not one per
    /// decision), or when the task stopped (refused, shut down) with
    /// something still pending.
    ///
    /// A lockstep agent settles before it acts, so its next decision sees
    /// the server's answer to everything it sent before.
    pub async fn settle(&self, limit: Duration) -> bool {
        let mut changed = self.shared.exchanged.subscribe();
        let settled = || {
            let ob = self.shared.outbox.lock().unwrap_or_else(|e| e.into_inner());
            ob.pending_len() == 0 && !ob.needs_resync() && !ob.is_behind()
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
        self.shared
            .outbox
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .pending_len()
    }
}

async fn run_uplink(
    shared: Arc<Shared>,
    config: UplinkConfig,
    client: reqwest::Client,
    mut stop: watch::Receiver<bool>,
) {
    let mut backoff = Backoff::new(config.backoff_base, config.backoff_max);
    let mut retry_at: Option<Instant> = None;
    let mut batch_no = 0u64;
    loop {
        let stopping = *stop.borrow();
        let (has_pending, resync, behind) = {
            let ob = shared.outbox.lock().unwrap_or_else(|e| e.into_inner());
            (ob.pending_len() > 0, ob.needs_resync(), ob.is_behind())
        };
        if !has_pending && !resync && !behind {
            if stopping {
                return;
            }
            tokio::select! {
                _ = shared.notify.notified() => {}
                _ = stop.changed() => {}
            }
            continue;
        }
        if !retry_due(retry_at, stopping, &mut stop).await {
            continue;
        }
        let result = if resync {
            pull_page(&shared, &config, &client, true).await
        } else if has_pending {
            batch_no += 1;
            flush_once(&shared, &config, &client, batch_no).await
        } else {
            pull_page(&shared, &config, &client, false).await
        };
        shared.failing.store(result.is_err(), Relaxed);
        shared.exchanged.send_modify(|n| *n = n.wrapping_add(1));
        match result {
            Ok(()) => {
                backoff.reset();
                retry_at = None;
            }
            Err(UplinkError::Refused(message)) => {
                tracing::error!(
                    error = %message,
                    "the server refused this agent's observations; they are not acknowledged, and the run ends"
                );
                *shared.refused.lock().unwrap_or_else(|e| e.into_inner()) = Some(message);
                shared.exchanged.send_modify(|n| *n = n.wrapping_add(1));
                return;
            }
            Err(e) => retry_at = Some(Instant::now() + note_failure(&shared, &mut backoff, &e)),
        }
    }
}

/// Waits for the retry time `at`, if one is set and not reached, or for
/// `stop` to change; true when the next exchange is due now. While stopping
/// it is due at a short interval until the deadline.
async fn retry_due(at: Option<Instant>, stopping: bool, stop: &mut watch::Receiver<bool>) -> bool {
    let Some(at) = at else {
        return true;
    };
    let now = Instant::now();
    if now >= at {
        return true;
    }
    let wait = if stopping {
        (at - now).min(Duration::from_millis(100))
    } else {
        at - now
    };
    tokio::select! {
        _ = tokio::time::sleep(wait) => {}
        _ = stop.changed() => {}
    }
    stopping || Instant::now() >= at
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

/// The error an answer to `POST /v1/observations` other than a success
/// stands for: a refusal for good (a token's 401/403, a `seq_conflict`), or
/// one to retry (a `since` ahead of the server first marks the replica for
/// a rebuild).
fn check_post_status(
    shared: &Shared,
    status: reqwest::StatusCode,
    bytes: &[u8],
) -> Result<(), UplinkError> {
    if status == reqwest::StatusCode::UNAUTHORIZED || status == reqwest::StatusCode::FORBIDDEN {
        // The server checks tokens and this agent's is missing or another's.
        let body: Option<ErrorBody> = serde_json::from_slice(bytes).ok();
        return Err(UplinkError::Refused(body.map_or_else(
            || format!("{status}"),
            |b| format!("{status}: {}", b.error),
        )));
    }
    if status == reqwest::StatusCode::CONFLICT {
        let body: Option<ErrorBody> = serde_json::from_slice(bytes).ok();
        if let Some(body) = body.filter(|b| b.code.as_deref() == Some(CODE_SEQ_CONFLICT)) {
            // Another observation is stored under one of our seqs.
            return Err(UplinkError::Refused(body.error));
        }
        // Our `since` is ahead of the server: rebuild the replica, then resend.
        shared
            .outbox
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .mark_resync();
        return Err(UplinkError::Status {
            status: status.as_u16(),
            body: String::from_utf8_lossy(bytes).into_owned(),
        });
    }
    if !status.is_success() {
        return Err(UplinkError::Status {
            status: status.as_u16(),
            body: String::from_utf8_lossy(&bytes[..bytes.len().min(300)]).into_owned(),
        });
    }
    Ok(())
}

/// One `POST /v1/observations` carrying the whole outbox.
async fn flush_once(
    shared: &Shared,
    config: &UplinkConfig,
    client: &reqwest::Client,
    batch_no: u64,
) -> Result<(), UplinkError> {
    let (batch, prev_sent) = {
        let mut ob = shared.outbox.lock().unwrap_or_else(|e| e.into_inner());
        let Some(batch) = ob.batch(batch_no) else {
            return Ok(());
        };
        let up_to = batch.observations.last().map_or(0, |o| o.seq);
        (batch, ob.mark_sent(up_to))
    };
    let up_to = batch.observations.last().map_or(0, |o| o.seq);
    // observations sent before may have reached the server already (lost answer)
    let resent = batch
        .observations
        .iter()
        .filter(|o| o.seq <= prev_sent)
        .count() as u64;
    let since = batch.since;
    let body = serde_json::to_vec(&batch)?;
    let m = &shared.metrics;
    AgentMetrics::add(&m.requests, 1);
    AgentMetrics::add(&m.bytes_up, body.len() as u64);
    let resp = with_token(
        client.post(format!("{}/v1/observations", config.server)),
        &config.token,
    )
    .timeout(config.request_timeout)
    .header(reqwest::header::CONTENT_TYPE, "application/json")
    .body(body)
    .send()
    .await?;
    let status = resp.status();
    let bytes = resp.bytes().await?;
    AgentMetrics::add(&m.bytes_down, bytes.len() as u64);
    check_post_status(shared, status, &bytes)?;
    let ack: ObservationAck = serde_json::from_slice(&bytes)?;
    if ack.duplicates > resent {
        // The server already held (agent, seq) pairs this agent never sent:
        // another agent, or an earlier run, used the same id on this database.
        AgentMetrics::add(&m.seq_collisions, ack.duplicates - resent);
        tracing::error!(
            agent = batch.agent,
            duplicates = ack.duplicates,
            resent,
            "the server already had observations under this agent id that this agent never sent: they were not counted. \
             Use a fresh server database per run, or give each agent a distinct --agent-id"
        );
    }
    let out = {
        let mut ob = shared.outbox.lock().unwrap_or_else(|e| e.into_inner());
        let out = ob.acknowledge(up_to, since, &ack);
        m.pending.store(ob.pending_len() as u64, Relaxed);
        m.set_replica(ob.replica());
        out
    };
    AgentMetrics::add(&m.observations_acked, out.acked as u64);
    tracing::debug!(batch = batch_no, acked = out.acked, version = ack.version, added = ?ack.added, "observations acknowledged");
    Ok(())
}

/// One page of `GET /complex?since=V`: from version 0 into a fresh replica
/// when `from_zero` (a resync), else after the replica's version.
async fn pull_page(
    shared: &Shared,
    config: &UplinkConfig,
    client: &reqwest::Client,
    from_zero: bool,
) -> Result<(), UplinkError> {
    let m = &shared.metrics;
    let since = if from_zero {
        0
    } else {
        shared
            .outbox
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .replica()
            .version()
    };
    AgentMetrics::add(&m.requests, 1);
    let resp = with_token(
        client.get(format!("{}/complex?since={since}", config.server)),
        &config.token,
    )
    .timeout(config.request_timeout.max(Duration::from_secs(5)))
    .send()
    .await?;
    let status = resp.status();
    let bytes = resp.bytes().await?;
    AgentMetrics::add(&m.bytes_down, bytes.len() as u64);
    if !status.is_success() {
        if status == reqwest::StatusCode::CONFLICT {
            // our version is ahead of the server's: another database
            shared
                .outbox
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .mark_resync();
        }
        return Err(UplinkError::Status {
            status: status.as_u16(),
            body: String::from_utf8_lossy(&bytes[..bytes.len().min(300)]).into_owned(),
        });
    }
    let snap: ComplexSnapshot = serde_json::from_slice(&bytes)?;
    let delta = snap.update.ok_or(UplinkError::NoUpdate)?;
    let mut ob = shared.outbox.lock().unwrap_or_else(|e| e.into_inner());
    if from_zero {
        ob.reset_replica(&delta, snap.more)?;
        AgentMetrics::add(&m.resyncs, 1);
        tracing::info!(
            version = ob.replica().version(),
            more = snap.more,
            "replica resynced from version 0"
        );
    } else {
        ob.apply_page(&delta, snap.more);
        tracing::debug!(
            version = ob.replica().version(),
            more = snap.more,
            "replica page pulled"
        );
    }
    m.set_replica(ob.replica());
    Ok(())
}
