"""``policy.onnx`` built node by node with ``onnx.helper`` from the ``policy.npz`` arrays.

One graph, opset 17, input ``obs`` float32 [batch, N], outputs ``action`` float32 [batch, 12] and ``code``
int64 [batch] (the chosen codebook entry)::

    x = (obs − obs_mean) / obs_std                                         Sub, Div
    h = encoder(x)                                                         Gemm (+ Relu/Elu/Tanh/swish)
    stage 1: k = ArgMin(ReduceSumSquare(h) − 2 h·Cᵀ + ||C||²)               ReduceSumSquare, MatMul, ArgMin
    stage 2: k = ArgMax(h)                                                 ArgMax
    c = Gather(codebook, k)                                                Gather
    p = (obs[:, :P] − decoder_mean) / decoder_std                          Slice, Sub, Div
    action = decoder(Concat(p, c))                                         Concat, Gemm

Why a hand-built graph rather than tracing the JAX function with jax2onnx: jax2onnx 0.17.1 exported this
network exactly, but it pins orbax-checkpoint < 0.11.37 (vqloco needs >= 0.12 for its checkpoints) and left
the traced jitted function unusable until ``jax.clear_caches()``; the policy is a dozen standard operators,
and building them from the same arrays the NumPy forward reads keeps both exports one description
(vqloco.deploy.forward), checked against JAX in tests/export.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from vqloco.deploy import forward
from vqloco.deploy import spec as spec_lib


def _activation(nodes: list, x: str, activation: str, name: str) -> str:
  out = f"{name}_act"
  if activation == "relu":
    nodes.append(helper.make_node("Relu", [x], [out], name=out))
  elif activation == "elu":
    nodes.append(helper.make_node("Elu", [x], [out], name=out, alpha=1.0))
  elif activation == "tanh":
    nodes.append(helper.make_node("Tanh", [x], [out], name=out))
  elif activation == "swish":
    nodes.append(helper.make_node("Sigmoid", [x], [f"{name}_sigmoid"], name=f"{name}_sigmoid"))
    nodes.append(helper.make_node("Mul", [x, f"{name}_sigmoid"], [out], name=out))
  else:
    raise ValueError(f"ONNX export: unsupported activation {activation!r}")
  return out


def _mlp(nodes: list, weights: Mapping[str, np.ndarray], net: str, x: str, activation: str) -> str:
  layers = forward.layer_names(weights, net)
  for i, (kernel, bias) in enumerate(layers):
    out = f"{net}_{i}"
    nodes.append(helper.make_node("Gemm", [x, kernel, bias], [out], name=out))
    x = _activation(nodes, out, activation, out) if i < len(layers) - 1 else out
  return x


def build_onnx_model(
    weights: Mapping[str, np.ndarray], selection: str, activation: str = "relu", doc: str = ""
) -> onnx.ModelProto:
  """The policy graph of the module docstring over ``weights`` (policy.npz arrays), checked by onnx.

  Raises:
    ValueError: an unknown selection or activation, or missing arrays.
  """
  policy = forward.NumpyPolicy(weights, selection, activation)  # validates the arrays
  n, p = policy.input_size, policy.proprio_size
  num_actions = int(weights[forward.layer_names(weights, "decoder")[-1][1]].shape[0])
  codebook = np.asarray(weights["codebook"], np.float32)
  constants = {k: np.asarray(v, np.float32) for k, v in weights.items()}
  constants["proprio_start"] = np.array([0], np.int64)
  constants["proprio_stop"] = np.array([p], np.int64)
  constants["feature_axis"] = np.array([1], np.int64)
  nodes = [
      helper.make_node("Sub", [spec_lib.ONNX_INPUT, "obs_mean"], ["obs_centred"], name="obs_centred"),
      helper.make_node("Div", ["obs_centred", "obs_std"], ["obs_normalized"], name="obs_normalized"),
  ]
  head = _mlp(nodes, weights, "encoder", "obs_normalized", activation)
  if selection == "nearest_code":
    constants.update(codebook_t=codebook.T.copy(), codebook_sq=np.sum(codebook * codebook, axis=-1),
                     two=np.asarray(2.0, np.float32))
    nodes += [
        helper.make_node("ReduceSumSquare", [head], ["z_sq"], name="z_sq", axes=[1], keepdims=1),
        helper.make_node("MatMul", [head, "codebook_t"], ["z_dot_c"], name="z_dot_c"),
        helper.make_node("Mul", ["z_dot_c", "two"], ["two_z_dot_c"], name="two_z_dot_c"),
        helper.make_node("Sub", ["z_sq", "two_z_dot_c"], ["dist_partial"], name="dist_partial"),
        helper.make_node("Add", ["dist_partial", "codebook_sq"], ["distances"], name="distances"),
        helper.make_node("ArgMin", ["distances"], ["code"], name="code", axis=1, keepdims=0),
    ]
  else:
    nodes.append(helper.make_node("ArgMax", [head], ["code"], name="code", axis=1, keepdims=0))
  nodes += [
      helper.make_node("Gather", ["codebook", "code"], ["code_vector"], name="code_vector", axis=0),
      helper.make_node("Slice", [spec_lib.ONNX_INPUT, "proprio_start", "proprio_stop", "feature_axis"],
                       ["proprio"], name="proprio"),
      helper.make_node("Sub", ["proprio", "decoder_mean"], ["proprio_centred"], name="proprio_centred"),
      helper.make_node("Div", ["proprio_centred", "decoder_std"], ["proprio_normalized"],
                       name="proprio_normalized"),
      helper.make_node("Concat", ["proprio_normalized", "code_vector"], ["decoder_input"],
                       name="decoder_input", axis=1),
  ]
  out = _mlp(nodes, weights, "decoder", "decoder_input", activation)
  nodes.append(helper.make_node("Identity", [out], ["action"], name="action"))
  graph = helper.make_graph(
      nodes, "vqloco_policy",
      inputs=[helper.make_tensor_value_info(spec_lib.ONNX_INPUT, TensorProto.FLOAT, ["batch", n])],
      outputs=[helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", num_actions]),
               helper.make_tensor_value_info("code", TensorProto.INT64, ["batch"])],
      initializer=[numpy_helper.from_array(v, name=k) for k, v in sorted(constants.items())],
  )
  model = helper.make_model(graph, producer_name="vqloco", doc_string=doc,
                            opset_imports=[helper.make_opsetid("", spec_lib.ONNX_OPSET)])
  model.ir_version = 8  # opset 17's IR version: readable by ONNX Runtime >= 1.13
  onnx.checker.check_model(model, full_check=True)
  return model
