//! What one run is told: [`RunSettings`], a plain struct that `lcx up`,
//! `lcx bench` and `lcx soak` fill (the command lines in [`crate::cli`] are
//! one way to fill it), and the typed values inside it.

use std::fmt;
use std::path::{Path, PathBuf};

use lcx_common::child::CpuList;
use lcx_proto::faults_api::FaultConfig;
use lcx_proto::preset::WorldPreset;
use lcx_proto::radio::RadioSettings;
use lcx_proto::sim_api::Clock;

/// Where the shipped policy lies, relative to the repository root (the
/// launcher's working folder in every documented command).
pub const SHIPPED_POLICY: &str = "models/policy.onnx";

/// Sim ticks with no new observation after which a run gives up: 1,000 s
/// of robot time, a few seconds of a lockstep run. A team still exploring
/// observes far more often (the baselines and the shipped policy at least
/// once every few hundred ticks).
pub const STALL_TICKS: u64 = 10_000;

/// Why `lcca` cannot run under `--comms radio`.
pub const LCCA_UNDER_RADIO: &str = "lcca plans on the server, which --comms radio puts out of reach: \
                                    use --policy learned or greedy";

/// Everything one run needs to know. `Default` is `lcx up` with no flags,
/// except the policy: [`PolicyChoice::default_for`] picks that.
#[derive(Debug, Clone)]
pub struct RunSettings {
    /// What the agents run.
    pub policy: PolicyChoice,
    /// Use the sampled outputs of an ONNX policy instead of the most likely.
    pub stochastic: bool,
    /// Agents decide at every tick instead of holding a command over
    /// several ticks in one request (same behaviour, more requests).
    pub no_hold: bool,
    /// How the agents reach the sim.
    pub sim_transport: Transport,
    /// The world's seed.
    pub seed: u64,
    /// How many obstacles the world has.
    pub obstacles: Obstacles,
    /// Landmark destruction probability p_l.
    pub destroy: f64,
    /// Agents at the start.
    pub agents: u32,
    /// Sim registrations beyond `agents`, for robots that replace dead ones.
    pub spare_agents: u32,
    /// Lockstep (as fast as the CPUs allow) or realtime (50 Hz).
    pub clock: Clock,
    /// The run stops once the server holds this many observations.
    pub observations: u64,
    /// The run also stops after this many sim decision ticks.
    pub ticks: Option<u64>,
    /// The run fails after this many seconds of wall time.
    pub max_seconds: u64,
    /// The run fails once this many sim ticks pass with no new observation
    /// (`None`: it waits for the target, the tick limit or the time limit).
    pub stall_ticks: Option<u64>,
    /// Folder holding lcx-server, lcx-sim, lcx-agent and lcx-faults
    /// (`None`: next to the running `lcx`).
    pub bin_dir: Option<PathBuf>,
    /// The CPUs every process of the run may use (`None`: any).
    pub cpus: Option<CpuList>,
    /// What the run shows while it goes.
    pub progress: Progress,
    /// Print the live viewer's URL.
    pub viewer: bool,
    /// A fault proxy between the agents and the server, with this setting.
    pub faults: Option<FaultConfig>,
    /// Start the server again when it dies mid-run.
    pub restart_server: bool,
    /// Every agent writes its observation log (`agent-N.jsonl`), its
    /// acknowledgements (`agent-N.acks.jsonl`) and its replica
    /// (`agent-N.replica.json`) into the run folder, and flushes for up to
    /// 30 s at the end: what `lcx soak` checks its books against.
    pub agent_records: bool,
    /// The world's drive and encoder layout.
    pub preset: WorldPreset,
    /// `Some`: `--comms radio` with this radio (robots reach each other
    /// and the server only within range); `None`: global comms.
    pub radio: Option<RadioSettings>,
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            policy: PolicyChoice::default_for(Path::new("")),
            stochastic: false,
            no_hold: false,
            sim_transport: Transport::Unix,
            seed: 1,
            obstacles: Obstacles::Count(10),
            destroy: 0.0,
            agents: 4,
            spare_agents: 0,
            clock: Clock::Lockstep,
            observations: 1500,
            ticks: None,
            max_seconds: 1800,
            stall_ticks: Some(STALL_TICKS),
            bin_dir: None,
            cpus: None,
            progress: Progress::Bar,
            viewer: false,
            faults: None,
            restart_server: false,
            agent_records: false,
            preset: WorldPreset::default(),
            radio: None,
        }
    }
}

/// How many obstacles a world has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Obstacles {
    /// Exactly this many.
    Count(u32),
    /// As many as it takes to cover this fraction of the arena.
    Occupancy(f64),
}

