//! `POST /v1/relay` through a real port-0 socket: a robot carries other
//! robots' observations to a server with tokens; only those whose tag is
//! their maker's are stored, a forged or altered one is refused, and what
//! the maker posted itself stays as it posted it.

mod common;

use lcx_common::seal::observation_tag;
use lcx_common::tokens::Tokens;
use lcx_proto::server_api::{ErrorBody, ObservationPage};
use lcx_proto::team::{RelayAck, TeamObservation};
use serde_json::json;

fn tagged(tokens: &Tokens, origin: u64, seq: u64, landmarks: &[u32]) -> TeamObservation {
    let token = tokens.get(origin).unwrap();
    TeamObservation {
        origin,
        seq,
        landmarks: landmarks.to_vec(),
        tick: Some(seq * 10),
        tag: Some(observation_tag(
            token,
            origin,
            seq,
            landmarks,
            Some(seq * 10),
        )),
    }
}

async fn relay(
    client: &reqwest::Client,
    addr: std::net::SocketAddr,
    token: &str,
    body: serde_json::Value,
) -> (u16, Vec<u8>) {
    let resp = client
        .post(format!("http://{addr}/v1/relay"))
        .bearer_auth(token)
        .json(&body)
        .send()
        .await
        .unwrap();
    (resp.status().as_u16(), resp.bytes().await.unwrap().to_vec())
}

#[tokio::test]
async fn only_observations_tagged_by_their_maker_are_stored() {
    let tokens = Tokens::generate([0, 1, 2]).unwrap();
    let server = common::start_with(lcx_server::Config {
        tokens: Some(tokens.clone()),
        ..Default::default()
    })
    .await;
    let addr = server.addr;
    let client = reqwest::Client::new();
    // robot 1 posted its seq 1 itself
    let own = client
        .post(format!("http://{addr}/v1/observations"))
        .bearer_auth(tokens.get(1).unwrap())
        .json(&json!({"agent": 1, "observations": [{"seq": 1, "landmarks": [7, 8]}]}))
        .send()
        .await
        .unwrap();
    assert_eq!(own.status(), 200);
    let good = tagged(&tokens, 1, 2, &[8, 9]);
    let mut altered = tagged(&tokens, 1, 3, &[1, 2]);
    altered.landmarks = vec![1, 2, 3];
    let mut untagged = tagged(&tokens, 2, 1, &[4]);
    untagged.tag = None;
    let mut forged = tagged(&tokens, 2, 2, &[5]);
    forged.tag = Some(observation_tag(
        tokens.get(0).unwrap(),
        2,
        2,
        &[5],
        Some(20),
    ));
    // a valid tag over other landmarks than the ones stored under (1, 1)
    let mut tokens_of_1_again = tagged(&tokens, 1, 1, &[70]);
    tokens_of_1_again.tick = Some(10);
    let batch = json!({
        "relayer": 0,
        "observations": [good, good, altered, untagged, forged, tokens_of_1_again],
    });
    let (status, body) = relay(&client, addr, tokens.get(0).unwrap(), batch.clone()).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    let ack: RelayAck = serde_json::from_slice(&body).unwrap();
    assert_eq!(
        (ack.accepted, ack.duplicates, ack.refused),
        (1, 1, 4),
        "{ack:?}"
    );
    // resending changes nothing
    let (_, body) = relay(&client, addr, tokens.get(0).unwrap(), batch).await;
    let again: RelayAck = serde_json::from_slice(&body).unwrap();
    assert_eq!((again.accepted, again.duplicates, again.refused), (0, 2, 4));
    let page: ObservationPage = client
        .get(format!("http://{addr}/observations?after=0"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let stored: Vec<_> = page
        .observations
        .iter()
        .map(|o| (o.agent, o.seq, o.landmarks.clone()))
        .collect();
    assert_eq!(stored, vec![(1, 1, vec![7, 8]), (1, 2, vec![8, 9])]);
    server.stop().await;
}

#[tokio::test]
async fn a_relay_needs_the_relayers_own_token_and_a_well_formed_batch() {
    let tokens = Tokens::generate([0, 1]).unwrap();
    let server = common::start_with(lcx_server::Config {
        tokens: Some(tokens.clone()),
        ..Default::default()
    })
    .await;
    let (addr, client) = (server.addr, reqwest::Client::new());
    let one = tagged(&tokens, 1, 1, &[3]);
    let as_other = json!({"relayer": 0, "observations": [one]});
    let (status, _) = relay(&client, addr, tokens.get(1).unwrap(), as_other).await;
    assert_eq!(status, 403, "a token relays only as its own robot");
    for (body, why) in [
        (json!({"relayer": 0, "observations": []}), "empty"),
        (
            json!({"relayer": 0, "observations": [one], "x": 1}),
            "unknown field",
        ),
        (
            json!({"relayer": 0, "observations": [{"origin": 1, "seq": 1, "landmarks": (0..30).collect::<Vec<u32>>()}]}),
            "too many landmarks",
        ),
    ] {
        let (status, body) = relay(&client, addr, tokens.get(0).unwrap(), body).await;
        assert!(status == 422 || status == 400, "{why}: {status}");
        let error: ErrorBody = serde_json::from_slice(&body).unwrap();
        assert!(!error.error.is_empty(), "{why}");
    }
    server.stop().await;
}
