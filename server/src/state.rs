//! What every handler shares: the committed state, the queue to the writer
//! thread, and the LCCA baseline's seeds behind a lock of their own.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard, RwLock};

use tokio::sync::{mpsc, watch};

use crate::ingest::{Global, WriteHealth, WriteJob};

/// Live streams (`/complex/stream`) open at once; more are answered 503.
pub const MAX_STREAMS: usize = 64;

/// Whole-complex answers (`GET /complex` without `since`) built at once;
/// others wait up to [`WHOLE_COMPLEX_WAIT`], then get a 503.
pub const MAX_WHOLE_COMPLEX: usize = 2;
pub const WHOLE_COMPLEX_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// Pages of stored observations (`GET /observations`) read at once, each on
/// its own connection; others wait up to [`STORE_READ_WAIT`], then get a 503.
pub const MAX_STORE_READS: usize = 2;
pub const STORE_READ_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// What every handler shares. Cheap to clone.
#[derive(Clone)]
pub struct AppState {
    inner: Arc<Inner>,
}

struct Inner {
    /// Committed state, read by handlers, written only by the writer thread.
    global: Arc<RwLock<Global>>,
    /// Queue to the writer thread; when every clone is dropped it closes the database.
    writer: mpsc::Sender<WriteJob>,
    /// The LCCA baseline's state: the landmarks each robot reported seeing at
    /// its last plan request. Its own lock, apart from the ingest path's.
    lcca_seeds: Mutex<crate::lcca::Seeds>,
    /// The complex's version after each commit, for the live streams.
    versions: watch::Receiver<u64>,
    /// Set when the server stops: every live stream ends.
    stopping: watch::Sender<bool>,
    /// One permit per open live stream (bounded: [`MAX_STREAMS`]).
    streams: Arc<tokio::sync::Semaphore>,
    /// The last stream page built, `(from, version, JSON)`: viewers that are
    /// caught up all want the same one, so it is made once per commit.
    last_page: Mutex<Option<(u64, u64, Arc<str>)>>,
    /// How long a request body may take to arrive (see `routes::read_body`).
    body_timeout: std::time::Duration,
    /// How long a client may take nothing of what it is sent (a live
    /// stream's full queue, as the socket's writes in `serve`).
    write_timeout: std::time::Duration,
    /// Whether the writes are failing (`/healthz`).
    write_health: Arc<WriteHealth>,
    /// The agents' tokens, when writes are authenticated.
    tokens: Option<lcx_common::tokens::Tokens>,
    /// One permit per whole-complex answer being built ([`MAX_WHOLE_COMPLEX`]).
    whole_complex: Arc<tokio::sync::Semaphore>,
    /// The database file, for the connections that read stored observations.
    db_path: PathBuf,
    /// One permit per page of stored observations being read ([`MAX_STORE_READS`]).
    store_reads: Arc<tokio::sync::Semaphore>,
}

/// The settings the handlers read (from [`crate::Config`]).
pub(crate) struct Settings {
    pub body_timeout: std::time::Duration,
    pub write_timeout: std::time::Duration,
    pub tokens: Option<lcx_common::tokens::Tokens>,
    pub db_path: PathBuf,
}

impl AppState {
    pub(crate) fn new(
        global: Arc<RwLock<Global>>,
        writer: mpsc::Sender<WriteJob>,
        versions: watch::Receiver<u64>,
        write_health: Arc<WriteHealth>,
        settings: Settings,
    ) -> Self {
        let Settings {
            body_timeout,
            write_timeout,
            tokens,
            db_path,
        } = settings;
        Self {
            inner: Arc::new(Inner {
                global,
                writer,
                lcca_seeds: Mutex::default(),
                versions,
                stopping: watch::channel(false).0,
                streams: Arc::new(tokio::sync::Semaphore::new(MAX_STREAMS)),
                last_page: Mutex::new(None),
                body_timeout,
                write_timeout,
                write_health,
                tokens,
                whole_complex: Arc::new(tokio::sync::Semaphore::new(MAX_WHOLE_COMPLEX)),
                db_path,
                store_reads: Arc::new(tokio::sync::Semaphore::new(MAX_STORE_READS)),
            }),
        }
    }

    /// A place to build one whole-complex answer, waiting for one at most
    /// [`WHOLE_COMPLEX_WAIT`].
    pub(crate) async fn whole_complex_permit(
        &self,
    ) -> Result<tokio::sync::OwnedSemaphorePermit, crate::AppError> {
        let places = Arc::clone(&self.inner.whole_complex);
        match tokio::time::timeout(WHOLE_COMPLEX_WAIT, places.acquire_owned()).await {
            Ok(Ok(permit)) => Ok(permit),
            _ => Err(crate::AppError::Busy(format!(
                "{MAX_WHOLE_COMPLEX} whole-complex answers are being built; retry, or page with ?since=V"
            ))),
        }
    }

    /// A place to read one page of stored observations, waiting for one at
    /// most [`STORE_READ_WAIT`].
    pub(crate) async fn store_read_permit(
        &self,
    ) -> Result<tokio::sync::OwnedSemaphorePermit, crate::AppError> {
        let places = Arc::clone(&self.inner.store_reads);
        match tokio::time::timeout(STORE_READ_WAIT, places.acquire_owned()).await {
            Ok(Ok(permit)) => Ok(permit),
            _ => Err(crate::AppError::Busy(format!(
                "{MAX_STORE_READS} pages of stored observations are being read; retry"
            ))),
        }
    }

    /// The database file (for connections that only read).
    pub(crate) fn db_path(&self) -> &Path {
        &self.inner.db_path
    }

