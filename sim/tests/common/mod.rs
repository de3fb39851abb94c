//! What the hostile-client tests share: a sim server on a loopback port-0
//! socket, raw HTTP and WebSocket pieces (so a test can send half a head,
//! half a frame, or never read), and waits bounded in count and time.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use lcx_sim::server::{Limits, ServerConfig, SimServer};
use lcx_sim::{MapFile, ObstacleSpec, ScenarioConfig, WorldConfig};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Longest any wait of these tests lasts: generous, as the machine is shared.
pub const DEADLINE: Duration = Duration::from_secs(20);

pub fn map() -> MapFile {
    MapFile::generate(&ScenarioConfig {
        seed: 9,
        obstacles: ObstacleSpec::Count(10),
        destroy: 0.2,
        ..Default::default()
    })
    .unwrap()
}

/// Timeouts short enough for a test, the rest the defaults.
pub fn short_limits() -> Limits {
    Limits {
        head_timeout: Duration::from_millis(400),
        body_timeout: Duration::from_millis(400),
        write_timeout: Duration::from_millis(400),
        ..Limits::default()
    }
}

/// A lockstep bounded world of 4 agents with `limits` (silence timeout 2 s).
pub fn config(limits: Limits) -> ServerConfig {
    ServerConfig {
        world: WorldConfig::bounded(),
        limits,
        ..Default::default()
    }
}

/// A sim server on a loopback port; stopped (and awaited) by [`Running::stop`].
pub struct Running {
    pub sim: SimServer,
    pub addr: SocketAddr,
    pub base: String,
    stop: tokio::sync::oneshot::Sender<()>,
    handle: tokio::task::JoinHandle<std::io::Result<()>>,
}

pub async fn start(cfg: ServerConfig) -> Running {
    let sim = SimServer::new(map(), cfg);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let handle = tokio::spawn(lcx_sim::server::run(listener, sim.clone(), async move {
        let _ = rx.await;
    }));
    Running {
        sim,
        addr,
        base: format!("http://{addr}"),
        stop,
        handle,
    }
}

impl Running {
    pub async fn stop(self) {
        let _ = self.stop.send(());
        tokio::time::timeout(DEADLINE, self.handle)
            .await
            .expect("the sim stops")
            .unwrap()
            .unwrap();
    }
}

/// A TCP connection with a small receive buffer, so that answers it does
/// not read fill it soon.
pub async fn connect_small(addr: SocketAddr) -> TcpStream {
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    socket.connect(addr).await.unwrap()
}

/// Reads until the server closes the connection (or [`DEADLINE`]): what
/// arrived, and whether it was closed (end of stream or a reset).
pub async fn read_to_close(stream: &mut TcpStream) -> (String, bool) {
    let mut got = Vec::new();
    let mut buf = [0u8; 8192];
    let until = Instant::now() + DEADLINE;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, stream.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return (String::from_utf8_lossy(&got).into(), true),
            Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
            Err(_) => return (String::from_utf8_lossy(&got).into(), false),
        }
    }
}

