"""The exported policy's forward pass in pure NumPy (float32): the same graph as ``policy.onnx``.

``policy.npz`` holds (N = input size, P = proprio size, K codes of size D, A = 12 actions):

============================== ============ ===================================================================
array                          shape        meaning
============================== ============ ===================================================================
``obs_mean``, ``obs_std``      [N]          input normaliser: x = (obs − mean) / std
``encoder.{i}.kernel``/``bias`` [in, out]   encoder layers (activation between them, none after the last);
                                            stage 1: the trajectory encoder → z [D]; stage 2: the context
                                            encoder → logits [K]
``codebook``                   [K, D]       the stage-1 codebook
``decoder_mean``/``decoder_std`` [P]        the decoder's proprio normaliser (stage 1: = obs_mean/std[:P])
``decoder.{i}.kernel``/``bias``             decoder layers: [(obs[:P] − decoder_mean) / decoder_std, c_k] → action
============================== ============ ===================================================================

Code choice: stage 1 ``nearest_code``, k = argmin_j ||z − c_j||² computed as ||z||² − 2 z·c_j + ||c_j||²
(as vqloco.networks.vq); stage 2 ``argmax_logits``, k = argmax logits (the deterministic stage-2 policy).
Ties go to the lowest index in both.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "relu": lambda x: np.maximum(x, 0.0),
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
    "tanh": np.tanh,
    "swish": lambda x: x / (1.0 + np.exp(-x)),
}
SELECTIONS = ("nearest_code", "argmax_logits")


def layer_names(weights: Mapping[str, np.ndarray], net: str) -> list[tuple[str, str]]:
  """[(kernel key, bias key)] of ``net`` ("encoder" / "decoder") in layer order.

  Raises:
    ValueError: no layers, or a kernel without its bias.
  """
  count = 0
  while f"{net}.{count}.kernel" in weights:
    count += 1
  if count == 0:
    raise ValueError(f"policy weights have no '{net}.0.kernel'")
  names = [(f"{net}.{i}.kernel", f"{net}.{i}.bias") for i in range(count)]
  for kernel, bias in names:
    if bias not in weights:
      raise ValueError(f"policy weights have {kernel} but no {bias}")
  return names


def mlp(weights: Mapping[str, np.ndarray], net: str, x: np.ndarray, activation: str) -> np.ndarray:
  """Dense layers of ``net`` with ``activation`` between them: [B, in] -> [B, out]."""
  act = ACTIVATIONS[activation]
  layers = layer_names(weights, net)
  for i, (kernel, bias) in enumerate(layers):
    x = x @ weights[kernel] + weights[bias]
    if i < len(layers) - 1:
      x = act(x)
  return x


def squared_distances(z: np.ndarray, codebook: np.ndarray) -> np.ndarray:
  """||z − c_j||² [B, K] of z [B, D] to every code [K, D]."""
  return (np.sum(z * z, axis=-1, keepdims=True) - 2.0 * (z @ codebook.T)
          + np.sum(codebook * codebook, axis=-1))


@dataclasses.dataclass(frozen=True, eq=False)
class NumpyPolicy:
  """``policy(obs [B, N] or [N]) -> (action [B, 12] float32, code [B] int64)`` (module docstring).

  Attributes:
    weights: the ``policy.npz`` arrays, float32.
    selection: ``nearest_code`` (stage 1) or ``argmax_logits`` (stage 2).
    activation: hidden activation (:data:`ACTIVATIONS`).
  """

  weights: Mapping[str, np.ndarray]
  selection: str
  activation: str = "relu"

  def __post_init__(self):
    if self.selection not in SELECTIONS:
      raise ValueError(f"policy selection must be one of {SELECTIONS}, got {self.selection!r}")
    if self.activation not in ACTIVATIONS:
      raise ValueError(f"policy activation must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}")
    for key in ("obs_mean", "obs_std", "codebook", "decoder_mean", "decoder_std"):
      if key not in self.weights:
        raise ValueError(f"policy weights miss the array {key!r}")
    layer_names(self.weights, "encoder")
    layer_names(self.weights, "decoder")

  @property
  def input_size(self) -> int:
    return int(self.weights["obs_mean"].shape[0])

  @property
  def proprio_size(self) -> int:
    return int(self.weights["decoder_mean"].shape[0])

  def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = self.weights
    obs = np.asarray(obs, np.float32)
    single = obs.ndim == 1
    obs = np.atleast_2d(obs)
    if obs.shape[-1] != self.input_size:
      raise ValueError(f"policy input must be [B, {self.input_size}], got {obs.shape}")
    x = (obs - w["obs_mean"]) / w["obs_std"]
    head = mlp(w, "encoder", x, self.activation)
    if self.selection == "nearest_code":
      code = np.argmin(squared_distances(head, w["codebook"]), axis=-1)
    else:
      code = np.argmax(head, axis=-1)
    proprio = (obs[:, : self.proprio_size] - w["decoder_mean"]) / w["decoder_std"]
    action = mlp(w, "decoder", np.concatenate([proprio, w["codebook"][code]], axis=-1), self.activation)
    code = code.astype(np.int64)
    return (action[0], code[0]) if single else (action, code)


def load_weights(path: str | Path) -> dict[str, np.ndarray]:
  """The arrays of a ``policy.npz``, float32 (FileNotFoundError when missing)."""
  path = Path(path)
  if not path.is_file():
    raise FileNotFoundError(f"policy weights not found: {path}")
  with np.load(path) as data:
    return {k: np.asarray(data[k], np.float32) for k in data.files}
