//! The uplink against the real `lcx-server` library (SQLite in a temp dir)
//! behind a TCP proxy that kills connections at random: before a request is
//! forwarded (nothing committed) and before an answer is delivered (committed,
//! ack lost). Then the server restarts on a fresh database (it forgot
//! everything) and the agent must resync.

mod common;

use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use common::{proxy, start_server};
use lcx_agent::metrics::AgentMetrics;
use lcx_agent::outbox::{Outbox, PushOutcome};
use lcx_agent::uplink::{Uplink, UplinkConfig};
use lcx_proto::LandmarkComplex;
use lcx_proto::server_api::ComplexSnapshot;

async fn wait_drained(uplink: &Uplink, limit: Duration) -> bool {
    let t = Instant::now();
    while t.elapsed() < limit {
        if uplink.with_outbox(|ob| ob.pending_len() == 0 && !ob.needs_resync()) {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    false
}

async fn snapshot(addr: &str) -> ComplexSnapshot {
    reqwest::get(format!("http://{addr}/complex?since=0"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_server_behind_a_lossy_proxy_gets_every_observation_once() {
    let dir = tempfile::tempdir().unwrap();
    let (addr, stop, handle) = start_server(dir.path().join("a.db")).await;
    let px = proxy(addr.clone(), 0.25).await;
    let mut cfg = UplinkConfig::new(&px.url);
    cfg.request_timeout = Duration::from_millis(500);
    cfg.backoff_base = Duration::from_millis(5);
    cfg.backoff_max = Duration::from_millis(50);
    let metrics = Arc::new(AgentMetrics::new());
    let uplink = Uplink::start(Outbox::new(11), cfg, metrics.clone());
    let mut expected = LandmarkComplex::new();
    for i in 0..200u32 {
        let b = (i * 5) % 60;
        let obs = [b, b + 1, b + 2, b + 7];
        assert!(matches!(uplink.push(&obs), PushOutcome::Queued(_)));
        expected.insert_observation(&obs).unwrap();
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    assert!(
        wait_drained(&uplink, Duration::from_secs(60)).await,
        "outbox did not drain: {:?}",
        metrics.snapshot("t")
    );
    assert!(
        px.killed.load(Relaxed) > 0,
        "the proxy never killed a connection"
    );
    let snap = snapshot(&addr).await;
    // counted once each, however often resent
    assert_eq!(snap.observations, 200);
    let mut server = LandmarkComplex::new();
    server.apply_delta(snap.update.as_ref().unwrap()).unwrap();
    assert_eq!(server, expected);
    // the replica is a subset of the server's complex and, after one clean exchange, equal
    px.lossy.store(false, Relaxed);
    uplink.push(&[1, 2]);
    assert!(wait_drained(&uplink, Duration::from_secs(10)).await);
    let replica = uplink.with_outbox(|ob| ob.replica().clone());
    for s in replica.simplices() {
        assert!(server.contains(s));
    }
    assert_eq!(replica, server);
    assert!(metrics.snapshot("t").retries > 0);

    // restart the server on a fresh database: it forgot everything
    stop.send(()).unwrap();
    handle.await.unwrap();
    let (addr2, stop2, handle2) = start_server(dir.path().join("b.db")).await;
    *px.upstream.lock().unwrap() = addr2.clone();
    uplink.push(&[100, 101, 102]);
    assert!(
        wait_drained(&uplink, Duration::from_secs(20)).await,
        "{:?}",
        metrics.snapshot("t")
    );
    uplink.push(&[103]);
    assert!(wait_drained(&uplink, Duration::from_secs(20)).await);
    assert!(metrics.snapshot("t").resyncs >= 1);
    let snap2 = snapshot(&addr2).await;
    assert_eq!(snap2.observations, 2);
    let mut server2 = LandmarkComplex::new();
    server2.apply_delta(snap2.update.as_ref().unwrap()).unwrap();
    assert_eq!(uplink.with_outbox(|ob| ob.replica().clone()), server2);
    assert_eq!(uplink.shutdown(Duration::from_secs(2)).await, 0);
    stop2.send(()).unwrap();
    handle2.await.unwrap();
}

/// The whole complex from a server, page by page.
async fn pull_all(addr: &str) -> LandmarkComplex {
    let mut complex = LandmarkComplex::new();
    loop {
        let url = format!("http://{addr}/complex?since={}", complex.version());
        let snap: ComplexSnapshot = reqwest::get(url).await.unwrap().json().await.unwrap();
        complex.apply_delta(snap.update.as_ref().unwrap()).unwrap();
        if !snap.more {
            return complex;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_joining_a_large_complex_pulls_every_page() {
    let dir = tempfile::tempdir().unwrap();
    let (addr, stop, handle) = start_server(dir.path().join("big.db")).await;
    // another agent's 10 observations of 24 new landmarks: 23,240 simplices,
    // more than one answer carries
    let client = reqwest::Client::new();
    for k in 0..10u32 {
        let ids: Vec<u32> = (k * 24..k * 24 + 24).collect();
        let body = serde_json::json!({"agent": 1, "observations": [{"seq": k, "landmarks": ids}]});
        let resp = client
            .post(format!("http://{addr}/v1/observations"))
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_eq!(resp.status(), 200);
    }
    let uplink = Uplink::start(
        Outbox::new(2),
        UplinkConfig::new(format!("http://{addr}")),
        Arc::new(AgentMetrics::new()),
    );
    uplink.push(&[1000, 1001]);
    // 23,240 + the agent's own 3 simplices
    let total = 23_243;
    let t = Instant::now();
    while uplink.with_outbox(|ob| ob.replica().version()) < total {
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "replica stuck at version {} of {total}",
            uplink.with_outbox(|ob| ob.replica().version()),
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(
        uplink.with_outbox(|ob| ob.replica().clone()),
        pull_all(&addr).await
    );
    assert_eq!(uplink.shutdown(Duration::from_secs(2)).await, 0);
    stop.send(()).unwrap();
    handle.await.unwrap();
}