/// Whether the server closed `stream` within [`DEADLINE`], found without
/// reading what it sent: a write fails once the server's end is gone (the
/// bytes written are a blank line, which HTTP/1.1 allows between requests).
pub async fn closed_unread(stream: &TcpStream) -> bool {
    let until = Instant::now() + DEADLINE;
    while Instant::now() < until {
        match stream.try_write(b"\r\n") {
            Err(e) if e.kind() != std::io::ErrorKind::WouldBlock => return true,
            _ => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    }
    false
}

/// Writes `request` again and again without reading an answer, until the
/// server stops taking them (its answers fill the pipe), `max` requests,
/// or [`DEADLINE`]; returns how many went out.
pub async fn pipeline_unread(stream: &TcpStream, request: &[u8], max: usize) -> usize {
    let until = Instant::now() + DEADLINE;
    let mut blocked_since: Option<Instant> = None;
    let (mut sent, mut at) = (0, 0);
    while sent < max && Instant::now() < until {
        match stream.try_write(&request[at..]) {
            Ok(n) => {
                blocked_since = None;
                at += n;
                if at == request.len() {
                    (sent, at) = (sent + 1, 0);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                let since = *blocked_since.get_or_insert_with(Instant::now);
                if since.elapsed() > Duration::from_millis(300) {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            Err(_) => break,
        }
    }
    sent
}

/// An HTTP/1.1 request with a JSON body (`token`: its bearer token).
pub fn http_request(method: &str, path: &str, body: &str, token: Option<&str>) -> Vec<u8> {
    let auth = token.map_or(String::new(), |t| format!("authorization: Bearer {t}\r\n"));
    format!(
        "{method} {path} HTTP/1.1\r\nhost: sim\r\ncontent-type: application/json\r\n\
         {auth}content-length: {}\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

/// The status of the first answer in `answer`, and its body.
pub fn status_and_body(answer: &str) -> (u16, &str) {
    let status = answer
        .get(9..12)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("not an HTTP answer: {answer:?}"));
    let body = answer.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    (status, body)
}

/// Opens `GET /v1/stream` by hand (`token`: its bearer token) and reads
/// the server's answer head: the raw socket, ready for frames, and the head.
pub async fn ws_handshake(addr: SocketAddr, token: Option<&str>) -> (TcpStream, String) {
    let mut stream = connect_small(addr).await;
    let auth = token.map_or(String::new(), |t| format!("authorization: Bearer {t}\r\n"));
    let head = format!(
        "GET /v1/stream HTTP/1.1\r\nhost: sim\r\nupgrade: websocket\r\nconnection: upgrade\r\n\
         sec-websocket-key: dGhlIHNhbXBsZSBub25jZQ==\r\nsec-websocket-version: 13\r\n{auth}\r\n"
    );
    stream.write_all(head.as_bytes()).await.unwrap();
    let mut answer = Vec::new();
    let mut byte = [0u8; 1];
    while !answer.ends_with(b"\r\n\r\n") && answer.len() < 16 * 1024 {
        let n = tokio::time::timeout(DEADLINE, stream.read(&mut byte))
            .await
            .expect("an answer to the upgrade")
            .unwrap();
        if n == 0 {
            break;
        }
        answer.push(byte[0]);
    }
    (stream, String::from_utf8_lossy(&answer).into())
}

/// WebSocket opcodes a client sends.
pub const TEXT: u8 = 0x1;
pub const BINARY: u8 = 0x2;
pub const CONTINUATION: u8 = 0x0;

/// The head of a client frame (masked, mask key 0: the payload goes as it
/// is) announcing `len` payload bytes.
pub fn frame_head(fin: bool, opcode: u8, len: u64) -> Vec<u8> {
    let mut head = vec![(u8::from(fin) << 7) | opcode];
    match len {
        0..=125 => head.push(0x80 | len as u8),
        126..=0xffff => {
            head.push(0x80 | 126);
            head.extend_from_slice(&(len as u16).to_be_bytes());
        }
        _ => {
            head.push(0x80 | 127);
            head.extend_from_slice(&len.to_be_bytes());
        }
    }
    head.extend_from_slice(&[0, 0, 0, 0]);
    head
}

/// A whole client frame.
pub fn frame(fin: bool, opcode: u8, payload: &[u8]) -> Vec<u8> {
    let mut f = frame_head(fin, opcode, payload.len() as u64);
    f.extend_from_slice(payload);
    f
}

/// Reads one server frame (unmasked, unfragmented): its opcode and payload;
/// `None` when the connection ends first.
pub async fn read_frame(stream: &mut TcpStream) -> Option<(u8, Vec<u8>)> {
    let mut head = [0u8; 2];
    tokio::time::timeout(DEADLINE, stream.read_exact(&mut head))
        .await
        .expect("a frame or the end")
        .ok()?;
    let len = match head[1] & 0x7f {
        126 => u64::from(stream.read_u16().await.ok()?),
        127 => stream.read_u64().await.ok()?,
        n => u64::from(n),
    };
    let mut payload = vec![0u8; len as usize];
    stream.read_exact(&mut payload).await.ok()?;
    Some((head[0] & 0x0f, payload))
}

/// The next text or close frame (pings skipped); `None` at the end.
pub async fn next_message(stream: &mut TcpStream) -> Option<(u8, Vec<u8>)> {
    loop {
        match read_frame(stream).await? {
            (0x9 | 0xa, _) => continue,
            other => return Some(other),
        }
    }
}

/// Whether the stream ends (a close frame, end of stream or a reset)
/// before any text answer arrives, within [`DEADLINE`].
pub async fn ends_without_answer(stream: &mut TcpStream) -> bool {
    matches!(next_message(stream).await, None | Some((0x8, _)))
}

/// Reads one HTTP answer (head and a `content-length` body), leaving the
/// connection open.
pub async fn read_answer(stream: &mut TcpStream) -> String {
    let mut got = Vec::new();
    let mut byte = [0u8; 1];
    while !got.ends_with(b"\r\n\r\n") {
        let n = tokio::time::timeout(DEADLINE, stream.read(&mut byte))
            .await
            .expect("an answer")
            .unwrap();
        assert!(n > 0, "closed before the answer's head ended");
        got.push(byte[0]);
    }
    let head = String::from_utf8_lossy(&got).to_ascii_lowercase();
    let len: usize = head
        .lines()
        .find_map(|l| l.strip_prefix("content-length: "))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0);
    let mut body = vec![0u8; len];
    tokio::time::timeout(DEADLINE, stream.read_exact(&mut body))
        .await
        .expect("the answer's body")
        .unwrap();
    got.extend_from_slice(&body);
    String::from_utf8_lossy(&got).into()
}

/// Waits (at most [`DEADLINE`]) until `sim` has `n` connections open.
pub async fn wait_open_connections(sim: &SimServer, n: usize) {
    let until = Instant::now() + DEADLINE;
    while sim.open_connections() != n && Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(sim.open_connections(), n, "connections open");
}
