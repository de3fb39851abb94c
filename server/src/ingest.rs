//! The writer: one thread owns the database connection and turns queued
//! observation batches into group commits.
//!
//! Handlers queue a [`WriteJob`] and wait. The writer takes every job queued
//! at that moment (up to [`MAX_GROUP_JOBS`]), stores all their observations
//! in one transaction, and only after the commit returns merges them into the
//! in-memory complex and answers each job. One fsync thus covers many
//! requests, and an answer always means "on disk".

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, RwLock};

use lcx_proto::complex::Added;
use lcx_proto::{LandmarkComplex, LandmarkId, Simplex};
use tokio::sync::{mpsc, oneshot};

use crate::lcca::Skeleton;
use crate::store::{SeqConflict, Store, StoreError, StoredObservation};

/// Most jobs one group commit takes; bounds the latency of the first job.
pub const MAX_GROUP_JOBS: usize = 512;

/// The in-memory state every reader sees: only committed observations.
pub struct Global {
    /// The global landmark complex, rebuilt from the store on start.
    pub complex: LandmarkComplex,
    /// How many accepted observations saw each landmark (the LCCA baseline's
    /// "least observed landmark").
    pub landmark_observations: HashMap<LandmarkId, u64>,
    /// Accepted observations per agent.
    pub agent_observations: HashMap<u64, u64>,
    /// The 1-skeleton of the complex, for the LCCA baseline's routes.
    pub skeleton: Skeleton,
    /// `[requests, bytes]` received when each observation was committed,
    /// parallel to the complex's curve.
    pub communication: Vec<[u64; 2]>,
    /// The sim tick each observation was made at (as its sender said),
    /// parallel to the complex's curve.
    pub ticks: Vec<Option<u64>>,
    /// Observation requests and request bytes received so far.
    pub requests_total: u64,
    pub bytes_total: u64,
}

impl Global {
    /// An empty state; `homology` says whether the complex keeps its Betti
    /// numbers (see [`crate::Config::homology`]).
    pub fn new(homology: bool) -> Self {
        Self {
            complex: if homology {
                LandmarkComplex::new()
            } else {
                LandmarkComplex::without_homology()
            },
            landmark_observations: HashMap::new(),
            agent_observations: HashMap::new(),
            skeleton: Skeleton::default(),
            communication: Vec::new(),
            ticks: Vec::new(),
            requests_total: 0,
            bytes_total: 0,
        }
    }

    /// Merges one committed observation.
    pub fn merge(&mut self, obs: &StoredObservation) -> Added {
        let before = self.complex.version() as usize;
        let added = self
            .complex
            .insert_observation(&obs.landmarks)
            .expect("observations are validated before they are stored");
        for id in &obs.landmarks {
            *self.landmark_observations.entry(*id).or_default() += 1;
        }
        *self.agent_observations.entry(obs.agent).or_default() += 1;
        self.communication.push([obs.requests, obs.bytes]);
        self.ticks.push(obs.tick);
        self.requests_total = self.requests_total.max(obs.requests);
        self.bytes_total = self.bytes_total.max(obs.bytes);
        for simplex in &self.complex.simplices()[before..] {
            match *simplex {
                Simplex::Vertex(v) => self.skeleton.add_vertex(v),
                Simplex::Edge(a, b) => self.skeleton.add_edge(a, b),
                Simplex::Triangle(..) => {}
            }
        }
        added
    }
}

/// One request's observations, validated (ids sorted and de-duplicated).
pub struct WriteJob {
    pub observations: Vec<StoredObservation>,
    /// Size of the request body, for the communication curve.
    pub bytes: u64,
    /// The commit's outcome, or why nothing of the job was stored.
    pub reply: oneshot::Sender<Result<WriteOutcome, WriteFailure>>,
}

/// Why nothing of a job was stored.
#[derive(Debug)]
pub enum WriteFailure {
    /// The group's commit failed (one store error answers every job of the
    /// group, hence the `Arc`).
    Storage(Arc<StoreError>),
    /// The job resent a stored `(agent, seq)` with other landmarks.
    Conflict(SeqConflict),
}

/// What a job's observations did, once committed.
#[derive(Debug, Clone, Copy)]
pub struct WriteOutcome {
    pub accepted: u64,
    pub duplicates: u64,
    pub added: Added,
    /// The complex's version right after this job was merged.
    pub version: u64,
}

/// Whether the writes are failing: set by the writer after each group
/// commit, read by `/healthz` (degraded while the last commit failed).
#[derive(Debug, Default)]
pub struct WriteHealth {
    failing: AtomicBool,
}

impl WriteHealth {
    /// Whether the last group commit failed.
    pub fn failing(&self) -> bool {
        self.failing.load(Ordering::Relaxed)
    }

    /// Records a commit's outcome; logs when the state changes (each
    /// refused request logs its own error where it is answered).
    fn record(&self, failed: bool) {
        let was = self.failing.swap(failed, Ordering::Relaxed);
        match (was, failed) {
            (false, true) => tracing::error!(
                "writes are failing: nothing is acknowledged, and /healthz answers degraded until a commit succeeds"
            ),
            (true, false) => tracing::info!("writes succeed again: /healthz answers ok"),
            _ => {}
        }
    }
}

