"""The typed trainer config: defaults, the shipped YAML files, overrides and errors."""

import dataclasses
import glob
import json
import os

import pytest

from lcx_train import config

CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "config")

# every default, written out: the reward weights and the world preset are the Rust defaults (lcx_env)
DEFAULTS = {
    "seed": 0, "max_steps": 15_000_000, "checkpoint_minutes": 5.0, "log_every_updates": 1, "torch_threads": 1,
    "env": {"worlds": 40, "agents": 4, "max_steps": 20_000, "threads": 1,
            "reward": {"simplex_weights": [1.0, 1.5, 2.0], "comm": -2.0, "collision": -5.0, "completion": 5000.0,
                       "per_step": -0.2, "completion_fraction": 0.95},
            "arena": None, "footprints": None, "drive": "unity", "encoder": "gridsensor"},
    "curriculum": {"stage_steps": 5_000_000, "n_o": 25, "n_l": 5, "max_obstacles": 15, "p_start": 0.05, "p_step": 0.05,
                   "p_max": 0.5},
    "obstacles": 0, "destroy": 0.0, "network": {"hidden_units": 256, "num_layers": 2},
    "poca": {"batch_size": 1024, "time_horizon": 64, "learning_rate": 3.0e-4, "learning_rate_schedule": "linear",
             "beta": 5.0e-3, "epsilon": 0.2, "lambd": 0.95, "gamma": 0.99, "num_epoch": 3, "reward_strength": 1.0,
             "max_grad_norm": None},
    "bc": {"enabled": False, "teacher": "greedy_plus", "teacher_speed": 1.0, "samples": 200_000, "worlds": 8, "episode_decisions": 1000,
           "obstacles": [0, 15], "action_noise": 0.3, "observe_flip": 0.05, "dagger_fraction": 0.0, "epochs": 4,
           "batch_size": 256, "learning_rate": 1.0e-3, "observe_weight": "auto", "log_sigma": -0.5,
           "critic_warmup_updates": 5, "keep_weight": 0.0, "keep_steps": 500_000, "log_every": 200},
}


def test_the_defaults_as_written_out():
    cfg = config.load()
    assert isinstance(cfg, config.Config) and isinstance(cfg.env.reward, config.Reward)
    assert config.to_dict(cfg) == DEFAULTS
    assert list(config.to_dict(cfg)) == list(DEFAULTS)  # same order in config.json
    assert config.buffer_size(cfg) == 64 * 40 * 4


def test_the_world_preset_and_the_reward_weights_come_from_the_bindings():
    import lcx_env

    cfg = config.load()
    assert {"drive": cfg.env.drive, "encoder": cfg.env.encoder} == lcx_env.default_preset()
    assert dataclasses.asdict(cfg.env.reward) == lcx_env.default_reward()
    # None (YAML null) is "the Rust default"; a value given is kept
    part = config.merge(cfg, {"env": {"drive": None, "encoder": "lcx", "reward": {"comm": -1.0, "per_step": None}}})
    assert (part.env.drive, part.env.encoder) == (lcx_env.default_preset()["drive"], "lcx")
    assert part.env.reward.comm == -1.0 and part.env.reward.per_step == lcx_env.default_reward()["per_step"]


@pytest.mark.parametrize("path", sorted(glob.glob(os.path.join(CONFIG_DIR, "*.yaml"))), ids=os.path.basename)
def test_shipped_configs_load(path):
    import yaml

    cfg = config.load(path)
    raw = yaml.safe_load(open(path))

    def check(section, got):  # every value in the file is in the config, with its value
        for k, v in section.items():
            if isinstance(v, dict):
                check(v, got[k])
            else:
                assert got[k] == v, (path, k)

    check(raw, config.to_dict(cfg))
    json.dumps(config.to_dict(cfg))  # config.json
    assert config.from_dict(config.to_dict(cfg)) == cfg  # what a checkpoint holds gives the same config back


def test_bc_config_is_typed():
    cfg = config.load(os.path.join(CONFIG_DIR, "cpu-bc.yaml"))
    assert cfg.bc.enabled is True and cfg.bc.obstacles == [0, 15] and cfg.bc.observe_weight == "auto"
    assert cfg.seed == 11 and cfg.env.worlds == 16 and cfg.curriculum.n_o == 12
    assert isinstance(cfg.checkpoint_minutes, float)  # "5" in the file


def test_unknown_keys_are_errors_naming_the_key():
    with pytest.raises(config.ConfigError, match=r"unknown config key 'poca\.learnig_rate'"):
        config.load(overrides={"poca": {"learnig_rate": 1e-3}})
    with pytest.raises(config.ConfigError, match=r"unknown config key 'sead'"):
        config.load(overrides={"sead": 1})
    with pytest.raises(config.ConfigError, match=r"unknown config key 'env\.reward\.bonus'"):
        config.from_dict({"env": {"reward": {"bonus": 1.0}}})


def test_unknown_key_in_a_yaml_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("seed: 3\nnetwork:\n  hidden_unit: 64\n")
    with pytest.raises(config.ConfigError, match=r"'network\.hidden_unit'"):
        config.load(str(p))


def test_values_are_checked_and_converted():
    cfg = config.load(overrides={"poca": {"learning_rate": "1e-4"}, "checkpoint_minutes": 2, "max_steps": 1e6})
    assert cfg.poca.learning_rate == 1e-4 and isinstance(cfg.checkpoint_minutes, float) and cfg.max_steps == 1_000_000
    assert isinstance(cfg.max_steps, int)
    with pytest.raises(config.ConfigError, match=r"'env\.worlds'"):
        config.load(overrides={"env": {"worlds": "many"}})
    with pytest.raises(config.ConfigError, match=r"'bc\.enabled'"):
        config.load(overrides={"bc": {"enabled": "yes please"}})
    with pytest.raises(config.ConfigError, match=r"'max_steps'"):
        config.load(overrides={"max_steps": 1.5})
    with pytest.raises(config.ConfigError, match=r"'bc\.observe_weight'"):
        config.load(overrides={"bc": {"observe_weight": "often"}})
    assert config.load(overrides={"bc": {"observe_weight": 2}}).bc.observe_weight == 2.0


def test_null_sections_and_merge():
    cfg = config.load(overrides={"curriculum": None, "obstacles": 3})
    assert cfg.curriculum is None and cfg.obstacles == 3
    # a mapping where the default is null starts from that section's defaults
    again = config.merge(cfg, {"curriculum": {"n_o": 2}})
    assert again.curriculum == dataclasses.replace(config.Curriculum(), n_o=2)
    assert cfg.curriculum is None  # merge leaves its input alone
    arena = config.merge(cfg, {"env": {"arena": [0, 0, 100, 50]}})
    assert arena.env.arena == [0.0, 0.0, 100.0, 50.0] and arena.env.worlds == 40


def test_trainer_cli_reports_a_config_error(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "lcx_train", "train", "--run-dir", str(tmp_path / "r"), "--set", "poca.lr=1"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 2 and "unknown config key 'poca.lr'" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
