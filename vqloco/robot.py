"""The simulated robot: ids looked up in its MJCF by the names of its spec, and PD control.

A :class:`RobotModel` is a robot spec (vqloco.robots: names, leg order, limits, gains) resolved against a
compiled MuJoCo model. Joint order everywhere in vqloco is the data's leg order (front right, front left,
hind right, hind left), each leg's joints from the body outwards: index ``parts * leg + part``. Angles use
the MJCF's convention (abduction about +x, hip and knee about +y for both registered robots).

Action spaces (paper Sec. II-B), all producing PD targets held over one control step of ``control_dt``:

* ``delta_q`` (I):        q* = q + a,           q̇* = 0
* ``delta_qdot`` (II):    q̇* = q̇ + a,          q* = q + q̇*·Δt     (the paper's choice, Δt = control step)
* ``absolute``:           q* = a,               q̇* = 0

Optional *home-pose prior* (beyond the paper, ``prior_gain`` κ, default 0 = the paper's spaces): the policy
action becomes a residual over κ times the action that holds the home pose q₀ — a + κ((q₀ − q)/Δt − q̇) in
Δq̇, a + κ(q₀ − q) in Δq, a + κ q₀ in absolute — so at κ = 1 a zero action is a PD hold of the home pose in
every space instead of a collapse (a zero Δq̇ keeps the current joint velocity: the robot falls in 0.2 s).

The PD torque τ = Kp (q* − q) + Kd (q̇* − q̇) is recomputed from the current q, q̇ at every physics substep
and clipped to the per-env torque limit.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Sequence

import jax.numpy as jnp
import mujoco
import numpy as np

from vqloco import paths
from vqloco import robots


class ActionSpace(str, enum.Enum):
  """How a policy action becomes PD targets (see module docstring)."""

  DELTA_Q = "delta_q"
  DELTA_QDOT = "delta_qdot"
  ABSOLUTE = "absolute"


@dataclasses.dataclass(frozen=True)
class PDConfig:
  """PD gains and limits (defaults: the default robot's, vqloco.robots; :func:`pd_config_for` gives another
  robot's).

  Attributes:
    kp: proportional gain, N m/rad.
    kd: derivative gain, N m s/rad.
    torque_limit: nominal torque limit of the robot's first joint part, N m (other parts scale it by the
      spec's ``torque_scale``; the randomized value overrides it per env).
    control_dt: control step, s (1/30 s: the paper's first target offset is 0.03 s).
  """

  kp: float = robots.MAX.kp
  kd: float = robots.MAX.kd
  torque_limit: float = robots.MAX.torque_limit
  control_dt: float = 1.0 / 30.0

  def __post_init__(self):
    for name in ("kp", "kd", "torque_limit", "control_dt"):
      if not getattr(self, name) > 0:
        raise ValueError(f"PDConfig.{name} must be > 0, got {getattr(self, name)!r}")


def pd_config_for(spec: robots.RobotSpec | str, control_dt: float = 1.0 / 30.0) -> PDConfig:
  """The PD configuration of a robot spec (its gains and nominal torque limit)."""
  spec = robots.get_spec(spec)
  return PDConfig(kp=spec.kp, kd=spec.kd, torque_limit=spec.torque_limit, control_dt=control_dt)


@dataclasses.dataclass(frozen=True)
class RobotModel:
  """Ids and constants of a robot, looked up by the names of its ``spec`` in a compiled MuJoCo model.

  All index arrays follow ``spec.joint_names`` order ([J] joints, [4] legs). Arrays are NumPy so the struct
  is hashable-free static data that jitted code closes over.
  """

  spec: robots.RobotSpec
  model: mujoco.MjModel
  joint_qpos_adr: np.ndarray  # [J] int, qpos address of each hinge
  joint_qvel_adr: np.ndarray  # [J] int, dof address of each hinge
  actuator_ids: np.ndarray  # [J] int
  root_qpos_adr: int  # first of 7 free-joint qpos (x, y, z, qw, qx, qy, qz)
  root_qvel_adr: int  # first of 6 free-joint dofs (world linear vel, body-frame angular vel)
  trunk_body_id: int
  foot_geom_ids: np.ndarray  # [4]
  foot_body_ids: np.ndarray  # [4] calf bodies carrying the feet
  foot_offsets: np.ndarray  # [4, 3] foot centre in its calf frame, m
  trunk_geom_id: int
  thigh_geom_ids: np.ndarray  # [4]
  calf_geom_ids: np.ndarray  # [4]
  floor_geom_id: int | None
  joint_range: np.ndarray  # [J, 2] rad
  joint_velocity_limit: np.ndarray  # [J] rad/s (the spec's per part)
  torque_scale: np.ndarray  # [J] each actuator's torque limit over the nominal one (the spec's per part)
  home_qpos: np.ndarray  # [nq] from the "home" keyframe
  total_mass: float  # kg

  @property
  def num_joints(self) -> int:
    """J, the actuated joints (the action size)."""
    return int(self.joint_qpos_adr.shape[0])

  @property
  def joint_names(self) -> tuple[str, ...]:
    return self.spec.joint_names

  @property
  def home_joint_angles(self) -> np.ndarray:
    """[J] joint angles of the home keyframe, rad."""
    return self.home_qpos[self.joint_qpos_adr]

  @property
  def home_height(self) -> float:
    """Root height of the home keyframe, m."""
    return float(self.home_qpos[self.root_qpos_adr + 2])

  @property
  def physics_dt(self) -> float:
    return float(self.model.opt.timestep)

  def substeps(self, control_dt: float) -> int:
    """Physics substeps per control step; ``control_dt`` must be a whole multiple of the timestep."""
    ratio = control_dt / self.physics_dt
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-6 * max(1.0, ratio):
      raise ValueError(
          f"control_dt={control_dt} is not a whole multiple of the MJCF timestep {self.physics_dt}"
      )
    return n


def load_model(
    scene: bool = True, xml_path: str | None = None, spec: robots.RobotSpec | str = robots.DEFAULT_ROBOT
) -> mujoco.MjModel:
  """Compiles a robot's MJCF (default: the default robot on its flat-ground scene) into a MuJoCo model."""
  spec = robots.get_spec(spec)
  path = xml_path or str(paths.asset(spec.scene if scene else spec.mjcf))
  try:
    return mujoco.MjModel.from_xml_path(path)
  except ValueError as err:
    raise ValueError(f"{path}: cannot load MJCF: {err}") from err


def _ids(model: mujoco.MjModel, kind: mujoco.mjtObj, names: Sequence[str]) -> np.ndarray:
  ids = np.array([mujoco.mj_name2id(model, kind, n) for n in names])
  missing = [n for n, i in zip(names, ids) if i < 0]
  if missing:
    raise ValueError(f"MJCF is missing {kind.name[5:].lower()}(s) {missing}")
  return ids


def make_robot(
    model: mujoco.MjModel | None = None, spec: robots.RobotSpec | str = robots.DEFAULT_ROBOT
) -> RobotModel:
  """Looks up every id vqloco uses by the names of ``spec`` (default: the default robot) in ``model``
  (default: :func:`load_model` of that robot's scene)."""
  spec = robots.get_spec(spec)
  model = model if model is not None else load_model(spec=spec)
  jnt = _ids(model, mujoco.mjtObj.mjOBJ_JOINT, spec.joint_names)
  root = _ids(model, mujoco.mjtObj.mjOBJ_JOINT, [spec.root_joint])[0]
  trunk = _ids(model, mujoco.mjtObj.mjOBJ_BODY, [spec.trunk_body])[0]
  feet = _ids(model, mujoco.mjtObj.mjOBJ_GEOM, spec.leg_names(spec.foot_pattern))
  key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, spec.home_key)
  if key < 0:
    raise ValueError(f"MJCF has no '{spec.home_key}' keyframe")
  floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, spec.floor_geom)
  return RobotModel(
      spec=spec,
      model=model,
      joint_qpos_adr=model.jnt_qposadr[jnt].copy(),
      joint_qvel_adr=model.jnt_dofadr[jnt].copy(),
      actuator_ids=_ids(model, mujoco.mjtObj.mjOBJ_ACTUATOR, spec.actuator_names),
      root_qpos_adr=int(model.jnt_qposadr[root]),
      root_qvel_adr=int(model.jnt_dofadr[root]),
      trunk_body_id=int(trunk),
      foot_geom_ids=feet,
      foot_body_ids=model.geom_bodyid[feet].copy(),
      foot_offsets=model.geom_pos[feet].copy(),
      trunk_geom_id=int(_ids(model, mujoco.mjtObj.mjOBJ_GEOM, [spec.trunk_geom])[0]),
      thigh_geom_ids=_ids(model, mujoco.mjtObj.mjOBJ_GEOM, spec.leg_names(spec.thigh_pattern)),
      calf_geom_ids=_ids(model, mujoco.mjtObj.mjOBJ_GEOM, spec.leg_names(spec.calf_pattern)),
      floor_geom_id=int(floor) if floor >= 0 else None,
      joint_range=model.jnt_range[jnt].copy(),
      joint_velocity_limit=spec.per_joint(spec.velocity_limits),
      torque_scale=spec.per_joint(spec.torque_scale),
      home_qpos=model.key_qpos[key].copy(),
      total_mass=float(model.body_subtreemass[trunk]),
  )


