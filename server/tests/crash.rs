//! The real `lcx-server` binary under load: SIGKILL mid-load loses nothing
//! acknowledged and counts nothing twice; SIGTERM shuts down cleanly.

use std::collections::HashSet;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lcx_proto::server_api::{ComplexSnapshot, ObservationAck};
use serde_json::json;

/// Starts the binary on port 0 and returns it with its address.
fn start(db: &Path) -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_lcx-server"))
        .args(["--listen", "127.0.0.1:0", "--db"])
        .arg(db)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("lcx-server starts");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .rsplit("http://")
        .next()
        .expect("address line")
        .to_owned();
    assert!(
        addr.starts_with("127.0.0.1:"),
        "unexpected first line {line:?}"
    );
    (child, addr)
}

/// The landmark id of one observation: unique per (agent, seq), so each
/// observation adds exactly one vertex and a counted-twice observation would
/// show as observations > vertices.
fn landmark(agent: u64, seq: u64) -> u64 {
    agent * 100_000 + seq
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_mid_load_loses_no_acknowledged_observation_and_counts_none_twice() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("lcx.db");
    let (mut child, addr) = start(&db);
    let acked: Arc<Mutex<HashSet<(u64, u64)>>> = Arc::default();
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(2))
        .build()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut clients = Vec::new();
    for agent in 0..8u64 {
        let (client, acked, addr) = (client.clone(), Arc::clone(&acked), addr.clone());
        clients.push(tokio::spawn(async move {
            let mut seq = 0u64;
            // Bounded in count and time; ends at the first failed request (the kill).
            while seq < 20_000 && Instant::now() < deadline {
                let batch: Vec<_> = (seq..seq + 3)
                    .map(|s| json!({"seq": s, "landmarks": [landmark(agent, s)]}))
                    .collect();
                let sent = client
                    .post(format!("http://{addr}/v1/observations"))
                    .json(&json!({"agent": agent, "observations": batch}))
                    .send()
                    .await;
                let Ok(resp) = sent else { break };
                if !resp.status().is_success() {
                    break;
                }
                let Ok(ack) = resp.json::<ObservationAck>().await else {
                    break;
                };
                assert_eq!(ack.accepted + ack.duplicates, 3);
                let mut acked = acked.lock().unwrap();
                for s in seq..seq + 3 {
                    acked.insert((agent, s));
                }
                seq += 3;
            }
            seq
        }));
    }
    // Kill once the load is well under way.
    while acked.lock().unwrap().len() < 2_000 && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let mut sent_up_to = Vec::new();
    for c in clients {
        sent_up_to.push(c.await.unwrap());
    }
    let acked = acked.lock().unwrap().clone();
    assert!(
        acked.len() >= 2_000,
        "the load never got going: {} acks",
        acked.len()
    );

    let (mut child, addr) = start(&db);
    let snap: ComplexSnapshot = client
        .get(format!("http://{addr}/complex"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let vertices: HashSet<u64> = snap
        .simplices
        .unwrap()
        .d0
        .iter()
        .map(|s| u64::from(s[0]))
        .collect();
    for (agent, seq) in &acked {
        assert!(
            vertices.contains(&landmark(*agent, *seq)),
            "acknowledged observation ({agent}, {seq}) was lost"
        );
    }
    assert_eq!(
        snap.observations as usize,
        vertices.len(),
        "an observation was counted twice"
    );
    assert!(snap.observations as usize >= acked.len());

    // Resending everything that was acknowledged adds nothing.
    for agent in 0..8u64 {
        let batch: Vec<_> = acked
            .iter()
            .filter(|(a, _)| *a == agent)
            .map(|(_, s)| json!({"seq": s, "landmarks": [landmark(agent, *s)]}))
            .collect();
        for chunk in batch.chunks(1000) {
            let ack: ObservationAck = client
                .post(format!("http://{addr}/v1/observations"))
                .json(&json!({"agent": agent, "since": snap.version, "observations": chunk}))
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            assert_eq!(
                ack.accepted, 0,
                "a resent acknowledged observation was counted again"
            );
        }
    }
    let after: ComplexSnapshot = client
        .get(format!("http://{addr}/complex?since=0"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(after.observations, snap.observations);
    child.kill().unwrap();
    child.wait().unwrap();
}

#[tokio::test]
async fn sigterm_finishes_cleanly_and_keeps_everything() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("lcx.db");
    let (child, addr) = start(&db);
    let client = reqwest::Client::new();
    for seq in 0..10u64 {
        let resp = client
            .post(format!("http://{addr}/v1/observations"))
            .json(&json!({"agent": 1, "observations": [{"seq": seq, "landmarks": [seq, seq + 1]}]}))
            .send()
            .await
            .unwrap();
        assert_eq!(resp.status(), 200);
    }
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let status = child.wait_with_output().unwrap().status;
    assert!(
        status.success(),
        "lcx-server exited with {status} on SIGTERM"
    );
    // A clean close checkpoints the WAL into the main file.
    let wal = dir.path().join("lcx.db-wal");
    assert!(
        !wal.exists() || std::fs::metadata(&wal).unwrap().len() == 0,
        "WAL not checkpointed on shutdown"
    );
    let (mut child, addr) = start(&db);
    let snap: ComplexSnapshot = client
        .get(format!("http://{addr}/complex"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(snap.observations, 10);
    child.kill().unwrap();
    child.wait().unwrap();
}
