//! The uplink against a fake server that drops requests, loses answers, hangs,
//! starts late, and forgets its state.

mod common;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{Faults, fake_server, fake_server_on};
use lcx_agent::metrics::AgentMetrics;
use lcx_agent::outbox::{Outbox, PushOutcome};
use lcx_agent::uplink::{Uplink, UplinkConfig};
use lcx_proto::LandmarkComplex;

/// A deadline that only catches a hang.
const HANG: Duration = Duration::from_secs(30);

fn config(url: &str) -> UplinkConfig {
    let mut c = UplinkConfig::new(url);
    c.request_timeout = Duration::from_millis(300);
    c.backoff_base = Duration::from_millis(5);
    c.backoff_max = Duration::from_millis(50);
    c
}

async fn wait_until(limit: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t = Instant::now();
    while t.elapsed() < limit {
        if f() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    f()
}

fn observation(i: u32) -> Vec<u32> {
    // overlapping windows, some repeated
    let b = (i * 7) % 40;
    vec![b, b + 1, b + 3]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nothing_is_lost_when_the_server_drops_requests_and_answers() {
    let faults = Faults {
        drop_before: 0.3,
        lose_ack: 0.2,
        hang: 0.05,
        hang_for: Duration::from_millis(600),
    };
    let (url, server) = fake_server(faults, 42).await;
    let metrics = Arc::new(AgentMetrics::new());
    let uplink = Uplink::start(Outbox::new(9), config(&url), metrics.clone());
    let mut queued = BTreeMap::new();
    for i in 0..300u32 {
        let obs = observation(i);
        match uplink.push(&obs) {
            PushOutcome::Queued(seq) => {
                queued.insert(seq, obs);
            }
            other => panic!("unexpected {other:?}"),
        }
        // a decision period of a few ms: many requests, each carrying what is pending
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    assert!(
        wait_until(Duration::from_secs(30), || uplink
            .with_outbox(|ob| ob.pending_len() == 0))
        .await,
        "outbox did not drain"
    );
    {
        let s = server.lock().unwrap();
        // every queued observation reached the server exactly once
        assert_eq!(s.observations.len(), queued.len());
        for ((agent, seq), ids) in &s.observations {
            assert_eq!(*agent, 9);
            let mut want = queued[seq].clone();
            want.sort_unstable();
            assert_eq!(ids, &want);
        }
        assert!(
            s.failed > 0,
            "the fault injection never fired ({} requests)",
            s.requests
        );
    }
    // the replica converges to the server's complex (after one more exchange it is exact)
    uplink.push(&[1000]);
    assert!(
        wait_until(Duration::from_secs(30), || uplink
            .with_outbox(|ob| ob.pending_len() == 0))
        .await
    );
    let server_complex = server.lock().unwrap().complex.clone();
    let replica = uplink.with_outbox(|ob| ob.replica().clone());
    assert_eq!(replica, server_complex);
    let snap = metrics.snapshot("test");
    assert!(snap.retries > 0);
    // lost answers cause resends, which are not collisions
    assert_eq!(snap.seq_collisions, 0);
    assert_eq!(snap.observations, 301);
    assert_eq!(snap.observations_acked, 301);
    assert!(snap.bytes_up > 0 && snap.bytes_down > 0);
    assert_eq!(uplink.shutdown(Duration::from_secs(1)).await, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keeps_observations_while_the_server_is_down_and_delivers_them_later() {
    // reserve a port, close it: nothing listens there yet
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let url = format!("http://127.0.0.1:{port}");
    let metrics = Arc::new(AgentMetrics::new());
    let uplink = Uplink::start(Outbox::new(1), config(&url), metrics.clone());
    // pushing queues, with the server down: all 50 are pending (none was
    // sent) until the uplink has failed to reach the server
    for i in 0..50 {
        assert!(matches!(
            uplink.push(&observation(i)),
            PushOutcome::Queued(_)
        ));
    }
    assert!(wait_until(HANG, || metrics.snapshot("t").retries > 0).await);
    assert_eq!(uplink.with_outbox(|ob| ob.pending_len()), 50);
    // the server comes up on that port
    let listener = tokio::net::TcpListener::bind(("127.0.0.1", port))
        .await
        .unwrap();
    let (_url, server) = fake_server_on(listener, Faults::default(), 1).await;
    assert!(
        wait_until(Duration::from_secs(30), || uplink
            .with_outbox(|ob| ob.pending_len() == 0))
        .await
    );
    assert_eq!(server.lock().unwrap().observations.len(), 50);
    uplink.shutdown(Duration::from_secs(1)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_that_forgot_everything_triggers_a_resync() {
    let (url, server) = fake_server(Faults::default(), 1).await;
    let metrics = Arc::new(AgentMetrics::new());
    let uplink = Uplink::start(Outbox::new(3), config(&url), metrics.clone());
    for i in 0..20 {
        uplink.push(&observation(i));
    }
    assert!(
        wait_until(Duration::from_secs(10), || uplink
            .with_outbox(|ob| ob.pending_len() == 0))
        .await
    );
    assert!(uplink.with_outbox(|ob| ob.replica().version()) > 0);
    // the server loses its state, and someone else adds a little
    {
        let mut s = server.lock().unwrap();
        s.complex = LandmarkComplex::new();
        s.seen.clear();
        s.observations.clear();
        s.complex.insert_observation(&[500, 501]).unwrap();
    }
    uplink.push(&[7, 8]);
    assert!(
        wait_until(Duration::from_secs(10), || uplink
            .with_outbox(|ob| ob.pending_len() == 0 && !ob.needs_resync()))
        .await
    );
    // one more round so the replica has the latest update
    uplink.push(&[9]);
    assert!(
        wait_until(Duration::from_secs(10), || uplink
            .with_outbox(|ob| ob.pending_len() == 0 && !ob.needs_resync()))
        .await
    );
    let server_complex = server.lock().unwrap().complex.clone();
    assert_eq!(
        uplink.with_outbox(|ob| ob.replica().clone()),
        server_complex
    );
    assert!(metrics.snapshot("t").resyncs >= 1);
    assert!(uplink.with_outbox(|ob| ob.is_detected(500)));
    uplink.shutdown(Duration::from_secs(1)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn memory_is_bounded_while_the_server_is_down() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let url = format!("http://127.0.0.1:{port}");
    let metrics = Arc::new(AgentMetrics::new());
    let uplink = Uplink::start(Outbox::with_cap(5, 64), config(&url), metrics.clone());
    let (mut queued, mut redundant, mut full) = (0, 0, 0);
    for i in 0..1000u32 {
        // half of them repeat a set already pending
        let obs = if i % 2 == 0 {
            vec![i, i + 1]
        } else {
            vec![0, 1]
        };
        match uplink.push(&obs) {
            PushOutcome::Queued(_) => queued += 1,
            PushOutcome::Redundant => redundant += 1,
            PushOutcome::Full => full += 1,
            PushOutcome::Invalid(e) => panic!("{e}"),
        }
    }
    assert_eq!(queued, 64);
    assert_eq!(uplink.with_outbox(|ob| ob.pending_len()), 64);
    assert!(uplink.with_outbox(|ob| ob.is_full()));
    // below the cap duplicates are queued too (each is an observation); at the cap they are redundant
    assert_eq!((redundant, full), (468, 468));
    let snap = metrics.snapshot("t");
    assert_eq!(snap.observations, 64);
    assert_eq!(snap.observations_dropped_redundant, redundant);
    assert_eq!(snap.observations_refused_full, full);
    // the server comes back: the queued 64 arrive, room is free again
    let listener = tokio::net::TcpListener::bind(("127.0.0.1", port))
        .await
        .unwrap();
    let (_url, server) = fake_server_on(listener, Faults::default(), 1).await;
    assert!(
        wait_until(Duration::from_secs(30), || uplink
            .with_outbox(|ob| ob.pending_len() == 0))
        .await
    );
    assert_eq!(server.lock().unwrap().observations.len(), 64);
    assert!(matches!(uplink.push(&[77, 78]), PushOutcome::Queued(_)));
    uplink.shutdown(Duration::from_secs(2)).await;
    assert_eq!(server.lock().unwrap().observations.len(), 65);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_gives_up_at_the_deadline_and_reports_what_is_left() {
    let url = "http://127.0.0.1:9"; // discard port: refused
    let uplink = Uplink::start(Outbox::new(1), config(url), Arc::new(AgentMetrics::new()));
    uplink.push(&[1, 2]);
    uplink.push(&[3]);
    // the deadline is the behaviour: a small one, and a bound that only
    // catches a shutdown that ignores it
    let t = Instant::now();
    let left = uplink.shutdown(Duration::from_millis(400)).await;
    assert_eq!(left, 2);
    assert!(t.elapsed() < HANG, "{:?}", t.elapsed());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_id_reused_on_the_same_database_is_reported() {
    let (url, server) = fake_server(Faults::default(), 1).await;
    // an earlier run of agent 4 left seqs 1 and 2 on this server
    {
        let mut s = server.lock().unwrap();
        s.seen.insert((4, 1));
        s.seen.insert((4, 2));
    }
    let metrics = Arc::new(AgentMetrics::new());
    let uplink = Uplink::start(Outbox::new(4), config(&url), metrics.clone());
    uplink.push(&[1]);
    uplink.push(&[2]);
    uplink.push(&[3]);
    assert!(
        wait_until(Duration::from_secs(10), || uplink
            .with_outbox(|ob| ob.pending_len() == 0))
        .await
    );
    assert_eq!(metrics.snapshot("t").seq_collisions, 2);
    uplink.shutdown(Duration::from_secs(1)).await;
}
