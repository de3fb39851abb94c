"""Export a trained actor to the ML-Agents 2.0 ONNX layout (docs/design.md#6-policy-file-format), opset 9.

The graph is written node by node with ``onnx.helper`` from the actor's
weights (no tracing), so the operators are exactly ML-Agents' set and the
file loads in onnxruntime and in ``lcx-agent``. Names, shapes and constants
come from :mod:`lcx_train.onnx_layout` (shared with the test-model builder):

inputs   obs_0 float32 [batch, 4, 30, 30], action_masks float32 [batch, 2]
outputs  version_number [1] = 3, memory_size [1] = 0,
         continuous_actions [batch, 3]       clamp(mu + sigma * eps, -3, 3) / 3
         deterministic_continuous_actions    clamp(mu, -3, 3) / 3
         continuous_action_output_shape [1] = 3
         discrete_actions int64 [batch, 1]   Multinomial over the masked probabilities
         deterministic_discrete_actions int64 [batch, 1]  ArgMax
         discrete_action_output_shape [1, 1] = [[2]]
"""

from __future__ import annotations

import numpy as np
import onnx
import torch
from onnx import TensorProto, helper, numpy_helper

from . import onnx_layout as layout
from .networks import N_DISC, Actor

OPSET = layout.OPSET


def build_onnx(actor: Actor, doc: str = "") -> onnx.ModelProto:
    sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in actor.state_dict().items()}
    inits, nodes = [], []

    def const(name, arr):
        inits.append(numpy_helper.from_array(np.asarray(arr, np.float32), name=name))
        return name

    def node(op, ins, outs, **kw):
        nodes.append(helper.make_node(op, ins, outs, name=outs[0] + "_" + op, **kw))
        return outs[0]

    def gemm(x, prefix, out):
        return node("Gemm", [x, const(prefix + ".weight", sd[prefix + ".weight"]), const(prefix + ".bias", sd[prefix + ".bias"])],
                    [out], transB=1)

    x = node("Conv", [layout.OBS_INPUT, const("conv1.weight", sd["encoder.conv1.weight"]), const("conv1.bias", sd["encoder.conv1.bias"])],
             ["conv1"], kernel_shape=[8, 8], strides=[4, 4])
    x = node("LeakyRelu", [x], ["act1"], alpha=0.01)
    x = node("Conv", [x, const("conv2.weight", sd["encoder.conv2.weight"]), const("conv2.bias", sd["encoder.conv2.bias"])],
             ["conv2"], kernel_shape=[4, 4], strides=[2, 2])
    x = node("LeakyRelu", [x], ["act2"], alpha=0.01)
    x = node("Flatten", [x], ["flat"], axis=1)
    x = node("LeakyRelu", [gemm(x, "encoder.dense", "enc_dense")], ["enc"], alpha=0.01)
    i = 0
    layer = 0
    while f"body.{i}.weight" in sd:
        y = gemm(x, f"body.{i}", f"body{layer}")
        s = node("Sigmoid", [y], [f"body{layer}_sig"])
        x = node("Mul", [y, s], [f"body{layer}_swish"])
        i += 2
        layer += 1
    hidden = x
    # continuous
    mu = gemm(hidden, "mu", "mu")
    node("Clip", [mu], ["mu_clip"], min=-3.0, max=3.0)
    three = const("three", np.array(3.0, np.float32))
    node("Div", ["mu_clip", three], [layout.DET_CONT_OUTPUT])
    sigma = np.exp(np.clip(sd["log_sigma"], -20, 2)).astype(np.float32)
    node("RandomNormalLike", [mu], ["eps"], dtype=TensorProto.FLOAT)
    node("Mul", ["eps", const("sigma", sigma)], ["noise"])
    node("Add", [mu, "noise"], ["sample"])
    node("Clip", ["sample"], ["sample_clip"], min=-3.0, max=3.0)
    node("Div", ["sample_clip", three], [layout.CONT_OUTPUT])
    # discrete: softmax * mask, renormalised (ML-Agents' branch masking)
    logits = gemm(hidden, "logits", "logits")
    node("Softmax", [logits], ["probs_raw"], axis=1)
    node("Mul", ["probs_raw", layout.MASK_INPUT], ["probs_masked"])
    node("ReduceSum", ["probs_masked"], ["probs_sum"], axes=[1], keepdims=1)
    node("Div", ["probs_masked", "probs_sum"], ["probs"])
    node("Add", ["probs", const("eps_small", np.array(1e-7, np.float32))], ["probs_eps"])
    node("Log", ["probs_eps"], ["log_probs"])
    node("Multinomial", ["log_probs"], [layout.DISC_OUTPUT], dtype=TensorProto.INT64, sample_size=1)
    node("ArgMax", ["probs"], [layout.DET_DISC_OUTPUT], axis=1, keepdims=1)
    nodes.extend(layout.constant_nodes())
    return layout.make_model("lcx_poca_policy", nodes, layout.inputs(), layout.outputs(), inits, "lcx-train",
                             doc or "LCX MA-POCA policy (ML-Agents 2.0 layout)")


def export(actor: Actor, path: str, doc: str = "") -> str:
    onnx.save(build_onnx(actor, doc), path)
    return path


@torch.no_grad()
def torch_deterministic(actor: Actor, obs: np.ndarray, masks: np.ndarray | None = None):
    """The deterministic actions as the exported graph computes them, in PyTorch."""
    o = torch.from_numpy(np.asarray(obs, np.float32))
    m = None if masks is None else torch.from_numpy(np.asarray(masks, np.float32))
    mu, _, probs = actor.dist(o, m)
    return Actor.env_action(mu).numpy(), probs.argmax(-1, keepdim=True).numpy().astype(np.int64)


def onnx_run(path: str, obs: np.ndarray, masks: np.ndarray | None = None):
    import onnxruntime as ort

    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    obs = np.asarray(obs, np.float32)
    if masks is None:
        masks = np.ones((obs.shape[0], N_DISC), np.float32)
    names = [o.name for o in sess.get_outputs()]
    out = sess.run(None, {layout.OBS_INPUT: obs, layout.MASK_INPUT: np.asarray(masks, np.float32)})
    return dict(zip(names, out, strict=True))
