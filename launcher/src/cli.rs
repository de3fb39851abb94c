//! The `lcx` command line: clap's argument structs for `up`, `bench` and
//! `soak`, each turned into the library's plain settings
//! ([`RunSettings`], [`BenchSettings`], [`SoakSettings`]). This module is
//! the launcher library's one use of clap.

use std::path::{Path, PathBuf};

use lcx_common::child::CpuList;
use lcx_proto::drive::Drive;
use lcx_proto::faults_api::FaultConfig;
use lcx_proto::grid_sensor::EncoderLayout;
use lcx_proto::preset::WorldPreset;
use lcx_proto::sim_api::Clock;

use crate::bench::radio::{self as range_sweep, RangeSweep};
use crate::bench::{BenchSettings, Sweep};
use crate::ranges::{self, MAX_AGENTS, MAX_OBSTACLES, MAX_SEED};
use crate::settings::{
    LCCA_UNDER_RADIO, Obstacles, PolicyChoice, PolicyError, Progress, RunSettings, STALL_TICKS,
    Transport,
};
use crate::soak::SoakSettings;

mod radio;

pub use radio::RadioArgs;

/// A command line whose flags are each in range but do not make one run.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("{0}")]
    Radio(String),
}

/// `--drive` and `--encoder`: the world's preset, defaulting to
/// [`WorldPreset::default`] (the paper's).
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct PresetArgs {
    /// `unity` (the authors' Unity rigid body, about 33 m/s) or `bounded`
    /// (a 2 m/s velocity command: realistic robots).
    #[arg(long, default_value_t = WorldPreset::default().drive)]
    pub drive: Drive,
    /// `gridsensor` (ML-Agents' GridSensor, the paper's) or `lcx` (row 0
    /// ahead, column 0 left, point landmarks, a 15 m disk).
    #[arg(long, default_value_t = WorldPreset::default().encoder)]
    pub encoder: EncoderLayout,
}

impl From<PresetArgs> for WorldPreset {
    fn from(a: PresetArgs) -> Self {
        WorldPreset {
            drive: a.drive,
            encoder: a.encoder,
        }
    }
}

/// Everything `lcx up` can be told.
#[derive(Debug, Clone, clap::Args)]
pub struct UpArgs {
    /// Policy: an ONNX file, `lcca`, `greedy` or `learned` (the shipped
    /// models/policy.onnx; the default when it exists, else `lcca`).
    #[arg(long)]
    pub policy: Option<String>,
    /// Use the sampled outputs of an ONNX policy.
    #[arg(long)]
    pub stochastic: bool,
    /// Agents decide at every tick, even where the policy could hold its
    /// command over several ticks in one request (same behaviour, more requests).
    #[arg(long)]
    pub no_hold: bool,
    /// How agents send acts to the sim: `unix` (one WebSocket each, on a
    /// Unix socket of the sim), `ws` (the same on its TCP port) or `http` (a
    /// request per act). The last two are slower; for comparisons.
    #[arg(long, value_enum, default_value_t = Transport::Unix)]
    pub sim_transport: Transport,
    /// Map seed (0 to 18446744073709550).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1, value_parser = clap::value_parser!(u64).range(..=MAX_SEED))]
    pub seed: u64,
    /// Number of obstacles (0 to 200; the world places as many as fit
    /// without overlap, and summary.json says how many it placed).
    #[arg(long, default_value_t = 10, conflicts_with = "occupancy",
          value_parser = clap::value_parser!(u32).range(..=i64::from(MAX_OBSTACLES)))]
    pub obstacles: u32,
    /// Target obstacle occupancy instead of a count: a fraction of the
    /// arena in (0, 0.9), e.g. 0.227.
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::occupancy)]
    pub occupancy: Option<f64>,
    /// Landmark destruction probability p_l, in [0, 1].
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = ranges::probability)]
    pub destroy: f64,
    /// Number of agents (1 to 64).
    #[arg(long, allow_negative_numbers = true, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_AGENTS)))]
    pub agents: u32,
    /// lockstep (as fast as the CPUs allow) or realtime (50 Hz).
    #[arg(long, default_value_t = Clock::Lockstep)]
    pub clock: Clock,
    /// Stop once the server has received this many observations (1 or more).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1500, value_parser = clap::value_parser!(u64).range(1..))]
    pub observations: u64,
    /// Stop after this many sim decision ticks instead (or as well; 1 or more).
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(u64).range(1..))]
    pub ticks: Option<u64>,
    /// Give up after this many seconds of wall time (1 or more).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1800, value_parser = clap::value_parser!(u64).range(1..))]
    pub max_seconds: u64,
    /// Fail once this many sim ticks pass with no new observation (1 or
    /// more; 10,000 ticks are 1,000 s of robot time): a policy that stopped
    /// observing ends the run with a reason instead of at the time limit.
    #[arg(long, default_value_t = STALL_TICKS, allow_negative_numbers = true,
          value_parser = clap::value_parser!(u64).range(1..))]
    pub stall_ticks: u64,
    /// Output folder (default `runs/<unix time>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder holding lcx-server, lcx-sim, lcx-agent and lcx-faults (default:
    /// next to lcx).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Run server, sim and agents only on these CPUs, e.g. `0` or `0-1,4`
    /// (default: wherever the OS puts them). `lcx bench` gives each
    /// concurrent run its own.
    #[arg(long)]
    pub cpus: Option<CpuList>,
    /// No progress bar (logs a line every few seconds instead).
    #[arg(long)]
    pub quiet: bool,
    /// Print the URL of the live viewer (the server's `/viewer` page, drawing
    /// the sim's world) and keep it live while the run goes on.
    #[arg(long)]
    pub viewer: bool,
    /// Put a fault-injecting proxy (`lcx-faults`) between the agents and the
    /// server, e.g. `drop-req=0.3,drop-resp=0.3,delay=20ms,reset=0.05`
    /// (keys: drop-req, drop-resp, delay, jitter, reset, dup). It is turned
    /// off before the agents' final flush; its counters go in summary.json.
    #[arg(long)]
    pub faults: Option<FaultConfig>,
    /// When the server dies mid-run, start it again on the same database and
    /// address (the agents carry on by themselves) instead of failing the run.
    #[arg(long)]
    pub restart_server: bool,
    #[command(flatten)]
    pub preset: PresetArgs,
    #[command(flatten)]
    pub radio: RadioArgs,
}

