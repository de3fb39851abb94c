//! LCX simulation: the rapier2d world, LPA landmarks, scenarios, the sim
//! server (`lcx-sim serve`) and the batched training environment.
//!
//! - [`scenario`]: [`ScenarioConfig`] -> [`MapFile`] (JSON load/save, PNG).
//! - [`world`]: one physical [`World`] with agents, contacts and scans.
//! - [`mod@env`]: [`BatchedEnv`], M worlds x N agents, rewards of docs/design.md#7-reward.
//! - [`curriculum`]: the three-stage [`Curriculum`] of docs/design.md#8-curriculum.
//! - [`server`] (feature `server`): the HTTP sim server (`server::app`,
//!   `server::run`).
//! - [`render`] (feature `render`): PNG pictures of a map and of an encoded
//!   observation.
//! - [`cli`] (feature `cli`): the `lcx-sim` command line, every numeric
//!   flag checked where it is parsed.
//!
//! Features, in the manner of rapier: `server` (axum, tokio), `render`
//! (plotters) and `cli` (the `lcx-sim` binary: both, plus clap), all on by
//! default. The Python bindings build with none of them: the world, the
//! scenarios and the batched environment need neither a runtime nor a
//! plotting library.
//!
//! The reference is `docs/sim.md`.

#[cfg(feature = "cli")]
pub mod cli;
pub mod curriculum;
pub mod env;
pub mod geom;
#[cfg(feature = "render")]
pub mod render;
pub mod scenario;
#[cfg(feature = "server")]
pub mod server;
pub mod world;

pub use curriculum::{Curriculum, CurriculumConfig, StageParams};
pub use env::{AgentAction, BatchedEnv, EnvConfig, RewardConfig, WorldInfo};
pub use scenario::{LandmarkMode, MapFile, ObstacleSpec, ScenarioConfig};
pub use world::{World, WorldConfig};

/// Errors of the sim library.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("invalid map: {0}")]
    Map(String),
    #[error("{} is not a map file", path.display())]
    MapParse {
        path: std::path::PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("cannot encode the map as JSON")]
    MapEncode(#[source] serde_json::Error),
    #[error("cannot read {}", path.display())]
    Read {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {}", path.display())]
    Write {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start {threads} environment threads")]
    ThreadPool {
        threads: usize,
        #[source]
        source: rayon::ThreadPoolBuildError,
    },
    /// A plotting failure (plotters' error type is generic over the
    /// backend, so it is boxed).
    #[error("cannot draw {}", path.display())]
    Render {
        path: std::path::PathBuf,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("an observation has {} floats, got {got}", lcx_proto::sensor::OBS_LEN)]
    ObservationLength { got: usize },
    #[error("the landmark complex refused the change")]
    Complex(#[from] lcx_proto::complex::ComplexError),
}
