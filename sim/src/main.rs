//! `lcx-sim`: generate scenarios, render an agent's sensor grid, serve the
//! world over HTTP.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Parser, Subcommand, ValueEnum};
use lcx_common::tokens::Tokens;
use lcx_proto::drive::Drive;
use lcx_proto::grid_sensor::EncoderLayout;
use lcx_proto::preset::WorldPreset;
use lcx_proto::sim_api::Pose;
use lcx_sim::server::{Clock, Limits, ServerConfig, SimServer};
use lcx_sim::{LandmarkMode, MapFile, ObstacleSpec, ScenarioConfig, WorldConfig};

#[derive(Parser)]
#[command(
    name = "lcx-sim",
    version,
    about = "LCX world: scenarios, sensor grids, sim server"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Generate a map file (and optionally a PNG) from a seed.
    Scenario {
        #[command(flatten)]
        scen: GenArgs,
        /// Write the map JSON here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Render the map to this PNG.
        #[arg(long)]
        png: Option<PathBuf>,
        /// PNG pixels per metre.
        #[arg(long, default_value_t = 3.0)]
        scale: f32,
    },
    /// Encode one agent's sensor grid at a pose and render it (heading up).
    Grid {
        #[command(flatten)]
        scen: GenArgs,
        /// Load this map file instead of generating one.
        #[arg(long)]
        map: Option<PathBuf>,
        /// Pose of agent 0 (the other agents stand at their start poses).
        #[arg(long, allow_hyphen_values = true)]
        x: f32,
        /// (with --x) metres, world frame.
        #[arg(long, allow_hyphen_values = true)]
        y: f32,
        /// Heading, degrees counter-clockwise from +x.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        heading: f32,
        /// Write the picture of the grid here.
        #[arg(long)]
        png: PathBuf,
        /// Pixels per cell.
        #[arg(long, default_value_t = 16)]
        cell_px: u32,
        #[command(flatten)]
        preset: PresetArgs,
    },
    /// Serve one shared world over HTTP.
    Serve(ServeArgs),
}

#[derive(Args)]
struct ServeArgs {
    /// Load this map file (otherwise generate one from the scenario flags).
    #[arg(long)]
    map: Option<PathBuf>,
    #[command(flatten)]
    scen: GenArgs,
    /// `lockstep` (a tick when every live agent has acted) or `realtime`
    /// (50 Hz physics, a tick every 5 steps).
    #[arg(long, default_value_t = Clock::Lockstep)]
    clock: Clock,
    /// TCP address to serve on (port 0: any free port; the address line
    /// on stdout names it).
    #[arg(long, default_value = "127.0.0.1:7100", env = "LCX_SIM_LISTEN")]
    listen: String,
    /// Also serve the API on this Unix socket (agents on this machine:
    /// `lcx-agent --sim-socket PATH`); a stale socket file is replaced,
    /// and the file is removed on exit.
    #[arg(long, env = "LCX_SIM_SOCKET")]
    socket: Option<std::path::PathBuf>,
    /// Most agents that may register.
    #[arg(long, default_value_t = 4)]
    agents: usize,
    /// Seconds of silence after which an agent counts as stopped.
    #[arg(long, default_value_t = 2.0)]
    timeout: f64,
    /// The world is done after this many decision ticks.
    #[arg(long)]
    max_ticks: Option<u64>,
    /// Rapier solver iterations.
    #[arg(long, default_value_t = 4)]
    solver_iterations: usize,
    /// Lockstep: hold tick 0 until this many agents have registered (at
    /// most 30 s), so nobody gets a head start. 0 = no wait.
    #[arg(long, default_value_t = 0)]
    wait_for: usize,
    /// Per-agent tokens, one `<agent id> <token>` line each (the server's
    /// tokens file): registering, acting and opening the act stream then
    /// need `Authorization: Bearer <token>`, and the token names the agent.
    /// Without it the sim is open: any client may register and act for any
    /// agent (a warning says so).
    #[arg(long, env = "LCX_SIM_TOKENS")]
    tokens: Option<PathBuf>,
    #[command(flatten)]
    limits: LimitArgs,
    #[command(flatten)]
    preset: PresetArgs,
}

/// The connection limits and timeouts ([`Limits`]).
#[derive(Args)]
struct LimitArgs {
    /// Connections served at once on each listener; more get a 503 and are
    /// closed. Two more per agent (`--agents`) are kept for registrations,
    /// acts and act streams. Keep the sum below `ulimit -n`.
    #[arg(long, default_value_t = Limits::default().max_connections)]
    max_connections: usize,
    /// Seconds a request head, or the next act on the stream, may take to
    /// arrive; also how long a kept-alive connection may stay idle.
    #[arg(long, default_value_t = Limits::default().head_timeout.as_secs_f64())]
    head_timeout: f64,
    /// Seconds a request body may take to arrive (then 408).
    #[arg(long, default_value_t = Limits::default().body_timeout.as_secs_f64())]
    body_timeout: f64,
    /// Seconds a client may take nothing of what it is sent before its
    /// connection is closed.
    #[arg(long, default_value_t = Limits::default().write_timeout.as_secs_f64())]
    write_timeout: f64,
}