impl UpArgs {
    /// The run's settings and its folder.
    pub fn settings(self) -> Result<(RunSettings, PathBuf), SettingsError> {
        let policy = match &self.policy {
            Some(name) => PolicyChoice::parse(name, Path::new(""))?,
            None => PolicyChoice::default_for(Path::new("")),
        };
        let (_, radio) = self.radio.settings().map_err(SettingsError::Radio)?;
        if radio.is_some() && policy == PolicyChoice::Lcca {
            return Err(SettingsError::Radio(LCCA_UNDER_RADIO.into()));
        }
        let settings = RunSettings {
            policy,
            stochastic: self.stochastic,
            no_hold: self.no_hold,
            sim_transport: self.sim_transport,
            seed: self.seed,
            obstacles: obstacles(self.occupancy, self.obstacles),
            destroy: self.destroy,
            agents: self.agents,
            clock: self.clock,
            observations: self.observations,
            ticks: self.ticks,
            max_seconds: self.max_seconds,
            stall_ticks: Some(self.stall_ticks),
            bin_dir: self.bin_dir,
            cpus: self.cpus,
            progress: if self.quiet {
                Progress::Lines
            } else {
                Progress::Bar
            },
            viewer: self.viewer,
            faults: self.faults,
            restart_server: self.restart_server,
            preset: self.preset.into(),
            radio,
            ..RunSettings::default()
        };
        let settings = radio_run_limits(settings);
        let out = self.out.unwrap_or_else(|| crate::up::default_out(""));
        Ok((settings, out))
    }
}

/// Ticks a radio run lasts when no `--ticks` is given: what the shipped
/// policy needs for 1500 observations with global comms, doubled.
pub const RADIO_RUN_TICKS: u64 = 8000;

/// A radio run ends at its tick limit ([`RADIO_RUN_TICKS`] unless
/// `--ticks` says otherwise) and not on a stall: the base may hear nothing
/// new for long while the robots explore out of its reach.
fn radio_run_limits(mut settings: RunSettings) -> RunSettings {
    if settings.radio.is_some() {
        settings.ticks = settings.ticks.or(Some(RADIO_RUN_TICKS));
        settings.stall_ticks = None;
    }
    settings
}

/// An occupancy when one is given, else a count.
fn obstacles(occupancy: Option<f64>, count: u32) -> Obstacles {
    occupancy.map_or(Obstacles::Count(count), Obstacles::Occupancy)
}

