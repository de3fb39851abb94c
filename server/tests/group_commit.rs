//! The writer's group commit, driven directly: jobs queued before the
//! writer starts are one group (it takes everything queued at once). Each
//! job is answered with its own outcome and the complex's version right
//! after it; the same `(agent, seq)` twice inside one group is stored once
//! (a resend with the same landmarks is a duplicate, one with other
//! landmarks refuses its own job only); and a storage failure in the
//! middle of a group answers every job of the group with the error and
//! leaves nothing of the group stored or merged.

use std::path::Path;
use std::sync::{Arc, RwLock};

use lcx_proto::{LandmarkComplex, LandmarkId};
use lcx_server::ingest::{Global, WriteFailure, WriteHealth, WriteJob, WriteOutcome, writer_loop};
use lcx_server::store::{Store, StoredObservation};
use tokio::sync::{mpsc, oneshot};

type Answer = oneshot::Receiver<Result<WriteOutcome, WriteFailure>>;

fn obs(agent: u64, seq: u64, landmarks: &[LandmarkId]) -> StoredObservation {
    StoredObservation {
        agent,
        seq,
        landmarks: landmarks.to_vec(),
        tick: Some(seq),
        requests: 0,
        bytes: 0,
    }
}

/// Queues every job, then runs the writer over `db` until the queue is
/// drained: the jobs are one group. Returns each job's answer, the shared
/// state and the write health after it.
fn one_group(
    db: &Path,
    jobs: Vec<Vec<StoredObservation>>,
) -> (
    Vec<Result<WriteOutcome, WriteFailure>>,
    Arc<RwLock<Global>>,
    WriteHealth,
) {
    let (store, stored) = Store::open(db).expect("the store opens");
    let global = Arc::new(RwLock::new(Global::new(true)));
    for o in &stored {
        global.write().unwrap().merge(o);
    }
    let (tx, rx) = mpsc::channel(jobs.len().max(1));
    let mut answers: Vec<Answer> = Vec::new();
    for observations in jobs {
        let (reply, answer) = oneshot::channel();
        let job = WriteJob {
            observations,
            bytes: 100,
            reply,
        };
        assert!(tx.try_send(job).is_ok(), "the queue holds every job");
        answers.push(answer);
    }
    drop(tx);
    let (versions, _) = tokio::sync::watch::channel(0);
    let health = WriteHealth::default();
    let state = Arc::clone(&global);
    std::thread::scope(|s| {
        s.spawn(|| writer_loop(store, rx, state, versions, &health).expect("the store closes"));
    });
    let answers = answers
        .into_iter()
        .map(|a| a.blocking_recv().expect("every job is answered"))
        .collect();
    (answers, global, health)
}

/// An error and its causes, one after the other.
fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        out.push_str(": ");
        out.push_str(&c.to_string());
        cause = c.source();
    }
    out
}

fn stored(db: &Path) -> Vec<StoredObservation> {
    Store::open(db).expect("the store opens again").1
}

#[test]
fn jobs_of_one_group_get_their_own_outcomes_and_versions() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("server.db");
    let jobs = vec![
        vec![obs(1, 1, &[1, 2]), obs(1, 2, &[2, 3])],
        vec![obs(2, 1, &[5])],
        vec![obs(3, 1, &[1, 2, 3]), obs(3, 2, &[7, 8]), obs(3, 3, &[9])],
    ];
    // the versions a complex fed the same observations in order goes through
    let mut model = LandmarkComplex::new();
    let want: Vec<(u64, [u64; 3])> = jobs
        .iter()
        .map(|job| {
            let mut added = [0; 3];
            for o in job {
                let a = model.insert_observation(&o.landmarks).unwrap();
                for (sum, new) in added.iter_mut().zip(a.new) {
                    *sum += new;
                }
            }
            (model.version(), added)
        })
        .collect();
    let (answers, global, health) = one_group(&db, jobs.clone());
    for (i, (answer, (version, added))) in answers.iter().zip(&want).enumerate() {
        let o = answer.as_ref().unwrap_or_else(|e| panic!("job {i}: {e:?}"));
        assert_eq!(o.accepted, jobs[i].len() as u64, "job {i}");
        assert_eq!(o.duplicates, 0, "job {i}");
        assert_eq!(o.version, *version, "job {i}: the version right after it");
        assert_eq!(o.added.new, *added, "job {i}");
    }
    assert!(!health.failing());
    let g = global.read().unwrap();
    assert_eq!(g.complex, model);
    // each row is stamped with its own request: the requests so far and their bytes
    let rows = stored(&db);
    let stamps: Vec<(u64, u64)> = rows.iter().map(|r| (r.requests, r.bytes)).collect();
    assert_eq!(
        stamps,
        [(1, 100), (1, 100), (2, 200), (3, 300), (3, 300), (3, 300)]
    );
    assert_eq!(g.requests_total, 3);
}

