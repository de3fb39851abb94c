//! What a client is told, over a real socket through the server's own
//! accept loop: oversized and unparsable request heads get the JSON
//! 400/414/431 every refusal has (and are counted), the `Bearer` scheme in
//! any case, a batch naming one seq twice, and `limit` refused alike on
//! every route that takes it.

mod common;

use common::{exchange, start_with};
use lcx_proto::server_api::ErrorBody;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Sends `raw` as it is and reads the answer until the server closes (at
/// most 30 s); returns the status, the `content-type` and the body.
async fn raw_exchange(addr: std::net::SocketAddr, raw: &[u8]) -> (u16, String, String) {
    let mut conn = TcpStream::connect(addr).await.unwrap();
    // the server may answer and close before it has read all of a huge head
    let _ = conn.write_all(raw).await;
    let mut answer = Vec::new();
    let read = tokio::time::timeout(std::time::Duration::from_secs(30), async {
        let mut chunk = [0u8; 4096];
        while let Ok(n) = conn.read(&mut chunk).await {
            if n == 0 {
                break;
            }
            answer.extend_from_slice(&chunk[..n]);
        }
    })
    .await;
    assert!(read.is_ok(), "no answer within 30 s");
    let text = String::from_utf8_lossy(&answer).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let content_type = head
        .lines()
        .find_map(|l| {
            l.to_ascii_lowercase()
                .strip_prefix("content-type: ")
                .map(str::to_owned)
        })
        .unwrap_or_default();
    let (status, _) = common::split_answer(&answer);
    (status, content_type, body.to_owned())
}

/// The count of `lcx_http_requests_total` for `method`, route `unmatched`, `status`.
fn unmatched(metrics: &str, method: &str, status: u16) -> u64 {
    let series = format!(
        r#"lcx_http_requests_total{{method="{method}",route="unmatched",status="{status}"}} "#
    );
    metrics
        .lines()
        .find_map(|l| l.strip_prefix(&series))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0)
}

#[tokio::test]
async fn oversized_and_unparsable_heads_get_json_refusals_and_are_counted() {
    let server = start_with(lcx_server::Config::default()).await;
    let header = |bytes: usize| format!("x-pad: {}\r\n", "a".repeat(bytes));
    let many: String = (0..150).map(|i| format!("x-h{i}: 1\r\n")).collect();
    // (what, raw request, status); each head asks for the connection's
    // close, so that every answer ends with its connection
    let cases: Vec<(&str, String, u16)> = vec![
        (
            "a 9 KB target",
            format!(
                "GET /complex?x={} HTTP/1.1\r\nconnection: close\r\n\r\n",
                "a".repeat(9 * 1024)
            ),
            414,
        ),
        (
            "a 20 KB target",
            format!(
                "GET /complex?x={} HTTP/1.1\r\nconnection: close\r\n\r\n",
                "a".repeat(20 * 1024)
            ),
            414,
        ),
        (
            "a 17 KB header",
            format!(
                "GET /healthz HTTP/1.1\r\nconnection: close\r\n{}\r\n",
                header(17 * 1024)
            ),
            431,
        ),
        (
            "a 40 KB header",
            format!(
                "GET /healthz HTTP/1.1\r\nconnection: close\r\n{}\r\n",
                header(40 * 1024)
            ),
            431,
        ),
        (
            "a 1 MB target",
            format!(
                "GET /{} HTTP/1.1\r\nconnection: close\r\n\r\n",
                "a".repeat(1 << 20)
            ),
            431,
        ),
        (
            "150 headers",
            format!("GET /healthz HTTP/1.1\r\nconnection: close\r\n{many}\r\n"),
            431,
        ),
        (
            "a malformed request line",
            "GET /healthz HTTP/1.1 extra\r\n\r\n".to_owned(),
            400,
        ),
        (
            "a header without a colon",
            "GET /healthz HTTP/1.1\r\nno colon here\r\n\r\n".to_owned(),
            400,
        ),
        (
            "a control byte in a header name",
            "GET /healthz HTTP/1.1\r\nx\x01y: 1\r\n\r\n".to_owned(),
            400,
        ),
    ];
    let mut expected = std::collections::HashMap::<u16, u64>::new();
    for (what, raw, status) in &cases {
        let (got, content_type, body) = raw_exchange(server.addr, raw.as_bytes()).await;
        assert_eq!(got, *status, "{what}: {body}");
        assert_eq!(content_type, "application/json", "{what}: {body:?}");
        let error: ErrorBody =
            serde_json::from_str(&body).unwrap_or_else(|e| panic!("{what}: {e}: {body:?}"));
        assert!(!error.error.is_empty(), "{what}");
        *expected.entry(*status).or_default() += 1;
    }
    let (_, metrics) = exchange(&server.addr.to_string(), "GET /metrics HTTP/1.1", b"").await;
    // counted under route="unmatched": by their method when the router
    // refused them, as "unparsed" when hyper did (where the line between
    // the two falls depends on hyper's read buffer)
    for (status, n) in expected {
        let counted = unmatched(&metrics, "GET", status) + unmatched(&metrics, "unparsed", status);
        assert_eq!(counted, n, "{status} in\n{metrics}");
    }
    // the connection places are all free again: a plain request is served
    let (status, _) = exchange(&server.addr.to_string(), "GET /healthz HTTP/1.1", b"").await;
    assert_eq!(status, 200);
    server.stop().await;
}

