"""The robot in native MuJoCo, closer to the real one than the training sim: the sim-to-sim test bed.

Differences from the MJX training physics (vqloco.envs.base), all on purpose:

* every collision geom is on: trunk, thigh and calf boxes collide with the floor and with each other's legs
  (training: only the four foot spheres touch the floor);
* MuJoCo's default solver settings (Newton, 100 iterations, 50 line-search steps, Euler with implicit joint
  damping) at a 1 ms timestep (training: 1 Newton iteration, 5 line-search steps, 1/240 s, no eulerdamp);
* the PD law runs at every 1 ms physics step from the true q, q̇ with the targets held, and a control step
  of 1/30 s spans 33 or 34 physics steps (control step k starts at physics step round(k · 1000 / 30));
* options: action latency (the targets computed at a control tick reach the motors ``latency_s`` later;
  before that the previous targets hold), Gaussian observation noise (:data:`NOISE_STD` times
  ``obs_noise``), a motor torque–speed limit (the available torque falls linearly from the torque limit to
  zero at the joint's no-load speed once the joint turns faster than 1 / ``stall_torque_factor`` of it, when
  torque and velocity have the same sign), and the paper's randomization per episode (floor friction,
  per-actuator torque limit, 0–10 N pushes on the trunk for 0.2 s every 2 s).

Many robots run at once on mujoco's thread-pooled ``mujoco.batch`` (bit-identical per simulation to one
MjData each); :class:`NativeSim` steps all of them one control step at a time. ``physics="training"``
keeps the training sim's MJCF settings instead (feet-only contacts, its solver options and 1/240 s timestep):
the same control loop then reproduces the MJX rollout, which tests/sim2sim checks.
"""

from __future__ import annotations

import dataclasses

import mujoco
import mujoco.batch
import numpy as np

from vqloco import paths
from vqloco import robot as robot_lib
from vqloco import robots
from vqloco.deploy import frames
from vqloco.deploy.controller import Measurement
from vqloco.envs import randomize

# Std of the observation noise at obs_noise = 1 (legged_gym's noise scales), in each measurement's units.
NOISE_STD = {"q": 0.01, "qd": 1.5, "body_ang_vel": 0.2, "lin_vel": 0.1, "height": 0.01, "tilt": 0.05}
PHYSICS = ("native", "training")
OPTION_FIELDS = ("timestep", "impratio", "tolerance", "ls_tolerance", "noslip_tolerance", "ccd_tolerance",
                 "integrator", "cone", "jacobian", "solver", "iterations", "ls_iterations", "noslip_iterations",
                 "ccd_iterations", "disableflags", "enableflags")


@dataclasses.dataclass(frozen=True)
class NativeConfig:
  """Native MuJoCo settings (module docstring).

  Attributes:
    physics: ``native`` (the settings of the module docstring) or ``training`` (the MJCF's own solver options,
      timestep and feet-only contacts, as MJX trains with; ``timestep`` and ``all_collisions`` are ignored).
    timestep: physics step, s.
    all_collisions: turn every robot box into a collision geom.
    latency_s: action latency, s (0 to 0.1).
    obs_noise: scale of :data:`NOISE_STD` (0: exact measurements).
    torque_speed_limit: apply the motor torque–speed curve.
    stall_torque_factor: stall torque / torque limit of that curve (> 1).
    randomization: per-episode randomization from ``ranges`` (else the MJCF floor friction 1.0, the nominal
      torque limit and no pushes).
    friction: a fixed floor friction (overrides the randomized one).
    ranges: the friction, torque-limit and push ranges and the push schedule (default: the paper's,
      vqloco.envs.randomize.RandomizationConfig; its latency, mass and gain options are not used here).
    threads: mujoco.batch threads.
    seed: randomization and noise seed.
  """

  physics: str = "native"
  timestep: float = 0.001
  all_collisions: bool = True
  latency_s: float = 0.0
  obs_noise: float = 0.0
  torque_speed_limit: bool = False
  stall_torque_factor: float = 2.0
  randomization: bool = False
  friction: float | None = None
  ranges: randomize.RandomizationConfig = dataclasses.field(default_factory=randomize.RandomizationConfig)
  threads: int = 2
  seed: int = 0

  def __post_init__(self):
    if self.physics not in PHYSICS:
      raise ValueError(f"NativeConfig.physics must be one of {PHYSICS}, got {self.physics!r}")
    if not 0 < self.timestep <= 0.01:
      raise ValueError(f"NativeConfig.timestep must be in (0, 0.01] s, got {self.timestep}")
    if not 0 <= self.latency_s <= 0.1:
      raise ValueError(f"NativeConfig.latency_s must be in [0, 0.1] s, got {self.latency_s}")
    if self.obs_noise < 0 or not self.stall_torque_factor > 1:
      raise ValueError(f"NativeConfig needs obs_noise >= 0 and stall_torque_factor > 1, got {self.obs_noise}, "
                       f"{self.stall_torque_factor}")
    if self.friction is not None and not self.friction > 0:
      raise ValueError(f"NativeConfig.friction must be > 0, got {self.friction}")
    if self.threads < 1:
      raise ValueError(f"NativeConfig.threads must be >= 1, got {self.threads}")


