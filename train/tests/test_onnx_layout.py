"""The shared ONNX layout, the encoder's constants from the bindings, and the test-model builder."""

import hashlib
import os
import subprocess
import sys

import numpy as np
import onnx
import pytest

import lcx_env

from lcx_train import onnx_layout as layout
from lcx_train.make_test_model import WRONG_SIDE, build

# how each committed test model is made: python -m lcx_train make-test-model ARGS --out models/NAME
COMMITTED = {
    "test-policy.onnx": dict(side=None, args=[]),
    "test-wrong-shape.onnx": dict(side=WRONG_SIDE, args=["--wrong-shape"]),
    "test-nomask-float.onnx": dict(side=None, width=16, mask=False, float_discrete=True,
                                   args=["--hidden", "16", "--no-mask", "--float-discrete"]),
    "test-symbolic-wrong.onnx": dict(side=None, width=16, n_cont=2, symbolic_outputs=True,
                                     args=["--hidden", "16", "--continuous", "2", "--symbolic-outputs"]),
}


def test_encoder_constants_come_from_the_bindings():
    c, h, w = lcx_env.OBS_SHAPE
    assert (c, h, w) == (lcx_env.CHANNELS, lcx_env.GRID, lcx_env.GRID)
    assert lcx_env.OBS_LEN == c * h * w
    chans = [lcx_env.CH_UNDETECTED, lcx_env.CH_AGENT, lcx_env.CH_OBSTACLE, lcx_env.CH_DETECTED]
    assert sorted(chans) == list(range(c))
    assert layout.OBS_SHAPE == tuple(lcx_env.OBS_SHAPE)
    # the grid covers the sensor range in 1 m cells
    assert lcx_env.GRID == 2 * lcx_env.SENSOR_RANGE / lcx_env.CELL_SIZE_M
    centres = lcx_env.cell_centres()
    assert centres.shape == (lcx_env.GRID**2, 2) and centres.dtype == np.float32
    # row 0 farthest ahead, column 0 leftmost (docs/design.md#5-sensor-encoding)
    assert centres[0].tolist() == [14.5, 14.5] and centres[-1].tolist() == [-14.5, -14.5]
    assert centres[lcx_env.GRID - 1].tolist() == [14.5, -14.5]


def test_layout_lists_agree():
    outs = layout.outputs()
    assert tuple(o.name for o in outs) == layout.OUTPUT_NAMES
    assert [i.name for i in layout.inputs()] == [layout.OBS_INPUT, layout.MASK_INPUT]
    assert [i.name for i in layout.inputs(mask=False)] == [layout.OBS_INPUT]
    consts = {n.output[0] for n in layout.constant_nodes()}
    assert consts == {layout.VERSION_NUMBER_OUTPUT, layout.MEMORY_SIZE_OUTPUT, layout.CONT_SHAPE_OUTPUT,
                      layout.DISC_SHAPE_OUTPUT}
    assert (layout.VERSION_NUMBER, layout.MEMORY_SIZE, layout.OPSET) == (3, 0, 9)


@pytest.mark.parametrize("name", sorted(COMMITTED))
def test_builder_reproduces_the_committed_models(name, repo_root):
    path = os.path.join(repo_root, "models", name)
    if not os.path.exists(path):
        pytest.skip(f"{path} is not in this checkout")
    spec = {k: v for k, v in COMMITTED[name].items() if k != "args"}
    side = spec.pop("side") or lcx_env.GRID
    built = build(side, 7, **spec).SerializeToString()
    want = open(path, "rb").read()
    assert hashlib.sha256(built).hexdigest() == hashlib.sha256(want).hexdigest(), (
        f"make-test-model {' '.join(COMMITTED[name]['args'])} no longer reproduces models/{name} byte for byte")


def test_cli_writes_a_model_from_any_directory(tmp_path, repo_root):
    # run from a directory outside the source tree: the installed package is found
    out = tmp_path / "m.onnx"
    r = subprocess.run([sys.executable, "-m", "lcx_train", "make-test-model", "--hidden", "16", "--out", str(out)],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    m = onnx.load(str(out))
    assert [o.name for o in m.graph.output] == list(layout.OUTPUT_NAMES)
    dims = [d.dim_param or d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim]
    assert dims == ["batch", *lcx_env.OBS_SHAPE]
    import onnxruntime as ort

    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    feeds = {"obs_0": np.zeros((2, *lcx_env.OBS_SHAPE), np.float32), "action_masks": np.ones((2, 2), np.float32)}
    res = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, feeds), strict=True))
    assert res["version_number"].tolist() == [3.0] and res["memory_size"].tolist() == [0.0]
    assert res["deterministic_discrete_actions"].shape == (2, 1)
