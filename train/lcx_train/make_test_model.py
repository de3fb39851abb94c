"""Build a small ML-Agents-format test policy (ONNX, opset 9) for lcx-agent.

The model follows the ML-Agents 2.0 export layout of
docs/design.md#6-policy-file-format (inputs, outputs, constants:
:mod:`lcx_train.onnx_layout`, shared with the exporter): obs_0 [batch, 4, 30, 30]
and action_masks [batch, 2] in; version_number 3, memory_size 0, sampled and
deterministic continuous (in [-1, 1]) and discrete actions and their shapes out.

Network (the paper's size, random weights, seeded): the ML-Agents "simple"
visual encoder Conv 16@8x8 stride 4 -> LeakyReLU -> Conv 32@4x4 stride 2 ->
LeakyReLU -> Flatten -> Dense 256 -> LeakyReLU, then 2 x [Dense 256, Swish].
Heads: continuous mean Dense 3 (+ a forward bias so the robot drives), a
state-independent log std, discrete logits Dense 2 over the hidden state plus
a hand-set term that favours "observe" when channel 0 (undetected landmarks)
is non-empty, so the untrained test model still observes now and then.
Masking as ML-Agents does it: logits * mask - 1e8 * (1 - mask).

It is NOT a trained policy: it exists to test loading, shape checks,
deterministic vs stochastic outputs and the agent's loop end to end.

Usage: python -m lcx_train make-test-model [--out models/test-policy.onnx]
       [--wrong-shape] (obs_0 [batch, 4, 20, 20]: a model the agent must refuse)
       [--seed N] [--hidden 256]
       variants for the loader's tests (committed, hidden 16):
       --hidden 16 --no-mask --float-discrete --out models/test-nomask-float.onnx
           (no action_masks input, float32 discrete outputs: must load)
       --hidden 16 --continuous 2 --symbolic-outputs --out models/test-symbolic-wrong.onnx
           (declares [batch, n_cont], produces [1, 2]: refused by the probe run)
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from . import onnx_layout as layout
from .onnx_layout import N_CONT, N_DISC

C, H, W = layout.OBS_SHAPE
HIDDEN = 256
WRONG_SIDE = 20  # the grid side of the model the agent must refuse


def build(side: int, seed: int, width: int = HIDDEN, mask: bool = True, float_discrete: bool = False,
          n_cont: int = N_CONT, symbolic_outputs: bool = False) -> onnx.ModelProto:
    rng = np.random.default_rng(seed)
    inits = []
    nodes = []

    def const(name, arr):
        inits.append(numpy_helper.from_array(np.asarray(arr), name=name))
        return name

    def he(shape, fan_in):
        return (rng.standard_normal(shape) * np.sqrt(2.0 / fan_in)).astype(np.float32)

    def dense(x, n_in, n_out, name, scale=1.0, bias=None):
        w = const(f"{name}.weight", (he((n_out, n_in), n_in) * scale).astype(np.float32))
        b = const(f"{name}.bias", np.zeros(n_out, np.float32) if bias is None else np.asarray(bias, np.float32))
        y = f"{name}.out"
        nodes.append(helper.make_node("Gemm", [x, w, b], [y], transB=1, name=name))
        return y

    def leaky(x, name):
        y = f"{name}.out"
        nodes.append(helper.make_node("LeakyRelu", [x], [y], alpha=0.01, name=name))
        return y

    def swish(x, name):
        s = f"{name}.sig"
        y = f"{name}.out"
        nodes.append(helper.make_node("Sigmoid", [x], [s], name=f"{name}.sigmoid"))
        nodes.append(helper.make_node("Mul", [x, s], [y], name=f"{name}.mul"))
        return y

    # --- encoder ------------------------------------------------------------
    c1w = const("conv1.weight", he((16, C, 8, 8), C * 64))
    c1b = const("conv1.bias", np.zeros(16, np.float32))
    nodes.append(helper.make_node("Conv", [layout.OBS_INPUT, c1w, c1b], ["conv1.out"], kernel_shape=[8, 8], strides=[4, 4], name="conv1"))
    x = leaky("conv1.out", "act1")
    s1 = (side - 8) // 4 + 1
    c2w = const("conv2.weight", he((32, 16, 4, 4), 16 * 16))
    c2b = const("conv2.bias", np.zeros(32, np.float32))
    nodes.append(helper.make_node("Conv", [x, c2w, c2b], ["conv2.out"], kernel_shape=[4, 4], strides=[2, 2], name="conv2"))
    x = leaky("conv2.out", "act2")
    s2 = (s1 - 4) // 2 + 1
    nodes.append(helper.make_node("Flatten", [x], ["flat"], axis=1, name="flatten"))
    flat = 32 * s2 * s2
    x = leaky(dense("flat", flat, width, "encoder.dense"), "encoder.act")
    # --- body: 2 x [width, Swish] ---------------------------------------------
    for i in range(2):
        x = swish(dense(x, width, width, f"body{i}"), f"body{i}.swish")
    hidden = x

    # --- continuous head -----------------------------------------------------
    mu = dense(hidden, width, n_cont, "mu", scale=0.5, bias=[0.6] + [0.0] * (n_cont - 1))
    nodes.append(helper.make_node("Clip", [mu], [layout.DET_CONT_OUTPUT], min=-1.0, max=1.0, name="clip_det"))
    log_std = const("log_std", np.full((1, n_cont), -0.5, np.float32))
    nodes.append(helper.make_node("Exp", [log_std], ["std"], name="exp_std"))
    nodes.append(helper.make_node("RandomNormalLike", [mu], ["eps"], dtype=TensorProto.FLOAT, name="eps"))
    nodes.append(helper.make_node("Mul", ["eps", "std"], ["noise"], name="noise"))
    nodes.append(helper.make_node("Add", [mu, "noise"], ["sampled"], name="sample"))
    nodes.append(helper.make_node("Clip", ["sampled"], [layout.CONT_OUTPUT], min=-1.0, max=1.0, name="clip_sample"))

    # --- discrete head (observe / communicate) --------------------------------
    logits_h = dense(hidden, width, N_DISC, "logits", scale=0.05)
    nodes.append(helper.make_node("Flatten", [layout.OBS_INPUT], ["obs_flat"], axis=1, name="obs_flatten"))
    cells = side * side
    w_obs = np.zeros((C * cells, N_DISC), np.float32)
    w_obs[0:cells, 1] = 1.5  # each undetected landmark cell pushes towards "observe"
    b_obs = np.array([1.0, 0.0], np.float32)  # no undetected landmark: don't observe
    obs_w, obs_b = const("obs_logits.weight", w_obs), const("obs_logits.bias", b_obs)
    nodes.append(helper.make_node("Gemm", ["obs_flat", obs_w, obs_b], ["logits_obs"], name="obs_logits"))
    nodes.append(helper.make_node("Add", [logits_h, "logits_obs"], ["logits"], name="logits_sum"))
    if mask:
        # mask: logits * mask - 1e8 * (1 - mask)
        nodes.append(helper.make_node("Mul", ["logits", layout.MASK_INPUT], ["logits_m"], name="mask_mul"))
        nodes.append(helper.make_node("Sub", [const("one", np.array(1.0, np.float32)), layout.MASK_INPUT], ["inv_mask"], name="mask_inv"))
        nodes.append(helper.make_node("Mul", ["inv_mask", const("big", np.array(1e8, np.float32))], ["mask_pen"], name="mask_pen"))
        nodes.append(helper.make_node("Sub", ["logits_m", "mask_pen"], ["masked_logits"], name="mask_sub"))
    else:
        nodes.append(helper.make_node("Identity", ["logits"], ["masked_logits"], name="no_mask"))
    nodes.append(helper.make_node("Softmax", ["masked_logits"], ["probs"], axis=1, name="softmax"))
    nodes.append(helper.make_node("Log", ["probs"], ["log_probs"], name="log"))
    disc, det_disc = (layout.DISC_OUTPUT, layout.DET_DISC_OUTPUT)
    if float_discrete:
        disc, det_disc = ("discrete_i64", "det_discrete_i64")
    nodes.append(helper.make_node("Multinomial", ["log_probs"], [disc], dtype=TensorProto.INT64, sample_size=1, name="multinomial"))
    nodes.append(helper.make_node("ArgMax", ["masked_logits"], [det_disc], axis=1, keepdims=1, name="argmax"))
    if float_discrete:
        nodes.append(helper.make_node("Cast", [disc], [layout.DISC_OUTPUT], to=TensorProto.FLOAT, name="cast_disc"))
        nodes.append(helper.make_node("Cast", [det_disc], [layout.DET_DISC_OUTPUT], to=TensorProto.FLOAT, name="cast_det_disc"))

    # --- constants of the ML-Agents convention ---------------------------------
    nodes.extend(layout.constant_nodes(n_cont))

    ins = layout.inputs(side, mask=mask)
    outs = layout.outputs("n_cont" if symbolic_outputs else n_cont, TensorProto.FLOAT if float_discrete else TensorProto.INT64)
    return layout.make_model("lcx_test_policy", nodes, ins, outs, inits, "lcx-make-test-model",
                             "LCX test policy: ML-Agents 2.0 layout, random weights, not trained")


# the repository root (this file is train/lcx_train/make_test_model.py): default outputs go to its models/
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--out", default=None, help="default: models/test-policy.onnx (models/test-wrong-shape.onnx with --wrong-shape)")
    ap.add_argument("--wrong-shape", action="store_true", help=f"obs_0 [batch, {C}, {WRONG_SIDE}, {WRONG_SIDE}]")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--hidden", type=int, default=HIDDEN, help="hidden width (256 = the paper's)")
    ap.add_argument("--no-mask", action="store_true", help="no action_masks input")
    ap.add_argument("--float-discrete", action="store_true", help="discrete outputs as float32")
    ap.add_argument("--continuous", type=int, default=N_CONT, help="continuous action size (3 is right)")
    ap.add_argument("--symbolic-outputs", action="store_true", help="declare the continuous size symbolically")


def run(a: argparse.Namespace) -> str:
    side = WRONG_SIDE if a.wrong_shape else H
    out = a.out or os.path.join(ROOT, "models", "test-wrong-shape.onnx" if a.wrong_shape else "test-policy.onnx")
    model = build(side, a.seed, width=a.hidden, mask=not a.no_mask, float_discrete=a.float_discrete,
                  n_cont=a.continuous, symbolic_outputs=a.symbolic_outputs)
    onnx.save(model, out)
    print(f"{out}: {os.path.getsize(out)} bytes, obs_0 [batch, {C}, {side}, {side}]")
    return out
