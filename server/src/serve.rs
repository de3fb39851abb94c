//! The accept loop: HTTP/1.1 connections with the limits a server on an
//! open network needs, which `axum::serve` does not set.
//!
//! - A connection limit ([`Limits::max_connections`]): past it a new
//!   connection gets a JSON 503 and is closed at once, so a flood of idle
//!   sockets cannot use up the process's file descriptors and lock every
//!   client out.
//! - A head timeout ([`Limits::head_timeout`]): a request head (line and
//!   headers) must arrive within it, counted from the moment the server
//!   waits for one, so it is also the idle timeout of a kept-alive
//!   connection. Slowloris clients and idle sockets are closed by it.
//! - The body timeout and the copy-as-it-arrives body reader live in
//!   [`crate::routes`] (`read_body`); hyper's read buffer is capped here
//!   ([`READ_BUFFER_BYTES`]).
//!
//! Graceful shutdown: the listener is closed first, then every connection
//! finishes its request in flight and closes.

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::body::Body;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use lcx_proto::server_api::{CODE_BUSY, ErrorBody};
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;
use tower::ServiceExt;

/// Per-connection limits.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Connections served at once; more are answered 503 and closed. Keep it
    /// below the process's file-descriptor limit (`ulimit -n`), which also
    /// has to cover the database and the log.
    pub max_connections: usize,
    /// How long a request head may take to arrive, and how long a
    /// kept-alive connection may sit idle.
    pub head_timeout: Duration,
    /// How long a request body may take to arrive, from its head.
    pub body_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_connections: 512,
            head_timeout: Duration::from_secs(10),
            body_timeout: Duration::from_secs(10),
        }
    }
}

/// Largest read buffer hyper keeps per connection (its minimum; the
/// default is ~400 KB). Request heads are far smaller (16 KiB of headers
/// at most, see [`crate::telemetry::MAX_HEADER_BYTES`]).
pub const READ_BUFFER_BYTES: usize = 8192;

/// Serves `router` on `listener` with `limits` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    router: Router,
    limits: Limits,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let permits = Arc::new(Semaphore::new(limits.max_connections));
    let graceful = GracefulShutdown::new();
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _peer)) => stream,
                Err(e) => {
                    // EMFILE and friends: wait a little instead of spinning.
                    tracing::warn!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let Ok(permit) = Arc::clone(&permits).try_acquire_owned() else {
            metrics::counter!("lcx_connections_refused_total").increment(1);
            tokio::spawn(refuse(stream));
            continue;
        };
        let _ = stream.set_nodelay(true);
        let service = router
            .clone()
            .map_request(|req: axum::http::Request<Incoming>| req.map(Body::new));
        let connection = hyper::server::conn::http1::Builder::new()
            .timer(TokioTimer::new())
            .header_read_timeout(limits.head_timeout)
            .max_buf_size(READ_BUFFER_BYTES)
            .serve_connection(TokioIo::new(stream), TowerToHyperService::new(service));
        let connection = graceful.watch(connection);
        tokio::spawn(async move {
            if let Err(e) = connection.await {
                tracing::debug!(error = %lcx_proto::error_text(&e), "connection ended with an error");
            }
            drop(permit);
        });
    }
    drop(listener);
    tracing::debug!(
        connections = graceful.count(),
        "waiting for open connections"
    );
    graceful.shutdown().await;
    Ok(())
}

/// Answers a connection past the limit with a 503 and closes it.
async fn refuse(mut stream: TcpStream) {
    let answer = async {
        // the project's one error body, as every other refusal has
        let body = serde_json::to_string(&ErrorBody {
            error: "too many open connections; retry later".into(),
            code: Some(CODE_BUSY.into()),
        })
        .map_err(std::io::Error::other)?;
        let answer = format!(
            "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\n\
             connection: close\r\nretry-after: 1\r\ncontent-length: {}\r\n\r\n{body}",
            body.len()
        );
        stream.write_all(answer.as_bytes()).await?;
        stream.shutdown().await
    };
    let _ = tokio::time::timeout(Duration::from_secs(1), answer).await;
}
