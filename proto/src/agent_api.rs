//! What an agent process reports to whoever started it: the one-line JSON
//! run summary it prints at exit and its metrics snapshot, the lines of its
//! `--observations-log` and its `--replica-out` file, and how it reaches the
//! sim. Written by `lcx-agent`, read by the launcher and the tests.
//!
//! The summary line looks like this (`docs/agent.md`, *Command line*); the
//! metrics snapshot's fields sit at its top level:
//!
//! ```json
//! {"event":"agent_summary","stop":"sim_done","unacked_at_exit":0,"wall_s":1.64,"decisions_per_s":366.4,
//!  "agent":0,"policy":"greedy","decisions":600,"ticks":600,"observe_decisions":9,"observations":9,
//!  "observations_acked":9,"observations_pending":0,"observations_dropped_redundant":0,
//!  "observations_refused_full":0,"requests":8,"retries":0,"resyncs":0,"seq_collisions":0,
//!  "answers_refused":0,"pages_deferred":0,"last_server_condition":null,"bytes_up":794,"bytes_down":2610,
//!  "sim_requests":601,"collisions":0,"replica_version":156,
//!  "inference":{"count":600,"p50_us":12.0,"p99_us":32.6,"max_us":120.1,"mean_us":13.3},
//!  "decision":{"count":600,"p50_us":80.2,"p99_us":583.7,"max_us":2895.9,"mean_us":97.3},
//!  "replica_counts":[15,50,91]}
//! ```

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::complex::{LandmarkId, Simplex};

/// How an agent sends its acts to the sim (`lcx-agent --sim-transport`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SimTransport {
    /// `GET /v1/stream`, a WebSocket kept open for the run: no HTTP request
    /// per tick (about half the CPU of a lockstep tick went to HTTP).
    Ws,
    /// `POST /v1/act`, one request per act.
    Http,
}

impl SimTransport {
    /// Every transport, in the order the command line lists them.
    pub const ALL: [SimTransport; 2] = [SimTransport::Ws, SimTransport::Http];

    /// The command-line name: `ws` or `http`.
    pub fn as_str(self) -> &'static str {
        match self {
            SimTransport::Ws => "ws",
            SimTransport::Http => "http",
        }
    }
}

impl fmt::Display for SimTransport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A transport name other than `ws` or `http`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown sim transport `{0}` (expected `ws` or `http`)")]
pub struct UnknownTransport(pub String);

impl FromStr for SimTransport {
    type Err = UnknownTransport;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SimTransport::ALL
            .into_iter()
            .find(|t| t.as_str() == s)
            .ok_or_else(|| UnknownTransport(s.to_string()))
    }
}

/// Why a run stopped (`stop` in the summary line).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// `--max-decisions` reached.
    MaxDecisions,
    /// The sim answered `done`.
    SimDone,
    /// SIGTERM or Ctrl-C.
    Shutdown,
    /// The sim failed for `--sim-give-up` in a row (the run is an error).
    SimLost,
    /// The server refused this agent's observations for good (a seq it
    /// holds with other landmarks): the run is an error.
    ServerRefused,
}

/// The `event` tag of the summary line: always `"agent_summary"`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SummaryEvent {
    #[default]
    AgentSummary,
}

/// What a finished run reports (printed as one JSON line by `lcx-agent`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub event: SummaryEvent,
    pub stop: StopReason,
    /// Observations still unacknowledged after the final flush.
    pub unacked_at_exit: usize,
    pub wall_s: f64,
    pub decisions_per_s: f64,
    #[serde(flatten)]
    pub metrics: MetricsSnapshot,
    /// Replica simplex counts per dimension at exit.
    pub replica_counts: [u64; 3],
    /// Policy-specific counters (LCCA: segments, navigation segments, plans,
    /// ...; ONNX: repeated grids, whether the pruned graph ran; greedy:
    /// chases given up). Absent when the policy has none.
    #[serde(default, skip_serializing_if = "serde_json::Value::is_null")]
    pub policy_stats: serde_json::Value,
    /// `--comms radio`: what the robot's radio did and what its team
    /// replica holds. Absent in global mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub team: Option<TeamSummary>,
}

/// A robot's radio and team replica over a run (`--comms radio`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TeamSummary {
    /// Observations in the team replica (its own and its peers').
    pub observations: u64,
    /// Of them, made by peers.
    pub from_peers: u64,
    /// Simplex counts of the team replica's complex.
    pub counts: [u64; 3],
    /// Messages the robot put on the radio, and their bytes (JSON).
    pub messages_sent: u64,
    pub bytes_sent: u64,
    /// Frames heard, and their bytes.
    pub frames_received: u64,
    pub bytes_received: u64,
    /// Observations heard that the replica held already.
    pub duplicates: u64,
    /// Observations heard that contradict one held (same origin and seq,
    /// other landmarks): refused.
    pub conflicts: u64,
    /// Times a peer came into hearing.
    pub contacts: u64,
    /// Times the base station came into reach.
    pub base_contacts: u64,
    /// Decisions taken with the base in reach.
    pub decisions_at_base: u64,
    /// Messages the sim did not send (over budget), and frames dropped
    /// from a full inbox.
    pub refused: u64,
    pub overflowed: u64,
    /// Peers' observations this robot carried to the base that the server
    /// stored as new, and those it refused.
    #[serde(default)]
    pub relayed: u64,
    #[serde(default)]
    pub relay_refused: u64,
    /// Peers' observations not carried because the base's complex held
    /// every face of them already.
    #[serde(default)]
    pub relay_skipped: u64,
}

