"""ONNX export in Unity ML-Agents' interface (DESIGN.md section 5), built with onnx.helper.

The graph is network.py's, op for op: [AveragePool(2) when the network pools] -> Flatten ->
Gemm -> Relu, Concat with obs_1 (`paper-v1`) or with what network.trunk_vector reads of it
(`paper-v2`: Gather the own features; Gather the message slots -> Reshape [B,6,4] -> MatMul,
Add, Relu -> Mul by the Gathered presence flags -> Reshape [B,2,3,16] -> ReduceSum over the
slots -> Reshape [B,32]), two Gemm/Relu, then the heads. Outputs: deterministic_continuous_actions =
clip(mu,-3,3)/3; continuous_actions = clip(mu + std * N(0,1), -3, 3)/3 (the RandomNormalLike
node's name ends in "Like": tract picks that op by node name); deterministic_discrete_actions
= the arg-max per branch (int64); discrete_actions = a sample per branch (Gumbel-max, through
a RandomUniformLike node); and the four constants.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from . import network
from . import observation as ob
from .observation import CAMERA_SHAPE

OPSET = 13


def trunk_vector(p, const, node):
    """The nodes of network.trunk_vector: the tensors concatenated after the camera's."""
    if "msg" not in p:
        return ["obs_1"]
    frames, slots, width = ob.FRAME_STACK, ob.V2_MESSAGES, ob.V2_MESSAGE_FEATURES
    enc = p["msg"]["w"].shape[1]
    own = node("Gather", ["obs_1", const("v2.own", ob.V2_OWN)], "v2_own", axis=1)
    m = node("Gather", ["obs_1", const("v2.slots", ob.V2_SLOTS)], "v2_slots", axis=1)
    m = node("Reshape", [m, const("v2.slots_shape", np.array([-1, frames * slots, width], np.int64))],
             "v2_slot_rows")
    h = node("MatMul", [m, const("msg.w", p["msg"]["w"].astype(np.float32))], "msg_mm")
    h = node("Relu", [node("Add", [h, const("msg.b", p["msg"]["b"].astype(np.float32))], "msg_pre")],
             "msg_enc")
    present = node("Gather", ["obs_1", const("v2.present", ob.V2_PRESENT)], "v2_present", axis=1)
    present = node("Reshape", [present, const("v2.present_shape",
                                              np.array([-1, frames * slots, 1], np.int64))],
                   "v2_present_rows")
    h = node("Mul", [h, present], "msg_heard")
    h = node("Reshape", [h, const("v2.frame_shape", np.array([-1, frames, slots, enc], np.int64))],
             "msg_frames")
    pooled = node("ReduceSum", [h, const("v2.slot_axis", np.array([2], np.int64))], "msg_sum",
                  keepdims=0)
    pooled = node("Reshape", [pooled, const("v2.pooled_shape", np.array([-1, frames * enc], np.int64))],
                  "msg_pooled")
    return [own, pooled]


