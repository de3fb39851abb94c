//! What the LCX processes share.
//!
//! - [`complex`]: the landmark complex (simplices up to dimension 2, an
//!   append-only change log with versions, deltas for replicas, the curve of
//!   counts per observation).
//! - [`drive`]: the robot's speed and turn-rate limits, the physics step and
//!   the decision period.
//! - [`server_api`]: the JSON bodies of the server's HTTP API.
//! - [`sim_api`]: the JSON bodies of the sim server's HTTP API.
//! - [`agent_api`]: what an agent process reports (its run summary and
//!   metrics snapshot) and how it reaches the sim.
//! - [`sensor`]: what a robot's sensor returns (a scan in its body frame) and
//!   the one encoder that turns a scan into the policy's 4 x 30 x 30 grid.

pub mod agent_api;
pub mod complex;
pub mod drive;
pub mod sensor;
pub mod server_api;
pub mod sim_api;

pub use complex::{Delta, LandmarkComplex, LandmarkId, Simplex};
