//! What the proxy's and the control API's listeners share: the accept loop
//! with its graceful stop, and one HTTP/1.1 connection that a request can
//! abort (closed without an answer, or reset).

use std::error::Error as StdError;
use std::future::Future;
use std::net::SocketAddr;
use std::pin::pin;
use std::sync::Mutex;
use std::time::Duration;

use hyper::body::{Body, Incoming};
use hyper::service::Service;
use hyper::{Request, Response};
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{oneshot, watch};
use tokio::task::JoinSet;

/// How long a client may take to send a request's head.
const HEADER_READ_TIMEOUT: Duration = Duration::from_secs(30);

/// How long connections still open at shutdown (an answer being streamed, a
/// delayed request) may go on before they are cut.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(5);

/// A pause after a failed accept that may pass (out of file descriptors),
/// so the loop does not spin.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(100);

/// Why the proxy or its control API stopped serving.
#[derive(Debug, thiserror::Error)]
pub enum ProxyError {
    #[error("cannot read the address the listener is bound to")]
    LocalAddr(#[source] std::io::Error),
    #[error("cannot accept connections on {addr}")]
    Accept {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
}

/// How a request ends its connection without an answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Abort {
    /// Closed the ordinary way (FIN): the client reads end of stream.
    Close,
    /// SO_LINGER 0, then closed: the client gets a TCP RST.
    Reset,
}

/// A connection's way for its requests to abort it.
#[derive(Debug)]
pub(crate) struct AbortHandle(Mutex<Option<oneshot::Sender<Abort>>>);

impl AbortHandle {
    /// Asks the connection to end `how`, and never returns: the connection
    /// drops the request's future with it.
    pub(crate) async fn abort<T>(&self, how: Abort) -> T {
        let sender = self
            .0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .take();
        if let Some(sender) = sender {
            let _ = sender.send(how);
        }
        std::future::pending().await
    }
}

/// A handle and the receiving end for [`serve_connection`].
pub(crate) fn abort_pair() -> (AbortHandle, oneshot::Receiver<Abort>) {
    let (tx, rx) = oneshot::channel();
    (AbortHandle(Mutex::new(Some(tx))), rx)
}

/// Accepts connections until `shutdown` resolves, handing each to
/// `on_connection` (with a receiver that changes when the stop begins) as a
/// task of its own; then stops accepting, lets open connections finish for
/// [`SHUTDOWN_GRACE`] and cuts the rest.
pub(crate) async fn accept_loop<F, Fut>(
    listener: TcpListener,
    what: &'static str,
    shutdown: impl Future<Output = ()>,
    mut on_connection: F,
) -> Result<(), ProxyError>
where
    F: FnMut(TcpStream, watch::Receiver<bool>) -> Fut,
    Fut: Future<Output = ()> + Send + 'static,
{
    let addr = listener.local_addr().map_err(ProxyError::LocalAddr)?;
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut connections = JoinSet::new();
    let mut shutdown = pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    tracing::debug!(%peer, what, "connection");
                    let _ = stream.set_nodelay(true);
                    connections.spawn(on_connection(stream, stop_rx.clone()));
                }
                Err(source) if passing(&source) => {
                    tracing::warn!(%addr, what, error = %source, "accept failed; retrying");
                    tokio::time::sleep(ACCEPT_BACKOFF).await;
                }
                Err(source) => return Err(ProxyError::Accept { addr, source }),
            },
            Some(_) = connections.join_next(), if !connections.is_empty() => {}
        }
    }
    drop(listener);
    let _ = stop_tx.send(true);
    let finished = tokio::time::timeout(SHUTDOWN_GRACE, async {
        while connections.join_next().await.is_some() {}
    })
    .await;
    if finished.is_err() {
        tracing::warn!(
            what,
            open = connections.len(),
            "connections still open after {SHUTDOWN_GRACE:?}; cutting them"
        );
        connections.shutdown().await;
    }
    tracing::info!(%addr, what, "stopped");
    Ok(())
}

/// An accept error after which the listener still works: the connection
/// went away before it was accepted, or this process ran out of file
/// descriptors for a moment (EMFILE, ENFILE).
fn passing(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::*;
    matches!(e.kind(), ConnectionAborted | ConnectionReset | Interrupted)
        || matches!(e.raw_os_error(), Some(23 | 24))
}

/// Serves HTTP/1.1 on `stream` with `service` until the client closes it,
/// the stop begins (then the request in flight finishes first) or a request
/// asks for an [`Abort`] through the handle paired with `abort`, which drops the connection at once: with
/// [`Abort::Reset`] after setting SO_LINGER to 0, so that the close sends a
/// RST.
pub(crate) async fn serve_connection<S, B>(
    mut stream: TcpStream,
    service: S,
    mut stopping: watch::Receiver<bool>,
    abort: Option<oneshot::Receiver<Abort>>,
) where
    S: Service<Request<Incoming>, Response = Response<B>>,
    S::Error: Into<Box<dyn StdError + Send + Sync>>,
    B: Body + 'static,
    B::Error: Into<Box<dyn StdError + Send + Sync>>,
{
    let mut abort = pin!(async {
        match abort {
            Some(requested) => match requested.await {
                Ok(how) => how,
                // the handle went with the service: no request can ask now
                Err(_) => std::future::pending().await,
            },
            None => std::future::pending().await,
        }
    });
    let aborted = {
        let mut builder = hyper::server::conn::http1::Builder::new();
        builder
            .timer(TokioTimer::new())
            .header_read_timeout(HEADER_READ_TIMEOUT);
        let mut conn = pin!(builder.serve_connection(TokioIo::new(&mut stream), service));
        let mut stop_seen = false;
        loop {
            tokio::select! {
                result = conn.as_mut() => {
                    if let Err(error) = result {
                        tracing::debug!(%error, "connection ended with an error");
                    }
                    break None;
                }
                how = abort.as_mut() => break Some(how),
                _ = stopping.changed(), if !stop_seen => {
                    stop_seen = true;
                    conn.as_mut().graceful_shutdown();
                }
            }
        }
    };
    if aborted == Some(Abort::Reset)
        && let Err(error) = stream.set_zero_linger()
    {
        tracing::debug!(%error, "cannot set SO_LINGER 0; closing without a reset");
    }
    drop(stream);
}
