//! The accept loop: HTTP/1.1 connections with the limits a server on an
//! open network needs, which `axum::serve` does not set.
//!
//! - A connection limit ([`Limits::max_connections`]): past it a new
//!   connection gets a JSON 503 and is closed at once, so a flood of idle
//!   sockets cannot use up the process's file descriptors and lock every
//!   client out.
//! - Places kept for the agents ([`Limits::reserved_connections`]): the
//!   last places are taken only when the others are, and a connection on
//!   one is served the agents' requests (writes with a token, their pages
//!   of the log) and health checks only; anything else gets a 503 `busy`
//!   and the connection is closed (the check is the router's, on the
//!   [`ReservedPlace`] mark). Readers, however many and however slow,
//!   cannot lock the agents out.
//! - A head timeout ([`Limits::head_timeout`]): a request head (line and
//!   headers) must arrive within it, counted from the moment the server
//!   waits for one, so it is also the idle timeout of a kept-alive
//!   connection. Slowloris clients and idle sockets are closed by it.
//! - A write timeout ([`Limits::write_timeout`], in
//!   [`crate::connection`]): a connection whose client takes nothing of
//!   its answer for that long is closed, with everything its answer held.
//! - The body timeout and the copy-as-it-arrives body reader live in
//!   [`crate::routes`] (`read_body`); hyper's read buffer is capped here
//!   ([`READ_BUFFER_BYTES`]), and its own answers to requests it cannot
//!   parse get JSON bodies ([`crate::connection`]).
//! - A handler can end its connection ([`Closer`], in every request's
//!   extensions): a live stream does when it drops a client that fell
//!   behind.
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
use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore};
use tower::ServiceExt;

use crate::connection::{Guarded, HeadLimits};

/// Per-connection limits.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Connections served at once; more are answered 503 and closed. Keep it
    /// below the process's file-descriptor limit (`ulimit -n`), which also
    /// has to cover the database and the log.
    pub max_connections: usize,
    /// Of `max_connections`, the places kept for the agents: writes with a
    /// token (`POST /v1/observations`, `POST /v1/lcca/plan`; any write on a
    /// server without tokens), `GET /complex?since=V` with a token, and
    /// `/healthz`, `/metrics`: taken only when every other place is. Less
    /// than `max_connections` (it is cut to leave one place for readers).
    pub reserved_connections: usize,
    /// How long a request head may take to arrive, and how long a
    /// kept-alive connection may sit idle.
    pub head_timeout: Duration,
    /// How long a request body may take to arrive, from its head.
    pub body_timeout: Duration,
    /// How long a client may take nothing of what it is sent: the
    /// connection is then closed (and a live stream's client dropped).
    pub write_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_connections: 512,
            reserved_connections: 64,
            head_timeout: Duration::from_secs(10),
            body_timeout: Duration::from_secs(10),
            write_timeout: Duration::from_secs(10),
        }
    }
}

/// Largest read buffer hyper keeps per connection (it starts at 8 KiB and
/// grows only for a head that needs it; hyper's default is ~400 KB). It
/// holds a head at the router's limits ([`crate::telemetry::MAX_URI_BYTES`],
/// [`crate::telemetry::MAX_HEADER_BYTES`]) with room to spare, so those
/// refusals are the router's (414 or 431, JSON, counted); a head over the
/// buffer is refused by hyper, a 431 that [`crate::connection`] gives its
/// JSON body.
pub const READ_BUFFER_BYTES: usize = 32 * 1024;

/// Most header lines in a request head (hyper's own default); more is a 431.
pub const MAX_HEADERS: usize = 100;

const _: () = assert!(
    READ_BUFFER_BYTES
        >= crate::telemetry::MAX_URI_BYTES
            + crate::telemetry::MAX_HEADER_BYTES
            + 4 * MAX_HEADERS
            + 4096
);

/// Marks a request that came on a place kept for the agents (see
/// [`Limits::reserved_connections`]).
#[derive(Clone, Copy, Debug)]
pub struct ReservedPlace;

/// Ends the connection a request came on (in every request's extensions).
#[derive(Clone, Debug, Default)]
pub struct Closer(Arc<Notify>);

impl Closer {
    /// Closes the connection now, whatever it is writing.
    pub fn close(&self) {
        self.0.notify_one();
    }
}

/// The connection places: the general ones, then the ones kept for the agents.
struct Places {
    general: Arc<Semaphore>,
    reserved: Arc<Semaphore>,
}

impl Places {
    fn new(limits: &Limits) -> Self {
        let total = limits.max_connections.max(1);
        let reserved = limits.reserved_connections.min(total - 1);
        Self {
            general: Arc::new(Semaphore::new(total - reserved)),
            reserved: Arc::new(Semaphore::new(reserved)),
        }
    }

    /// A place for a new connection, and whether it is a kept one.
    fn take(&self) -> Option<(OwnedSemaphorePermit, bool)> {
        if let Ok(p) = Arc::clone(&self.general).try_acquire_owned() {
            return Some((p, false));
        }
        Arc::clone(&self.reserved)
            .try_acquire_owned()
            .ok()
            .map(|p| (p, true))
    }
}

/// Serves `router` on `listener` with `limits` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    router: Router,
    limits: Limits,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let places = Places::new(&limits);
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
        let Some((place, reserved)) = places.take() else {
            metrics::counter!("lcx_connections_refused_total").increment(1);
            tokio::spawn(refuse(stream));
            continue;
        };
        spawn_connection(stream, &router, &limits, &graceful, (place, reserved));
    }
    drop(listener);
    tracing::debug!(
        connections = graceful.count(),
        "waiting for open connections"
    );
    graceful.shutdown().await;
    Ok(())
}

/// Serves one accepted connection on its own task, holding `place` until
/// it ends.
fn spawn_connection(
    stream: TcpStream,
    router: &Router,
    limits: &Limits,
    graceful: &GracefulShutdown,
    (place, reserved): (OwnedSemaphorePermit, bool),
) {
    let _ = stream.set_nodelay(true);
    let closer = Closer::default();
    let marks = closer.clone();
    let service = router
        .clone()
        .map_request(move |req: axum::http::Request<Incoming>| {
            let mut req = req.map(Body::new);
            req.extensions_mut().insert(marks.clone());
            if reserved {
                req.extensions_mut().insert(ReservedPlace);
            }
            req
        });
    let head_limits = HeadLimits {
        buffer_bytes: READ_BUFFER_BYTES,
        max_headers: MAX_HEADERS,
    };
    let io = Guarded::new(stream, limits.write_timeout, head_limits);
    let connection = hyper::server::conn::http1::Builder::new()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.head_timeout)
        .max_buf_size(READ_BUFFER_BYTES)
        .max_headers(MAX_HEADERS)
        // one flat write buffer: hyper's own refusals are then found whole
        .writev(false)
        .serve_connection(TokioIo::new(io), TowerToHyperService::new(service));
    let connection = graceful.watch(connection);
    tokio::spawn(async move {
        tokio::select! {
            ended = connection => if let Err(e) = ended {
                tracing::debug!(error = %lcx_proto::error_text(&e), "connection ended with an error");
            },
            () = closer.0.notified() => tracing::debug!("connection closed by its handler"),
        }
        drop(place);
    });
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
