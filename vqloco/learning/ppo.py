"""PPO (Schulman et al. 2017) for the stage-1 VQ policy: GAE and the pure loss functions.

Conventions: time-major arrays [T, B] for GAE, flat minibatches [N] for the loss. Episode ends come in two
kinds that GAE keeps apart:

* termination (fall, early termination): the next state is absorbing, its value is 0;
* truncation (time limit, end of the clip): the episode was cut, so the target bootstraps from the value
  of the *true* next observation (the env reports it before auto-resetting), not from the reset state.

Either kind stops the advantage recursion, because the next rollout step belongs to a new episode.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from vqloco import collectives
from vqloco.learning import vq_loss
from vqloco.networks import policy as policy_lib


def compute_gae(
    rewards: jnp.ndarray,
    values: jnp.ndarray,
    next_values: jnp.ndarray,
    termination: jnp.ndarray,
    truncation: jnp.ndarray,
    gamma: float,
    gae_lambda: float,
) -> tuple[jnp.ndarray, jnp.ndarray]:
  """Generalized advantage estimation as a reverse ``lax.scan``.

  delta_t = r_t + gamma (1 - term_t) V(s'_t) - V(s_t)
  A_t     = delta_t + gamma lambda (1 - term_t) (1 - trunc_t) A_{t+1},   A_T = 0 beyond the unroll

  Args:
    rewards: [T, B] reward of each transition.
    values: [T, B] V(s_t).
    next_values: [T, B] V(s'_t) of the true next observation (pre-reset at episode ends; for the last
      step of the unroll this is the bootstrap value).
    termination: [T, B] 1 where s'_t is terminal.
    truncation: [T, B] 1 where the episode was cut after this step (not terminal).
    gamma: discount.
    gae_lambda: GAE lambda.

  Returns:
    (returns [T, B] = A + V, the value targets; advantages [T, B]), both without gradient.
  """
  not_terminal = 1.0 - termination
  continues = not_terminal * (1.0 - truncation)
  deltas = rewards + gamma * not_terminal * next_values - values

  def backward(acc, xs):
    delta, cont = xs
    acc = delta + gamma * gae_lambda * cont * acc
    return acc, acc

  _, advantages = jax.lax.scan(
      backward, jnp.zeros_like(values[0]), (deltas, continues), reverse=True
  )
  returns = advantages + values
  return jax.lax.stop_gradient(returns), jax.lax.stop_gradient(advantages)


def normalize_advantages(advantages: jnp.ndarray, axis_name: str | None = None) -> jnp.ndarray:
  """Zero-mean unit-std advantages [N]; statistics are global over ``axis_name`` devices if given."""
  mean = jnp.mean(advantages)
  mean_sq = jnp.mean(jnp.square(advantages))
  if axis_name is not None:
    mean, mean_sq = collectives.pmean((mean, mean_sq), axis_name)
  std = jnp.sqrt(jnp.maximum(mean_sq - mean * mean, 0.0))
  return (advantages - mean) / (std + 1e-8)


def compute_policy_loss(
    log_prob: jnp.ndarray, old_log_prob: jnp.ndarray, advantages: jnp.ndarray, clip_eps: float
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
  """Clipped surrogate -E[min(rho A, clip(rho, 1-eps, 1+eps) A)], rho = pi/pi_old. All inputs [N]."""
  ratio = jnp.exp(log_prob - old_log_prob)
  surrogate = jnp.minimum(ratio * advantages, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * advantages)
  loss = -jnp.mean(surrogate)
  clip_fraction = jnp.mean((jnp.abs(ratio - 1.0) > clip_eps).astype(jnp.float32))
  return loss, {"train/policy_loss": loss, "train/clip_fraction": clip_fraction}


def compute_value_loss(
    values: jnp.ndarray,
    returns: jnp.ndarray,
    old_values: jnp.ndarray | None = None,
    clip_eps: float | None = None,
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
  """0.5 E[(V - R)^2], optionally with PPO2's value clipping around ``old_values``. All inputs [N]."""
  loss = jnp.square(values - returns)
  if clip_eps is not None and old_values is not None:
    clipped = old_values + jnp.clip(values - old_values, -clip_eps, clip_eps)
    loss = jnp.maximum(loss, jnp.square(clipped - returns))
  loss = 0.5 * jnp.mean(loss)
  return loss, {"train/value_loss": loss}


def gaussian_entropy(std: jnp.ndarray) -> jnp.ndarray:
  """Entropy of a diagonal Gaussian, std [..., A] -> [...] nats: sum(0.5 + 0.5 log(2 pi) + log std)."""
  return jnp.sum(0.5 + 0.5 * jnp.log(2.0 * jnp.pi) + jnp.log(std), axis=-1)


def gaussian_kl(
    old_mean: jnp.ndarray, old_std: jnp.ndarray, mean: jnp.ndarray, std: jnp.ndarray
) -> jnp.ndarray:
  """KL(old || new) of diagonal Gaussians, all [..., A] -> [...]."""
  return jnp.sum(
      jnp.log(std / old_std) + (jnp.square(old_std) + jnp.square(old_mean - mean)) / (2.0 * jnp.square(std))
      - 0.5,
      axis=-1,
  )


@dataclasses.dataclass(frozen=True)
class LossConfig:
  """Coefficients of the combined stage-1 objective (built from vqloco.training.config.TrainConfig).

  Attributes:
    clip_eps: PPO ratio clip.
    value_coef: weight of the value loss.
    entropy_coef: weight of the entropy bonus (subtracted from the loss).
    value_clip_eps: PPO2 value clipping; None disables it.
    normalize_advantage: standardize advantages per minibatch (globally across devices).
    vq_alpha, vq_beta: the paper's VQ term weights.
    vq_codebook_term: False when the EMA update trains the codebook.
  """

  clip_eps: float = 0.2
  value_coef: float = 0.5
  entropy_coef: float = 0.0
  value_clip_eps: float | None = None
  normalize_advantage: bool = True
  vq_alpha: float = 1.0
  vq_beta: float = 0.25
  vq_codebook_term: bool = True


class TeacherTargets(NamedTuple):
  """The kickstarting term's inputs for a batch: a teacher's actions [N, A] and the term's weight [N] per sample
  (the loop's decayed coefficient)."""

  action: jnp.ndarray
  weight: jnp.ndarray


class PPOBatch(NamedTuple):
  """Flat training samples [N] (fields of ``obs`` are [N, ...]).

  Attributes:
    obs: network observation.
    action: [N, A] raw sampled actions.
    log_prob: [N] behaviour log-prob.
    mean, std: [N, A] behaviour distribution.
    value: [N] V(s) at collection time.
    advantage: [N] GAE advantages.
    target: [N] value targets (returns).
    teacher: the kickstarting term's :class:`TeacherTargets`, or None.
  """

  obs: policy_lib.Observation
  action: jnp.ndarray
  log_prob: jnp.ndarray
  mean: jnp.ndarray
  std: jnp.ndarray
  value: jnp.ndarray
  advantage: jnp.ndarray
  target: jnp.ndarray
  teacher: TeacherTargets | None = None


def compute_teacher_loss(
    mean: jnp.ndarray, std: jnp.ndarray, teacher: jnp.ndarray, weight: jnp.ndarray
) -> jnp.ndarray:
  """Kickstarting (Schmitt et al. 2018) with a deterministic teacher: the Gaussian negative log-likelihood
  of the teacher's action under the policy's mean, in units of the (fixed) policy std:
  mean_n w_n · mean_a (μ − a*)² / (2 sg(σ)²). The std normalisation makes the weight independent of the
  env's action scale.

  Args:
    mean, std: [N, A] the policy's Gaussian; teacher: [N, A] the teacher's action; weight: [N].
  """
  sq = jnp.square(mean - jax.lax.stop_gradient(teacher)) / (2.0 * jnp.square(jax.lax.stop_gradient(std)))
  return jnp.mean(weight * jnp.mean(sq, axis=-1))


def compute_ppo_loss(
    params: policy_lib.Params,
    normalizer: Any,
    batch: PPOBatch,
    *,
    nets: policy_lib.VQPolicyNetworks,
    coefs: LossConfig,
    axis_name: str | None = None,
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
  """The stage-1 objective: all terms are added up here.

  loss = surrogate + value_coef * value_loss - entropy_coef * entropy + L_vq [+ kickstarting term]

  Args:
    params: network params.
    normalizer: brax running statistics (as used at collection time) or None.
    batch: a minibatch.
    nets: the stage-1 networks.
    coefs: loss coefficients.
    axis_name: device axis for global advantage statistics, if the batch is split over devices.

  Returns:
    (loss, metrics): scalars namespaced ``train/`` and ``vq/``.
  """
  out = nets.apply(params, normalizer, batch.obs)
  log_prob = nets.distribution.log_prob((out.mean, out.std), batch.action)
  advantages = batch.advantage
  if coefs.normalize_advantage:
    advantages = normalize_advantages(advantages, axis_name)
  policy_loss, policy_metrics = compute_policy_loss(log_prob, batch.log_prob, advantages, coefs.clip_eps)
  values = nets.value_apply(params, normalizer, batch.obs)
  value_loss, value_metrics = compute_value_loss(values, batch.target, batch.value, coefs.value_clip_eps)
  entropy = jnp.mean(gaussian_entropy(out.std))
  vq_term, vq_metrics = vq_loss.compute_vq_loss(
      out.quantized.z, out.quantized.code, coefs.vq_alpha, coefs.vq_beta, coefs.vq_codebook_term
  )
  loss = policy_loss + coefs.value_coef * value_loss - coefs.entropy_coef * entropy + vq_term
  teacher_metrics = {}
  if batch.teacher is not None:
    teacher_loss = compute_teacher_loss(out.mean, out.std, batch.teacher.action, batch.teacher.weight)
    loss = loss + teacher_loss
    teacher_metrics = {
        "train/teacher_loss": teacher_loss, "train/teacher_weight": jnp.mean(batch.teacher.weight)
    }
  kl = jnp.mean(gaussian_kl(batch.mean, batch.std, out.mean, out.std))
  metrics = {
      "train/total_loss": loss,
      "train/entropy": entropy,
      "train/kl": kl,
      "train/action_std": jnp.mean(out.std),
      **policy_metrics,
      **value_metrics,
      **vq_metrics,
      **teacher_metrics,
  }
  return loss, metrics
