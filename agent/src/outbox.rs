//! The outbox of unacknowledged observations, the local replica of the
//! complex, and the uplink task that sends the one to the server and keeps
//! the other in step.
//!
//! Guarantees:
//! - every queued observation gets a per-agent sequence number and stays in
//!   the outbox until an acknowledgement of a request that carried it
//!   arrives; the server counts `(agent, seq)` once however often it is
//!   resent, so resending after a lost answer is safe;
//! - a flush sends *all* pending observations in one `POST /v1/observations`
//!   with `since` = the replica's version; the answer's `update` is applied to
//!   the replica (which, fed only by server deltas, keeps the server's log
//!   order, so its version means the same as the server's);
//! - a `409` (our `since` is ahead of the server: it lost or replaced its
//!   state), an answer whose version is behind the replica, or a delta with a
//!   gap makes the replica resync from version 0 (`GET /complex?since=0`);
//! - every request has a timeout; failures back off exponentially with
//!   jitter; the driving loop never waits for the network.
//!
//! Bounded memory: at most [`OUTBOX_CAP`] (= `MAX_BATCH_OBSERVATIONS`, 1024)
//! observations of at most 64 landmarks each are pending, so one request
//! always carries the whole outbox. When the outbox is full, a new
//! observation is
//! - dropped as redundant when its landmark set equals a pending
//!   observation's, or all of its faces are already in the replica (it could
//!   add nothing to the complex; it is counted in
//!   `observations_dropped_redundant`);
//! - otherwise refused ([`PushOutcome::Full`], counted in
//!   `observations_refused_full`), and the agent masks the observe action
//!   until an acknowledgement frees room.
//!
//! Nothing acknowledged is ever lost (it is on the server), and nothing
//! that entered the outbox leaves it unacknowledged.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lcx_proto::complex::{ComplexError, Delta, LandmarkComplex, LandmarkId, MAX_DIM, Simplex};
use lcx_proto::server_api::{
    ComplexSnapshot, MAX_BATCH_OBSERVATIONS, Observation, ObservationAck, ObservationBatch,
};
use rand::Rng;
use tokio::sync::{Notify, watch};

use crate::metrics::AgentMetrics;

/// Most pending observations.
pub const OUTBOX_CAP: usize = MAX_BATCH_OBSERVATIONS;

/// What happened to an observation offered to the outbox.
#[derive(Debug, PartialEq, Eq)]
pub enum PushOutcome {
    /// Queued with this sequence number.
    Queued(u64),
    /// Outbox full and the observation could add nothing: not queued.
    Redundant,
    /// Outbox full: not queued; stop observing until acknowledged.
    Full,
    /// Not a valid observation (too many landmarks or an id out of range).
    Invalid(ComplexError),
}

/// What an acknowledgement did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AckOutcome {
    /// Observations removed from the outbox.
    pub acked: usize,
    /// Simplices the replica gained.
    pub replica_added: [u64; 3],
    /// The replica must be rebuilt from version 0.
    pub needs_resync: bool,
}

/// Observations waiting for an acknowledgement, plus the local replica.
#[derive(Debug)]
pub struct Outbox {
    agent: u64,
    next_seq: u64,
    cap: usize,
    pending: VecDeque<Observation>,
    /// Landmark -> number of pending observations holding it.
    pending_landmarks: HashMap<LandmarkId, u32>,
    /// Landmark set -> number of pending observations with exactly that set.
    pending_sets: HashMap<Vec<LandmarkId>, u32>,
    replica: LandmarkComplex,
    /// The replica's vertices as a bitset, kept up to date incrementally
    /// (the replica log only grows; a reset starts it again) so that a hold
    /// request does not walk the whole log.
    replica_vertex_bits: Vec<u32>,
    /// How much of the replica log `replica_vertex_bits` covers.
    replica_vertex_bits_upto: usize,
    needs_resync: bool,
    acked_total: u64,
    /// Highest sequence number ever put in a request.
    highest_sent: u64,
}

impl Outbox {
    /// An empty outbox for `agent` with the default cap.
    pub fn new(agent: u64) -> Self {
        Self::with_cap(agent, OUTBOX_CAP)
    }

    /// An empty outbox with a smaller cap (at most [`OUTBOX_CAP`]; for tests).
    pub fn with_cap(agent: u64, cap: usize) -> Self {
        Self {
            agent,
            next_seq: 1,
            cap: cap.clamp(1, OUTBOX_CAP),
            pending: VecDeque::new(),
            pending_landmarks: HashMap::new(),
            pending_sets: HashMap::new(),
            replica: LandmarkComplex::new(),
            replica_vertex_bits: Vec::new(),
            replica_vertex_bits_upto: 0,
            needs_resync: false,
            acked_total: 0,
            highest_sent: 0,
        }
    }

