//! What slow, idle, oversized and too many clients get from the real sim
//! server over a loopback socket: every route's slow writer (head, body,
//! act message) and slow reader, every message path's size limit, and the
//! connection limit with the places kept for the agents.

mod common;

use std::time::{Duration, Instant};

use common::*;
use lcx_proto::sim_api::{ActRequest, ErrorBody, MAX_KNOWN_WORDS, RegisterResponse, WakeOn};
use lcx_sim::server::{Limits, MAX_ACT_BYTES, MAX_REGISTER_BYTES};
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

/// Every route's request line.
const ROUTES: [(&str, &str); 6] = [
    ("POST", "/v1/register"),
    ("POST", "/v1/act"),
    ("GET", "/v1/stream"),
    ("GET", "/world"),
    ("GET", "/healthz"),
    ("GET", "/no-such-route"),
];

/// Sends a request head a byte every 20 ms, never finishing it (at most
/// 500 bytes); true when the server closed the connection first.
async fn trickle_head(addr: std::net::SocketAddr, method: &str, path: &str) -> bool {
    let mut stream = TcpStream::connect(addr).await.unwrap();
    let head = format!("{method} {path} HTTP/1.1\r\nhost: sim\r\nx-pad: ");
    let mut bytes = head.into_bytes();
    bytes.resize(500, b'a');
    for byte in bytes {
        if stream.write_all(&[byte]).await.is_err() {
            return true;
        }
        let mut probe = [0u8; 64];
        match stream.try_read(&mut probe) {
            Ok(0) => return true,
            Err(e) if e.kind() != std::io::ErrorKind::WouldBlock => return true,
            _ => {}
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    false
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_route_cuts_off_a_request_head_that_trickles_in() {
    let sim = start(config(short_limits())).await;
    let trickles: Vec<_> = ROUTES
        .iter()
        .map(|&(m, p)| tokio::spawn(trickle_head(sim.addr, m, p)))
        .collect();
    for ((method, path), t) in ROUTES.iter().zip(trickles) {
        assert!(
            t.await.unwrap(),
            "{method} {path}: the head was never cut off"
        );
    }
    sim.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_and_kept_alive_connections_are_closed_after_the_head_timeout() {
    let sim = start(config(short_limits())).await;
    let mut idle = Vec::new();
    for _ in 0..20 {
        idle.push(TcpStream::connect(sim.addr).await.unwrap());
    }
    let mut kept = TcpStream::connect(sim.addr).await.unwrap();
    kept.write_all(b"GET /healthz HTTP/1.1\r\nhost: sim\r\n\r\n")
        .await
        .unwrap();
    let (answer, closed) = read_to_close(&mut kept).await;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    assert!(closed, "a kept-alive connection stayed open");
    for mut s in idle {
        assert!(
            read_to_close(&mut s).await.1,
            "an idle connection stayed open"
        );
    }
    let until = Instant::now() + DEADLINE;
    while sim.sim.open_connections() > 0 && Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(sim.sim.open_connections(), 0);
    sim.stop().await;
}

/// Announces a 3,000-byte body on `path` and sends a byte every 100 ms:
/// the answer and whether the connection was closed after it.
async fn slow_body(addr: std::net::SocketAddr, path: &str) -> (String, bool) {
    let mut stream = TcpStream::connect(addr).await.unwrap();
    let head = format!(
        "POST {path} HTTP/1.1\r\nhost: sim\r\ncontent-type: application/json\r\n\
         content-length: 3000\r\n\r\n{{"
    );
    stream.write_all(head.as_bytes()).await.unwrap();
    let (mut read, mut write) = stream.into_split();
    let dribble = tokio::spawn(async move {
        for _ in 0..200 {
            tokio::time::sleep(Duration::from_millis(100)).await;
            if write.write_all(b" ").await.is_err() {
                return;
            }
        }
    });
    let mut got = Vec::new();
    let closed = tokio::time::timeout(
        DEADLINE,
        tokio::io::AsyncReadExt::read_to_end(&mut read, &mut got),
    )
    .await
    .is_ok();
    dribble.abort();
    (String::from_utf8_lossy(&got).into(), closed)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_body_on_either_post_route_gets_a_json_408() {
    let sim = start(config(short_limits())).await;
    for path in ["/v1/register", "/v1/act"] {
        let (answer, closed) = slow_body(sim.addr, path).await;
        let (status, body) = status_and_body(&answer);
        assert_eq!(status, 408, "{path}: {answer}");
        let e: ErrorBody = serde_json::from_str(body).unwrap();
        assert!(e.error.contains("did not arrive"), "{}", e.error);
        assert!(closed, "{path}: the connection stayed open after the 408");
    }
    assert_eq!(sim.sim.world_state().agents.len(), 0, "nothing registered");
    sim.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bodies_over_a_route_limit_are_refused_announced_or_not() {
    let sim = start(config(short_limits())).await;
    // announced: refused from the head, before a byte of the body is sent
    for (path, max) in [
        ("/v1/register", MAX_REGISTER_BYTES),
        ("/v1/act", MAX_ACT_BYTES),
    ] {
        let mut stream = TcpStream::connect(sim.addr).await.unwrap();
        let head = format!(
            "POST {path} HTTP/1.1\r\nhost: sim\r\ncontent-type: application/json\r\n\
             content-length: {}\r\n\r\n",
            max + 1
        );
        stream.write_all(head.as_bytes()).await.unwrap();
        let (answer, closed) = read_to_close(&mut stream).await;
        let (status, body) = status_and_body(&answer);
        assert_eq!(status, 413, "{path}: {answer}");
        let e: ErrorBody = serde_json::from_str(body).unwrap();
        assert!(e.error.contains(&max.to_string()), "{}", e.error);
        assert!(closed);
    }
    // not announced (chunked): refused once the bytes read pass the limit
    for (path, max) in [
        ("/v1/register", MAX_REGISTER_BYTES),
        ("/v1/act", MAX_ACT_BYTES),
    ] {
        let mut stream = TcpStream::connect(sim.addr).await.unwrap();
        let len = max + max / 2;
        let mut request = format!(
            "POST {path} HTTP/1.1\r\nhost: sim\r\ncontent-type: application/json\r\n\
             transfer-encoding: chunked\r\n\r\n{len:x}\r\n"
        )
        .into_bytes();
        request.extend(std::iter::repeat_n(b' ', len));
        request.extend_from_slice(b"\r\n0\r\n\r\n");
        // the server may stop reading once it has refused
        let _ = stream.write_all(&request).await;
        let (answer, _) = read_to_close(&mut stream).await;
        assert_eq!(status_and_body(&answer).0, 413, "{path}: {answer}");
    }
    sim.stop().await;
}

/// The largest act the protocol allows: every known-landmark word, every
/// optional field, numbers at their longest.
fn largest_act(agent: u32) -> ActRequest {
    ActRequest {
        hold: 1,
        wake: WakeOn {
            landmark_enters_range: true,
            obstacle_within_m: Some(f32::MAX),
            radio_change: false,
        },
        known_landmarks: vec![u32::MAX; MAX_KNOWN_WORDS],
        in_turn: true,
        ..ActRequest::new(agent, [-0.123_456_79, -0.987_654_3, -1.0e-7])
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_largest_legitimate_act_passes_over_http_and_the_stream() {
    let sim = start(config(short_limits())).await;
    let c = reqwest::Client::new();
    let reg: RegisterResponse = c
        .post(format!("{}/v1/register", sim.base))
        .json(&serde_json::json!({}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let body = serde_json::to_string(&largest_act(reg.agent)).unwrap();
    assert!(
        body.len() > 700_000 && body.len() <= MAX_ACT_BYTES,
        "{}",
        body.len()
    );
    let r = c
        .post(format!("{}/v1/act", sim.base))
        .header("content-type", "application/json")
        .body(body.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    let (mut ws, head) = ws_handshake(sim.addr, None).await;
    assert!(head.starts_with("HTTP/1.1 101"), "{head}");
    ws.write_all(&frame(true, TEXT, body.as_bytes()))
        .await
        .unwrap();
    let (op, answer) = next_message(&mut ws).await.expect("an answer");
    assert_eq!(op, TEXT);
    let answer: serde_json::Value = serde_json::from_slice(&answer).unwrap();
    assert_eq!(answer["tick"], 2, "{answer}");
    sim.stop().await;
}

/// One way to send an act message past [`MAX_ACT_BYTES`].
async fn send_oversized(ws: &mut TcpStream, how: &str) {
    let over = MAX_ACT_BYTES + 1;
    let bytes = match how {
        "one text frame" => frame(true, TEXT, &vec![b' '; over]),
        "one binary frame" => frame(true, BINARY, &vec![b' '; over]),
        "an unfinished 16 MiB frame" => {
            let mut f = frame_head(true, TEXT, (16 << 20) - 1);
            f.extend_from_slice(&[b' '; 1024]);
            f
        }
        _ => {
            // three fragments of half the limit each
            let half = vec![b' '; MAX_ACT_BYTES / 2];
            let mut f = frame(false, TEXT, &half);
            f.extend(frame(false, CONTINUATION, &half));
            f.extend(frame(true, CONTINUATION, &half));
            f
        }
    };
    // the server may stop reading (and close) before all of it is out
    let _ = ws.write_all(&bytes).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_act_stream_ends_on_a_message_over_the_limit_in_any_form() {
    let sim = start(config(short_limits())).await;
    for how in [
        "one text frame",
        "one binary frame",
        "an unfinished 16 MiB frame",
        "three fragments",
    ] {
        let (mut ws, head) = ws_handshake(sim.addr, None).await;
        assert!(head.starts_with("HTTP/1.1 101"), "{head}");
        send_oversized(&mut ws, how).await;
        assert!(
            ends_without_answer(&mut ws).await,
            "{how}: the stream answered or stayed open"
        );
    }
    sim.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_act_stream_that_goes_quiet_or_trickles_a_message_is_closed() {
    let sim = start(config(short_limits())).await;
    let (mut quiet, head) = ws_handshake(sim.addr, None).await;
    assert!(head.starts_with("HTTP/1.1 101"), "{head}");
    let (mut slow, head) = ws_handshake(sim.addr, None).await;
    assert!(head.starts_with("HTTP/1.1 101"), "{head}");
    slow.write_all(&frame_head(true, TEXT, 200)).await.unwrap();
    let (mut read, mut write) = slow.into_split();
    let trickle = tokio::spawn(async move {
        for _ in 0..200 {
            if write.write_all(b" ").await.is_err() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
    assert!(
        ends_without_answer(&mut quiet).await,
        "a quiet stream stayed open"
    );
    let mut rest = Vec::new();
    let ended = tokio::time::timeout(
        DEADLINE,
        tokio::io::AsyncReadExt::read_to_end(&mut read, &mut rest),
    )
    .await;
    assert!(ended.is_ok(), "a trickling message kept its stream open");
    trickle.abort();
    sim.stop().await;
}

/// A connection that has sent `path`'s request again and again without
/// reading an answer, until the server stopped taking more. The acts are
/// for an agent that does not exist: their answers (404s) cost the server
/// no physics, so the pipe fills sooner.
async fn unread_answers(sim: &Running, path: &str) -> TcpStream {
    let act = serde_json::to_string(&ActRequest::new(9, [0.5, 0.0, 0.0])).unwrap();
    let (stream, request) = match path {
        "/v1/stream" => {
            let (ws, head) = ws_handshake(sim.addr, None).await;
            assert!(head.starts_with("HTTP/1.1 101"), "{head}");
            (ws, frame(true, TEXT, act.as_bytes()))
        }
        "/v1/act" => (
            connect_small(sim.addr).await,
            http_request("POST", path, &act, None),
        ),
        "/v1/register" => (
            connect_small(sim.addr).await,
            http_request("POST", path, "{}", None),
        ),
        _ => (
            connect_small(sim.addr).await,
            http_request("GET", path, "", None),
        ),
    };
    let sent = pipeline_unread(&stream, &request, 100_000).await;
    assert!(sent > 0, "{path}: nothing sent");
    stream
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_route_drops_a_client_that_reads_none_of_its_answers() {
    for (_, path) in ROUTES {
        // only the write timeout can close these connections within the test
        let sim = start(config(Limits {
            head_timeout: Duration::from_secs(120),
            ..short_limits()
        }))
        .await;
        let stream = unread_answers(&sim, path).await;
        assert!(
            closed_unread(&stream).await,
            "{path}: a client that reads nothing kept its connection"
        );
        sim.stop().await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn past_the_limit_readers_get_a_json_503_and_agents_still_get_in() {
    let limits = Limits {
        max_connections: 4,
        reserved_per_agent: 1,
        head_timeout: Duration::from_secs(120),
        ..short_limits()
    };
    let sim = start(lcx_sim::server::ServerConfig {
        max_agents: 2,
        ..config(limits)
    })
    .await;
    let mut idle = Vec::new();
    for _ in 0..4 {
        idle.push(TcpStream::connect(sim.addr).await.unwrap());
    }
    let busy = |answer: &str| {
        let (status, body) = status_and_body(answer);
        status == 503 && serde_json::from_str::<ErrorBody>(body).is_ok()
    };
    // a reader on a place kept for the agents: 503, and the place comes back
    let mut reader = TcpStream::connect(sim.addr).await.unwrap();
    reader
        .write_all(&http_request("GET", "/world", "", None))
        .await
        .unwrap();
    let (answer, closed) = read_to_close(&mut reader).await;
    assert!(busy(&answer) && closed, "{answer}");
    wait_open_connections(&sim.sim, 4).await;
    // an agent registers and acts on its stream, on the two kept places
    let mut http = TcpStream::connect(sim.addr).await.unwrap();
    http.write_all(&http_request("POST", "/v1/register", "{}", None))
        .await
        .unwrap();
    let reg = read_answer(&mut http).await;
    assert_eq!(status_and_body(&reg).0, 200, "{reg}");
    let (mut ws, head) = ws_handshake(sim.addr, None).await;
    assert!(head.starts_with("HTTP/1.1 101"), "{head}");
    let act = serde_json::to_string(&ActRequest::new(0, [1.0, 0.0, 0.0])).unwrap();
    ws.write_all(&frame(true, TEXT, act.as_bytes()))
        .await
        .unwrap();
    let (op, _) = next_message(&mut ws).await.expect("an act answer");
    assert_eq!(op, TEXT);
    // every place taken: the accept loop's own 503
    let mut late = TcpStream::connect(sim.addr).await.unwrap();
    let (answer, closed) = read_to_close(&mut late).await;
    assert!(busy(&answer) && closed, "{answer}");
    // the idle ones leave: readers get in again
    drop(idle);
    wait_open_connections(&sim.sim, 2).await;
    let c = reqwest::Client::new();
    let until = Instant::now() + DEADLINE;
    let mut status = 0;
    while status != 200 && Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(50)).await;
        status = c
            .get(format!("{}/healthz", sim.base))
            .send()
            .await
            .map_or(0, |r| r.status().as_u16());
    }
    assert_eq!(status, 200);
    drop(ws);
    sim.stop().await;
}
