//! One LCX robot (docs/design.md#2-processes): sensor encoding (the shared encoder of
//! `lcx_proto::sensor`), a policy ([`policy`]), a local replica of the
//! landmark complex and an outbox of unacknowledged observations
//! ([`outbox`]) that the uplink task ([`uplink`]) flushes to the server, the
//! link to the sim ([`sim_link`]), and the sense -> decide -> act loop
//! ([`runner`]). See `docs/agent.md`.
//!
//! Imports point one way: `runner` uses `sim_link`, `uplink`, `outbox`,
//! `policy` and `metrics`; `uplink` uses `outbox`, `backoff`, `metrics` and
//! `answer` (reading an answer within its size cap, which LCCA's planner
//! uses too);
//! `sim_link` uses `backoff` and `metrics`; the policies use `policy`'s
//! types (and the ONNX one `runtime`), never the loop or the network tasks;
//! only `main.rs` uses `runner`. `outbox`, `backoff`, `metrics` and
//! `runtime` use no other module; `cli` (the flags of `lcx-agent`) uses
//! only `policy`'s `PolicySpec`.
//!
//! What the process reports (the summary line, the metrics snapshot, the
//! observations log's lines, the replica file) and `SimTransport` are types
//! of [`lcx_proto::agent_api`]. Errors follow one
//! convention: each `Display` describes its own layer, the cause is its
//! `#[source]`, and `main.rs` prints the chain once.

pub mod answer;
pub mod auth;
pub mod backoff;
pub mod cli;
pub mod metrics;
pub mod outbox;
pub mod policy;
pub mod runner;
pub mod runtime;
pub mod sim_link;
pub mod team;
pub mod uplink;

pub use policy::greedy::GreedyPolicy;
pub use policy::onnx::{OnnxOptions, OnnxPolicy, Sampling};
pub use policy::spec::PolicySpec;
pub use policy::{Action, ActionMask, Policy};
