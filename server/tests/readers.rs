//! Readers that do not read, against the real binary: they are cut after
//! the write timeout and free what they held (a connection place, a live
//! stream, one of the two whole-complex places), and while they hold it the
//! places kept for the agents still take their writes, their pages of the
//! log and health checks.

mod common;

use std::time::{Duration, Instant};

use common::{Binary, exchange, split_answer, start_binary, token_of};
use lcx_proto::server_api::ComplexSnapshot;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};

/// How long a test waits for the server to free what a non-reader held.
const DEADLINE: Duration = Duration::from_secs(60);

/// Observations of 24 new landmarks each (2,324 simplices apiece): about
/// 11 MB of JSON, over what loopback's kernel buffers take for a client
/// that does not read (a send buffer grows to 4 MiB), so the server's
/// writes stall.
const VIEWS: u32 = 300;

/// A server with one agent's token, its tokens file, and its folder.
fn start(args: &[&str]) -> (Binary, String, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let tokens = dir.path().join("tokens");
    let tokens_arg = tokens.to_str().unwrap().to_owned();
    let mut all = vec!["--tokens", &tokens_arg, "--create-tokens", "1"];
    all.extend_from_slice(args);
    let server = start_binary(&dir.path().join("lcx.db"), &all).serving();
    (server, token_of(&tokens, 0), dir)
}

/// Posts observations `seqs` as agent 0 (24 new landmarks each).
async fn post(addr: &str, token: &str, seqs: std::ops::Range<u32>) -> (u16, String) {
    let observations: Vec<_> = seqs
        .map(|seq| {
            let landmarks: Vec<u32> = (seq * 24..seq * 24 + 24).collect();
            serde_json::json!({"seq": seq, "landmarks": landmarks})
        })
        .collect();
    let body = serde_json::json!({"agent": 0, "observations": observations}).to_string();
    let head = format!(
        "POST /v1/observations HTTP/1.1\r\ncontent-type: application/json\r\nauthorization: Bearer {token}"
    );
    exchange(addr, &head, body.as_bytes()).await
}

/// A client that sends `request_line` and never reads (a small receive
/// buffer, so the server's writes stall soon).
async fn non_reader(addr: &str, request_line: &str) -> TcpStream {
    let socket = TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let mut conn = socket.connect(addr.parse().unwrap()).await.unwrap();
    let head = format!("{request_line}\r\nhost: {addr}\r\n\r\n");
    conn.write_all(head.as_bytes()).await.unwrap();
    conn
}

/// Everything a connection gets until the server closes it; panics when it
/// is still open after 30 s of reading.
async fn read_until_closed(conn: &mut TcpStream) -> Vec<u8> {
    let mut out = Vec::new();
    let read = tokio::time::timeout(Duration::from_secs(30), async {
        let mut chunk = vec![0u8; 64 * 1024];
        loop {
            match conn.read(&mut chunk).await {
                Ok(0) | Err(_) => break,
                Ok(n) => out.extend_from_slice(&chunk[..n]),
            }
        }
    })
    .await;
    assert!(read.is_ok(), "the server kept the connection open");
    out
}

