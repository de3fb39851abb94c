"""End-to-end trainer throughput (``python -m lcx_train bench --trainer CONFIG``): the real :class:`Trainer` on a
config, timed over whole updates (rollout + MA-POCA update), with where the time goes.

The figure is agent steps per wall second over ``updates`` updates after one warm-up update, the same quantity
as ``steps_per_s`` in a run's progress.csv. The parts: the rollout's env steps and actor sampling, the critic
pass that makes the advantages, and the minibatch passes (forward, backward, optimiser step).
"""

from __future__ import annotations

import tempfile
import time

from . import config
from .trainer import Trainer


class _Timed:
    """Wraps a bound method, adding its wall time to ``total``."""

    def __init__(self, fn):
        self.fn = fn
        self.total = 0.0

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.total += time.perf_counter() - t0


def measure(cfg, updates=3, overrides=None, log=None):
    """Runs 1 + ``updates`` updates of ``cfg`` (a path, dict or Config) in a scratch folder; returns the figures."""
    cfg = config.load(cfg, overrides or {}) if isinstance(cfg, str) else config.coerce(cfg)
    cfg = config.merge(cfg, {"max_steps": 10**12, "bc": {"enabled": False}, "checkpoint_minutes": 10**6})
    with tempfile.TemporaryDirectory() as scratch:
        tr = Trainer(cfg, scratch, quiet=True)
        tr.update(tr.collect())  # warm-up: allocator, oneDNN kernels
        adv = _Timed(tr._advantages)
        step = _Timed(tr._minibatch_step)
        tr._advantages, tr._minibatch_step = adv, step
        collect_s = env_s = 0.0
        steps0 = tr.steps
        t0 = time.perf_counter()
        for i in range(updates):
            c0 = time.perf_counter()
            roll = tr.collect()
            collect_s += time.perf_counter() - c0
            env_s += roll["env_time"]
            tr.update(roll)
            if log:
                log(f"trainer bench: update {i + 1}/{updates}, {tr.steps - steps0} agent steps, "
                    f"{time.perf_counter() - t0:.1f} s")
        wall = time.perf_counter() - t0
        steps = tr.steps - steps0
    update_s = wall - collect_s
    other = update_s - adv.total - step.total
    parts = {"rollout_env_s": env_s, "rollout_actor_s": collect_s - env_s, "advantages_s": adv.total,
             "minibatch_s": step.total, "update_other_s": other}
    return {
        "config_buffer": config.buffer_size(cfg), "updates": updates, "agent_steps": steps,
        "agent_steps_per_s": round(steps / wall, 1), "wall_s": round(wall, 2),
        "share": {k: round(v / wall, 3) for k, v in parts.items()},
        "seconds": {k: round(v, 2) for k, v in parts.items()},
    }
