"""Prioritized clip sampling (paper Sec. II-B): each reset draws a clip with probability ∝ a per-clip score
computed from the imitation performance of finished episodes.

Scores (``SamplerConfig.mode``):

* ``inverse_return`` (the paper's default): score_c = 1 / max(R̄_c, floor), where R̄_c is a running
  average of the *normalised cumulative imitation reward* of clip c's finished episodes:
  R̄ = Σ_t r_t / (r_max · T_possible), with r_max the reward of a perfect match and T_possible the number
  of steps the episode could have lasted without early termination (to the clip's end or the episode
  limit). Early termination therefore lowers R̄ and raises the clip's priority.
* ``one_minus_reward_cubed`` (lifelike's rule): score_c = max((1 − m̄_c)³, floor), m̄_c the running
  average of the mean per-step reward divided by r_max.
* ``uniform`` (the ablation): every clip has score 1.

Start times (``SamplerConfig.start_bins`` = B, beyond the paper): with B = 1 (the paper's) an episode starts at a
uniformly drawn time of its clip. With B > 1 each clip's time span is cut into B equal bins, each bin keeps its
own running R̄ of the episodes that *started* in it, and a reset draws the bin with probability ∝
1 / max(R̄_b, floor) (uniform bins in ``uniform`` mode), then a uniform time inside it; a share
``start_bin_uniform`` of the starts is drawn uniformly over the whole span instead (the bin probabilities
mixed with 1 / B), so the part of a clip the policy already tracks keeps being replayed. A clip whose episodes
all fall at the same moment (the sprint's peak, a jump's take-off) scores its bins just before that moment
lowest, so the starts gather there instead of replaying the part the policy already tracks
(benchmarks/RESULTS.md, E32: the failure map of L1's checkpoint 15000).

Clips that have not finished an episode yet keep their initial statistic (0, i.e. the highest priority),
so the distribution starts uniform. Scores are multiplied by the library's clip weights.

The env keeps a copy of :class:`SamplerState` in every env state and counts finished episodes per clip in an
:class:`EpisodeTally`; :func:`update_sampler` (called by the training loop between rollouts) merges the
tallies of a batch into the statistics.
"""

from __future__ import annotations

import dataclasses
import enum

import jax
import jax.numpy as jnp
from flax import struct


class SamplingMode(str, enum.Enum):
  """How a clip's score is computed from its performance statistic (see module docstring)."""

  INVERSE_RETURN = "inverse_return"
  ONE_MINUS_REWARD_CUBED = "one_minus_reward_cubed"
  UNIFORM = "uniform"


@dataclasses.dataclass(frozen=True)
class SamplerConfig:
  """Prioritized sampling settings.

  Attributes:
    mode: the score rule (:class:`SamplingMode`).
    floor: ``inverse_return``: lower bound of R̄ (caps the score at 1/floor); ``one_minus_reward_cubed``:
      lower bound of the score (so well-learned clips keep being drawn).
    smoothing: weight of a batch's mean in the running average (1 = keep only the latest batch).
    start_bins: bins of each clip's time span with their own start-time priority (1: uniform start times,
      the paper's; see module docstring).
    start_bin_uniform: with ``start_bins`` > 1, the share of starts drawn uniformly over the whole span, in
      [0, 1] (0: every start by the bins' priority; 1: uniform, as one bin).
  """

  mode: SamplingMode | str = SamplingMode.INVERSE_RETURN
  floor: float = 0.05
  smoothing: float = 0.2
  start_bins: int = 1
  start_bin_uniform: float = 0.0

  def __post_init__(self):
    object.__setattr__(self, "mode", SamplingMode(self.mode))
    if not 0 < self.floor <= 1:
      raise ValueError(f"SamplerConfig.floor must be in (0, 1], got {self.floor!r}")
    if not 0 < self.smoothing <= 1:
      raise ValueError(f"SamplerConfig.smoothing must be in (0, 1], got {self.smoothing!r}")
    if isinstance(self.start_bins, bool) or not isinstance(self.start_bins, int) or not 1 <= self.start_bins <= 64:
      raise ValueError(f"SamplerConfig.start_bins must be an int in [1, 64], got {self.start_bins!r}")
    if isinstance(self.start_bin_uniform, bool) or not 0.0 <= self.start_bin_uniform <= 1.0:
      raise ValueError(f"SamplerConfig.start_bin_uniform must be a number in [0, 1], got {self.start_bin_uniform!r}")


