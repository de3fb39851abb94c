//! The whole system in one process: the real sim (lockstep, rapier world)
//! and the real server (SQLite) as libraries, and four agents (greedy x 2,
//! the ONNX test model, LCCA) through the same runner the binary uses.
//! Checks, in miniature, what the cross-process tests check over the real
//! binaries (`tests/`).

use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::Duration;

use lcx_agent::metrics::AgentMetrics;
use lcx_agent::policy::onnx::OnnxOptions;
use lcx_agent::policy::spec::PolicySpec;
use lcx_agent::runner::{RunConfig, run};
use lcx_proto::LandmarkComplex;
use lcx_proto::agent_api::{ObservationRecord, ReplicaFile, StopReason};
use lcx_proto::server_api::{ComplexSnapshot, Curve};
use lcx_sim::server::{Clock, ServerConfig, SimServer};
use lcx_sim::{MapFile, ObstacleSpec, ScenarioConfig};
use tokio::net::TcpListener;
use tokio::sync::watch;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn four_agents_real_sim_real_server() {
    let dir = tempfile::tempdir().unwrap();

    // server
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let server = format!("http://{}", listener.local_addr().unwrap());
    let (server_stop, server_stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server_task = tokio::spawn(lcx_server::run(
        listener,
        lcx_server::Config {
            db_path: dir.path().join("lcx.db"),
            ..Default::default()
        },
        async move {
            let _ = server_stop_rx.await;
        },
    ));

    // sim
    let map = MapFile::generate(&ScenarioConfig {
        seed: 3,
        obstacles: ObstacleSpec::Count(6),
        ..Default::default()
    })
    .unwrap();
    let sim_state = SimServer::new(
        map,
        ServerConfig {
            clock: Clock::Lockstep,
            timeout: Duration::from_secs(2),
            max_agents: 4,
            ..Default::default()
        },
    );
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let sim = format!("http://{}", listener.local_addr().unwrap());
    let (sim_stop, sim_stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sim_task = tokio::spawn(lcx_sim::server::run(listener, sim_state, async move {
        let _ = sim_stop_rx.await;
    }));

    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/test-policy.onnx");
    let specs = [
        PolicySpec::Greedy,
        PolicySpec::Greedy,
        PolicySpec::Onnx(model),
        PolicySpec::Lcca,
    ];
    let (_stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = Vec::new();
    for (i, spec) in specs.iter().enumerate() {
        let policy = spec
            .build(&OnnxOptions::default(), i as u64, Some(&server))
            .unwrap();
        let mut cfg = RunConfig::new(&sim, &server);
        cfg.max_decisions = Some(400);
        cfg.name = Some(format!("a{i}"));
        cfg.observations_log = Some(dir.path().join(format!("obs{i}.jsonl")));
        cfg.replica_out = Some(dir.path().join(format!("replica{i}.json")));
        tasks.push(tokio::spawn(run(
            cfg,
            policy,
            Arc::new(AgentMetrics::new()),
            stop_rx.clone(),
        )));
    }
    let mut summaries = Vec::new();
    for t in tasks {
        summaries.push(t.await.unwrap().unwrap());
    }
    let client = reqwest::Client::new();
    let whole: ComplexSnapshot = client
        .get(format!("{server}/complex"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let curve: Curve = client
        .get(format!("{server}/complex/curve"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    sim_stop.send(()).unwrap();
    server_stop.send(()).unwrap();
    sim_task.await.unwrap().unwrap();
    server_task.await.unwrap().unwrap();

    // every agent ran to the end and left nothing unacknowledged
    let mut ids = BTreeSet::new();
    for s in &summaries {
        assert_eq!(s.stop, StopReason::MaxDecisions);
        assert_eq!(s.metrics.decisions, 400);
        assert_eq!(s.unacked_at_exit, 0, "{s:?}");
        assert_eq!(s.metrics.seq_collisions, 0);
        ids.insert(s.metrics.agent);
    }
    assert_eq!(ids.len(), 4, "agent ids must be distinct");

    // the server's complex is the union of every observation the agents made
    let mut union = LandmarkComplex::new();
    let mut distinct = BTreeSet::new();
    for i in 0..4 {
        let text =
            std::fs::read_to_string(dir.path().join(format!("obs{i}.jsonl"))).unwrap_or_default();
        for line in text.lines() {
            let r: ObservationRecord = serde_json::from_str(line).unwrap();
            union.insert_observation(&r.landmarks).unwrap();
            assert!(distinct.insert((r.agent, r.seq)));
        }
    }
    let total_observations: u64 = summaries.iter().map(|s| s.metrics.observations).sum();
    assert_eq!(distinct.len() as u64, total_observations);
    assert_eq!(whole.observations, total_observations);
    assert!(
        total_observations > 10,
        "too few observations to mean anything: {total_observations}"
    );
    let by_dim = whole.simplices.unwrap();
    let server_sets: Vec<BTreeSet<Vec<u32>>> = [by_dim.d0, by_dim.d1, by_dim.d2]
        .into_iter()
        .map(|d| d.into_iter().collect())
        .collect();
    for (dim, server_set) in server_sets.iter().enumerate() {
        let mine: BTreeSet<Vec<u32>> = union
            .simplices_of_dim(dim)
            .iter()
            .map(|s| s.ids())
            .collect();
        assert_eq!(&mine, server_set, "dimension {dim}");
    }

    // each replica is a subset of the server's complex
    for (i, summary) in summaries.iter().enumerate() {
        let replica: ReplicaFile = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(format!("replica{i}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(replica.agent, summary.metrics.agent);
        for s in &replica.simplices {
            let ids = s.ids();
            assert!(
                server_sets[ids.len() - 1].contains(&ids),
                "agent {i}: {ids:?} not on the server"
            );
        }
    }

    // counts never decrease along the curve
    assert_eq!(curve.counts.len() as u64, curve.observations);
    for w in curve.counts.windows(2) {
        assert!((0..3).all(|d| w[1][d] >= w[0][d]), "{w:?}");
    }
}
