"""The scripted teachers on hand-made grids, and behaviour cloning from them."""

import os

import numpy as np
import pytest
import torch

import lcx_env

from lcx_train import config
from lcx_train.teacher import CH_DETECTED, CH_OBSTACLE, CH_UNDETECTED, GRID, in_sight, teacher_actions

BOTH = pytest.mark.parametrize("kind", ("greedy", "greedy_plus"))  # frugal has its own observe rule


def grid():
    return np.zeros((1, *lcx_env.OBS_SHAPE), np.float32)


@BOTH
def test_heads_for_the_nearest_undetected_landmark(kind):
    o = grid()
    o[0, CH_UNDETECTED, 2, 5] = 1  # far, ahead-left (x 12.5, y 9.5)
    o[0, CH_UNDETECTED, 20, 20] = 1  # near, behind-right (x -5.5, y -5.5)
    (fwd, right, rot), observe = teacher_actions(o, kind)[0][0], teacher_actions(o, kind)[1][0]
    assert fwd < -0.5 and right > 0.5, (fwd, right)
    assert rot < -0.9  # behind-right: turn clockwise
    assert observe
    # only the far one: ahead-left
    o[0, CH_UNDETECTED, 20, 20] = 0
    (fwd, right, rot), _ = teacher_actions(o, kind)[0][0], None
    assert fwd > 0.5 and right < 0 and rot > 0


def test_line_of_sight_on_the_grid():
    o = grid()
    o[0, CH_UNDETECTED, 5, 15] = 1  # 9.5 m ahead, slightly right
    assert in_sight(o)[0, 5 * GRID + 15]
    o[0, CH_OBSTACLE, 10, 10:20] = 1  # a wall across, 4.5 m ahead
    assert not in_sight(o)[0, 5 * GRID + 15]
    o[0, CH_UNDETECTED, 14, 25] = 1  # to the right, not behind the wall
    s = in_sight(o)[0]
    assert s[14 * GRID + 25] and s.sum() == 1


@BOTH
def test_observes_only_with_line_of_sight(kind):
    o = grid()
    o[0, CH_DETECTED, 8, 8] = 1
    assert not teacher_actions(o, kind)[1][0]  # nothing undetected
    o[0, CH_UNDETECTED, 5, 15] = 1
    o[0, CH_OBSTACLE, 10, 10:20] = 1
    assert not teacher_actions(o, kind)[1][0]  # behind the wall
    o[0, CH_OBSTACLE, 10, 10:20] = 0
    assert teacher_actions(o, kind)[1][0]
    assert not teacher_actions(o, kind, observe_allowed=[False])[1][0]  # masked


@BOTH
def test_turns_away_from_a_wall_ahead(kind):
    o = grid()
    o[0, CH_OBSTACLE, 11:14, 10:20] = 1  # 1.5-3.5 m ahead, 9 m wide
    (fwd, _, rot), observe = teacher_actions(o, kind)[0][0], teacher_actions(o, kind)[1][0]
    assert fwd <= 0.0
    assert abs(rot) > 0.5
    assert not observe
    # the wall on the right half only: turn left (counter-clockwise, rotate > 0)
    o = grid()
    o[0, CH_OBSTACLE, 11:14, 15:20] = 1
    o[0, CH_OBSTACLE, 14:17, 17:19] = 1
    assert teacher_actions(o, kind)[0][0, 2] > 0.5


def test_greedy_plus_prefers_a_landmark_in_sight():
    o = grid()
    o[0, CH_UNDETECTED, 8, 15] = 1  # 6.5 m ahead, behind a wall
    o[0, CH_OBSTACLE, 11:12, 12:18] = 1
    o[0, CH_UNDETECTED, 14, 26] = 1  # 11.5 m to the right, in sight
    g, _ = teacher_actions(o, "greedy")
    p, _ = teacher_actions(o, "greedy_plus")
    assert g[0, 0] > abs(g[0, 1])  # greedy: the nearest one, ahead (behind the wall)
    assert p[0, 1] > 0.7 and p[0, 2] < -0.9  # greedy_plus: the one in sight, to the right


