//! `GET /observations` through a real port-0 socket: the stored observations
//! page by page, in storage order, each once.

mod common;

use lcx_proto::server_api::{
    DEFAULT_OBSERVATION_PAGE, ErrorBody, MAX_OBSERVATION_PAGE, ObservationAck, ObservationPage,
    StoredObservation,
};
use serde_json::json;

/// Posts one batch and checks it was answered 200.
async fn post(client: &reqwest::Client, addr: std::net::SocketAddr, body: serde_json::Value) {
    let resp = client
        .post(format!("http://{addr}/v1/observations"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200, "{body}");
    resp.json::<ObservationAck>().await.unwrap();
}

/// `GET /observations?{query}`: the status and the raw body.
async fn get(client: &reqwest::Client, addr: std::net::SocketAddr, query: &str) -> (u16, Vec<u8>) {
    let resp = client
        .get(format!("http://{addr}/observations?{query}"))
        .send()
        .await
        .unwrap();
    (resp.status().as_u16(), resp.bytes().await.unwrap().to_vec())
}

async fn page(
    client: &reqwest::Client,
    addr: std::net::SocketAddr,
    query: &str,
) -> ObservationPage {
    let (status, body) = get(client, addr, query).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    serde_json::from_slice(&body).unwrap()
}

fn stored(agent: u64, seq: u64, landmarks: &[u32], tick: Option<u64>) -> StoredObservation {
    StoredObservation {
        agent,
        seq,
        landmarks: landmarks.to_vec(),
        tick,
    }
}

#[tokio::test]
async fn small_pages_give_every_stored_observation_once_in_storage_order() {
    let server = common::start().await;
    let addr = server.addr;
    let client = reqwest::Client::new();
    // Two agents, interleaved; landmarks unsorted and repeated, as sent.
    post(
        &client,
        addr,
        json!({"agent": 1, "observations": [
            {"seq": 0, "landmarks": [7, 3, 5], "tick": 10},
            {"seq": 1, "landmarks": []},
        ]}),
    )
    .await;
    post(
        &client,
        addr,
        json!({"agent": 2, "observations": [
            {"seq": 0, "landmarks": [3, 9, 9], "tick": 4},
        ]}),
    )
    .await;
    // A resend of agent 1's seq 1 with a new one: stored once.
    post(
        &client,
        addr,
        json!({"agent": 1, "observations": [
            {"seq": 1, "landmarks": []},
            {"seq": 2, "landmarks": [5, 11]},
        ]}),
    )
    .await;
    post(
        &client,
        addr,
        json!({"agent": 2, "observations": [
            {"seq": 1, "landmarks": [11, 12, 13, 14], "tick": 9},
            {"seq": 2, "landmarks": [1]},
            {"seq": 3, "landmarks": [2, 1]},
        ]}),
    )
    .await;
    let want = vec![
        stored(1, 0, &[3, 5, 7], Some(10)),
        stored(1, 1, &[], None),
        stored(2, 0, &[3, 9], Some(4)),
        stored(1, 2, &[5, 11], None),
        stored(2, 1, &[11, 12, 13, 14], Some(9)),
        stored(2, 2, &[1], None),
        stored(2, 3, &[1, 2], None),
    ];
    for limit in [1, 2, 3, 7, 8] {
        let mut got = Vec::new();
        let mut after = 0;
        let mut pages = 0;
        loop {
            let p = page(&client, addr, &format!("after={after}&limit={limit}")).await;
            pages += 1;
            assert!(p.observations.len() <= limit, "limit {limit}: {p:?}");
            assert!(
                p.next > after || p.observations.is_empty(),
                "the cursor moves on: {p:?}"
            );
            after = p.next;
            got.extend(p.observations);
            if !p.more {
                break;
            }
            assert!(pages <= want.len(), "limit {limit}: paging does not end");
        }
        assert_eq!(got, want, "limit {limit}");
        assert_eq!(pages, want.len().div_ceil(limit), "limit {limit}");
        // Past the end: an empty last page that keeps the cursor.
        let end = page(&client, addr, &format!("after={after}&limit={limit}")).await;
        assert_eq!(
            end,
            ObservationPage {
                observations: vec![],
                next: after,
                more: false
            }
        );
    }
    // No parameters: the first page of the default size, here everything.
    let all = page(&client, addr, "").await;
    assert_eq!((all.observations, all.more), (want.clone(), false));
    assert!(want.len() < DEFAULT_OBSERVATION_PAGE);
    let far = page(&client, addr, &format!("after={}", i64::MAX)).await;
    assert!(far.observations.is_empty() && !far.more, "{far:?}");
    // The JSON leaves out an absent tick.
    let (_, raw) = get(&client, addr, "limit=2").await;
    let raw: serde_json::Value = serde_json::from_slice(&raw).unwrap();
    assert_eq!(
        raw["observations"],
        json!([{"agent": 1, "seq": 0, "landmarks": [3, 5, 7], "tick": 10},
               {"agent": 1, "seq": 1, "landmarks": []}])
    );
    assert_eq!(raw["more"], true);
    server.stop().await;
}

#[tokio::test]
async fn bad_paging_parameters_are_400s_with_a_json_error() {
    let server = common::start().await;
    let addr = server.addr;
    let client = reqwest::Client::new();
    post(
        &client,
        addr,
        json!({"agent": 0, "observations": [{"seq": 0, "landmarks": [1, 2]}]}),
    )
    .await;
    let max = MAX_OBSERVATION_PAGE;
    for (query, needle) in [
        ("limit=0", format!("limit must be in 1..={max}, got 0")),
        (
            &format!("limit={}", max + 1) as &str,
            format!("got {}", max + 1),
        ),
        ("limit=-3", "limit".into()),
        ("limit=ten", "limit".into()),
        ("limit=", "limit".into()),
        ("limit=99999999999999999999999", "limit".into()),
        ("after=-1", "after".into()),
        ("after=x", "after".into()),
        (
            "after=9223372036854775808",
            format!("after must be in 0..={}", i64::MAX),
        ),
        ("since=0", "since".into()),
        ("limit=1&limit=2", "limit".into()),
    ] {
        let (status, body) = get(&client, addr, query).await;
        assert_eq!(status, 400, "{query}: {}", String::from_utf8_lossy(&body));
        let error: ErrorBody = serde_json::from_slice(&body)
            .unwrap_or_else(|e| panic!("{query}: no JSON error body ({e})"));
        assert!(
            error.error.contains(&needle),
            "{query}: {:?} should mention {needle:?}",
            error.error
        );
    }
    // The bounds themselves are accepted.
    for query in ["limit=1", &format!("limit={max}"), "after=0"] {
        let (status, body) = get(&client, addr, query).await;
        assert_eq!(status, 200, "{query}: {}", String::from_utf8_lossy(&body));
    }
    // Only GET (and HEAD).
    let resp = client
        .post(format!("http://{addr}/observations"))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 405);
    server.stop().await;
}