    pub fn agent(&self) -> u64 {
        self.agent
    }
    pub fn cap(&self) -> usize {
        self.cap
    }
    pub fn pending_len(&self) -> usize {
        self.pending.len()
    }
    pub fn is_full(&self) -> bool {
        self.pending.len() >= self.cap
    }
    pub fn pending(&self) -> impl Iterator<Item = &Observation> {
        self.pending.iter()
    }
    pub fn replica(&self) -> &LandmarkComplex {
        &self.replica
    }
    pub fn needs_resync(&self) -> bool {
        self.needs_resync
    }
    pub fn acked_total(&self) -> u64 {
        self.acked_total
    }
    /// The next sequence number to be given out.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Detected for the encoder: in the replica or in one of this agent's
    /// pending observations.
    pub fn is_detected(&self, id: LandmarkId) -> bool {
        self.replica.contains_vertex(id) || self.pending_landmarks.contains_key(&id)
    }

    /// Every detected landmark (see [`Self::is_detected`]) as a bitset for
    /// the sim's `known_landmarks`.
    pub fn detected_bitset(&mut self) -> Vec<u32> {
        let log = self.replica.simplices();
        for s in &log[self.replica_vertex_bits_upto.min(log.len())..] {
            if let Simplex::Vertex(id) = s {
                lcx_proto::sim_api::bitset_insert(&mut self.replica_vertex_bits, *id);
            }
        }
        self.replica_vertex_bits_upto = log.len();
        let mut bits = self.replica_vertex_bits.clone();
        for id in self.pending_landmarks.keys() {
            lcx_proto::sim_api::bitset_insert(&mut bits, *id);
        }
        bits
    }

    /// Whether every face (up to dimension 2) of the observation is in the replica.
    fn known_to_replica(&self, ids: &[LandmarkId]) -> bool {
        let k = ids.len();
        match k {
            0 => true,
            1 => self.replica.contains_vertex(ids[0]),
            2 => self.replica.contains(&Simplex::Edge(ids[0], ids[1])),
            _ => {
                debug_assert_eq!(MAX_DIM, 2);
                (0..k).all(|i| {
                    (i + 1..k).all(|j| {
                        (j + 1..k).all(|l| {
                            self.replica
                                .contains(&Simplex::Triangle(ids[i], ids[j], ids[l]))
                        })
                    })
                })
            }
        }
    }

    /// Offers one observation (landmark ids in any order).
    pub fn push(&mut self, landmarks: &[LandmarkId]) -> PushOutcome {
        let ids = match LandmarkComplex::validate_observation(landmarks) {
            Ok(ids) => ids,
            Err(e) => return PushOutcome::Invalid(e),
        };
        if self.is_full() {
            if self.pending_sets.contains_key(&ids) || self.known_to_replica(&ids) {
                return PushOutcome::Redundant;
            }
            return PushOutcome::Full;
        }
        let seq = self.next_seq;
        self.next_seq += 1;
        for &id in &ids {
            *self.pending_landmarks.entry(id).or_insert(0) += 1;
        }
        *self.pending_sets.entry(ids.clone()).or_insert(0) += 1;
        self.pending.push_back(Observation {
            seq,
            landmarks: ids,
        });
        PushOutcome::Queued(seq)
    }

    /// The request that flushes the outbox: every pending observation, `since`
    /// = the replica's version. `None` when nothing is pending.
    pub fn batch(&self, batch_no: u64) -> Option<ObservationBatch> {
        if self.pending.is_empty() {
            return None;
        }
        Some(ObservationBatch {
            agent: self.agent,
            batch: batch_no,
            since: self.replica.version(),
            observations: self.pending.iter().cloned().collect(),
        })
    }

    /// Records that a request carried sequence numbers up to `up_to`;
    /// returns the previous highest (observations at or below it are resends).
    pub fn mark_sent(&mut self, up_to: u64) -> u64 {
        let prev = self.highest_sent;
        self.highest_sent = self.highest_sent.max(up_to);
        prev
    }

