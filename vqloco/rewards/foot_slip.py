"""Stance-foot slip reward (beyond the paper): reward stance feet that do not slide over the floor.

The Peng-2020 imitation terms compare joint angles, root-relative feet and the root, so none of them sees a
stance foot sliding over the ground: a policy whose feet slide (mostly as they touch down) can score well on
a grippy floor, then stall on a slippery one: the learned trot reaches 0.712 normalized return at floor
friction 1.45 and 0.341 at 1.0, its touchdown feet sliding a median 0.25 m/s there (benchmarks/RESULTS.md,
"Stage-1 learning", E16 and E19). This term is

  r_slip = scale · exp(−coef · Σ_feet s_f ‖v_f‖²)

where v_f is the horizontal velocity of the foot sphere's *material contact point* (the point at the bottom
of the sphere, followed through one control step: zero for a foot that rolls or pivots on the floor, unlike
the sphere centre's velocity) and s_f = 1 for a foot whose centre is below ``stance_height`` at both ends of
the step. It is a training shaping term: the env adds it to the reward but not to the normalized imitation
return. ``scale = 0`` (the default) is the paper's reward.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

FOOT_SLIP_REWARD_NAMES: tuple[str, ...] = ("reward_foot_slip",)


@dataclasses.dataclass(frozen=True)
class FootSlipRewardConfig:
  """Weight and shape of the stance-foot slip term.

  Attributes:
    scale: term weight (0 = off, the paper's reward; the imitation terms sum to 1).
    coef: exponent coefficient of Σ_stance ‖v‖², s²/m² (40: two feet sliding 7 cm/s score 0.68).
    stance_height: a foot whose sphere centre is below this height at both ends of a step is in stance, m.
  """

  scale: float = 0.0
  coef: float = 40.0
  stance_height: float = 0.035

  def __post_init__(self):
    if not self.scale >= 0:
      raise ValueError(f"FootSlipRewardConfig.scale must be >= 0, got {self.scale!r}")
    if not self.coef > 0:
      raise ValueError(f"FootSlipRewardConfig.coef must be > 0, got {self.coef!r}")
    if not self.stance_height > 0:
      raise ValueError(f"FootSlipRewardConfig.stance_height must be > 0 m, got {self.stance_height!r}")

  @property
  def scales(self) -> dict[str, float]:
    """``{reward name: scale}`` for every name in :data:`FOOT_SLIP_REWARD_NAMES`."""
    return {"reward_foot_slip": self.scale}


def compute_contact_slip_velocity(
    center0: jnp.ndarray, rot0: jnp.ndarray, center1: jnp.ndarray, rot1: jnp.ndarray, radius: jnp.ndarray,
    dt: float,
) -> jnp.ndarray:
  """[..., F, 2] horizontal velocity of each foot sphere's bottom material point over one step, m/s.

  Args:
    center0, center1: [..., F, 3] sphere centres at the start and end of the step, world frame, m.
    rot0, rot1: [..., F, 3, 3] the spheres' world rotation matrices (MJX ``geom_xmat``) then.
    radius: [F] or [] sphere radii, m.
    dt: step duration, s.
  """
  down = jnp.zeros_like(center0).at[..., 2].set(-radius)  # [..., F, 3] centre -> bottom point, world frame
  in_body = jnp.einsum("...ji,...j->...i", rot0, down)  # that point in the sphere's frame
  moved = center1 + jnp.einsum("...ij,...j->...i", rot1, in_body)  # the same material point at the end
  return (moved - (center0 + down))[..., :2] / dt


def compute_stance_mask(center0: jnp.ndarray, center1: jnp.ndarray, stance_height: float) -> jnp.ndarray:
  """[..., F] 1.0 for feet whose centre is below ``stance_height`` at both ends of the step."""
  return ((center0[..., 2] < stance_height) & (center1[..., 2] < stance_height)).astype(center0.dtype)


def compute_stance_phases(center: jnp.ndarray, stance_height: float) -> dict[str, jnp.ndarray]:
  """Splits the stance steps of a foot-centre record into touchdown, mid-stance and lift-off (analysis).

  Args:
    center: [T, F, 3] foot sphere centres sampled once per step, world frame, m.
    stance_height: as in :func:`compute_stance_mask`, m.

  Returns:
    ``{"touchdown", "mid", "liftoff"}`` -> [T-1, F] bool over the T-1 steps. A step is stance by
    :func:`compute_stance_mask`; a stance step is *touchdown* when the foot was not below ``stance_height`` one
    sample before the step, *lift-off* when it is not one sample after it (a one-step stance is both), and
    *mid* otherwise.
  """
  stance = compute_stance_mask(center[:-1], center[1:], stance_height) > 0
  high = center[..., 2] >= stance_height  # [T, F]
  high_before = jnp.concatenate([jnp.zeros_like(high[:1]), high[:-2]], axis=0)  # [T-1, F]
  high_after = jnp.concatenate([high[2:], jnp.zeros_like(high[:1])], axis=0)
  touchdown, liftoff = stance & high_before, stance & high_after
  return {"touchdown": touchdown, "mid": stance & ~touchdown & ~liftoff, "liftoff": liftoff}


def compute_foot_slip_terms(
    config: FootSlipRewardConfig, center0: jnp.ndarray, rot0: jnp.ndarray, center1: jnp.ndarray,
    rot1: jnp.ndarray, radius: jnp.ndarray, dt: float,
) -> tuple[dict[str, jnp.ndarray], jnp.ndarray]:
  """The unscaled term ``{"reward_foot_slip": [...]}`` and the mean stance-foot slip speed [...] (m/s, 0 with
  no foot in stance) of one step; arguments as in :func:`compute_contact_slip_velocity`."""
  velocity = compute_contact_slip_velocity(center0, rot0, center1, rot1, radius, dt)
  stance = compute_stance_mask(center0, center1, config.stance_height)
  speed_sq = jnp.sum(jnp.square(velocity), axis=-1)
  error = jnp.sum(stance * speed_sq, axis=-1)
  mean_speed = jnp.sum(stance * jnp.sqrt(speed_sq + 1e-12), axis=-1) / jnp.maximum(jnp.sum(stance, -1), 1.0)
  return {"reward_foot_slip": jnp.exp(-config.coef * error)}, mean_speed