def to_onnx(params, path, producer="reforest-train"):
    params = network.fold_norm(params)  # a normaliser is folded into the first trunk layer
    p = {k: (np.asarray(v) if not isinstance(v, dict) else {kk: np.asarray(vv) for kk, vv in v.items()})
         for k, v in params.items()}
    inits, nodes = [], []

    def const(name, arr):
        inits.append(numpy_helper.from_array(np.asarray(arr), name))
        return name

    def node(op, inputs, output, name=None, **attrs):
        nodes.append(helper.make_node(op, inputs, [output], name=name or f"{op}_{len(nodes)}", **attrs))
        return output

    def dense(x, layer, out):
        w = const(f"{layer}.w", p[layer]["w"].astype(np.float32))
        b = const(f"{layer}.b", p[layer]["b"].astype(np.float32))
        return node("Gemm", [x, w, b], out)

    k = network.camera_pool(params)
    px = "obs_0"
    c = network.pixel_channels(params)
    if c > 0:
        w = const("pix.w", p["pix"]["w"].astype(np.float32).reshape(c, 1, 1, 1))
        b = const("pix.b", p["pix"]["b"].astype(np.float32))
        px = node("Relu", [node("Conv", [px, w, b], "pix_pre", kernel_shape=[1, 1])], "pix_out")
    pooled = px if k == 1 else node("AveragePool", [px], "cam_pool", kernel_shape=[k, k],
                                    strides=[k, k])
    flat = node("Flatten", [pooled], "cam_flat", axis=1)
    cam = node("Relu", [dense(flat, "cam", "cam_pre")], "cam_feat")
    x = node("Concat", [cam, *trunk_vector(p, const, node)], "trunk_in", axis=1)
    x = node("Relu", [dense(x, "h1", "h1_pre")], "h1_out")
    x = node("Relu", [dense(x, "h2", "h2_pre")], "h2_out")
    mu = dense(x, "mu", "mu")
    logits = dense(x, "logits", "logits")

    lo, hi, three = const("clip_lo", np.float32(-3.0)), const("clip_hi", np.float32(3.0)), const("three", np.array([3.0], np.float32))
    clipped = node("Clip", [mu, lo, hi], "mu_clipped")
    node("Div", [clipped, three], "deterministic_continuous_actions")
    std = const("std", np.exp(p["log_std"]).astype(np.float32))
    noise = node("RandomNormalLike", [mu], "noise", name="action_noise_RandomNormalLike",
                 mean=0.0, scale=1.0)
    scaled = node("Mul", [noise, std], "noise_scaled")
    sample = node("Add", [mu, scaled], "sample")
    node("Div", [node("Clip", [sample, lo, hi], "sample_clipped"), three], "continuous_actions")

    # Sampled discrete actions by the Gumbel-max trick: argmax(logits - log(-log(U))).
    uniform = node("RandomUniformLike", [logits], "gumbel_u", name="gumbel_RandomUniformLike",
                   low=1e-6, high=1.0 - 1e-6)
    gumbel = node("Neg", [node("Log", [node("Neg", [node("Log", [uniform], "log_u")], "neg_log_u")],
                                "log_neg_log_u")], "gumbel")
    perturbed = node("Add", [logits, gumbel], "logits_sampled")
    for out, source in (("deterministic_discrete_actions", logits), ("discrete_actions", perturbed)):
        branches = []
        for i in range(2):
            s = const(f"{out}.b{i}.start", np.array([2 * i], np.int64))
            e = const(f"{out}.b{i}.end", np.array([2 * i + 2], np.int64))
            a = const(f"{out}.b{i}.axes", np.array([1], np.int64))
            sl = node("Slice", [source, s, e, a], f"{out}_branch{i}")
            branches.append(node("ArgMax", [sl], f"{out}_branch{i}_argmax", axis=1, keepdims=1))
        node("Concat", branches, out, axis=1)

    constants = {
        "version_number": np.array([3.0], np.float32),
        "memory_size": np.array([0.0], np.float32),
        "continuous_action_output_shape": np.array([3.0], np.float32),
        "discrete_action_output_shape": np.array([[2.0, 2.0]], np.float32),
    }
    for name, value in constants.items():
        nodes.append(helper.make_node("Constant", [], [name], name=f"{name}_const",
                                      value=numpy_helper.from_array(value)))

    B = "batch"
    inputs = [
        helper.make_tensor_value_info("obs_0", TensorProto.FLOAT, [B, *CAMERA_SHAPE]),
        helper.make_tensor_value_info("obs_1", TensorProto.FLOAT, [B, network.vector_len(params)]),
    ]
    outputs = [
        helper.make_tensor_value_info("deterministic_continuous_actions", TensorProto.FLOAT, [B, 3]),
        helper.make_tensor_value_info("continuous_actions", TensorProto.FLOAT, [B, 3]),
        helper.make_tensor_value_info("deterministic_discrete_actions", TensorProto.INT64, [B, 2]),
        helper.make_tensor_value_info("discrete_actions", TensorProto.INT64, [B, 2]),
    ] + [helper.make_tensor_value_info(n, TensorProto.FLOAT, list(v.shape)) for n, v in constants.items()]
    graph = helper.make_graph(nodes, "reforest_policy", inputs, outputs, inits)
    model = helper.make_model(graph, producer_name=producer,
                              opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path