/// The `--team-out` file: a robot's team replica at exit, every
/// observation it holds in `(origin, seq)` order.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TeamFile {
    pub agent: u64,
    pub observations: Vec<crate::team::TeamObservation>,
    /// Simplex counts of their complex.
    pub counts: [u64; 3],
}

/// Why the agent stopped trusting an answer of the server (the summary's
/// and `/metrics`' `last_server_condition`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ServerCondition {
    /// A 409 `ahead_of_server`: the replica's version is ahead of the
    /// server (it lost or replaced its database); the replica is rebuilt.
    AheadOfServer,
    /// An ack whose version is behind the replica, or whose update does
    /// not start at the request's `since`; the replica is rebuilt.
    WrongVersion,
    /// A delta that does not apply to the replica; the replica is rebuilt.
    BadDelta,
    /// An answer larger than the agent reads; refused.
    AnswerTooLarge,
    /// An answer that is not the JSON it should be, or an ack whose counts
    /// do not add up to the observations sent; refused.
    BadAnswer,
    /// A page that says `more` but carries nothing new; refused.
    NoProgress,
    /// The server's complex is larger than the agent's replica holds: the
    /// replica keeps its first simplices and pulls no more.
    ReplicaFull,
}

impl ServerCondition {
    /// Every condition, in declaration order.
    pub const ALL: [ServerCondition; 7] = [
        ServerCondition::AheadOfServer,
        ServerCondition::WrongVersion,
        ServerCondition::BadDelta,
        ServerCondition::AnswerTooLarge,
        ServerCondition::BadAnswer,
        ServerCondition::NoProgress,
        ServerCondition::ReplicaFull,
    ];

    /// The JSON name, e.g. `ahead_of_server`.
    pub fn as_str(self) -> &'static str {
        match self {
            ServerCondition::AheadOfServer => "ahead_of_server",
            ServerCondition::WrongVersion => "wrong_version",
            ServerCondition::BadDelta => "bad_delta",
            ServerCondition::AnswerTooLarge => "answer_too_large",
            ServerCondition::BadAnswer => "bad_answer",
            ServerCondition::NoProgress => "no_progress",
            ServerCondition::ReplicaFull => "replica_full",
        }
    }
}

impl fmt::Display for ServerCondition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A latency summary in microseconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

/// A snapshot of every counter of one agent (the summary line's metrics;
/// the same counters are served as Prometheus text by `--metrics-listen`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MetricsSnapshot {
    pub agent: u64,
    pub policy: String,
    /// Policy calls.
    pub decisions: u64,
    /// Sim decision ticks lived through (more than `decisions` when the
    /// policy holds its command over several ticks).
    pub ticks: u64,
    pub observe_decisions: u64,
    /// Observations queued in the outbox.
    pub observations: u64,
    pub observations_acked: u64,
    pub observations_pending: u64,
    pub observations_dropped_redundant: u64,
    pub observations_refused_full: u64,
    /// `POST /v1/observations` and `GET /complex` requests attempted.
    pub requests: u64,
    pub retries: u64,
    /// Rebuilds of the replica from version 0.
    pub resyncs: u64,
    pub seq_collisions: u64,
    /// Answers the agent did not take (past the size cap, not the JSON they
    /// should be, counts that do not add up, a `more` that brings nothing):
    /// each failed its exchange, which was retried with backoff.
    #[serde(default)]
    pub answers_refused: u64,
    /// Decisions at which the agent stopped paging at its per-decision
    /// budget while the server still said `more` (the rest came later).
    #[serde(default)]
    pub pages_deferred: u64,
    /// The last reason the agent had to distrust the server's answers (a
    /// resync's cause, or why an answer was refused); `null` while it had none.
    #[serde(default)]
    pub last_server_condition: Option<ServerCondition>,
    pub bytes_up: u64,
    pub bytes_down: u64,
    /// Sim requests (register + act).
    pub sim_requests: u64,
    pub collisions: u64,
    pub replica_version: u64,
    /// The replica's Betti numbers: pieces and holes of this robot's map.
    #[serde(default)]
    pub replica_b0: u64,
    #[serde(default)]
    pub replica_b1: u64,
    /// The policy call alone.
    pub inference: LatencySummary,
    /// One whole decision: encode + policy + bookkeeping (not the sim round trip).
    pub decision: LatencySummary,
}

/// One line of `--observations-log`: an observation as it was queued,
/// `{"agent":A,"landmarks":[...],"seq":S}` (fields in the order the files
/// have always had).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObservationRecord {
    /// The agent id used with the server.
    pub agent: u64,
    /// The landmarks in sight, sorted and without repeats.
    pub landmarks: Vec<LandmarkId>,
    /// The observation's sequence number (from 1).
    pub seq: u64,
}