    /// Checks that a write naming `agent` carries that agent's token (when
    /// the server has tokens).
    pub(crate) fn authorize(
        &self,
        headers: &axum::http::HeaderMap,
        agent: u64,
    ) -> Result<(), crate::AppError> {
        let Some(tokens) = &self.inner.tokens else {
            return Ok(());
        };
        let refuse = |why: &str| {
            metrics::counter!("lcx_requests_unauthorized_total").increment(1);
            crate::AppError::Unauthorized(format!(
                "{why}: this server takes writes only with `Authorization: Bearer <token>`, the token of the agent named"
            ))
        };
        let header = headers
            .get(axum::http::header::AUTHORIZATION)
            .ok_or_else(|| refuse("no token"))?;
        let presented = bearer_token(header)
            .ok_or_else(|| refuse("the Authorization header is not `Bearer <token>`"))?;
        match tokens.agent_of(presented) {
            None => Err(refuse("unknown token")),
            Some(token_agent) if token_agent != agent => {
                metrics::counter!("lcx_requests_unauthorized_total").increment(1);
                tracing::warn!(
                    token_agent,
                    agent,
                    "a token was used to post as another agent"
                );
                Err(crate::AppError::WrongAgent { token_agent, agent })
            }
            Some(_) => Ok(()),
        }
    }

    /// Whether a write may use a connection place kept for the agents: a
    /// write that carries a token this server knows (any write when it
    /// has no tokens). The token's agent is checked later, against the
    /// body, by [`AppState::authorize`].
    pub(crate) fn is_writer(&self, headers: &axum::http::HeaderMap) -> bool {
        self.inner.tokens.is_none() || self.is_agent(headers)
    }

    /// Whether a request carries a token this server knows (never, on a
    /// server without tokens).
    /// Whether a relayed observation may be stored: its `tag` is its
    /// maker's under the maker's token (always, on a server without tokens).
    pub(crate) fn tag_checks(
        &self,
        origin: u64,
        seq: u64,
        landmarks: &[u32],
        tick: Option<u64>,
        tag: Option<&str>,
    ) -> bool {
        let Some(tokens) = &self.inner.tokens else {
            return true;
        };
        match (tokens.get(origin), tag) {
            (Some(token), Some(tag)) => {
                lcx_common::seal::tag_matches(tag, token, origin, seq, landmarks, tick)
            }
            _ => false,
        }
    }

    pub(crate) fn is_agent(&self, headers: &axum::http::HeaderMap) -> bool {
        let Some(tokens) = &self.inner.tokens else {
            return false;
        };
        headers
            .get(axum::http::header::AUTHORIZATION)
            .and_then(bearer_token)
            .is_some_and(|token| tokens.agent_of(token).is_some())
    }

    /// How long a request body may take to arrive.
    pub(crate) fn body_timeout(&self) -> std::time::Duration {
        self.inner.body_timeout
    }

    /// How long a client may leave what it is sent untaken.
    pub(crate) fn write_timeout(&self) -> std::time::Duration {
        self.inner.write_timeout
    }

    /// Whether the writes are failing.
    pub(crate) fn writes_failing(&self) -> bool {
        self.inner.write_health.failing()
    }

    /// The version channel the writer publishes on.
    pub(crate) fn versions(&self) -> watch::Receiver<u64> {
        self.inner.versions.clone()
    }

    /// Resolves-when-true flag of the server stopping.
    pub(crate) fn stopping(&self) -> watch::Receiver<bool> {
        self.inner.stopping.subscribe()
    }

    /// Ends every live stream (the server is stopping).
    pub fn stop_streams(&self) {
        self.inner.stopping.send_replace(true);
    }

    /// The cached stream page from `from` at `version`, if it is the last one built.
    pub(crate) fn cached_page(&self, from: u64, version: u64) -> Option<Arc<str>> {
        let cache = self
            .inner
            .last_page
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        cache
            .as_ref()
            .filter(|(f, v, _)| *f == from && *v == version)
            .map(|(_, _, data)| Arc::clone(data))
    }

    /// Remembers the stream page just built.
    pub(crate) fn cache_page(&self, from: u64, version: u64, data: Arc<str>) {
        *self
            .inner
            .last_page
            .lock()
            .unwrap_or_else(|p| p.into_inner()) = Some((from, version, data));
    }

    /// A permit for one more live stream, or `None` when all are taken.
    pub(crate) fn stream_permit(&self) -> Option<tokio::sync::OwnedSemaphorePermit> {
        Arc::clone(&self.inner.streams).try_acquire_owned().ok()
    }

    /// Read access to the committed state.
    pub fn global(&self) -> std::sync::RwLockReadGuard<'_, Global> {
        self.inner
            .global
            .read()
            .expect("the writer never panics holding the lock")
    }

    /// The LCCA baseline's per-robot seeds (see [`crate::lcca`]). Take it before
    /// [`AppState::global`] when both are needed.
    pub(crate) fn lcca_seeds(&self) -> MutexGuard<'_, crate::lcca::Seeds> {
        self.inner
            .lcca_seeds
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    pub(crate) fn writer(&self) -> &mpsc::Sender<WriteJob> {
        &self.inner.writer
    }
}

/// The token of an `Authorization: Bearer <token>` header. The scheme is
/// case-insensitive and may be followed by more than one space (RFC 9110,
/// 11.1 and 11.4).
pub(crate) fn bearer_token(header: &axum::http::HeaderValue) -> Option<&str> {
    let value = header.to_str().ok()?.trim();
    let (scheme, token) = value.split_once(' ')?;
    let token = token.trim_start_matches(' ');
    (scheme.eq_ignore_ascii_case("bearer") && !token.is_empty() && !token.contains(' '))
        .then_some(token)
}
