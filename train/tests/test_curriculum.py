"""The curriculum schedule (the sim's scheduler through the bindings) and the trainer's use of it."""

import os

import pytest

import lcx_env

from lcx_train import config
from lcx_train.trainer import _curriculum_kwargs

CONFIGS = os.path.join(os.path.dirname(__file__), "..", "config")


def test_stage_1_then_2_then_3():
    c = lcx_env.Curriculum(stage_decisions=1000)
    for _ in range(50):
        p = c.episode_finished(500)
    assert (p["stage"], p["obstacles"], p["destroy"]) == (1, 0, 0.0)
    p = c.advance_to(1000)
    assert (p["stage"], p["obstacles"]) == (2, 1)
    # +1 obstacle every n_o = 25 episodes
    for i in range(24):
        assert c.episode_finished(1001 + i)["obstacles"] == 1
    assert c.episode_finished(1030)["obstacles"] == 2
    assert c.current()["destroy"] == 0.0
    p = c.advance_to(2000)
    assert p["stage"] == 3 and p["destroy"] == pytest.approx(0.05)
    # p_l +0.05 every n_l = 5 episodes
    for _ in range(5):
        c.episode_finished(2001)
    assert c.current()["destroy"] == pytest.approx(0.10)
    for _ in range(15):
        c.episode_finished(2002)
    assert c.current()["destroy"] == pytest.approx(0.25)
    # 25 episodes into stage 3 the obstacle count goes up: p_l back to 0.05
    for _ in range(4):
        c.episode_finished(2003)
    p = c.episode_finished(2004)
    assert p["obstacles"] == 3 and p["destroy"] == pytest.approx(0.05)
    assert c.episode_finished(10**9)["stage"] == 3


def test_stage_change_episode_counts_for_the_old_stage():
    c = lcx_env.Curriculum(stage_decisions=10, n_o=2)
    p = c.episode_finished(10)  # the episode that crosses the boundary
    assert (p["stage"], p["obstacles"]) == (2, 1)
    assert c.episode_finished(11)["obstacles"] == 1
    assert c.episode_finished(12)["obstacles"] == 2


@pytest.mark.parametrize("path", [None, os.path.join(CONFIGS, "paper.yaml")], ids=["defaults", "paper.yaml"])
def test_paper_config_stage_length(path):
    kw = _curriculum_kwargs(config.load(path))
    # 5 M agent steps per stage with 4 agents = 1.25 M world decisions (the sim's clock)
    assert kw["stage_decisions"] == 1_250_000
    assert (kw["n_o"], kw["n_l"], kw["p_start"], kw["p_step"]) == (25, 5, 0.05, 0.05)


def test_the_stage_length_is_counted_in_world_decisions():
    # the same agent steps over twice the agents: half the world decisions per stage
    cfg = config.load(None, {"env": {"agents": 8}})
    assert _curriculum_kwargs(cfg)["stage_decisions"] == 625_000


def test_replay_reproduces_the_state():
    kw = dict(stage_decisions=100, n_o=3, n_l=2)
    a = lcx_env.Curriculum(**kw)
    ends = [5 * i for i in range(1, 90)]
    for d in ends:
        a.episode_finished(d)
    b = lcx_env.Curriculum(**kw)
    for d in ends:
        b.episode_finished(d)
    assert a.current() == b.current() and a.episodes == b.episodes == len(ends)
    assert a.current()["stage"] == 3


def test_env_follows_the_stage_set_from_python():
    env = lcx_env.BatchedEnv(1, 2, 0, 0, 0.0, max_steps=10, **lcx_env.presets()["bounded"])
    import numpy as np

    cont = np.zeros((2, 3), np.float32)
    disc = np.zeros(2, np.uint8)
    env.set_stage(4, 0.1)
    for _ in range(2):
        _, _, _, trunc, info = env.step(cont, disc)
    assert trunc.all()
    assert info["obstacles"][0] == 0  # this episode began before set_stage
    _, _, _, _, info = env.step(cont, disc)  # the reset step makes the new map
    assert info["reset"][0]
    assert info["obstacles"][0] == 4
    assert info["destroy"][0] == pytest.approx(0.1)
