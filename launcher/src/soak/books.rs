//! The soak's books: what the agents logged and hold against what the
//! server stored, all read over the server's HTTP API.
//!
//! - every observation the live agents logged is stored exactly once, with
//!   the landmarks logged; of a killed agent's, only ones it logged (those
//!   still in its outbox when it died were never acknowledged and are
//!   counted apart); nothing from anyone else;
//! - the server's complex equals the complex of the stored observations;
//! - each live agent's replica is exactly the server's log up to the
//!   replica's version, so a final sync (the rest of the log applied, as the
//!   uplink pulls it) makes it equal to the server's complex.

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;

use anyhow::Context;
use lcx_proto::LandmarkComplex;
use lcx_proto::agent_api::{ObservationRecord, ReplicaFile};
use lcx_proto::complex::Delta;
use lcx_proto::server_api::{ComplexSnapshot, ObservationPage, StoredObservation};

use crate::run::Run;

/// One agent's records, as the soak left them.
pub struct AgentRecord {
    /// Its observation log (`agent-N.jsonl`).
    log: PathBuf,
    /// Its replica at exit (`agent-N.replica.json`).
    replica: PathBuf,
    /// SIGKILLed on purpose: it wrote no replica, and may have died half-way
    /// through its last log line.
    killed: bool,
}

/// Every agent's records, in start order.
pub struct AgentRecords(Vec<AgentRecord>);

impl AgentRecords {
    pub fn of(run: &Run) -> Self {
        Self(
            run.agents
                .iter()
                .map(|a| AgentRecord {
                    log: run.out.join(format!("agent-{}.jsonl", a.index)),
                    replica: run.out.join(format!("agent-{}.replica.json", a.index)),
                    killed: a.killed,
                })
                .collect(),
        )
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }
}

/// The books' totals.
pub struct Books {
    /// Distinct (agent, seq) the agents logged.
    pub logged: u64,
    /// Logged by a killed agent and not stored.
    pub died_in_outbox: u64,
    /// Logged by a live agent (acknowledged at its exit) and not stored.
    pub lost: u64,
}

/// The server's whole complex, page by page (as an agent would pull it).
pub async fn pull_complex(
    client: &reqwest::Client,
    server: &str,
) -> anyhow::Result<LandmarkComplex> {
    let mut complex = LandmarkComplex::new();
    loop {
        let url = format!("{server}/complex?since={}", complex.version());
        let snap: ComplexSnapshot = client
            .get(url)
            .send()
            .await?
            .error_for_status()?
            .json()
            .await?;
        complex.apply_delta(snap.update.as_ref().context("no update in the page")?)?;
        if !snap.more {
            return Ok(complex);
        }
    }
}

/// Every observation the server stored, in storage order, page by page.
pub async fn pull_observations(
    client: &reqwest::Client,
    server: &str,
) -> anyhow::Result<Vec<StoredObservation>> {
    let mut all = Vec::new();
    let mut after = 0;
    loop {
        let url = format!("{server}/observations?after={after}");
        let page: ObservationPage = client
            .get(url)
            .send()
            .await?
            .error_for_status()?
            .json()
            .await?;
        all.extend(page.observations);
        if !page.more {
            return Ok(all);
        }
        after = page.next;
    }
}

/// Compares the agents' logs and replicas with what the server stored;
/// every mismatch goes into `failures`.
pub fn check(
    agents: &AgentRecords,
    stored: &[StoredObservation],
    server: &LandmarkComplex,
    failures: &mut Vec<String>,
) -> Books {
    let by_key: HashMap<(u64, u64), &[u32]> = stored
        .iter()
        .map(|o| ((o.agent, o.seq), o.landmarks.as_slice()))
        .collect();
    let mut books = Books {
        logged: 0,
        died_in_outbox: 0,
        lost: 0,
    };
    let mut logged_keys = HashSet::new();
    for a in &agents.0 {
        check_log(a, &by_key, &mut logged_keys, &mut books, failures);
    }
    let strangers = stored
        .iter()
        .filter(|o| !logged_keys.contains(&(o.agent, o.seq)))
        .count();
    if strangers > 0 {
        failures.push(format!("{strangers} stored observations no agent logged"));
    }
    check_complex(stored, server, failures);
    for a in agents.0.iter().filter(|a| !a.killed) {
        check_replica(a, server, failures);
    }
    books
}

/// One agent's log against the stored observations.
fn check_log(
    a: &AgentRecord,
    by_key: &HashMap<(u64, u64), &[u32]>,
    logged_keys: &mut HashSet<(u64, u64)>,
    books: &mut Books,
    failures: &mut Vec<String>,
) {
    let text = std::fs::read_to_string(&a.log).unwrap_or_default();
    let mut lines: Vec<&str> = text.lines().collect();
    // a killed agent may have died half-way through its last line
    if a.killed
        && lines
            .last()
            .is_some_and(|l| serde_json::from_str::<ObservationRecord>(l).is_err())
    {
        lines.pop();
    }
    for line in lines {
        let Ok(r) = serde_json::from_str::<ObservationRecord>(line) else {
            failures.push(format!("{}: unreadable log line {line:?}", a.log.display()));
            continue;
        };
        if !logged_keys.insert((r.agent, r.seq)) {
            continue;
        }
        books.logged += 1;
        match by_key.get(&(r.agent, r.seq)) {
            Some(landmarks) if *landmarks == sorted(&r.landmarks) => {}
            Some(landmarks) => failures.push(format!(
                "agent {} seq {}: stored {landmarks:?}, logged {:?}",
                r.agent, r.seq, r.landmarks
            )),
            None if a.killed => books.died_in_outbox += 1,
            None => {
                books.lost += 1;
                failures.push(format!(
                    "agent {} seq {} was logged, acknowledged at exit, and is not stored",
                    r.agent, r.seq
                ));
            }
        }
    }
}

/// The server's complex is the complex of what it stored.
fn check_complex(
    stored: &[StoredObservation],
    server: &LandmarkComplex,
    failures: &mut Vec<String>,
) {
    let mut union = LandmarkComplex::without_homology();
    for o in stored {
        let _ = union.insert_observation(&o.landmarks);
    }
    let same =
        union.counts() == server.counts() && server.simplices().iter().all(|s| union.contains(s));
    if !same {
        failures.push(format!(
            "the server's complex {:?} is not the complex of its stored observations {:?}",
            server.counts(),
            union.counts()
        ));
    }
}

/// A live agent's replica is the server's log up to its version.
fn check_replica(a: &AgentRecord, server: &LandmarkComplex, failures: &mut Vec<String>) {
    let replica: Option<ReplicaFile> = std::fs::read(&a.replica)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let Some(replica) = replica else {
        failures.push(format!("{} is missing or unreadable", a.replica.display()));
        return;
    };
    let mut synced = LandmarkComplex::new();
    let applied = synced
        .apply_delta(&Delta {
            from: 0,
            to: replica.version,
            simplices: replica.simplices.clone(),
        })
        .and_then(|_| synced.apply_delta(&server.delta_since(replica.version)));
    let prefix =
        server.simplices().get(..replica.version as usize) == Some(replica.simplices.as_slice());
    if applied.is_err() || !prefix || synced.simplices() != server.simplices() {
        failures.push(format!(
            "agent {}'s replica (version {}) is not the server's log up to its version",
            replica.agent, replica.version
        ));
    }
}

/// Ids as the server stores them: sorted, without repeats.
fn sorted(ids: &[u32]) -> Vec<u32> {
    let mut ids = ids.to_vec();
    ids.sort_unstable();
    ids.dedup();
    ids
}