def make_native_model(config: NativeConfig) -> tuple[mujoco.MjModel, robot_lib.RobotModel]:
  """The scene with MuJoCo's default solver options, ``config.timestep`` and (optionally) every robot box
  colliding with the floor and the other legs (parent–child pairs stay excluded, MuJoCo's default).

  The collision flags are set in the spec before compiling: flags changed on a compiled model are not in
  its bounding-volume hierarchy, and such a box falls through the floor.
  """
  if config.physics == "training":
    model = robot_lib.load_model()
    return model, robot_lib.make_robot(model)
  spec = mujoco.MjSpec.from_file(str(paths.scene_xml()))
  if config.all_collisions:
    robot = robots.get_spec(robots.DEFAULT_ROBOT)  # the scene's robot (paths.scene_xml)
    for name in (robot.trunk_geom, *robot.leg_names(robot.thigh_pattern), *robot.leg_names(robot.calf_pattern)):
      geom = spec.geom(name)
      geom.contype, geom.conaffinity = 1, 1
  model = spec.compile()
  defaults = mujoco.MjModel.from_xml_string("<mujoco/>").opt
  for name in OPTION_FIELDS:
    setattr(model.opt, name, getattr(defaults, name))
  model.opt.timestep = config.timestep
  return model, robot_lib.make_robot(model)


def control_ticks(num_steps: int, control_dt: float, timestep: float) -> np.ndarray:
  """[num_steps + 1] physics step at which each control step starts (the last: where the final one ends)."""
  return np.rint(np.arange(num_steps + 1) * control_dt / timestep).astype(np.int64)


def limit_torque(tau: np.ndarray, qd: np.ndarray, limit: np.ndarray, no_load_speed: np.ndarray | None,
                 stall_factor: float) -> np.ndarray:
  """[B, 12] PD torque clipped to ±limit and, with ``no_load_speed``, to the torque–speed curve
  min(limit, stall_factor · limit · (1 − |q̇| / no_load_speed)) while τ q̇ > 0 (driving, not braking)."""
  if no_load_speed is not None:
    curve = stall_factor * limit * np.clip(1.0 - np.abs(qd) / no_load_speed, 0.0, 1.0)
    limit = np.where(tau * qd > 0, np.minimum(limit, curve), limit)
  return np.clip(tau, -limit, limit)