/// What a run shows while it goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// A progress bar, then the summary table.
    Bar,
    /// A log line every few seconds, then the summary table.
    Lines,
    /// Nothing (a run inside `lcx bench`).
    Silent,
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

/// A policy as a user names it: an ONNX file, `lcca`, `greedy`, or
/// `learned`, the shipped model.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PolicyChoice {
    /// An ONNX model file; `label` names it in tables and folders.
    Onnx { path: PathBuf, label: String },
    /// The LCCA frontier baseline.
    Lcca,
    /// The greedy baseline.
    Greedy,
}

/// Why a policy name cannot be run.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PolicyError {
    #[error("policy file {} does not exist", .0.display())]
    MissingFile(PathBuf),
    #[error("unknown policy {0:?}: use learned, lcca, greedy or the path of an .onnx file")]
    Unknown(String),
}

impl PolicyChoice {
    /// The shipped model under `root` when it exists, else LCCA.
    pub fn default_for(root: &Path) -> Self {
        let shipped = root.join(SHIPPED_POLICY);
        if shipped.exists() {
            Self::learned(shipped)
        } else {
            Self::Lcca
        }
    }

    /// Parses a name: `lcca`, `greedy`, `learned` (the shipped model under
    /// `root`) or a path ending in `.onnx`, which must exist.
    pub fn parse(name: &str, root: &Path) -> Result<Self, PolicyError> {
        match name {
            "lcca" => Ok(Self::Lcca),
            "greedy" => Ok(Self::Greedy),
            "learned" => {
                let path = root.join(SHIPPED_POLICY);
                if path.exists() {
                    Ok(Self::learned(path))
                } else {
                    Err(PolicyError::MissingFile(path))
                }
            }
            path if path.ends_with(".onnx") => {
                let path = PathBuf::from(path);
                if !path.exists() {
                    return Err(PolicyError::MissingFile(path));
                }
                let label = path
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("onnx")
                    .to_owned();
                Ok(Self::Onnx { path, label })
            }
            other => Err(PolicyError::Unknown(other.to_owned())),
        }
    }

    fn learned(path: PathBuf) -> Self {
        Self::Onnx {
            path,
            label: "learned".into(),
        }
    }

    /// The name in tables and in a sweep's folders.
    pub fn label(&self) -> &str {
        match self {
            Self::Onnx { label, .. } => label,
            Self::Lcca => "lcca",
            Self::Greedy => "greedy",
        }
    }

    /// What `lcx-agent --policy` takes.
    pub fn agent_arg(&self) -> String {
        match self {
            Self::Onnx { path, .. } => path.display().to_string(),
            Self::Lcca => "lcca".into(),
            Self::Greedy => "greedy".into(),
        }
    }

    /// The short name in a run's title and summary table: the file name of
    /// a model, else the baseline's name.
    pub fn short_name(&self) -> String {
        match self {
            Self::Onnx { path, .. } => path
                .file_name()
                .and_then(|s| s.to_str())
                .map_or_else(|| path.display().to_string(), str::to_owned),
            other => other.label().to_owned(),
        }
    }
}

impl fmt::Display for PolicyChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.agent_arg())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_names_parse_to_one_choice_each() {
        let root = tempfile::tempdir().unwrap();
        assert_eq!(
            PolicyChoice::parse("lcca", root.path()),
            Ok(PolicyChoice::Lcca)
        );
        assert_eq!(
            PolicyChoice::parse("greedy", root.path()),
            Ok(PolicyChoice::Greedy)
        );
        assert_eq!(PolicyChoice::default_for(root.path()), PolicyChoice::Lcca);
        let shipped = root.path().join(SHIPPED_POLICY);
        assert_eq!(
            PolicyChoice::parse("learned", root.path()),
            Err(PolicyError::MissingFile(shipped.clone()))
        );
        std::fs::create_dir_all(shipped.parent().unwrap()).unwrap();
        std::fs::write(&shipped, b"onnx").unwrap();
        let learned = PolicyChoice::parse("learned", root.path()).unwrap();
        assert_eq!(learned.label(), "learned");
        assert_eq!(learned.agent_arg(), shipped.display().to_string());
        assert_eq!(learned.short_name(), "policy.onnx");
        assert_eq!(PolicyChoice::default_for(root.path()), learned);
        let file = shipped.display().to_string();
        let named = PolicyChoice::parse(&file, root.path()).unwrap();
        assert_eq!(named.label(), "policy");
        let missing = root.path().join("nope.onnx").display().to_string();
        assert!(matches!(
            PolicyChoice::parse(&missing, root.path()),
            Err(PolicyError::MissingFile(_))
        ));
        assert_eq!(
            PolicyChoice::parse("dense", root.path()),
            Err(PolicyError::Unknown("dense".into()))
        );
    }
}
