"""Discriminator losses of the stage-2 adversarial reward (AMP, Peng et al. 2021), all pure.

"Real" pairs (sᵖ, a) come from stage-1 rollouts of the trained tracker on the motion library, "fake" pairs
from stage-2 rollouts. x = [sᵖ, a] after the optional input normaliser; d(x) is the discriminator logit
(vqloco.networks.discriminator). Two objectives, each written as its source writes it:

=============== =========================================================================== ============
objective       loss                                                                        w_gp default
=============== =========================================================================== ============
sigmoid_ce      ½ (E_real[softplus(−d)] + E_fake[softplus(d)]) + w_gp · E_real‖∇ₓd‖²        5
                (binary cross-entropy, demo = 1, agent = 0: MimicKit ``amp_agent._compute_disc_loss``)
least_squares   E_real[(d − 1)²] + E_fake[(d + 1)²] + (w_gp / 2) · E_real‖∇ₓd‖²             10
                (the AMP paper's Eq. 6: targets ±1)
=============== =========================================================================== ============

plus, for both, the optional logit regulariser ``logit_reg · ‖W_output‖²`` (the squared output kernel,
MimicKit's ``disc_logit_reg``). Why a gradient penalty on real samples: it keeps the discriminator flat
on the data manifold, so the reward it gives the policy stays smooth instead of a cliff at the data (Mescheder
et al. 2018, "Which training methods for GANs do actually converge?"). Why logit regularisation: it bounds
how confident a sigmoid discriminator gets, which keeps −log(1 − D) from saturating at the clamp.
The matching rewards are in vqloco.rewards.adversarial.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from vqloco.networks import discriminator as disc_lib
from vqloco.rewards import adversarial as adversarial_lib
from vqloco.rewards.adversarial import DiscriminatorObjective

DEFAULT_GRAD_PENALTY = {DiscriminatorObjective.SIGMOID_CE: 5.0, DiscriminatorObjective.LEAST_SQUARES: 10.0}


@dataclasses.dataclass(frozen=True)
class AMPLossConfig:
  """Coefficients of the discriminator objective (module docstring).

  Attributes:
    objective: a :class:`DiscriminatorObjective` (or its value).
    grad_penalty: w_gp; None picks the objective's default (5 for sigmoid_ce, 10 for least_squares).
    logit_reg: weight of the squared output kernel (0: off).
  """

  objective: DiscriminatorObjective | str = DiscriminatorObjective.SIGMOID_CE
  grad_penalty: float | None = None
  logit_reg: float = 0.0

  def __post_init__(self):
    object.__setattr__(self, "objective", DiscriminatorObjective.parse(self.objective, "AMPLossConfig.objective"))
    if self.grad_penalty is None:
      object.__setattr__(self, "grad_penalty", DEFAULT_GRAD_PENALTY[self.objective])
    if not self.grad_penalty >= 0:
      raise ValueError(f"AMPLossConfig.grad_penalty must be >= 0, got {self.grad_penalty!r}")
    if not self.logit_reg >= 0:
      raise ValueError(f"AMPLossConfig.logit_reg must be >= 0, got {self.logit_reg!r}")

  @property
  def grad_penalty_coef(self) -> float:
    """The factor in front of E_real‖∇ₓd‖² in the loss: w_gp (sigmoid_ce) or w_gp / 2 (least_squares)."""
    half = self.objective is DiscriminatorObjective.LEAST_SQUARES
    return 0.5 * self.grad_penalty if half else self.grad_penalty


class DiscriminatorBatch(NamedTuple):
  """Real (demonstration) and fake (policy) pairs; the two counts may differ.

  Attributes:
    real_proprio: [N, P] sᵖ of the demonstrations.
    real_action: [N, A] their actions.
    fake_proprio: [M, P] sᵖ of the stage-2 policy's rollouts.
    fake_action: [M, A] its actions.
  """

  real_proprio: jnp.ndarray
  real_action: jnp.ndarray
  fake_proprio: jnp.ndarray
  fake_action: jnp.ndarray


def compute_classification_loss(
    objective: DiscriminatorObjective | str, real_logits: jnp.ndarray, fake_logits: jnp.ndarray
) -> jnp.ndarray:
  """The objective's classification term [] of real logits [N] and fake logits [M] (module docstring)."""
  if DiscriminatorObjective(objective) is DiscriminatorObjective.LEAST_SQUARES:
    return jnp.mean(jnp.square(real_logits - 1.0)) + jnp.mean(jnp.square(fake_logits + 1.0))
  # softplus(-d) = -log σ(d) is the BCE of label 1, softplus(d) = -log(1 - σ(d)) that of label 0.
  return 0.5 * (jnp.mean(jax.nn.softplus(-real_logits)) + jnp.mean(jax.nn.softplus(fake_logits)))


