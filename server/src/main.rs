//! `lcx-server`: parses flags, binds, and calls [`lcx_server::run`].

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use futures_util::FutureExt;
use lcx_common::tokens::Tokens;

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
    /// Of --max-connections, the places kept for the agents (writes and
    /// pages of the log with a token) and /healthz: taken only when all
    /// others are, and then serving nothing else, so readers cannot lock the
    /// agents out. Less than --max-connections; an eighth of it by default
    /// (64 of 512).
    #[arg(long, env = "LCX_RESERVED_CONNECTIONS")]
    reserved_connections: Option<usize>,
    /// Seconds a request head may take to arrive; also how long a
    /// kept-alive connection may stay idle.
    #[arg(long, default_value_t = 10.0, env = "LCX_HEAD_TIMEOUT_S")]
    head_timeout_s: f64,
    /// Seconds a request body may take to arrive (then 408).
    #[arg(long, default_value_t = 10.0, env = "LCX_BODY_TIMEOUT_S")]
    body_timeout_s: f64,
    /// Seconds a client may take nothing of what it is sent (an answer, a
    /// live stream) before its connection is closed.
    #[arg(long, default_value_t = 10.0, env = "LCX_WRITE_TIMEOUT_S")]
    write_timeout_s: f64,
    /// Per-agent tokens, one `<agent id> <token>` line each: writes then
    /// need `Authorization: Bearer <token>` with the token of the agent they
    /// name. Without it any client can post as any agent (a warning says so).
    #[arg(long, env = "LCX_TOKENS")]
    tokens: Option<PathBuf>,
    /// With --tokens: when the file does not exist, create it with random
    /// tokens for agents 0..N (owner-only permissions) and use it.
    #[arg(long, requires = "tokens", env = "LCX_CREATE_TOKENS")]
    create_tokens: Option<u64>,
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
    let config = args.config()?;
    // The lock, the checks and the replay first: a server that cannot
    // serve its database says why and exits without an address line.
    let server = lcx_server::Server::open(&config).context("lcx-server cannot start")?;
    // Polled once, the signal handlers are installed: a SIGTERM sent as
    // soon as the address line is read stops the server cleanly.
    let mut signal = Box::pin(lcx_common::shutdown::signal());
    let early = (&mut signal).now_or_never();
    // Scripts and tests that pass port 0 find the server by this line.
    lcx_common::address::announce("lcx-server", listener.local_addr()?);
    let shutdown = async move {
        if early.is_none() {
            signal.await;
        }
        tracing::info!("finishing in-flight requests");
    };
    server
        .serve(listener, shutdown)
        .await
        .context("lcx-server failed")?;
    Ok(())
}

impl Args {
    /// The server's settings (the tokens file read, created first when asked).
    fn config(self) -> anyhow::Result<lcx_server::Config> {
        let tokens = match &self.tokens {
            Some(path) => Some(load_tokens(path, self.create_tokens)?),
            None => None,
        };
        anyhow::ensure!(
            self.max_connections > 0,
            "--max-connections must be positive"
        );
        let reserved_connections = self
            .reserved_connections
            .unwrap_or(self.max_connections / 8);
        anyhow::ensure!(
            reserved_connections < self.max_connections,
            "--reserved-connections ({reserved_connections}) must be less than --max-connections ({})",
            self.max_connections
        );
        Ok(lcx_server::Config {
            tokens,
            db_path: self.db,
            homology: !self.no_homology,
            limits: lcx_server::serve::Limits {
                max_connections: self.max_connections,
                reserved_connections,
                head_timeout: seconds(self.head_timeout_s, "--head-timeout-s")?,
                body_timeout: seconds(self.body_timeout_s, "--body-timeout-s")?,
                write_timeout: seconds(self.write_timeout_s, "--write-timeout-s")?,
            },
        })
    }
}

/// A positive, finite number of seconds as a duration.
fn seconds(value: f64, flag: &str) -> anyhow::Result<std::time::Duration> {
    anyhow::ensure!(
        value.is_finite() && value > 0.0 && value < 1e6,
        "{flag} must be a positive number of seconds, got {value}"
    );
    Ok(std::time::Duration::from_secs_f64(value))
}

/// The tokens file, created first when asked and missing.
fn load_tokens(path: &std::path::Path, create: Option<u64>) -> anyhow::Result<Tokens> {
    if let Some(n) = create
        && !path.exists()
    {
        Tokens::generate(0..n)?.write(path)?;
        tracing::info!(path = %path.display(), agents = n, "tokens created");
    }
    Ok(Tokens::load(path)?)
}
