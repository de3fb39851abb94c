//! `lcx-server`: parses flags, binds, and calls [`lcx_server::run`].

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;

/// The LCX server: the global landmark complex, durable on SQLite.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// SQLite database file (created with its folder if missing).
    #[arg(long, default_value = "data/lcx-server.db", env = "LCX_DB")]
    db: PathBuf,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:7700", env = "LCX_LISTEN")]
    listen: SocketAddr,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .with_context(|| format!("cannot listen on {}", args.listen))?;
    // One line on stdout with the bound address, so scripts and tests that
    // pass port 0 can find the server.
    println!("lcx-server listening on http://{}", listener.local_addr()?);
    let config = lcx_server::Config { db_path: args.db };
    lcx_server::run(listener, config, shutdown_signal())
        .await
        .context("lcx-server failed")?;
    Ok(())
}

/// Resolves on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
    tracing::info!("shutdown requested: finishing in-flight requests");
}
