"""Per-episode, per-env domain randomization (paper Sec. II-D) and its effect on the MJX model.

Paper (on by default): floor friction U(0.9, 2.0) (``friction_power`` p > 1, beyond the paper, keeps that
range but draws lo + (hi − lo) u^p, u ~ U(0, 1), putting more episodes at the slippery end); per-actuator
torque limit U(16, 20) N m (the Max's; each robot spec has its range, vqloco.robots); a push of magnitude U(0, 10) N, direction uniform on the sphere, on the trunk
for 0.2 s, repeating every ``push_period_s``. Beyond the paper (off by default): action latency of
0..``max_latency_steps`` control steps, trunk mass × U(1 − f, 1 + f), per-actuator Kp and Kd × U(1 − f, 1 + f).
``enabled=False`` turns everything off (nominal values, no push) for evaluation.

Friction acts through MuJoCo's contact rule friction = max(geom1, geom2): the feet have 0.8, below the
range, so the floor's value decides. The randomized model fields are written into the (vmapped) MJX model
inside the env step (:func:`apply_to_model`), the way mujoco_playground batches models over envs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from vqloco import robot as robot_lib
from vqloco import robots
from vqloco._runtime import import_mjx
from vqloco.envs import base
from vqloco.envs.base import PDParams

mjx = import_mjx()


@dataclasses.dataclass(frozen=True)
class RandomizationConfig:
  """Domain randomization ranges (see module docstring).

  Attributes:
    enabled: master switch; False gives nominal parameters and no pushes (evaluation).
    friction_range: floor sliding friction range.
    friction_power: p of friction = lo + (hi − lo) u^p, u ~ U(0, 1); 1 is uniform (the paper), p > 1
      puts more episodes at the slippery end (median lo + (hi − lo) 2^(−p)).
    torque_limit_range: per-actuator torque limit range of the robot's first joint part, N m (the other parts
      scale it by the spec's ``torque_scale``; default: the default robot's).
    push_force_range: push magnitude range, N (0 disables pushes).
    push_duration_s: how long each push lasts, s.
    push_period_s: time from one push start to the next, s.
    max_latency_steps: action latency drawn from {0, ..., max} control steps (0: off; at most 2).
    trunk_mass_fraction: trunk mass (and inertia) scaled by U(1 − f, 1 + f) (0: off).
    pd_gain_fraction: per-actuator Kp and Kd scaled by U(1 − f, 1 + f) (0: off).
  """

  enabled: bool = True
  friction_range: tuple[float, float] = (0.9, 2.0)
  friction_power: float = 1.0
  torque_limit_range: tuple[float, float] = robots.MAX.torque_limit_range
  push_force_range: tuple[float, float] = (0.0, 10.0)
  push_duration_s: float = 0.2
  push_period_s: float = 2.0
  max_latency_steps: int = 0
  trunk_mass_fraction: float = 0.0
  pd_gain_fraction: float = 0.0

  def __post_init__(self):
    for name in ("friction_range", "torque_limit_range", "push_force_range"):
      lo, hi = getattr(self, name)
      if not 0 <= lo <= hi:
        raise ValueError(
            f"RandomizationConfig.{name} must be (lo, hi) with 0 <= lo <= hi, got {(lo, hi)}"
        )
    if not self.friction_power > 0:
      raise ValueError(f"RandomizationConfig.friction_power must be > 0, got {self.friction_power!r}")
    if not 0 < self.push_duration_s <= self.push_period_s:
      raise ValueError(
          f"RandomizationConfig needs 0 < push_duration_s <= push_period_s, got "
          f"{self.push_duration_s} and {self.push_period_s}"
      )
    if self.max_latency_steps not in (0, 1, 2):
      raise ValueError(
          f"RandomizationConfig.max_latency_steps must be 0, 1 or 2, got {self.max_latency_steps!r}"
      )
    for name in ("trunk_mass_fraction", "pd_gain_fraction"):
      if not 0 <= getattr(self, name) < 1:
        raise ValueError(f"RandomizationConfig.{name} must be in [0, 1), got {getattr(self, name)!r}")

  def disabled(self) -> "RandomizationConfig":
    """The same ranges with the master switch off (evaluation)."""
    return dataclasses.replace(self, enabled=False)


@struct.dataclass
class DomainParams:
  """One env's randomized parameters for the current episode.

  Attributes:
    friction: [] floor sliding friction.
    torque_limit: [J] per-actuator torque limit, N m.
    kp: [J] proportional gains, N m/rad.
    kd: [J] derivative gains, N m s/rad.
    trunk_mass_scale: [] trunk mass (and inertia) multiplier.
    latency_steps: [] int32 action latency, control steps.
    push_phase: [] int32 offset of the push schedule, control steps (de-synchronises envs).
    push_force: [3] force of the current push, world frame, N (zero between pushes).
  """

  friction: jnp.ndarray
  torque_limit: jnp.ndarray
  kp: jnp.ndarray
  kd: jnp.ndarray
  trunk_mass_scale: jnp.ndarray
  latency_steps: jnp.ndarray
  push_phase: jnp.ndarray
  push_force: jnp.ndarray

  @property
  def pd_params(self) -> PDParams:
    return PDParams(kp=self.kp, kd=self.kd, torque_limit=self.torque_limit)


def push_schedule(config: RandomizationConfig, control_dt: float) -> tuple[int, int]:
  """(period, duration) of the push schedule in control steps (duration >= 1)."""
  period = max(1, int(round(config.push_period_s / control_dt)))
  duration = min(period, max(1, int(round(config.push_duration_s / control_dt))))
  return period, duration


def nominal_params(pd: robot_lib.PDConfig, friction: float, torque_scale: np.ndarray) -> DomainParams:
  """Un-randomized parameters: the MJCF floor ``friction``, the nominal PD gains and the nominal torque limits
  (``pd.torque_limit`` times the robot's per-actuator ``torque_scale`` [J])."""
  scale = jnp.asarray(torque_scale, jnp.float32)
  ones = jnp.ones(scale.shape)
  return DomainParams(
      friction=jnp.asarray(friction, jnp.float32),
      torque_limit=pd.torque_limit * scale,
      kp=pd.kp * ones,
      kd=pd.kd * ones,
      trunk_mass_scale=jnp.ones(()),
      latency_steps=jnp.zeros((), jnp.int32),
      push_phase=jnp.zeros((), jnp.int32),
      push_force=jnp.zeros(3),
  )


def sample_friction(key: jax.Array, lo: float, hi: float, power: float) -> jnp.ndarray:
  """[] floor friction lo + (hi − lo) u^power, u ~ U(0, 1) (power 1: bitwise jax.random.uniform(lo, hi))."""
  u = jax.random.uniform(key, ())
  if power != 1.0:
    u = u**power
  return jnp.maximum(lo, u * (hi - lo) + lo)


def sample_params(
    config: RandomizationConfig, pd: robot_lib.PDConfig, nominal_friction: float, key: jax.Array,
    torque_scale: np.ndarray,
) -> DomainParams:
  """Draws one env's parameters for a new episode (nominal ones when ``config.enabled`` is False); each
  actuator's torque limit range is ``torque_limit_range`` times its ``torque_scale`` [J]."""
  nominal = nominal_params(pd, nominal_friction, torque_scale)
  if not config.enabled:
    return nominal
  k_fric, k_tau, k_kp, k_kd, k_mass, k_lat, k_phase = jax.random.split(key, 7)
  n = len(torque_scale)

  def scale(k, fraction, shape=()):
    return jax.random.uniform(k, shape, minval=1.0 - fraction, maxval=1.0 + fraction)

  period, _ = push_schedule(config, pd.control_dt)
  fric_lo, fric_hi = config.friction_range
  tau_lo, tau_hi = config.torque_limit_range
  return DomainParams(
      friction=sample_friction(k_fric, fric_lo, fric_hi, config.friction_power),
      torque_limit=jax.random.uniform(k_tau, (n,), minval=tau_lo, maxval=tau_hi)
      * jnp.asarray(torque_scale, jnp.float32),
      kp=nominal.kp * scale(k_kp, config.pd_gain_fraction, (n,)),
      kd=nominal.kd * scale(k_kd, config.pd_gain_fraction, (n,)),
      trunk_mass_scale=scale(k_mass, config.trunk_mass_fraction),
      latency_steps=jax.random.randint(k_lat, (), 0, config.max_latency_steps + 1),
      push_phase=jax.random.randint(k_phase, (), 0, period),
      push_force=jnp.zeros(3),
  )


def sample_push_force(config: RandomizationConfig, key: jax.Array) -> jnp.ndarray:
  """[3] force of magnitude U(push_force_range), direction uniform on the unit sphere, N."""
  k_dir, k_mag = jax.random.split(key)
  direction = jax.random.normal(k_dir, (3,))
  direction = direction / jnp.maximum(jnp.linalg.norm(direction), 1e-9)
  lo, hi = config.push_force_range
  return direction * jax.random.uniform(k_mag, (), minval=lo, maxval=hi)


def update_push(
    config: RandomizationConfig,
    control_dt: float,
    params: DomainParams,
    step: jnp.ndarray,
    key: jax.Array,
) -> DomainParams:
  """The push force for control step ``step`` of the episode.

  A push starts whenever (step + push_phase) is a multiple of the period (with a fresh force) and lasts
  ``duration`` control steps; the force is zero in between and always zero when disabled. Step 0 draws a
  force too, for an episode that begins inside a push window.
  """
  if not config.enabled or config.push_force_range[1] <= 0:
    return params.replace(push_force=jnp.zeros(3))
  period, duration = push_schedule(config, control_dt)
  phase = jnp.mod(step + params.push_phase, period)
  start = (phase == 0) | (step == 0)
  force = jnp.where(start, sample_push_force(config, key), params.push_force)
  return params.replace(push_force=jnp.where(phase < duration, force, 0.0))


def push_xfrc(params: DomainParams, nbody: int, trunk_body_id: int) -> jnp.ndarray:
  """[nbody, 6] ``xfrc_applied`` carrying the push force on the trunk (at its centre of mass)."""
  return jnp.zeros((nbody, 6)).at[trunk_body_id, :3].set(params.push_force)


def delayed_action(
    previous_actions: jnp.ndarray, action: jnp.ndarray, latency_steps: jnp.ndarray
) -> jnp.ndarray:
  """The action executed under a latency of ``latency_steps`` (0, 1 or 2) control steps.

  Args:
    previous_actions: [3, J] policy actions at t−3, t−2, t−1.
    action: [J] policy action at t.
    latency_steps: [] int.

  Returns:
    [J] a_{t − latency}.
  """
  recent = jnp.concatenate([previous_actions[1:], action[None]], axis=0)  # t-2, t-1, t
  return recent[2 - jnp.clip(latency_steps, 0, 2)]


def apply_to_model(
    model: "mjx.Model", params: DomainParams, robot: robot_lib.RobotModel
) -> "mjx.Model":
  """The MJX model with this env's floor friction and trunk mass (vmap over params for a batch).

  Args:
    model: the nominal MJX model.
    params: one env's parameters (friction, trunk_mass_scale).
    robot: ids (floor geom, trunk body).
  """
  if robot.floor_geom_id is None:
    raise ValueError("cannot randomize floor friction: the MJCF has no 'floor' geom")
  friction = model.geom_friction.at[robot.floor_geom_id, 0].set(params.friction)
  trunk = robot.trunk_body_id
  mass = model.body_mass.at[trunk].multiply(params.trunk_mass_scale)
  inertia = model.body_inertia.at[trunk].multiply(params.trunk_mass_scale)
  return model.replace(geom_friction=friction, body_mass=mass, body_inertia=inertia)


def check_friction_range(config: RandomizationConfig, robot: robot_lib.RobotModel) -> None:
  """Raises ValueError when the friction range starts below a foot's friction (the max rule would then
  clip the randomized value at the foot's)."""
  foot = float(np.max(robot.model.geom_friction[robot.foot_geom_ids, 0]))
  if config.enabled and config.friction_range[0] < foot:
    raise ValueError(
        f"RandomizationConfig.friction_range {config.friction_range} starts below the foot friction "
        f"{foot}: MuJoCo uses max(floor, foot), so the lower end would have no effect"
    )


def params_vector(params: DomainParams, pd: robot_lib.PDConfig, torque_scale: np.ndarray) -> jnp.ndarray:
  """[params_vector_size(J)] privileged critic features: friction, torque limit / nominal [J], Kp / nominal [J],
  Kd / nominal [J], trunk mass scale, latency steps, push force / 10 N [3] (``torque_scale`` [J]: the
  robot's, as for :func:`nominal_params`)."""
  return jnp.concatenate([
      params.friction[None],
      params.torque_limit / (pd.torque_limit * jnp.asarray(torque_scale, jnp.float32)),
      params.kp / pd.kp,
      params.kd / pd.kd,
      params.trunk_mass_scale[None],
      params.latency_steps.astype(jnp.float32)[None],
      params.push_force / 10.0,
  ])


def params_vector_size(num_joints: int) -> int:
  """Size of :func:`params_vector` for a robot of ``num_joints`` joints (42 for 12)."""
  return 1 + 3 * num_joints + 1 + 1 + 3


def step_randomized(
    physics: "base.Physics",
    config: RandomizationConfig,
    data: "mjx.Data",
    action_history: jnp.ndarray,
    action: jnp.ndarray,
    domain: DomainParams,
    episode_step: jnp.ndarray,
    key: jax.Array,
    *,
    action_space: robot_lib.ActionSpace | str,
    action_scale: float,
    prior_gain: float = 0.0,
) -> tuple["mjx.Data", DomainParams]:
  """One control step of physics under action latency, pushes and the per-env randomized model.

  Shared by every env. Args: ``action_history`` [3, J] previous actions (for latency), ``action`` [J]
  the policy's action (scaled by ``action_scale``), ``episode_step`` the control steps done in the episode
  (push timing), ``key`` for a new push, ``prior_gain`` the home-pose prior κ (vqloco.robot). Returns
  (data with kinematics refreshed, updated domain params).
  """
  executed = delayed_action(action_history, action, domain.latency_steps)
  domain = update_push(config, physics.control_dt, domain, episode_step, key)
  xfrc = None
  if config.enabled:
    physics = dataclasses.replace(physics, mjx_model=apply_to_model(physics.mjx_model, domain, physics.robot))
    xfrc = push_xfrc(domain, physics.mjx_model.nbody, physics.robot.trunk_body_id)
  data = base.step_action(physics, data, action_scale * executed, action_space, domain.pd_params, xfrc,
                          prior_gain=prior_gain)
  return mjx.kinematics(physics.mjx_model, data), domain


def step_env_physics(
    physics: "base.Physics", config: Any, state: Any, action: jnp.ndarray, key: jax.Array
) -> tuple["mjx.Data", DomainParams]:
  """:func:`step_randomized` for an env whose config holds the shared actuation and randomization
  (vqloco.envs.env_config.RobotEnvConfig) and whose state holds ``pipeline_state``, ``action_history``,
  ``domain`` and ``episode.length`` (both vqloco envs)."""
  return step_randomized(
      physics, config.randomization, state.pipeline_state, state.action_history, action, state.domain,
      state.episode.length, key, action_space=config.action_space, action_scale=config.action_scale,
      prior_gain=config.action_prior_gain,
  )
