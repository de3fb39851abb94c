//! The sim's accept loop, on TCP and on the Unix socket alike: HTTP/1.1
//! connections (upgradable to the act stream) with the limits a server on
//! an open network needs, which `axum::serve` does not set.
//!
//! - A connection limit ([`Limits::max_connections`]): past it a new
//!   connection gets a JSON 503 and is closed at once, so a flood of idle
//!   sockets cannot use up the process's file descriptors.
//! - Places kept for the agents ([`Limits::reserved_per_agent`] per agent
//!   the world takes, on top of `max_connections`): taken only when every
//!   other place is, and a connection on one is served registrations,
//!   acts and the act stream only (anything else: a 503 `busy`, and the
//!   connection is closed). Readers of `/world` and idle sockets, however
//!   many, cannot keep an agent from its act stream. Each listener has its
//!   own places: the Unix socket's are apart from the TCP port's.
//! - A head timeout ([`Limits::head_timeout`]): a request head must arrive
//!   within it, counted from the moment the sim waits for one, so it is
//!   also the idle timeout of a kept-alive connection; on the act stream,
//!   the next act message must arrive in full within it.
//! - A write timeout ([`Limits::write_timeout`]): a write that makes no
//!   progress for that long fails, which ends the connection (HTTP or act
//!   stream), with everything its answer held. A client that reads,
//!   however slowly, keeps its connection: every byte taken starts the
//!   clock again.
//! - The body timeout and the size limits are the router's
//!   ([`super::routes`]); hyper's read buffer is capped here
//!   ([`READ_BUFFER_BYTES`]).
//!
//! Graceful shutdown: the listener is closed first, then every HTTP
//! connection finishes its request in flight and closes.

use std::future::{Future, poll_fn};
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::task::{Context, Poll, ready};
use std::time::Duration;

use axum::Router;
use axum::body::Body;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use lcx_proto::sim_api::ErrorBody;
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::{TcpListener, TcpStream, UnixListener, UnixStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, watch};
use tokio::task::JoinSet;
use tower::ServiceExt;

use super::SimServer;

/// Per-connection limits of the sim server.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Connections served at once on each listener, the agents' kept
    /// places apart; more get a 503 and are closed. Keep it (plus the kept
    /// places) below the process's file-descriptor limit (`ulimit -n`).
    pub max_connections: usize,
    /// Places kept per agent the world takes (`max_agents`), taken only
    /// when every other place is, and serving only registrations, acts
    /// and the act stream. An agent holds one stream and, at times, an
    /// HTTP connection.
    pub reserved_per_agent: usize,
    /// How long a request head may take to arrive, how long a kept-alive
    /// connection may sit idle, and how long the act stream waits for the
    /// next act message (in full) after an answer.
    pub head_timeout: Duration,
    /// How long a request body may take to arrive, from its head (then 408).
    pub body_timeout: Duration,
    /// How long a client may take nothing of what it is sent before its
    /// connection is closed.
    pub write_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_connections: 256,
            reserved_per_agent: 2,
            head_timeout: Duration::from_secs(10),
            body_timeout: Duration::from_secs(10),
            write_timeout: Duration::from_secs(10),
        }
    }
}

/// Largest read buffer hyper keeps per connection (its minimum; the
/// default is ~400 KB). The agents' request heads are a few hundred bytes;
/// bodies stream through it.
pub const READ_BUFFER_BYTES: usize = 8192;

/// Marks a request that came on a place kept for the agents (see
/// [`Limits::reserved_per_agent`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct ReservedPlace;

/// A listener the loop accepts from.
pub(crate) trait Accept: Send + 'static {
    type Io: AsyncRead + AsyncWrite + Unpin + Send + 'static;
    fn poll_accept(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<Self::Io>>;
}