/// Flags of `lcx bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Results folder.
    #[arg(long, default_value = "results/sweep")]
    pub out: PathBuf,
    /// 2 seeds, 3 conditions (with --comms radio: ranges 40 and inf):
    /// small enough for CI.
    #[arg(long)]
    pub quick: bool,
    /// Seeds per condition, 1 or more (default 10, or 2 with --quick).
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(u64).range(1..))]
    pub seeds: Option<u64>,
    /// Which sweeps (default both; not with --comms radio, which sweeps
    /// the radio range).
    #[arg(long, value_enum)]
    pub sweep: Option<Sweep>,
    /// Only these conditions of the chosen sweeps, by label, comma separated
    /// (e.g. `occ-0.227,pl-0`; default: all of them).
    #[arg(long, value_delimiter = ',')]
    pub conditions: Vec<String>,
    /// Policies, comma separated: learned (models/policy.onnx), lcca, greedy,
    /// or paths of ONNX files (default learned,lcca,greedy; with --comms
    /// radio learned,greedy, and lcca is refused).
    #[arg(long, value_delimiter = ',')]
    pub policies: Option<Vec<String>>,
    /// Stop each run at this many observations (1 or more).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1500, value_parser = clap::value_parser!(u64).range(1..))]
    pub observations: u64,
    /// Runs at once, 1 or more (default: the number of CPUs this process may use).
    #[arg(long, allow_negative_numbers = true, value_parser = ranges::positive_count)]
    pub jobs: Option<usize>,
    /// Let the OS move every run's processes over every CPU, instead of
    /// pinning each concurrent run to CPUs of its own (pinning is faster:
    /// a run's processes wake each other on one core and keep its caches).
    #[arg(long)]
    pub no_pin: bool,
    /// Folder holding the binaries (default: next to lcx).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Per-run wall-time limit, seconds (1 or more).
    #[arg(long, allow_negative_numbers = true, default_value_t = 900, value_parser = clap::value_parser!(u64).range(1..))]
    pub max_seconds: u64,
    /// A run also stops after this many sim decision ticks, so a policy that
    /// rarely observes (greedy once little is left in sight) cannot run for
    /// hours; such a run is reported at its last observation and counted
    /// under `short_runs`. LCCA needs about 80,000 ticks for 1500
    /// observations; 120,000 ticks are 12,000 s (3.3 h) of robot time (1 or more).
    #[arg(long, allow_negative_numbers = true, default_value_t = 120_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub max_ticks: u64,
    /// Observation budgets of the budget tables, each 1 or more (those below
    /// `--observations`; `--observations` itself is always the last).
    #[arg(long, value_delimiter = ',', default_value = "100,250,500,1000,1500",
          value_parser = clap::value_parser!(u64).range(1..))]
    pub budgets: Vec<u64>,
    #[command(flatten)]
    pub preset: PresetArgs,
    /// With --comms radio, every run's radio (--radio-range excepted: the
    /// sweep sets it per condition).
    #[command(flatten)]
    pub radio: RadioArgs,
    /// The radio ranges of the range sweep, comma separated, each in (0,
    /// 100000] metres or `inf` (only with --comms radio; default
    /// 20,40,80,inf, or 40,inf with --quick).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true, value_parser = ranges::radio_range)]
    pub radio_ranges: Vec<f32>,
    /// Ticks each run of the range sweep lasts, 1 or more (only with
    /// --comms radio; default 6000).
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(u64).range(1..))]
    pub radio_ticks: Option<u64>,
}

impl BenchArgs {
    /// The range sweep `--comms radio` asks for (`None` with global comms);
    /// a flag that would change nothing is refused.
    fn range_sweep(&self) -> Result<Option<RangeSweep>, SettingsError> {
        let (_, radio) = self.radio.settings().map_err(SettingsError::Radio)?;
        let refuse = |text: &str| Err(SettingsError::Radio(text.into()));
        let Some(radio) = radio else {
            if !self.radio_ranges.is_empty() {
                return refuse("--radio-ranges needs --comms radio");
            }
            if self.radio_ticks.is_some() {
                return refuse("--radio-ticks needs --comms radio");
            }
            return Ok(None);
        };
        if self.radio.radio_range.is_some() {
            return refuse(
                "--radio-range sets one range; the range sweep of --comms radio takes --radio-ranges",
            );
        }
        if self.sweep.is_some() {
            return refuse(
                "--sweep chooses a global-comms sweep; --comms radio sweeps the radio range",
            );
        }
        let lcca = self.policies.iter().flatten().any(|name| {
            PolicyChoice::parse(name, Path::new("")).is_ok_and(|p| p == PolicyChoice::Lcca)
        });
        if lcca {
            return refuse(LCCA_UNDER_RADIO);
        }
        Ok(Some(RangeSweep {
            radio,
            ranges: self.radio_ranges.clone(),
            ticks: self.radio_ticks.unwrap_or(range_sweep::DEFAULT_TICKS),
        }))
    }

