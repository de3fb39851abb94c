//! What `lcx up` reports about one finished run (`summary.json` in its run
//! folder). `lcx bench` reads it back to know which runs of a sweep are
//! done; anyone else reads it as JSON. [`RunReport::schema`] says which
//! layout a file has, so a reader can refuse one it does not know.

use serde::{Deserialize, Serialize};

use crate::agent_api::RunSummary;
use crate::faults_api::FaultsStatus;
use crate::holes::ObstacleTopology;
use crate::preset::WorldPreset;
use crate::radio::RadioSettings;

/// The layout of [`RunReport`] this build writes and reads.
pub const RUN_REPORT_SCHEMA: u32 = 1;

/// One run's report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// [`RUN_REPORT_SCHEMA`] of the writer.
    pub schema: u32,
    /// The policy as the agents were given it: an ONNX file, `lcca` or `greedy`.
    pub policy: String,
    /// The world's seed.
    pub seed: u64,
    pub agents: u32,
    /// The world's drive and encoder layout.
    pub preset: WorldPreset,
    /// Observations the server received (may pass the target by a few:
    /// the agents are stopped once it is seen).
    pub observations: u64,
    /// Counts at the target observation (or at the end if fewer arrived).
    pub counts_at_target: [u64; 3],
    /// Counts after the last observation received.
    pub counts_final: [u64; 3],
    /// Wall time of the whole run, start-up and shut-down included.
    pub wall_s: f64,
    /// The sim's last tick seen by the launcher's watch.
    pub ticks: u64,
    /// The tick the target observation was made at (the last one's, if
    /// fewer arrived), as its agent reported it: the run's time to the
    /// target, exact in lockstep (`None` with agents that do not report
    /// ticks).
    pub ticks_at_target: Option<u64>,
    /// Server requests, retries and bytes of all agents together.
    pub requests: u64,
    pub retries: u64,
    pub bytes_up: u64,
    pub bytes_down: u64,
    /// Each agent's own summary, in agent order.
    pub agent_summaries: Vec<RunSummary>,
    /// The complex's b0/b1 against the world's holes (`None` when the
    /// server keeps no Betti numbers or the sim's ground truth could not be
    /// read).
    pub topology: Option<RunTopology>,
    /// Times the server was started again after dying (`--restart-server`).
    pub server_restarts: u32,
    /// The fault proxy's setting and counters at the end (`--faults`).
    pub faults: Option<FaultsStatus>,
    /// The world as it really ran, from the sim's ground truth (`None`
    /// when it could not be read): what the settings became where the
    /// world could not honour them.
    pub world: Option<WorldFacts>,
    /// What the run did differently from what it was told, one line each
    /// (e.g. fewer obstacles than asked for, because no more fit).
    pub warnings: Vec<String>,
    /// Why the run failed, one line each (empty: it succeeded).
    pub failures: Vec<String>,
    /// `--comms radio`: the radio and what each replica and the team knew
    /// at the end. Absent with global comms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radio: Option<RadioReport>,
}

/// What a radio run's robots knew at the end, beside what reached the
/// base (the server: the report's counts and curve).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RadioReport {
    pub settings: RadioSettings,
    /// Observations in the union of the robots' team replicas (everything
    /// the team made, whether or not it reached the base).
    pub union_observations: u64,
    /// Simplex counts of the union's complex.
    pub union_counts: [u64; 3],
    /// Each robot's team replica: observations and simplex counts, in agent order.
    pub replica_observations: Vec<u64>,
    pub replica_counts: Vec<[u64; 3]>,
    /// Observations the base holds that no replica holds (nothing may be
    /// invented: 0 in a sound run).
    pub base_not_in_union: u64,
    /// All robots together: messages and bytes put on the radio, frames
    /// heard, contacts (a peer coming into hearing), base contacts.
    pub messages_sent: u64,
    pub bytes_sent: u64,
    pub frames_received: u64,
    pub contacts: u64,
    pub base_contacts: u64,
    /// Peers' observations robots carried to the base that it stored as new.
    pub relayed: u64,
    /// Radio bytes sent per observation the team made.
    pub bytes_per_observation: f64,
}

/// The world a run really had.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldFacts {
    /// Obstacle boxes placed.
    pub obstacles: u64,
    /// The fraction of the arena they cover.
    pub occupancy: f64,
    /// Landmarks placed, destroyed ones included.
    pub landmarks: u64,
}

/// One run's topology figures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunTopology {
    /// The world: obstacles, those at the outer wall, and the holes they make.
    pub world: ObstacleTopology,
    /// [b0, b1] at the target observation (or the last one).
    pub betti_at_target: [u64; 2],
    /// [b0, b1] at the end of the run.
    pub betti_final: [u64; 2],
    /// The observation from which the complex stays one piece to the end of
    /// the run (`None` if it ends in several).
    pub connected_from: Option<u64>,
    /// The observation from which b1 equals the world's holes to the end of
    /// the run (`None` if it ends different).
    pub holes_match_from: Option<u64>,
}
