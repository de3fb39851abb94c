//! The robot's motion limits and timing: what an action of 1 means and how
//! often a robot decides. One home for numbers the sim (which applies them),
//! the agent (whose LCCA planner turns arcs into actions) and the training
//! teacher (through the Python bindings) all need.

/// Forward and sideways speed at action 1, m/s.
pub const MAX_SPEED: f32 = 2.0;
/// Yaw rate at action 1, rad/s (300 deg/s).
pub const MAX_YAW_RATE: f32 = 5.0 * std::f32::consts::PI / 3.0;
/// One physics step, seconds (50 Hz).
pub const PHYSICS_DT_S: f32 = 0.02;
/// Physics steps per decision (an action is held this long).
pub const DECISION_STEPS: u32 = 5;
/// Time between two decisions, seconds (10 Hz).
pub const DECISION_PERIOD_S: f32 = PHYSICS_DT_S * DECISION_STEPS as f32;
