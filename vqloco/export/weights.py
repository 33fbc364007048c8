"""A trained policy's parameters as the ``policy.npz`` arrays of vqloco.deploy.forward (float32 NumPy).

Stage 1 (:class:`~vqloco.training.policy_io.LoadedPolicy`): the trajectory encoder, codebook and decoder, the
run's observation normaliser over [s^p, s^f]. Stage 2 (:class:`~vqloco.training.gait.LoadedGaitPolicy`): the
context encoder with the stage-2 normaliser over [s^p, s^c], and the frozen stage-1 codebook, decoder and s^p
statistics. Flax layer names (``hidden_0``, ..., ``output``: vqloco.networks.mlp) become ``{net}.{i}``.
"""

from __future__ import annotations

from typing import Any, Mapping

import jax
import numpy as np

from vqloco.deploy import layout


def flax_layers(params: Mapping[str, Any], net: str) -> dict[str, np.ndarray]:
  """``{net}.{i}.kernel`` / ``.bias`` arrays of a vqloco MLP's flax params (``hidden_*`` then ``output``).

  Raises:
    ValueError: layer names other than ``hidden_{i}`` and ``output``.
  """
  names = sorted((k for k in params if k.startswith("hidden_")), key=lambda k: int(k.split("_")[1]))
  unknown = set(params) - set(names) - {"output"}
  if unknown or "output" not in params:
    raise ValueError(f"cannot export the {net}: expected layers hidden_0.. and output, got {sorted(params)}")
  out = {}
  for i, name in enumerate(names + ["output"]):
    out[f"{net}.{i}.kernel"] = np.asarray(params[name]["kernel"], np.float32)
    out[f"{net}.{i}.bias"] = np.asarray(params[name]["bias"], np.float32)
  return out


def _stats(normalizer: Any, fields: tuple[str, ...], sizes: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
  if normalizer is None:
    total = sum(sizes)
    return np.zeros(total, np.float32), np.ones(total, np.float32)
  mean = np.concatenate([np.asarray(getattr(normalizer.mean, f), np.float32) for f in fields])
  std = np.concatenate([np.asarray(getattr(normalizer.std, f), np.float32) for f in fields])
  return mean, std


def check_proprio_size(size: int, where: str) -> None:
  """Raises ValueError when a policy's s^p is not the 126 values vqloco.deploy.layout describes."""
  if size != layout.PROPRIO_SIZE:
    raise ValueError(f"{where}: its networks take s^p of {size} values; the exporter describes the "
                     f"{layout.PROPRIO_SIZE}-value proprioception of vqloco.envs.observations only")


def stage1_arrays(policy: Any) -> dict[str, np.ndarray]:
  """The policy.npz arrays of a loaded stage-1 policy."""
  params = jax.device_get(policy.params)
  p, f, _ = policy.nets.observation_sizes
  mean, std = _stats(jax.device_get(policy.normalizer), ("proprio", "future"), (p, f))
  return {"obs_mean": mean, "obs_std": std, **flax_layers(params["encoder"], "encoder"),
          "codebook": np.asarray(params["codebook"], np.float32), "decoder_mean": mean[:p].copy(),
          "decoder_std": std[:p].copy(), **flax_layers(params["decoder"], "decoder")}


def stage2_arrays(policy: Any) -> dict[str, np.ndarray]:
  """The policy.npz arrays of a loaded stage-2 policy (context encoder over the frozen decoder)."""
  params, frozen = jax.device_get(policy.params), jax.device_get(policy.frozen)
  p, x, _ = policy.nets.observation_sizes
  mean, std = _stats(jax.device_get(policy.normalizer), ("proprio", "context"), (p, x))
  return {"obs_mean": mean, "obs_std": std, **flax_layers(params["encoder"], "encoder"),
          "codebook": np.asarray(frozen.params["codebook"], np.float32),
          "decoder_mean": np.asarray(frozen.proprio_mean, np.float32),
          "decoder_std": np.asarray(frozen.proprio_std, np.float32),
          **flax_layers(frozen.params["decoder"], "decoder")}