/// Retries `GET target` until it is answered 200 (at most [`DEADLINE`]);
/// returns the body.
async fn until_served(addr: &str, target: &str) -> String {
    let started = Instant::now();
    loop {
        let (status, body) = exchange(addr, &format!("GET {target} HTTP/1.1"), b"").await;
        if status == 200 {
            return body;
        }
        assert!(
            started.elapsed() < DEADLINE,
            "{target} still {status} after {DEADLINE:?}: {body}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Waits (at most [`DEADLINE`]) until the server has cut `n` connections
/// for taking nothing of what they were sent.
async fn until_cut(addr: &str, n: u64) {
    let started = Instant::now();
    loop {
        let metrics = until_served(addr, "/metrics").await;
        let cut = metrics
            .lines()
            .find_map(|l| l.strip_prefix("lcx_connections_write_timeouts_total "))
            .and_then(|v| v.trim().parse::<u64>().ok())
            .unwrap_or(0);
        if cut >= n {
            return;
        }
        assert!(
            started.elapsed() < DEADLINE,
            "{cut} of {n} non-readers cut after {DEADLINE:?}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Reads one answer of a kept-alive connection (head and `content-length` body).
async fn read_answer(conn: &mut TcpStream) -> (u16, String) {
    let mut got = Vec::new();
    let mut chunk = [0u8; 4096];
    loop {
        let n = tokio::time::timeout(Duration::from_secs(30), conn.read(&mut chunk))
            .await
            .expect("answered")
            .unwrap();
        assert!(n > 0, "closed before answering");
        got.extend_from_slice(&chunk[..n]);
        let text = String::from_utf8_lossy(&got).to_lowercase();
        if let Some((head, body)) = text.split_once("\r\n\r\n") {
            let length = head
                .lines()
                .find_map(|l| l.strip_prefix("content-length: "))
                .and_then(|v| v.trim().parse::<usize>().ok())
                .unwrap_or(0);
            if body.len() >= length {
                return split_answer(&got);
            }
        }
    }
}

#[tokio::test]
async fn places_kept_for_the_agents_take_their_writes_pages_and_health_checks_and_nothing_else() {
    let (server, token, _dir) = start(&[
        "--max-connections",
        "6",
        "--reserved-connections",
        "2",
        "--head-timeout-s",
        "120",
    ]);
    let addr = server.addr.clone();
    // four kept-alive readers hold every general place
    let mut held = Vec::new();
    for _ in 0..4 {
        let mut conn = TcpStream::connect(&addr).await.unwrap();
        let head = format!("GET /complex?since=0 HTTP/1.1\r\nhost: {addr}\r\n\r\n");
        conn.write_all(head.as_bytes()).await.unwrap();
        assert_eq!(read_answer(&mut conn).await.0, 200);
        held.push(conn);
    }
    for round in 0..3u32 {
        for target in [
            "/complex?since=0",
            "/observations",
            "/complex/curve",
            "/viewer",
        ] {
            let (status, body) = exchange(&addr, &format!("GET {target} HTTP/1.1"), b"").await;
            assert_eq!(status, 503, "{target}: {body}");
            assert!(body.contains(r#""code":"busy""#), "{target}: {body}");
        }
        for authorization in ["", "authorization: Bearer not-a-token-of-this-server\r\n"] {
            let head = format!(
                "POST /v1/observations HTTP/1.1\r\ncontent-type: application/json\r\n{authorization}"
            );
            let body = br#"{"agent":0,"observations":[{"seq":0,"landmarks":[1]}]}"#;
            let (status, answer) = exchange(&addr, &head, body).await;
            assert_eq!(status, 503, "{authorization:?}: {answer}");
        }
        let (status, ack) = post(&addr, &token, round..round + 1).await;
        assert_eq!(status, 200, "{ack}");
        // an agent's page of the log, with its token (the whole complex is
        // an inspection: not even with a token)
        let page = |target: &str| format!("GET {target} HTTP/1.1\r\nauthorization: Bearer {token}");
        let (status, body) = exchange(&addr, &page("/complex?since=0"), b"").await;
        assert_eq!(status, 200, "{body}");
        let (status, body) = exchange(&addr, &page("/complex"), b"").await;
        assert_eq!(status, 503, "{body}");
        for target in ["/healthz", "/metrics"] {
            let (status, body) = exchange(&addr, &format!("GET {target} HTTP/1.1"), b"").await;
            assert_eq!(status, 200, "{target}: {body}");
        }
    }
    drop(held);
    until_served(&addr, "/complex?since=0").await;
}

#[tokio::test]
async fn stream_clients_that_never_read_are_cut_and_free_their_connection_places() {
    let (server, token, _dir) = start(&[
        "--max-connections",
        "10",
        "--reserved-connections",
        "2",
        "--write-timeout-s",
        "1",
        "--no-homology",
    ]);
    let addr = server.addr.clone();
    assert_eq!(post(&addr, &token, 0..VIEWS).await.0, 200);
    for wave in 0..3u32 {
        let mut wave_clients = Vec::new();
        for _ in 0..8 {
            wave_clients.push(non_reader(&addr, "GET /complex/stream?since=0 HTTP/1.1").await);
        }
        // the agents' writes and health checks get in meanwhile
        let seq = VIEWS + wave;
        let (status, ack) = post(&addr, &token, seq..seq + 1).await;
        assert_eq!(status, 200, "wave {wave}: {ack}");
        assert_eq!(exchange(&addr, "GET /healthz HTTP/1.1", b"").await.0, 200);
        // the non-readers are cut, and a reader gets a general place again
        until_cut(&addr, 8 * u64::from(wave + 1)).await;
        until_served(&addr, "/complex?since=0&limit=1").await;
        // the count can run ahead of the clients cut (a stalled answer and
        // its stalled stream may both count one client); a client still
        // stalled is cut within two write timeouts, and only then is it
        // read (reading earlier would let its stream flow on)
        tokio::time::sleep(Duration::from_secs(3)).await;
        for client in &mut wave_clients {
            read_until_closed(client).await;
        }
    }
}

#[tokio::test]
async fn whole_complex_answers_nobody_reads_are_cut_and_free_their_build_places() {
    let (server, token, _dir) = start(&["--write-timeout-s", "1", "--no-homology"]);
    let addr = server.addr.clone();
    assert_eq!(post(&addr, &token, 0..VIEWS).await.0, 200);
    for wave in 0..3u64 {
        // both build places taken by clients that never read
        let mut wave_clients = Vec::new();
        for _ in 0..2 {
            wave_clients.push(non_reader(&addr, "GET /complex HTTP/1.1").await);
        }
        let body = until_served(&addr, "/complex").await;
        let whole: ComplexSnapshot = serde_json::from_str(&body).unwrap();
        assert_eq!(whole.observations, u64::from(VIEWS), "wave {wave}");
        until_cut(&addr, 2 * (wave + 1)).await;
        for client in &mut wave_clients {
            let got = read_until_closed(client).await;
            assert_eq!(split_answer(&got).0, 200, "wave {wave}");
            assert!(
                !got.ends_with(b"0\r\n\r\n"),
                "wave {wave}: a non-reader got its whole answer ({} bytes)",
                got.len()
            );
        }
    }
}