    /// Applies the acknowledgement of a request whose highest sequence number
    /// was `up_to_seq` and whose `since` was `since`.
    pub fn acknowledge(&mut self, up_to_seq: u64, since: u64, ack: &ObservationAck) -> AckOutcome {
        let mut acked = 0;
        while self.pending.front().is_some_and(|o| o.seq <= up_to_seq) {
            let o = self.pending.pop_front().expect("front exists");
            for id in &o.landmarks {
                if let Some(n) = self.pending_landmarks.get_mut(id) {
                    *n -= 1;
                    if *n == 0 {
                        self.pending_landmarks.remove(id);
                    }
                }
            }
            if let Some(n) = self.pending_sets.get_mut(&o.landmarks) {
                *n -= 1;
                if *n == 0 {
                    self.pending_sets.remove(&o.landmarks);
                }
            }
            acked += 1;
        }
        self.acked_total += acked as u64;
        let mut replica_added = [0; 3];
        let have = self.replica.version();
        if since != have || ack.version < have || ack.update.from != since {
            // The replica changed under the request (cannot happen with one
            // request in flight) or the server went back in time.
            self.needs_resync = true;
        } else {
            match self.replica.apply_delta(&ack.update) {
                Ok(a) => replica_added = a.new,
                Err(e) => {
                    tracing::warn!(error = %e, "cannot apply the server's update; resyncing from version 0");
                    self.needs_resync = true;
                }
            }
        }
        AckOutcome {
            acked,
            replica_added,
            needs_resync: self.needs_resync,
        }
    }

    /// Marks the replica stale (e.g. after a 409).
    pub fn mark_resync(&mut self) {
        self.needs_resync = true;
    }

    /// Replaces the replica with the one built from `delta` (which must start at 0).
    pub fn reset_replica(&mut self, delta: &Delta) -> Result<(), ComplexError> {
        let mut fresh = LandmarkComplex::new();
        fresh.apply_delta(delta)?;
        self.replica = fresh;
        self.replica_vertex_bits.clear();
        self.replica_vertex_bits_upto = 0;
        self.needs_resync = false;
        Ok(())
    }
}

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

/// Settings of the uplink.
#[derive(Clone, Debug)]
pub struct UplinkConfig {
    /// Server base URL, e.g. `http://127.0.0.1:7700`.
    pub server: String,
    /// Timeout of each request.
    pub request_timeout: Duration,
    pub backoff_base: Duration,
    pub backoff_max: Duration,
}

impl UplinkConfig {
    pub fn new(server: impl Into<String>) -> Self {
        Self {
            server: server.into().trim_end_matches('/').to_string(),
            request_timeout: Duration::from_secs(2),
            backoff_base: Duration::from_millis(50),
            backoff_max: Duration::from_secs(5),
        }
    }
}

/// Why one exchange with the server failed.
#[derive(Debug, thiserror::Error)]
pub enum UplinkError {
    #[error("request failed: {}", crate::runner::chain(.0))]
    Http(#[from] reqwest::Error),
    #[error("server answered {status}: {body}")]
    Status { status: u16, body: String },
    #[error("cannot parse the server's answer: {0}")]
    Parse(#[from] serde_json::Error),
    #[error("the server's snapshot has no update")]
    NoUpdate,
    #[error("cannot rebuild the replica: {0}")]
    Replica(#[from] ComplexError),
}

struct Shared {
    outbox: Mutex<Outbox>,
    notify: Notify,
    metrics: Arc<AgentMetrics>,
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
        });
        let (stop, stop_rx) = watch::channel(false);
        let client = reqwest::Client::builder()
            .pool_idle_timeout(Duration::from_secs(30))
            .build()
            .unwrap_or_else(|_| reqwest::Client::new());
        let task = tokio::spawn(run_uplink(shared.clone(), config, client, stop_rx));
        Self { shared, stop, task }
    }

    /// Runs `f` on the outbox (briefly; never across an await).
    pub fn with_outbox<R>(&self, f: impl FnOnce(&mut Outbox) -> R) -> R {
        let mut ob = self.shared.outbox.lock().unwrap_or_else(|e| e.into_inner());
        f(&mut ob)
    }

