//! What every handler shares: the committed state, the queue to the writer
//! thread, and the LCCA baseline's seeds behind a lock of their own.

use std::sync::{Arc, Mutex, MutexGuard, RwLock};

use tokio::sync::mpsc;

use crate::ingest::{Global, WriteJob};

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
}

impl AppState {
    pub(crate) fn new(global: Arc<RwLock<Global>>, writer: mpsc::Sender<WriteJob>) -> Self {
        Self {
            inner: Arc::new(Inner {
                global,
                writer,
                lcca_seeds: Mutex::default(),
            }),
        }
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
