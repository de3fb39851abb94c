"""Trainer configuration: YAML merged over these defaults (the paper's values)."""

from __future__ import annotations

import copy

import yaml

DEFAULTS = {
    "seed": 0,
    "max_steps": 15_000_000,  # agent steps (decisions summed over agents), as ML-Agents counts
    "checkpoint_minutes": 5.0,
    "log_every_updates": 1,
    "torch_threads": 1,  # 1: fastest on a shared 2-core machine (OpenMP spinning under load is ruinous); 0: torch default
    "env": {
        "worlds": 40,  # M; buffer = time_horizon * worlds * agents
        "agents": 4,
        "max_steps": 20_000,  # physics steps per episode
        "threads": 1,  # sim threads (1 = stepping on the calling thread)
        "reward": {  # DESIGN 7
            "simplex_weights": [1.0, 1.5, 2.0],
            "comm": -2.0,
            "collision": -5.0,
            "completion": 5000.0,
            "per_step": -0.2,
            "completion_fraction": 0.95,
        },
        "arena": None,  # [x_min, y_min, x_max, y_max] or None for the default
        "footprints": None,
    },
    "curriculum": {  # DESIGN 8; null disables (then obstacles/destroy below)
        "stage_steps": 5_000_000,  # agent steps per stage (the sim counts world decisions = stage_steps / agents)
        "n_o": 25,
        "n_l": 5,
        "max_obstacles": 15,
        "p_start": 0.05,
        "p_step": 0.05,
        "p_max": 0.5,
    },
    "obstacles": 0,
    "destroy": 0.0,
    "network": {"hidden_units": 256, "num_layers": 2},
    "poca": {
        "batch_size": 1024,  # agent samples per minibatch
        "time_horizon": 64,
        "learning_rate": 3.0e-4,
        "learning_rate_schedule": "linear",
        "beta": 5.0e-3,
        "epsilon": 0.2,
        "lambd": 0.95,
        "gamma": 0.99,
        "num_epoch": 3,
        "reward_strength": 1.0,  # ML-Agents' extrinsic 'strength'
        "max_grad_norm": None,
    },
    "bc": {  # behaviour-cloning initialisation from a scripted teacher (lcx_train/bc.py); off by default
        "enabled": False,
        "teacher": "greedy_plus",  # greedy | greedy_plus (lcx_train/teacher.py)
        "samples": 200_000,  # teacher-labelled agent decisions
        "worlds": 8,
        "episode_decisions": 1000,
        "obstacles": [0, 15],  # each collection episode draws its obstacle count from this range (p_l 0)
        "action_noise": 0.3,  # std of the noise on the teacher's [-1, 1] motion while collecting
        "observe_flip": 0.05,  # probability of flipping the teacher's observe flag while collecting
        "dagger_fraction": 0.0,  # share of the samples collected with the fitted actor driving (DAgger)
        "epochs": 4,
        "batch_size": 256,
        "learning_rate": 1.0e-3,
        "observe_weight": "auto",  # weight of the observe class in the cross-entropy, or "auto" (inverse frequency, cap 5)
        "log_sigma": -0.5,  # the actor's log sigma after the fit
        "critic_warmup_updates": 5,  # MA-POCA updates with the actor frozen, after the fit
        "keep_weight": 0.0,  # BC loss on each rollout (teacher labels) added to the MA-POCA loss, decaying to 0
        "keep_steps": 500_000,  # ... over this many agent steps
        "log_every": 200,  # fit minibatches between progress lines
    },
}


def _merge(base, over):
    out = copy.deepcopy(base)
    for k, v in (over or {}).items():
        if k not in out:
            raise KeyError(f"unknown config key {k!r}")
        if isinstance(out[k], dict) and isinstance(v, dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def load(path=None, overrides=None):
    cfg = copy.deepcopy(DEFAULTS)
    if path:
        with open(path) as f:
            cfg = _merge(cfg, yaml.safe_load(f) or {})
    if overrides:
        cfg = _merge(cfg, overrides)
    return cfg


def buffer_size(cfg):
    return cfg["poca"]["time_horizon"] * cfg["env"]["worlds"] * cfg["env"]["agents"]