impl LimitArgs {
    fn limits(&self) -> anyhow::Result<Limits> {
        anyhow::ensure!(
            self.max_connections > 0,
            "--max-connections must be positive"
        );
        Ok(Limits {
            max_connections: self.max_connections,
            head_timeout: seconds(self.head_timeout, "--head-timeout")?,
            body_timeout: seconds(self.body_timeout, "--body-timeout")?,
            write_timeout: seconds(self.write_timeout, "--write-timeout")?,
            ..Limits::default()
        })
    }
}

/// A positive, finite number of seconds given as `flag`.
fn seconds(secs: f64, flag: &str) -> anyhow::Result<Duration> {
    anyhow::ensure!(
        secs > 0.0 && secs.is_finite(),
        "{flag} must be a positive number of seconds"
    );
    Ok(Duration::from_secs_f64(secs))
}

/// The world's preset ([`WorldPreset`]) on the command line: how actions
/// move robots and which grid layout the agents encode (the sim tells each
/// agent both when it registers). The defaults are [`WorldPreset::default`].
#[derive(Args, Clone, Copy)]
struct PresetArgs {
    /// `unity` (the authors' Unity rigid body, about 33 m/s) or `bounded`
    /// (a 2 m/s velocity command, realistic robots).
    #[arg(long, default_value_t = WorldPreset::default().drive)]
    drive: Drive,
    /// `gridsensor` (ML-Agents' GridSensor, the paper's) or `lcx` (row 0
    /// ahead, column 0 left, point landmarks, a 15 m disk).
    #[arg(long, default_value_t = WorldPreset::default().encoder)]
    encoder: EncoderLayout,
}

impl PresetArgs {
    fn preset(self) -> WorldPreset {
        WorldPreset {
            drive: self.drive,
            encoder: self.encoder,
        }
    }

    fn world(self) -> WorldConfig {
        WorldConfig::with_preset(self.preset())
    }
}

/// Landmark placement on the command line ([`LandmarkMode`]).
#[derive(ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
enum ModeArg {
    /// The papers' LPA: a grid point gets a landmark only when no landmark
    /// within the footprint radius is visible from it.
    Lpa,
    /// A landmark on every free grid point of every footprint (what the
    /// authors' Unity code produces).
    GridUnion,
}

impl From<LandmarkMode> for ModeArg {
    fn from(m: LandmarkMode) -> Self {
        match m {
            LandmarkMode::Lpa => ModeArg::Lpa,
            LandmarkMode::GridUnion => ModeArg::GridUnion,
        }
    }
}

impl From<ModeArg> for LandmarkMode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Lpa => LandmarkMode::Lpa,
            ModeArg::GridUnion => LandmarkMode::GridUnion,
        }
    }
}

#[derive(Args, Clone)]
struct GenArgs {
    /// Seed of the map (obstacles and destruction are separate streams of it).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of obstacles.
    #[arg(long, default_value_t = 0, conflicts_with = "occupancy")]
    obstacles: usize,
    /// Target obstacle occupancy: a fraction of the arena (0.227) or, above 1, a percentage (22.7).
    #[arg(long)]
    occupancy: Option<f32>,
    /// Landmark destruction probability p_l.
    #[arg(long, default_value_t = 0.0)]
    destroy: f32,
    /// Landmark placement.
    #[arg(long, value_enum, default_value_t = ModeArg::from(LandmarkMode::default()))]
    mode: ModeArg,
    /// Footprint radii B, comma separated.
    #[arg(long, default_value = "20,23,15", value_delimiter = ',')]
    footprints: Vec<f32>,
    /// Start poses to generate.
    #[arg(long = "starts", default_value_t = 4)]
    starts: usize,
}

impl GenArgs {
    fn config(&self) -> ScenarioConfig {
        ScenarioConfig {
            seed: self.seed,
            obstacles: match self.occupancy {
                Some(f) => ObstacleSpec::Occupancy(if f > 1.0 { f / 100.0 } else { f }),
                None => ObstacleSpec::Count(self.obstacles),
            },
            landmark_mode: self.mode.into(),
            footprints: self.footprints.clone(),
            destroy: self.destroy,
            agents: self.starts,
            ..Default::default()
        }
    }
}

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
        timeout: seconds(args.timeout, "--timeout")?,
        max_agents: args.agents,
        max_ticks: args.max_ticks,
        wait_for: args.wait_for,
        start_grace: Duration::from_secs(30),
        world: WorldConfig {
            solver_iterations: args.solver_iterations,
            ..args.preset.world()
        },
        tokens,
        limits: args.limits.limits()?,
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
