//! `lcx-faults`: parses flags, binds, announces, and runs
//! [`lcx_faults::run`] (and [`lcx_faults::serve_control`] with `--control`).

use std::net::SocketAddr;

use anyhow::Context;
use clap::Parser;
use lcx_faults::{FaultConfig, Faults};
use tokio::net::TcpListener;
use tokio::sync::watch;

/// A fault-injecting HTTP/1.1 proxy for soak tests: drops requests or
/// answers, delays, resets connections, duplicates requests.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Address to listen on for clients.
    #[arg(long, default_value = "127.0.0.1:0")]
    listen: SocketAddr,
    /// The server to forward to.
    #[arg(long)]
    upstream: SocketAddr,
    /// The faults, e.g. `drop-req=0.3,drop-resp=0.3,delay=20ms,jitter=5ms,reset=0.05,dup=0.1`
    /// (`none`: forward everything unchanged).
    #[arg(long, default_value = "none")]
    faults: FaultConfig,
    /// Serve the control API here (`GET /faults`, `PUT /faults` with a
    /// fault list as the body).
    #[arg(long)]
    control: Option<SocketAddr>,
    /// Seed of the random source that draws the faults (one is picked and
    /// logged when missing).
    #[arg(long)]
    seed: Option<u64>,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    lcx_common::logging::init();
    let args = Args::parse();
    let seed = args.seed.unwrap_or_else(rand::random);
    let faults = Faults::new(args.faults, seed).context("invalid faults")?;
    let listener = TcpListener::bind(args.listen)
        .await
        .with_context(|| format!("cannot listen on {}", args.listen))?;
    let control = match args.control {
        Some(addr) => Some(
            TcpListener::bind(addr)
                .await
                .with_context(|| format!("cannot listen on {addr} for the control API"))?,
        ),
        None => None,
    };
    // The proxy's line first: a parent that reads one address line gets it.
    lcx_common::address::announce("lcx-faults", listener.local_addr()?);
    if let Some(control) = &control {
        lcx_common::address::announce("lcx-faults-control", control.local_addr()?);
    }

    let (stop_tx, stop_rx) = watch::channel(false);
    let stopped = |mut rx: watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|stop| *stop).await;
    };
    let control_task = control.map(|listener| {
        tokio::spawn(lcx_faults::serve_control(
            listener,
            faults.clone(),
            stopped(stop_rx.clone()),
        ))
    });
    tokio::spawn(async move {
        lcx_common::shutdown::signal().await;
        let _ = stop_tx.send(true);
    });
    let proxied = lcx_faults::run(listener, args.upstream, faults, stopped(stop_rx)).await;
    proxied.context("lcx-faults failed")?;
    if let Some(task) = control_task {
        task.await
            .context("the control API task panicked")?
            .context("the control API failed")?;
    }
    Ok(())
}