@struct.dataclass
class SamplerState:
  """Per-clip performance statistics.

  Attributes:
    normalized_return: [C] running average of R̄ (normalised cumulative imitation reward), in [0, 1].
    mean_reward: [C] running average of the mean per-step reward / r_max, in [0, 1].
    episodes: [C] finished episodes seen per clip (float for cheap scatter-adds).
    clip_weights: [C] the library's clip weights (> 0 for clips that may be drawn).

  With one start bin the sampler is exactly this (the fields it had before start bins existed, so older
  checkpoints restore into it unchanged); with more it is a :class:`BinnedSamplerState`.
  """

  normalized_return: jnp.ndarray
  mean_reward: jnp.ndarray
  episodes: jnp.ndarray
  clip_weights: jnp.ndarray


@struct.dataclass
class BinnedSamplerState(SamplerState):
  """:class:`SamplerState` plus the start-time bins' statistics (``SamplerConfig.start_bins`` = B > 1).

  Attributes:
    bin_return: [C, B] running average of R̄ of the episodes that started in each bin.
    bin_episodes: [C, B] finished episodes seen per bin.
  """

  bin_return: jnp.ndarray
  bin_episodes: jnp.ndarray


@struct.dataclass
class EpisodeTally:
  """Sums over finished episodes per clip, accumulated between sampler updates. All fields [C]."""

  normalized_return: jnp.ndarray
  mean_reward: jnp.ndarray
  count: jnp.ndarray


@struct.dataclass
class BinnedEpisodeTally(EpisodeTally):
  """:class:`EpisodeTally` plus sums per start-time bin: ``bin_return``, ``bin_count`` [C, B]."""

  bin_return: jnp.ndarray
  bin_count: jnp.ndarray


def has_bins(tree: SamplerState | EpisodeTally) -> bool:
  """Whether a sampler state or tally keeps start-time bins."""
  return isinstance(tree, (BinnedSamplerState, BinnedEpisodeTally))


def make_sampler_state(clip_weights: jnp.ndarray, start_bins: int = 1) -> SamplerState:
  """Initial statistics (nothing seen) for clips with weights [C] and ``start_bins`` start-time bins.

  Raises:
    ValueError: a weight is negative or all are zero.
  """
  w = jnp.asarray(clip_weights, dtype=jnp.float32)
  if w.ndim != 1 or bool(jnp.any(w < 0)) or not bool(jnp.any(w > 0)):
    raise ValueError(f"clip_weights must be a [C] array of non-negative weights, not all 0; got {w}")
  zeros = jnp.zeros_like(w)
  if start_bins == 1:
    return SamplerState(normalized_return=zeros, mean_reward=zeros, episodes=zeros, clip_weights=w)
  bins = jnp.zeros((w.shape[0], start_bins), jnp.float32)
  return BinnedSamplerState(normalized_return=zeros, mean_reward=zeros, episodes=zeros, clip_weights=w,
                            bin_return=bins, bin_episodes=bins)


def make_tally(num_clips: int, start_bins: int = 1) -> EpisodeTally:
  """An empty tally for ``num_clips`` clips and ``start_bins`` start-time bins."""
  zeros = jnp.zeros(num_clips, dtype=jnp.float32)
  if start_bins == 1:
    return EpisodeTally(normalized_return=zeros, mean_reward=zeros, count=zeros)
  bins = jnp.zeros((num_clips, start_bins), jnp.float32)
  return BinnedEpisodeTally(normalized_return=zeros, mean_reward=zeros, count=zeros, bin_return=bins,
                            bin_count=bins)


def compute_clip_scores(config: SamplerConfig, state: SamplerState) -> jnp.ndarray:
  """[C] unnormalised sampling scores (see module docstring), times the clip weights."""
  if config.mode is SamplingMode.UNIFORM:
    score = jnp.ones_like(state.normalized_return)
  elif config.mode is SamplingMode.INVERSE_RETURN:
    score = 1.0 / jnp.maximum(state.normalized_return, config.floor)
  else:
    score = jnp.maximum((1.0 - jnp.clip(state.mean_reward, 0.0, 1.0)) ** 3, config.floor)
  return score * state.clip_weights


def compute_clip_probabilities(config: SamplerConfig, state: SamplerState) -> jnp.ndarray:
  """[C] sampling probabilities (scores normalised to sum 1)."""
  score = compute_clip_scores(config, state)
  return score / jnp.sum(score)


def sample_clip(config: SamplerConfig, state: SamplerState, key: jax.Array) -> jnp.ndarray:
  """Draws one clip index (int32 []) with probability ∝ its score, by ``jax.random.categorical``."""
  logits = jnp.log(compute_clip_scores(config, state))  # log 0 = -inf for zero-weight clips
  return jax.random.categorical(key, logits).astype(jnp.int32)


def start_span(duration: jnp.ndarray, loop: jnp.ndarray, dt: float) -> jnp.ndarray:
  """[...] the span start times are drawn from, s: a looping clip's whole duration, else up to one control
  step before its end."""
  return jnp.where(loop, duration, jnp.maximum(duration - dt, 0.0))


