"""Adversarial (style) reward of gait activation (paper Sec. II-C), from discriminator logits.

The paper's reward r_g = −log(1 − D(sᵖ, a)) needs D ∈ (0, 1), so it depends on how the discriminator was
trained (vqloco.learning.amp):

=============== ========================================= ==================================================
objective       discriminator output                      reward of a logit d
=============== ========================================= ==================================================
sigmoid_ce      D = σ(d), trained agent = 0, demo = 1     −log(max(1 − σ(d), 1e-4)) = min(softplus(d), 9.21)
(default)                                                 (the clamp bounds the reward of a sure "demo")
least_squares   d regressed to −1 (agent) / +1 (demo)     max(0, 1 − 0.25 (d − 1)²)   (AMP, Peng et al. 2021)
=============== ========================================= ==================================================

1 − σ(d) = σ(−d), so −log(1 − σ(d)) = softplus(d): we evaluate that, which is exact for any logit, instead
of taking the log of a rounded 1 − σ(d). The total stage-2 reward is r = r_c + γ·r_g with γ =
``scale_adversarial`` (the paper's 1); the env returns r_c, the training loop adds the scaled r_g because
the discriminator's parameters live there.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import jax
import jax.numpy as jnp

ADVERSARIAL_REWARD_NAMES: tuple[str, ...] = ("reward_adversarial",)


class DiscriminatorObjective(str, enum.Enum):
  """How the discriminator is trained, which fixes how its logit becomes a reward (module docstring)."""

  SIGMOID_CE = "sigmoid_ce"
  LEAST_SQUARES = "least_squares"

  @classmethod
  def parse(cls, value: "DiscriminatorObjective | str", field: str) -> "DiscriminatorObjective":
    """``value`` as an objective; a ValueError naming ``field`` (e.g. ``AMPLossConfig.objective``) and the
    valid values otherwise."""
    try:
      return cls(value)
    except ValueError:
      raise ValueError(f"{field} must be one of {[o.value for o in cls]}, got {value!r}") from None


@dataclasses.dataclass(frozen=True)
class AdversarialRewardConfig:
  """The adversarial reward's objective, clamp and scale.

  Attributes:
    objective: a :class:`DiscriminatorObjective` (or its value).
    min_one_minus_d: the sigmoid-CE clamp, 1 − D >= this (reward <= −log of it: 9.21 for 1e-4).
    scale_adversarial: γ, the weight of r_g in r = r_c + γ r_g (the paper's 1).
  """

  objective: DiscriminatorObjective | str = DiscriminatorObjective.SIGMOID_CE
  min_one_minus_d: float = 1e-4
  scale_adversarial: float = 1.0

  def __post_init__(self):
    object.__setattr__(
        self, "objective", DiscriminatorObjective.parse(self.objective, "AdversarialRewardConfig.objective")
    )
    if not 0 < self.min_one_minus_d < 1:
      raise ValueError(
          f"AdversarialRewardConfig.min_one_minus_d must be in (0, 1), got {self.min_one_minus_d!r}"
      )
    if not self.scale_adversarial >= 0:
      raise ValueError(
          f"AdversarialRewardConfig.scale_adversarial must be >= 0, got {self.scale_adversarial!r}"
      )

  @property
  def scales(self) -> dict[str, float]:
    """``{reward name: scale}`` for every name in :data:`ADVERSARIAL_REWARD_NAMES`."""
    return {"reward_adversarial": self.scale_adversarial}


def compute_sigmoid_ce_reward(logits: jnp.ndarray, min_one_minus_d: float = 1e-4) -> jnp.ndarray:
  """−log(max(1 − σ(d), min_one_minus_d)) for logits d [...] -> [...] in [0, −log(min_one_minus_d)]."""
  return jnp.minimum(jax.nn.softplus(logits), -math.log(min_one_minus_d))


def compute_least_squares_reward(logits: jnp.ndarray) -> jnp.ndarray:
  """max(0, 1 − 0.25 (d − 1)²) for least-squares discriminator outputs d [...] -> [...] in [0, 1]."""
  return jnp.maximum(0.0, 1.0 - 0.25 * jnp.square(logits - 1.0))


def compute_adversarial_reward(
    logits: jnp.ndarray, config: AdversarialRewardConfig | None = None
) -> jnp.ndarray:
  """The unscaled r_g [...] of discriminator outputs [...] under ``config.objective``."""
  config = config or AdversarialRewardConfig()
  if config.objective is DiscriminatorObjective.LEAST_SQUARES:
    return compute_least_squares_reward(logits)
  return compute_sigmoid_ce_reward(logits, config.min_one_minus_d)


def compute_adversarial_terms(
    logits: jnp.ndarray, config: AdversarialRewardConfig | None = None
) -> dict[str, jnp.ndarray]:
  """The unscaled reward table ``{"reward_adversarial": r_g}`` [...]; scale it with ``config.scales``."""
  return {"reward_adversarial": compute_adversarial_reward(logits, config)}
