//! JSON bodies of the LCX server's HTTP API (see `docs/server-api.md`).
//!
//! Requests refuse unknown fields, so a typo in a client is an error, not a
//! silently ignored field.

use serde::{Deserialize, Serialize};

use crate::complex::{Delta, LandmarkId};

/// Most observations one `POST /v1/observations` may carry. An agent's outbox
/// flushes everything unacknowledged in one request, so this also bounds how
/// much an agent may hold back (see the agent's outbox bound).
pub const MAX_BATCH_OBSERVATIONS: usize = 1024;

/// Most simplices one answer carries (an acknowledgement's `update`, a page
/// of `GET /complex?since=V`); the rest follows with `more: true`. One
/// observation of [`crate::complex::MAX_OBSERVATION_LANDMARKS`] new
/// landmarks adds 2,324 simplices, so a page holds the work of at least
/// seven such; as JSON it is about 300 KB.
pub const MAX_DELTA_SIMPLICES: usize = 16_384;

/// Largest request body the server reads, in bytes (a full batch of full
/// observations is about 700 KB of JSON).
pub const MAX_BODY_BYTES: usize = 1 << 20;

/// Largest agent id and sequence number (they are stored as signed 64-bit
/// integers).
pub const MAX_AGENT_ID: u64 = i64::MAX as u64;
pub const MAX_SEQ: u64 = i64::MAX as u64;
/// Largest observation tick (stored as a signed 64-bit integer too).
pub const MAX_TICK: u64 = i64::MAX as u64;

/// `POST /v1/observations`: observations from one agent plus the version of
/// its replica, so the answer can carry what it is missing.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationBatch {
    /// The sending agent; with `seq` it identifies an observation.
    pub agent: u64,
    /// The sender's request counter, for logs and tracing only.
    #[serde(default)]
    pub batch: u64,
    /// The version of the sender's replica; the answer's `update` holds every
    /// change after it.
    #[serde(default)]
    pub since: u64,
    /// At least one, at most [`MAX_BATCH_OBSERVATIONS`].
    pub observations: Vec<Observation>,
}

/// One observation: the landmark ids seen together at one instant.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    /// Per-agent sequence number; resending the same `(agent, seq)` is a no-op.
    pub seq: u64,
    /// Landmark ids (any order, duplicates ignored, may be empty).
    pub landmarks: Vec<LandmarkId>,
    /// The sim tick the robot made it at, at most [`MAX_TICK`]: kept with
    /// the observation as the curve's time axis (ticks to reach a budget).
    /// Absent when the sender does not know it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick: Option<u64>,
}

/// Simplex counts per dimension, serialised as `{"0": n, "1": n, "2": n}`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DimCounts {
    #[serde(rename = "0")]
    pub d0: u64,
    #[serde(rename = "1")]
    pub d1: u64,
    #[serde(rename = "2")]
    pub d2: u64,
}

impl From<[u64; 3]> for DimCounts {
    fn from(c: [u64; 3]) -> Self {
        Self {
            d0: c[0],
            d1: c[1],
            d2: c[2],
        }
    }
}

impl From<DimCounts> for [u64; 3] {
    fn from(c: DimCounts) -> Self {
        [c.d0, c.d1, c.d2]
    }
}

/// Answer to `POST /v1/observations`, sent only once the batch is committed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationAck {
    /// The complex's version after this batch (and anything merged before it).
    pub version: u64,
    /// Observations of this batch that were new.
    pub accepted: u64,
    /// Observations of this batch already known (resent): counted once only.
    pub duplicates: u64,
    /// Simplices this batch newly added to the global complex, per dimension.
    pub added: DimCounts,
    /// The changes after the batch's `since`, at most
    /// [`MAX_DELTA_SIMPLICES`] of them.
    pub update: Delta,
    /// True when the server holds changes after `update.to`: fetch them
    /// with `GET /complex?since={update.to}`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub more: bool,
}

/// `GET /complex` and `GET /complex?since=V`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ComplexSnapshot {
    pub version: u64,
    pub observations: u64,
    pub counts: DimCounts,
    /// Present for the whole complex (no `since`): sorted simplices per dimension.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simplices: Option<SimplicesByDim>,
    /// Present with `since`: the changes after that version, at most
    /// `limit` (and at most [`MAX_DELTA_SIMPLICES`]) of them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub update: Option<Delta>,
    /// With `since`: true when there are changes after `update.to`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub more: bool,
}

/// Sorted simplices, one list per dimension (each simplex a sorted id tuple).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SimplicesByDim {
    #[serde(rename = "0")]
    pub d0: Vec<Vec<LandmarkId>>,
    #[serde(rename = "1")]
    pub d1: Vec<Vec<LandmarkId>>,
    #[serde(rename = "2")]
    pub d2: Vec<Vec<LandmarkId>>,
}

/// `GET /complex/curve`: counts after each observation (see [`crate::curve`]).
pub use crate::curve::Curve;

