"""The shipped policies and the test model through PyTorch, against the answers the Rust agent must give.

The fixture ``tests/fixtures/onnx-parity.json`` (at the repository root) holds observations recorded from the
sim (both presets, one in three with "observe" masked) and, per model, the deterministic actions PyTorch
computes for them from the model's own weights. This file checks that the fixture is PyTorch's answer; the
agent's test ``agent/tests/onnx_export_parity.rs`` checks that the agent's pruned ONNX Runtime session gives
the same actions (continuous within the fixture's tolerance, discrete exactly). Together: the same
observations through PyTorch and through the agent give the same actions.

Regenerate the fixture (after a model changes) with ``.venv/bin/python train/tests/test_agent_parity.py``.
"""

import json
import os

import numpy as np
import onnx
import pytest
import torch
import torch.nn.functional as F
from onnx import numpy_helper

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FIXTURE = os.path.join(ROOT, "tests", "fixtures", "onnx-parity.json")
MODELS = ["policy.onnx", "policy-bounded.onnx", "test-policy.onnx"]
# agent against PyTorch, continuous outputs (both float32; the graphs differ only in operator order)
TOLERANCE = 1e-4
# rows whose two discrete choices are closer than this are left out (float error could flip the argmax)
MIN_MARGIN = 1e-4


def weights(path):
    return {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in onnx.load(path).graph.initializer}


def exported_actor(w):
    """A PyTorch Actor holding the weights of a file lcx_train.export wrote."""
    from lcx_train.networks import Actor

    hidden, _ = w["encoder.dense.weight"].shape
    layers = sum(1 for k in w if k.startswith("body.") and k.endswith(".weight"))
    actor = Actor(hidden, layers)
    state = {("encoder." + k if k.startswith("conv") else k): v for k, v in w.items()
             if k not in ("three", "sigma", "eps_small")}
    state["log_sigma"] = torch.log(w["sigma"])
    actor.load_state_dict(state)
    return actor.eval()


@torch.no_grad()
def torch_actions(path, obs, masks):
    """Deterministic (continuous [n, 3], discrete [n], margin [n]) by PyTorch from the weights in ``path``."""
    w = weights(path)
    o, m = torch.from_numpy(obs), torch.from_numpy(masks)
    if "body.0.weight" in w:  # the exporter's layout (models/policy*.onnx)
        actor = exported_actor(w)
        mu, _, probs = actor.dist(o, m)
        cont = actor.env_action(mu)
        score = probs
    else:  # make-test-model's layout (models/test-policy.onnx)
        x = F.leaky_relu(F.conv2d(o, w["conv1.weight"], w["conv1.bias"], stride=4), 0.01)
        x = F.leaky_relu(F.conv2d(x, w["conv2.weight"], w["conv2.bias"], stride=2), 0.01)
        x = F.leaky_relu(F.linear(x.flatten(1), w["encoder.dense.weight"], w["encoder.dense.bias"]), 0.01)
        for i in range(2):
            x = F.silu(F.linear(x, w[f"body{i}.weight"], w[f"body{i}.bias"]))
        cont = torch.clamp(F.linear(x, w["mu.weight"], w["mu.bias"]), -1.0, 1.0)
        logits = F.linear(x, w["logits.weight"], w["logits.bias"]) + o.flatten(1) @ w["obs_logits.weight"] \
            + w["obs_logits.bias"]
        score = logits * m - 1e8 * (1 - m)
    top = score.topk(2, dim=-1).values
    return cont.numpy(), score.argmax(-1).numpy(), (top[:, 0] - top[:, 1]).numpy()


def record_observations():
    """Observations of both presets under random actions; every third one with "observe" masked."""
    import lcx_env

    obs = []
    for seed, preset in enumerate(["paper", "bounded"]):
        env = lcx_env.BatchedEnv(1, 4, 11 + seed, 4, 0.0, **lcx_env.presets()[preset])
        rng = np.random.default_rng(seed)
        o = env.reset(11 + seed)
        for step in range(8):
            if step % 2 == 0:
                obs.append(o)
            o, *_ = env.step(rng.uniform(-1, 1, (4, 3)).astype(np.float32),
                             (rng.random(4) < 0.3).astype(np.int64))
    obs = np.concatenate([np.zeros((1, *obs[0].shape[1:]), np.float32), *obs]).astype(np.float32)
    masks = np.ones((len(obs), 2), np.float32)
    masks[::3, 1] = 0.0
    return obs, masks


