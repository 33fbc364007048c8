"""Context reward of gait activation (paper Sec. II-C, after Ling et al. 2020), a named table and its scale.

The paper's reward, one pure kernel:

  r_c = exp(cos(θ − θᵈ) − 1) · exp(−|v − vᵈ|) · exp(−|h − hᵈ|)

============ ===============================================================================================
symbol       meaning
============ ===============================================================================================
θ            the robot's facing direction: its body x axis projected on the ground, angle from world +x, rad
             (vqloco.motion.yaw_of_quat)
θᵈ           the target direction, rad (world frame, from +x towards +y)
v            the robot's horizontal speed ‖(v_x, v_y)‖, m/s (world-frame root velocity)
vᵈ           the target horizontal speed, m/s
h, hᵈ        the root height and the target height, m
============ ===============================================================================================

Each factor is 1 at zero error, so r_c ∈ (0, 1]; the direction factor bottoms out at e⁻² ≈ 0.135 when the
robot faces away from the target. The optional exponent coefficients (``coef_*``, default 1 = the paper)
sharpen or soften a factor: exp(c_θ (cos Δθ − 1)), exp(−c_v |Δv|), exp(−c_h |Δh|).

The paper compares *speeds*: a robot that faces the target and moves sideways at the target speed scores
fully. ``velocity_error="vector"`` (not the paper) compares the velocity vector instead, ‖v − vᵈ (cos θᵈ,
sin θᵈ)‖, so sideways or backwards motion is penalised too.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from vqloco.rewards.imitation import compute_exp_reward

CONTEXT_REWARD_NAMES: tuple[str, ...] = ("reward_context",)
CONTEXT_FACTOR_NAMES: tuple[str, ...] = ("direction", "speed", "height")
VELOCITY_ERRORS: tuple[str, ...] = ("speed", "vector")


@dataclasses.dataclass(frozen=True)
class ContextRewardConfig:
  """Scale and coefficients of the context reward (defaults: the paper).

  Attributes:
    scale_context: weight of ``reward_context`` in the env reward.
    coef_direction: c_θ of exp(c_θ (cos Δθ − 1)).
    coef_speed: c_v of exp(−c_v |Δv|), s/m.
    coef_height: c_h of exp(−c_h |Δh|), 1/m.
    velocity_error: "speed" (the paper: |‖v‖ − vᵈ|) or "vector" (‖v − vᵈ‖, see module docstring).
  """

  scale_context: float = 1.0
  coef_direction: float = 1.0
  coef_speed: float = 1.0
  coef_height: float = 1.0
  velocity_error: str = "speed"

  def __post_init__(self):
    if not self.scale_context >= 0:
      raise ValueError(f"ContextRewardConfig.scale_context must be >= 0, got {self.scale_context!r}")
    for name in ("coef_direction", "coef_speed", "coef_height"):
      if not getattr(self, name) > 0:
        raise ValueError(f"ContextRewardConfig.{name} must be > 0, got {getattr(self, name)!r}")
    if self.velocity_error not in VELOCITY_ERRORS:
      raise ValueError(
          f"ContextRewardConfig.velocity_error must be one of {VELOCITY_ERRORS}, got {self.velocity_error!r}"
      )

  @property
  def scales(self) -> dict[str, float]:
    """``{reward name: scale}`` for every name in :data:`CONTEXT_REWARD_NAMES`."""
    return {"reward_context": self.scale_context}


def compute_direction_factor(
    heading: jnp.ndarray, target_direction: jnp.ndarray, coef: float = 1.0
) -> jnp.ndarray:
  """exp(coef · (cos(θ − θᵈ) − 1)) for angles [...] rad -> [...] in [e^(−2 coef), 1]."""
  return jnp.exp(coef * (jnp.cos(heading - target_direction) - 1.0))


def compute_speed_error(
    velocity: jnp.ndarray, target_direction: jnp.ndarray, target_speed: jnp.ndarray, kind: str = "speed"
) -> jnp.ndarray:
  """Horizontal velocity error [...] m/s.

  Args:
    velocity: [..., 2] horizontal root velocity (world x, y), m/s.
    target_direction: [...] θᵈ, rad.
    target_speed: [...] vᵈ, m/s.
    kind: "speed" |‖v‖ − vᵈ| (the paper) or "vector" ‖v − vᵈ (cos θᵈ, sin θᵈ)‖.

  Raises:
    ValueError: unknown ``kind``.
  """
  if kind == "speed":
    return jnp.abs(jnp.linalg.norm(velocity, axis=-1) - target_speed)
  if kind == "vector":
    target = target_speed[..., None] * jnp.stack([jnp.cos(target_direction), jnp.sin(target_direction)], -1)
    return jnp.linalg.norm(velocity - target, axis=-1)
  raise ValueError(f"velocity error kind must be one of {VELOCITY_ERRORS}, got {kind!r}")


def compute_context_factors(
    config: ContextRewardConfig,
    heading: jnp.ndarray,
    velocity: jnp.ndarray,
    height: jnp.ndarray,
    target_direction: jnp.ndarray,
    target_speed: jnp.ndarray,
    target_height: jnp.ndarray,
) -> dict[str, jnp.ndarray]:
  """The three factors ``{"direction", "speed", "height"}`` [...] of the context reward (each in (0, 1]).

  Args:
    config: coefficients and the velocity-error kind.
    heading: [...] θ, the facing direction, rad.
    velocity: [..., 2] horizontal root velocity, world frame, m/s.
    height: [...] root height h, m.
    target_direction, target_speed, target_height: [...] θᵈ (rad), vᵈ (m/s), hᵈ (m).
  """
  speed_error = compute_speed_error(velocity, target_direction, target_speed, config.velocity_error)
  return {
      "direction": compute_direction_factor(heading, target_direction, config.coef_direction),
      "speed": compute_exp_reward(speed_error, config.coef_speed),
      "height": compute_exp_reward(jnp.abs(height - target_height), config.coef_height),
  }


def compute_context_terms(factors: dict[str, jnp.ndarray]) -> dict[str, jnp.ndarray]:
  """The unscaled reward table ``{"reward_context": direction · speed · height}`` [...] from the factors of
  :func:`compute_context_factors`."""
  return {"reward_context": factors["direction"] * factors["speed"] * factors["height"]}


def compute_context_reward(
    heading: jnp.ndarray,
    velocity: jnp.ndarray,
    height: jnp.ndarray,
    target_direction: jnp.ndarray,
    target_speed: jnp.ndarray,
    target_height: jnp.ndarray,
    config: ContextRewardConfig | None = None,
) -> jnp.ndarray:
  """r_c [...] (unscaled) of the module docstring; arguments as in :func:`compute_context_factors`."""
  config = config or ContextRewardConfig()
  factors = compute_context_factors(
      config, heading, velocity, height, target_direction, target_speed, target_height
  )
  return compute_context_terms(factors)["reward_context"]