def compute_gradient_penalty(
    apply_inputs: Callable[[Any, jnp.ndarray], jnp.ndarray], params: Any, x: jnp.ndarray
) -> jnp.ndarray:
  """E_x ‖∇ₓ d(x)‖² [] over inputs x [N, D] (per-sample input gradients; differentiable in ``params``).

  Args:
    apply_inputs: (params, x [..., D]) -> logits [...] (vqloco.networks.DiscriminatorNetworks.apply_inputs).
    params: discriminator params.
    x: [N, D] (normalised) discriminator inputs.
  """
  grads = jax.vmap(jax.grad(lambda xi: apply_inputs(params, xi)))(x)
  return jnp.mean(jnp.sum(jnp.square(grads), axis=-1))


def compute_logit_loss(params: Any) -> jnp.ndarray:
  """‖W_output‖² [], the squared kernel of the discriminator's ``output`` layer."""
  return jnp.sum(jnp.square(params["output"]["kernel"]))


def compute_discriminator_loss(
    params: Any,
    normalizer: Any,
    batch: DiscriminatorBatch,
    *,
    nets: disc_lib.DiscriminatorNetworks,
    config: AMPLossConfig,
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
  """The discriminator objective; all terms are added up here.

  Args:
    params: discriminator params (differentiate the loss with respect to these).
    normalizer: brax running statistics over x [P + A], or None.
    batch: real and fake pairs.
    nets: the discriminator networks.
    config: objective and coefficients.

  Returns:
    (loss [], metrics): scalars namespaced ``amp/`` — loss, classification, grad_penalty (E_real‖∇ₓd‖²,
    unweighted), logit_loss, real/fake mean logits and accuracies (real d > 0, fake d < 0).
  """
  x_real = nets.make_inputs(normalizer, batch.real_proprio, batch.real_action)
  x_fake = nets.make_inputs(normalizer, batch.fake_proprio, batch.fake_action)
  real_logits = nets.apply_inputs(params, x_real)
  fake_logits = nets.apply_inputs(params, x_fake)
  classification = compute_classification_loss(config.objective, real_logits, fake_logits)
  penalty = compute_gradient_penalty(nets.apply_inputs, params, x_real)
  logit_loss = compute_logit_loss(params)
  loss = classification + config.grad_penalty_coef * penalty + config.logit_reg * logit_loss
  metrics = {
      "amp/loss": loss,
      "amp/classification": classification,
      "amp/grad_penalty": penalty,
      "amp/logit_loss": logit_loss,
      "amp/real_logit": jnp.mean(real_logits),
      "amp/fake_logit": jnp.mean(fake_logits),
      "amp/real_accuracy": jnp.mean((real_logits > 0).astype(jnp.float32)),
      "amp/fake_accuracy": jnp.mean((fake_logits < 0).astype(jnp.float32)),
  }
  return loss, metrics


def compute_style_reward(
    params: Any,
    normalizer: Any,
    proprio: jnp.ndarray,
    action: jnp.ndarray,
    *,
    nets: disc_lib.DiscriminatorNetworks,
    config: adversarial_lib.AdversarialRewardConfig,
) -> jnp.ndarray:
  """The unscaled adversarial reward r_g [...] of pairs (sᵖ [..., P], a [..., A]), without gradient."""
  logits = nets.apply(jax.lax.stop_gradient(params), normalizer, proprio, action)
  return adversarial_lib.compute_adversarial_reward(logits, config)
