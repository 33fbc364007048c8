"""Motion-imitation reward kernels (Peng et al. 2020, "Learning Agile Robotic Locomotion Skills by Imitating
Animals"), a named reward table and its scales.

Every kernel is a pure function of arrays (never the env). The imitation reward is

  r = Σ_name scale[name] · exp(−coef[name] · error[name])

with the errors and defaults

==================== ===== ======= =========================================================================
name                 scale coef    error
==================== ===== ======= =========================================================================
reward_pose          0.5   5       Σ_j (q̂_j − q_j)²                                    (rad²)
reward_velocity      0.05  0.1     Σ_j (q̂̇_j − q̇_j)²                                    (rad²/s²)
reward_end_effector  0.2   40      Σ_feet dx² + dy² + 3 dz²                             (m²)
reward_root_pose     0.15  20      ‖p̂ − p‖² + 0.5 θ²   (θ: angle between root orientations, rad)
reward_root_velocity 0.1   2       ‖v̂ − v‖² + 0.1 ‖ω̂ − ω‖²   (world frame, m²/s², rad²/s²)
==================== ===== ======= =========================================================================

End-effector features (motion_imitation's ``imitation_task.py`` convention): dx, dy are the foot's horizontal
offset from the root expressed in that pose's own heading frame (yaw only), dz the foot's height above the
ground (world z); see :func:`compute_foot_features`. The scales sum to 1, so a perfect match scores 1.

The env's reward is a *reward table* (:func:`imitation_reward_table`): ``{name: RewardTerm(kernel, scale,
imitation)}`` holding these five terms and the shaping terms (the stance-foot slip, vqloco.rewards.foot_slip)
that are added to the training reward but not to the normalized imitation return. Each kernel reads one
step's :class:`RewardInputs`.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Mapping, NamedTuple

import jax.numpy as jnp
from flax import struct

from vqloco.motion import kinematics
from vqloco.rewards import foot_slip
from vqloco.motion.sampling import ReferenceState

REWARD_NAMES: tuple[str, ...] = (
    "reward_pose",
    "reward_velocity",
    "reward_end_effector",
    "reward_root_pose",
    "reward_root_velocity",
)


@dataclasses.dataclass(frozen=True)
class ImitationRewardConfig:
  """Scales (weights) and exponent coefficients of the imitation reward; defaults from Peng et al. 2020.

  Attributes:
    scale_pose, scale_velocity, scale_end_effector, scale_root_pose, scale_root_velocity: term weights.
    coef_pose: exponent coefficient of the joint-angle error, 1/rad².
    coef_velocity: exponent coefficient of the joint-velocity error, s²/rad².
    coef_end_effector: exponent coefficient of the foot error, 1/m².
    end_effector_height_weight: weight of the squared foot-height error inside the foot error.
    coef_root_pose: exponent coefficient of the root pose error, 1/m².
    root_angle_weight: weight of θ² (rad²) relative to the root position error (m²).
    coef_root_velocity: exponent coefficient of the root velocity error, s²/m².
    root_angular_velocity_weight: weight of ‖Δω‖² relative to ‖Δv‖².
  """

  scale_pose: float = 0.5
  scale_velocity: float = 0.05
  scale_end_effector: float = 0.2
  scale_root_pose: float = 0.15
  scale_root_velocity: float = 0.1
  coef_pose: float = 5.0
  coef_velocity: float = 0.1
  coef_end_effector: float = 40.0
  end_effector_height_weight: float = 3.0
  coef_root_pose: float = 20.0
  root_angle_weight: float = 0.5
  coef_root_velocity: float = 2.0
  root_angular_velocity_weight: float = 0.1

  def __post_init__(self):
    for field in dataclasses.fields(self):
      value = getattr(self, field.name)
      if field.name.startswith("coef") and not value > 0:
        raise ValueError(f"ImitationRewardConfig.{field.name} must be > 0, got {value!r}")
      if not value >= 0:
        raise ValueError(f"ImitationRewardConfig.{field.name} must be >= 0, got {value!r}")

  @property
  def scales(self) -> dict[str, float]:
    """``{reward name: scale}`` for every name in :data:`REWARD_NAMES` (the table's, :func:`imitation_terms`)."""
    return {name: term.scale for name, term in imitation_terms(self).items()}

  @property
  def max_reward(self) -> float:
    """The reward of a perfect match (the sum of the scales)."""
    return float(sum(self.scales.values()))


@struct.dataclass
class TrackingFeatures:
  """The quantities the imitation reward compares, for the robot or for the reference (one pose).

  Attributes:
    joint_pos: [..., 12] joint angles, rad.
    joint_vel: [..., 12] joint velocities, rad/s.
    root_pos: [..., 3] root position, world frame, m.
    root_quat: [..., 4] root orientation (w, x, y, z).
    root_lin_vel: [..., 3] root linear velocity, world frame, m/s.
    root_ang_vel: [..., 3] root angular velocity, world frame, rad/s.
    foot: [..., 4, 3] foot features of :func:`compute_foot_features` (heading-frame dx, dy; height z), m.
  """

  joint_pos: jnp.ndarray
  joint_vel: jnp.ndarray
  root_pos: jnp.ndarray
  root_quat: jnp.ndarray
  root_lin_vel: jnp.ndarray
  root_ang_vel: jnp.ndarray
  foot: jnp.ndarray


def features_from_reference(ref: ReferenceState) -> TrackingFeatures:
  """The reward features of a reference state (vqloco.motion.sampling)."""
  return TrackingFeatures(
      joint_pos=ref.joint_pos,
      joint_vel=ref.joint_vel,
      root_pos=ref.root_pos,
      root_quat=ref.root_quat,
      root_lin_vel=ref.root_lin_vel,
      root_ang_vel=ref.root_ang_vel,
      foot=compute_foot_features(ref.foot_pos, ref.root_pos, ref.root_quat),
  )


def features_from_state(
    joint_pos: jnp.ndarray,
    joint_vel: jnp.ndarray,
    root_pos: jnp.ndarray,
    root_quat: jnp.ndarray,
    root_lin_vel: jnp.ndarray,
    body_ang_vel: jnp.ndarray,
    foot_pos: jnp.ndarray,
) -> TrackingFeatures:
  """The reward features of a simulated state: [12] joints (rad, rad/s), root [3] m, [4] quaternion,
  [3] world linear velocity m/s, [3] body-frame angular velocity rad/s (MuJoCo's free joint), feet
  [4, 3] world m."""
  return TrackingFeatures(
      joint_pos=joint_pos,
      joint_vel=joint_vel,
      root_pos=root_pos,
      root_quat=root_quat,
      root_lin_vel=root_lin_vel,
      root_ang_vel=kinematics.quat_rotate(root_quat, body_ang_vel),
      foot=compute_foot_features(foot_pos, root_pos, root_quat),
  )


def compute_exp_reward(error: jnp.ndarray, coef: float) -> jnp.ndarray:
  """exp(−coef · error) for a non-negative error [...] (1 at zero error)."""
  return jnp.exp(-coef * error)


def compute_sum_sq(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
  """Σ over the last axis of (a − b)²: [..., n] x [..., n] -> [...]."""
  return jnp.sum(jnp.square(a - b), axis=-1)


def compute_foot_features(
    foot_pos: jnp.ndarray, root_pos: jnp.ndarray, root_quat: jnp.ndarray
) -> jnp.ndarray:
  """End-effector features: heading-frame horizontal offset from the root, and height above the ground.

  Args:
    foot_pos: [..., 4, 3] foot positions, world frame, m.
    root_pos: [..., 3] root position, world frame, m.
    root_quat: [..., 4] root orientation (w, x, y, z).

  Returns:
    [..., 4, 3]: (dx, dy) = R_z(−yaw)·(foot − root)_xy and z = the foot's world height, m
    (vqloco.motion.world_to_heading_frame).
  """
  return kinematics.world_to_heading_frame(foot_pos, root_pos[..., None, :], root_quat[..., None, :])


def compute_end_effector_error(
    foot: jnp.ndarray, foot_ref: jnp.ndarray, height_weight: float
) -> jnp.ndarray:
  """Σ_feet dx² + dy² + height_weight·dz² of foot features [..., 4, 3] -> [...], m²."""
  d2 = jnp.square(foot - foot_ref)
  return jnp.sum(d2[..., 0] + d2[..., 1] + height_weight * d2[..., 2], axis=-1)


def compute_root_pose_error(
    pos: jnp.ndarray, pos_ref: jnp.ndarray, quat: jnp.ndarray, quat_ref: jnp.ndarray, angle_weight: float
) -> jnp.ndarray:
  """‖p̂ − p‖² + angle_weight·θ² for positions [..., 3] (m) and quaternions [..., 4] -> [...]."""
  return compute_sum_sq(pos, pos_ref) + angle_weight * jnp.square(
      kinematics.quat_angle_between(quat, quat_ref)
  )


def compute_root_velocity_error(
    lin_vel: jnp.ndarray,
    lin_vel_ref: jnp.ndarray,
    ang_vel: jnp.ndarray,
    ang_vel_ref: jnp.ndarray,
    angular_weight: float,
) -> jnp.ndarray:
  """‖v̂ − v‖² + angular_weight·‖ω̂ − ω‖² for [..., 3] velocities (same frame) -> [...]."""
  return compute_sum_sq(lin_vel, lin_vel_ref) + angular_weight * compute_sum_sq(ang_vel, ang_vel_ref)


@struct.dataclass
class FootFrames:
  """The foot spheres at one instant: centres [..., F, 3] (world, m) and rotation matrices [..., F, 3, 3]."""

  center: jnp.ndarray
  rot: jnp.ndarray


@struct.dataclass
class RewardInputs:
  """What every reward kernel of one control step may read.

  Attributes:
    sim: the robot's tracking features after the step.
    ref: the reference's tracking features at the same clip time.
    feet_before, feet_after: the foot spheres at the start and the end of the step (None where no term of
      the table reads them).
    foot_radius: [F] the foot spheres' radii, m.
    dt: the step's duration, s.
  """

  sim: TrackingFeatures
  ref: TrackingFeatures
  feet_before: FootFrames | None = None
  feet_after: FootFrames | None = None
  foot_radius: jnp.ndarray | None = None
  dt: float = struct.field(pytree_node=False, default=0.0)


class RewardTerm(NamedTuple):
  """One entry of a reward table: ``kernel(inputs) -> []`` unscaled in [0, 1], its ``scale`` in the
  reward, and whether it counts toward the normalized imitation return (``imitation``; shaping terms do not)."""

  kernel: Callable[[RewardInputs], jnp.ndarray]
  scale: float
  imitation: bool


def imitation_terms(c: ImitationRewardConfig) -> dict[str, RewardTerm]:
  """The five imitation terms of the table (module docstring), :data:`REWARD_NAMES` order."""
  return {
      "reward_pose": RewardTerm(lambda x: compute_exp_reward(
          compute_sum_sq(x.sim.joint_pos, x.ref.joint_pos), c.coef_pose), c.scale_pose, True),
      "reward_velocity": RewardTerm(lambda x: compute_exp_reward(
          compute_sum_sq(x.sim.joint_vel, x.ref.joint_vel), c.coef_velocity), c.scale_velocity, True),
      "reward_end_effector": RewardTerm(lambda x: compute_exp_reward(
          compute_end_effector_error(x.sim.foot, x.ref.foot, c.end_effector_height_weight), c.coef_end_effector),
          c.scale_end_effector, True),
      "reward_root_pose": RewardTerm(lambda x: compute_exp_reward(
          compute_root_pose_error(x.sim.root_pos, x.ref.root_pos, x.sim.root_quat, x.ref.root_quat,
                                  c.root_angle_weight), c.coef_root_pose), c.scale_root_pose, True),
      "reward_root_velocity": RewardTerm(lambda x: compute_exp_reward(
          compute_root_velocity_error(x.sim.root_lin_vel, x.ref.root_lin_vel, x.sim.root_ang_vel,
                                      x.ref.root_ang_vel, c.root_angular_velocity_weight), c.coef_root_velocity),
          c.scale_root_velocity, True),
  }


def foot_slip_terms(config: foot_slip.FootSlipRewardConfig) -> dict[str, RewardTerm]:
  """The stance-foot slip shaping term (vqloco.rewards.foot_slip): not part of the imitation return."""
  def kernel(x: RewardInputs) -> jnp.ndarray:
    terms, _ = foot_slip.compute_foot_slip_terms(config, x.feet_before.center, x.feet_before.rot,
                                                 x.feet_after.center, x.feet_after.rot, x.foot_radius, x.dt)
    return terms["reward_foot_slip"]

  return {"reward_foot_slip": RewardTerm(kernel, config.scale, False)}


def imitation_reward_table(
    reward: ImitationRewardConfig, slip: foot_slip.FootSlipRewardConfig
) -> dict[str, RewardTerm]:
  """The stage-1 env's reward table ``{name: RewardTerm}``: the imitation terms, then the shaping terms. A new
  term is one more entry here (and its config); the env scales, sums and logs whatever the table holds."""
  return {**imitation_terms(reward), **foot_slip_terms(slip)}


def compute_terms(table: Mapping[str, RewardTerm], inputs: RewardInputs) -> dict[str, jnp.ndarray]:
  """The unscaled values ``{name: []}`` of every term of ``table``."""
  return {name: term.kernel(inputs) for name, term in table.items()}


def split_reward(
    table: Mapping[str, RewardTerm], scaled: Mapping[str, jnp.ndarray]
) -> tuple[jnp.ndarray, jnp.ndarray]:
  """(imitation reward, total reward) of scaled terms: the sum of the terms that count toward the imitation
  return, and that plus the others. Each sum runs in sorted name order (the order the env's reward has been
  summed in since its terms went through a ``jax.tree.map``, so recorded runs reproduce bitwise)."""
  imitation = sum(scaled[name] for name in sorted(table) if table[name].imitation)
  return imitation, imitation + sum(scaled[name] for name in sorted(table) if not table[name].imitation)


def compute_imitation_terms(
    config: ImitationRewardConfig, sim: TrackingFeatures, ref: TrackingFeatures
) -> dict[str, jnp.ndarray]:
  """The unscaled imitation terms ``{name: exp(−coef·error)}`` [...] for every name in :data:`REWARD_NAMES`."""
  return compute_terms(imitation_terms(config), RewardInputs(sim=sim, ref=ref))


def scale_rewards(
    terms: Mapping[str, jnp.ndarray], scales: Mapping[str, float]
) -> dict[str, jnp.ndarray]:
  """``{name: scales[name] · terms[name]}``; every term needs a scale.

  Raises:
    ValueError: a term has no scale.
  """
  missing = sorted(set(terms) - set(scales))
  if missing:
    raise ValueError(f"reward terms {missing} have no scale (scales given: {sorted(scales)})")
  return {name: scales[name] * value for name, value in terms.items()}
