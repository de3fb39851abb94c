//! What the LCX processes share.
//!
//! - [`complex`]: the landmark complex (simplices up to dimension 2, an
//!   append-only change log with versions, deltas for replicas, the curve of
//!   counts per observation).
//! - [`homology`]: the complex's Betti numbers over Z/2, kept current as
//!   simplices arrive.
//! - [`holes`]: the holes the obstacles make in the free space (ground
//!   truth for b1).
//! - [`drive`]: the robot's speed and turn-rate limits, the physics step and
//!   the decision period.
//! - [`server_api`]: the JSON bodies of the server's HTTP API.
//! - [`sim_api`]: the JSON bodies of the sim server's HTTP API.
//! - [`agent_api`]: what an agent process reports (its run summary and
//!   metrics snapshot) and how it reaches the sim.
//! - [`sensor`]: what a robot's sensor returns (a scan in its body frame) and
//!   the one encoder that turns a scan into the policy's 4 x 30 x 30 grid.
//! - [`grid_sensor`]: the same grid in ML-Agents' GridSensor layout, and
//!   [`grid_sensor::EncoderLayout`], which picks one of the two (today's
//!   stays the default).

pub mod agent_api;
pub mod complex;
pub mod drive;
pub mod grid_sensor;
pub mod holes;
pub mod homology;
mod id_hash;
pub mod sensor;
pub mod server_api;
pub mod sim_api;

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