    /// Offers an observation and wakes the task to flush it.
    pub fn push(&self, landmarks: &[LandmarkId]) -> PushOutcome {
        let out = self.with_outbox(|ob| {
            let o = ob.push(landmarks);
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
                tracing::warn!(error = %e, "observation not queued: invalid")
            }
        }
        out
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
        let (has_pending, resync) = {
            let ob = shared.outbox.lock().unwrap_or_else(|e| e.into_inner());
            (ob.pending_len() > 0, ob.needs_resync())
        };
        if !has_pending && !resync {
            if stopping {
                return;
            }
            tokio::select! {
                _ = shared.notify.notified() => {}
                _ = stop.changed() => {}
            }
            continue;
        }
        if let Some(at) = retry_at {
            let now = Instant::now();
            if now < at {
                // While stopping, keep trying at a short interval until the deadline.
                let wait = if stopping {
                    (at - now).min(Duration::from_millis(100))
                } else {
                    at - now
                };
                tokio::select! {
                    _ = tokio::time::sleep(wait) => {}
                    _ = stop.changed() => {}
                }
                if !stopping && Instant::now() < at {
                    continue;
                }
            }
        }
        let result = if resync {
            resync_replica(&shared, &config, &client).await
        } else {
            batch_no += 1;
            flush_once(&shared, &config, &client, batch_no).await
        };
        match result {
            Ok(()) => {
                backoff.reset();
                retry_at = None;
            }
            Err(e) => {
                AgentMetrics::add(&shared.metrics.retries, 1);
                let wait = backoff.fail();
                tracing::debug!(error = %e, wait_ms = wait.as_millis() as u64, failures = backoff.failures(), "server exchange failed; retrying");
                if backoff.failures() == 5 {
                    tracing::warn!(error = %e, "server unreachable or failing; observations are kept and resent");
                }
                retry_at = Some(Instant::now() + wait);
            }
        }
    }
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
    let resp = client
        .post(format!("{}/v1/observations", config.server))
        .timeout(config.request_timeout)
        .header(reqwest::header::CONTENT_TYPE, "application/json")
        .body(body)
        .send()
        .await?;
    let status = resp.status();
    let bytes = resp.bytes().await?;
    AgentMetrics::add(&m.bytes_down, bytes.len() as u64);
    if status == reqwest::StatusCode::CONFLICT {
        // Our `since` is ahead of the server: rebuild the replica, then resend.
        shared
            .outbox
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .mark_resync();
        return Err(UplinkError::Status {
            status: status.as_u16(),
            body: String::from_utf8_lossy(&bytes).into_owned(),
        });
    }
    if !status.is_success() {
        return Err(UplinkError::Status {
            status: status.as_u16(),
            body: String::from_utf8_lossy(&bytes[..bytes.len().min(300)]).into_owned(),
        });
    }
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
        m.replica_version.store(ob.replica().version(), Relaxed);
        out
    };
    AgentMetrics::add(&m.observations_acked, out.acked as u64);
    tracing::debug!(batch = batch_no, acked = out.acked, version = ack.version, added = ?ack.added, "observations acknowledged");
    Ok(())
}