#[test]
fn the_same_agent_and_seq_twice_in_one_group_is_stored_once() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("server.db");
    let jobs = vec![
        vec![obs(1, 5, &[1, 2]), obs(1, 6, &[3])],
        // a resend of (1, 5) with the same landmarks, and something new
        vec![obs(1, 5, &[1, 2]), obs(2, 1, &[4])],
        // (1, 6) with other landmarks: this job is refused, whole
        vec![obs(2, 2, &[6]), obs(1, 6, &[9])],
        vec![obs(2, 3, &[7])],
    ];
    let (answers, global, _) = one_group(&db, jobs);
    let ok = |i: usize| {
        answers[i]
            .as_ref()
            .unwrap_or_else(|e| panic!("job {i}: {e:?}"))
    };
    assert_eq!((ok(0).accepted, ok(0).duplicates), (2, 0));
    assert_eq!((ok(1).accepted, ok(1).duplicates), (1, 1));
    match &answers[2] {
        Err(WriteFailure::Conflict(c)) => {
            assert_eq!((c.agent, c.seq), (1, 6));
            assert_eq!(
                (c.stored.as_slice(), c.sent.as_slice()),
                (&[3][..], &[9][..])
            );
        }
        other => panic!("job 2: {other:?}"),
    }
    assert_eq!((ok(3).accepted, ok(3).duplicates), (1, 0));
    // the refused job's own other observation (2, 2) was not stored either
    let keys: Vec<(u64, u64)> = stored(&db).iter().map(|r| (r.agent, r.seq)).collect();
    assert_eq!(keys, [(1, 5), (1, 6), (2, 1), (2, 3)]);
    let g = global.read().unwrap();
    assert_eq!(g.complex.observations(), 4);
    assert!(!g.complex.contains(&lcx_proto::Simplex::Vertex(6)));
    assert_eq!(ok(3).version, g.complex.version());
}

#[test]
fn a_storage_failure_mid_group_answers_every_job_and_stores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("server.db");
    // something stored before, by a group of its own
    let (first, _, _) = one_group(&db, vec![vec![obs(9, 1, &[100, 101])]]);
    assert!(first[0].is_ok());
    // the disk "fails" at the fourth row of the next group
    let conn = rusqlite::Connection::open(&db).unwrap();
    conn.execute_batch(
        "CREATE TRIGGER fail_mid_group BEFORE INSERT ON observations WHEN NEW.seq = 1004
         BEGIN SELECT RAISE(ABORT, 'injected storage failure'); END;",
    )
    .unwrap();
    drop(conn);
    let jobs: Vec<Vec<StoredObservation>> = (0..6)
        .map(|j| vec![obs(1, 1000 + j, &[j as LandmarkId, 50])])
        .collect();
    let (answers, global, health) = one_group(&db, jobs);
    for (i, answer) in answers.iter().enumerate() {
        match answer {
            Err(WriteFailure::Storage(e)) => {
                let chain = chain(e.as_ref());
                assert!(
                    chain.contains("injected storage failure"),
                    "job {i}: {chain}"
                );
            }
            other => panic!("job {i} of the failed group: {other:?}"),
        }
    }
    assert!(health.failing(), "/healthz would not say degraded");
    // nothing of the group is stored or merged; what was stored before is kept
    let keys: Vec<(u64, u64)> = stored(&db).iter().map(|r| (r.agent, r.seq)).collect();
    assert_eq!(keys, [(9, 1)]);
    let g = global.read().unwrap();
    assert_eq!(g.complex.observations(), 1);
    assert_eq!(g.complex.counts(), [2, 1, 0]);
    assert_eq!(
        g.requests_total, 1,
        "the failed group's requests are not counted"
    );
}
