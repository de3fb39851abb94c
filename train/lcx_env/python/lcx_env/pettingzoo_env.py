"""PettingZoo ``ParallelEnv`` over one LCX world (N agents).

Spaces (the same objects on every call):

- observation: ``Box(0, 1, OBS_SHAPE, float32)``, OBS_SHAPE = (4, 30, 30) - the one-hot
  grid of docs/design.md#5-sensor-encoding;
- action: ``Dict({"move": Box(-1, 1, (3,), float32), "observe": Discrete(2)})`` -
  forward, right, rotate in [-1, 1], and 1 = observe and communicate now.

Rewards per agent are the training rewards of docs/design.md#7-reward as ML-Agents' POCA
sees them when ``reward_mode="poca"`` (default): the agent's individual
reward plus its group-mates' individual rewards plus the group reward.
``reward_mode="individual"`` gives individual + group reward only.

All agents of a world end together (completion terminates, the step limit
truncates), after which ``agents`` is empty and ``reset`` must be called.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ._lcx_env import OBS_SHAPE, BatchedEnv


class LcxParallelEnv(ParallelEnv):
    metadata = {"name": "lcx_v0", "render_modes": []}

    def __init__(self, agents: int = 4, obstacles: int = 0, destroy: float = 0.0, max_steps: int = 20_000,
                 reward_mode: str = "poca", seed: int = 0, **env_kwargs):
        if reward_mode not in ("poca", "individual"):
            raise ValueError("reward_mode must be 'poca' or 'individual'")
        self._n = agents
        self._reward_mode = reward_mode
        self._env = BatchedEnv(1, agents, seed, obstacles, destroy, max_steps=max_steps, **env_kwargs)
        self.possible_agents = [f"agent_{i}" for i in range(agents)]
        self.agents = []
        self.render_mode = None
        self._obs_space = spaces.Box(0.0, 1.0, tuple(OBS_SHAPE), np.float32)
        self._act_space = spaces.Dict({"move": spaces.Box(-1.0, 1.0, (3,), np.float32), "observe": spaces.Discrete(2)})
        self._obs = None
        self._seed = seed
        self._act_space.seed(int(seed))  # sampled actions are reproducible before any seeded reset too

    def observation_space(self, agent):
        return self._obs_space

    def action_space(self, agent):
        return self._act_space

    def _obs_dict(self, obs):
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._seed = int(seed)
            # seed the action space too (one object shared by all agents), so sampled actions are reproducible
            self._act_space.seed(int(seed))
        obs = self._env.reset(self._seed)
        # next reset without a seed gives a new map
        self._seed += 1
        self._obs = obs
        self.agents = list(self.possible_agents)
        return self._obs_dict(obs), {a: {} for a in self.agents}

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        cont = np.zeros((self._n, 3), np.float32)
        disc = np.zeros(self._n, np.uint8)
        for i, a in enumerate(self.possible_agents):
            act = actions.get(a)
            if act is None:
                continue
            cont[i] = np.asarray(act["move"], np.float32)
            disc[i] = int(act["observe"])
        obs, rew, term, trunc, info = self._env.step(cont, disc)
        group = float(info["group_rewards"][0])
        if self._reward_mode == "poca":
            total = rew.sum() + group
            r = np.full(self._n, total, np.float32)
        else:
            r = rew + group
        self._obs = obs
        agents = self.agents
        rewards = {a: float(r[i]) for i, a in enumerate(self.possible_agents) if a in agents}
        terms = {a: bool(term[i]) for i, a in enumerate(self.possible_agents) if a in agents}
        truncs = {a: bool(trunc[i]) for i, a in enumerate(self.possible_agents) if a in agents}
        winfo = {"counts": info["counts"][0].tolist(), "observations": int(info["observations"][0]),
                 "collisions": int(info["collisions"][0]), "steps": int(info["steps"][0])}
        infos = {a: dict(winfo, individual_reward=float(rew[i])) for i, a in enumerate(self.possible_agents) if a in agents}
        obs_d = {a: obs[i] for i, a in enumerate(self.possible_agents) if a in agents}
        if bool(term[0]) or bool(trunc[0]):
            self.agents = []
        return obs_d, rewards, terms, truncs, infos

    def state(self):
        if self._obs is None:
            raise RuntimeError("call reset() first")
        return np.array(self._obs)

    def render(self):
        return None

    def close(self):
        pass


def parallel_env(**kwargs) -> LcxParallelEnv:
    return LcxParallelEnv(**kwargs)
