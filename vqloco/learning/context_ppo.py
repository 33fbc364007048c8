"""PPO on the stage-2 code choice (paper Sec. II-C): the categorical policy's loss and its kickstarting term.

The context encoder's logits over the K frozen codes define the policy; the ratio, entropy and KL are those of
the categorical choice (vqloco.networks.context). The optional kickstarting term (beyond the paper) is the
cross-entropy of the encoder's logits on demo (s^p, s^c) against the code the stage-1 encoder chose there.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from vqloco.learning import ppo as ppo_lib
from vqloco.networks import context as context_lib


class GaitBatch(NamedTuple):
  """Flat PPO samples [N]: obs, code index, behaviour log-prob and logits [N, K], value, advantage, target."""

  obs: context_lib.GaitObservation
  code_index: jnp.ndarray
  log_prob: jnp.ndarray
  logits: jnp.ndarray
  value: jnp.ndarray
  advantage: jnp.ndarray
  target: jnp.ndarray


class KickstartBatch(NamedTuple):
  """Demo samples [M] for the kickstarting term: s^p, s^c, the stage-1 code, and the term's weight []."""

  proprio: jnp.ndarray
  context: jnp.ndarray
  code: jnp.ndarray
  weight: jnp.ndarray


def compute_kickstart_loss(
    params: dict, normalizer: Any, batch: KickstartBatch, *, nets: context_lib.ContextPolicyNetworks
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
  """(weight * mean cross-entropy of the context encoder's logits against the stage-1 codes, metrics)."""
  critic = jnp.zeros(batch.proprio.shape[:-1] + (nets.observation_sizes[2],), batch.proprio.dtype)
  logits = nets.logits(params, normalizer, context_lib.GaitObservation(batch.proprio, batch.context, critic))
  cross_entropy = -jnp.mean(context_lib.categorical_log_prob(logits, batch.code))
  accuracy = jnp.mean((jnp.argmax(logits, axis=-1) == batch.code).astype(jnp.float32))
  return batch.weight * cross_entropy, {"train/teacher_loss": cross_entropy, "train/teacher_weight": batch.weight,
                                        "train/teacher_accuracy": accuracy}


def compute_gait_ppo_loss(
    params: dict, normalizer: Any, batch: GaitBatch, *, nets: context_lib.ContextPolicyNetworks,
    coefs: ppo_lib.LossConfig, axis_name: str | None = None, kickstart: KickstartBatch | None = None,
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
  """PPO on the code choice: surrogate + value_coef * value loss - entropy_coef * categorical entropy
  (+ the kickstarting term of ``kickstart``, :func:`compute_kickstart_loss`)."""
  logits = nets.logits(params, normalizer, batch.obs)
  log_prob = context_lib.categorical_log_prob(logits, batch.code_index)
  advantages = batch.advantage
  if coefs.normalize_advantage:
    advantages = ppo_lib.normalize_advantages(advantages, axis_name)
  policy_loss, policy_metrics = ppo_lib.compute_policy_loss(log_prob, batch.log_prob, advantages, coefs.clip_eps)
  values = nets.value_apply(params, normalizer, batch.obs)
  value_loss, value_metrics = ppo_lib.compute_value_loss(values, batch.target, batch.value, coefs.value_clip_eps)
  entropy = jnp.mean(context_lib.categorical_entropy(logits))
  loss = policy_loss + coefs.value_coef * value_loss - coefs.entropy_coef * entropy
  kl = jnp.mean(context_lib.categorical_kl(batch.logits, logits))
  kick_metrics = {}
  if kickstart is not None:
    kick_loss, kick_metrics = compute_kickstart_loss(params, normalizer, kickstart, nets=nets)
    loss = loss + kick_loss
  return loss, {"train/total_loss": loss, "train/entropy": entropy, "train/kl": kl, **policy_metrics,
                **value_metrics, **kick_metrics}
