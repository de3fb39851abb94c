#!/usr/bin/env python3
"""Build a small ML-Agents-format test policy (ONNX, opset 9) for lcx-agent.

The model follows the ML-Agents 2.0 export convention of DESIGN section 6:

inputs
  obs_0          float32 [batch, 4, 30, 30]   CHW grid (the shared encoder)
  action_masks   float32 [batch, 2]           1 = allowed
outputs
  version_number                     float32 [1]        = 3
  memory_size                        float32 [1]        = 0
  continuous_actions                 float32 [batch, 3] sampled, in [-1, 1]
  continuous_action_output_shape     float32 [1]        = 3
  deterministic_continuous_actions   float32 [batch, 3] the mean, in [-1, 1]
  discrete_actions                   int64   [batch, 1] sampled (Multinomial)
  discrete_action_output_shape       float32 [1, 1]     = [[2]]
  deterministic_discrete_actions     int64   [batch, 1] ArgMax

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

Usage: python train/make_test_model.py [--out models/test-policy.onnx]
       [--wrong-shape] (obs_0 [batch, 4, 20, 20]: a model the agent must refuse)
       [--seed N] [--hidden 256]
       variants for the loader's tests (committed, hidden 16):
       --no-mask --float-discrete --out models/test-nomask-float.onnx
           (no action_masks input, float32 discrete outputs: must load)
       --continuous 2 --symbolic-outputs --out models/test-symbolic-wrong.onnx
           (declares [batch, n_cont], produces [1, 2]: refused by the probe run)
"""

import argparse
import os

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 9
C, H, W = 4, 30, 30
N_CONT = 3
N_DISC = 2
HIDDEN = 256


