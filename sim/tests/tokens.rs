//! A sim with per-agent tokens, over a real socket: registering needs a
//! token and makes the caller the agent it names; acting, over HTTP and on
//! the act stream (text and binary messages), only for that agent; the
//! stream's upgrade is refused without a token. `lcx-sim serve --tokens`.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::*;
use lcx_common::tokens::Tokens;
use lcx_proto::sim_api::{ActRequest, ErrorBody, RegisterResponse, StreamError, WorldState};
use lcx_sim::server::ServerConfig;
use tokio::io::AsyncWriteExt;

/// Tokens for agents 0..4 and 7 (7 has no place in a world of 4).
fn tokens() -> Tokens {
    Tokens::generate([0, 1, 2, 3, 7]).unwrap()
}

fn with_tokens(tokens: &Tokens) -> ServerConfig {
    ServerConfig {
        tokens: Some(tokens.clone()),
        // nobody is stopped for silence while a test looks
        timeout: std::time::Duration::from_secs(10),
        ..config(short_limits())
    }
}

/// `POST path` with `authorization` (a whole header value): the status and
/// the JSON body.
async fn post(
    base: &str,
    path: &str,
    authorization: Option<&str>,
    body: &serde_json::Value,
) -> (u16, serde_json::Value) {
    let mut req = reqwest::Client::new()
        .post(format!("{base}{path}"))
        .json(body);
    if let Some(a) = authorization {
        req = req.header("authorization", a);
    }
    let r = req.send().await.unwrap();
    let status = r.status().as_u16();
    let www = r.headers().get("www-authenticate").cloned();
    let body: serde_json::Value = r.json().await.unwrap();
    if status == 401 {
        assert_eq!(www.unwrap(), "Bearer", "a 401 names the scheme");
    }
    (status, body)
}

