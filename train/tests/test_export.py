"""ONNX export: layout, parity with PyTorch on recorded observations, loads in lcx-agent."""

import os
import subprocess

import numpy as np
import onnx
import pytest
import torch

import lcx_env

from lcx_train.export import build_onnx, export, onnx_run, torch_deterministic
from lcx_train.networks import Actor

# the ML-Agents 2.0 names, spelt out here (not taken from lcx_train.onnx_layout) so that a change there shows
NAMES = ["version_number", "memory_size", "continuous_actions", "continuous_action_output_shape",
         "deterministic_continuous_actions", "discrete_actions", "discrete_action_output_shape",
         "deterministic_discrete_actions"]


def recorded_obs(n_steps=20):
    env = lcx_env.BatchedEnv(2, 4, 3, 6, 0.0, **lcx_env.presets()["bounded"])
    rng = np.random.default_rng(0)
    out = [env.reset(3)]
    for _ in range(n_steps):
        o, *_ = env.step(rng.uniform(-1, 1, (8, 3)).astype(np.float32), (rng.random(8) < 0.3).astype(np.int64))
        out.append(o)
    return np.concatenate(out)


@pytest.fixture(scope="module")
def actor():
    torch.manual_seed(5)
    a = Actor(256, 2)
    # move away from the initialisation so both heads matter
    with torch.no_grad():
        for p in a.parameters():
            p.add_(0.05 * torch.randn_like(p))
        # near even odds: the recorded observations get both discrete choices
        a.logits.bias.copy_(torch.tensor([0.0, 0.1]))
    return a


@pytest.fixture(scope="module")
def model_path(actor, tmp_path_factory):
    return export(actor, str(tmp_path_factory.mktemp("onnx") / "policy.onnx"))


def test_layout(model_path):
    m = onnx.load(model_path)
    assert [i.name for i in m.graph.input] == ["obs_0", "action_masks"]
    assert sorted(o.name for o in m.graph.output) == sorted(NAMES)
    assert m.opset_import[0].version == 9
    dims = [d.dim_param or d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim]
    assert dims == ["batch", *lcx_env.OBS_SHAPE]
    out = onnx_run(model_path, recorded_obs(2)[:5])
    assert out["version_number"].tolist() == [3.0]
    assert out["memory_size"].tolist() == [0.0]
    assert out["continuous_action_output_shape"].tolist() == [3.0]
    assert out["discrete_action_output_shape"].tolist() == [[2.0]]
    assert out["deterministic_continuous_actions"].shape == (5, 3)
    assert out["deterministic_discrete_actions"].shape == (5, 1) and out["deterministic_discrete_actions"].dtype == np.int64
    assert out["discrete_actions"].shape == (5, 1) and out["discrete_actions"].dtype == np.int64
    assert np.abs(out["continuous_actions"]).max() <= 1.0


def test_parity_with_torch(actor, model_path):
    obs = recorded_obs()
    assert obs.shape[0] == 168 and obs.sum() > 0
    want_c, want_d = torch_deterministic(actor, obs)
    got = onnx_run(model_path, obs)
    diff = np.abs(got["deterministic_continuous_actions"] - want_c).max()
    assert diff <= 1e-4, diff
    assert np.abs(want_c).max() <= 1.0
    np.testing.assert_array_equal(got["deterministic_discrete_actions"], want_d)
    # both choices occur, so the discrete parity is not that of a constant
    assert 0 < want_d.sum() < len(want_d), want_d.sum()


def test_masks_are_applied(model_path):
    obs = recorded_obs(3)
    masks = np.tile(np.array([[1.0, 0.0]], np.float32), (obs.shape[0], 1))
    out = onnx_run(model_path, obs, masks)
    assert (out["deterministic_discrete_actions"] == 0).all()
    assert (out["discrete_actions"] == 0).all()
    masks[:, :] = [0.0, 1.0]
    assert (onnx_run(model_path, obs, masks)["deterministic_discrete_actions"] == 1).all()


def test_small_network_exports_too():
    a = Actor(32, 1)
    m = build_onnx(a)
    assert len(m.graph.node) > 10


def agent_binary(root):
    """lcx-agent in LCX_BIN_DIR if set, else in $CARGO_TARGET_DIR (default target/) /debug."""
    bins = os.environ.get("LCX_BIN_DIR") or os.path.join(root, os.environ.get("CARGO_TARGET_DIR") or "target", "debug")
    return os.path.join(bins, "lcx-agent")


def test_model_loads_in_lcx_agent(model_path, repo_root):
    exe = agent_binary(repo_root)
    if not os.path.exists(exe):
        pytest.skip(f"{exe} is not built: run `cargo build --workspace --bins` in {repo_root} first "
                    "(or point LCX_BIN_DIR at the binaries)")
    # the agent loads and shape-checks the policy before it registers with the sim;
    # port 9 (discard) refuses the connection, so it stops right after loading
    r = subprocess.run([exe, "--policy", model_path, "--sim", "http://127.0.0.1:9", "--register-attempts", "1",
                        "--sim-timeout", "1"], capture_output=True, text=True, timeout=60, cwd=repo_root)
    text = r.stdout + r.stderr
    assert "cannot load the policy" not in text, text
    assert "loaded policy" in text, text
    # and a wrong model is refused through the same path (the check is real)
    bad = os.path.join(repo_root, "models", "test-wrong-shape.onnx")
    r = subprocess.run([exe, "--policy", bad, "--sim", "http://127.0.0.1:9", "--register-attempts", "1"],
                       capture_output=True, text=True, timeout=60, cwd=repo_root)
    assert "cannot load the policy" in r.stdout + r.stderr