def compute_pd_targets(
    action_space: ActionSpace | str,
    action: jnp.ndarray,
    q: jnp.ndarray,
    qd: jnp.ndarray,
    control_dt: float,
    prior_gain: float = 0.0,
    home_q: jnp.ndarray | None = None,
) -> tuple[jnp.ndarray, jnp.ndarray]:
  """Turns an action into PD targets (q*, q̇*), held over the coming control step.

  Args:
    action_space: one of :class:`ActionSpace`.
    action: [..., J] Δq (rad), Δq̇ (rad/s) or absolute q* (rad).
    q: [..., J] joint angles at the start of the control step, rad.
    qd: [..., J] joint velocities at the start of the control step, rad/s.
    control_dt: Δt of the Δq̇ space, s.
    prior_gain: κ of the home-pose prior (module docstring); 0 disables it.
    home_q: [J] the prior's home joint angles, rad (needed when ``prior_gain`` is not 0).

  Returns:
    (q_target [..., J] rad, qd_target [..., J] rad/s).
  """
  space = ActionSpace(action_space)
  if prior_gain:
    if home_q is None:
      raise ValueError("compute_pd_targets: prior_gain != 0 needs home_q")
    action = action + prior_gain * compute_hold_action(space, q, qd, home_q, control_dt)
  if space is ActionSpace.DELTA_Q:
    return q + action, jnp.zeros_like(qd)
  if space is ActionSpace.DELTA_QDOT:
    qd_target = qd + action
    return q + qd_target * control_dt, qd_target
  return action, jnp.zeros_like(qd)


