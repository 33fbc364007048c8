"""The quadruped: names and ids looked up in the MJCF, robot constants, and PD control.

Joint order everywhere in vqloco is the data's leg order FR, FL, HR, HL, each leg (hip, thigh, knee):
index ``3 * leg + part``. Angles use our MJCF convention (hip about +x, thigh and knee about +y); Max
URDF/JSON angles convert with :data:`MAX_JOINT_SIGN`.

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

LEG_NAMES: tuple[str, ...] = ("FR", "FL", "HR", "HL")
JOINT_PARTS: tuple[str, ...] = ("hip", "thigh", "knee")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{part}_joint" for leg in LEG_NAMES for part in JOINT_PARTS)
ACTUATOR_NAMES: tuple[str, ...] = tuple(f"{leg}_{part}" for leg in LEG_NAMES for part in JOINT_PARTS)
FOOT_GEOMS: tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEG_NAMES)
THIGH_GEOMS: tuple[str, ...] = tuple(f"{leg}_thigh" for leg in LEG_NAMES)
CALF_GEOMS: tuple[str, ...] = tuple(f"{leg}_calf" for leg in LEG_NAMES)
TRUNK_GEOM = "trunk"
TRUNK_BODY = "trunk"
ROOT_JOINT = "root"
FLOOR_GEOM = "floor"
HOME_KEY = "home"
NUM_JOINTS = 12
FOOT_RADIUS = 0.025  # m, foot sphere radius in the MJCF

# q_ours = MAX_JOINT_SIGN * q_max: max.urdf turns thigh and knee about -y, we turn them about +y.
MAX_JOINT_SIGN = np.array([1.0, -1.0, -1.0] * 4)

NOMINAL_TORQUE_LIMIT = 18.0  # N m, max.urdf effort limit
TORQUE_LIMIT_RANGE = (16.0, 20.0)  # N m, the paper's randomization range


class ActionSpace(str, enum.Enum):
  """How a policy action becomes PD targets (see module docstring)."""

  DELTA_Q = "delta_q"
  DELTA_QDOT = "delta_qdot"
  ABSOLUTE = "absolute"


@dataclasses.dataclass(frozen=True)
class PDConfig:
  """PD gains and limits.

  Attributes:
    kp: proportional gain, N m/rad. The data's source uses 50; with it the 13 kg robot sags 3.7 cm below
      its home height, so we use 100 (1.4 cm sag, measured in tests/test_robot.py).
    kd: derivative gain, N m s/rad (source: 0.5; 1.0 damps the stance better at the same stability).
    torque_limit: nominal per-actuator torque limit, N m (the randomized value overrides it per env).
    control_dt: control step, s (1/30 s: the paper's first target offset is 0.03 s).
  """

  kp: float = 100.0
  kd: float = 1.0
  torque_limit: float = NOMINAL_TORQUE_LIMIT
  control_dt: float = 1.0 / 30.0

  def __post_init__(self):
    for name in ("kp", "kd", "torque_limit", "control_dt"):
      if not getattr(self, name) > 0:
        raise ValueError(f"PDConfig.{name} must be > 0, got {getattr(self, name)!r}")


@dataclasses.dataclass(frozen=True)
class RobotModel:
  """Ids and constants of the robot, looked up by name in a compiled MuJoCo model.

  All index arrays follow :data:`JOINT_NAMES` order. Arrays are NumPy so the struct is hashable-free static
  data that jitted code closes over.
  """

  model: mujoco.MjModel
  joint_qpos_adr: np.ndarray  # [12] int, qpos address of each hinge
  joint_qvel_adr: np.ndarray  # [12] int, dof address of each hinge
  actuator_ids: np.ndarray  # [12] int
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
  joint_range: np.ndarray  # [12, 2] rad
  joint_velocity_limit: np.ndarray  # [12] rad/s (max.urdf: 20 for hip/thigh, 33 for knee)
  home_qpos: np.ndarray  # [nq] from the "home" keyframe
  total_mass: float  # kg

  @property
  def home_joint_angles(self) -> np.ndarray:
    """[12] joint angles of the home keyframe, rad."""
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


def load_model(scene: bool = True, xml_path: str | None = None) -> mujoco.MjModel:
  """Compiles the robot MJCF (default: the flat-ground scene) into a MuJoCo model."""
  path = xml_path or str(paths.scene_xml() if scene else paths.robot_xml())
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


# Velocity limits of max.urdf, rad/s, per joint part.
_VELOCITY_LIMIT = {"hip": 20.0, "thigh": 20.0, "knee": 33.0}


def make_robot(model: mujoco.MjModel | None = None) -> RobotModel:
  """Looks up every id vqloco uses by name. ``model`` defaults to :func:`load_model`."""
  model = model if model is not None else load_model()
  jnt = _ids(model, mujoco.mjtObj.mjOBJ_JOINT, JOINT_NAMES)
  root = _ids(model, mujoco.mjtObj.mjOBJ_JOINT, [ROOT_JOINT])[0]
  trunk = _ids(model, mujoco.mjtObj.mjOBJ_BODY, [TRUNK_BODY])[0]
  feet = _ids(model, mujoco.mjtObj.mjOBJ_GEOM, FOOT_GEOMS)
  key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
  if key < 0:
    raise ValueError(f"MJCF has no '{HOME_KEY}' keyframe")
  floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
  return RobotModel(
      model=model,
      joint_qpos_adr=model.jnt_qposadr[jnt].copy(),
      joint_qvel_adr=model.jnt_dofadr[jnt].copy(),
      actuator_ids=_ids(model, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR_NAMES),
      root_qpos_adr=int(model.jnt_qposadr[root]),
      root_qvel_adr=int(model.jnt_dofadr[root]),
      trunk_body_id=int(trunk),
      foot_geom_ids=feet,
      foot_body_ids=model.geom_bodyid[feet].copy(),
      foot_offsets=model.geom_pos[feet].copy(),
      trunk_geom_id=int(_ids(model, mujoco.mjtObj.mjOBJ_GEOM, [TRUNK_GEOM])[0]),
      thigh_geom_ids=_ids(model, mujoco.mjtObj.mjOBJ_GEOM, THIGH_GEOMS),
      calf_geom_ids=_ids(model, mujoco.mjtObj.mjOBJ_GEOM, CALF_GEOMS),
      floor_geom_id=int(floor) if floor >= 0 else None,
      joint_range=model.jnt_range[jnt].copy(),
      joint_velocity_limit=np.array([_VELOCITY_LIMIT[n.split("_")[1]] for n in JOINT_NAMES]),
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
    action: [..., 12] Δq (rad), Δq̇ (rad/s) or absolute q* (rad).
    q: [..., 12] joint angles at the start of the control step, rad.
    qd: [..., 12] joint velocities at the start of the control step, rad/s.
    control_dt: Δt of the Δq̇ space, s.
    prior_gain: κ of the home-pose prior (module docstring); 0 disables it.
    home_q: [12] the prior's home joint angles, rad (needed when ``prior_gain`` is not 0).

  Returns:
    (q_target [..., 12] rad, qd_target [..., 12] rad/s).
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
  """[..., 12] the action whose PD targets are q* = ``target_q`` (and q̇* = (q* − q)/Δt in Δq̇), rad or rad/s."""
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
    q_target, qd_target, q, qd: [..., 12] rad and rad/s.
    kp, kd: scalars or [..., 12] (per-env randomized gains).
    torque_limit: scalar or [..., 12] N m (per-env, per-actuator randomized limit).

  Returns:
    [..., 12] joint torques, N m.
  """
  tau = kp * (q_target - q) + kd * (qd_target - qd)
  return jnp.clip(tau, -torque_limit, torque_limit)


def max_to_ours(q_max: np.ndarray) -> np.ndarray:
  """Converts [..., 12] Max URDF joint angles (legs FR FL HR HL) to vqloco's MJCF convention."""
  return np.asarray(q_max) * MAX_JOINT_SIGN


def ours_to_max(q: np.ndarray) -> np.ndarray:
  """Inverse of :func:`max_to_ours` (the map is its own inverse)."""
  return np.asarray(q) * MAX_JOINT_SIGN