def load_fixture():
    with open(FIXTURE) as f:
        fx = json.load(f)
    shape = fx["shape"]
    obs = np.zeros((len(fx["observations"]), int(np.prod(shape))), np.float32)
    for i, cells in enumerate(fx["observations"]):
        for index, value in cells:
            obs[i, index] = value
    return fx, obs.reshape(-1, *shape), np.asarray(fx["masks"], np.float32)


def write_fixture():
    obs, masks = record_observations()
    keep = np.ones(len(obs), bool)
    answers = {}
    for name in MODELS:
        _, _, margin = torch_actions(os.path.join(ROOT, "models", name), obs, masks)
        keep &= margin >= MIN_MARGIN
    obs, masks = obs[keep], masks[keep]
    for name in MODELS:
        cont, disc, _ = torch_actions(os.path.join(ROOT, "models", name), obs, masks)
        answers[name] = {"continuous": cont.astype(float).round(7).tolist(), "discrete": disc.astype(int).tolist()}
    flat = obs.reshape(len(obs), -1)
    fx = {
        "about": "observations from the sim and each model's deterministic actions by PyTorch; made by "
                 "train/tests/test_agent_parity.py, checked by it and by agent/tests/onnx_export_parity.rs",
        "shape": list(obs.shape[1:]),
        "tolerance": TOLERANCE,
        "observations": [[[int(i), float(v)] for i in np.flatnonzero(row) for v in [row[i]]] for row in flat],
        "masks": masks.astype(int).tolist(),
        "models": answers,
    }
    os.makedirs(os.path.dirname(FIXTURE), exist_ok=True)
    with open(FIXTURE, "w") as f:
        json.dump(fx, f, separators=(",", ":"))
        f.write("\n")
    return fx


@pytest.fixture(scope="module")
def fixture():
    return load_fixture()


def test_the_fixture_has_both_presets_masked_rows_and_the_stated_tolerance(fixture):
    fx, obs, masks = fixture
    assert fx["tolerance"] == TOLERANCE and sorted(fx["models"]) == sorted(MODELS)
    assert len(obs) >= 20 and obs.sum() > 0 and (obs.reshape(len(obs), -1).sum(1) == 0).any()
    assert 0 < (masks[:, 1] == 0).sum() < len(masks)
    for name, want in fx["models"].items():
        assert len(want["continuous"]) == len(want["discrete"]) == len(obs), name
        assert all(d == 0 for d, m in zip(want["discrete"], masks[:, 1], strict=True) if m == 0), name


@pytest.mark.parametrize("name", MODELS)
def test_the_fixture_is_what_pytorch_computes(name, fixture):
    fx, obs, masks = fixture
    want = fx["models"][name]
    cont, disc, margin = torch_actions(os.path.join(ROOT, "models", name), obs, masks)
    np.testing.assert_allclose(cont, np.asarray(want["continuous"], np.float32), atol=1e-6)
    np.testing.assert_array_equal(disc, want["discrete"])
    assert margin.min() >= MIN_MARGIN, "a near tie: regenerate the fixture"


@pytest.mark.parametrize("name", MODELS)
def test_pytorch_and_the_whole_onnx_graph_agree(name, fixture):
    from lcx_train.export import onnx_run

    _, obs, masks = fixture
    cont, disc, _ = torch_actions(os.path.join(ROOT, "models", name), obs, masks)
    got = onnx_run(os.path.join(ROOT, "models", name), obs, masks)
    assert np.abs(got["deterministic_continuous_actions"] - cont).max() <= TOLERANCE
    np.testing.assert_array_equal(np.asarray(got["deterministic_discrete_actions"]).reshape(-1), disc)


if __name__ == "__main__":
    written = write_fixture()
    print(f"{FIXTURE}: {len(written['observations'])} observations, models {', '.join(written['models'])}")