def build(side: int, seed: int, width: int = HIDDEN, mask: bool = True, float_discrete: bool = False,
          n_cont: int = N_CONT, symbolic_outputs: bool = False) -> onnx.ModelProto:
    HIDDEN = width  # noqa: N806 (the layer width of this build)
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
    nodes.append(helper.make_node("Conv", ["obs_0", c1w, c1b], ["conv1.out"], kernel_shape=[8, 8], strides=[4, 4], name="conv1"))
    x = leaky("conv1.out", "act1")
    s1 = (side - 8) // 4 + 1
    c2w = const("conv2.weight", he((32, 16, 4, 4), 16 * 16))
    c2b = const("conv2.bias", np.zeros(32, np.float32))
    nodes.append(helper.make_node("Conv", [x, c2w, c2b], ["conv2.out"], kernel_shape=[4, 4], strides=[2, 2], name="conv2"))
    x = leaky("conv2.out", "act2")
    s2 = (s1 - 4) // 2 + 1
    nodes.append(helper.make_node("Flatten", [x], ["flat"], axis=1, name="flatten"))
    flat = 32 * s2 * s2
    x = leaky(dense("flat", flat, HIDDEN, "encoder.dense"), "encoder.act")
    # --- body: 2 x [256, Swish] ---------------------------------------------
    for i in range(2):
        x = swish(dense(x, HIDDEN, HIDDEN, f"body{i}"), f"body{i}.swish")
    hidden = x

    # --- continuous head -----------------------------------------------------
    mu = dense(hidden, HIDDEN, n_cont, "mu", scale=0.5, bias=[0.6] + [0.0] * (n_cont - 1))
    nodes.append(helper.make_node("Clip", [mu], ["deterministic_continuous_actions"], min=-1.0, max=1.0, name="clip_det"))
    log_std = const("log_std", np.full((1, n_cont), -0.5, np.float32))
    nodes.append(helper.make_node("Exp", [log_std], ["std"], name="exp_std"))
    nodes.append(helper.make_node("RandomNormalLike", [mu], ["eps"], dtype=TensorProto.FLOAT, name="eps"))
    nodes.append(helper.make_node("Mul", ["eps", "std"], ["noise"], name="noise"))
    nodes.append(helper.make_node("Add", [mu, "noise"], ["sampled"], name="sample"))
    nodes.append(helper.make_node("Clip", ["sampled"], ["continuous_actions"], min=-1.0, max=1.0, name="clip_sample"))

    # --- discrete head (observe / communicate) --------------------------------
    logits_h = dense(hidden, HIDDEN, N_DISC, "logits", scale=0.05)
    nodes.append(helper.make_node("Flatten", ["obs_0"], ["obs_flat"], axis=1, name="obs_flatten"))
    cells = side * side
    w_obs = np.zeros((C * cells, N_DISC), np.float32)
    w_obs[0:cells, 1] = 1.5  # each undetected landmark cell pushes towards "observe"
    b_obs = np.array([1.0, 0.0], np.float32)  # no undetected landmark: don't observe
    nodes.append(helper.make_node("Gemm", ["obs_flat", const("obs_logits.weight", w_obs), const("obs_logits.bias", b_obs)], ["logits_obs"], name="obs_logits"))
    nodes.append(helper.make_node("Add", [logits_h, "logits_obs"], ["logits"], name="logits_sum"))
    if mask:
        # mask: logits * mask - 1e8 * (1 - mask)
        nodes.append(helper.make_node("Mul", ["logits", "action_masks"], ["logits_m"], name="mask_mul"))
        nodes.append(helper.make_node("Sub", [const("one", np.array(1.0, np.float32)), "action_masks"], ["inv_mask"], name="mask_inv"))
        nodes.append(helper.make_node("Mul", ["inv_mask", const("big", np.array(1e8, np.float32))], ["mask_pen"], name="mask_pen"))
        nodes.append(helper.make_node("Sub", ["logits_m", "mask_pen"], ["masked_logits"], name="mask_sub"))
    else:
        nodes.append(helper.make_node("Identity", ["logits"], ["masked_logits"], name="no_mask"))
    nodes.append(helper.make_node("Softmax", ["masked_logits"], ["probs"], axis=1, name="softmax"))
    nodes.append(helper.make_node("Log", ["probs"], ["log_probs"], name="log"))
    disc, det_disc = ("discrete_actions", "deterministic_discrete_actions")
    if float_discrete:
        disc, det_disc = ("discrete_i64", "det_discrete_i64")
    nodes.append(helper.make_node("Multinomial", ["log_probs"], [disc], dtype=TensorProto.INT64, sample_size=1, name="multinomial"))
    nodes.append(helper.make_node("ArgMax", ["masked_logits"], [det_disc], axis=1, keepdims=1, name="argmax"))
    if float_discrete:
        nodes.append(helper.make_node("Cast", [disc], ["discrete_actions"], to=TensorProto.FLOAT, name="cast_disc"))
        nodes.append(helper.make_node("Cast", [det_disc], ["deterministic_discrete_actions"], to=TensorProto.FLOAT, name="cast_det_disc"))

    # --- constants of the ML-Agents convention ---------------------------------
    for name, val in [
        ("version_number", np.array([3.0], np.float32)),
        ("memory_size", np.array([0.0], np.float32)),
        ("continuous_action_output_shape", np.array([float(n_cont)], np.float32)),
        ("discrete_action_output_shape", np.array([[float(N_DISC)]], np.float32)),
    ]:
        nodes.append(helper.make_node("Constant", [], [name], value=numpy_helper.from_array(val, name=f"{name}.value"), name=name))

    inputs = [helper.make_tensor_value_info("obs_0", TensorProto.FLOAT, ["batch", C, side, side])]
    if mask:
        inputs.append(helper.make_tensor_value_info("action_masks", TensorProto.FLOAT, ["batch", N_DISC]))
    cont_dim = "n_cont" if symbolic_outputs else n_cont
    disc_type = TensorProto.FLOAT if float_discrete else TensorProto.INT64
    outputs = [
        helper.make_tensor_value_info("version_number", TensorProto.FLOAT, [1]),
        helper.make_tensor_value_info("memory_size", TensorProto.FLOAT, [1]),
        helper.make_tensor_value_info("continuous_actions", TensorProto.FLOAT, ["batch", cont_dim]),
        helper.make_tensor_value_info("continuous_action_output_shape", TensorProto.FLOAT, [1]),
        helper.make_tensor_value_info("deterministic_continuous_actions", TensorProto.FLOAT, ["batch", cont_dim]),
        helper.make_tensor_value_info("discrete_actions", disc_type, ["batch", 1]),
        helper.make_tensor_value_info("discrete_action_output_shape", TensorProto.FLOAT, [1, 1]),
        helper.make_tensor_value_info("deterministic_discrete_actions", disc_type, ["batch", 1]),
    ]
    graph = helper.make_graph(nodes, "lcx_test_policy", inputs, outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="lcx-make-test-model")
    model.ir_version = 7
    model.doc_string = "LCX test policy: ML-Agents 2.0 layout, random weights, not trained"
    onnx.checker.check_model(model)
    return model


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap.add_argument("--out", default=None)
    ap.add_argument("--wrong-shape", action="store_true", help="obs_0 [batch, 4, 20, 20]")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--hidden", type=int, default=HIDDEN, help="hidden width (256 = the paper's)")
    ap.add_argument("--no-mask", action="store_true", help="no action_masks input")
    ap.add_argument("--float-discrete", action="store_true", help="discrete outputs as float32")
    ap.add_argument("--continuous", type=int, default=N_CONT, help="continuous action size (3 is right)")
    ap.add_argument("--symbolic-outputs", action="store_true", help="declare the continuous size symbolically")
    a = ap.parse_args()
    side = 20 if a.wrong_shape else H
    out = a.out or os.path.join(root, "models", "test-wrong-shape.onnx" if a.wrong_shape else "test-policy.onnx")
    model = build(side, a.seed, width=a.hidden, mask=not a.no_mask, float_discrete=a.float_discrete,
                  n_cont=a.continuous, symbolic_outputs=a.symbolic_outputs)
    onnx.save(model, out)
    print(f"{out}: {os.path.getsize(out)} bytes, obs_0 [batch, 4, {side}, {side}]")


if __name__ == "__main__":
    main()