/// One event of `GET /complex/stream` (server-sent events, `event: delta`,
/// `id:` the version after it): the changes after the client's version, at
/// most a page of them, with the complex's totals at the version they reach.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamEvent {
    /// The changes this event carries (`update.to` is its id).
    pub update: Delta,
    /// The server's version when the event was made (`update.to` is less
    /// while pages are still to come).
    pub version: u64,
    /// Observations stored at `version`.
    pub observations: u64,
    /// Simplices per dimension at `version`.
    pub counts: DimCounts,
    /// [b0, b1] at `version` (absent on a server without homology).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub betti: Option<[u64; 2]>,
    /// Observation requests and request bytes received so far.
    pub requests: u64,
    pub bytes: u64,
    /// Observations stored per agent id (at most 64 agents, lowest ids).
    pub agents: std::collections::BTreeMap<u64, u64>,
}

/// `GET /complex/homology`: the global complex's Betti numbers over Z/2 at
/// one version (kept current on every commit; see [`crate::homology`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HomologyReport {
    /// The complex's version these numbers describe.
    pub version: u64,
    /// Observations stored at that version.
    pub observations: u64,
    /// Connected pieces.
    pub b0: u64,
    /// Holes: independent 1-cycles not filled by triangles.
    pub b1: u64,
    /// 2-cycles of the stored 2-skeleton (hollow tetrahedra of 4-landmark
    /// views; not a property of the world).
    pub b2: u64,
    /// `V - E + T` = `b0 - b1 + b2`.
    pub euler_characteristic: i64,
    /// Time this request took to read the numbers, milliseconds (they are
    /// maintained at ingest, so this is a lock and a copy).
    pub elapsed_ms: f64,
}

/// Every error answer: `{"error": "..."}`, plus a `code` where a client
/// must tell two answers with the same status apart (the two 409s).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ErrorBody {
    pub error: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code: Option<String>,
}

/// `code` of the 409 for a `since` ahead of the server: resync from 0.
pub const CODE_AHEAD_OF_SERVER: &str = "ahead_of_server";
/// `code` of the 409 for a resend of `(agent, seq)` with other landmarks:
/// nothing of the request was stored, and resending will not help.
pub const CODE_SEQ_CONFLICT: &str = "seq_conflict";
/// `code` of the 401 of a server started with `--tokens` for a request
/// without `Authorization: Bearer <token>` or with a token it does not know.
pub const CODE_UNAUTHORIZED: &str = "unauthorized";
/// `code` of a 503 for too many connections or whole-complex answers at
/// once: retry later.
pub const CODE_BUSY: &str = "busy";
/// `code` of the 403 for a valid token used to post as another agent.
pub const CODE_WRONG_AGENT: &str = "wrong_agent";

/// `POST /v1/lcca/plan`: a robot running the LCCA baseline asks for its next
/// route, reporting the landmarks it sees now.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    pub agent: u64,
    /// Landmark ids in sight now: the robot's seeds in the graph-Voronoi split.
    pub visible: Vec<LandmarkId>,
}

/// The LCCA planner's answer.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Plan {
    /// The least-observed landmark of the robot's cell, if the cell is not empty.
    pub goal: Option<LandmarkId>,
    /// Shortest skeleton path, one of the robot's seeds first, the goal last
    /// (empty without a goal).
    pub route: Vec<LandmarkId>,
    /// Vertices in the robot's graph-Voronoi cell.
    pub cell_size: usize,
}

/// `Health::status` of a server that can store what it is sent (HTTP 200).
pub const HEALTH_OK: &str = "ok";
/// `Health::status` while the server's last write failed (a full disk, a
/// database it cannot write): nothing is acknowledged until a write
/// succeeds again (HTTP 503).
pub const HEALTH_DEGRADED: &str = "degraded";

/// `GET /healthz`: the server is up and how far the complex has grown.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Health {
    /// [`HEALTH_OK`], or [`HEALTH_DEGRADED`] while writes fail.
    pub status: String,
    /// The complex's version (its change-log length).
    pub version: u64,
    /// Distinct observations stored (the paper's x-axis).
    pub observations: u64,
}

/// Observations one `GET /observations` page holds when the request names
/// no `limit`.
pub const DEFAULT_OBSERVATION_PAGE: usize = 1000;
/// Most observations one `GET /observations` page holds (`limit` is
/// 1..=this).
pub const MAX_OBSERVATION_PAGE: usize = 10_000;

/// `GET /observations?after=C&limit=N`: one page of the stored observations
/// in storage (commit) order, the ones after cursor `C`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationPage {
    /// At most `limit` observations, in storage order.
    pub observations: Vec<StoredObservation>,
    /// The cursor after the last observation of this page: the `after` of
    /// the next request (the request's own `after` when the page is empty).
    pub next: u64,
    /// True when observations after `next` are stored.
    pub more: bool,
}

/// One stored observation as `GET /observations` reports it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoredObservation {
    /// The agent that sent it.
    pub agent: u64,
    /// Its sequence number: `(agent, seq)` is stored once.
    pub seq: u64,
    /// Its landmark ids, sorted and without repeats.
    pub landmarks: Vec<LandmarkId>,
    /// The sim tick it was made at, when its sender said.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick: Option<u64>,
}
