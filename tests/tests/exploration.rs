//! Whole runs through the real processes: lcx-server + lcx-sim + 4 lcx-agent,
//! to 300 observations, with the test ONNX model (acts on the sim's TCP
//! port) and with LCCA (acts on the sim's Unix socket).
//!
//! Asserts what a user relies on: the server's complex is exactly the union
//! of the observations the agents made, each observation counted once, every
//! agent's replica is part of the server's complex, and the curve never goes
//! down.

use std::collections::HashSet;
use std::process::Command;
use std::time::{Duration, Instant};

use lcx_proto::agent_api::RunSummary;
use lcx_proto::server_api::{ComplexSnapshot, Curve, Health, HomologyReport};
use lcx_proto::{LandmarkComplex, Simplex};
use lcx_tests::{binary, repo_root, start_listening, terminate};
use serde_json::Value;

const TARGET: u64 = 300;

fn explore(policy: &str, extra: &[&str], unix_socket: bool) {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("server.db");
    let socket = dir.path().join("sim.sock");
    let mut sim_args = vec![
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--clock",
        "lockstep",
        "--agents",
        "4",
        "--seed",
        "3",
        "--obstacles",
        "10",
    ];
    if unix_socket {
        sim_args.extend(["--socket", socket.to_str().unwrap()]);
    }
    let server = start_listening(
        &binary("lcx-server"),
        &["--listen", "127.0.0.1:0", "--db", db.to_str().unwrap()],
        &dir.path().join("server.log"),
    );
    let sim = start_listening(&binary("lcx-sim"), &sim_args, &dir.path().join("sim.log"));
    let mut agents = Vec::new();
    for i in 0..4 {
        let record = dir.path().join(format!("agent-{i}.jsonl"));
        let replica = dir.path().join(format!("agent-{i}-replica.json"));
        let mut args: Vec<String> = vec![
            "--sim".into(),
            sim.url.clone(),
            "--server".into(),
            server.url.clone(),
            "--policy".into(),
            policy.into(),
            "--seed".into(),
            i.to_string(),
            "--observations-log".into(),
            record.display().to_string(),
            "--replica-out".into(),
            replica.display().to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        if unix_socket {
            args.extend(["--sim-socket".into(), socket.display().to_string()]);
        }
        let child = Command::new(binary("lcx-agent"))
            .args(&args)
            .stdout(std::fs::File::create(dir.path().join(format!("agent-{i}.out"))).unwrap())
            .stderr(std::fs::File::create(dir.path().join(format!("agent-{i}.log"))).unwrap())
            .spawn()
            .unwrap();
        agents.push((child, record, replica));
    }

    let client = reqwest::blocking::Client::builder()
        .timeout(Duration::from_secs(5))
        .build()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(600);
    loop {
        let health: Health = client
            .get(format!("{}/healthz", server.url))
            .send()
            .unwrap()
            .json()
            .unwrap();
        if health.observations >= TARGET {
            break;
        }
        for (i, (child, _, _)) in agents.iter_mut().enumerate() {
            if let Some(status) = child.try_wait().unwrap() {
                let log = std::fs::read_to_string(dir.path().join(format!("agent-{i}.log")))
                    .unwrap_or_default();
                panic!("agent {i} exited early ({status}):\n{log}");
            }
        }
        assert!(
            Instant::now() < deadline,
            "no {TARGET} observations within 10 minutes: {health:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }

    // Stop the agents: each makes a final flush and writes its replica.
    for (i, (child, _, _)) in agents.iter_mut().enumerate() {
        assert!(
            terminate(child, Duration::from_secs(20)),
            "agent {i} did not exit cleanly on SIGTERM"
        );
    }

    let mut union = LandmarkComplex::new();
    let mut made: HashSet<(u64, u64)> = HashSet::new();
    let mut replicas = Vec::new();
    for (i, (_, record, replica)) in agents.iter().enumerate() {
        let text = std::fs::read_to_string(record).expect("agent wrote its observations log");
        for line in text.lines() {
            let v: Value = serde_json::from_str(line).unwrap();
            let key = (v["agent"].as_u64().unwrap(), v["seq"].as_u64().unwrap());
            assert!(made.insert(key), "agent reused (agent, seq) {key:?}");
            let ids: Vec<u32> = serde_json::from_value(v["landmarks"].clone()).unwrap();
            union.insert_observation(&ids).unwrap();
        }
        let r: Value = serde_json::from_str(
            &std::fs::read_to_string(replica).expect("agent wrote its replica"),
        )
        .unwrap();
        let simplices: Vec<Simplex> = serde_json::from_value(r["simplices"].clone()).unwrap();
        replicas.push(simplices);
        let out = std::fs::read_to_string(dir.path().join(format!("agent-{i}.out"))).unwrap();
        let summary: RunSummary =
            serde_json::from_str(out.lines().last().expect("agent printed its summary")).unwrap();
        assert_eq!(
            summary.unacked_at_exit, 0,
            "agent {i} left observations unacknowledged: {summary:?}"
        );
        assert!(
            summary.metrics.replica_b0 >= 1,
            "agent {i} reported no piece in its replica: {summary:?}"
        );
    }
    assert_eq!(replicas.len(), 4, "every agent wrote its replica at exit");

    let snap: ComplexSnapshot = client
        .get(format!("{}/complex", server.url))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert!(snap.observations >= TARGET);
    assert_eq!(
        snap.observations as usize,
        made.len(),
        "server observations != distinct observations the agents made"
    );
    let by_dim = snap.simplices.unwrap();
    let server_set: HashSet<Vec<u32>> = by_dim
        .d0
        .into_iter()
        .chain(by_dim.d1)
        .chain(by_dim.d2)
        .collect();
    let union_set: HashSet<Vec<u32>> = union.simplices().iter().map(|s| s.ids()).collect();
    assert_eq!(
        server_set.len(),
        union_set.len(),
        "server complex differs in size from the union of observations"
    );
    assert_eq!(
        server_set, union_set,
        "server complex != union of the agents' observations"
    );
    assert!(
        union.counts()[2] > 0,
        "the run found no triangle at all: the test would prove little"
    );
    for (i, replica) in replicas.iter().enumerate() {
        for s in replica {
            assert!(
                server_set.contains(&s.ids()),
                "agent {i}'s replica holds {s:?}, which the server lacks"
            );
        }
        assert!(
            !replica.is_empty(),
            "agent {i}'s replica is empty: it never synced"
        );
    }

    let curve: Curve = client
        .get(format!("{}/complex/curve", server.url))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert_eq!(curve.observations, snap.observations);
    // The map's topology does not depend on the order views arrived in: the
    // server's Betti numbers (built in commit order) equal those of the
    // union built agent by agent.
    let homology: HomologyReport = client
        .get(format!("{}/complex/homology", server.url))
        .send()
        .unwrap()
        .json()
        .unwrap();
    let expected = union.betti().unwrap();
    assert_eq!(
        (homology.b0, homology.b1, homology.euler_characteristic),
        (expected.b0, expected.b1, expected.euler_characteristic),
        "server's homology {homology:?} != the union's {expected:?}"
    );
    assert_eq!(homology.version, snap.version);
    assert_eq!(
        (curve.b0.last().copied(), curve.b1.last().copied()),
        (Some(homology.b0), Some(homology.b1)),
        "the curve's last b0/b1 differ from /complex/homology"
    );
    for w in curve.counts.windows(2) {
        for k in 0..3 {
            assert!(
                w[0][k] <= w[1][k],
                "curve went down: {:?} -> {:?}",
                w[0],
                w[1]
            );
        }
    }
    drop(sim);
    drop(server);
    if unix_socket {
        // with --sim-socket an agent's acts have no other way to the sim
        let log = std::fs::read_to_string(dir.path().join("sim.log")).unwrap_or_default();
        assert!(
            log.contains("listening on a Unix socket"),
            "the sim did not serve its Unix socket:\n{log}"
        );
    }
}

#[test]
fn four_agents_with_the_test_onnx_model_build_the_union_of_their_observations() {
    let model = repo_root().join("models/test-policy.onnx");
    assert!(model.exists(), "{} is missing", model.display());
    explore(model.to_str().unwrap(), &["--stochastic"], false);
}

#[test]
fn four_lcca_agents_build_the_union_of_their_observations() {
    explore("lcca", &[], true);
}
