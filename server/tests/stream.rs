//! The live stream (`GET /complex/stream`, server-sent events) and the viewer
//! page, over a real socket: pages that add up to the log, resumption by
//! `Last-Event-ID`, refusals, and a shutdown that does not wait for viewers.

mod common;

use std::time::Duration;

use common::start;

use lcx_proto::server_api::StreamEvent;
use serde_json::json;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

async fn observe(addr: std::net::SocketAddr, seq: u64, landmarks: Vec<u32>) {
    let body = json!({"agent": 3, "observations": [{"seq": seq, "landmarks": landmarks}]});
    let resp = reqwest::Client::new()
        .post(format!("http://{addr}/v1/observations"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
}

/// A stream read over HTTP/1.0 (the body ends with the connection, no
/// chunking): its status line and a reader of SSE events.
struct Sse {
    stream: TcpStream,
    buffer: String,
    status: String,
}

impl Sse {
    async fn open(addr: std::net::SocketAddr, target: &str, last_event_id: Option<u64>) -> Sse {
        let mut stream = TcpStream::connect(addr).await.unwrap();
        let resume = last_event_id
            .map(|v| format!("Last-Event-ID: {v}\r\n"))
            .unwrap_or_default();
        stream
            .write_all(
                format!("GET {target} HTTP/1.0\r\nAccept: text/event-stream\r\n{resume}\r\n")
                    .as_bytes(),
            )
            .await
            .unwrap();
        let mut sse = Sse {
            stream,
            buffer: String::new(),
            status: String::new(),
        };
        while !sse.buffer.contains("\r\n\r\n") {
            assert!(sse.fill().await, "the connection closed before the headers");
        }
        let end = sse.buffer.find("\r\n\r\n").unwrap();
        sse.status = sse.buffer.lines().next().unwrap_or_default().to_owned();
        sse.buffer.drain(..end + 4);
        sse
    }

    async fn fill(&mut self) -> bool {
        let mut chunk = [0u8; 65536];
        let n = tokio::time::timeout(Duration::from_secs(10), self.stream.read(&mut chunk))
            .await
            .expect("no bytes within 10 s")
            .unwrap();
        self.buffer.push_str(&String::from_utf8_lossy(&chunk[..n]));
        n > 0
    }

    /// The next `delta` event: its id and body.
    async fn next(&mut self) -> (u64, StreamEvent) {
        loop {
            if let Some(end) = self.buffer.find("\n\n") {
                let block: String = self.buffer.drain(..end + 2).collect();
                let (mut id, mut data, mut kind) = (None, String::new(), "");
                for line in block.lines() {
                    if let Some(v) = line.strip_prefix("id:") {
                        id = v.trim().parse().ok();
                    } else if let Some(v) = line.strip_prefix("data:") {
                        data.push_str(v.trim_start());
                    } else if line.starts_with("event:") {
                        kind = if line.contains("delta") {
                            "delta"
                        } else {
                            "other"
                        };
                    }
                }
                if kind == "delta" {
                    return (
                        id.expect("every event has an id"),
                        serde_json::from_str(&data).unwrap(),
                    );
                }
                continue; // a keep-alive comment
            }
            assert!(self.fill().await, "the stream ended");
        }
    }
}

#[tokio::test]
async fn a_stream_pages_the_log_then_follows_commits_and_resumes_by_last_event_id() {
    let server = start().await;
    // Five views of 24 landmarks, each sharing 4 with the next (one piece,
    // no hole): 2,324 + 4 x 2,310 simplices, several pages.
    for k in 0..5u32 {
        observe(server.addr, u64::from(k), (k * 20..k * 20 + 24).collect()).await;
    }
    observe(server.addr, 5, vec![1000, 1001]).await;
    let version = 2324 + 4 * 2310 + 3;
    let mut sse = Sse::open(server.addr, "/complex/stream?since=0", None).await;
    assert!(sse.status.contains("200"), "{}", sse.status);
    let mut at = 0;
    let mut pages = 0;
    while at < version {
        let (id, event) = sse.next().await;
        assert_eq!(event.update.from, at, "pages follow one another");
        assert_eq!(id, event.update.to);
        assert!(event.update.simplices.len() as u64 <= lcx_server::stream::PAGE_SIMPLICES);
        assert_eq!(event.version, version);
        assert_eq!(event.observations, 6);
        assert_eq!(event.agents.get(&3), Some(&6));
        at = id;
        pages += 1;
    }
    assert!(
        pages >= 5,
        "11,567 simplices in pages of 2,048 take 6 events, got {pages}"
    );
    // A commit arrives as its own event.
    observe(server.addr, 6, vec![1000, 1002]).await;
    let (id, event) = sse.next().await;
    assert_eq!((event.update.from, id), (version, version + 2));
    assert_eq!(event.betti, Some([2, 0]));
    // A browser that reconnects sends the last id it saw and gets only the rest.
    let mut again = Sse::open(server.addr, "/complex/stream?since=0", Some(version)).await;
    let (id, event) = again.next().await;
    assert_eq!((event.update.from, id), (version, version + 2));
    // The server stops even with viewers connected.
    server.stop.send(()).unwrap();
    tokio::time::timeout(Duration::from_secs(10), server.task)
        .await
        .expect("shutdown waited for the open streams")
        .unwrap()
        .unwrap();
}

#[tokio::test]
async fn a_client_ahead_of_the_server_is_refused_and_the_viewer_is_served() {
    let server = start().await;
    let client = reqwest::Client::new();
    let resp = client
        .get(format!("http://{}/complex/stream?since=99", server.addr))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 409);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert!(body["error"].as_str().unwrap().contains("resync"), "{body}");
    let resp = client
        .get(format!("http://{}/viewer", server.addr))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    assert!(
        resp.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    let page = resp.text().await.unwrap();
    assert!(page.contains("/complex/stream") && page.contains("never see positions"));
    server.stop.send(()).unwrap();
    server.task.await.unwrap().unwrap();
}
