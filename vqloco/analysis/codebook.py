"""Codebook statistics of a stage-1 policy as pure NumPy functions: usage, perplexity, PCA, transitions.

The inputs are what :mod:`vqloco.analysis.rollouts` collects: the code index k the policy chose at every
control step ([N] int) and the gait label of the reference frame at that step ([N] int, indices into
``vqloco.motion.clip.GAITS``), plus the codebook itself ([K, D]). Perplexity and dead codes come from
``vqloco.networks.vq.codebook_metrics`` (the numbers the training log writes as ``vq/*``).
"""

from __future__ import annotations

import importlib.util
from typing import NamedTuple

import numpy as np

from vqloco.motion.clip import GAITS
from vqloco.networks import vq

UNUSED = -1  # dominant-gait label of a code no step chose


def _check_indices(values: np.ndarray, size: int, what: str) -> np.ndarray:
  values = np.asarray(values)
  if values.ndim != 1:
    raise ValueError(f"{what} must be a 1-D array of indices, got shape {values.shape}")
  if values.size and not np.issubdtype(values.dtype, np.integer):
    raise ValueError(f"{what} must hold integers, got dtype {values.dtype}")
  if values.size and (values.min() < 0 or values.max() >= size):
    raise ValueError(f"{what} must lie in [0, {size}), got range [{values.min()}, {values.max()}]")
  return values.astype(np.int64)


def usage_histogram(codes: np.ndarray, num_codes: int) -> np.ndarray:
  """[K] int: how many steps chose each code, from ``codes`` [N] int in [0, K).

  Raises:
    ValueError: ``codes`` not 1-D integers in range.
  """
  return np.bincount(_check_indices(codes, num_codes, "codes"), minlength=num_codes)


def usage_by_gait(
    codes: np.ndarray, gaits: np.ndarray, num_codes: int, num_gaits: int = len(GAITS)
) -> np.ndarray:
  """[G, K] int: steps that chose code k while the reference was in gait g.

  Args:
    codes: [N] code indices in [0, K).
    gaits: [N] gait labels in [0, G) (``GAITS`` order).
    num_codes: K.
    num_gaits: G.

  Raises:
    ValueError: mismatched lengths or out-of-range values.
  """
  codes = _check_indices(codes, num_codes, "codes")
  gaits = _check_indices(gaits, num_gaits, "gaits")
  if codes.shape != gaits.shape:
    raise ValueError(f"codes and gaits must have the same length, got {codes.shape} and {gaits.shape}")
  flat = np.bincount(gaits * num_codes + codes, minlength=num_gaits * num_codes)
  return flat.reshape(num_gaits, num_codes)


def summarize_usage(counts: np.ndarray, threshold: float = 1.0) -> dict[str, float]:
  """Codebook health of counts [K]: ``perplexity`` (exp entropy, 1..K), ``dead_codes`` (used <
  ``threshold`` times), ``usage`` (fraction of live codes), ``codes_used`` and ``steps``."""
  counts = np.asarray(counts, np.float64)
  if counts.ndim != 1 or counts.size == 0:
    raise ValueError(f"counts must be a non-empty 1-D array [K], got shape {counts.shape}")
  metrics = {k.removeprefix("vq/"): float(v) for k, v in vq.codebook_metrics(counts, threshold).items()}
  metrics["codes_used"] = int(np.sum(counts >= threshold))
  metrics["steps"] = int(np.sum(counts))
  return metrics


def summarize_by_gait(counts_by_gait: np.ndarray) -> dict[str, dict[str, float]]:
  """:func:`summarize_usage` of every gait row of counts [G, K] that has steps, keyed by gait name."""
  counts_by_gait = np.asarray(counts_by_gait)
  if counts_by_gait.ndim != 2 or counts_by_gait.shape[0] > len(GAITS):
    raise ValueError(f"counts_by_gait must be [G <= {len(GAITS)}, K], got shape {counts_by_gait.shape}")
  return {GAITS[g]: summarize_usage(row) for g, row in enumerate(counts_by_gait) if row.sum() > 0}


def dominant_gait(counts_by_gait: np.ndarray) -> np.ndarray:
  """[K] int: the gait that chose each code most (ties: the first in ``GAITS``), ``UNUSED`` (-1) if none."""
  counts_by_gait = np.asarray(counts_by_gait)
  if counts_by_gait.ndim != 2:
    raise ValueError(f"counts_by_gait must be [G, K], got shape {counts_by_gait.shape}")
  return np.where(counts_by_gait.sum(axis=0) > 0, counts_by_gait.argmax(axis=0), UNUSED)


class Projection(NamedTuple):
  """A 2-D embedding of the codebook.

  Attributes:
    points: [K, 2] coordinates of every code.
    explained_variance: [2] fraction of the total variance along each axis (PCA; NaN for t-SNE).
  """

  points: np.ndarray
  explained_variance: np.ndarray


