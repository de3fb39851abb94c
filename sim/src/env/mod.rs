//! The batched training environment: M independent worlds x N agents,
//! stepped one decision (5 physics steps) at a time, observations encoded
//! with the shared encoder of the world's layout
//! ([`lcx_proto::grid_sensor::EncoderLayout`]), rewards of docs/design.md#7-reward
//! computed with the shared [`LandmarkComplex`].
//!
//! Per agent and decision the action is `[forward, right, rotate]` plus a
//! discrete `observe` flag (1 = observe and communicate now): the ids of the
//! landmarks in line of sight in the scan the agent just received form one
//! observation, merged into its world's global complex; the agent's detected
//! set (channel 3 of its grid) becomes the global complex's vertex set at
//! that moment, as a replica synced by the server's answer would be.
//!
//! Order within `step`: observations (on the state the agents saw), motion
//! (physics), contacts, group rewards and ends, then the next observations.
//!
//! Episodes end with `terminated` (the complex holds at least
//! `completion_fraction` of the surviving landmarks) or `truncated`
//! (`max_steps` physics steps). A finished world is reset on the next call
//! to `step` (its actions are ignored then, its rewards are 0 and
//! `info.reset` is true), Gymnasium's "next-step" autoreset.
//!
//! - this file: [`EnvConfig`], [`BatchedEnv`] (reset, step, the outputs),
//!   episode seeds;
//! - `slot`: one world of the batch and one decision of it;
//! - `reward`: [`RewardConfig`], the reward weights and their defaults.

use lcx_proto::LandmarkComplex;
use lcx_proto::sensor::{OBS_LEN, Scan};
use rayon::prelude::*;

use crate::SimError;
use crate::curriculum::{Curriculum, StageParams};
use crate::scenario::{MapFile, ObstacleSpec, ScenarioConfig};
use crate::world::{World, WorldConfig};

mod reward;
mod slot;
#[cfg(test)]
mod tests;

pub use reward::RewardConfig;
use slot::{Slot, encode_slot, is_detected, step_slot};

/// Configuration of a [`BatchedEnv`].
#[derive(Debug, Clone)]
pub struct EnvConfig {
    /// M.
    pub worlds: usize,
    /// N agents per world.
    pub agents: usize,
    /// Scenario template; its seed is replaced per episode and, when a
    /// curriculum is set, its obstacle count and p_l come from it.
    pub scenario: ScenarioConfig,
    pub world: WorldConfig,
    pub reward: RewardConfig,
    /// Episode length limit in physics steps.
    pub max_steps: u64,
    /// 1: step worlds on the calling thread; 0: rayon's global pool (all
    /// cores); k > 1: a private pool of k threads.
    pub threads: usize,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            worlds: 1,
            agents: 4,
            scenario: ScenarioConfig::default(),
            world: WorldConfig::default(),
            reward: RewardConfig::default(),
            max_steps: 20_000,
            threads: 1,
        }
    }
}

/// One agent's action for one decision.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AgentAction {
    /// `[forward, right, rotate]`, clamped to [-1, 1].
    pub motion: [f32; 3],
    /// Observe and communicate now.
    pub observe: bool,
}

/// Per-world information after a step or reset.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WorldInfo {
    /// Episode number of this world (0 for the first).
    pub episode: u64,
    /// Seed of the current map.
    pub seed: u64,
    /// Physics steps in this episode.
    pub steps: u64,
    /// Simplex counts of the world's global complex.
    pub counts: [u64; 3],
    /// Observations merged into the complex.
    pub observations: u64,
    /// Landmarks not destroyed.
    pub alive_landmarks: usize,
    /// Contacts started in this episode (all agents).
    pub collisions: u64,
    /// Obstacles and p_l of the current map.
    pub obstacles: usize,
    pub destroy: f32,
    /// This step reset the world (actions were ignored).
    pub reset: bool,
    /// Sum of all rewards (individual and group, all agents) in this episode.
    pub episode_return: f64,
}

/// M worlds x N agents.
pub struct BatchedEnv {
    cfg: EnvConfig,
    slots: Vec<Slot>,
    obs: Vec<f32>,
    rewards: Vec<f32>,
    group_rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    pool: Option<rayon::ThreadPool>,
    base_seed: u64,
    curriculum: Option<Curriculum>,
    /// Decisions stepped, summed over worlds (the curriculum's clock).
    total_decisions: u64,
}

fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Seed of episode `episode` of world `world` under base seed `base`.
pub fn episode_seed(base: u64, world: usize, episode: u64) -> u64 {
    mix(base ^ mix((world as u64) << 32 ^ episode))
}

