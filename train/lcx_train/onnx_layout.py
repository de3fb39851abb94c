"""The ML-Agents 2.0 ONNX policy layout that lcx-agent loads (docs/design.md#6-policy-file-format).

One place for the facts that the exporter (:mod:`lcx_train.export`) and the
test-model builder (:mod:`lcx_train.make_test_model`) both write:

inputs
  obs_0          float32 [batch, 4, 30, 30]   CHW grid (the shared encoder; OBS_SHAPE from lcx_env)
  action_masks   float32 [batch, 2]           1 = allowed
outputs, in this order
  version_number                     float32 [1]        = 3
  memory_size                        float32 [1]        = 0
  continuous_actions                 float32 [batch, 3] sampled
  continuous_action_output_shape     float32 [1]        = 3
  deterministic_continuous_actions   float32 [batch, 3] the mean
  discrete_actions                   int64   [batch, 1] sampled (Multinomial)
  discrete_action_output_shape       float32 [1, 1]     = [[2]]
  deterministic_discrete_actions     int64   [batch, 1] ArgMax

opset 9, IR version 7. The builder's variants (a wrong observation side,
no mask input, float discrete outputs, another or a symbolic continuous
size) are parameters of :func:`inputs` and :func:`outputs`, so that the
files the agent's tests refuse differ from a good one only where they mean to.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from .spaces import N_CONT, N_DISC, OBS_SHAPE  # the sizes the layout declares (also read from here)

OPSET = 9
IR_VERSION = 7
VERSION_NUMBER = 3  # ML-Agents' MODEL_EXPORT_VERSION
MEMORY_SIZE = 0  # no recurrent memory

BATCH = "batch"
OBS_INPUT = "obs_0"
MASK_INPUT = "action_masks"
VERSION_NUMBER_OUTPUT = "version_number"
MEMORY_SIZE_OUTPUT = "memory_size"
CONT_OUTPUT = "continuous_actions"
CONT_SHAPE_OUTPUT = "continuous_action_output_shape"
DET_CONT_OUTPUT = "deterministic_continuous_actions"
DISC_OUTPUT = "discrete_actions"
DISC_SHAPE_OUTPUT = "discrete_action_output_shape"
DET_DISC_OUTPUT = "deterministic_discrete_actions"
OUTPUT_NAMES = (
    VERSION_NUMBER_OUTPUT, MEMORY_SIZE_OUTPUT, CONT_OUTPUT, CONT_SHAPE_OUTPUT, DET_CONT_OUTPUT, DISC_OUTPUT,
    DISC_SHAPE_OUTPUT, DET_DISC_OUTPUT,
)


def inputs(side: int | None = None, mask: bool = True) -> list[onnx.ValueInfoProto]:
    """obs_0 [batch, C, side, side] (side: the grid's unless given) and, with ``mask``, action_masks [batch, 2]."""
    c, h, w = OBS_SHAPE
    if side is not None:
        h = w = side
    out = [helper.make_tensor_value_info(OBS_INPUT, TensorProto.FLOAT, [BATCH, c, h, w])]
    if mask:
        out.append(helper.make_tensor_value_info(MASK_INPUT, TensorProto.FLOAT, [BATCH, N_DISC]))
    return out


def outputs(n_cont: int | str = N_CONT, disc_type: int = TensorProto.INT64) -> list[onnx.ValueInfoProto]:
    """The eight outputs in order; ``n_cont`` may be a symbolic dimension name (a file the agent's probe run refuses)."""
    return [
        helper.make_tensor_value_info(VERSION_NUMBER_OUTPUT, TensorProto.FLOAT, [1]),
        helper.make_tensor_value_info(MEMORY_SIZE_OUTPUT, TensorProto.FLOAT, [1]),
        helper.make_tensor_value_info(CONT_OUTPUT, TensorProto.FLOAT, [BATCH, n_cont]),
        helper.make_tensor_value_info(CONT_SHAPE_OUTPUT, TensorProto.FLOAT, [1]),
        helper.make_tensor_value_info(DET_CONT_OUTPUT, TensorProto.FLOAT, [BATCH, n_cont]),
        helper.make_tensor_value_info(DISC_OUTPUT, disc_type, [BATCH, 1]),
        helper.make_tensor_value_info(DISC_SHAPE_OUTPUT, TensorProto.FLOAT, [1, 1]),
        helper.make_tensor_value_info(DET_DISC_OUTPUT, disc_type, [BATCH, 1]),
    ]


def constant_nodes(n_cont: int = N_CONT) -> list[onnx.NodeProto]:
    """Constant nodes for version_number, memory_size and the two action-shape outputs."""
    nodes = []
    for name, val in [
        (VERSION_NUMBER_OUTPUT, np.array([float(VERSION_NUMBER)], np.float32)),
        (MEMORY_SIZE_OUTPUT, np.array([float(MEMORY_SIZE)], np.float32)),
        (CONT_SHAPE_OUTPUT, np.array([float(n_cont)], np.float32)),
        (DISC_SHAPE_OUTPUT, np.array([[float(N_DISC)]], np.float32)),
    ]:
        nodes.append(helper.make_node("Constant", [], [name], value=numpy_helper.from_array(val, name=f"{name}.value"), name=name))
    return nodes


def make_model(graph_name, nodes, ins, outs, initializers, producer, doc) -> onnx.ModelProto:
    """The checked model at this layout's opset and IR version."""
    graph = helper.make_graph(nodes, graph_name, ins, outs, initializer=initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name=producer)
    model.ir_version = IR_VERSION
    model.doc_string = doc
    onnx.checker.check_model(model)
    return model