/// A tokens file with agent 0's token, and the token.
fn tokens(dir: &std::path::Path) -> (lcx_common::tokens::Tokens, String) {
    let path = dir.join("tokens");
    lcx_common::tokens::Tokens::generate(0..1)
        .unwrap()
        .write(&path)
        .unwrap();
    (
        lcx_common::tokens::Tokens::load(&path).unwrap(),
        common::token_of(&path, 0),
    )
}

/// Posts `body` as agent 0 with `authorization` (a whole header value).
async fn post(addr: &str, authorization: Option<&str>, body: &str) -> (u16, String) {
    let auth = authorization.map_or(String::new(), |a| format!("\r\nauthorization: {a}"));
    let head = format!("POST /v1/observations HTTP/1.1\r\ncontent-type: application/json{auth}");
    exchange(addr, &head, body.as_bytes()).await
}

#[tokio::test]
async fn the_bearer_scheme_is_case_insensitive() {
    let dir = tempfile::tempdir().unwrap();
    let (tokens, token) = tokens(dir.path());
    let server = start_with(lcx_server::Config {
        tokens: Some(tokens),
        ..Default::default()
    })
    .await;
    let addr = server.addr.to_string();
    let accepted = [
        format!("Bearer {token}"),
        format!("bearer {token}"),
        format!("BEARER {token}"),
        format!("bEaReR {token}"),
        format!("Bearer   {token}"),
    ];
    for (seq, authorization) in accepted.iter().enumerate() {
        let body = format!(r#"{{"agent":0,"observations":[{{"seq":{seq},"landmarks":[{seq}]}}]}}"#);
        let (status, answer) = post(&addr, Some(authorization), &body).await;
        assert_eq!(status, 200, "{authorization:?}: {answer}");
    }
    let refused = [
        format!("Basic {token}"),
        format!("Bearer{token}"),
        "Bearer".to_owned(),
        format!("Bearer {token} extra"),
        format!("Bearer {token}x"),
    ];
    let body = r#"{"agent":0,"observations":[{"seq":99,"landmarks":[1]}]}"#;
    for authorization in &refused {
        let (status, answer) = post(&addr, Some(authorization), body).await;
        assert_eq!(status, 401, "{authorization:?}: {answer}");
    }
    server.stop().await;
}

#[tokio::test]
async fn a_batch_naming_one_seq_twice_with_other_landmarks_is_malformed() {
    let server = start_with(lcx_server::Config::default()).await;
    let addr = server.addr.to_string();
    // seq 9 stored: a batch repeating seq 9 is malformed on its own terms too
    let stored = r#"{"agent":0,"observations":[{"seq":9,"landmarks":[1,2]}]}"#;
    assert_eq!(post(&addr, None, stored).await.0, 200);
    let cases = [("[1,2]", "[1,4]", 5), ("[]", "[7]", 6), ("[1,2]", "[3]", 9)];
    for (first, second, seq) in cases {
        let body = format!(
            r#"{{"agent":0,"observations":[{{"seq":{seq},"landmarks":{first}}},{{"seq":100,"landmarks":[8]}},{{"seq":{seq},"landmarks":{second}}}]}}"#
        );
        let (status, answer) = post(&addr, None, &body).await;
        assert_eq!(status, 422, "{body}: {answer}");
        assert!(
            answer.contains(&format!("observations 0 and 2 both name seq {seq}")),
            "{answer}"
        );
    }
    // nothing of them was stored; the same observation twice is a duplicate
    let (_, health) = exchange(&addr, "GET /healthz HTTP/1.1", b"").await;
    assert!(health.contains(r#""observations":1"#), "{health}");
    let twice =
        r#"{"agent":0,"observations":[{"seq":5,"landmarks":[1,2]},{"seq":5,"landmarks":[2,1,2]}]}"#;
    let (status, ack) = post(&addr, None, twice).await;
    assert_eq!(status, 200, "{ack}");
    assert!(ack.contains(r#""accepted":1,"duplicates":1"#), "{ack}");
    server.stop().await;
}

#[tokio::test]
async fn a_limit_out_of_range_is_a_400_on_every_route_that_takes_one() {
    let server = start_with(lcx_server::Config::default()).await;
    let addr = server.addr.to_string();
    for route in ["/complex?since=0&", "/observations?"] {
        for limit in [
            "0",
            "-1",
            "abc",
            "1.5",
            "",
            "99999999",
            "18446744073709551616",
        ] {
            let target = format!("{route}limit={limit}");
            let (status, body) = exchange(&addr, &format!("GET {target} HTTP/1.1"), b"").await;
            assert_eq!(status, 400, "{target}: {body}");
            assert!(body.contains("\"error\""), "{target}: {body}");
        }
    }
    for target in ["/complex?limit=5", "/complex/curve?format=xml"] {
        let (status, body) = exchange(&addr, &format!("GET {target} HTTP/1.1"), b"").await;
        assert_eq!(status, 400, "{target}: {body}");
    }
    server.stop().await;
}