/// A refusal's text, checking its status.
fn refused((status, body): (u16, serde_json::Value), want: u16) -> String {
    assert_eq!(status, want, "{body}");
    serde_json::from_value::<ErrorBody>(body).unwrap().error
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn registering_needs_a_token_and_makes_the_caller_its_agent() {
    let t = tokens();
    let sim = start(with_tokens(&t)).await;
    let base = sim.base.as_str();
    let empty = serde_json::json!({});
    let unknown = "Bearer 0123456789abcdef0123456789abcdef";
    for auth in [
        None,
        Some(unknown),
        Some("Basic cm9ib3Q6cm9ib3Q="),
        Some("Bearer"),
    ] {
        let e = refused(post(base, "/v1/register", auth, &empty).await, 401);
        assert!(e.contains("Authorization: Bearer"), "{e}");
    }
    let two = t.get(2).unwrap();
    let (status, body) = post(base, "/v1/register", Some(&format!("bearer {two}")), &empty).await;
    assert_eq!(status, 200, "{body}");
    let reg: RegisterResponse = serde_json::from_value(body).unwrap();
    assert_eq!(reg.agent, 2, "the token names the agent");
    assert_eq!(
        reg.start,
        lcx_sim::World::new(map(), Default::default()).start_pose(2)
    );
    let zero = format!("BEARER {}", t.get(0).unwrap());
    let (_, body) = post(base, "/v1/register", Some(&zero), &empty).await;
    assert_eq!(body["agent"], 0);
    let seven = format!("Bearer {}", t.get(7).unwrap());
    let e = refused(post(base, "/v1/register", Some(&seven), &empty).await, 403);
    assert!(e.contains("agent 7"), "{e}");
    // registering again takes the place back
    let (status, body) = post(base, "/v1/register", Some(&format!("Bearer {two}")), &empty).await;
    assert_eq!((status, body["agent"].as_u64()), (200, Some(2)));
    let w: WorldState = reqwest::get(format!("{base}/world"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let live: Vec<bool> = w.agents.iter().map(|a| a.live).collect();
    assert_eq!(
        live,
        [true, false, true],
        "agent 1's body waits at its start pose, unregistered"
    );
    sim.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_acts_only_for_itself_over_http_and_on_the_stream() {
    let t = tokens();
    let sim = start(with_tokens(&t)).await;
    let base = sim.base.as_str();
    let (own, other) = (t.get(1).unwrap(), t.get(2).unwrap());
    for token in [own, other] {
        let auth = format!("Bearer {token}");
        assert_eq!(
            post(base, "/v1/register", Some(&auth), &serde_json::json!({}))
                .await
                .0,
            200
        );
    }
    let act = serde_json::to_value(ActRequest::new(1, [1.0, 0.0, 0.0])).unwrap();
    refused(post(base, "/v1/act", None, &act).await, 401);
    let e = refused(
        post(base, "/v1/act", Some(&format!("Bearer {other}")), &act).await,
        403,
    );
    assert!(e.contains("agent 2's"), "{e}");
    assert_eq!(sim.sim.tick(), 0, "a refused act moves nothing");
    // the stream: no upgrade without a token
    let (mut anonymous, head) = ws_handshake(sim.addr, None).await;
    let (status, _) = status_and_body(&head);
    assert_eq!(status, 401, "{head}");
    let (answer, _) = read_to_close(&mut anonymous).await;
    serde_json::from_str::<ErrorBody>(&answer).unwrap();
    // agent 2's stream refuses acts for agent 1, as text or binary, and stays open
    let (mut ws, head) = ws_handshake(sim.addr, Some(other)).await;
    assert!(head.starts_with("HTTP/1.1 101"), "{head}");
    let act = serde_json::to_string(&ActRequest::new(1, [1.0, 0.0, 0.0])).unwrap();
    for opcode in [TEXT, BINARY] {
        ws.write_all(&frame(true, opcode, act.as_bytes()))
            .await
            .unwrap();
        let (_, answer) = next_message(&mut ws).await.expect("an answer");
        let e: StreamError = serde_json::from_slice(&answer).unwrap();
        assert_eq!(e.status, 403, "{}", e.error);
    }
    assert_eq!(sim.sim.tick(), 0);
    // each acts for itself: the tick goes on
    let mine = serde_json::to_string(&ActRequest::new(2, [1.0, 0.0, 0.0])).unwrap();
    ws.write_all(&frame(true, TEXT, mine.as_bytes()))
        .await
        .unwrap();
    let theirs = serde_json::to_value(ActRequest::new(1, [1.0, 0.0, 0.0])).unwrap();
    let (status, body) = post(base, "/v1/act", Some(&format!("Bearer {own}")), &theirs).await;
    assert_eq!((status, body["tick"].as_u64()), (200, Some(1)), "{body}");
    let (_, answer) = next_message(&mut ws).await.expect("an answer");
    let answer: serde_json::Value = serde_json::from_slice(&answer).unwrap();
    assert_eq!(answer["tick"], 1, "{answer}");
    sim.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_tokens_the_sim_is_open_and_ignores_a_token() {
    let sim = start(config(short_limits())).await;
    let any = Some("Bearer 0123456789abcdef0123456789abcdef");
    let (status, body) = post(&sim.base, "/v1/register", any, &serde_json::json!({})).await;
    assert_eq!((status, body["agent"].as_u64()), (200, Some(0)));
    let (status, _) = post(&sim.base, "/v1/register", None, &serde_json::json!({})).await;
    assert_eq!(status, 200);
    let act = serde_json::to_value(ActRequest::new(0, [0.0; 3])).unwrap();
    let acted = tokio::spawn({
        let base = sim.base.clone();
        async move { post(&base, "/v1/act", None, &act).await }
    });
    let act = serde_json::to_value(ActRequest::new(1, [0.0; 3])).unwrap();
    assert_eq!(post(&sim.base, "/v1/act", None, &act).await.0, 200);
    assert_eq!(acted.await.unwrap().0, 200);
    sim.stop().await;
}

/// `lcx-sim serve --tokens FILE` on port 0; its base URL.
fn serve_with_tokens(file: &std::path::Path) -> (std::process::Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_lcx-sim"))
        .args(["serve", "--listen", "127.0.0.1:0", "--tokens"])
        .arg(file)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line.trim().rsplit(' ').next().unwrap().to_string();
    assert!(url.starts_with("http://127.0.0.1:"), "{line}");
    (child, url)
}

#[test]
fn the_binary_takes_a_tokens_file_and_refuses_a_bad_one() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tokens");
    let t = tokens();
    t.write(&file).unwrap();
    let (mut child, url) = serve_with_tokens(&file);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (anonymous, named) = rt.block_on(async {
        let empty = serde_json::json!({});
        let auth = format!("Bearer {}", t.get(3).unwrap());
        (
            post(&url, "/v1/register", None, &empty).await,
            post(&url, "/v1/register", Some(&auth), &empty).await,
        )
    });
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(anonymous.0, 401, "{}", anonymous.1);
    assert_eq!(
        (named.0, named.1["agent"].as_u64()),
        (200, Some(3)),
        "{}",
        named.1
    );
    for (name, text) in [("missing", None), ("short", Some("0 short\n"))] {
        let bad = dir.path().join(name);
        if let Some(text) = text {
            std::fs::write(&bad, text).unwrap();
        }
        let out = Command::new(env!("CARGO_BIN_EXE_lcx-sim"))
            .args(["serve", "--listen", "127.0.0.1:0", "--tokens"])
            .arg(&bad)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{name}: served anyway");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(&bad.display().to_string()),
            "{name}: {stderr}"
        );
    }
}