def pca_2d(codebook: np.ndarray) -> Projection:
  """Principal-component projection of codes [K, D] onto their first two axes (NumPy SVD).

  The codes are centred; each axis' sign makes its largest-magnitude loading positive, so the result is
  deterministic. With D = 1 the second coordinate is 0.

  Raises:
    ValueError: not a [K, D] array with K >= 2.
  """
  x = np.asarray(codebook, np.float64)
  if x.ndim != 2 or x.shape[0] < 2:
    raise ValueError(f"codebook must be [K >= 2, D], got shape {x.shape}")
  x = x - x.mean(axis=0)
  _, s, vt = np.linalg.svd(x, full_matrices=False)
  vt = vt * np.sign(vt[np.arange(vt.shape[0]), np.abs(vt).argmax(axis=1)])[:, None]
  axes = np.zeros((2, x.shape[1]))
  axes[: min(2, vt.shape[0])] = vt[:2]
  var = s**2
  total = var.sum()
  explained = np.zeros(2)
  explained[: min(2, var.size)] = var[:2] / total if total > 0 else 0.0
  return Projection(points=x @ axes.T, explained_variance=explained)


def tsne_available() -> bool:
  """Whether scikit-learn (optional, not a vqloco dependency) is installed."""
  return importlib.util.find_spec("sklearn") is not None


def tsne_2d(codebook: np.ndarray, seed: int = 0, perplexity: float = 30.0) -> Projection | None:
  """t-SNE of codes [K, D] to [K, 2] with scikit-learn, or None when scikit-learn is not installed."""
  if not tsne_available():
    return None
  from sklearn.manifold import TSNE  # noqa: PLC0415  (optional dependency)

  x = np.asarray(codebook, np.float64)
  perp = min(perplexity, max(1.0, (x.shape[0] - 1) / 3.0))  # t-SNE needs perplexity < K
  points = TSNE(n_components=2, perplexity=perp, random_state=seed, init="pca").fit_transform(x)
  return Projection(points=points, explained_variance=np.full(2, np.nan))


def transition_counts(sequence: np.ndarray, num_codes: int) -> np.ndarray:
  """[K, K] int: ``counts[i, j]`` = steps t with code i at t and code j at t + 1 (diagonal: code kept).

  Args:
    sequence: [T] code indices of consecutive control steps.
    num_codes: K.
  """
  seq = _check_indices(sequence, num_codes, "sequence")
  flat = np.bincount(seq[:-1] * num_codes + seq[1:], minlength=num_codes * num_codes)
  return flat.reshape(num_codes, num_codes)


def most_common_transitions(
    counts: np.ndarray, top: int = 10, include_self: bool = False
) -> list[tuple[int, int, int]]:
  """The ``top`` largest entries of a transition matrix [K, K] as (from, to, count), largest first
  (ties: lower from, then lower to); switches only unless ``include_self``. Zero counts are left out."""
  counts = np.asarray(counts)
  if counts.ndim != 2 or counts.shape[0] != counts.shape[1]:
    raise ValueError(f"transition counts must be a square [K, K] matrix, got shape {counts.shape}")
  if not include_self:
    counts = counts * (1 - np.eye(counts.shape[0], dtype=counts.dtype))
  order = np.lexsort((np.arange(counts.size), -counts.reshape(-1)))[:top]
  rows, cols = np.unravel_index(order, counts.shape)
  return [(int(i), int(j), int(counts[i, j])) for i, j in zip(rows, cols) if counts[i, j] > 0]


class Segments(NamedTuple):
  """Runs of a constant code in a sequence: code [S], start [S] (step index), length [S] (steps)."""

  code: np.ndarray
  start: np.ndarray
  length: np.ndarray


def code_segments(sequence: np.ndarray) -> Segments:
  """Splits [T] code indices into runs of the same code (S runs, S - 1 switches)."""
  seq = np.asarray(sequence)
  if seq.ndim != 1:
    raise ValueError(f"sequence must be 1-D [T], got shape {seq.shape}")
  if seq.size == 0:
    empty = np.zeros(0, np.int64)
    return Segments(empty, empty, empty)
  start = np.concatenate([[0], np.flatnonzero(seq[1:] != seq[:-1]) + 1])
  length = np.diff(np.concatenate([start, [seq.size]]))
  return Segments(code=seq[start].astype(np.int64), start=start, length=length)


def switch_rate(sequence: np.ndarray, control_dt: float) -> float:
  """Code switches per second of a [T] sequence stepped every ``control_dt`` s (0 for T < 2)."""
  seq = np.asarray(sequence)
  if seq.size < 2:
    return 0.0
  return float(np.sum(seq[1:] != seq[:-1]) / ((seq.size - 1) * control_dt))