class NativeSim:
  """B robots in native MuJoCo under PD control at the physics rate (module docstring)."""

  def __init__(self, nsim: int, config: NativeConfig, pd: dict, control_dt: float):
    """Builds the batch.

    Args:
      nsim: B.
      config: the native settings.
      pd: policy.json ``pd`` (kp, kd, torque_limit).
      control_dt: the policy's control step, s.
    """
    self.config, self.nsim, self.control_dt = config, nsim, control_dt
    self.model, self.robot = make_native_model(config)
    self.batch = mujoco.batch.Batch(self.model, nsim, nthread=config.threads)
    self.qpos, self.qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
    self.ctrl, self.xfrc = self.batch.bind("ctrl"), self.batch.bind("xfrc_applied")
    self.kp, self.kd, self.nominal_limit = float(pd["kp"]), float(pd["kd"]), float(pd["torque_limit"])
    self.rng = np.random.default_rng(config.seed)
    self.timestep = float(self.model.opt.timestep)
    self.latency_steps = int(round(config.latency_s / self.timestep))
    self.no_load = self.robot.joint_velocity_limit if config.torque_speed_limit else None
    self.failed = np.zeros(nsim, bool)

  def reset(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
    """Starts every robot at (qpos [B, nq], qvel [B, nv]) with fresh per-episode parameters."""
    self.batch.reset()
    self.initial = (np.array(qpos, np.float64), np.array(qvel, np.float64))
    self.qpos[:], self.qvel[:] = self.initial
    self.batch.forward()
    cfg, b = self.config, self.nsim
    friction = np.full(b, float(self.model.geom_friction[self.robot.floor_geom_id, 0]))
    self.torque_limit = np.full((b, self.robot.spec.num_joints), self.nominal_limit)
    self.push_phase = np.zeros(b, np.int64)
    if cfg.randomization:
      friction = self.rng.uniform(*cfg.ranges.friction_range, b)
      self.torque_limit = self.rng.uniform(*cfg.ranges.torque_limit_range, (b, self.robot.spec.num_joints))
      self.push_phase = self.rng.integers(0, self._push_period(), b)
    if cfg.friction is not None:
      friction[:] = cfg.friction
    self.batch.expand("geom_friction")[:, self.robot.floor_geom_id, 0] = friction
    self.friction = friction
    self.push_force = np.zeros((b, 3))
    self.failed[:] = False
    self.step_count = 0
    self.targets = (self.qpos[:, self.robot.joint_qpos_adr].copy(), np.zeros((b, self.robot.spec.num_joints)))
    self.pending: list[tuple[int, tuple[np.ndarray, np.ndarray]]] = []

  def _push_period(self) -> int:
    return randomize.push_schedule(self.config.ranges, self.control_dt)[0]

  def measure(self) -> tuple[Measurement, Measurement]:
    """(true, measured) state of every robot; measured adds the observation noise."""
    r = self.robot
    a, v = r.root_qpos_adr, r.root_qvel_adr
    true = Measurement(q=self.qpos[:, r.joint_qpos_adr].copy(), qd=self.qvel[:, r.joint_qvel_adr].copy(),
                       root_pos=self.qpos[:, a : a + 3].copy(), root_quat=self.qpos[:, a + 3 : a + 7].copy(),
                       body_ang_vel=self.qvel[:, v + 3 : v + 6].copy(), lin_vel=self.qvel[:, v : v + 3].copy())
    scale = self.config.obs_noise
    if scale <= 0:
      return true, true
    noise = lambda x, key: x + self.rng.normal(0.0, scale * NOISE_STD[key], x.shape)  # noqa: E731
    tilt = self.rng.normal(0.0, scale * NOISE_STD["tilt"], (self.nsim, 3))  # small random rotation, rad
    quat = frames.quat_multiply(true.root_quat, np.concatenate([np.ones((self.nsim, 1)), 0.5 * tilt], -1))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    pos = true.root_pos.copy()
    pos[:, 2] = noise(pos[:, 2], "height")
    return true, Measurement(q=noise(true.q, "q"), qd=noise(true.qd, "qd"), root_pos=pos, root_quat=quat,
                             body_ang_vel=noise(true.body_ang_vel, "body_ang_vel"),
                             lin_vel=noise(true.lin_vel, "lin_vel"))

  def _update_push(self) -> None:
    cfg = self.config
    if not cfg.randomization or cfg.ranges.push_force_range[1] <= 0:
      return
    period, duration = randomize.push_schedule(cfg.ranges, self.control_dt)
    phase = (self.step_count + self.push_phase) % period
    start = (phase == 0) | (self.step_count == 0)
    direction = self.rng.normal(size=(self.nsim, 3))
    direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-9)
    fresh = direction * self.rng.uniform(*cfg.ranges.push_force_range, (self.nsim, 1))
    self.push_force = np.where(start[:, None], fresh, self.push_force)
    self.xfrc[:, self.robot.trunk_body_id, :3] = np.where((phase < duration)[:, None], self.push_force, 0.0)

  def advance(self, q_target: np.ndarray, qd_target: np.ndarray) -> None:
    """One control step: the new targets reach the motors after the latency; PD at every physics step."""
    r, ticks = self.robot, control_ticks(self.step_count + 1, self.control_dt, self.timestep)
    start, stop = int(ticks[-2]), int(ticks[-1])
    self.pending.append((start + self.latency_steps, (np.array(q_target), np.array(qd_target))))
    self._update_push()
    for step in range(start, stop):
      while self.pending and self.pending[0][0] <= step:
        self.targets = self.pending.pop(0)[1]
      q, qd = self.qpos[:, r.joint_qpos_adr], self.qvel[:, r.joint_qvel_adr]
      tau = self.kp * (self.targets[0] - q) + self.kd * (self.targets[1] - qd)
      self.ctrl[:, r.actuator_ids] = limit_torque(tau, qd, self.torque_limit, self.no_load,
                                                  self.config.stall_torque_factor)
      self._step_physics()
    self.step_count += 1

  def _step_physics(self) -> None:
    try:
      self.batch.step()
    except mujoco.batch.SimulationError:
      bad = np.asarray(self.batch.status) != 0
      self.failed |= bad
      # restart a diverged robot at its initial state: its episode ended at the failure (``failed``)
      self.qpos[bad], self.qvel[bad] = self.initial[0][bad], self.initial[1][bad]
      self.batch.forward(ids=np.nonzero(bad)[0])