impl Accept for TcpListener {
    type Io = TcpStream;
    fn poll_accept(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<TcpStream>> {
        TcpListener::poll_accept(self, cx).map_ok(|(tcp, _peer)| {
            // small request/answer messages: no Nagle delay behind the previous answer
            if let Err(e) = tcp.set_nodelay(true) {
                tracing::debug!(error = %e, "cannot set TCP_NODELAY");
            }
            tcp
        })
    }
}

impl Accept for UnixListener {
    type Io = UnixStream;
    fn poll_accept(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<UnixStream>> {
        UnixListener::poll_accept(self, cx).map_ok(|(unix, _peer)| unix)
    }
}

/// One listener's places: the general ones, then the ones kept for agents.
struct Places {
    general: Arc<Semaphore>,
    reserved: Arc<Semaphore>,
    /// Connections open on every listener of the server (for
    /// [`SimServer::open_connections`]).
    open: Arc<AtomicUsize>,
}

/// A connection's place, held by its socket until the socket is dropped
/// (after the HTTP exchange, or after the act stream it was upgraded to).
struct Place {
    _permit: OwnedSemaphorePermit,
    open: Arc<AtomicUsize>,
}

impl Drop for Place {
    fn drop(&mut self) {
        self.open.fetch_sub(1, Ordering::Relaxed);
    }
}

impl Places {
    fn new(limits: &Limits, max_agents: usize, open: Arc<AtomicUsize>) -> Self {
        Self {
            general: Arc::new(Semaphore::new(limits.max_connections)),
            reserved: Arc::new(Semaphore::new(
                limits.reserved_per_agent.saturating_mul(max_agents),
            )),
            open,
        }
    }

