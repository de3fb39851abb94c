"""Trainer configuration: YAML merged over these defaults (the paper's values), as typed dataclasses.

The world preset (``env.drive``, ``env.encoder``) and the reward weights (``env.reward``) are not written here:
a field left at ``None`` takes the Rust default through the bindings (``lcx_env.default_preset()``,
``lcx_env.default_reward()``) when the config is built, so ``config.json`` and checkpoints record the values
a run used.

The sections nest as in the YAML files (``env.reward``, ``curriculum``,
``network``, ``poca``, ``bc``). :func:`load` and :func:`merge` take plain
nested dicts (a YAML file, ``--set`` overrides) over a :class:`Config`; a
key that is not a field is a :class:`ConfigError` naming it
(``unknown config key 'poca.learnig_rate'``), and so is a value of the
wrong type. Numbers are checked and converted: an int where a float is due
becomes a float, and a string that reads as a number (PyYAML reads ``1e-4``
without a dot as a string) becomes that number. ``curriculum: null``
disables the curriculum (then ``obstacles``/``destroy`` hold); a mapping
given where the default is null starts from that section's defaults.
Every numeric field is then checked against its valid range (:data:`RANGES`:
a learning rate above 0, gamma in (0, 1], counts of 1 or more,
probabilities in [0, 1], at most the sim's 64 agents, ...); a value outside
it is a :class:`ConfigError` naming the key, the value and the range
(``config key 'poca.gamma' = 1.5 is outside (0, 1]``).
Checkpoints and ``config.json`` hold :func:`to_dict`'s plain dict.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any

import yaml


class ConfigError(ValueError):
    """An unknown key, a value of the wrong type or a value out of its range in a trainer config."""


def _fill_from(obj, defaults: dict):
    """Sets every field of ``obj`` that is None to its entry in ``defaults``."""
    for f in dataclasses.fields(obj):
        if getattr(obj, f.name) is None:
            setattr(obj, f.name, defaults[f.name])


@dataclass
class Reward:
    """The reward weights (docs/design.md#7-reward); None: the Rust default (``lcx_env.default_reward()``)."""

    simplex_weights: list[float] | None = None  # 0-, 1-, 2-simplices newly added by an observation
    comm: float | None = None  # per observation / communication
    collision: float | None = None  # per contact started
    completion: float | None = None  # group reward when the complex is complete
    per_step: float | None = None  # group reward per physics step
    completion_fraction: float | None = None  # of the surviving landmarks, counts as complete

    def __post_init__(self):
        import lcx_env

        _fill_from(self, lcx_env.default_reward())


@dataclass
class Env:
    worlds: int = 40  # M; buffer = time_horizon * worlds * agents
    agents: int = 4
    max_steps: int = 20_000  # physics steps per episode
    threads: int = 1  # sim threads (1 = stepping on the calling thread)
    reward: Reward = field(default_factory=Reward)
    arena: list[float] | None = None  # [x_min, y_min, x_max, y_max] or None for the default
    footprints: list[float] | None = None
    # the world preset; None: the Rust default (lcx_env.default_preset())
    drive: str | None = None  # unity (the authors' Unity rigid body, the paper's) | bounded (2 m/s velocity command)
    encoder: str | None = None  # gridsensor (ML-Agents' GridSensor, the paper's) | lcx (row 0 ahead, a 15 m disk)

    def __post_init__(self):
        import lcx_env

        preset = lcx_env.default_preset()
        if self.drive is None:
            self.drive = preset["drive"]
        if self.encoder is None:
            self.encoder = preset["encoder"]


@dataclass
class Curriculum:  # docs/design.md#8-curriculum
    stage_steps: int = 5_000_000  # agent steps per stage (the sim counts world decisions = stage_steps / agents)
    n_o: int = 25
    n_l: int = 5
    max_obstacles: int = 15
    p_start: float = 0.05
    p_step: float = 0.05
    p_max: float = 0.5


@dataclass
class Network:
    hidden_units: int = 256
    num_layers: int = 2


@dataclass
class Poca:
    batch_size: int = 1024  # agent samples per minibatch
    time_horizon: int = 64
    learning_rate: float = 3.0e-4
    learning_rate_schedule: str = "linear"
    beta: float = 5.0e-3
    epsilon: float = 0.2
    lambd: float = 0.95
    gamma: float = 0.99
    num_epoch: int = 3
    reward_strength: float = 1.0  # ML-Agents' extrinsic 'strength'
    max_grad_norm: float | None = None


@dataclass
class BC:
    """Behaviour-cloning initialisation from a scripted teacher (lcx_train/bc.py); off by default."""

    enabled: bool = False
    teacher: str = "greedy_plus"  # greedy | greedy_plus (lcx_train/teacher.py)
    # the teacher's motion command is scaled by this: with the unity drive a command is an acceleration, and
    # 0.1 keeps the robot near the drive's 5 m/s soft cap where 1 would reach ~33 m/s
    teacher_speed: float = 1.0
    samples: int = 200_000  # teacher-labelled agent decisions
    worlds: int = 8
    episode_decisions: int = 1000
    # each collection episode draws its obstacle count from this (inclusive) range, p_l 0
    obstacles: list[int] = field(default_factory=lambda: [0, 15])
    action_noise: float = 0.3  # std of the noise on the teacher's [-1, 1] motion while collecting
    observe_flip: float = 0.05  # probability of flipping the teacher's observe flag while collecting
    dagger_fraction: float = 0.0  # share of the samples collected with the fitted actor driving (DAgger)
    epochs: int = 4
    batch_size: int = 256
    learning_rate: float = 1.0e-3
    observe_weight: float | str = "auto"  # weight of the observe class in the cross-entropy, or "auto" (inverse frequency, cap 5)
    log_sigma: float = -0.5  # the actor's log sigma after the fit
    critic_warmup_updates: int = 5  # MA-POCA updates with the actor frozen, after the fit
    keep_weight: float = 0.0  # BC loss on each rollout (teacher labels) added to the MA-POCA loss, decaying to 0
    keep_steps: int = 500_000  # ... over this many agent steps
    log_every: int = 200  # fit minibatches between progress lines

    def __post_init__(self):
        if isinstance(self.observe_weight, str) and self.observe_weight != "auto":
            raise ConfigError(f"config key 'bc.observe_weight': a number or 'auto', got {self.observe_weight!r}")


@dataclass
class Config:
    seed: int = 0
    max_steps: int = 15_000_000  # agent steps (decisions summed over agents), as ML-Agents counts
    checkpoint_minutes: float = 5.0
    log_every_updates: int = 1
    torch_threads: int | None = 1  # 1: fastest on a shared 2-core machine (OpenMP spinning under load is ruinous); 0/null: torch default
    env: Env = field(default_factory=Env)
    curriculum: Curriculum | None = field(default_factory=Curriculum)  # null disables (then obstacles/destroy below)
    obstacles: int = 0
    destroy: float = 0.0
    network: Network = field(default_factory=Network)
    poca: Poca = field(default_factory=Poca)
    bc: BC = field(default_factory=BC)


# --- building from plain data ------------------------------------------------------


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(path: str, tp, value):
    """``value`` (plain YAML/JSON data) as type ``tp``, or a ConfigError naming ``path``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(path, a, value)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[-1] if len(errors) == 1 else f"config key {path!r}: {value!r} is none of "
                          + " | ".join(_type_name(a) for a in args))
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            value = dataclasses.asdict(value)
        if not isinstance(value, dict):
            raise ConfigError(f"config key {path!r}: expected a mapping, got {value!r}")
        return _build(tp, value, path + ".")
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config key {path!r}: expected a list, got {value!r}")
        (item,) = args or (Any,)
        return [_convert(f"{path}[{i}]", item, v) for i, v in enumerate(value)]
    bad = ConfigError(f"config key {path!r}: expected {_type_name(tp)}, got {value!r}")
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise bad
    if tp is str:
        if isinstance(value, str):
            return value
        raise bad
    if tp in (int, float):
        if isinstance(value, bool):
            raise bad
        if isinstance(value, str):
            try:
                value = float(value) if tp is float else _int_from_str(value)
            except ValueError:
                raise bad from None
        if tp is float and isinstance(value, (int, float)):
            return float(value)
        if tp is int:
            if isinstance(value, int):
                return value
            if isinstance(value, float) and value.is_integer():
                return int(value)
        raise bad
    raise TypeError(f"config field {path!r}: unsupported type {tp!r}")  # a field type this module does not handle


def _int_from_str(s: str) -> int:
    try:
        return int(s)
    except ValueError:
        f = float(s)  # "1e6"
        if not f.is_integer():
            raise
        return int(f)


def _build(cls, data: dict, prefix: str = ""):
    """An instance of dataclass ``cls`` from ``data`` over ``cls``'s defaults; unknown keys are errors."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            raise ConfigError(f"unknown config key {prefix + str(k)!r}")
    kw = {k: _convert(prefix + k, hints[k], v) for k, v in data.items()}
    return cls(**kw)


def _deep_merge(base: dict, over: dict, prefix: str = "") -> dict:
    out = dict(base)
    for k, v in (over or {}).items():
        if k not in out:
            raise ConfigError(f"unknown config key {prefix + str(k)!r}")
        if isinstance(out[k], dict) and isinstance(v, dict):
            out[k] = _deep_merge(out[k], v, f"{prefix}{k}.")
        else:
            out[k] = v
    return out


# --- valid ranges ------------------------------------------------------------------

MAX_AGENTS = 64  # agents one world takes: the sim's MAX_AGENTS (sim/src/scenario/mod.rs)
MAX_OBSTACLES = 200  # the most obstacles a count asks for, as lcx-sim's and lcx's --obstacles (a world places as many as fit)
MIN_FOOTPRINT = 1.0  # the smallest footprint radius, metres: the sim's MIN_FOOTPRINT
MAX_SEED = 2**64 // 1_000_003 - 1  # the envs' seeds are seed * 1_000_003 + the update count, 64-bit integers


@dataclass(frozen=True)
class Range:
    """An interval of valid values; a bound of None is no bound. Every value in it is finite."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, x) -> bool:
        if isinstance(x, float) and not math.isfinite(x):
            return False
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return False
        return self.hi is None or (x < self.hi if self.hi_open else x <= self.hi)

    def __str__(self) -> str:
        if self.hi is None:
            return "a finite number" if self.lo is None else f"{'>' if self.lo_open else '>='} {self.lo}"
        return f"{'(' if self.lo_open else '['}{self.lo}, {self.hi}{')' if self.hi_open else ']'}"


_ANY = Range()
_POSITIVE = Range(0, lo_open=True)
_COUNT = Range(1)
_NON_NEGATIVE = Range(0)
_PROBABILITY = Range(0, 1)

# Every numeric field by its key; a list's range is each item's. A field of type int or float (or a list of them)
# missing here fails test_config_ranges.py.
RANGES: dict[str, Range] = {
    "seed": Range(0, MAX_SEED),
    "max_steps": _COUNT,
    "checkpoint_minutes": _POSITIVE,
    "log_every_updates": _COUNT,
    "torch_threads": _NON_NEGATIVE,  # 0 (or null): torch's default
    "obstacles": Range(0, MAX_OBSTACLES),
    "destroy": _PROBABILITY,
    "env.worlds": _COUNT,
    "env.agents": Range(1, MAX_AGENTS),
    "env.max_steps": _COUNT,
    "env.threads": _NON_NEGATIVE,  # 0: all cores
    "env.arena": _ANY,  # [x_min, y_min, x_max, y_max], x_min < x_max and y_min < y_max
    "env.footprints": Range(MIN_FOOTPRINT),
    "env.reward.simplex_weights": _ANY,
    "env.reward.comm": _ANY,
    "env.reward.collision": _ANY,
    "env.reward.completion": _ANY,
    "env.reward.per_step": _ANY,
    "env.reward.completion_fraction": Range(0, 1, lo_open=True),
    "curriculum.stage_steps": _COUNT,
    "curriculum.n_o": _COUNT,
    "curriculum.n_l": _COUNT,
    "curriculum.max_obstacles": Range(0, MAX_OBSTACLES),
    "curriculum.p_start": _PROBABILITY,
    "curriculum.p_step": _PROBABILITY,
    "curriculum.p_max": _PROBABILITY,
    "network.hidden_units": _COUNT,
    "network.num_layers": _COUNT,
    "poca.batch_size": _COUNT,
    "poca.time_horizon": _COUNT,
    "poca.learning_rate": _POSITIVE,
    "poca.beta": _NON_NEGATIVE,
    "poca.epsilon": Range(0, 1, lo_open=True, hi_open=True),
    "poca.lambd": _PROBABILITY,
    "poca.gamma": Range(0, 1, lo_open=True),
    "poca.num_epoch": _COUNT,
    "poca.reward_strength": _POSITIVE,
    "poca.max_grad_norm": _POSITIVE,
    "bc.teacher_speed": _POSITIVE,
    "bc.samples": _COUNT,
    "bc.worlds": _COUNT,
    "bc.episode_decisions": _COUNT,
    "bc.obstacles": Range(0, MAX_OBSTACLES),  # [lowest, highest]
    "bc.action_noise": _NON_NEGATIVE,
    "bc.observe_flip": _PROBABILITY,
    "bc.dagger_fraction": Range(0, 1, hi_open=True),  # 1 would leave no teacher-driven samples to fit first
    "bc.epochs": _COUNT,
    "bc.batch_size": _COUNT,
    "bc.learning_rate": _POSITIVE,
    "bc.observe_weight": _POSITIVE,  # or "auto"
    "bc.log_sigma": _ANY,
    "bc.critic_warmup_updates": _NON_NEGATIVE,
    "bc.keep_weight": _NON_NEGATIVE,
    "bc.keep_steps": _COUNT,
    "bc.log_every": _COUNT,
}
# lists of a fixed length
_LENGTHS = {"env.arena": 4, "env.reward.simplex_weights": 3, "bc.obstacles": 2}
SCHEDULES = ("linear", "constant")  # poca.learning_rate_schedule


def _out_of_range(path: str, value, expected) -> ConfigError:
    return ConfigError(f"config key {path!r} = {value!r} is outside {expected}")


def _check_value(path: str, value):
    """``value`` (a number, a list of them, or anything else) against ``RANGES[path]``."""
    if path not in RANGES or value is None or isinstance(value, (str, bool)):
        return
    if isinstance(value, list):
        if path in _LENGTHS and len(value) != _LENGTHS[path]:
            raise ConfigError(f"config key {path!r} = {value!r} is not a list of {_LENGTHS[path]}")
        if not value:
            raise ConfigError(f"config key {path!r} is an empty list")
        for i, v in enumerate(value):
            _check_value_item(f"{path}[{i}]", path, v)
    else:
        _check_value_item(path, path, value)


def _check_value_item(where: str, path: str, value):
    if value not in RANGES[path]:
        raise _out_of_range(where, value, RANGES[path])


def _check_section(obj, prefix: str = ""):
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            _check_section(value, f"{prefix}{f.name}.")
        else:
            _check_value(prefix + f.name, value)


def _check(cfg: Config) -> Config:
    """``cfg`` when every numeric field is in its range and the fields that go together agree; else a ConfigError."""
    _check_section(cfg)
    if cfg.env.arena is not None:
        x_min, y_min, x_max, y_max = cfg.env.arena
        if not (x_min < x_max and y_min < y_max):
            raise ConfigError(f"config key 'env.arena' = {cfg.env.arena!r}: [x_min, y_min, x_max, y_max] needs "
                              "x_min < x_max and y_min < y_max")
    lo, hi = cfg.bc.obstacles
    if lo > hi:
        raise ConfigError(f"config key 'bc.obstacles' = {cfg.bc.obstacles!r}: the lowest count is above the highest")
    if cfg.curriculum is not None and cfg.curriculum.p_start > cfg.curriculum.p_max:
        raise ConfigError(f"config keys 'curriculum.p_start' = {cfg.curriculum.p_start!r} and 'curriculum.p_max' = "
                          f"{cfg.curriculum.p_max!r}: p_l starts above its maximum")
    if cfg.poca.learning_rate_schedule not in SCHEDULES:
        raise ConfigError(f"config key 'poca.learning_rate_schedule' = {cfg.poca.learning_rate_schedule!r} is none of "
                          + " | ".join(SCHEDULES))
    return cfg


# --- public -----------------------------------------------------------------------


def to_dict(cfg: Config) -> dict:
    """The plain nested dict (what config.json, checkpoints and policy YAML files hold)."""
    return dataclasses.asdict(cfg)


def from_dict(data: dict | None) -> Config:
    """A Config from a (possibly partial) nested dict over the defaults, e.g. a checkpoint's ``cfg``."""
    if data is None:
        return Config()
    if not isinstance(data, dict):
        raise ConfigError(f"a config is a mapping, got {data!r}")
    return merge(Config(), data)


def merge(cfg: Config, overrides: dict | None) -> Config:
    """A new Config: ``overrides`` (nested dict) over ``cfg``, every value checked. ``cfg`` is left unchanged."""
    if not overrides:
        return _check(_build(Config, to_dict(cfg)))
    if not isinstance(overrides, dict):
        raise ConfigError(f"config overrides are a mapping, got {overrides!r}")
    return _check(_build(Config, _deep_merge(to_dict(cfg), overrides)))


def coerce(cfg: Config | dict | None) -> Config:
    """A Config as it is, or one built from a plain dict (a checkpoint's ``cfg``, callers with dicts)."""
    return cfg if isinstance(cfg, Config) else from_dict(cfg)


def load(path: str | None = None, overrides: dict | None = None) -> Config:
    """The defaults, then the YAML file at ``path`` (if any), then ``overrides`` (if any)."""
    cfg = Config()
    if path:
        with open(path) as f:
            cfg = merge(cfg, yaml.safe_load(f) or {})
    if overrides:
        cfg = merge(cfg, overrides)
    return cfg


def buffer_size(cfg: Config) -> int:
    return cfg.poca.time_horizon * cfg.env.worlds * cfg.env.agents