def test_greedy_plus_padding_observations():
    o = grid()
    o[0, CH_DETECTED, 0, 15] = 1  # a known landmark in the trigger cell, in sight
    assert teacher_actions(o, "greedy_plus")[1][0]
    assert not teacher_actions(o, "greedy")[1][0]  # nothing new in sight
    o[0, CH_OBSTACLE, 6, 14:17] = 1  # hidden
    assert not teacher_actions(o, "greedy_plus")[1][0]
    o = grid()
    o[0, CH_DETECTED, 0, 10] = 1  # elsewhere
    assert not teacher_actions(o, "greedy_plus")[1][0]


def test_unknown_teacher_is_refused():
    with pytest.raises(ValueError):
        teacher_actions(grid(), "lcca")


def _smoke_cfg(**bc):
    cfg = config.load(os.path.join(os.path.dirname(__file__), "..", "config", "smoke.yaml"))
    return config.merge(cfg, {"bc": {"enabled": True, "samples": 512, "worlds": 2, "episode_decisions": 40, "epochs": 3,
                                      "batch_size": 64, "critic_warmup_updates": 1, "log_every": 1000, **bc}})


def test_a_tiny_bc_fit_reduces_the_loss():
    from lcx_train import bc
    from lcx_train.networks import Actor

    torch.manual_seed(0)
    # the fit's mechanics, on the bounded world whose tiny sample this threshold was set on
    cfg = config.merge(_smoke_cfg(samples=320, epochs=5, batch_size=32), {"env": {"drive": "bounded", "encoder": "lcx"}})
    data = bc.collect(cfg, 320, seed=3)
    assert data[0].shape == (320, *lcx_env.OBS_SHAPE) and data[0].dtype == np.uint8
    assert 0 < data[2].mean() < 1  # both classes present
    actor = Actor(32, 2)
    w = bc.class_weights(data[2], "auto")
    obs = torch.from_numpy(data[0]).float()
    before = bc.bc_loss(actor, obs, torch.from_numpy(data[1]), torch.from_numpy(data[2]), w)[0].item()
    hist, _ = bc.fit(actor, data, cfg, torch.Generator().manual_seed(0))
    after = bc.bc_loss(actor, obs, torch.from_numpy(data[1]), torch.from_numpy(data[2]), w)[0].item()
    assert after < 0.6 * before, (before, after)
    assert np.mean([h[0] for h in hist[-3:]]) < np.mean([h[0] for h in hist[:3]])


def test_trainer_runs_bc_once_then_poca(tmp_path):
    from lcx_train.trainer import Trainer

    cfg = _smoke_cfg(samples=256, epochs=1, keep_weight=0.5, keep_steps=1000)
    cfg = config.merge(cfg, {"max_steps": 128})
    d = str(tmp_path)
    tr = Trainer(cfg, d, quiet=True)
    res = tr.run()
    assert tr.bc_summary is not None and tr.bc_summary["samples"] == 256
    assert res["steps"] >= 128
    assert abs(float(tr.actor.log_sigma.mean()) - cfg.bc.log_sigma) < 0.05
    assert os.path.exists(os.path.join(d, "checkpoint-bc.pt")) and os.path.exists(os.path.join(d, "bc.json"))
    tr2 = Trainer(config.merge(cfg, {"max_steps": res["steps"] + 64}), d, resume=True, quiet=True)
    assert tr2.bc_summary == tr.bc_summary
    w = {k: v.clone() for k, v in tr2.actor.state_dict().items()}
    tr2.pretrain_bc = lambda: (_ for _ in ()).throw(AssertionError("BC ran again on resume"))
    tr2.run()
    assert tr2.steps > res["steps"]
    assert any((w[k] != v).any() for k, v in tr2.actor.state_dict().items())