    /// A place for a new connection, and whether it is a kept one.
    fn take(&self) -> Option<(Place, bool)> {
        let (permit, reserved) = match Arc::clone(&self.general).try_acquire_owned() {
            Ok(p) => (p, false),
            Err(_) => (Arc::clone(&self.reserved).try_acquire_owned().ok()?, true),
        };
        self.open.fetch_add(1, Ordering::Relaxed);
        let place = Place {
            _permit: permit,
            open: Arc::clone(&self.open),
        };
        Some((place, reserved))
    }
}

/// Serves the sim's router on `listener` until `shutdown` resolves.
pub(crate) async fn serve<L: Accept>(
    mut listener: L,
    state: SimServer,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> io::Result<()> {
    let limits = state.cfg.limits;
    let places = Places::new(
        &limits,
        state.cfg.max_agents,
        state.open_connections_counter(),
    );
    let router = super::app(state);
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut connections = JoinSet::new();
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let io = tokio::select! {
            accepted = poll_fn(|cx| listener.poll_accept(cx)) => match accepted {
                Ok(io) => io,
                Err(e) => {
                    // EMFILE and friends: wait a little instead of spinning.
                    tracing::warn!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        while connections.try_join_next().is_some() {}
        match places.take() {
            Some(place) => {
                let served = connection(io, place, router.clone(), limits, stop_rx.clone());
                connections.spawn(served);
            }
            None => {
                connections.spawn(refuse(io));
            }
        }
    }
    drop(listener);
    let _ = stop_tx.send(true);
    tracing::debug!(
        connections = connections.len(),
        "waiting for open connections"
    );
    while connections.join_next().await.is_some() {}
    Ok(())
}

/// Serves one accepted connection until it ends (or, on shutdown, until
/// its request in flight is answered).
async fn connection<S: AsyncRead + AsyncWrite + Unpin + Send + 'static>(
    io: S,
    (place, reserved): (Place, bool),
    router: Router,
    limits: Limits,
    mut stop: watch::Receiver<bool>,
) {
    let service = hyper::service::service_fn(move |req: axum::http::Request<Incoming>| {
        let mut req = req.map(Body::new);
        if reserved {
            req.extensions_mut().insert(ReservedPlace);
        }
        router.clone().oneshot(req)
    });
    let io = Guarded {
        inner: io,
        write_timeout: limits.write_timeout,
        stalled: None,
        _place: place,
    };
    let connection = hyper::server::conn::http1::Builder::new()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.head_timeout)
        .max_buf_size(READ_BUFFER_BYTES)
        .serve_connection(TokioIo::new(io), service)
        .with_upgrades();
    let mut connection = std::pin::pin!(connection);
    let stopped = async move {
        let _ = stop.wait_for(|stop| *stop).await;
    };
    let ended = tokio::select! {
        ended = connection.as_mut() => ended,
        () = stopped => {
            connection.as_mut().graceful_shutdown();
            connection.await
        }
    };
    if let Err(e) = ended {
        tracing::debug!(error = %lcx_proto::error_text(&e), "connection ended with an error");
    }
}

/// Answers a connection past the limit with a 503 and closes it.
async fn refuse<S: AsyncWrite + Unpin>(mut io: S) {
    let answer = async {
        let body = serde_json::to_string(&ErrorBody {
            error: "too many open connections; retry later".into(),
        })
        .map_err(io::Error::other)?;
        let answer = format!(
            "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\n\
             connection: close\r\nretry-after: 1\r\ncontent-length: {}\r\n\r\n{body}",
            body.len()
        );
        io.write_all(answer.as_bytes()).await?;
        io.shutdown().await
    };
    let _ = tokio::time::timeout(Duration::from_secs(1), answer).await;
}

/// A connection's socket as hyper (and then the act stream) sees it: a
/// write or flush that makes no progress for `write_timeout` fails with
/// `TimedOut`; the connection's place is given back when it is dropped.
struct Guarded<S> {
    inner: S,
    write_timeout: Duration,
    /// Armed when a write found the socket full; reset by any progress.
    stalled: Option<Pin<Box<tokio::time::Sleep>>>,
    _place: Place,
}

impl<S> Guarded<S> {
    /// `polled` under the write timeout: progress disarms it, a socket that
    /// took nothing arms it (once) and fails when it runs out.
    fn timed<T>(
        &mut self,
        cx: &mut Context<'_>,
        polled: Poll<io::Result<T>>,
    ) -> Poll<io::Result<T>> {
        if polled.is_ready() {
            self.stalled = None;
            return polled;
        }
        let timeout = self.write_timeout;
        let sleep = self
            .stalled
            .get_or_insert_with(|| Box::pin(tokio::time::sleep(timeout)));
        ready!(sleep.as_mut().poll(cx));
        Poll::Ready(Err(io::Error::new(
            io::ErrorKind::TimedOut,
            format!(
                "the client took nothing of its answer for {} s",
                timeout.as_secs_f64()
            ),
        )))
    }
}

impl<S: AsyncRead + Unpin> AsyncRead for Guarded<S> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<S: AsyncWrite + Unpin> AsyncWrite for Guarded<S> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = &mut *self;
        let polled = Pin::new(&mut this.inner).poll_write(cx, buf);
        this.timed(cx, polled)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = &mut *self;
        let polled = Pin::new(&mut this.inner).poll_write_vectored(cx, bufs);
        this.timed(cx, polled)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = &mut *self;
        let polled = Pin::new(&mut this.inner).poll_flush(cx);
        this.timed(cx, polled)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = &mut *self;
        let polled = Pin::new(&mut this.inner).poll_shutdown(cx);
        this.timed(cx, polled)
    }
}

/// Serve until `shutdown` resolves; runs the clock task alongside.
pub async fn run(
    listener: TcpListener,
    state: SimServer,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> io::Result<()> {
    let addr = listener.local_addr()?;
    tracing::info!(%addr, clock = state.cfg.clock.as_str(), "sim server listening");
    let clock = tokio::spawn(state.clone().clock_loop());
    let res = serve(listener, state, shutdown).await;
    clock.abort();
    res
}

/// Serve the same API on a Unix socket until `shutdown` resolves, for agents
/// on this machine (`lcx-sim serve --socket PATH`): a lockstep tick costs
/// less kernel time than over loopback TCP. Runs no clock task: [`run`] does,
/// and both must share one `state`.
pub async fn run_unix(
    listener: UnixListener,
    state: SimServer,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> io::Result<()> {
    if let Ok(addr) = listener.local_addr() {
        tracing::info!(socket = ?addr.as_pathname(), "sim server listening on a Unix socket too");
    }
    serve(listener, state, shutdown).await
}
