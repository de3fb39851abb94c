//! The world's preset: how an action moves a robot and which grid layout a
//! policy reads. Every command line (`lcx`, `lcx-sim`), the batched
//! environment, the Python bindings and the training config take their
//! default from [`WorldPreset::default`], the paper's preset
//! (docs/design.md#3-world).

use serde::{Deserialize, Serialize};

use crate::drive::Drive;
use crate::grid_sensor::EncoderLayout;

/// A drive and an encoder layout, the two settings a policy file is tied to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct WorldPreset {
    /// How actions move robots.
    pub drive: Drive,
    /// The grid layout that turns a scan into the policy's observation.
    pub encoder: EncoderLayout,
}

impl WorldPreset {
    /// The paper's world: the authors' Unity rigid body and ML-Agents'
    /// GridSensor layout (the shipped `models/policy.onnx` reads it).
    pub const PAPER: Self = Self {
        drive: Drive::Unity,
        encoder: EncoderLayout::GridSensor,
    };
    /// The slow world: a 2 m/s velocity command tracked by bounded forces,
    /// and the `lcx` layout (`models/policy-bounded.onnx` reads it).
    pub const BOUNDED: Self = Self {
        drive: Drive::Bounded,
        encoder: EncoderLayout::Lcx,
    };
}

impl Default for WorldPreset {
    fn default() -> Self {
        Self::PAPER
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_the_paper_preset_and_each_part_defaults_to_it() {
        assert_eq!(WorldPreset::default(), WorldPreset::PAPER);
        assert_eq!(Drive::default(), WorldPreset::PAPER.drive);
        assert_eq!(EncoderLayout::default(), WorldPreset::PAPER.encoder);
        let json = serde_json::to_string(&WorldPreset::PAPER).unwrap();
        assert_eq!(json, r#"{"drive":"unity","encoder":"gridsensor"}"#);
    }
}