/// One line of `--acks-log`: the server acknowledged every observation of
/// `agent` up to `acked_through`, `{"agent":A,"acked_through":S}`, written
/// the moment the acknowledgement arrives.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct AckRecord {
    pub agent: u64,
    /// The highest sequence number the acknowledgement covers.
    pub acked_through: u64,
}

/// The `--replica-out` file: the agent's replica of the complex at exit,
/// `{"agent":A,"simplices":[[3],[3,7],...],"version":V}`, simplices in log
/// order.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReplicaFile {
    pub agent: u64,
    pub simplices: Vec<Simplex>,
    /// The replica's version (the server's log length it has applied).
    pub version: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINE: &str = r#"{"event":"agent_summary","stop":"sim_done","unacked_at_exit":0,"wall_s":1.64,"decisions_per_s":366.4,"agent":0,"policy":"lcca","decisions":600,"ticks":640,"observe_decisions":9,"observations":9,"observations_acked":9,"observations_pending":0,"observations_dropped_redundant":0,"observations_refused_full":0,"requests":8,"retries":0,"resyncs":0,"seq_collisions":0,"answers_refused":0,"pages_deferred":0,"last_server_condition":null,"bytes_up":794,"bytes_down":2610,"sim_requests":601,"collisions":0,"replica_version":156,"replica_b0":1,"replica_b1":0,"inference":{"count":600,"p50_us":12.0,"p99_us":32.6,"max_us":120.1,"mean_us":13.3},"decision":{"count":600,"p50_us":80.2,"p99_us":583.7,"max_us":2895.9,"mean_us":97.3},"replica_counts":[15,50,91],"policy_stats":{"segments":12}}"#;

    #[test]
    fn summary_line_round_trips_with_the_same_keys_in_the_same_order() {
        let s: RunSummary = serde_json::from_str(LINE).unwrap();
        assert_eq!(s.stop, StopReason::SimDone);
        assert_eq!(s.metrics.ticks, 640);
        assert_eq!(s.metrics.inference.p99_us, 32.6);
        assert_eq!(s.policy_stats["segments"], 12);
        assert_eq!(serde_json::to_string(&s).unwrap(), LINE);
    }

    #[test]
    fn a_summary_line_without_the_server_conditions_still_reads() {
        let old = LINE.replace(
            r#""answers_refused":0,"pages_deferred":0,"last_server_condition":null,"#,
            "",
        );
        assert_ne!(old, LINE);
        let s: RunSummary = serde_json::from_str(&old).unwrap();
        assert_eq!(s.metrics.answers_refused, 0);
        assert_eq!(s.metrics.last_server_condition, None);
        for c in ServerCondition::ALL {
            let name = serde_json::to_string(&c).unwrap();
            assert_eq!(name, format!("\"{c}\""));
            assert_eq!(serde_json::from_str::<ServerCondition>(&name).unwrap(), c);
        }
    }

    #[test]
    fn policy_stats_absent_when_null() {
        let mut s: RunSummary = serde_json::from_str(LINE).unwrap();
        s.policy_stats = serde_json::Value::Null;
        let line = serde_json::to_string(&s).unwrap();
        assert!(!line.contains("policy_stats"), "{line}");
        let back: RunSummary = serde_json::from_str(&line).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn stop_reasons_and_event_tag() {
        for (r, name) in [
            (StopReason::MaxDecisions, "\"max_decisions\""),
            (StopReason::SimDone, "\"sim_done\""),
            (StopReason::Shutdown, "\"shutdown\""),
            (StopReason::SimLost, "\"sim_lost\""),
        ] {
            assert_eq!(serde_json::to_string(&r).unwrap(), name);
            assert_eq!(serde_json::from_str::<StopReason>(name).unwrap(), r);
        }
        assert!(serde_json::from_str::<SummaryEvent>("\"server_summary\"").is_err());
    }

    #[test]
    fn observation_record_and_replica_file() {
        let line = r#"{"agent":2,"landmarks":[3,9],"seq":7}"#;
        let r: ObservationRecord = serde_json::from_str(line).unwrap();
        assert_eq!(r.landmarks, vec![3, 9]);
        assert_eq!(serde_json::to_string(&r).unwrap(), line);
        let file = r#"{"agent":2,"simplices":[[3],[9],[3,9]],"version":3}"#;
        let f: ReplicaFile = serde_json::from_str(file).unwrap();
        assert_eq!(f.simplices[2], Simplex::Edge(3, 9));
        assert_eq!(serde_json::to_string(&f).unwrap(), file);
    }

    #[test]
    fn transport_names() {
        for t in SimTransport::ALL {
            assert_eq!(t.to_string().parse::<SimTransport>().unwrap(), t);
        }
        assert_eq!("ws".parse::<SimTransport>().unwrap(), SimTransport::Ws);
        assert_eq!(SimTransport::Http.to_string(), "http");
        let e = "unix".parse::<SimTransport>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown sim transport `unix` (expected `ws` or `http`)"
        );
    }
}
