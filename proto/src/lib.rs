//! What the LCX processes share.
//!
//! - [`complex`]: the landmark complex (simplices up to dimension 2, an
//!   append-only change log with versions, deltas for replicas, the curve of
//!   counts per observation).
//! - [`curve`]: the run's curve, counts after each observation, with its
//!   CSV form read back by column name.
//! - [`homology`]: the complex's Betti numbers over Z/2, kept current as
//!   simplices arrive.
//! - [`holes`]: the holes the obstacles make in the free space (ground
//!   truth for b1).
//! - [`drive`]: the robot's speed and turn-rate limits, the physics step and
//!   the decision period.
//! - [`faults_api`]: the fault proxy's setting and status (its command
//!   line and control API).
//! - [`server_api`]: the JSON bodies of the server's HTTP API.
//! - [`sim_api`]: the JSON bodies of the sim server's HTTP API.
//! - [`agent_api`]: what an agent process reports (its run summary and
//!   metrics snapshot) and how it reaches the sim.
//! - [`run_report`]: what `lcx up` reports about a finished run
//!   (`summary.json`), with its schema version.
//! - [`sensor`]: what a robot's sensor returns (a scan in its body frame) and
//!   the one encoder that turns a scan into the policy's 4 x 30 x 30 grid.
//! - [`grid_sensor`]: the same grid in ML-Agents' GridSensor layout (the
//!   paper's, and the default), and [`grid_sensor::EncoderLayout`], which
//!   picks one of the two.
//! - [`radio`]: the radio model of `--comms radio` (range cut by obstacles,
//!   seeded loss, a per-robot budget) and its settings.
//! - [`team`]: what robots share by radio: the grow-only observation set
//!   (a CRDT), its version vector and the anti-entropy messages.
//! - [`preset`]: [`preset::WorldPreset`], a drive and an encoder layout
//!   together, and the one place their defaults are defined.

pub mod agent_api;
pub mod complex;
pub mod curve;
pub mod drive;
pub mod faults_api;
pub mod grid_sensor;
pub mod holes;
pub mod homology;
mod id_hash;
pub mod preset;
pub mod radio;
pub mod run_report;
pub mod sensor;
pub mod server_api;
pub mod sim_api;
pub mod team;

pub use complex::{Delta, LandmarkComplex, LandmarkId, Simplex};

/// The one-line text of an error and its causes, each once (`a: b: c`):
/// what an error body or a Python exception carries, where there is no
/// `anyhow` to print the chain.
pub fn error_text(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut cause = error.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

#[cfg(test)]
mod tests {
    #[derive(Debug, thiserror::Error)]
    #[error("cannot load the map")]
    struct Outer(#[source] std::io::Error);

    #[test]
    fn error_text_names_every_cause_once() {
        let e = Outer(std::io::Error::other("disk on fire"));
        assert_eq!(super::error_text(&e), "cannot load the map: disk on fire");
    }
}
