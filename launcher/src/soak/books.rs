//! The soak's books: what the agents logged and hold against what the
//! server stored, all read over the server's HTTP API.
//!
//! - every observation the live agents logged is stored exactly once, with
//!   the landmarks logged (they exit with nothing unacknowledged); of a
//!   killed agent's, every one its acknowledgements log covers (written the
//!   moment each acknowledgement arrived, so it survives the SIGKILL); the
//!   rest of a killed agent's were never acknowledged and are counted
//!   apart, stored or not; nothing is stored that no agent logged;
//! - the server's complex equals the complex of the stored observations;
//! - each live agent's replica is exactly the server's log up to the
//!   replica's version, so a final sync (the rest of the log applied, as the
//!   uplink pulls it) makes it equal to the server's complex.

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;

use anyhow::Context;
use lcx_proto::LandmarkComplex;
use lcx_proto::agent_api::{AckRecord, ObservationRecord, ReplicaFile};
use lcx_proto::complex::Delta;
use lcx_proto::server_api::{ComplexSnapshot, StoredObservation};

use crate::run::Run;

/// One agent's records, as the soak left them.
pub struct AgentRecord {
    /// Its observation log (`agent-N.jsonl`).
    log: PathBuf,
    /// Its acknowledgements log (`agent-N.acks.jsonl`).
    acks: PathBuf,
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
                    acks: run.out.join(format!("agent-{}.acks.jsonl", a.index)),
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
    /// Of those, the ones acknowledged: a live agent's all (it exits with
    /// nothing unacknowledged), a killed one's up to its acknowledgements log.
    pub acknowledged: u64,
    /// Logged by a killed agent, never acknowledged, and not stored.
    pub died_in_outbox: u64,
    /// Acknowledged and not stored: the target is 0.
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
        acknowledged: 0,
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
    let acked_through = acked_through(a, failures);
    for line in record_lines(&a.log, a.killed) {
        let Ok(r) = serde_json::from_str::<ObservationRecord>(&line) else {
            failures.push(format!("{}: unreadable log line {line:?}", a.log.display()));
            continue;
        };
        if !logged_keys.insert((r.agent, r.seq)) {
            continue;
        }
        books.logged += 1;
        // a live agent exits with everything acknowledged (its summary says so)
        let acknowledged = !a.killed || acked_through.is_some_and(|t| r.seq <= t);
        books.acknowledged += u64::from(acknowledged);
        match by_key.get(&(r.agent, r.seq)) {
            Some(landmarks) if *landmarks == sorted(&r.landmarks) => {}
            Some(landmarks) => failures.push(format!(
                "agent {} seq {}: stored {landmarks:?}, logged {:?}",
                r.agent, r.seq, r.landmarks
            )),
            None if !acknowledged => books.died_in_outbox += 1,
            None => {
                books.lost += 1;
                let how = if a.killed {
                    "acknowledged (its acknowledgements log says so)"
                } else {
                    "acknowledged at exit"
                };
                failures.push(format!(
                    "agent {} seq {} was logged, {how}, and is not stored",
                    r.agent, r.seq
                ));
            }
        }
    }
}

/// The highest sequence number an agent's acknowledgements log covers
/// (`None`: no acknowledgement, or no log).
fn acked_through(a: &AgentRecord, failures: &mut Vec<String>) -> Option<u64> {
    let mut highest = None;
    for line in record_lines(&a.acks, a.killed) {
        match serde_json::from_str::<AckRecord>(&line) {
            Ok(r) => highest = highest.max(Some(r.acked_through)),
            Err(_) => failures.push(format!("{}: unreadable line {line:?}", a.acks.display())),
        }
    }
    highest
}

