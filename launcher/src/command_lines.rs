//! The command lines of a run's children, built in one place from typed
//! settings: each flag name appears once here, next to the value it carries,
//! so a renamed flag breaks one function, not a sweep.

use std::path::{Path, PathBuf};

use lcx_proto::agent_api::SimTransport;
use lcx_proto::drive::Drive;
use lcx_proto::grid_sensor::EncoderLayout;
use lcx_proto::sim_api::Clock;

/// The world's preset, given to the sim (which tells the agents): how
/// actions move robots and the grid layout policies read. On the command
/// line the defaults are the paper's (docs/design.md#3-world); `Default`
/// is what a summary without the field means, the `bounded` preset that
/// runs had before there was a choice.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, clap::Args, serde::Serialize, serde::Deserialize,
)]
pub struct WorldPreset {
    /// `unity` (the authors' Unity rigid body, about 33 m/s) or `bounded`
    /// (a 2 m/s velocity command: realistic robots).
    #[arg(long, default_value_t = Drive::Unity)]
    pub drive: Drive,
    /// `gridsensor` (ML-Agents' GridSensor, the paper's) or `lcx` (the
    /// layout before issue 12).
    #[arg(long, default_value_t = EncoderLayout::GridSensor)]
    pub encoder: EncoderLayout,
}

impl WorldPreset {
    /// `--drive D --encoder E` for `lcx-sim serve`.
    pub fn sim_args(&self) -> [String; 4] {
        [
            "--drive".into(),
            self.drive.to_string(),
            "--encoder".into(),
            self.encoder.to_string(),
        ]
    }
}

/// `lcx-server` on `listen` (`127.0.0.1:0` for an ephemeral port) with its
/// database at `db`, taking writes only with the agents' `tokens`.
pub fn server(db: &Path, listen: &str, tokens: &Path) -> Vec<String> {
    vec![
        "--listen".into(),
        listen.into(),
        "--db".into(),
        db.display().to_string(),
        "--tokens".into(),
        tokens.display().to_string(),
    ]
}

/// `lcx-faults` on an ephemeral loopback port in front of `upstream`
/// (`host:port`), its control API on another.
pub fn faults(upstream: &str, spec: &str, seed: u64) -> Vec<String> {
    vec![
        "--listen".into(),
        "127.0.0.1:0".into(),
        "--upstream".into(),
        upstream.into(),
        "--faults".into(),
        spec.into(),
        "--control".into(),
        "127.0.0.1:0".into(),
        "--seed".into(),
        seed.to_string(),
    ]
}

/// How a run's agents reach the sim.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// The act stream (a WebSocket) on a Unix socket of the sim: the fastest.
    Unix,
    /// The act stream on the sim's TCP port.
    Ws,
    /// One HTTP request per act.
    Http,
}

/// What the sim and the agents of one run are told.
pub struct SimPlan {
    pub clock: Clock,
    pub agents: u32,
    /// Registrations allowed beyond `agents` (robots replacing dead ones).
    pub spare_slots: u32,
    pub seed: u64,
    pub destroy: f64,
    /// A target occupancy, else an obstacle count.
    pub occupancy: Option<f64>,
    pub obstacles: u32,
    /// The sim's Unix socket, when the agents' act streams use one.
    pub socket: Option<PathBuf>,
    pub transport: Transport,
    pub stochastic: bool,
    pub no_hold: bool,
    pub preset: WorldPreset,
}

impl SimPlan {
    /// `lcx-sim serve ...`: as many start poses and registrations as agents,
    /// tick 0 held until all have registered.
    pub fn sim_args(&self) -> Vec<String> {
        let agents = self.agents.to_string();
        let mut argv: Vec<String> = vec![
            "serve".into(),
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--clock".into(),
            self.clock.to_string(),
            "--agents".into(),
            (self.agents + self.spare_slots).to_string(),
            "--wait-for".into(),
            agents.clone(),
            "--seed".into(),
            self.seed.to_string(),
            "--destroy".into(),
            self.destroy.to_string(),
            "--starts".into(),
            agents,
        ];
        match self.occupancy {
            Some(o) => argv.extend(["--occupancy".into(), o.to_string()]),
            None => argv.extend(["--obstacles".into(), self.obstacles.to_string()]),
        }
        if let Some(path) = &self.socket {
            argv.extend(["--socket".into(), path.display().to_string()]);
        }
        argv.extend(self.preset.sim_args());
        argv
    }

    /// `lcx-agent ...` for agent `i`: its name, the run's seed, its token
    /// from `tokens` by the id the sim gives it.
    pub fn agent_args(
        &self,
        i: u32,
        sim_url: &str,
        server_url: &str,
        policy: &str,
        tokens: &Path,
    ) -> Vec<String> {
        let mut argv: Vec<String> = vec![
            "--tokens-file".into(),
            tokens.display().to_string(),
            "--sim".into(),
            sim_url.into(),
            "--server".into(),
            server_url.into(),
            "--policy".into(),
            policy.into(),
            // the same for every agent: each adds its id (the sim's
            // registration order), so no start-up race decides who draws what
            "--seed".into(),
            (self.seed * 1000).to_string(),
            "--name".into(),
            format!("agent-{i}"),
        ];
        if self.stochastic {
            argv.push("--stochastic".into());
        }
        if self.no_hold {
            argv.push("--no-hold".into());
        }
        let transport = match self.transport {
            Transport::Http if self.socket.is_none() => SimTransport::Http,
            Transport::Http | Transport::Ws | Transport::Unix => SimTransport::Ws,
        };
        argv.extend(["--sim-transport".into(), transport.to_string()]);
        if let Some(path) = &self.socket {
            argv.extend(["--sim-socket".into(), path.display().to_string()]);
        }
        argv
    }
}
