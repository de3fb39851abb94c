"""A few hundred steps of training end to end: logs, curve, checkpoint, resume, export."""

import csv
import json
import os

import numpy as np
import pytest

import lcx_env

from lcx_train import config
from lcx_train.export import export, onnx_run, torch_deterministic
from lcx_train.trainer import Trainer


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    cfg = config.load(os.path.join(os.path.dirname(__file__), "..", "config", "smoke.yaml"))
    d = str(tmp_path_factory.mktemp("run"))
    tr = Trainer(cfg, d, quiet=True)
    res = tr.run()
    return cfg, d, tr, res


def test_smoke_run_goes_through_the_curriculum(run):
    cfg, d, tr, res = run
    assert res["steps"] >= cfg.max_steps
    assert res["episodes"] >= 4
    assert res["stage"]["stage"] == 3  # stage_steps 128: all three stages in 512 steps
    rows = list(csv.DictReader(open(os.path.join(d, "progress.csv"))))
    assert len(rows) == res["updates"]
    assert all(np.isfinite(float(r["policy_loss"])) and np.isfinite(float(r["value_loss"])) for r in rows)
    eps = list(csv.DictReader(open(os.path.join(d, "episodes.csv"))))
    assert {int(e["stage"]) for e in eps} >= {1, 2, 3}
    assert max(int(e["obstacles"]) for e in eps) >= 1
    assert os.path.getsize(os.path.join(d, "learning_curve.png")) > 1000
    assert os.path.exists(os.path.join(d, "checkpoint.pt"))


def test_resume_continues(run):
    cfg, d, tr, res = run
    cfg2 = config.merge(cfg, {"max_steps": res["steps"] + 200})
    tr2 = Trainer(cfg2, d, resume=True, quiet=True)
    assert tr2.steps == res["steps"] and tr2.updates == res["updates"]
    assert tr2.stage() == tr.stage()  # the curriculum replays to the same state
    res2 = tr2.run()
    assert res2["steps"] >= res["steps"] + 200 and res2["updates"] > res["updates"]
    rows = list(csv.DictReader(open(os.path.join(d, "progress.csv"))))
    assert len(rows) == res2["updates"]


def test_export_of_the_trained_actor(run, tmp_path):
    _, _, tr, _ = run
    path = export(tr.actor, str(tmp_path / "p.onnx"))
    obs = tr.obs
    want_c, want_d = torch_deterministic(tr.actor, obs)
    got = onnx_run(path, obs)
    assert np.abs(got["deterministic_continuous_actions"] - want_c).max() <= 1e-4
    np.testing.assert_array_equal(got["deterministic_discrete_actions"], want_d)


def test_cli_train_and_export(tmp_path):
    import subprocess
    import sys

    train_dir = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    run_dir = tmp_path / "cli"
    r = subprocess.run([sys.executable, "-m", "lcx_train", "train", "--config", "config/smoke.yaml", "--run-dir", str(run_dir),
                        "--set", "max_steps=200"], cwd=train_dir, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "upd 1 steps" in r.stdout
    r = subprocess.run([sys.executable, "-m", "lcx_train", "export", "--checkpoint", str(run_dir / "checkpoint.pt"),
                        "--out", str(tmp_path / "p.onnx"), "--yaml", str(tmp_path / "p.yaml")],
                       cwd=train_dir, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    import yaml

    meta = yaml.safe_load(open(tmp_path / "p.yaml"))
    assert meta["steps"] >= 200 and meta["evaluation"] == "not evaluated"
    assert onnx_run(str(tmp_path / "p.onnx"), np.zeros((1, *lcx_env.OBS_SHAPE), np.float32))["version_number"][0] == 3.0


def test_the_seed_fixes_the_run(tmp_path):
    """Every generator (weights, sampling, minibatch order, maps) comes from cfg.seed: same seed, same weights."""
    import torch

    cfg = config.merge(config.load(os.path.join(os.path.dirname(__file__), "..", "config", "smoke.yaml")), {"max_steps": 96})

    def weights(c, name):
        tr = Trainer(c, str(tmp_path / name), quiet=True)
        tr.run()
        return tr.actor.state_dict()

    a, b = weights(cfg, "a"), weights(cfg, "b")
    assert all(torch.equal(v, b[k]) for k, v in a.items())
    c = weights(config.merge(cfg, {"seed": cfg.seed + 1}), "c")
    assert not all(torch.equal(v, c[k]) for k, v in a.items())


def test_the_trainer_bench_times_whole_updates_and_accounts_for_the_time(monkeypatch):
    import time

    from lcx_train.trainer_bench import measure

    # Time the two parts the bench names on our own, around the trainer's methods: its figures must be
    # these (the warm-up update is not counted), not merely add up to the wall time.
    ours = {"advantages": [0.0, 0], "minibatch": [0.0, 0]}
    timing = {"on": False}

    def timed(name, fn):
        def wrapper(self, *args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(self, *args, **kwargs)
            finally:
                if timing["on"]:
                    ours[name][0] += time.perf_counter() - t0
                    ours[name][1] += 1
        return wrapper

    monkeypatch.setattr(Trainer, "_advantages", timed("advantages", Trainer._advantages))
    monkeypatch.setattr(Trainer, "_minibatch_step", timed("minibatch", Trainer._minibatch_step))
    update = Trainer.update
    updates_seen = []

    def counted_update(self, roll):
        # the bench's first update is its warm-up; the ones after it are measured
        timing["on"] = bool(updates_seen)
        updates_seen.append(1)
        return update(self, roll)

    monkeypatch.setattr(Trainer, "update", counted_update)
    res = measure(os.path.join(os.path.dirname(__file__), "..", "config", "smoke.yaml"), updates=2)
    assert len(updates_seen) == 3, "one warm-up update, then the 2 measured"
    # 2 worlds x 4 agents x 16 decisions per update, less the reset steps
    assert 0 < res["agent_steps"] <= 2 * 2 * 4 * 16
    # wall_s is rounded to 0.01 s: the rate must lie within what that rounding allows
    low_wall, high_wall = max(res["wall_s"] - 0.005, 1e-9), res["wall_s"] + 0.005
    rate = res["agent_steps_per_s"]
    assert res["agent_steps"] / high_wall - 0.1 <= rate <= res["agent_steps"] / low_wall + 0.1, res
    sec = res["seconds"]
    assert ours["minibatch"][1] > 0 and ours["advantages"][1] > 0, ours
    assert sec["minibatch_s"] == pytest.approx(ours["minibatch"][0], rel=0.05, abs=0.011), (sec, ours)
    assert sec["advantages_s"] == pytest.approx(ours["advantages"][0], rel=0.05, abs=0.011), (sec, ours)
    # the remainder of the update is what is left, never negative: no part is counted twice
    assert sec["update_other_s"] >= -0.01, sec
    assert all(v >= 0 for k, v in sec.items() if k != "update_other_s"), sec


def test_the_trainer_bench_command_prints_one_row(capsys):
    from lcx_train.__main__ import main

    smoke = os.path.join(os.path.dirname(__file__), "..", "config", "smoke.yaml")
    main(["bench", "--trainer", smoke, "--updates", "1", "--set", "torch_threads=2"])
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 1
    (row,) = rows
    assert row["agent_steps"] > 0 and row["agent_steps_per_s"] > 0 and row["updates"] == 1
    assert row["torch_threads"] == 2 and row["config"] == smoke
