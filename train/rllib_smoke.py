"""Smoke test of docs/training.md section 9: RLlib PPO on lcx_env.

One parameter-shared PPO policy ("shared") for every agent of
``lcx_env.LcxParallelEnv``, wrapped by RLlib's ``ParallelPettingZooEnv``,
trained for ``--iterations`` (default 2) ``algo.train()`` calls on the local
machine (no cluster, CPU only). Written for ray 2.61 (RLlib's new API
stack: RLModule / Learner / EnvRunner, ``DefaultModelConfig``).

Run it through ``scripts/smoke-rllib.sh`` (its own venv, .venv-rllib; ray
pins gymnasium). Writes ``<out>/result.json``; exits non-zero when the
iteration sampled no env steps.

Two things the env needs on the RLlib side:

- observations: lcx_env gives CHW ``Box(0, 1, (4, 30, 30))``; RLlib's default
  CNN encoder (``CNNEncoderConfig`` / ``TorchCNNEncoder``) takes channels-last
  ``[w, h, c]`` input and permutes it itself, so a CHW array would be read as
  a 4x30 image with 30 channels. ``HwcObs`` below transposes every
  observation to ``(30, 30, 4)`` before RLlib sees it.
- actions: the Dict ``{"move": Box(-1, 1, (3,)), "observe": Discrete(2)}``
  needs nothing: the default PPO RLModule's catalog maps Dict action spaces to
  a ``MultiDistribution`` (diagonal Gaussian for "move" + categorical for
  "observe"), and the env receives the Dict back per agent.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.metadata as md
import json
import math
import os
import platform
import sys
import time

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class HwcObs(ParallelEnv):
    """``LcxParallelEnv`` with observations transposed from (C, H, W) to (H, W, C)."""

    metadata = {"name": "lcx_v0_hwc", "render_modes": []}

    def __init__(self, **env_kwargs):
        from lcx_env import LcxParallelEnv

        self.inner = LcxParallelEnv(**env_kwargs)
        self.possible_agents = list(self.inner.possible_agents)
        self.render_mode = None
        c, h, w = self.inner.observation_space(self.possible_agents[0]).shape
        self._obs_space = spaces.Box(0.0, 1.0, (h, w, c), np.float32)

    @property
    def agents(self):
        return self.inner.agents

    def observation_space(self, agent):
        return self._obs_space

    def action_space(self, agent):
        return self.inner.action_space(agent)

    @staticmethod
    def _hwc(obs):
        return {a: np.ascontiguousarray(np.transpose(o, (1, 2, 0))) for a, o in obs.items()}

    def reset(self, seed=None, options=None):
        obs, infos = self.inner.reset(seed=seed, options=options)
        return self._hwc(obs), infos

    def step(self, actions):
        obs, rew, term, trunc, infos = self.inner.step(actions)
        return self._hwc(obs), rew, term, trunc, infos

    def close(self):
        self.inner.close()


def make_env(env_config):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    return ParallelPettingZooEnv(HwcObs(**dict(env_config)))


def set_stage_on_runner(env_runner, obstacles, destroy):
    """What a curriculum callback would run on every EnvRunner: reach each
    sub-env's ``BatchedEnv`` and call ``set_stage`` (episodes that start from
    then on use it). Returns how many envs were staged (0 on a runner without
    envs, e.g. the driver's local runner when there are remote ones)."""
    vec = getattr(env_runner, "env", None)
    if vec is None:
        return 0
    n = 0
    for sub in vec.envs:  # gymnasium sync vector env of MultiAgentEnv
        lcx = sub.unwrapped.par_env.inner  # ParallelPettingZooEnv -> HwcObs -> LcxParallelEnv
        lcx._env.set_stage(int(obstacles), float(destroy))
        n += 1
    return n


def version(dist):
    try:
        return md.version(dist)
    except md.PackageNotFoundError:
        return None


def scalar(x):
    """A JSON-friendly float (or None) from a metric value RLlib reports."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "rllib-smoke"))
    p.add_argument("--iterations", type=int, default=2)
    p.add_argument("--agents", type=int, default=4)
    p.add_argument("--obstacles", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=200, help="episode step limit (short, so episodes end)")
    p.add_argument("--train-batch", type=int, default=400, help="train_batch_size_per_learner (env steps)")
    p.add_argument("--minibatch", type=int, default=100)
    p.add_argument("--epochs", type=int, default=2)
    p.add_argument("--env-runners", type=int, default=1, help="0 = sample in the driver process")
    p.add_argument("--stage-obstacles", type=int, default=5,
                   help="after iteration 1, set_stage(this, 0.0) on every env runner's env (a curriculum step); -1 = off")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)

    t_start = time.time()
    import gymnasium
    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env
    t_import = time.time() - t_start

    torch.set_num_threads(max(1, (os.cpu_count() or 2)))
    versions = {
        "python": platform.python_version(), "ray": ray.__version__, "torch": torch.__version__,
        "gymnasium": gymnasium.__version__, "pettingzoo": version("pettingzoo"), "numpy": np.__version__,
        "lcx_env": version("lcx_env"),
    }
    print("rllib_smoke: versions", json.dumps(versions), flush=True)

    result = {
        "what": "one parameter-shared PPO policy on lcx_env.LcxParallelEnv via ParallelPettingZooEnv, local, CPU",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "host": {"cpus": os.cpu_count(), "cuda": bool(torch.cuda.is_available()), "platform": platform.platform()},
        "versions": versions,
        "install_seconds": scalar(os.environ.get("LCX_RLLIB_INSTALL_S")),
        "setup_seconds_this_run": scalar(os.environ.get("LCX_RLLIB_SETUP_S")),
        "args": vars(args),
        "ok": False,
    }

    def save():
        with open(os.path.join(args.out, "result.json"), "w") as f:
            json.dump(result, f, indent=2, sort_keys=False)
            f.write("\n")

    import lcx_env

    # the bounded world, which this smoke's recorded results were made on
    env_config = {"agents": args.agents, "obstacles": args.obstacles, "max_steps": args.max_steps, "seed": args.seed,
                  **lcx_env.presets()["bounded"]}
    register_env("lcx", make_env)

    config = (
        PPOConfig()
        .environment("lcx", env_config=env_config)
        .framework("torch")
        .multi_agent(
            policies={"shared"},
            # every agent_i maps to the one shared module (parameter sharing)
            policy_mapping_fn=lambda agent_id, episode, **kwargs: "shared",
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec()}),
            # conv_filters are [out_channels, kernel, stride] (padding "same"):
            # 30x30x4 -> 8x8x16 -> 4x4x32, flattened (512). On image input the
            # encoder is only the CNN; fcnet_hiddens is not used, the MLP after
            # it is head_fcnet_hiddens (policy and value heads each).
            model_config=DefaultModelConfig(
                conv_filters=[[16, 8, 4], [32, 4, 2]], conv_activation="silu",
                head_fcnet_hiddens=[256], head_fcnet_activation="silu", vf_share_layers=True,
            ),
        )
        .env_runners(num_env_runners=args.env_runners, num_envs_per_env_runner=1,
                     rollout_fragment_length="auto", sample_timeout_s=600)
        .learners(num_learners=0, num_gpus_per_learner=0)
        .training(train_batch_size_per_learner=args.train_batch, minibatch_size=args.minibatch,
                  num_epochs=args.epochs, lr=3e-4, gamma=0.99, lambda_=0.95, clip_param=0.2,
                  entropy_coeff=5e-3, vf_loss_coeff=0.5)
        .debugging(seed=args.seed, log_level="WARN")
    )

    try:
        t0 = time.time()
        ray.init(num_cpus=os.cpu_count() or 2, include_dashboard=False, log_to_driver=True,
                 configure_logging=True, logging_level="warning")
        t_ray = time.time() - t0
        t0 = time.time()
        algo = config.build_algo()
        t_build = time.time() - t0
        print(f"rllib_smoke: imports {t_import:.1f} s, ray.init {t_ray:.1f} s, build {t_build:.1f} s", flush=True)
        module = algo.get_module("shared")
        n_params = sum(p.numel() for p in module.parameters())
        print(f"rllib_smoke: module 'shared' {type(module).__name__}, {n_params} parameters", flush=True)
        print(module, flush=True)
        result.update({"seconds_import": round(t_import, 2), "seconds_ray_init": round(t_ray, 2),
                       "seconds_build": round(t_build, 2), "module_class": type(module).__name__,
                       "module_parameters": int(n_params), "iterations": []})

        for it in range(args.iterations):
            if it == 1 and args.stage_obstacles >= 0:
                staged = algo.env_runner_group.foreach_env_runner(
                    lambda r: set_stage_on_runner(r, args.stage_obstacles, 0.0))
                result["staged_envs"] = int(sum(staged))
                print(f"rllib_smoke: set_stage({args.stage_obstacles}, 0.0) on {sum(staged)} env(s) "
                      f"(per runner, local first: {staged})", flush=True)
            t0 = time.time()
            res = algo.train()
            wall = time.time() - t0
            er = res.get("env_runners", {})
            lr = res.get("learners", {}).get("shared", {})
            rec = {
                "iteration": it + 1,
                "wall_seconds": round(wall, 2),
                "env_steps_sampled": scalar(er.get("num_env_steps_sampled")),
                "env_steps_sampled_lifetime": scalar(res.get("num_env_steps_sampled_lifetime",
                                                             er.get("num_env_steps_sampled_lifetime"))),
                "agent_steps_sampled": scalar(sum(v for v in (er.get("num_agent_steps_sampled") or {}).values())
                                              if isinstance(er.get("num_agent_steps_sampled"), dict)
                                              else er.get("num_agent_steps_sampled")),
                "episodes": scalar(er.get("num_episodes")),
                "episode_return_mean": scalar(er.get("episode_return_mean")),
                "episode_len_mean": scalar(er.get("episode_len_mean")),
                "learner_shared": {k: scalar(v) for k, v in sorted(lr.items()) if scalar(v) is not None},
                "time_this_iter_s": scalar(res.get("time_this_iter_s")),
            }
            result["iterations"].append(rec)
            print(f"rllib_smoke: iteration {it + 1}: {wall:.1f} s wall, env steps {rec['env_steps_sampled']}, "
                  f"episodes {rec['episodes']}, return mean {rec['episode_return_mean']}", flush=True)
            print("rllib_smoke: learner 'shared' metrics:", json.dumps(rec["learner_shared"]), flush=True)
            print("rllib_smoke: result keys:", sorted(res.keys()), flush=True)
            print("rllib_smoke: env_runners keys:", sorted(er.keys()), flush=True)
        algo.stop()
    except Exception as e:  # record what failed, then fail
        import traceback

        traceback.print_exc()
        result["error"] = f"{type(e).__name__}: {e}"[:2000]
        result["seconds_total"] = round(time.time() - t_start, 2)
        save()
        return 1
    finally:
        if ray.is_initialized():
            ray.shutdown()

    steps = sum((r["env_steps_sampled"] or 0) for r in result["iterations"])
    result["env_steps_sampled_total"] = steps
    result["seconds_total"] = round(time.time() - t_start, 2)
    result["ok"] = steps > 0
    save()
    print(f"rllib_smoke: {'OK' if result['ok'] else 'FAILED'}: {steps:.0f} env steps in "
          f"{len(result['iterations'])} iteration(s); total {result['seconds_total']} s", flush=True)
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
