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
  """

  mode: SamplingMode | str = SamplingMode.INVERSE_RETURN
  floor: float = 0.05
  smoothing: float = 0.2

  def __post_init__(self):
    object.__setattr__(self, "mode", SamplingMode(self.mode))
    if not 0 < self.floor <= 1:
      raise ValueError(f"SamplerConfig.floor must be in (0, 1], got {self.floor!r}")
    if not 0 < self.smoothing <= 1:
      raise ValueError(f"SamplerConfig.smoothing must be in (0, 1], got {self.smoothing!r}")


@struct.dataclass
class SamplerState:
  """Per-clip performance statistics.

  Attributes:
    normalized_return: [C] running average of R̄ (normalised cumulative imitation reward), in [0, 1].
    mean_reward: [C] running average of the mean per-step reward / r_max, in [0, 1].
    episodes: [C] finished episodes seen per clip (float for cheap scatter-adds).
    clip_weights: [C] the library's clip weights (> 0 for clips that may be drawn).
  """

  normalized_return: jnp.ndarray
  mean_reward: jnp.ndarray
  episodes: jnp.ndarray
  clip_weights: jnp.ndarray


@struct.dataclass
class EpisodeTally:
  """Sums over finished episodes per clip, accumulated between sampler updates. All fields [C]."""

  normalized_return: jnp.ndarray
  mean_reward: jnp.ndarray
  count: jnp.ndarray


def make_sampler_state(clip_weights: jnp.ndarray) -> SamplerState:
  """Initial statistics (nothing seen) for clips with weights [C].

  Raises:
    ValueError: a weight is negative or all are zero.
  """
  w = jnp.asarray(clip_weights, dtype=jnp.float32)
  if w.ndim != 1 or bool(jnp.any(w < 0)) or not bool(jnp.any(w > 0)):
    raise ValueError(f"clip_weights must be a [C] array of non-negative weights, not all 0; got {w}")
  zeros = jnp.zeros_like(w)
  return SamplerState(normalized_return=zeros, mean_reward=zeros, episodes=zeros, clip_weights=w)


def make_tally(num_clips: int) -> EpisodeTally:
  """An empty tally for ``num_clips`` clips."""
  zeros = jnp.zeros(num_clips, dtype=jnp.float32)
  return EpisodeTally(normalized_return=zeros, mean_reward=zeros, count=zeros)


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


def record_episode(
    tally: EpisodeTally,
    clip_id: jnp.ndarray,
    normalized_return: jnp.ndarray,
    mean_reward: jnp.ndarray,
    finished: jnp.ndarray,
) -> EpisodeTally:
  """Adds one env's episode to the tally when ``finished`` (bool []) is set; jittable and vmappable.

  Args:
    tally: the env's tally.
    clip_id: int [] clip of the episode.
    normalized_return: [] R̄ of the episode.
    mean_reward: [] mean per-step reward / r_max of the episode.
    finished: bool [] whether the episode ended at this step.
  """
  w = finished.astype(jnp.float32)
  return EpisodeTally(
      normalized_return=tally.normalized_return.at[clip_id].add(w * normalized_return),
      mean_reward=tally.mean_reward.at[clip_id].add(w * mean_reward),
      count=tally.count.at[clip_id].add(w),
  )


def merge_tallies(tally: EpisodeTally) -> EpisodeTally:
  """Sums a batch of tallies [B, C] over the batch axis -> [C]."""
  return jax.tree.map(lambda x: jnp.sum(x, axis=0), tally)


def update_sampler(config: SamplerConfig, state: SamplerState, tally: EpisodeTally) -> SamplerState:
  """Merges a tally [C] of finished episodes into the running averages.

  A clip's average moves by ``smoothing`` towards the batch mean; a clip's first batch sets it directly.
  Clips without finished episodes in ``tally`` keep their statistics.
  """
  seen = tally.count > 0
  count = jnp.maximum(tally.count, 1.0)
  alpha = jnp.where(state.episodes > 0, config.smoothing, 1.0)

  def blend(old, total):
    return jnp.where(seen, old + alpha * (total / count - old), old)

  return SamplerState(
      normalized_return=blend(state.normalized_return, tally.normalized_return),
      mean_reward=blend(state.mean_reward, tally.mean_reward),
      episodes=state.episodes + tally.count,
      clip_weights=state.clip_weights,
  )
