//! What the socket-level server tests share: a real server on port 0 over
//! a temporary database, and the means to stop it.

#![allow(dead_code)] // each test binary uses its own part

use std::net::SocketAddr;

/// A running server on port 0 and the means to stop it.
pub struct Running {
    pub addr: SocketAddr,
    pub stop: tokio::sync::oneshot::Sender<()>,
    pub task: tokio::task::JoinHandle<Result<(), lcx_server::ServerError>>,
    pub _dir: tempfile::TempDir,
}

impl Running {
    /// Stops the server and waits until it has closed its database.
    pub async fn stop(self) {
        let _ = self.stop.send(());
        self.task.await.unwrap().unwrap();
    }
}

/// Starts `lcx_server::run` with `config` (its database moved into a
/// temporary folder).
pub async fn start_with(config: lcx_server::Config) -> Running {
    let dir = tempfile::tempdir().unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let config = lcx_server::Config {
        db_path: dir.path().join("lcx.db"),
        ..config
    };
    let task = tokio::spawn(lcx_server::run(listener, config, async {
        let _ = stop_rx.await;
    }));
    Running {
        addr,
        stop,
        task,
        _dir: dir,
    }
}

/// [`start_with`] the default configuration.
pub async fn start() -> Running {
    start_with(lcx_server::Config::default()).await
}