impl BatchedEnv {
    /// Build and reset with seed 0.
    pub fn new(cfg: EnvConfig) -> Result<BatchedEnv, SimError> {
        if cfg.worlds == 0 || cfg.agents == 0 {
            return Err(SimError::Config("worlds and agents must be >= 1".into()));
        }
        let mut scenario = cfg.scenario.clone();
        scenario.agents = cfg.agents;
        scenario.validate()?;
        let pool = match cfg.threads {
            0 | 1 => None,
            k => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(k)
                    .build()
                    .map_err(|source| SimError::ThreadPool { threads: k, source })?,
            ),
        };
        let (m, n) = (cfg.worlds, cfg.agents);
        let mut env = BatchedEnv {
            cfg: EnvConfig { scenario, ..cfg },
            slots: Vec::with_capacity(m),
            obs: vec![0.0; m * n * OBS_LEN],
            rewards: vec![0.0; m * n],
            group_rewards: vec![0.0; m],
            terminated: vec![false; m],
            truncated: vec![false; m],
            pool,
            base_seed: 0,
            curriculum: None,
            total_decisions: 0,
        };
        for w in 0..m {
            let slot = env.make_slot(w, 0)?;
            env.slots.push(slot);
        }
        env.reset(0)?;
        Ok(env)
    }

    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }
    pub fn num_worlds(&self) -> usize {
        self.cfg.worlds
    }
    pub fn num_agents(&self) -> usize {
        self.cfg.agents
    }

    /// Drive obstacle count and p_l of future episodes from a curriculum;
    /// the env reports finished episodes to it.
    pub fn set_curriculum(&mut self, c: Option<Curriculum>) {
        self.curriculum = c;
    }
    pub fn curriculum(&self) -> Option<&Curriculum> {
        self.curriculum.as_ref()
    }

    /// Replace the scenario template for future resets (seed is ignored).
    pub fn set_scenario(&mut self, mut s: ScenarioConfig) -> Result<(), SimError> {
        s.agents = self.cfg.agents;
        s.validate()?;
        self.cfg.scenario = s;
        Ok(())
    }

    fn scenario_for(&self, seed: u64) -> ScenarioConfig {
        let mut s = self.cfg.scenario.clone();
        s.seed = seed;
        if let Some(c) = &self.curriculum {
            let StageParams {
                obstacles, destroy, ..
            } = c.current();
            s.obstacles = ObstacleSpec::Count(obstacles);
            s.destroy = destroy;
        }
        s
    }

    fn make_slot(&self, w: usize, episode: u64) -> Result<Slot, SimError> {
        let seed = episode_seed(self.base_seed, w, episode);
        let map = MapFile::generate(&self.scenario_for(seed))?;
        Ok(Slot::from_map(map, &self.cfg, episode))
    }
    /// Reset every world with maps derived from `seed`.
    pub fn reset(&mut self, seed: u64) -> Result<&[f32], SimError> {
        self.base_seed = seed;
        for w in 0..self.cfg.worlds {
            let slot = self.make_slot(w, 0)?;
            self.slots[w] = slot;
        }
        self.rewards.fill(0.0);
        self.group_rewards.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        let per = self.cfg.agents * OBS_LEN;
        for (slot, obs) in self.slots.iter().zip(self.obs.chunks_exact_mut(per)) {
            encode_slot(slot, obs);
        }
        Ok(&self.obs)
    }

    /// Reset world `w` onto an explicit map (tests, parity checks, replay).
    pub fn reset_world_with_map(&mut self, w: usize, map: MapFile) -> Result<(), SimError> {
        map.validate()?;
        let episode = self.slots[w].info.episode;
        let slot = Slot::from_map(map, &self.cfg, episode);
        let per = self.cfg.agents * OBS_LEN;
        encode_slot(&slot, &mut self.obs[w * per..(w + 1) * per]);
        self.slots[w] = slot;
        self.terminated[w] = false;
        self.truncated[w] = false;
        Ok(())
    }

    /// One decision for every world. `actions` has M*N entries, world-major.
    pub fn step(&mut self, actions: &[AgentAction]) -> Result<(), SimError> {
        let (m, n) = (self.cfg.worlds, self.cfg.agents);
        if actions.len() != m * n {
            return Err(SimError::Config(format!(
                "step needs {} actions (worlds x agents), got {}",
                m * n,
                actions.len()
            )));
        }
        // next-step autoreset: generate new maps first (cheap, serial, needs the curriculum)
        let mut fresh: Vec<Option<Slot>> = (0..m).map(|_| None).collect();
        for (w, f) in fresh.iter_mut().enumerate() {
            if self.slots[w].done {
                let episode = self.slots[w].info.episode + 1;
                *f = Some(self.make_slot(w, episode)?);
            }
        }
        let per = n * OBS_LEN;
        let cfg = &self.cfg;
        let mut jobs: Vec<Job<'_>> = self
            .slots
            .iter_mut()
            .zip(fresh)
            .zip(self.obs.chunks_exact_mut(per))
            .zip(self.rewards.chunks_exact_mut(n))
            .zip(self.group_rewards.iter_mut())
            .zip(self.terminated.iter_mut().zip(self.truncated.iter_mut()))
            .zip(actions.chunks_exact(n))
            .map(
                |((((((slot, fresh), obs), rew), grp), (term, trunc)), acts)| Job {
                    slot,
                    fresh,
                    obs,
                    rew,
                    grp,
                    term,
                    trunc,
                    acts,
                },
            )
            .collect();
        match (&self.pool, cfg.threads) {
            (_, 1) => jobs.iter_mut().for_each(|j| j.run(cfg)),
            (Some(pool), _) => pool.install(|| jobs.par_iter_mut().for_each(|j| j.run(cfg))),
            (None, _) => jobs.par_iter_mut().for_each(|j| j.run(cfg)),
        }
        drop(jobs);
        self.total_decisions += m as u64;
        if let Some(c) = &mut self.curriculum {
            for w in 0..m {
                if self.slots[w].done {
                    c.episode_finished(self.total_decisions);
                }
            }
        }
        Ok(())
    }

    /// [`step`](Self::step) from flat arrays (for bindings): `motion` is
    /// `[M*N, 3]` row-major, `observe` is `[M*N]` (nonzero = observe).
    pub fn step_arrays(&mut self, motion: &[f32], observe: &[u8]) -> Result<(), SimError> {
        let k = self.cfg.worlds * self.cfg.agents;
        if motion.len() != 3 * k || observe.len() != k {
            return Err(SimError::Config(format!(
                "step_arrays needs motion [{k}, 3] and observe [{k}], got {} and {}",
                motion.len(),
                observe.len()
            )));
        }
        let acts: Vec<AgentAction> = motion
            .chunks_exact(3)
            .zip(observe)
            .map(|(m, &o)| AgentAction {
                motion: [m[0], m[1], m[2]],
                observe: o != 0,
            })
            .collect();
        self.step(&acts)
    }

    /// Observations, `[M*N, 4, 30, 30]` flattened, world-major then agent.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }
    /// Individual rewards of the last step, `[M*N]`.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }
    /// Group rewards of the last step, `[M]` (shared by the world's agents).
    pub fn group_rewards(&self) -> &[f32] {
        &self.group_rewards
    }
    /// `[M]`: the episode ended by completion in the last step.
    pub fn terminations(&self) -> &[bool] {
        &self.terminated
    }
    /// `[M]`: the episode hit `max_steps` in the last step.
    pub fn truncations(&self) -> &[bool] {
        &self.truncated
    }
    pub fn info(&self, w: usize) -> &WorldInfo {
        &self.slots[w].info
    }
    pub fn world(&self, w: usize) -> &World {
        &self.slots[w].world
    }
    pub fn complex(&self, w: usize) -> &LandmarkComplex {
        &self.slots[w].complex
    }
    /// The scan agent `a` of world `w` received with the current observation.
    pub fn scan(&self, w: usize, a: usize) -> &Scan {
        &self.slots[w].scans[a]
    }
    /// Whether landmark `id` is in agent `a`'s detected set.
    pub fn detected(&self, w: usize, a: usize, id: u32) -> bool {
        let s = &self.slots[w];
        is_detected(s, a, id)
    }
    /// Decisions stepped so far, summed over worlds.
    pub fn total_decisions(&self) -> u64 {
        self.total_decisions
    }
}

struct Job<'a> {
    slot: &'a mut Slot,
    fresh: Option<Slot>,
    obs: &'a mut [f32],
    rew: &'a mut [f32],
    grp: &'a mut f32,
    term: &'a mut bool,
    trunc: &'a mut bool,
    acts: &'a [AgentAction],
}

impl Job<'_> {
    fn run(&mut self, cfg: &EnvConfig) {
        if let Some(s) = self.fresh.take() {
            *self.slot = s;
            self.slot.info.reset = true;
            self.rew.fill(0.0);
            *self.grp = 0.0;
            *self.term = false;
            *self.trunc = false;
        } else {
            let (t, tr) = step_slot(self.slot, self.acts, self.rew, self.grp, cfg);
            *self.term = t;
            *self.trunc = tr;
        }
        encode_slot(self.slot, self.obs);
    }
}
