//! What slow, idle and too many clients get, over a real socket
//! (docs/reliability.md, D1/D2): heads and bodies that do not arrive in time, idle kept-alive
//! connections, the connection limit, and oversized bodies.

use std::time::{Duration, Instant};

mod common;

use common::{Running, start_with};
use lcx_server::serve::Limits;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

const SHORT: Duration = Duration::from_millis(400);

async fn start(limits: Limits) -> Running {
    start_with(lcx_server::Config {
        limits,
        ..Default::default()
    })
    .await
}

fn short_limits() -> Limits {
    Limits {
        max_connections: 64,
        head_timeout: SHORT,
        body_timeout: SHORT,
        ..Limits::default()
    }
}

/// A deadline that only catches a hang: far past every timeout under test.
const HANG: Duration = Duration::from_secs(30);

/// Reads until the server closes the connection (or [`HANG`] passes);
/// returns what it sent and how long it took.
async fn read_to_close(stream: &mut TcpStream) -> (String, Duration) {
    let t0 = Instant::now();
    let mut out = Vec::new();
    let read = tokio::time::timeout(HANG, stream.read_to_end(&mut out)).await;
    assert!(
        read.is_ok(),
        "the server kept the connection open for {HANG:?}"
    );
    (String::from_utf8_lossy(&out).into_owned(), t0.elapsed())
}

#[tokio::test]
async fn a_connection_that_sends_nothing_is_closed_after_the_head_timeout() {
    let server = start(short_limits()).await;
    let mut idle = TcpStream::connect(server.addr).await.unwrap();
    let (_, waited) = read_to_close(&mut idle).await;
    assert!(waited >= SHORT - Duration::from_millis(50), "{waited:?}");
    server.stop().await;
}

#[tokio::test]
async fn a_kept_alive_connection_is_closed_when_idle() {
    let server = start(short_limits()).await;
    let mut conn = TcpStream::connect(server.addr).await.unwrap();
    conn.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let (answer, _) = read_to_close(&mut conn).await;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    server.stop().await;
}

#[tokio::test]
async fn a_request_head_sent_a_byte_at_a_time_is_cut_off() {
    let server = start(short_limits()).await;
    let mut slow = TcpStream::connect(server.addr).await.unwrap();
    let head = b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Padding: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa\r\n\r\n";
    // sent whole, the trickle would take several times the head timeout
    assert!(Duration::from_millis(30) * head.len() as u32 > SHORT * 4);
    let t0 = Instant::now();
    let mut cut_off = false;
    for byte in head {
        if slow.write_all(&[*byte]).await.is_err() {
            cut_off = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(30)).await;
        let mut probe = [0u8; 1];
        if let Ok(Ok(0)) =
            tokio::time::timeout(Duration::from_millis(1), slow.read(&mut probe)).await
        {
            cut_off = true;
            break;
        }
    }
    assert!(
        cut_off,
        "a head trickling in over {:?} was served",
        t0.elapsed()
    );
    server.stop().await;
}

#[tokio::test]
async fn a_slow_body_gets_a_json_408() {
    let server = start(short_limits()).await;
    let mut slow = TcpStream::connect(server.addr).await.unwrap();
    slow.write_all(
        b"POST /v1/observations HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 5000\r\n\r\n{",
    )
    .await
    .unwrap();
    let (answer, _) = read_to_close(&mut slow).await;
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(
        answer.contains(r#""error":"the request body did not arrive"#),
        "{answer}"
    );
    // nothing of it was stored, and the server still answers
    let health: serde_json::Value = reqwest::get(format!("http://{}/healthz", server.addr))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(health["observations"], 0);
    server.stop().await;
}

#[tokio::test]
async fn an_announced_oversized_body_is_refused_before_it_is_read() {
    let server = start(short_limits()).await;
    let mut big = TcpStream::connect(server.addr).await.unwrap();
    big.write_all(
        b"POST /v1/observations HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 900000000\r\n\r\n",
    )
    .await
    .unwrap();
    let (answer, _) = read_to_close(&mut big).await;
    assert!(answer.starts_with("HTTP/1.1 413"), "{answer}");
    assert!(answer.contains(r#""error":"#), "{answer}");
    server.stop().await;
}

#[tokio::test]
async fn past_the_connection_limit_a_client_gets_a_json_503_and_later_a_place() {
    let server = start(Limits {
        max_connections: 4,
        reserved_connections: 0,
        // the holders stay until the test closes them
        head_timeout: HANG,
        body_timeout: SHORT,
        ..Limits::default()
    })
    .await;
    let mut held = Vec::new();
    for _ in 0..4 {
        held.push(TcpStream::connect(server.addr).await.unwrap());
    }
    // once the accept loop has taken all four, a fifth client is refused
    let answer = until(&server, |a| !a.starts_with("HTTP/1.1 200")).await;
    assert!(answer.starts_with("HTTP/1.1 503"), "{answer}");
    assert!(answer.contains(r#""code":"busy""#), "{answer}");
    // the holders leave, and a client gets in again
    drop(held);
    let answer = until(&server, |a| a.starts_with("HTTP/1.1 200")).await;
    assert!(answer.contains(r#""status":"ok""#), "{answer}");
    server.stop().await;
}

/// Asks `GET /healthz` on a new connection until the whole answer passes
/// `done` (or [`HANG`] passes); returns that answer.
async fn until(server: &Running, done: impl Fn(&str) -> bool) -> String {
    let deadline = Instant::now() + HANG;
    loop {
        let mut conn = TcpStream::connect(server.addr).await.unwrap();
        // a refused client may be closed before its request is read
        let _ = conn
            .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            .await;
        let (answer, _) = read_to_close(&mut conn).await;
        if done(&answer) {
            return answer;
        }
        assert!(Instant::now() < deadline, "still {answer:?} after {HANG:?}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}
