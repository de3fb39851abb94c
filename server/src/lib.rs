//! The LCX server: the global landmark complex, durable on SQLite, served over
//! HTTP (see `docs/server-api.md` for the protocol).
//!
//! Layout, following tokio's mini-redis and axum's examples:
//! - [`run`] serves a bound listener until a shutdown future resolves;
//!   `main.rs` only parses flags and calls it.
//! - [`app`] builds the [`axum::Router`] from an [`AppState`], so tests drive
//!   it with `oneshot` or through a real socket.
//! - [`ingest`] holds the writer thread (group commit), [`store`] the SQLite
//!   schema, [`error`] the one `AppError`, [`state`] what handlers share,
//!   [`stream`] the live stream of changes (`/complex/stream`, SSE) and
//!   the viewer page that reads it, [`snapshot`] `GET /complex` (paged or
//!   whole), [`serve`] the accept loop with its timeouts, connection
//!   limit and places kept for the agents, [`connection`] what one
//!   connection's socket adds (the write timeout, JSON bodies on hyper's
//!   own refusals);
//!   [`cli`] the flags of `lcx-server`, each numeric one checked where it
//!   is parsed; [`relay`] the checks of observations one robot carries for
//!   others (`POST /v1/relay`).

pub mod cli;
pub mod connection;
pub mod error;
pub mod ingest;
pub mod lcca;
pub mod relay;
pub mod routes;
pub mod serve;
pub mod snapshot;
pub mod state;
pub mod store;
pub mod stream;
pub mod telemetry;

use std::future::Future;
use std::path::PathBuf;
use std::sync::{Arc, RwLock};

use tokio::net::TcpListener;
use tokio::sync::mpsc;

pub use error::AppError;
pub use routes::app;
pub use state::AppState;

use ingest::Global;
use store::{Store, StoreError};

/// How a server is set up.
#[derive(Clone, Debug)]
pub struct Config {
    /// The SQLite database file (created with its folder if missing). One
    /// server at a time: it is locked for as long as the server has it open
    /// (an advisory lock on `<db>.lock` beside it, see
    /// [`store::lock_path`]), and a second server on it is refused.
    pub db_path: PathBuf,
    /// Keep the complex's Betti numbers current on every commit (served at
    /// `/complex/homology` and in the curve). On by default; off only to
    /// measure what it costs, or to save its memory on huge complexes.
    pub homology: bool,
    /// Timeouts and the connection limit of the accept loop.
    pub limits: serve::Limits,
    /// When set, a write (`POST /v1/observations`, `POST /v1/lcca/plan`)
    /// needs `Authorization: Bearer <token>` with the token of the agent it
    /// names; reads stay open. `None` accepts anyone as any agent (the
    /// server warns at start-up).
    pub tokens: Option<lcx_common::tokens::Tokens>,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            db_path: PathBuf::from("data/lcx-server.db"),
            homology: true,
            limits: serve::Limits::default(),
            tokens: None,
        }
    }
}

/// Errors that stop a server from starting or end it.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The database could not be opened for serving (nothing was served).
    #[error("cannot open the database {}", .path.display())]
    Open {
        path: PathBuf,
        #[source]
        source: StoreError,
    },
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("serving failed")]
    Io(#[from] std::io::Error),
    #[error("the writer thread panicked")]
    WriterPanicked,
}

/// An opened server: the state rebuilt from disk and the writer thread.
pub struct Server {
    state: AppState,
    writer: std::thread::JoinHandle<Result<(), StoreError>>,
    /// The accept loop's limits (the body and write timeouts are also in
    /// the state).
    limits: serve::Limits,
    /// Agents with tokens, when writes need them (for the start-up log).
    tokens: Option<usize>,
}

impl Server {
    /// Opens the database for this process alone (a second server on it is
    /// refused), checks it, replays every stored observation in commit
    /// order into the complex, and starts the writer thread. Nothing is
    /// served yet: a caller announces its address only after this returns.
    pub fn open(config: &Config) -> Result<Self, ServerError> {
        telemetry::init();
        let started = std::time::Instant::now();
        let (store, stored) = Store::open(&config.db_path).map_err(|source| ServerError::Open {
            path: config.db_path.clone(),
            source,
        })?;
        let mut global = Global::new(config.homology);
        for obs in &stored {
            global.merge(obs);
        }
        tracing::info!(
            db = %config.db_path.display(),
            observations = stored.len(),
            version = global.complex.version(),
            counts = ?global.complex.counts(),
            elapsed_ms = started.elapsed().as_millis() as u64,
            "complex rebuilt from the store"
        );
        drop(stored);
        let (versions, versions_rx) = tokio::sync::watch::channel(global.complex.version());
        let global = Arc::new(RwLock::new(global));
        let health = Arc::new(ingest::WriteHealth::default());
        let (tx, rx) = mpsc::channel(4096);
        let writer = {
            let (global, health) = (Arc::clone(&global), Arc::clone(&health));
            std::thread::Builder::new()
                .name("lcx-writer".into())
                .spawn(move || ingest::writer_loop(store, rx, global, versions, &health))?
        };
        let settings = state::Settings {
            body_timeout: config.limits.body_timeout,
            write_timeout: config.limits.write_timeout,
            tokens: config.tokens.clone(),
            db_path: config.db_path.clone(),
        };
        Ok(Self {
            state: AppState::new(global, tx, versions_rx, health, settings),
            writer,
            limits: config.limits,
            tokens: config.tokens.as_ref().map(lcx_common::tokens::Tokens::len),
        })
    }

    /// A handle on the shared state (for `app` in tests).
    pub fn state(&self) -> AppState {
        self.state.clone()
    }

    /// Serves until `shutdown` resolves: in-flight requests finish, then the
    /// writer drains its queue and the database is closed cleanly.
    pub async fn serve(
        self,
        listener: TcpListener,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<(), ServerError> {
        let Server {
            state,
            writer,
            limits,
            tokens,
        } = self;
        match tokens {
            Some(agents) => tracing::info!(agents, "writes need the token of the agent they name"),
            None => tracing::warn!(
                "no --tokens: any client can post observations as any agent; \
                 start with --tokens FILE (e.g. --create-tokens 4) on a shared network"
            ),
        }
        tracing::info!(addr = %listener.local_addr()?, "lcx-server listening");
        let streams = state.clone();
        let router = app(state);
        let shutdown = async move {
            shutdown.await;
            // live streams never end by themselves: end them, or the
            // graceful shutdown would wait for their clients forever
            streams.stop_streams();
        };
        serve::serve(listener, router, limits, shutdown).await?;
        Self::join_writer(writer).await
    }

    /// Stops without serving: waits for the writer after every state clone is gone.
    pub async fn close(self) -> Result<(), ServerError> {
        let Server { state, writer, .. } = self;
        drop(state);
        Self::join_writer(writer).await
    }

    async fn join_writer(
        writer: std::thread::JoinHandle<Result<(), StoreError>>,
    ) -> Result<(), ServerError> {
        let joined = tokio::task::spawn_blocking(move || writer.join())
            .await
            .map_err(|_| ServerError::WriterPanicked)?;
        joined.map_err(|_| ServerError::WriterPanicked)??;
        tracing::info!("database closed");
        Ok(())
    }
}

/// Opens the database in `config` and serves `listener` until `shutdown`.
pub async fn run(
    listener: TcpListener,
    config: Config,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServerError> {
    Server::open(&config)?.serve(listener, shutdown).await
}
