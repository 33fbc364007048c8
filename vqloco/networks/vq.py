"""Vector quantization: codebook, nearest code, straight-through estimator, code<->index and codebook health.

The paper (Sec. II-A) maps the trajectory encoder's output z [D] to its nearest codebook entry
c_k, k = argmin_j ||z - c_j||^2, and feeds c_k to the decoder. Gradients pass the non-differentiable argmin
with the straight-through estimator z + sg[c_k - z] (van den Oord et al. 2017): the forward value is c_k,
the backward pass copies the decoder's gradient onto z.

Two optional tools beyond the paper (off by default, enabled in ``vqloco.training.config.VQConfig``):

* EMA codebook (VQ-VAE-2 style): codes follow an exponential moving average of the encoder outputs
  assigned to them instead of being trained by the codebook loss.
* Dead-code re-initialisation: codes no sample chose in a batch are moved onto random encoder outputs.

Everything here is a pure function of arrays; ``axis_name`` arguments make the statistics global when the
batch is split over devices (inside ``shard_map``/``pmap``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from vqloco import collectives


def init_codebook(
    key: jax.Array, num_codes: int, code_size: int, scale: float | None = None
) -> jnp.ndarray:
  """[K, D] codebook drawn uniformly from [-scale, scale] (default scale 1/K, as VQ-VAE).

  Raises:
    ValueError: for non-positive sizes or scale.
  """
  if num_codes < 1 or code_size < 1:
    raise ValueError(f"codebook needs num_codes >= 1 and code_size >= 1, got {num_codes}, {code_size}")
  scale = 1.0 / num_codes if scale is None else scale
  if not scale > 0:
    raise ValueError(f"codebook init scale must be > 0, got {scale}")
  return jax.random.uniform(key, (num_codes, code_size), minval=-scale, maxval=scale)


def squared_distances(z: jnp.ndarray, codebook: jnp.ndarray) -> jnp.ndarray:
  """||z - c_j||^2 for every code: z [..., D], codebook [K, D] -> [..., K]."""
  # ||z||^2 - 2 z.c + ||c||^2 avoids materialising the [..., K, D] difference.
  z_sq = jnp.sum(z * z, axis=-1, keepdims=True)
  c_sq = jnp.sum(codebook * codebook, axis=-1)
  return z_sq - 2.0 * z @ codebook.T + c_sq


def nearest_code(z: jnp.ndarray, codebook: jnp.ndarray) -> jnp.ndarray:
  """Index of the nearest code (ties: lowest index): z [..., D] -> [...] int32. This is code -> index."""
  return jnp.argmin(squared_distances(z, codebook), axis=-1).astype(jnp.int32)


def lookup_codes(codebook: jnp.ndarray, index: jnp.ndarray) -> jnp.ndarray:
  """Index -> code: codebook [K, D], index [...] int -> [..., D]."""
  return jnp.take(codebook, index, axis=0)


def straight_through(z: jnp.ndarray, code: jnp.ndarray) -> jnp.ndarray:
  """Forward value ``code``, gradient copied onto ``z`` (none reaches ``code``). Both [..., D]."""
  return z + jax.lax.stop_gradient(code - z)


class Quantized(NamedTuple):
  """Result of :func:`quantize` (all [..., D] except ``index`` [...] int32)."""

  z: jnp.ndarray  # encoder output
  code: jnp.ndarray  # nearest code c_k (differentiable w.r.t. the codebook: used by the codebook loss)
  code_st: jnp.ndarray  # straight-through value z + sg[c_k - z] (fed to the decoder)
  index: jnp.ndarray  # k


def quantize(z: jnp.ndarray, codebook: jnp.ndarray) -> Quantized:
  """Maps z [..., D] to its nearest code in codebook [K, D]."""
  index = nearest_code(jax.lax.stop_gradient(z), codebook)
  code = lookup_codes(codebook, index)
  return Quantized(z=z, code=code, code_st=straight_through(z, code), index=index)


def code_counts(
    index: jnp.ndarray,
    num_codes: int,
    weights: jnp.ndarray | None = None,
    axis_name: str | None = None,
) -> jnp.ndarray:
  """[K] (weighted) number of samples that chose each code; index [...] int, weights like index."""
  one_hot = jax.nn.one_hot(index.reshape(-1), num_codes, dtype=jnp.float32)
  if weights is not None:
    one_hot = one_hot * weights.reshape(-1, 1)
  counts = jnp.sum(one_hot, axis=0)
  return jax.lax.psum(counts, axis_name) if axis_name is not None else counts


def perplexity(counts: jnp.ndarray) -> jnp.ndarray:
  """exp(entropy) of the code-usage distribution, counts [K] -> scalar in [1, K] (K = uniform use)."""
  probs = counts / jnp.maximum(jnp.sum(counts), 1e-12)
  entropy = -jnp.sum(jnp.where(probs > 0, probs * jnp.log(jnp.where(probs > 0, probs, 1.0)), 0.0))
  return jnp.exp(entropy)


def dead_code_mask(counts: jnp.ndarray, threshold: float = 1.0) -> jnp.ndarray:
  """[K] bool: codes chosen fewer than ``threshold`` times (default: never chosen)."""
  return counts < threshold


def codebook_metrics(counts: jnp.ndarray, threshold: float = 1.0) -> dict[str, jnp.ndarray]:
  """Codebook health of one batch from its code counts [K].

  Returns:
    ``vq/perplexity`` (1..K), ``vq/dead_codes`` (codes used < threshold times) and ``vq/usage``
    (fraction of codes used at least ``threshold`` times).
  """
  dead = dead_code_mask(counts, threshold)
  return {
      "vq/perplexity": perplexity(counts),
      "vq/dead_codes": jnp.sum(dead).astype(jnp.float32),
      "vq/usage": 1.0 - jnp.mean(dead.astype(jnp.float32)),
  }


@struct.dataclass
class EMAState:
  """Running statistics of the EMA codebook update.

  Attributes:
    cluster_size: [K] EMA of the number of samples assigned to each code.
    embed_sum: [K, D] EMA of the sum of the encoder outputs assigned to each code.
  """

  cluster_size: jnp.ndarray
  embed_sum: jnp.ndarray


def init_ema_state(codebook: jnp.ndarray) -> EMAState:
  """EMA statistics that reproduce ``codebook`` [K, D] (each code counted once at its own position)."""
  return EMAState(cluster_size=jnp.ones(codebook.shape[0]), embed_sum=jnp.asarray(codebook))


def ema_update(
    state: EMAState,
    z: jnp.ndarray,
    index: jnp.ndarray,
    decay: float = 0.99,
    eps: float = 1e-5,
    axis_name: str | None = None,
) -> tuple[jnp.ndarray, EMAState]:
  """One EMA codebook step (VQ-VAE-2, Razavi et al. 2019, App. A.1).

  N_k <- d N_k + (1 - d) n_k,  m_k <- d m_k + (1 - d) sum_{i: k_i = k} z_i,  c_k = m_k / N~_k with the
  Laplace-smoothed count N~_k = (N_k + eps) / (sum N + K eps) * sum N (keeps unused codes finite).

  Args:
    state: EMA statistics.
    z: [N, D] encoder outputs of the batch (gradients are stopped).
    index: [N] int codes the samples chose.
    decay: EMA decay d in [0, 1).
    eps: Laplace smoothing.
    axis_name: device axis to sum the batch statistics over, if any.

  Returns:
    (codebook [K, D], new state).
  """
  num_codes = state.cluster_size.shape[0]
  z = jax.lax.stop_gradient(z).reshape(-1, state.embed_sum.shape[1])
  one_hot = jax.nn.one_hot(index.reshape(-1), num_codes, dtype=z.dtype)
  counts, sums = jnp.sum(one_hot, axis=0), one_hot.T @ z
  if axis_name is not None:
    counts, sums = collectives.psum((counts, sums), axis_name)
  cluster_size = decay * state.cluster_size + (1.0 - decay) * counts
  embed_sum = decay * state.embed_sum + (1.0 - decay) * sums
  total = jnp.sum(cluster_size)
  smoothed = (cluster_size + eps) / (total + num_codes * eps) * total
  codebook = embed_sum / smoothed[:, None]
  return codebook, EMAState(cluster_size=cluster_size, embed_sum=embed_sum)


def reinit_dead_codes(
    key: jax.Array,
    codebook: jnp.ndarray,
    counts: jnp.ndarray,
    candidates: jnp.ndarray,
    threshold: float = 1.0,
    noise_scale: float = 0.01,
) -> tuple[jnp.ndarray, jnp.ndarray]:
  """Moves dead codes onto randomly chosen encoder outputs (plus small noise); live codes are unchanged.

  Args:
    key: PRNG key (use the same key on every device so the codebook stays replicated).
    codebook: [K, D].
    counts: [K] code counts of the batch (:func:`code_counts`).
    candidates: [M, D] encoder outputs to draw the new codes from.
    threshold: codes with count < threshold are dead.
    noise_scale: std of the Gaussian noise added so re-initialised codes are distinct.

  Returns:
    (codebook [K, D], dead mask [K] bool).
  """
  key_pick, key_noise = jax.random.split(key)
  num_codes = codebook.shape[0]
  picks = jax.random.randint(key_pick, (num_codes,), 0, candidates.shape[0])
  fresh = candidates[picks] + noise_scale * jax.random.normal(key_noise, codebook.shape)
  dead = dead_code_mask(counts, threshold)
  new = jnp.where(dead[:, None], jax.lax.stop_gradient(fresh), codebook)
  return new, dead


def reset_ema_codes(state: EMAState, codebook: jnp.ndarray, mask: jnp.ndarray) -> EMAState:
  """Restarts the EMA statistics of the codes in ``mask`` [K] at their (new) values in ``codebook``."""
  return EMAState(
      cluster_size=jnp.where(mask, 1.0, state.cluster_size),
      embed_sum=jnp.where(mask[:, None], codebook, state.embed_sum),
  )
