//! `lcx-server`: parses flags ([`lcx_server::cli`]), binds, and calls
//! [`lcx_server::run`].

use anyhow::Context;
use clap::Parser;
use futures_util::FutureExt;
use lcx_common::tokens::Tokens;
use lcx_server::cli::Args;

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
    let config = config(args)?;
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

/// The server's settings (the tokens file read, created first when asked).
fn config(args: Args) -> anyhow::Result<lcx_server::Config> {
    let limits = args.limits()?;
    let tokens = match &args.tokens {
        Some(path) => Some(load_tokens(path, args.create_tokens)?),
        None => None,
    };
    Ok(lcx_server::Config {
        tokens,
        db_path: args.db,
        homology: !args.no_homology,
        limits,
    })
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
