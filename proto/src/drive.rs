//! The robot's motion limits and timing: what an action of 1 means and how
//! often a robot decides. One home for numbers the sim (which applies them),
//! the agent (whose LCCA planner turns arcs into actions) and the training
//! teacher (through the Python bindings) all need, and the two drives
//! ([`Drive`]) that turn an action into motion.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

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

/// Unity drive: the velocity change each physics step adds at action 1,
/// m/s, per body axis (forward, right): Unity's `ForceMode.VelocityChange`.
pub const UNITY_DV_PER_STEP: f32 = 2.0;
/// Unity drive: linear drag, 1/s (each step `v <- v (1 - drag dt)`).
pub const UNITY_DRAG: f32 = 0.5;
/// Unity drive: above this speed, m/s, a step first scales the velocity
/// by [`UNITY_SPEED_CUT`].
pub const UNITY_SOFT_CAP: f32 = 5.0;
/// Unity drive: the factor applied above [`UNITY_SOFT_CAP`].
pub const UNITY_SPEED_CUT: f32 = 0.95;

/// How an action moves a robot (docs/design.md#3-world).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Drive {
    /// A velocity command, forward/right x [`MAX_SPEED`] and rotate x
    /// [`MAX_YAW_RATE`], tracked by bounded forces: a realistic slow robot.
    Bounded,
    /// What the authors' Unity rigid body does: each physics step adds a
    /// velocity change of [`UNITY_DV_PER_STEP`] x (forward, right) in the
    /// body frame, after cutting the velocity by [`UNITY_SPEED_CUT`] when it
    /// is above [`UNITY_SOFT_CAP`], then drag [`UNITY_DRAG`]; rotation is
    /// kinematic at rotate x [`MAX_YAW_RATE`]. Top speed about 33 m/s.
    /// `Default`: the paper's drive ([`crate::preset::WorldPreset::PAPER`]).
    #[default]
    Unity,
}

impl Drive {
    /// Both drives.
    pub const ALL: [Drive; 2] = [Drive::Bounded, Drive::Unity];

    /// The name used on command lines and in files (`bounded`, `unity`).
    pub fn name(self) -> &'static str {
        match self {
            Drive::Bounded => "bounded",
            Drive::Unity => "unity",
        }
    }

    /// Steady speed at forward = 1, right = 0, m/s: what a planner that
    /// drives segments at full speed should assume.
    pub fn cruise_speed(self) -> f32 {
        match self {
            Drive::Bounded => MAX_SPEED,
            Drive::Unity => {
                // fixed point of v <- (cut v + dv) (1 - drag dt)
                let keep = 1.0 - UNITY_DRAG * PHYSICS_DT_S;
                UNITY_DV_PER_STEP * keep / (1.0 - UNITY_SPEED_CUT * keep)
            }
        }
    }

    /// The most the speed can grow in one physics step, m/s (both axes at 1).
    pub fn max_speed_gain_per_step(self, max_accel: f32, dt: f32) -> f32 {
        match self {
            Drive::Bounded => max_accel * dt,
            Drive::Unity => UNITY_DV_PER_STEP * std::f32::consts::SQRT_2,
        }
    }
}

/// One physics step of the Unity drive's velocity law, world frame:
/// `v` the velocity before the step, `dv` the step's velocity change
/// (already rotated into the world frame). Shared by the rapier path and
/// the free-space shortcut so both integrate the same numbers.
pub fn unity_velocity_step(v: [f32; 2], dv: [f32; 2], dt: f32) -> [f32; 2] {
    let speed2 = v[0] * v[0] + v[1] * v[1];
    let cut = if speed2 > UNITY_SOFT_CAP * UNITY_SOFT_CAP {
        UNITY_SPEED_CUT
    } else {
        1.0
    };
    let keep = 1.0 - UNITY_DRAG * dt;
    [(v[0] * cut + dv[0]) * keep, (v[1] * cut + dv[1]) * keep]
}

impl fmt::Display for Drive {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A drive name that is neither `bounded` nor `unity`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown drive {0:?} (expected unity or bounded)")]
pub struct UnknownDrive(pub String);

impl FromStr for Drive {
    type Err = UnknownDrive;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Drive::ALL
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or_else(|| UnknownDrive(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_unity_drive_settles_at_its_cruise_speed() {
        let mut v = [0.0f32, 0.0];
        for _ in 0..2000 {
            v = unity_velocity_step(v, [UNITY_DV_PER_STEP, 0.0], PHYSICS_DT_S);
        }
        let cruise = Drive::Unity.cruise_speed();
        assert!((v[0] - cruise).abs() < 1e-3, "{} vs {cruise}", v[0]);
        assert!((30.0..35.0).contains(&cruise), "{cruise}");
        assert_eq!(Drive::Bounded.cruise_speed(), MAX_SPEED);
    }

    #[test]
    fn below_the_soft_cap_only_drag_slows() {
        let v = unity_velocity_step([4.0, 0.0], [0.0, 0.0], 0.02);
        assert!((v[0] - 4.0 * 0.99).abs() < 1e-6);
        let v = unity_velocity_step([10.0, 0.0], [0.0, 0.0], 0.02);
        assert!((v[0] - 10.0 * 0.95 * 0.99).abs() < 1e-5);
    }

    #[test]
    fn drive_names_round_trip() {
        for d in Drive::ALL {
            assert_eq!(d.name().parse::<Drive>(), Ok(d));
        }
        assert!("fast".parse::<Drive>().is_err());
    }
}