def compute_hold_action(
    action_space: ActionSpace | str, q: jnp.ndarray, qd: jnp.ndarray, target_q: jnp.ndarray, control_dt: float
) -> jnp.ndarray:
  """[..., J] the action whose PD targets are q* = ``target_q`` (and q̇* = (q* − q)/Δt in Δq̇), rad or rad/s."""
  space = ActionSpace(action_space)
  if space is ActionSpace.DELTA_QDOT:
    return (target_q - q) / control_dt - qd
  if space is ActionSpace.DELTA_Q:
    return target_q - q
  return jnp.broadcast_to(target_q, q.shape)


def compute_pd_torque(
    q_target: jnp.ndarray,
    qd_target: jnp.ndarray,
    q: jnp.ndarray,
    qd: jnp.ndarray,
    kp: float | jnp.ndarray,
    kd: float | jnp.ndarray,
    torque_limit: float | jnp.ndarray,
) -> jnp.ndarray:
  """τ = clip(Kp (q* − q) + Kd (q̇* − q̇), ±limit).

  Args:
    q_target, qd_target, q, qd: [..., J] rad and rad/s.
    kp, kd: scalars or [..., J] (per-env randomized gains).
    torque_limit: scalar or [..., J] N m (per-env, per-actuator randomized limit).

  Returns:
    [..., J] joint torques, N m.
  """
  tau = kp * (q_target - q) + kd * (qd_target - qd)
  return jnp.clip(tau, -torque_limit, torque_limit)
