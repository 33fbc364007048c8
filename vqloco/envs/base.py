"""MJX stepping of a quadruped (any registered robot, vqloco.robots) under PD control: the physics core every
env builds on.

One *control step* holds PD targets (q*, q̇*) for ``n_substeps`` physics steps; the torque is recomputed
from the current q, q̇ at every substep and clipped to the per-env torque limit (vqloco.robot).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs import base as brax_env
from flax import struct

from vqloco import robot as robot_lib
from vqloco import robots
from vqloco._runtime import import_mjx

mjx = import_mjx()


@struct.dataclass
class PDParams:
  """Per-env PD parameters (randomizable). Each field is [J] (or broadcastable to it)."""

  kp: jnp.ndarray
  kd: jnp.ndarray
  torque_limit: jnp.ndarray

  @classmethod
  def nominal(cls, config: robot_lib.PDConfig, robot: robot_lib.RobotModel) -> "PDParams":
    """The un-randomized gains and per-actuator torque limits (the nominal limit times the spec's scale)."""
    ones = jnp.ones(robot.num_joints)
    return cls(kp=config.kp * ones, kd=config.kd * ones,
               torque_limit=config.torque_limit * jnp.asarray(robot.torque_scale, jnp.float32))


@dataclasses.dataclass(frozen=True)
class Physics:
  """Static description of the simulated robot for jitted code.

  Attributes:
    robot: ids and constants (NumPy).
    mjx_model: the MJX model on device.
    pd: nominal PD configuration (gains, limit, control step).
    n_substeps: physics steps per control step.
  """

  robot: robot_lib.RobotModel
  mjx_model: "mjx.Model"
  pd: robot_lib.PDConfig
  n_substeps: int

  @property
  def control_dt(self) -> float:
    return self.pd.control_dt

  def joint_angles(self, data: "mjx.Data") -> jnp.ndarray:
    """[..., J] joint angles, rad."""
    return data.qpos[..., self.robot.joint_qpos_adr]

  def joint_velocities(self, data: "mjx.Data") -> jnp.ndarray:
    """[..., J] joint velocities, rad/s."""
    return data.qvel[..., self.robot.joint_qvel_adr]


def local_device() -> "jax.Device":
  """This process's first device, where MJX models and data templates go. MJX's own default is
  ``jax.devices()[0]``, which in a multi-process run (vqloco.distributed) belongs to process 0, and the
  other processes cannot place arrays there."""
  return jax.local_devices()[0]


def make_physics(
    pd: robot_lib.PDConfig | None = None, model: mujoco.MjModel | None = None,
    robot: robots.RobotSpec | str = robots.DEFAULT_ROBOT,
) -> Physics:
  """Builds the MJX physics of ``robot`` (a spec or registered name) for ``model`` (default: its flat-ground
  scene) with PD config ``pd`` (default: the robot's gains)."""
  spec = robots.get_spec(robot)
  pd = pd or robot_lib.pd_config_for(spec)
  model = model if model is not None else robot_lib.load_model(spec=spec)
  robot = robot_lib.make_robot(model, spec)
  return Physics(
      robot=robot, mjx_model=mjx.put_model(model, device=local_device()), pd=pd,
      n_substeps=robot.substeps(pd.control_dt),
  )


def physics_for(config, physics: Physics | None = None) -> Physics:
  """``physics`` (default: built for the env config's robot and PD config), checked against an env ``config``
  (vqloco.envs.env_config.RobotEnvConfig).

  Raises:
    ValueError: ``physics`` is of another robot or PD config than ``config``.
  """
  physics = physics or make_physics(config.pd, robot=config.robot)
  if physics.pd != config.pd:
    raise ValueError(f"physics PD config {physics.pd} differs from the env config's {config.pd}")
  if physics.robot.spec.name != config.robot:
    raise ValueError(f"physics of robot {physics.robot.spec.name!r}, the env config is for {config.robot!r}")
  return physics


def make_data(physics: Physics, qpos: jnp.ndarray, qvel: jnp.ndarray | None = None) -> "mjx.Data":
  """MJX data at state (qpos [nq], qvel [nv]) with kinematics computed. vmap it for a batch."""
  data = mjx.make_data(physics.mjx_model, device=local_device())
  qvel = jnp.zeros(physics.mjx_model.nv) if qvel is None else qvel
  # float time avoids a weakly-typed scalar that would make mjx.step compile twice.
  data = data.replace(qpos=qpos, qvel=qvel, time=jnp.zeros((), dtype=jnp.float32))
  return mjx.forward(physics.mjx_model, data)


def step_pd(
    physics: Physics,
    data: "mjx.Data",
    q_target: jnp.ndarray,
    qd_target: jnp.ndarray,
    pd_params: PDParams,
    xfrc_applied: jnp.ndarray | None = None,
) -> "mjx.Data":
  """Advances one control step: ``n_substeps`` mjx.step calls under the held PD targets.

  Args:
    physics: static physics description.
    data: MJX data of one env (vmap for a batch).
    q_target, qd_target: [J] PD targets held over the control step.
    pd_params: per-env gains and torque limit.
    xfrc_applied: optional [nbody, 6] external force/torque (world frame) held over the step.

  Returns:
    The data after one control step.
  """
  robot = physics.robot
  if xfrc_applied is not None:
    data = data.replace(xfrc_applied=xfrc_applied)

  def substep(d, _):
    tau = robot_lib.compute_pd_torque(
        q_target,
        qd_target,
        d.qpos[robot.joint_qpos_adr],
        d.qvel[robot.joint_qvel_adr],
        pd_params.kp,
        pd_params.kd,
        pd_params.torque_limit,
    )
    d = d.replace(ctrl=d.ctrl.at[robot.actuator_ids].set(tau))
    return mjx.step(physics.mjx_model, d), None

  data, _ = jax.lax.scan(substep, data, None, length=physics.n_substeps)
  return data


def step_action(
    physics: Physics,
    data: "mjx.Data",
    action: jnp.ndarray,
    action_space: robot_lib.ActionSpace | str,
    pd_params: PDParams,
    xfrc_applied: jnp.ndarray | None = None,
    prior_gain: float = 0.0,
) -> "mjx.Data":
  """One control step from a policy action in ``action_space`` (see vqloco.robot; ``prior_gain`` is the
  home-pose prior κ)."""
  q = data.qpos[physics.robot.joint_qpos_adr]
  qd = data.qvel[physics.robot.joint_qvel_adr]
  home_q = jnp.asarray(physics.robot.home_joint_angles, jnp.float32)
  q_target, qd_target = robot_lib.compute_pd_targets(
      action_space, action, q, qd, physics.control_dt, prior_gain=prior_gain, home_q=home_q
  )
  return step_pd(physics, data, q_target, qd_target, pd_params, xfrc_applied)


def home_qpos(physics: Physics) -> np.ndarray:
  """[nq] qpos of the home keyframe."""
  return physics.robot.home_qpos.copy()


class RobotEnv(brax_env.Env):
  """Brax-API properties every vqloco env shares; subclasses set ``self._physics`` in ``__init__``."""

  _physics: Physics

  @property
  def physics(self) -> Physics:
    return self._physics

  @property
  def dt(self) -> float:
    """Control step, s."""
    return self._physics.control_dt

  @property
  def action_size(self) -> int:
    return self._physics.robot.num_joints

  @property
  def backend(self) -> str:
    return "mjx"
