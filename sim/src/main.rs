//! `lcx-sim`: generate scenarios, render an agent's sensor grid, serve the
//! world over HTTP. The flags are [`lcx_sim::cli`]'s.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use lcx_common::tokens::Tokens;
use lcx_proto::sim_api::Pose;
use lcx_sim::cli::{Cli, Cmd, GenArgs, PresetArgs, ServeArgs};
use lcx_sim::server::{ServerConfig, SimServer};
use lcx_sim::{MapFile, WorldConfig};

fn main() -> anyhow::Result<()> {
    lcx_common::logging::init();
    match Cli::parse().cmd {
        Cmd::Scenario {
            scen,
            out,
            png,
            scale,
        } => scenario(&scen, out, png, scale),
        Cmd::Grid {
            scen,
            map,
            x,
            y,
            heading,
            png,
            cell_px,
            preset,
        } => grid(&scen, map, [x, y, heading], &png, cell_px, preset),
        Cmd::Serve(args) => serve(args),
    }
}

/// `lcx-sim scenario`: one map, its summary, optionally its JSON and PNG.
fn scenario(
    scen: &GenArgs,
    out: Option<PathBuf>,
    png: Option<PathBuf>,
    scale: f32,
) -> anyhow::Result<()> {
    let map = MapFile::generate(&scen.config())?;
    println!("{}", map.summary());
    if let Some(p) = out {
        map.save(&p)?;
        tracing::info!(path = %p.display(), "map written");
    }
    if let Some(p) = png {
        map.render_png(&p, scale)?;
        tracing::info!(path = %p.display(), "png written");
    }
    Ok(())
}

/// `lcx-sim grid`: agent 0's encoded sensor grid at `[x, y, heading in
/// degrees]`, as a picture.
fn grid(
    scen: &GenArgs,
    map: Option<PathBuf>,
    [x, y, heading]: [f32; 3],
    png: &Path,
    cell_px: u32,
    preset: PresetArgs,
) -> anyhow::Result<()> {
    let map = match map {
        Some(p) => MapFile::load(&p)?,
        None => MapFile::generate(&scen.config())?,
    };
    println!("{}", map.summary());
    let n = map.starts.len();
    let mut w = lcx_sim::World::new(map, preset.world());
    w.add_agent(Pose {
        x,
        y,
        theta: heading.to_radians(),
    });
    for k in 1..n {
        let p = w.start_pose(k);
        w.add_agent(p);
    }
    let scan = w.scan(0);
    println!(
        "scan at ({x}, {y}, {heading} deg): {} landmarks ({} in sight: {:?}), {} agents, {} boxes",
        scan.landmarks.len(),
        scan.visible_ids().len(),
        scan.visible_ids(),
        scan.agents.len(),
        scan.obstacles.len()
    );
    let mut obs = vec![0.0; lcx_proto::sensor::OBS_LEN];
    preset.encoder.encode_into(&scan, |_| false, &mut obs);
    lcx_sim::render::render_observation_png(&obs, preset.encoder, png, cell_px)?;
    Ok(())
}

/// `lcx-sim serve`: the map, the server's settings, then serving on one
/// thread until a shutdown signal.
fn serve(mut args: ServeArgs) -> anyhow::Result<()> {
    args.check()?;
    let map = match &args.map {
        Some(p) => MapFile::load(p)?,
        None => {
            args.scen.starts = args.scen.starts.max(args.agents);
            MapFile::generate(&args.scen.config())?
        }
    };
    tracing::info!("{}", map.summary());
    let cfg = server_config(&args)?;
    // One thread: the world is one mutex, and the acts of a tick wake one
    // another; across threads each wake cost a futex round trip.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(serve_world(
        SimServer::new(map, cfg),
        &args.listen,
        args.socket.as_deref(),
    ))
}

fn server_config(args: &ServeArgs) -> anyhow::Result<ServerConfig> {
    let tokens = match &args.tokens {
        Some(path) => Some(Tokens::load(path).context("lcx-sim cannot use its --tokens")?),
        None => {
            tracing::warn!("no --tokens: any client may register and act for any agent");
            None
        }
    };
    Ok(ServerConfig {
        clock: args.clock,
        timeout: Duration::from_secs_f64(args.timeout),
        max_agents: args.agents,
        max_ticks: args.max_ticks,
        wait_for: args.wait_for,
        start_grace: Duration::from_secs(30),
        world: WorldConfig {
            solver_iterations: args.solver_iterations,
            ..args.preset.world()
        },
        tokens,
        limits: args.limits.limits(),
        radio: args.radio.settings()?,
    })
}

/// Serves `server` on TCP (and on a Unix socket when asked) until SIGINT,
/// SIGTERM or SIGHUP; removes the socket file on the way out.
async fn serve_world(server: SimServer, listen: &str, socket: Option<&Path>) -> anyhow::Result<()> {
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .with_context(|| format!("binding {listen}"))?;
    // bound before the address line: whoever reads it may connect to both
    let unix = socket.map(bind_unix).transpose()?;
    lcx_common::address::announce("lcx-sim", listener.local_addr()?);
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|stop| *stop).await;
    };
    let unix_task = unix.map(|l| {
        tokio::spawn(lcx_sim::server::run_unix(
            l,
            server.clone(),
            stopped(stop_rx.clone()),
        ))
    });
    tokio::spawn(async move {
        lcx_common::shutdown::signal().await;
        let _ = stop_tx.send(true);
    });
    let served = lcx_sim::server::run(listener, server, stopped(stop_rx)).await;
    if let Some(task) = unix_task {
        if served.is_err() {
            // no stop signal is coming: the TCP side failed
            task.abort();
        }
        match task.await {
            Ok(Err(e)) => tracing::warn!(error = %e, "the Unix socket server failed"),
            Err(e) if e.is_panic() => {
                tracing::warn!(error = %e, "the Unix socket server panicked")
            }
            Err(_) | Ok(Ok(())) => {}
        }
    }
    if let Some(path) = socket {
        let _ = std::fs::remove_file(path);
    }
    served?;
    Ok(())
}

/// Binds a Unix socket at `path`, replacing a stale socket file left by a
/// killed sim (any other kind of file is an error, not overwritten).
fn bind_unix(path: &Path) -> anyhow::Result<tokio::net::UnixListener> {
    use std::os::unix::fs::FileTypeExt;
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        anyhow::ensure!(
            meta.file_type().is_socket(),
            "--socket {}: the file exists and is not a socket",
            path.display()
        );
        std::fs::remove_file(path)
            .with_context(|| format!("removing the stale socket {}", path.display()))?;
    }
    tokio::net::UnixListener::bind(path)
        .with_context(|| format!("binding the Unix socket {}", path.display()))
}