/// `GET /complex?since=0` and rebuild the replica.
async fn resync_replica(
    shared: &Shared,
    config: &UplinkConfig,
    client: &reqwest::Client,
) -> Result<(), UplinkError> {
    let m = &shared.metrics;
    AgentMetrics::add(&m.requests, 1);
    let resp = client
        .get(format!("{}/complex?since=0", config.server))
        .timeout(config.request_timeout.max(Duration::from_secs(5)))
        .send()
        .await?;
    let status = resp.status();
    let bytes = resp.bytes().await?;
    AgentMetrics::add(&m.bytes_down, bytes.len() as u64);
    if !status.is_success() {
        return Err(UplinkError::Status {
            status: status.as_u16(),
            body: String::from_utf8_lossy(&bytes[..bytes.len().min(300)]).into_owned(),
        });
    }
    let snap: ComplexSnapshot = serde_json::from_slice(&bytes)?;
    let delta = snap.update.ok_or(UplinkError::NoUpdate)?;
    let mut ob = shared.outbox.lock().unwrap_or_else(|e| e.into_inner());
    ob.reset_replica(&delta)?;
    m.replica_version.store(ob.replica().version(), Relaxed);
    AgentMetrics::add(&m.resyncs, 1);
    tracing::info!(
        version = ob.replica().version(),
        "replica resynced from version 0"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcx_proto::server_api::DimCounts;

    #[test]
    fn detected_bitset_follows_the_replica_and_the_pending_observations() {
        use lcx_proto::sim_api::bitset_contains;
        let mut ob = Outbox::new(1);
        let mut server = LandmarkComplex::new();
        server.insert_observation(&[1, 2]).unwrap();
        ob.reset_replica(&server.delta_since(0)).unwrap();
        ob.push(&[40, 41]);
        let bits = ob.detected_bitset();
        for id in [1, 2, 40, 41] {
            assert!(bitset_contains(&bits, id), "{id}");
        }
        assert!(!bitset_contains(&bits, 3));
        // the replica grows: the cached part is extended, not rebuilt wrong
        server.insert_observation(&[3, 70]).unwrap();
        ob.reset_replica(&server.delta_since(0)).unwrap();
        let bits = ob.detected_bitset();
        assert!(
            [1, 2, 3, 70, 40]
                .iter()
                .all(|id| bitset_contains(&bits, *id))
        );
        // a replica replaced by a smaller one forgets what it no longer holds
        let mut other = LandmarkComplex::new();
        other.insert_observation(&[9]).unwrap();
        ob.reset_replica(&other.delta_since(0)).unwrap();
        let bits = ob.detected_bitset();
        assert!(bitset_contains(&bits, 9) && bitset_contains(&bits, 40));
        assert!(![1, 2, 3, 70].iter().any(|id| bitset_contains(&bits, *id)));
    }

    fn ack_for(server: &mut LandmarkComplex, batch: &ObservationBatch) -> ObservationAck {
        let mut added = [0u64; 3];
        for o in &batch.observations {
            let a = server.insert_observation(&o.landmarks).unwrap();
            for (sum, n) in added.iter_mut().zip(a.new) {
                *sum += n;
            }
        }
        ObservationAck {
            version: server.version(),
            accepted: batch.observations.len() as u64,
            duplicates: 0,
            added: DimCounts::from(added),
            update: server.delta_since(batch.since),
        }
    }

    #[test]
    fn seqs_batches_and_acks() {
        let mut ob = Outbox::new(7);
        assert_eq!(ob.push(&[3, 1, 2]), PushOutcome::Queued(1));
        assert_eq!(ob.push(&[]), PushOutcome::Queued(2));
        assert!(ob.is_detected(1) && !ob.is_detected(9));
        let b = ob.batch(1).unwrap();
        assert_eq!(b.agent, 7);
        assert_eq!(b.since, 0);
        assert_eq!(b.observations[0].landmarks, vec![1, 2, 3]);
        // another push while the request is in flight stays pending
        assert_eq!(ob.push(&[9]), PushOutcome::Queued(3));
        let mut server = LandmarkComplex::new();
        let ack = ack_for(&mut server, &b);
        let out = ob.acknowledge(2, 0, &ack);
        assert_eq!(out.acked, 2);
        assert!(!out.needs_resync);
        assert_eq!(ob.pending_len(), 1);
        assert_eq!(ob.replica(), &server);
        assert!(ob.is_detected(1) && ob.is_detected(9));
        assert_eq!(ob.batch(2).unwrap().since, server.version());
    }

    #[test]
    fn full_outbox_drops_redundant_and_refuses_the_rest() {
        let mut ob = Outbox::with_cap(1, 3);
        for i in 0..3 {
            assert!(matches!(ob.push(&[i, i + 10]), PushOutcome::Queued(_)));
        }
        assert!(ob.is_full());
        assert_eq!(ob.push(&[11, 1]), PushOutcome::Redundant);
        assert_eq!(ob.push(&[5]), PushOutcome::Full);
        assert_eq!(ob.pending_len(), 3);
        // after an ack, things in the replica are redundant while full
        let b = ob.batch(1).unwrap();
        let mut server = LandmarkComplex::new();
        let ack = ack_for(&mut server, &b);
        ob.acknowledge(3, 0, &ack);
        for i in 0..3 {
            ob.push(&[i + 20]);
        }
        assert!(ob.is_full());
        assert_eq!(ob.push(&[0, 10]), PushOutcome::Redundant);
        assert_eq!(ob.push(&[0]), PushOutcome::Redundant);
        assert_eq!(ob.push(&[0, 11]), PushOutcome::Full);
        assert_eq!(ob.next_seq(), 7);
    }

    #[test]
    fn invalid_observations_are_not_queued() {
        let mut ob = Outbox::new(1);
        let many: Vec<u32> = (0..65).collect();
        assert!(matches!(ob.push(&many), PushOutcome::Invalid(_)));
        assert_eq!(ob.pending_len(), 0);
    }

    #[test]
    fn server_going_back_in_time_triggers_resync() {
        let mut ob = Outbox::new(1);
        ob.push(&[1, 2]);
        let b = ob.batch(1).unwrap();
        let mut server = LandmarkComplex::new();
        ob.acknowledge(1, 0, &ack_for(&mut server, &b));
        assert_eq!(ob.replica().version(), 3);
        ob.push(&[4]);
        let b = ob.batch(2).unwrap();
        // a fresh server that knows nothing
        let mut fresh = LandmarkComplex::new();
        let mut ack = ack_for(&mut fresh, &b);
        ack.update = fresh.delta_since(0);
        let out = ob.acknowledge(2, b.since, &ack);
        assert!(out.needs_resync);
        assert_eq!(ob.pending_len(), 0);
        ob.reset_replica(&fresh.delta_since(0)).unwrap();
        assert_eq!(ob.replica(), &fresh);
        assert!(!ob.needs_resync());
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