@BOTH
def test_the_teacher_reads_a_gridsensor_grid_in_the_same_places(kind):
    # a landmark 10 m ahead and 6 m to the right, as each layout draws it
    lcx = grid()
    lcx[0, CH_UNDETECTED, 4, 20] = 1  # lcx cell centre (14.5 - row, 14.5 - col) = (10.5, -5.5)
    gs = grid()
    for h in (8, 9):  # a GridSensor disk of radius 1 m around (forward 10, left -6): 4 cells
        for w in (24, 25):
            gs[0, CH_UNDETECTED, h, w] = 1  # centre (w - 14.5, h - 14.5)
    a_lcx, o_lcx = teacher_actions(lcx, kind)
    a_gs, o_gs = teacher_actions(gs, kind, encoder="gridsensor")
    assert o_lcx[0] and o_gs[0]
    assert a_gs[0, 0] > 0.5 and a_gs[0, 1] > 0.3 and a_gs[0, 2] < 0, a_gs
    np.testing.assert_allclose(a_gs[0], a_lcx[0], atol=0.1)
    # the speed scale shrinks the motion command, not the turn
    slow, _ = teacher_actions(gs, kind, encoder="gridsensor", speed=0.1)
    np.testing.assert_allclose(slow[0, :2], 0.1 * a_gs[0, :2], rtol=1e-5)
    assert slow[0, 2] == a_gs[0, 2]
    with pytest.raises(ValueError, match="encoder"):
        teacher_actions(gs, kind, encoder="hex")


def test_frugal_observes_only_when_enough_is_new_or_the_ring_ahead_holds_a_landmark():
    o = grid()
    o[0, CH_UNDETECTED, 10, 20:25] = 1  # 5 cells about 5-8 m to the right, in sight: not enough
    assert not teacher_actions(o, "frugal")[1][0]
    o[0, CH_UNDETECTED, 11, 20] = 1  # the sixth
    assert teacher_actions(o, "frugal")[1][0]
    # 6 cells beyond 15 m are on the (GridSensor) grid but cannot be observed
    far = grid()
    far[0, CH_UNDETECTED, 28:30, 0:3] = 1  # about 19-20 m away behind-left
    assert not teacher_actions(far, "frugal")[1][0]
    # a detected landmark 14.5 m straight ahead (row 0, cell centre (14.5, 0.5)): observe
    ring = grid()
    ring[0, CH_DETECTED, 0, 14] = 1
    assert teacher_actions(ring, "frugal")[1][0]
    ring[0, CH_OBSTACLE, 5, 14] = 1  # unless something blocks the line of sight
    assert not teacher_actions(ring, "frugal")[1][0]


def test_dense_waits_for_many_new_landmarks_or_one_within_reach_and_pads_only_where_nothing_is_new():
    o = grid()
    o[0, CH_UNDETECTED, 6:11, 17:25] = 1  # 40 cells 5-14 m ahead-right, in sight
    o[0, CH_UNDETECTED, 10, 24] = 0  # 39: not enough
    assert not teacher_actions(o, "dense")[1][0]
    o[0, CH_UNDETECTED, 10, 24] = 1  # 40
    assert teacher_actions(o, "dense")[1][0]
    # one undetected landmark in sight within 3 m: observe it
    near = grid()
    near[0, CH_UNDETECTED, 13, 13] = 1  # centre (1.5, 1.5)
    assert teacher_actions(near, "dense")[1][0]
    near[0, CH_UNDETECTED, 13, 13] = 0
    near[0, CH_UNDETECTED, 8, 14] = 1  # 6.5 m ahead: drive at it, do not observe yet
    (fwd, _, _), observe = teacher_actions(near, "dense")[0][0], teacher_actions(near, "dense")[1][0]
    assert fwd > 0.9 and not observe
    # a known landmark on the ring ahead: observe when nothing new is in sight ...
    ring = grid()
    ring[0, CH_DETECTED, 0, 14] = 1
    assert teacher_actions(ring, "dense")[1][0]
    # ... but not while an undetected landmark in sight waits to be reached
    ring[0, CH_UNDETECTED, 8, 14] = 1
    assert not teacher_actions(ring, "dense")[1][0]


def test_dense_does_not_head_for_a_landmark_out_of_sight():
    o = grid()
    o[0, CH_UNDETECTED, 14, 2] = 1  # 12 m to the left ...
    o[0, CH_OBSTACLE, 14, 8:10] = 1  # ... behind an obstacle 5-6 m to the left
    (fwd, right, rot), _ = teacher_actions(o, "dense")[0][0], None
    assert fwd > 0.9 and abs(rot) < 1e-6, (fwd, right, rot)
    # greedy_plus goes for it
    (_, right, rot), _ = teacher_actions(o, "greedy_plus")[0][0], None
    assert right < 0 and rot > 0.5
