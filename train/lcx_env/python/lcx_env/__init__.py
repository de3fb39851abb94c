"""LCX training environment for Python.

- :class:`BatchedEnv`: M worlds x N agents of the Rust sim (``lcx_sim::BatchedEnv``),
  numpy in and out, GIL released while stepping.
- :class:`Curriculum`: the sim's three-stage curriculum scheduler (DESIGN 8).
- :class:`LcxParallelEnv`: a PettingZoo ``ParallelEnv`` over one world.
"""

from ._lcx_env import OBS_LEN, OBS_SHAPE, BatchedEnv, Curriculum

__all__ = ["OBS_LEN", "OBS_SHAPE", "BatchedEnv", "Curriculum", "LcxParallelEnv", "parallel_env"]


def __getattr__(name):
    # the PettingZoo wrapper imports gymnasium/pettingzoo lazily
    if name in ("LcxParallelEnv", "parallel_env"):
        from . import pettingzoo_env

        return getattr(pettingzoo_env, name)
    raise AttributeError(name)