/// Runs until every sender is dropped, then closes the store.
pub fn writer_loop(
    mut store: Store,
    mut jobs: mpsc::Receiver<WriteJob>,
    global: Arc<RwLock<Global>>,
    versions: tokio::sync::watch::Sender<u64>,
    health: &WriteHealth,
) -> Result<(), StoreError> {
    let mut group: Vec<WriteJob> = Vec::new();
    let mut rows: Vec<StoredObservation> = Vec::new();
    let mut totals = {
        let g = global
            .read()
            .expect("no writer panics while holding the lock");
        Totals {
            requests: g.requests_total,
            bytes: g.bytes_total,
        }
    };
    while let Some(first) = jobs.blocking_recv() {
        take_group(first, &mut jobs, &mut group);
        let before = totals;
        stamp_rows(&group, &mut totals, &mut rows);
        let started = std::time::Instant::now();
        let sizes: Vec<usize> = group.iter().map(|j| j.observations.len()).collect();
        let (fresh, conflicts) = match store.insert_group(&rows, &sizes) {
            Ok(answer) => answer,
            Err(e) => {
                let e = Arc::new(e);
                metrics::counter!("lcx_commit_failures_total").increment(1);
                health.record(true);
                totals = before;
                for job in group.drain(..) {
                    let _ = job.reply.send(Err(WriteFailure::Storage(Arc::clone(&e))));
                }
                continue;
            }
        };
        health.record(false);
        metrics::histogram!("lcx_commit_duration_seconds").record(started.elapsed().as_secs_f64());
        metrics::histogram!("lcx_commit_group_jobs").record(group.len() as f64);
        let outcomes = merge_group(&global, &group, &fresh, &rows, totals);
        let outcomes: Vec<Result<WriteOutcome, WriteFailure>> = outcomes
            .into_iter()
            .zip(conflicts)
            .map(|(outcome, conflict)| match conflict {
                None => Ok(outcome),
                Some(c) => Err(WriteFailure::Conflict(c)),
            })
            .collect();
        if let Some(Ok(last)) = outcomes.iter().rev().find(|o| o.is_ok()) {
            // wakes the live streams (/complex/stream); no receiver is fine
            versions.send_replace(last.version);
        }
        answer_group(&mut group, outcomes);
    }
    tracing::info!("writer stopping: closing the database");
    store.close()
}

/// Requests and request bytes received so far (the communication curve's
/// running totals).
#[derive(Clone, Copy)]
struct Totals {
    requests: u64,
    bytes: u64,
}

/// `first` and whatever else is queued right now, up to [`MAX_GROUP_JOBS`].
fn take_group(first: WriteJob, jobs: &mut mpsc::Receiver<WriteJob>, group: &mut Vec<WriteJob>) {
    group.clear();
    group.push(first);
    while group.len() < MAX_GROUP_JOBS {
        match jobs.try_recv() {
            Ok(job) => group.push(job),
            Err(_) => break,
        }
    }
}

/// The group's rows, each stamped with the running request and byte totals
/// at its request.
fn stamp_rows(group: &[WriteJob], totals: &mut Totals, rows: &mut Vec<StoredObservation>) {
    rows.clear();
    for job in group {
        totals.requests += 1;
        totals.bytes += job.bytes;
        rows.extend(job.observations.iter().map(|o| StoredObservation {
            requests: totals.requests,
            bytes: totals.bytes,
            ..o.clone()
        }));
    }
}

/// Merges the committed group's fresh rows into the shared state under one
/// write lock; one outcome per job.
fn merge_group(
    global: &RwLock<Global>,
    group: &[WriteJob],
    fresh: &[bool],
    rows: &[StoredObservation],
    totals: Totals,
) -> Vec<WriteOutcome> {
    let mut global = global
        .write()
        .expect("no writer panics while holding the lock");
    let mut fresh_iter = fresh.iter().zip(rows);
    let mut outcomes = Vec::with_capacity(group.len());
    for job in group {
        let mut outcome = WriteOutcome {
            accepted: 0,
            duplicates: 0,
            added: Added::default(),
            version: 0,
        };
        for _ in &job.observations {
            let (is_fresh, obs) = fresh_iter.next().expect("one flag per row");
            if *is_fresh {
                outcome.accepted += 1;
                outcome.added += global.merge(obs);
            } else {
                outcome.duplicates += 1;
            }
        }
        outcome.version = global.complex.version();
        global.requests_total = totals.requests;
        global.bytes_total = totals.bytes;
        outcomes.push(outcome);
    }
    outcomes
}

/// Counts the outcomes and answers each job.
fn answer_group(group: &mut Vec<WriteJob>, outcomes: Vec<Result<WriteOutcome, WriteFailure>>) {
    let ok = || outcomes.iter().filter_map(|o| o.as_ref().ok());
    let accepted: u64 = ok().map(|o| o.accepted).sum();
    let duplicates: u64 = ok().map(|o| o.duplicates).sum();
    metrics::counter!("lcx_observations_accepted_total").increment(accepted);
    metrics::counter!("lcx_observations_duplicate_total").increment(duplicates);
    for outcome in &outcomes {
        if let Err(WriteFailure::Conflict(c)) = outcome {
            metrics::counter!("lcx_observations_conflict_total").increment(1);
            tracing::warn!(
                agent = c.agent,
                seq = c.seq,
                stored = ?c.stored,
                sent = ?c.sent,
                "refused a resend of (agent, seq) with other landmarks; nothing of its request stored"
            );
        }
    }
    for (job, outcome) in group.drain(..).zip(outcomes) {
        // A client that gave up waiting is fine: its observations are
        // committed and a resend will be answered as duplicates.
        let _ = job.reply.send(outcome);
    }
}
