"""Every numeric field of the trainer config at the edges of its range: the values inside load as given, the ones
outside are a ConfigError naming the key, the value and the range, from an override, a YAML file or the trainer's
command line alike."""

import dataclasses
import subprocess
import sys
import typing

import pytest

from lcx_train import config

# (key, value, accepted)
CASES = [
    ("seed", 0, True), ("seed", config.MAX_SEED, True), ("seed", config.MAX_SEED + 1, False), ("seed", -1, False),
    ("max_steps", 1, True), ("max_steps", 0, False),
    ("checkpoint_minutes", 0.01, True), ("checkpoint_minutes", 10**6, True), ("checkpoint_minutes", 0, False),
    ("checkpoint_minutes", -5, False),
    ("log_every_updates", 1, True), ("log_every_updates", 0, False),
    ("torch_threads", 0, True), ("torch_threads", None, True), ("torch_threads", -1, False),
    ("obstacles", 0, True), ("obstacles", 200, True), ("obstacles", 201, False), ("obstacles", -1, False),
    ("destroy", 0, True), ("destroy", 1, True), ("destroy", 1.01, False), ("destroy", -0.1, False),
    ("destroy", "nan", False), ("destroy", float("inf"), False),
    ("env.worlds", 1, True), ("env.worlds", 0, False),
    ("env.agents", 1, True), ("env.agents", 64, True), ("env.agents", 0, False), ("env.agents", 65, False),
    ("env.max_steps", 1, True), ("env.max_steps", 0, False),
    ("env.threads", 0, True), ("env.threads", -1, False),
    ("env.arena", [0, 0, 100, 50], True), ("env.arena", [0, 0, "inf", 50], False),
    ("env.footprints", [1, 20], True), ("env.footprints", [20, 0.5], False), ("env.footprints", [-20], False),
    ("env.reward.simplex_weights", [1, 1.5, 2], True), ("env.reward.simplex_weights", [1, "nan", 2], False),
    ("env.reward.comm", -2, True), ("env.reward.comm", "-inf", False),
    ("env.reward.collision", -5, True), ("env.reward.completion", 5000, True), ("env.reward.per_step", "nan", False),
    ("env.reward.completion_fraction", 1, True), ("env.reward.completion_fraction", 0.95, True),
    ("env.reward.completion_fraction", 0, False), ("env.reward.completion_fraction", 1.5, False),
    ("curriculum.stage_steps", 1, True), ("curriculum.stage_steps", 0, False),
    ("curriculum.n_o", 1, True), ("curriculum.n_o", 0, False),
    ("curriculum.n_l", 1, True), ("curriculum.n_l", 0, False),
    ("curriculum.max_obstacles", 0, True), ("curriculum.max_obstacles", 200, True),
    ("curriculum.max_obstacles", 201, False),
    ("curriculum.p_start", 0, True), ("curriculum.p_start", -0.05, False),
    ("curriculum.p_step", 1, True), ("curriculum.p_step", 1.05, False),
    ("curriculum.p_max", 1, True), ("curriculum.p_max", 1.5, False),
    ("network.hidden_units", 1, True), ("network.hidden_units", 0, False),
    ("network.num_layers", 1, True), ("network.num_layers", 0, False),
    ("poca.batch_size", 1, True), ("poca.batch_size", 0, False),
    ("poca.time_horizon", 1, True), ("poca.time_horizon", 0, False),
    ("poca.learning_rate", 1e-10, True), ("poca.learning_rate", "1e-4", True), ("poca.learning_rate", 0, False),
    ("poca.learning_rate", -1e-4, False),
    ("poca.beta", 0, True), ("poca.beta", -0.001, False),
    ("poca.epsilon", 0.2, True), ("poca.epsilon", 0, False), ("poca.epsilon", 1, False),
    ("poca.lambd", 0, True), ("poca.lambd", 1, True), ("poca.lambd", 1.1, False),
    ("poca.gamma", 1, True), ("poca.gamma", 0.99, True), ("poca.gamma", 0, False), ("poca.gamma", 1.5, False),
    ("poca.num_epoch", 1, True), ("poca.num_epoch", 0, False),
    ("poca.reward_strength", 0.01, True), ("poca.reward_strength", 0, False),
    ("poca.max_grad_norm", None, True), ("poca.max_grad_norm", 0.5, True), ("poca.max_grad_norm", 0, False),
    ("bc.teacher_speed", 0.1, True), ("bc.teacher_speed", 0, False),
    ("bc.samples", 1, True), ("bc.samples", 0, False),
    ("bc.worlds", 1, True), ("bc.worlds", 0, False),
    ("bc.episode_decisions", 1, True), ("bc.episode_decisions", 0, False),
    ("bc.obstacles", [0, 200], True), ("bc.obstacles", [3, 3], True), ("bc.obstacles", [0, 201], False),
    ("bc.obstacles", [-1, 3], False),
    ("bc.action_noise", 0, True), ("bc.action_noise", -0.1, False),
    ("bc.observe_flip", 0, True), ("bc.observe_flip", 1, True), ("bc.observe_flip", 1.5, False),
    ("bc.dagger_fraction", 0, True), ("bc.dagger_fraction", 0.99, True), ("bc.dagger_fraction", 1, False),
    ("bc.epochs", 1, True), ("bc.epochs", 0, False),
    ("bc.batch_size", 1, True), ("bc.batch_size", 0, False),
    ("bc.learning_rate", 1e-3, True), ("bc.learning_rate", 0, False),
    ("bc.observe_weight", 2, True), ("bc.observe_weight", "auto", True), ("bc.observe_weight", 0, False),
    ("bc.log_sigma", -0.5, True), ("bc.log_sigma", "nan", False),
    ("bc.critic_warmup_updates", 0, True), ("bc.critic_warmup_updates", -1, False),
    ("bc.keep_weight", 0, True), ("bc.keep_weight", -1, False),
    ("bc.keep_steps", 1, True), ("bc.keep_steps", 0, False),
    ("bc.log_every", 1, True), ("bc.log_every", 0, False),
]


