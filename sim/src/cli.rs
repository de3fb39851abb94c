//! The `lcx-sim` command line (feature `cli`): clap's argument structs for
//! `scenario`, `grid` and `serve`, and what each turns into
//! ([`ScenarioConfig`], [`WorldPreset`], [`Limits`], the radio's
//! settings: [`radio`]). Every numeric flag is checked where it is parsed
//! ([`ranges`]), with its range in `--help`.

use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand, ValueEnum};
use lcx_proto::drive::Drive;
use lcx_proto::grid_sensor::EncoderLayout;
use lcx_proto::preset::WorldPreset;

use crate::server::{Clock, Limits};
use crate::{LandmarkMode, ObstacleSpec, ScenarioConfig, WorldConfig};

pub mod radio;
pub mod ranges;

pub use radio::RadioArgs;

#[derive(Parser)]
#[command(
    name = "lcx-sim",
    version,
    about = "LCX world: scenarios, sensor grids, sim server"
)]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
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
        /// PNG pixels per metre, in (0, 20].
        #[arg(long, default_value_t = 3.0, allow_negative_numbers = true, value_parser = ranges::scale)]
        scale: f32,
    },
    /// Encode one agent's sensor grid at a pose and render it (heading up).
    Grid {
        #[command(flatten)]
        scen: GenArgs,
        /// Load this map file instead of generating one.
        #[arg(long)]
        map: Option<PathBuf>,
        /// Pose of agent 0: x, metres in the world frame, a finite number
        /// (the other agents stand at their start poses).
        #[arg(long, allow_hyphen_values = true, value_parser = ranges::finite)]
        x: f32,
        /// (with --x) y, metres in the world frame, a finite number.
        #[arg(long, allow_hyphen_values = true, value_parser = ranges::finite)]
        y: f32,
        /// Heading, degrees counter-clockwise from +x (a finite number).
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = ranges::finite)]
        heading: f32,
        /// Write the picture of the grid here.
        #[arg(long)]
        png: PathBuf,
        /// Pixels per cell, 1 to 64.
        #[arg(long, default_value_t = 16, allow_negative_numbers = true, value_parser = ranges::cell_px)]
        cell_px: u32,
        #[command(flatten)]
        preset: PresetArgs,
    },
    /// Serve one shared world over HTTP.
    Serve(ServeArgs),
}

#[derive(Args)]
pub struct ServeArgs {
    /// Load this map file (otherwise generate one from the scenario flags).
    #[arg(long)]
    pub map: Option<PathBuf>,
    #[command(flatten)]
    pub scen: GenArgs,
    /// `lockstep` (a tick when every live agent has acted) or `realtime`
    /// (50 Hz physics, a tick every 5 steps).
    #[arg(long, default_value_t = Clock::Lockstep)]
    pub clock: Clock,
    /// TCP address to serve on (port 0: any free port; the address line
    /// on stdout names it).
    #[arg(long, default_value = "127.0.0.1:7100", env = "LCX_SIM_LISTEN")]
    pub listen: String,
    /// Also serve the API on this Unix socket (agents on this machine:
    /// `lcx-agent --sim-socket PATH`); a stale socket file is replaced,
    /// and the file is removed on exit.
    #[arg(long, env = "LCX_SIM_SOCKET")]
    pub socket: Option<std::path::PathBuf>,
    /// Most agents that may register, 1 to 64.
    #[arg(long, default_value_t = 4, allow_negative_numbers = true, value_parser = ranges::agents)]
    pub agents: usize,
    /// Seconds of silence after which an agent counts as stopped, in
    /// (0, 86400].
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub timeout: f64,
    /// The world is done after this many decision ticks (1 or more).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::ticks)]
    pub max_ticks: Option<u64>,
    /// Rapier solver iterations, 1 to 100.
    #[arg(long, default_value_t = 4, allow_negative_numbers = true, value_parser = ranges::solver_iterations)]
    pub solver_iterations: usize,
    /// Lockstep: hold tick 0 until this many agents have registered (at
    /// most 30 s), so nobody gets a head start: 0 to 64 and at most
    /// --agents; 0 = no wait.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = ranges::wait_for)]
    pub wait_for: usize,
    /// Per-agent tokens, one `<agent id> <token>` line each (the server's
    /// tokens file): registering, acting and opening the act stream then
    /// need `Authorization: Bearer <token>`, and the token names the agent.
    /// Without it the sim is open: any client may register and act for any
    /// agent (a warning says so).
    #[arg(long, env = "LCX_SIM_TOKENS")]
    pub tokens: Option<PathBuf>,
    #[command(flatten)]
    pub limits: LimitArgs,
    #[command(flatten)]
    pub preset: PresetArgs,
    #[command(flatten)]
    pub radio: RadioArgs,
}

