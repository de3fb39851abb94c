//! The writer: one thread owns the database connection and turns queued
//! observation batches into group commits.
//!
//! Handlers queue a [`WriteJob`] and wait. The writer takes every job queued
//! at that moment (up to [`MAX_GROUP_JOBS`]), stores all their observations
//! in one transaction, and only after the commit returns merges them into the
//! in-memory complex and answers each job. One fsync thus covers many
//! requests, and an answer always means "on disk".

use std::collections::HashMap;
use std::sync::{Arc, RwLock};

use lcx_proto::complex::Added;
use lcx_proto::{LandmarkComplex, LandmarkId, Simplex};
use tokio::sync::{mpsc, oneshot};

use crate::lcca::Skeleton;
use crate::store::{Store, StoreError, StoredObservation};

/// Most jobs one group commit takes; bounds the latency of the first job.
pub const MAX_GROUP_JOBS: usize = 512;

/// The in-memory state every reader sees: only committed observations.
#[derive(Default)]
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
    /// Observation requests and request bytes received so far.
    pub requests_total: u64,
    pub bytes_total: u64,
}

impl Global {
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
    /// The commit's outcome, or why nothing of the job was stored (one
    /// store error answers every job of the failed group, hence the `Arc`).
    pub reply: oneshot::Sender<Result<WriteOutcome, Arc<StoreError>>>,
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

/// Runs until every sender is dropped, then closes the store.
pub fn writer_loop(
    mut store: Store,
    mut jobs: mpsc::Receiver<WriteJob>,
    global: Arc<RwLock<Global>>,
) -> Result<(), StoreError> {
    let mut group: Vec<WriteJob> = Vec::new();
    let mut rows: Vec<StoredObservation> = Vec::new();
    let (mut requests, mut bytes) = {
        let g = global
            .read()
            .expect("no writer panics while holding the lock");
        (g.requests_total, g.bytes_total)
    };
    while let Some(first) = jobs.blocking_recv() {
        group.clear();
        group.push(first);
        while group.len() < MAX_GROUP_JOBS {
            match jobs.try_recv() {
                Ok(job) => group.push(job),
                Err(_) => break,
            }
        }
        rows.clear();
        let (requests_before, bytes_before) = (requests, bytes);
        for job in &group {
            requests += 1;
            bytes += job.bytes;
            rows.extend(job.observations.iter().map(|o| StoredObservation {
                requests,
                bytes,
                ..o.clone()
            }));
        }
        let started = std::time::Instant::now();
        let fresh = match store.insert_group(&rows) {
            Ok(fresh) => fresh,
            Err(e) => {
                let e = Arc::new(e);
                tracing::error!(error = %e, jobs = group.len(), "group commit failed; nothing acknowledged");
                (requests, bytes) = (requests_before, bytes_before);
                for job in group.drain(..) {
                    let _ = job.reply.send(Err(Arc::clone(&e)));
                }
                continue;
            }
        };
        metrics::histogram!("lcx_commit_duration_seconds").record(started.elapsed().as_secs_f64());
        metrics::histogram!("lcx_commit_group_jobs").record(group.len() as f64);

        let mut outcomes = Vec::with_capacity(group.len());
        {
            let mut global = global
                .write()
                .expect("no writer panics while holding the lock");
            let mut fresh_iter = fresh.iter().zip(&rows);
            for job in &group {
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
                global.requests_total = requests;
                global.bytes_total = bytes;
                outcomes.push(outcome);
            }
        }
        let accepted: u64 = outcomes.iter().map(|o| o.accepted).sum();
        let duplicates: u64 = outcomes.iter().map(|o| o.duplicates).sum();
        metrics::counter!("lcx_observations_accepted_total").increment(accepted);
        metrics::counter!("lcx_observations_duplicate_total").increment(duplicates);
        for (job, outcome) in group.drain(..).zip(outcomes) {
            // A client that gave up waiting is fine: its observations are
            // committed and a resend will be answered as duplicates.
            let _ = job.reply.send(Ok(outcome));
        }
    }
    tracing::info!("writer stopping: closing the database");
    store.close()
}