def start_bin(start_time: jnp.ndarray, span: jnp.ndarray, start_bins: int) -> jnp.ndarray:
  """int32 [...] the start-time bin of ``start_time`` s in a clip whose start span is ``span`` s."""
  frac = start_time / jnp.maximum(span, 1e-6)
  return jnp.clip(jnp.floor(frac * start_bins), 0, start_bins - 1).astype(jnp.int32)


def sample_start_time(
    config: SamplerConfig, state: SamplerState, clip_id: jnp.ndarray, span: jnp.ndarray, key: jax.Array
) -> jnp.ndarray:
  """One start time [] s in ``[0, span)`` of clip ``clip_id``: uniform with one bin, else a bin drawn by its
  priority (module docstring; mixed with uniform by ``start_bin_uniform``) and a uniform time inside it."""
  if not has_bins(state):  # the draw of the paper's uniform start (the same random stream as before bins)
    return jax.random.uniform(key) * span
  key_bin, key_time = jax.random.split(key)
  u = jax.random.uniform(key_time)
  bins = state.bin_return.shape[-1]
  stats = state.bin_return[clip_id]
  if config.mode is SamplingMode.UNIFORM:
    logits = jnp.zeros_like(stats)
  else:
    logits = -jnp.log(jnp.maximum(stats, config.floor))
  if config.start_bin_uniform > 0:  # (1 - u) p_b + u / B; u = 0 keeps the unmixed logits' random stream
    u_share = config.start_bin_uniform
    logits = jnp.log((1.0 - u_share) * jax.nn.softmax(logits) + u_share / bins)
  b = jax.random.categorical(key_bin, logits)
  return (b + u) / bins * span


def record_episode(
    tally: EpisodeTally,
    clip_id: jnp.ndarray,
    normalized_return: jnp.ndarray,
    mean_reward: jnp.ndarray,
    finished: jnp.ndarray,
    bin_id: jnp.ndarray | None = None,
) -> EpisodeTally:
  """Adds one env's episode to the tally when ``finished`` (bool []) is set; jittable and vmappable.

  Args:
    tally: the env's tally.
    clip_id: int [] clip of the episode.
    normalized_return: [] R̄ of the episode.
    mean_reward: [] mean per-step reward / r_max of the episode.
    finished: bool [] whether the episode ended at this step.
    bin_id: int [] the start-time bin of the episode (:func:`start_bin`); needed when the tally has bins.

  Raises:
    ValueError: the tally has bins and ``bin_id`` is None.
  """
  w = finished.astype(jnp.float32)
  per_clip = dict(
      normalized_return=tally.normalized_return.at[clip_id].add(w * normalized_return),
      mean_reward=tally.mean_reward.at[clip_id].add(w * mean_reward),
      count=tally.count.at[clip_id].add(w),
  )
  if not has_bins(tally):
    return EpisodeTally(**per_clip)
  if bin_id is None:
    raise ValueError("record_episode: this tally has start-time bins; pass the episode's bin_id")
  return BinnedEpisodeTally(**per_clip, bin_return=tally.bin_return.at[clip_id, bin_id].add(w * normalized_return),
                            bin_count=tally.bin_count.at[clip_id, bin_id].add(w))


def merge_tallies(tally: EpisodeTally) -> EpisodeTally:
  """Sums a batch of tallies [B, C] over the batch axis -> [C]."""
  return jax.tree.map(lambda x: jnp.sum(x, axis=0), tally)


def update_sampler(config: SamplerConfig, state: SamplerState, tally: EpisodeTally) -> SamplerState:
  """Merges a tally [C] (bins [C, B]) of finished episodes into the running averages.

  A clip's (bin's) average moves by ``smoothing`` towards the batch mean; its first batch sets it directly.
  Clips (bins) without finished episodes in ``tally`` keep their statistics.
  """
  def blend(old, total, count, episodes):
    alpha = jnp.where(episodes > 0, config.smoothing, 1.0)
    return jnp.where(count > 0, old + alpha * (total / jnp.maximum(count, 1.0) - old), old)

  per_clip = dict(
      normalized_return=blend(state.normalized_return, tally.normalized_return, tally.count, state.episodes),
      mean_reward=blend(state.mean_reward, tally.mean_reward, tally.count, state.episodes),
      episodes=state.episodes + tally.count,
      clip_weights=state.clip_weights,
  )
  if not has_bins(state):
    return SamplerState(**per_clip)
  return BinnedSamplerState(
      **per_clip, bin_return=blend(state.bin_return, tally.bin_return, tally.bin_count, state.bin_episodes),
      bin_episodes=state.bin_episodes + tally.bin_count)
