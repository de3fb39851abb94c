//! The act stream against the real sim (lockstep, in-process) behind a TCP
//! proxy that kills connections at random: the agent reconnects, resends and
//! runs to the end.

mod common;

use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use common::proxy;
use lcx_agent::metrics::AgentMetrics;
use lcx_agent::policy::greedy::GreedyPolicy;
use lcx_agent::runner::{RunConfig, run};
use lcx_proto::agent_api::{SimTransport, StopReason};
use lcx_sim::server::{Clock, ServerConfig, SimServer};
use lcx_sim::{MapFile, ObstacleSpec, ScenarioConfig};
use tokio::net::TcpListener;
use tokio::sync::watch;

async fn start_sim() -> (String, SimServer, tokio::sync::oneshot::Sender<()>) {
    let map = MapFile::generate(&ScenarioConfig {
        seed: 4,
        obstacles: ObstacleSpec::Count(4),
        ..Default::default()
    })
    .unwrap();
    let sim = SimServer::new(
        map,
        ServerConfig {
            clock: Clock::Lockstep,
            timeout: Duration::from_secs(2),
            max_agents: 4,
            ..Default::default()
        },
    );
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(lcx_sim::server::run(listener, sim.clone(), async move {
        let _ = stop_rx.await;
    }));
    (addr, sim, stop)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_stream_is_reopened_and_the_run_goes_on() {
    let (sim_addr, sim, _stop) = start_sim().await;
    // 2% of the chunks (an act is one chunk each way) kill their connection,
    // registration included (it retries)
    let px = proxy(sim_addr, 0.02).await;
    // no server: observations stay in the outbox, not what this test is about
    let mut cfg = RunConfig::new(&px.url, "http://127.0.0.1:9");
    cfg.max_decisions = Some(400);
    cfg.sim_timeout = Duration::from_secs(2);
    cfg.final_flush = Duration::from_millis(100);
    cfg.holds = false;
    assert_eq!(cfg.sim_transport, SimTransport::Ws);
    let metrics = Arc::new(AgentMetrics::new());
    let (_tx, rx) = watch::channel(false);
    let summary = tokio::time::timeout(
        Duration::from_secs(120),
        run(cfg, Box::new(GreedyPolicy::new(3)), metrics, rx),
    )
    .await
    .unwrap()
    .unwrap();
    assert_eq!(summary.stop, StopReason::MaxDecisions, "{summary:?}");
    assert_eq!(summary.metrics.decisions, 400);
    let killed = px.killed.load(Relaxed);
    assert!(
        killed >= 2,
        "the proxy killed {killed} connections; the test needs some"
    );
    // every kill after registration cost a resent act, and the world kept going
    assert!(
        summary.metrics.sim_requests > 400,
        "{}",
        summary.metrics.sim_requests
    );
    assert!(sim.tick() >= 400, "tick {}", sim.tick());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_stopped_while_waiting_for_its_turn_still_writes_its_replica() {
    let (sim_addr, sim, _stop) = start_sim().await;
    // agent 0 registers in turn and then never acts: a later robot's
    // registration waits for it (until the sim's 2 s silence timeout)
    sim.register(lcx_proto::sim_api::RegisterRequest {
        in_turn: true,
        ..Default::default()
    })
    .await
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let replica = dir.path().join("replica.json");
    let mut cfg = RunConfig::new(format!("http://{sim_addr}"), "http://127.0.0.1:9");
    cfg.replica_out = Some(replica.clone());
    let (tx, rx) = watch::channel(false);
    let robot = tokio::spawn(run(
        cfg,
        Box::new(GreedyPolicy::new(3)),
        Arc::new(AgentMetrics::new()),
        rx,
    ));
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(!robot.is_finished(), "registration did not wait its turn");
    tx.send(true).unwrap();
    let summary = tokio::time::timeout(Duration::from_secs(5), robot)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(summary.stop, StopReason::Shutdown);
    let file: lcx_proto::agent_api::ReplicaFile =
        serde_json::from_slice(&std::fs::read(&replica).expect("replica written")).unwrap();
    assert_eq!((file.version, file.simplices.len()), (0, 0));
}
