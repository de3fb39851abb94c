//! The reward weights of docs/design.md#7-reward, defined once: the
//! batched environment, the Python bindings (`lcx_env.default_reward()`)
//! and the trainer's config all take them from [`RewardConfig::default`].

/// Reward weights (docs/design.md#7-reward).
#[derive(Debug, Clone, PartialEq)]
pub struct RewardConfig {
    /// Weights of newly added 0-, 1-, 2-simplices of an observation.
    pub simplex: [f32; 3],
    /// Per observation / communication.
    pub comm: f32,
    /// Per new contact with an obstacle, a wall or an agent.
    pub collision: f32,
    /// Group reward when the complex is complete.
    pub completion: f32,
    /// Group reward per physics step.
    pub per_step: f32,
    /// Fraction of surviving landmarks that counts as complete.
    pub completion_fraction: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            simplex: [1.0, 1.5, 2.0],
            comm: -2.0,
            collision: -5.0,
            completion: 5000.0,
            per_step: -0.2,
            completion_fraction: 0.95,
        }
    }
}

impl RewardConfig {
    /// The simplex part of an observation's reward: the weights times the
    /// 0-, 1- and 2-simplices it newly added.
    pub fn simplices(&self, new: [u64; 3]) -> f32 {
        self.simplex[0] * new[0] as f32
            + self.simplex[1] * new[1] as f32
            + self.simplex[2] * new[2] as f32
    }
}
