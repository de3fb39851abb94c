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
    /// Do not keep the complex's Betti numbers (`/complex/homology` answers
    /// 404, the curve has no b0/b1 values); only to measure their cost.
    #[arg(long, env = "LCX_NO_HOMOLOGY")]
    no_homology: bool,
    /// Only probe `GET /healthz` of a server listening on `--listen` and exit
    /// 0 when it answers 200, 1 otherwise (a container's health check; the
    /// image has no curl).
    #[arg(long)]
    health_check: bool,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    lcx_common::logging::init();
    let args = Args::parse();
    if args.health_check {
        lcx_common::health::probe(args.listen, "/healthz", std::time::Duration::from_secs(3))
            .context("health check failed")?;
        return Ok(());
    }
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .with_context(|| format!("cannot listen on {}", args.listen))?;
    // Scripts and tests that pass port 0 find the server by this line.
    lcx_common::address::announce("lcx-server", listener.local_addr()?);
    let config = lcx_server::Config {
        db_path: args.db,
        homology: !args.no_homology,
    };
    let shutdown = async {
        lcx_common::shutdown::signal().await;
        tracing::info!("finishing in-flight requests");
    };
    lcx_server::run(listener, config, shutdown)
        .await
        .context("lcx-server failed")?;
    Ok(())
}
