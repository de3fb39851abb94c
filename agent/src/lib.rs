//! One LCX robot (DESIGN section 2): sensor encoding (the shared encoder of
//! `lcx_proto::sensor`), a policy ([`policy`]), a local replica of the
//! landmark complex and an outbox of unacknowledged observations
//! ([`outbox`]), and the sense -> decide -> act loop against the sim
//! ([`runner`]). See `docs/agent.md`.

pub mod lcca;
pub mod metrics;
pub mod onnx_prune;
pub mod outbox;
pub mod policy;
pub mod runner;
pub mod runtime;

pub use policy::{
    Action, ActionMask, GreedyPolicy, OnnxOptions, OnnxPolicy, Policy, PolicySpec, Sampling,
};