def nested(key: str, value) -> dict:
    """``{"a": {"b": value}}`` for ``"a.b"``."""
    *parents, leaf = key.split(".")
    out = {leaf: value}
    for p in reversed(parents):
        out = {p: out}
    return out


def get(cfg, key: str):
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def numeric_keys(cls=config.Config, prefix=""):
    """The keys of every field of type int or float, a list of them, or one of them or something else."""
    for f in dataclasses.fields(cls):
        tp = typing.get_type_hints(cls)[f.name]
        args = [a for a in typing.get_args(tp) if a is not type(None)] or [tp]
        inner = [a for a in args if dataclasses.is_dataclass(a)]
        if inner:
            yield from numeric_keys(inner[0], f"{prefix}{f.name}.")
            continue
        items = [typing.get_args(a)[0] if typing.get_origin(a) is list else a for a in args]
        if any(a in (int, float) for a in items):
            yield prefix + f.name


def test_every_numeric_field_has_a_range_and_every_range_a_field():
    keys = set(numeric_keys())
    assert keys == set(config.RANGES), (sorted(keys - set(config.RANGES)), sorted(set(config.RANGES) - keys))


@pytest.mark.parametrize(("key", "value", "accepted"), CASES, ids=[f"{k}={v!r}" for k, v, _ in CASES])
def test_a_value_loads_inside_its_range_and_is_refused_outside(key, value, accepted):
    if accepted:
        cfg = config.load(overrides=nested(key, value))
        got = get(cfg, key)
        assert got == value or str(got) == str(float(value)), (key, got)
        return
    with pytest.raises(config.ConfigError) as e:
        config.load(overrides=nested(key, value))
    text = str(e.value)
    assert f"'{key}" in text and str(config.RANGES[key]) in text, text


@pytest.mark.parametrize(("overrides", "says"), [
    ({"env": {"arena": [100, 0, 0, 50]}}, "x_min < x_max"),
    ({"env": {"arena": [0, 0, 100]}}, "'env.arena' = [0.0, 0.0, 100.0] is not a list of 4"),
    ({"env": {"footprints": []}}, "'env.footprints' is an empty list"),
    ({"env": {"reward": {"simplex_weights": [1, 2]}}}, "is not a list of 3"),
    ({"bc": {"obstacles": [5, 2]}}, "the lowest count is above the highest"),
    ({"curriculum": {"p_start": 0.6, "p_max": 0.5}}, "p_l starts above its maximum"),
    ({"poca": {"learning_rate_schedule": "lnear"}}, "'lnear' is none of linear | constant"),
], ids=["arena-order", "arena-length", "no-footprints", "simplex-weights-length", "bc-obstacles-order",
        "p-start-above-p-max", "schedule"])
def test_fields_that_go_together_are_checked_together(overrides, says):
    with pytest.raises(config.ConfigError) as e:
        config.load(overrides=overrides)
    assert says in str(e.value), str(e.value)


def test_the_ranges_read_as_the_messages_say():
    assert str(config.RANGES["poca.gamma"]) == "(0, 1]"
    assert str(config.RANGES["destroy"]) == "[0, 1]"
    assert str(config.RANGES["poca.epsilon"]) == "(0, 1)"
    assert str(config.RANGES["max_steps"]) == ">= 1"
    assert str(config.RANGES["poca.learning_rate"]) == "> 0"
    assert str(config.RANGES["bc.log_sigma"]) == "a finite number"
    with pytest.raises(config.ConfigError, match=r"^config key 'poca\.gamma' = 1\.5 is outside \(0, 1\]$"):
        config.load(overrides={"poca": {"gamma": 1.5}})


def test_a_yaml_file_and_a_checkpoint_are_checked_as_overrides_are(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("seed: 3\nenv:\n  agents: 65\n")
    with pytest.raises(config.ConfigError, match=r"'env\.agents' = 65 is outside \[1, 64\]"):
        config.load(str(p))
    saved = config.to_dict(config.load())
    saved["poca"]["batch_size"] = 0
    with pytest.raises(config.ConfigError, match=r"'poca\.batch_size' = 0 is outside >= 1"):
        config.from_dict(saved)


def test_trainer_cli_reports_a_value_out_of_range(tmp_path):
    r = subprocess.run([sys.executable, "-m", "lcx_train", "train", "--run-dir", str(tmp_path / "r"), "--set", "poca.gamma=1.5"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 2 and "'poca.gamma' = 1.5 is outside (0, 1]" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "r").exists(), "a run was started"
