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
    /// Connections served at once; more are answered 503 and closed at
    /// once. Keep it below `ulimit -n`.
    #[arg(long, default_value_t = 512, env = "LCX_MAX_CONNECTIONS")]
    max_connections: usize,
    /// Seconds a request head may take to arrive; also how long a
    /// kept-alive connection may stay idle.
    #[arg(long, default_value_t = 10.0, env = "LCX_HEAD_TIMEOUT_S")]
    head_timeout_s: f64,
    /// Seconds a request body may take to arrive (then 408).
    #[arg(long, default_value_t = 10.0, env = "LCX_BODY_TIMEOUT_S")]
    body_timeout_s: f64,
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
        limits: lcx_server::serve::Limits {
            max_connections: args.max_connections.max(1),
            head_timeout: seconds(args.head_timeout_s, "--head-timeout-s")?,
            body_timeout: seconds(args.body_timeout_s, "--body-timeout-s")?,
        },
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

/// A positive, finite number of seconds as a duration.
fn seconds(value: f64, flag: &str) -> anyhow::Result<std::time::Duration> {
    anyhow::ensure!(
        value.is_finite() && value > 0.0 && value < 1e6,
        "{flag} must be a positive number of seconds, got {value}"
    );
    Ok(std::time::Duration::from_secs_f64(value))
}