/// The lines of one of an agent's JSON-lines files (none when it is
/// missing). A killed agent may have died half-way through its last line,
/// which is then left out.
fn record_lines(path: &std::path::Path, killed: bool) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    if killed
        && lines
            .last()
            .is_some_and(|l| serde_json::from_str::<serde_json::Value>(l).is_err())
    {
        lines.pop();
    }
    lines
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes an agent's records: observations `1..=logged` (landmarks
    /// `[seq, seq + 1]`) and one acknowledgement per entry of `acks`.
    fn agent(
        dir: &std::path::Path,
        id: u64,
        logged: u64,
        acks: &[u64],
        killed: bool,
    ) -> AgentRecord {
        let log = dir.join(format!("agent-{id}.jsonl"));
        let acks_path = dir.join(format!("agent-{id}.acks.jsonl"));
        let mut text = String::new();
        for seq in 1..=logged {
            let r = ObservationRecord {
                agent: id,
                landmarks: vec![seq as u32, seq as u32 + 1],
                seq,
            };
            text.push_str(&serde_json::to_string(&r).unwrap());
            text.push('\n');
        }
        std::fs::write(&log, text).unwrap();
        let mut text = String::new();
        for &through in acks {
            let r = AckRecord {
                agent: id,
                acked_through: through,
            };
            text.push_str(&serde_json::to_string(&r).unwrap());
            text.push('\n');
        }
        std::fs::write(&acks_path, text).unwrap();
        AgentRecord {
            log,
            acks: acks_path,
            replica: dir.join(format!("agent-{id}.replica.json")),
            killed,
        }
    }

    fn stored(id: u64, seqs: impl Iterator<Item = u64>) -> Vec<StoredObservation> {
        seqs.map(|seq| StoredObservation {
            agent: id,
            seq,
            landmarks: vec![seq as u32, seq as u32 + 1],
            tick: None,
        })
        .collect()
    }

    /// The books of one killed agent that logged 10 observations, was
    /// acknowledged through seq 6, and of which the server holds `held`.
    fn killed_agent_books(held: impl Iterator<Item = u64>) -> (Books, Vec<String>) {
        let dir = tempfile::tempdir().unwrap();
        let records = AgentRecords(vec![agent(dir.path(), 5, 10, &[3, 6], true)]);
        let stored = stored(5, held);
        let mut server = LandmarkComplex::new();
        for o in &stored {
            let _ = server.insert_observation(&o.landmarks);
        }
        let mut failures = Vec::new();
        let books = check(&records, &stored, &server, &mut failures);
        (books, failures)
    }

    #[test]
    fn a_killed_agents_unacknowledged_tail_died_in_its_outbox() {
        let (books, failures) = killed_agent_books(1..=7);
        assert!(failures.is_empty(), "{failures:?}");
        assert_eq!((books.logged, books.acknowledged), (10, 6));
        assert_eq!((books.died_in_outbox, books.lost), (3, 0));
    }

    #[test]
    fn an_acknowledged_observation_the_server_lost_fails_the_soak() {
        // seq 4 was acknowledged (through 6) and then lost by the server
        let (books, failures) = killed_agent_books((1..=7).filter(|&s| s != 4));
        assert_eq!(books.lost, 1);
        assert_eq!(books.died_in_outbox, 3);
        assert!(
            failures
                .iter()
                .any(|f| f.contains("seq 4") && f.contains("acknowledgements log")),
            "{failures:?}"
        );
    }

    #[test]
    fn a_live_agents_missing_observation_is_lost_and_a_stranger_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let live = agent(dir.path(), 1, 3, &[], false);
        let replica = ReplicaFile {
            agent: 1,
            version: 0,
            simplices: Vec::new(),
        };
        std::fs::write(&live.replica, serde_json::to_vec(&replica).unwrap()).unwrap();
        let records = AgentRecords(vec![live]);
        let mut stored = stored(1, [1, 3].into_iter());
        stored.extend(super::tests::stored(9, 1..=1));
        let mut server = LandmarkComplex::new();
        for o in &stored {
            let _ = server.insert_observation(&o.landmarks);
        }
        let mut failures = Vec::new();
        let books = check(&records, &stored, &server, &mut failures);
        assert_eq!((books.lost, books.acknowledged), (1, 3));
        assert!(failures.iter().any(|f| f.contains("seq 2")), "{failures:?}");
        assert!(
            failures
                .iter()
                .any(|f| f.contains("1 stored observations no agent logged")),
            "{failures:?}"
        );
    }

    #[test]
    fn a_half_written_last_line_of_a_killed_agent_is_left_out() {
        let dir = tempfile::tempdir().unwrap();
        let a = agent(dir.path(), 2, 2, &[2], true);
        let mut acks = std::fs::read_to_string(&a.acks).unwrap();
        acks.push_str("{\"agent\":2,\"acked_thr");
        std::fs::write(&a.acks, acks).unwrap();
        let mut failures = Vec::new();
        assert_eq!(acked_through(&a, &mut failures), Some(2));
        assert!(failures.is_empty(), "{failures:?}");
    }
}
