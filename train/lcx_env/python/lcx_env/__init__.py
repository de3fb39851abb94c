"""LCX training environment for Python.

- :class:`BatchedEnv`: M worlds x N agents of the Rust sim (``lcx_sim::BatchedEnv``),
  numpy in and out, GIL released while stepping.
- :class:`Curriculum`: the sim's three-stage curriculum scheduler (docs/design.md#8-curriculum).
- :class:`LcxParallelEnv`: a PettingZoo ``ParallelEnv`` over one world.
- the encoder's constants, from ``lcx_proto::sensor`` (docs/design.md#5-sensor-encoding):
  ``OBS_SHAPE`` (CHANNELS, GRID, GRID), ``OBS_LEN``, ``GRID`` (cells per side, 1 m
  cells centred on the agent), ``CHANNELS``, the channel indices ``CH_UNDETECTED``,
  ``CH_AGENT``, ``CH_OBSTACLE``, ``CH_DETECTED``, ``SENSOR_RANGE``,
  ``AGENT_RADIUS`` and ``CELL_SIZE_M`` (metres), and :func:`cell_centres`, the
  body-frame (forward, left) centre of every cell, row-major [GRID * GRID, 2].
- :func:`betti`: the Betti numbers of a simplicial complex over Z/2 as the
  LCX server computes them (``lcx_proto::homology``).
- the defaults, defined once in Rust: :func:`default_preset` (the world preset
  a ``BatchedEnv`` gets without ``drive``/``encoder``,
  ``lcx_proto::preset::WorldPreset::default``), :func:`presets` (every named
  preset: ``paper``, ``bounded``) and :func:`default_reward` (the reward
  weights, ``lcx_sim::RewardConfig::default``, under ``BatchedEnv``'s keyword
  names). A ``BatchedEnv`` argument left at None takes them.
"""

from ._lcx_env import (
    AGENT_RADIUS,
    CELL_SIZE_M,
    CH_AGENT,
    CH_DETECTED,
    CH_OBSTACLE,
    CH_UNDETECTED,
    CHANNELS,
    GRID,
    OBS_LEN,
    OBS_SHAPE,
    SENSOR_RANGE,
    BatchedEnv,
    Curriculum,
    betti,
    cell_centres,
    default_preset,
    default_reward,
    presets,
)

__all__ = [
    "AGENT_RADIUS", "CELL_SIZE_M", "CH_AGENT", "CH_DETECTED", "CH_OBSTACLE", "CH_UNDETECTED", "CHANNELS", "GRID", "OBS_LEN",
    "OBS_SHAPE", "SENSOR_RANGE", "BatchedEnv", "Curriculum", "LcxParallelEnv", "betti", "cell_centres", "default_preset",
    "default_reward", "parallel_env", "presets",
]


def __getattr__(name):
    # the PettingZoo wrapper imports gymnasium/pettingzoo lazily
    if name in ("LcxParallelEnv", "parallel_env"):
        from . import pettingzoo_env

        return getattr(pettingzoo_env, name)
    raise AttributeError(name)