impl ServeArgs {
    /// The flags checked together: `--wait-for` no more than `--agents`
    /// (more could never register, and tick 0 would wait its 30 s); the
    /// radio's flags only with `--comms radio`.
    pub fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.wait_for <= self.agents,
            "--wait-for {} is more than the --agents {} that may register",
            self.wait_for,
            self.agents
        );
        self.radio.settings()?;
        Ok(())
    }
}

/// The connection limits and timeouts ([`Limits`]).
#[derive(Args)]
pub struct LimitArgs {
    /// Connections served at once on each listener, 1 to 1048576; more get
    /// a 503 and are closed. Two more per agent (`--agents`) are kept for
    /// registrations, acts and act streams. Keep the sum below `ulimit -n`.
    #[arg(long, default_value_t = Limits::default().max_connections,
          allow_negative_numbers = true, value_parser = ranges::connections)]
    pub max_connections: usize,
    /// Seconds a request head, or the next act on the stream, may take to
    /// arrive; also how long a kept-alive connection may stay idle. In
    /// (0, 86400].
    #[arg(long, default_value_t = Limits::default().head_timeout.as_secs_f64(),
          allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub head_timeout: f64,
    /// Seconds a request body may take to arrive (then 408), in (0, 86400].
    #[arg(long, default_value_t = Limits::default().body_timeout.as_secs_f64(),
          allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub body_timeout: f64,
    /// Seconds a client may take nothing of what it is sent before its
    /// connection is closed, in (0, 86400].
    #[arg(long, default_value_t = Limits::default().write_timeout.as_secs_f64(),
          allow_negative_numbers = true, value_parser = ranges::seconds)]
    pub write_timeout: f64,
}

impl LimitArgs {
    /// The limits (each value was checked when it was parsed).
    pub fn limits(&self) -> Limits {
        Limits {
            max_connections: self.max_connections,
            head_timeout: Duration::from_secs_f64(self.head_timeout),
            body_timeout: Duration::from_secs_f64(self.body_timeout),
            write_timeout: Duration::from_secs_f64(self.write_timeout),
            ..Limits::default()
        }
    }
}

/// The world's preset ([`WorldPreset`]) on the command line: how actions
/// move robots and which grid layout the agents encode (the sim tells each
/// agent both when it registers). The defaults are [`WorldPreset::default`].
#[derive(Args, Clone, Copy)]
pub struct PresetArgs {
    /// `unity` (the authors' Unity rigid body, about 33 m/s) or `bounded`
    /// (a 2 m/s velocity command, realistic robots).
    #[arg(long, default_value_t = WorldPreset::default().drive)]
    pub drive: Drive,
    /// `gridsensor` (ML-Agents' GridSensor, the paper's) or `lcx` (row 0
    /// ahead, column 0 left, point landmarks, a 15 m disk).
    #[arg(long, default_value_t = WorldPreset::default().encoder)]
    pub encoder: EncoderLayout,
}

impl PresetArgs {
    pub fn preset(self) -> WorldPreset {
        WorldPreset {
            drive: self.drive,
            encoder: self.encoder,
        }
    }

    pub fn world(self) -> WorldConfig {
        WorldConfig::with_preset(self.preset())
    }
}

/// Landmark placement on the command line ([`LandmarkMode`]).
#[derive(ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
pub enum ModeArg {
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

/// The scenario flags ([`ScenarioConfig`]).
#[derive(Args, Clone)]
pub struct GenArgs {
    /// Seed of the map (obstacles and destruction are separate streams of
    /// it), 0 to 18446744073709551615.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = ranges::seed)]
    pub seed: u64,
    /// Number of obstacles, 0 to 200 (the world places as many as fit
    /// without overlap, and warns when it places fewer).
    #[arg(long, default_value_t = 0, conflicts_with = "occupancy",
          allow_negative_numbers = true, value_parser = ranges::obstacles)]
    pub obstacles: usize,
    /// Target obstacle occupancy instead of a count: a fraction of the
    /// arena in [0, 0.9), e.g. 0.227.
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::occupancy)]
    pub occupancy: Option<f32>,
    /// Landmark destruction probability p_l, in [0, 1].
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = ranges::probability)]
    pub destroy: f32,
    /// Landmark placement.
    #[arg(long, value_enum, default_value_t = ModeArg::from(LandmarkMode::default()))]
    pub mode: ModeArg,
    /// Footprint radii B, comma separated, each 1 m or more.
    #[arg(long, default_value = "20,23,15", value_delimiter = ',',
          allow_negative_numbers = true, value_parser = ranges::footprint)]
    pub footprints: Vec<f32>,
    /// Start poses to generate, 1 to 64.
    #[arg(long = "starts", default_value_t = 4, allow_negative_numbers = true, value_parser = ranges::agents)]
    pub starts: usize,
}

impl GenArgs {
    pub fn config(&self) -> ScenarioConfig {
        ScenarioConfig {
            seed: self.seed,
            obstacles: match self.occupancy {
                Some(f) => ObstacleSpec::Occupancy(f),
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