    /// The sweep's settings.
    pub fn settings(self) -> Result<BenchSettings, SettingsError> {
        let radio = self.range_sweep()?;
        let policies = self.policies.unwrap_or_else(|| {
            let names: &[&str] = if radio.is_some() {
                &range_sweep::DEFAULT_POLICIES
            } else {
                &["learned", "lcca", "greedy"]
            };
            names.iter().map(|&n| n.to_owned()).collect()
        });
        Ok(BenchSettings {
            out: self.out,
            quick: self.quick,
            seeds: self.seeds,
            sweep: self.sweep.unwrap_or(Sweep::Both),
            conditions: self.conditions,
            policies,
            observations: self.observations,
            jobs: self.jobs,
            pin: !self.no_pin,
            bin_dir: self.bin_dir,
            max_seconds: self.max_seconds,
            max_ticks: self.max_ticks,
            budgets: self.budgets,
            preset: self.preset.into(),
            radio,
        })
    }
}

/// Everything `lcx soak` can be told.
#[derive(Debug, Clone, clap::Args)]
pub struct SoakArgs {
    /// Agents at the start (1 to 64, replacements included).
    #[arg(long, allow_negative_numbers = true, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_AGENTS)))]
    pub agents: u32,
    /// Stop once the server holds this many observations (1 or more).
    #[arg(long, allow_negative_numbers = true, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub observations: u64,
    /// The faults between the agents and the server (see `lcx up --faults`).
    #[arg(
        long,
        default_value = "drop-req=0.3,drop-resp=0.3,delay=2ms,jitter=3ms,reset=0.05,dup=0.05"
    )]
    pub faults: FaultConfig,
    /// Times the server is SIGKILLed and started again (0 to 100).
    #[arg(long, allow_negative_numbers = true, default_value_t = 3, value_parser = clap::value_parser!(u32).range(..=100))]
    pub server_kills: u32,
    /// Agents SIGKILLed and replaced by a new robot (0 to 60; agents and
    /// replacements together at most 64).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1, value_parser = clap::value_parser!(u32).range(..=60))]
    pub agent_kills: u32,
    /// Agents' policy: `lcca` (needs no ONNX Runtime and explores to any
    /// target the map holds), `greedy`, `learned` or an ONNX file.
    #[arg(long, default_value = "lcca")]
    pub policy: String,
    /// Map and fault seed (0 to 18446744073709550).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1, value_parser = clap::value_parser!(u64).range(..=MAX_SEED))]
    pub seed: u64,
    /// Give up (and fail) after this many seconds (1 or more).
    #[arg(long, allow_negative_numbers = true, default_value_t = 600, value_parser = clap::value_parser!(u64).range(1..))]
    pub max_seconds: u64,
    /// Fail once this many sim ticks pass with no new observation (1 or
    /// more; 10,000 ticks are 1,000 s of robot time): a policy that stopped
    /// observing ends the run with a reason instead of at the time limit.
    #[arg(long, default_value_t = STALL_TICKS, allow_negative_numbers = true,
          value_parser = clap::value_parser!(u64).range(1..))]
    pub stall_ticks: u64,
    /// Output folder (default `runs/soak-<unix time>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder holding the binaries (default: next to lcx).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

impl SoakArgs {
    /// The soak's settings and its folder.
    pub fn settings(self) -> anyhow::Result<(SoakSettings, PathBuf)> {
        if self.agents + self.agent_kills > MAX_AGENTS {
            anyhow::bail!(
                "--agents {} and --agent-kills {} make {} robots; one world takes at most {MAX_AGENTS}",
                self.agents,
                self.agent_kills,
                self.agents + self.agent_kills
            );
        }
        let settings = SoakSettings {
            agents: self.agents,
            observations: self.observations,
            faults: self.faults,
            server_kills: self.server_kills,
            agent_kills: self.agent_kills,
            policy: PolicyChoice::parse(&self.policy, Path::new(""))?,
            seed: self.seed,
            max_seconds: self.max_seconds,
            stall_ticks: self.stall_ticks,
            bin_dir: self.bin_dir,
        };
        let out = self.out.unwrap_or_else(|| crate::up::default_out("soak-"));
        Ok((settings, out))
    }
}
