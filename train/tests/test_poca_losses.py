"""Loss terms and returns on tiny cases worked out by hand."""

import numpy as np
import pytest
import torch

from lcx_train import poca


def test_lambda_returns_plain_segment():
    # T = 2, gamma 0.5, lambda 0.5, values v0..v2 = 1, 2, 4, rewards 1, 1
    # G1 = r1 + g * v2 = 1 + 0.5 * 4 = 3
    # G0 = r0 + g * ((1 - l) v1 + l G1) = 1 + 0.5 * (0.5 * 2 + 0.5 * 3) = 2.25
    g = poca.lambda_returns([1, 1], [1, 2, 4], [False, False], [False, False], 0.5, 0.5)
    np.testing.assert_allclose(g, [2.25, 3.0])


def test_lambda_returns_matches_mlagents_recursion():
    rng = np.random.default_rng(0)
    r = rng.normal(size=7).astype(np.float32)
    v = rng.normal(size=8).astype(np.float32)
    gamma, lam = 0.99, 0.95
    # ML-Agents' lambda_return
    want = np.zeros_like(r)
    want[-1] = r[-1] + gamma * v[-1]
    for t in reversed(range(len(r) - 1)):
        want[t] = gamma * lam * want[t + 1] + r[t] + (1 - lam) * gamma * v[t + 1]
    got = poca.lambda_returns(r, v, np.zeros(7, bool), np.zeros(7, bool), gamma, lam)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_lambda_returns_terminated_and_truncated():
    # step 1 terminates: G1 = r1 = 5 (no bootstrap), G0 = 1 + 0.5 (0.5 * 2 + 0.5 * 5) = 2.75
    g = poca.lambda_returns([1, 5, 7], [1, 2, 100, 3], [False, True, False], [False, False, False], 0.5, 0.5)
    assert g[1] == pytest.approx(5.0)
    assert g[0] == pytest.approx(2.75)
    assert g[2] == pytest.approx(7 + 0.5 * 3)
    # step 1 truncated: bootstrap with the value of its terminal observation (values[2] = 100), fully
    g = poca.lambda_returns([1, 5, 7], [1, 2, 100, 3], [False, False, False], [False, True, False], 0.5, 0.5)
    assert g[1] == pytest.approx(5 + 0.5 * 100)
    assert g[0] == pytest.approx(1 + 0.5 * (0.5 * 2 + 0.5 * 55))


def test_lambda_returns_batched_columns_are_independent():
    r = np.array([[1, 0], [1, 0]], np.float32)
    v = np.array([[1, 0], [2, 0], [4, 8]], np.float32)
    term = np.array([[False, False], [False, True]])
    g = poca.lambda_returns(r, v, term, np.zeros_like(term), 0.5, 0.5)
    np.testing.assert_allclose(g[:, 0], [2.25, 3.0])
    np.testing.assert_allclose(g[:, 1], [0.0, 0.0])


def test_policy_loss_clipping_by_hand():
    eps = 0.2
    adv = torch.tensor([1.0, -1.0, 2.0])
    old = torch.zeros(3, 1)
    # ratios e^x: 1.5 (A>0: clipped to 1.2), 0.5 (A<0: min(-0.5, -0.8) = -0.8), 1.0
    new = torch.log(torch.tensor([[1.5], [0.5], [1.0]]))
    loss = poca.policy_loss(adv, new, old, torch.ones(3), eps)
    want = -(1.2 * 1 + -0.8 + 2.0) / 3
    assert loss.item() == pytest.approx(want, abs=1e-6)


def test_policy_loss_per_component_and_mask():
    adv = torch.tensor([1.0, 10.0])
    old = torch.zeros(2, 2)
    new = torch.log(torch.tensor([[1.1, 0.9], [3.0, 3.0]]))
    loss = poca.policy_loss(adv, new, old, torch.tensor([1.0, 0.0]), 0.2)
    # only row 0 counts; both components averaged: -(1.1 + 0.9) / 2
    assert loss.item() == pytest.approx(-1.0, abs=1e-6)


def test_value_loss_clipped_by_hand():
    old = torch.tensor([0.0, 0.0, 0.0])
    new = torch.tensor([1.0, 0.1, -1.0])
    ret = torch.tensor([1.0, 1.0, 0.0])
    # clipped estimates: 0.2, 0.1, -0.2
    # sample 0: max((1-1)^2, (1-0.2)^2) = 0.64; sample 1: max(0.81, 0.81) = 0.81; sample 2: max(1, 0.04) = 1
    loss = poca.value_loss(new, old, ret, torch.ones(3), 0.2)
    assert loss.item() == pytest.approx((0.64 + 0.81 + 1.0) / 3, abs=1e-6)
    masked = poca.value_loss(new, old, ret, torch.tensor([0.0, 1.0, 0.0]), 0.2)
    assert masked.item() == pytest.approx(0.81, abs=1e-6)


def test_poca_loss_combination():
    ent = torch.tensor([2.0, 4.0])
    loss = poca.poca_loss(torch.tensor(1.0), torch.tensor(2.0), torch.tensor(4.0), ent, torch.ones(2), 0.1)
    # 1 + 0.5 * (2 + 0.5 * 4) - 0.1 * 3
    assert loss.item() == pytest.approx(1 + 0.5 * 4 - 0.3)


def test_linear_decay():
    assert poca.decayed(3e-4, 1e-10, 0, 100) == pytest.approx(3e-4)
    assert poca.decayed(0.2, 0.1, 50, 100) == pytest.approx(0.15)
    assert poca.decayed(0.2, 0.1, 500, 100) == pytest.approx(0.1)
    assert poca.decayed(0.2, 0.1, 50, 100, "constant") == 0.2
