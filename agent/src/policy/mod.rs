//! Policies: what the robot does at each decision.
//!
//! A [`Policy`] maps the encoded sensor grid (CHW `[4, 30, 30]`, the shared
//! encoder of `lcx_proto::sensor`) and an [`ActionMask`] to an [`Action`]:
//! a body-frame velocity command `(forward, right, rotate)` in `[-1, 1]` and
//! whether to observe (and so communicate) now. This module holds those
//! types; each policy lives in a submodule that imports them (and nothing
//! here imports a submodule):
//!
//! - [`onnx`]: a model in the ML-Agents 2.0 export layout (docs/design.md#6-policy-file-format), run
//!   with ONNX Runtime through `ort` on a copy pruned to the outputs it reads
//!   ([`onnx_prune`]), with the previous decision cached. Its declared
//!   tensors are checked at load time against the layout
//!   ([`onnx_layout`]); a mismatching model is refused with
//!   [`onnx_layout::ModelError`].
//! - [`greedy`]: the sanity baseline of docs/design.md#9-baselines.
//! - [`lcca`]: the LCCA frontier baseline of docs/design.md#9-baselines, planning from the
//!   server's `POST /v1/lcca/plan` ([`lcca_http`]).
//! - [`spec`]: which policy the command line names, and building it.

pub mod greedy;
pub mod lcca;
pub mod lcca_http;
pub mod onnx;
pub mod onnx_layout;
pub mod onnx_prune;
pub mod spec;

use lcx_proto::drive::Drive;
use lcx_proto::grid_sensor::EncoderLayout;
use lcx_proto::sensor::{OBS_LEN, Scan};
pub use lcx_proto::sim_api::WakeOn;

/// Continuous action size: forward, right, rotate.
pub const CONT_ACTIONS: usize = 3;
/// Discrete branch size: 0 = keep going, 1 = observe and communicate.
pub const OBSERVE_BRANCH: usize = 2;

/// One decision.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Action {
    /// Forward speed command, `[-1, 1]` (x 2 m/s).
    pub forward: f32,
    /// Rightward speed command, `[-1, 1]` (x 2 m/s).
    pub right: f32,
    /// Turn rate command, `[-1, 1]` (x 5 pi / 3 rad/s), > 0 counter-clockwise.
    pub rotate: f32,
    /// Observe now: the landmarks in sight form an observation sent to the server.
    pub observe: bool,
    /// Decision ticks to keep this command before deciding again (0 and 1
    /// both mean: decide at the next tick). A hint: the agent may decide
    /// sooner (`--no-hold`, a `wake` condition), and tells the policy how many
    /// ticks really passed in [`Sensed::elapsed`].
    pub hold: u32,
    /// What should end the hold early (the sim watches for it).
    pub wake: WakeOn,
}

impl Action {
    /// `[forward, right, rotate]`, each clamped to `[-1, 1]` (NaN becomes 0).
    pub fn command(&self) -> [f32; 3] {
        let c = |v: f32| if v.is_nan() { 0.0 } else { v.clamp(-1.0, 1.0) };
        [c(self.forward), c(self.right), c(self.rotate)]
    }
}

/// Which choices of the observe branch are allowed (ML-Agents `action_masks`,
/// one branch of size 2: index 0 = don't observe, 1 = observe).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ActionMask {
    pub observe_allowed: bool,
}

impl Default for ActionMask {
    fn default() -> Self {
        Self {
            observe_allowed: true,
        }
    }
}

impl ActionMask {
    /// As the model input: 1.0 = allowed.
    pub fn as_input(&self) -> [f32; OBSERVE_BRANCH] {
        [1.0, if self.observe_allowed { 1.0 } else { 0.0 }]
    }
}

/// What a policy gets at a decision.
pub struct Sensed<'a> {
    /// The encoded grid, CHW `[4, 30, 30]`.
    pub obs: &'a [f32; OBS_LEN],
    /// The raw scan (body frame), for baselines that need more than the grid.
    pub scan: &'a Scan,
    /// Landmarks in line of sight that are not in the agent's complex yet
    /// (neither in the replica nor in its own pending observations).
    pub undetected_in_sight: usize,
    /// Decision ticks since the previous decision (0 at the first one; 1
    /// without holds, unless a realtime agent fell behind).
    pub elapsed: u32,
}

/// Errors while deciding.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("inference failed")]
    Inference(#[source] ort::Error),
    #[error("model output `{tensor}` cannot be read as float32")]
    ReadOutput {
        tensor: &'static str,
        #[source]
        source: ort::Error,
    },
    #[error("model output `{tensor}`: {problem}")]
    BadOutput {
        tensor: &'static str,
        problem: String,
    },
}

/// What a policy learns when its robot registers with the sim.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// The agent id used with the server.
    pub agent: u64,
    /// Seconds of world time per decision.
    pub decision_period_s: f32,
    /// How the world moves robots (LCCA plans at its cruise speed).
    pub drive: Drive,
}

impl Registration {
    /// A registration in a `bounded`-drive world (tests).
    pub fn bounded(agent: u64, decision_period_s: f32) -> Self {
        Registration {
            agent,
            decision_period_s,
            drive: Drive::Bounded,
        }
    }
}

/// A policy: one decision per call.
pub trait Policy: Send {
    /// Short name for logs and metrics.
    fn name(&self) -> &str;
    /// Decide. With `mask.observe_allowed == false` the answer must not observe.
    fn decide(&mut self, sensed: &Sensed<'_>, mask: ActionMask) -> Result<Action, PolicyError>;
    /// Called once after registration with the sim.
    fn on_registered(&mut self, _reg: &Registration) {}
    /// The grid layout this policy reads, given the world's: a learned
    /// policy reads the world's (the default); a hand-written one may read
    /// the one it was written for.
    fn encoder(&self, world: EncoderLayout) -> EncoderLayout {
        world
    }
    /// Policy-specific counters for the exit summary (`policy_stats`).
    fn stats(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
    /// The policy asks the server at every decision (LCCA's planner), so
    /// it cannot run where the server is reachable only near the base
    /// (`--comms radio`).
    fn plans_on_the_server(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_command_is_clamped() {
        let a = Action {
            forward: 3.0,
            right: -7.0,
            rotate: f32::NAN,
            ..Action::default()
        };
        assert_eq!(a.command(), [1.0, -1.0, 0.0]);
    }
}
