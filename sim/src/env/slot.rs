//! One world of the batch and one decision of it: observations merged into
//! the world's complex, the motion, contacts, rewards and the episode's end.

use lcx_proto::LandmarkComplex;
use lcx_proto::sensor::{OBS_LEN, Scan};

use super::{AgentAction, EnvConfig, WorldInfo};
use crate::scenario::MapFile;
use crate::world::World;

/// One world of the batch: its physics, its global complex, when each
/// agent last synced, and the scans its agents received.
pub(super) struct Slot {
    pub(super) world: World,
    pub(super) complex: LandmarkComplex,
    /// Observation count at which each landmark entered the complex.
    pub(super) first_seen: Vec<u64>,
    /// Per agent: observation count at its last sync.
    pub(super) synced: Vec<u64>,
    pub(super) scans: Vec<Scan>,
    pub(super) info: WorldInfo,
    pub(super) done: bool,
}

impl Slot {
    /// A fresh world on `map`: agents at their start poses, their first
    /// scans, an empty complex.
    pub(super) fn from_map(map: MapFile, cfg: &EnvConfig, episode: u64) -> Slot {
        let n = cfg.agents;
        let info = WorldInfo {
            episode,
            seed: map.seed,
            alive_landmarks: map.alive_landmarks(),
            obstacles: map.obstacles.len(),
            destroy: map.destroy,
            ..Default::default()
        };
        let nl = map.landmarks.len();
        let mut world = World::new(map, cfg.world.clone());
        world.add_start_agents(n);
        let mut scans = vec![Scan::default(); n];
        for (i, s) in scans.iter_mut().enumerate() {
            world.scan_into(i, s);
        }
        Slot {
            world,
            // The reward needs counts only; Betti numbers would cost every step.
            complex: LandmarkComplex::without_homology(),
            first_seen: vec![u64::MAX; nl],
            synced: vec![0; n],
            scans,
            info,
            done: false,
        }
    }
}

#[inline]
pub(super) fn is_detected(s: &Slot, a: usize, id: u32) -> bool {
    s.first_seen
        .get(id as usize)
        .is_some_and(|&f| f <= s.synced[a])
}

pub(super) fn encode_slot(slot: &Slot, obs: &mut [f32]) {
    for (a, out) in obs.chunks_exact_mut(OBS_LEN).enumerate() {
        let layout = slot.world.config().encoder;
        layout.encode_into(&slot.scans[a], |id| is_detected(slot, a, id), out);
    }
}

/// Returns (terminated, truncated).
pub(super) fn step_slot(
    slot: &mut Slot,
    acts: &[AgentAction],
    rew: &mut [f32],
    grp: &mut f32,
    cfg: &EnvConfig,
) -> (bool, bool) {
    let rc = &cfg.reward;
    rew.fill(0.0);
    slot.info.reset = false;
    let mut ids = Vec::new();
    for (a, act) in acts.iter().enumerate() {
        if act.observe {
            slot.scans[a].visible_ids_into(&mut ids);
            let before = slot.complex.observations();
            let new_vertices: Vec<u32> = ids
                .iter()
                .copied()
                .filter(|&id| !slot.complex.contains_vertex(id))
                .collect();
            let added = match slot.complex.insert_observation(&ids) {
                Ok(a) => a,
                Err(e) => {
                    tracing::warn!(error = %e, "observation refused by the complex");
                    Default::default()
                }
            };
            let obs_no = slot.complex.observations();
            debug_assert_eq!(obs_no, before + 1);
            for id in new_vertices {
                if let Some(f) = slot.first_seen.get_mut(id as usize) {
                    *f = (*f).min(obs_no);
                }
            }
            slot.synced[a] = obs_no;
            rew[a] += rc.simplices(added.new) + rc.comm;
        }
        slot.world.set_action(a, act.motion);
    }
    slot.world.decision_step();
    let steps = slot.world.config().decision_steps as u64;
    slot.info.steps += steps;
    for (a, r) in rew.iter_mut().enumerate().take(acts.len()) {
        let c = slot.world.clear_events(a);
        slot.info.collisions += c as u64;
        *r += rc.collision * c as f32;
    }
    *grp = rc.per_step * steps as f32;
    let counts = slot.complex.counts();
    let alive = slot.info.alive_landmarks as f32;
    let terminated = counts[0] as f32 >= rc.completion_fraction * alive;
    if terminated {
        *grp += rc.completion;
    }
    let truncated = !terminated && slot.info.steps >= cfg.max_steps;
    slot.done = terminated || truncated;
    slot.info.counts = counts;
    slot.info.observations = slot.complex.observations();
    slot.info.episode_return +=
        rew.iter().map(|r| *r as f64).sum::<f64>() + (*grp as f64) * acts.len() as f64;
    for (a, s) in slot.scans.iter_mut().enumerate() {
        slot.world.scan_into(a, s);
    }
    (terminated, truncated)
}
