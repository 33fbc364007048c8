"""Stage-2 env: gait activation (paper Sec. II-C) with the Brax env API — the stage-1 robot, observation
history and domain randomization, no reference clip; the robot is asked to follow context targets.

Targets (world frame): direction θᵈ ~ U(0, 2π) rad, horizontal speed vᵈ ~ U(0, 3) m/s, height hᵈ drawn from
{0.1 m sit, 0.3 m walk/run, 0.5 m jump} (:class:`TargetConfig`; optionally a separate speed range for sits,
and directions drawn as bounded turns from the robot's facing direction).
Each target holds for U(1.5, 4) s and is then re-sampled inside the episode, so the policy learns transitions, not only steady states. An
*external* target (:meth:`GaitActivationEnv.set_targets`, :meth:`GaitActivationEnv.reset_external`) is never
re-sampled: a stick or scripted command (vqloco.commands) drives it, one [3] command (θᵈ rad, vᵈ m/s, hᵈ m)
per control step.

One env step = one control step (1/30 s): the action (Δq̇ by default) goes through latency, pushes and the
randomized model exactly as in stage 1 (vqloco.envs.randomize); the reward is the context reward table
(vqloco.rewards.context) of the targets the action was chosen for, each scaled term logged as
``reward/<name>``; then the targets count down and may be re-sampled. The adversarial reward r_g needs the
discriminator's parameters, so the training loop adds γ·r_g; this env returns r_c only.

Observations ``obs``:

* ``"state"`` [P] sᵖ (126 for a 12-joint robot), exactly stage 1's proprioception (vqloco.envs.observations: proprio states t−2..t
  [3×30], previous actions t−3..t−1 [3×12]);
* ``"context"`` [6] sᶜ: the root's horizontal linear velocity in the robot's heading frame (2, m/s; x forward
  along the facing direction, y left), the root height (1, m), the target horizontal velocity
  vᵈ (cos(θᵈ − θ), sin(θᵈ − θ)) in the same heading frame (2, m/s), the target height (1, m);
* ``"privileged_state"`` [P + 6 + 47 for 12 joints] critic input: sᵖ ⊕ sᶜ ⊕ stage 1's privileged block
  (vqloco.envs.observations.compute_privileged: heading-frame root velocity [3], root height [1], a clock [1],
  domain parameters [42]) whose clock is here the time left until the next target re-sample / the longest
  interval, in [0, 1] (1 under external targets).

Termination (falls): a trunk or thigh box whose lowest corner is within ``ground_contact_eps`` of the ground
(vqloco.envs.obstacles.boxes_touch_ground, the stage-1 test), a trunk tilted beyond ``max_tilt_rad`` from
upright, or non-finite physics. Sitting: the 0.1 m target is below what the robot reaches with its trunk
clear of the ground (the built-in sit clip bottoms out at 0.16 m, trunk corner 4 cm up), and a dog sits on its
haunches, so while the target is a sit (hᵈ < ``sit_height_threshold``) and for ``sit_grace_s`` after it,
the *hind* thighs may touch the ground; the trunk and front thighs never may. The time limit is a
truncation (``truncation`` = 1, bootstrapped by the learner). A done env is reset inside ``step`` as in
stage 1 (home pose, random heading, new targets and domain parameters; under external targets the reset
keeps the command and faces its direction); ``final_obs`` holds the finished episode's last observation.

Demo starts (beyond the paper, off unless the env is built with :class:`StartStates`): with probability
``StartStates.probability`` a training episode starts instead from a state the stage-1 tracker reached
while tracking a clip (vqloco.training.demo_pairs: its qpos, qvel and observation history) under the command
that asks for that motion (the demo's context targets), as reference-state initialization does for AMP's
task policies, so the policy also learns from inside the rare motions (sitting, the crouch before a jump)
that it would rarely reach from the home pose. Evaluation envs never get them.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_env
from flax import struct

from vqloco._runtime import import_mjx
from vqloco.envs import base, env_config, observations, randomize
from vqloco.envs import obstacles as obstacles_lib
from vqloco.motion import kinematics as kin
from vqloco.motion import gaits
from vqloco.motion.gaits import HEIGHT_CLASS_NAMES, TARGET_HEIGHTS  # noqa: F401  (re-exported)
from vqloco.rewards import context as context_lib
from vqloco.rewards.imitation import scale_rewards

mjx = import_mjx()

TERMINATION_REASONS: tuple[str, ...] = ("ground_contact", "tilt", "non_finite")
TRUNCATION_REASONS: tuple[str, ...] = ("time_limit",)
CONTEXT_SIZE = 6
CONTEXT_TARGET_HEIGHT = 5  # index of the target height in s^c (compute_context)
COMMAND_SIZE = 3  # (direction rad, speed m/s, height m)
_HIND_THIGHS = np.array([False, False, False, True, True])  # boxes: trunk, FR, FL, HR, HL thighs
_NEVER = 2**20  # steps since the last sit target at reset: no sitting allowance


@dataclasses.dataclass(frozen=True)
class TargetConfig:
  """How training targets are drawn (defaults: the paper's ranges; the interval is ours).

  Attributes:
    direction_range: θᵈ ~ U(lo, hi), rad, world frame.
    speed_range: vᵈ ~ U(lo, hi), m/s.
    heights: the target height classes, m.
    height_probabilities: probability of each height class (uniform in the paper).
    resample_interval_s: each target holds U(lo, hi) s before it is re-sampled.
    random_initial_heading: start episodes facing U(0, 2π) (else facing world +x).
    sit_speed_range: vᵈ ~ U(lo, hi) m/s for sit targets (heights below the env's
      ``termination.sit_height_threshold``) instead of ``speed_range``;
      None = the paper (one speed range for every class). Beyond the paper: with vᵈ ~ U(0, 3) a sit target
      usually pays more for walking on (exp(−|v − vᵈ|) exp(−0.2)) than for sitting (exp(−vᵈ)), so sitting
      is rarely learned; a dog sits still.
    turn_range: every target's direction is the robot's facing direction at the draw plus U(lo, hi) rad
      (a commanded turn of bounded size, also while moving, as the stick's corners are), instead of
      θᵈ ~ ``direction_range`` in the world frame; None = the paper. Beyond the paper: under the uniform
      world-frame draw the mean commanded turn is 90 deg and the learned policies do not turn (RESULTS E23,
      E27: the square's heading error 55-75 deg).
  """

  direction_range: tuple[float, float] = (0.0, 2.0 * math.pi)
  speed_range: tuple[float, float] = (0.0, 3.0)
  heights: tuple[float, ...] = TARGET_HEIGHTS
  height_probabilities: tuple[float, ...] = (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0)
  resample_interval_s: tuple[float, float] = (1.5, 4.0)
  random_initial_heading: bool = True
  sit_speed_range: tuple[float, float] | None = None
  turn_range: tuple[float, float] | None = None

  def __post_init__(self):
    ranges = [("direction_range", -math.inf), ("speed_range", 0.0), ("resample_interval_s", 1e-9)]
    if self.sit_speed_range is not None:
      ranges.append(("sit_speed_range", 0.0))
    if self.turn_range is not None:
      ranges.append(("turn_range", -math.pi))
    for name, low in ranges:
      if len(getattr(self, name)) != 2:
        raise ValueError(f"TargetConfig.{name} must be (lo, hi), got {getattr(self, name)}")
      lo, hi = getattr(self, name)
      if not low <= lo <= hi:
        raise ValueError(f"TargetConfig.{name} must be (lo, hi) with {low} <= lo <= hi, got {(lo, hi)}")
    if self.turn_range is not None and self.turn_range[1] > math.pi:
      raise ValueError(
          f"TargetConfig.turn_range must be (lo, hi) with -pi <= lo <= hi <= pi rad, got {self.turn_range}")
    probs = np.asarray(self.height_probabilities, dtype=np.float64)
    if len(probs) != len(self.heights) or len(probs) == 0 or np.any(probs < 0) or abs(probs.sum() - 1) > 1e-6:
      raise ValueError(
          f"TargetConfig.height_probabilities must be {len(self.heights)} non-negative numbers summing to 1 "
          f"(one per height in {self.heights}), got {self.height_probabilities}"
      )


@dataclasses.dataclass(frozen=True)
class GaitTerminationConfig:
  """Fall detection (module docstring).

  Attributes:
    early_termination: the ET switch (off: only non-finite physics ends an episode early).
    ground_contact_eps: a trunk or thigh box whose lowest corner is at most this high touches the ground, m.
    sit_height_threshold: targets below this height are sits, m.
    sit_grace_s: the hind thighs may still touch the ground this long after a sit target ended, s.
    max_tilt_rad: angle of the trunk's z axis from world up that ends the episode, rad.
  """

  early_termination: bool = True
  ground_contact_eps: float = 0.005
  sit_height_threshold: float = gaits.SIT_BELOW
  sit_grace_s: float = 1.0
  max_tilt_rad: float = 0.5 * math.pi

  def __post_init__(self):
    if self.sit_grace_s < 0 or not 0 < self.max_tilt_rad <= math.pi:
      raise ValueError(
          f"GaitTerminationConfig needs sit_grace_s >= 0 and 0 < max_tilt_rad <= pi, got "
          f"{self.sit_grace_s} and {self.max_tilt_rad}"
      )


@dataclasses.dataclass(frozen=True)
class GaitActivationEnvConfig(env_config.RobotEnvConfig):
  """Everything the stage-2 env needs.

  Attributes:
    action_space, action_scale, action_prior_gain, pd, max_episode_steps, randomization: the shared
      settings (vqloco.envs.env_config.RobotEnvConfig); the actuation must match the frozen stage-1
      decoder's.
    targets, reward, termination: the parts' configs.
  """

  targets: TargetConfig = dataclasses.field(default_factory=TargetConfig)
  reward: context_lib.ContextRewardConfig = dataclasses.field(default_factory=context_lib.ContextRewardConfig)
  termination: GaitTerminationConfig = dataclasses.field(default_factory=GaitTerminationConfig)


def default_gait_config() -> GaitActivationEnvConfig:
  """The paper's settings."""
  return GaitActivationEnvConfig()


def eval_gait_config(config: GaitActivationEnvConfig | None = None) -> GaitActivationEnvConfig:
  """``config`` (default: the paper's) with every domain randomization off."""
  return (config or default_gait_config()).without_randomization()


@struct.dataclass
class Targets:
  """The current context targets of one env.

  Attributes:
    direction: [] θᵈ, world frame, rad.
    speed: [] vᵈ, m/s.
    height: [] hᵈ, m.
    steps_left: [] int32 control steps until the next re-sample (not counted down when external).
    external: [] bool, set by a command: never re-sampled.
  """

  direction: jnp.ndarray
  speed: jnp.ndarray
  height: jnp.ndarray
  steps_left: jnp.ndarray
  external: jnp.ndarray

  def command(self) -> jnp.ndarray:
    """[..., 3] (direction rad, speed m/s, height m), the layout of vqloco.commands."""
    return jnp.stack([self.direction, self.speed, self.height], axis=-1)


@struct.dataclass
class GaitEpisodeStats:
  """Running statistics of the current episode: context_return [] Σ r_c (unscaled), length [] int32."""

  context_return: jnp.ndarray
  length: jnp.ndarray


@struct.dataclass(kw_only=True)
class GaitActivationState(brax_env.State):
  """Brax env state plus the typed fields of gait activation (one env; vmap for a batch).

  Attributes:
    key: PRNG key for pushes, target re-samples and resets.
    targets: the current context targets.
    proprio_history: [3, 30] proprio states t−2..t.
    action_history: [3, 12] policy actions t−3..t−1.
    domain: this episode's randomized parameters.
    episode: running episode statistics.
    steps_since_sit: [] int32 control steps since the target last was a sit (huge if never).
    truncation: [] 1.0 when the episode ended by truncation at this step.
    final_obs: the last observation of an episode that ended at this step (= ``obs`` otherwise).
  """

  key: jax.Array
  targets: Targets
  proprio_history: jnp.ndarray
  action_history: jnp.ndarray
  domain: randomize.DomainParams
  episode: GaitEpisodeStats
  steps_since_sit: jnp.ndarray
  truncation: jnp.ndarray
  final_obs: dict


def metric_names() -> tuple[str, ...]:
  """Names of the per-step metrics in ``State.metrics``."""
  return (
      tuple(f"reward/{n}" for n in context_lib.CONTEXT_REWARD_NAMES)
      + ("reward/total",)
      + tuple(f"context/{n}_factor" for n in context_lib.CONTEXT_FACTOR_NAMES)
      + ("context/speed_error", "context/height_error", "targets/resampled")
      + tuple(f"termination/{r}" for r in TERMINATION_REASONS)
      + tuple(f"truncation/{r}" for r in TRUNCATION_REASONS)
      + ("episode/done", "episode/mean_context_reward", "episode/length")
  )


def compute_context(
    root_quat: jnp.ndarray, root_lin_vel: jnp.ndarray, root_height: jnp.ndarray, targets: Targets
) -> jnp.ndarray:
  """sᶜ [6] (module docstring) of one env.

  Args:
    root_quat: [4] root orientation (w, x, y, z).
    root_lin_vel: [3] root linear velocity, world frame, m/s.
    root_height: [] root height, m.
    targets: the context targets.
  """
  velocity = kin.vector_to_heading_frame(root_lin_vel, root_quat)[:2]
  relative = targets.direction - kin.yaw_of_quat(root_quat)
  target_velocity = targets.speed * jnp.stack([jnp.cos(relative), jnp.sin(relative)])
  return jnp.concatenate([velocity, root_height[None], target_velocity, targets.height[None]])


def compute_tilt(root_quat: jnp.ndarray) -> jnp.ndarray:
  """[...] angle between the trunk's z axis and world up, rad, of [..., 4] orientations."""
  return jnp.arccos(jnp.clip(-kin.gravity_in_body(root_quat)[..., 2], -1.0, 1.0))


@struct.dataclass
class StartStates:
  """Recorded states training episodes may start from (module docstring: demo starts).

  Attributes:
    qpos: [N, nq] the robot's configuration (root at the world origin, m / rad).
    qvel: [N, nv] its velocities, m/s and rad/s.
    proprio_history: [N, H, 2J + 6] proprio states t−2..t.
    action_history: [N, H, J] policy actions t−3..t−1.
    command: [N, 3] the targets (direction θᵈ rad world frame, speed vᵈ m/s, height hᵈ m).
    cdf: [N] cumulative draw probabilities of the rows.
    probability: the share of training episodes that start from one of them (static).
  """

  qpos: jnp.ndarray
  qvel: jnp.ndarray
  proprio_history: jnp.ndarray
  action_history: jnp.ndarray
  command: jnp.ndarray
  cdf: jnp.ndarray
  probability: float = struct.field(pytree_node=False, default=0.0)

  def __len__(self) -> int:
    return int(self.qpos.shape[0])


def _select(pred: jnp.ndarray, on_true, on_false):
  return jax.tree.map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


class GaitActivationEnv(base.RobotEnv):
  """The stage-2 gait-activation env (see module docstring). Pure: ``reset`` and ``step`` jit and vmap."""

  def __init__(self, config: GaitActivationEnvConfig | None = None, physics: base.Physics | None = None,
               starts: StartStates | None = None):
    """Builds the env from ``config`` (default: :func:`default_gait_config`) and MJX ``physics`` (default: the
    flat-ground scene with ``config.pd``; its PD config must match); ``starts``: demo starts for training
    episodes (module docstring; None: every episode starts at the home pose).

    Raises:
      ValueError: ``starts`` whose shapes do not fit this robot or whose probability is not in [0, 1].
    """
    self._config = config = config or default_gait_config()
    self._physics = physics = base.physics_for(config, physics)
    robot = self._robot = physics.robot
    self._layout = observations.ObservationLayout(robot.num_joints)
    self._starts = _check_starts(starts, robot, self._layout)
    if robot.floor_geom_id is None:
      raise ValueError("the gait-activation env needs an MJCF with a 'floor' geom (use the scene)")
    randomize.check_friction_range(config.randomization, robot)
    self._boxes = np.concatenate([[robot.trunk_geom_id], robot.thigh_geom_ids])
    self._box_half = jnp.asarray(robot.model.geom_size[self._boxes], jnp.float32)
    self._nominal_friction = float(robot.model.geom_friction[robot.floor_geom_id, 0])
    template = mjx.make_data(physics.mjx_model, device=base.local_device())
    self._template = template.replace(time=jnp.zeros((), jnp.float32))
    self._home_qpos = jnp.asarray(robot.home_qpos, jnp.float32)
    dt = physics.control_dt
    self._interval_steps = tuple(max(1, int(round(s / dt))) for s in config.targets.resample_interval_s)
    self._grace_steps = int(round(config.termination.sit_grace_s / dt))

  @property
  def config(self) -> GaitActivationEnvConfig:
    return self._config

  @property
  def starts(self) -> StartStates | None:
    return self._starts

  @property
  def observation_size(self) -> dict[str, tuple[int]]:
    proprio = self._layout.proprio_size
    return {
        "state": (proprio,),
        "context": (CONTEXT_SIZE,),
        "privileged_state": (proprio + CONTEXT_SIZE + self._layout.privileged_size,),
    }

  # ----------------------------------------------------------------------------------------- targets

  def sample_targets(self, key: jax.Array, heading: jnp.ndarray | None = None) -> Targets:
    """Fresh training targets (:class:`TargetConfig`) with a random hold time; ``heading`` [] (rad) is the
    robot's facing direction, which ``turn_range`` draws the direction around (required then).

    Raises:
      ValueError: ``turn_range`` is set and no ``heading`` is given.
    """
    cfg = self._config.targets
    if cfg.turn_range is not None and heading is None:
      raise ValueError("TargetConfig.turn_range draws directions around the robot's heading; pass heading")
    key_dir, key_speed, key_height, key_hold = jax.random.split(key, 4)
    height_id = jax.random.choice(key_height, len(cfg.heights), p=jnp.asarray(cfg.height_probabilities))
    (dir_lo, dir_hi), (speed_lo, speed_hi) = cfg.direction_range, cfg.speed_range
    if cfg.sit_speed_range is not None:
      sit = jnp.asarray(cfg.heights)[height_id] < self._config.termination.sit_height_threshold
      speed_lo = jnp.where(sit, cfg.sit_speed_range[0], speed_lo)
      speed_hi = jnp.where(sit, cfg.sit_speed_range[1], speed_hi)
    if cfg.turn_range is None:
      direction = jax.random.uniform(key_dir, (), minval=dir_lo, maxval=dir_hi)
    else:
      turn = jax.random.uniform(key_dir, (), minval=cfg.turn_range[0], maxval=cfg.turn_range[1])
      direction = jnp.mod(jnp.asarray(heading, jnp.float32) + turn, 2.0 * math.pi)
    return Targets(
        direction=direction,
        speed=jax.random.uniform(key_speed, (), minval=speed_lo, maxval=speed_hi),
        height=jnp.asarray(cfg.heights, jnp.float32)[height_id],
        steps_left=jax.random.randint(key_hold, (), self._interval_steps[0], self._interval_steps[1] + 1),
        external=jnp.zeros((), bool),
    )

  def external_targets(self, command: jnp.ndarray) -> Targets:
    """External targets from a [3] command (direction rad, speed m/s, height m)."""
    command = jnp.asarray(command, jnp.float32)
    if command.shape[-1:] != (COMMAND_SIZE,):
      raise ValueError(f"a target command must be [..., 3] (direction, speed, height), got {command.shape}")
    return Targets(
        direction=command[..., 0], speed=command[..., 1], height=command[..., 2],
        steps_left=jnp.full(command.shape[:-1], self._interval_steps[1], jnp.int32),
        external=jnp.ones(command.shape[:-1], bool),
    )

  def set_targets(self, state: GaitActivationState, command: jnp.ndarray) -> GaitActivationState:
    """Drives the targets from outside (a stick or scripted command); call before each ``step``.

    The targets become ``command`` [3] (direction rad, speed m/s, height m) and are never re-sampled; the
    observation (and ``final_obs``) is recomputed so the policy sees the new targets at once.
    """
    targets = self.external_targets(command)
    data, history = state.pipeline_state, state.proprio_history
    obs = self._observe(data, targets, history, state.action_history, state.domain)
    return state.replace(targets=targets, obs=obs, final_obs=obs)

  def _update_targets(
      self, targets: Targets, key: jax.Array, heading: jnp.ndarray
  ) -> tuple[Targets, jnp.ndarray]:
    """Counts the hold time down and re-samples due, non-external targets (around the robot's ``heading``
    [] rad under ``turn_range``); returns (targets, resampled)."""
    counted = targets.replace(steps_left=targets.steps_left - jnp.where(targets.external, 0, 1))
    due = (counted.steps_left <= 0) & ~targets.external
    return _select(due, self.sample_targets(key, heading), counted), due

  def _target_clock(self, targets: Targets) -> jnp.ndarray:
    """[] time left until the next re-sample / the longest hold, in [0, 1] (1 under external targets)."""
    left = jnp.clip(targets.steps_left / self._interval_steps[1], 0.0, 1.0)
    return jnp.where(targets.external, 1.0, left)

  # ----------------------------------------------------------------------------------------- building blocks

  def _observe(
      self,
      data: "mjx.Data",
      targets: Targets,
      proprio_history: jnp.ndarray,
      action_history: jnp.ndarray,
      domain: randomize.DomainParams,
  ) -> dict[str, jnp.ndarray]:
    r, v = self._robot.root_qpos_adr, self._robot.root_qvel_adr
    root_pos, root_quat, lin_vel = data.qpos[r : r + 3], data.qpos[r + 3 : r + 7], data.qvel[v : v + 3]
    proprio = jnp.concatenate([proprio_history.reshape(-1), action_history.reshape(-1)])
    context = compute_context(root_quat, lin_vel, root_pos[2], targets)
    privileged = observations.compute_privileged(
        root_pos, root_quat, lin_vel, self._target_clock(targets),
        randomize.params_vector(domain, self._config.pd, self._robot.torque_scale),
    )
    obs = {"state": proprio, "context": context,
           "privileged_state": jnp.concatenate([proprio, context, privileged])}
    return jax.tree.map(lambda x: jnp.where(jnp.isfinite(x), x, 0.0), obs)

  def compute_context_reward(
      self, data: "mjx.Data", targets: Targets
  ) -> tuple[dict[str, jnp.ndarray], dict[str, jnp.ndarray]]:
    """(unscaled reward table ``{"reward_context": []}``, metrics: factors and errors) of the sim state."""
    r, v = self._robot.root_qpos_adr, self._robot.root_qvel_adr
    quat, velocity, height = data.qpos[r + 3 : r + 7], data.qvel[v : v + 2], data.qpos[r + 2]
    cfg = self._config.reward
    heading = kin.yaw_of_quat(quat)
    factors = context_lib.compute_context_factors(
        cfg, heading, velocity, height, targets.direction, targets.speed, targets.height
    )
    metrics = {f"context/{n}_factor": f for n, f in factors.items()}
    metrics["context/speed_error"] = context_lib.compute_speed_error(
        velocity, targets.direction, targets.speed, cfg.velocity_error
    )
    metrics["context/height_error"] = jnp.abs(height - targets.height)
    return context_lib.compute_context_terms(factors), metrics

  def compute_falls(self, data: "mjx.Data", sit_allowed: jnp.ndarray) -> dict[str, jnp.ndarray]:
    """Fall tests ``{"ground_contact", "tilt"}`` (bool []) of the sim state; ``sit_allowed`` lets the hind
    thighs touch the ground (module docstring)."""
    cfg = self._config.termination
    touching = obstacles_lib.boxes_touch_ground(
        data.geom_xpos[self._boxes], data.geom_xmat[self._boxes], self._box_half, cfg.ground_contact_eps
    )
    allowed = jnp.asarray(_HIND_THIGHS) & sit_allowed
    quat = data.qpos[self._robot.root_qpos_adr + 3 : self._robot.root_qpos_adr + 7]
    return {"ground_contact": jnp.any(touching & ~allowed), "tilt": compute_tilt(quat) > cfg.max_tilt_rad}

  # ----------------------------------------------------------------------------------------- episodes

  def _new_episode(self, key: jax.Array, targets: Targets, yaw: jnp.ndarray) -> GaitActivationState:
    """A fresh episode at the home pose facing ``yaw`` (rad) with ``targets`` and new domain parameters."""
    robot = self._robot
    key_domain, key_next = jax.random.split(key)
    r = robot.root_qpos_adr
    qpos = self._home_qpos.at[r + 3 : r + 7].set(kin.quat_from_yaw(yaw))
    data = mjx.kinematics(self._physics.mjx_model, self._template.replace(qpos=qpos))
    proprio = jnp.tile(observations.proprio_from_state(robot, data.qpos, data.qvel)[None],
                       (self._layout.history, 1))
    actions = jnp.zeros((self._layout.history, robot.num_joints))
    return self._episode_state(key_domain, key_next, data, targets, proprio, actions, _NEVER)

  def _episode_state(
      self, key_domain: jax.Array, key_next: jax.Array, data: "mjx.Data", targets: Targets,
      proprio: jnp.ndarray, actions: jnp.ndarray, steps_since_sit: int,
  ) -> GaitActivationState:
    """The first state of an episode at ``data`` with ``targets`` and the observation history ``proprio``
    [H, 2J + 6] / ``actions`` [H, J]: new domain parameters (drawn with ``key_domain``), zeroed statistics."""
    cfg = self._config
    domain = randomize.sample_params(cfg.randomization, cfg.pd, self._nominal_friction, key_domain,
                                     self._robot.torque_scale)
    obs = self._observe(data, targets, proprio, actions, domain)
    zero = jnp.zeros(())
    return GaitActivationState(
        pipeline_state=data, obs=obs, reward=zero, done=zero,
        metrics={name: zero for name in metric_names()}, info={"truncation": zero},
        key=key_next, targets=targets, proprio_history=proprio, action_history=actions, domain=domain,
        episode=GaitEpisodeStats(context_return=zero, length=jnp.zeros((), jnp.int32)),
        steps_since_sit=jnp.full((), steps_since_sit, jnp.int32), truncation=zero, final_obs=obs,
    )

  def _random_yaw(self, key: jax.Array) -> jnp.ndarray:
    if not self._config.targets.random_initial_heading:
      return jnp.zeros(())
    return jax.random.uniform(key, (), minval=0.0, maxval=2.0 * math.pi)

  def reset(self, rng: jax.Array) -> GaitActivationState:
    """A first episode with training targets for one env (vmap over keys for a batch): at the home pose, or
    with probability ``starts.probability`` from a demo start."""
    key_targets, key_yaw, key_episode, key_start = jax.random.split(rng, 4)
    yaw = self._random_yaw(key_yaw)
    home = self._new_episode(key_episode, self.sample_targets(key_targets, yaw), yaw)
    return self._maybe_demo_start(key_start, home, jnp.ones((), bool))

  def reset_external(
      self, rng: jax.Array, command: jnp.ndarray, heading: jnp.ndarray | None = None
  ) -> GaitActivationState:
    """A first episode driven by the external ``command`` [3] (direction rad, speed m/s, height m), facing
    ``heading`` rad (default: the command's direction, as in the paper's Fig. 9 evaluation)."""
    targets = self.external_targets(command)
    yaw = targets.direction if heading is None else jnp.asarray(heading, jnp.float32)
    return self._new_episode(rng, targets, yaw)

  def _score(
      self, state: GaitActivationState, data: "mjx.Data"
  ) -> tuple[dict[str, jnp.ndarray], dict[str, jnp.ndarray], dict[str, jnp.ndarray], jnp.ndarray]:
    """(unscaled terms, metrics, termination flags, steps since the last sit target) of the new sim state
    against the targets the action was chosen for."""
    cfg = self._config.termination
    is_sit = state.targets.height < cfg.sit_height_threshold
    since_sit = jnp.where(is_sit, 0, jnp.minimum(state.steps_since_sit, _NEVER) + 1)
    terms, metrics = self.compute_context_reward(data, state.targets)
    flags = self.compute_falls(data, since_sit <= self._grace_steps)
    finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
    terms = {name: jnp.where(finite, value, 0.0) for name, value in terms.items()}
    metrics = {name: jnp.where(finite, value, 0.0) for name, value in metrics.items()}
    if not cfg.early_termination:
      flags = {reason: jnp.zeros((), bool) for reason in flags}
    flags["non_finite"] = ~finite
    return terms, metrics, flags, since_sit

  def step(self, state: GaitActivationState, action: jnp.ndarray) -> GaitActivationState:
    """One control step, with auto-reset of a done env (see module docstring)."""
    key_push, key_targets, key_reset, key_next = jax.random.split(state.key, 4)
    data, domain = randomize.step_env_physics(self._physics, self._config, state, action, key_push)
    terms, context_metrics, flags, since_sit = self._score(state, data)
    scaled = scale_rewards(terms, self._config.reward.scales)
    reward = sum(scaled.values())
    episode = GaitEpisodeStats(
        context_return=state.episode.context_return + terms["reward_context"], length=state.episode.length + 1
    )
    terminated = jnp.any(jnp.stack(list(flags.values())))
    truncated = (episode.length >= self._config.max_episode_steps) & ~terminated
    done = terminated | truncated
    r = self._robot.root_qpos_adr
    targets, resampled = self._update_targets(state.targets, key_targets, kin.yaw_of_quat(data.qpos[r + 3 : r + 7]))
    action_history = observations.push_history(state.action_history, action)
    proprio = observations.push_history(
        state.proprio_history, observations.proprio_from_state(self._robot, data.qpos, data.qvel)
    )
    obs = self._observe(data, targets, proprio, action_history, domain)
    stepped = state.replace(
        pipeline_state=data, obs=obs, targets=targets, proprio_history=proprio,
        action_history=action_history, domain=domain, episode=episode, steps_since_sit=since_sit,
    )
    fresh = self._reset_in_step(key_reset, targets)
    merged = _select(done, fresh, stepped)
    done_f, trunc_f = done.astype(jnp.float32), truncated.astype(jnp.float32)
    metrics = {f"reward/{n}": v for n, v in scaled.items()}
    metrics.update(context_metrics)
    metrics.update({f"termination/{r}": (f & terminated).astype(jnp.float32) for r, f in flags.items()})
    metrics.update({"truncation/time_limit": trunc_f, "reward/total": reward, "episode/done": done_f,
                    "targets/resampled": resampled.astype(jnp.float32),
                    "episode/mean_context_reward": done_f * episode.context_return / episode.length,
                    "episode/length": done_f * episode.length})
    return merged.replace(reward=reward, done=done_f, metrics=metrics, info={"truncation": trunc_f},
                          key=key_next, truncation=trunc_f, final_obs=obs)

  def _reset_in_step(self, key: jax.Array, targets: Targets) -> GaitActivationState:
    """The fresh episode of a done env: new training targets and a random heading, or, under external
    targets, the same command facing its direction."""
    key_targets, key_yaw, key_episode, key_start = jax.random.split(key, 4)
    random_yaw = self._random_yaw(key_yaw)
    sampled = self.sample_targets(key_targets, random_yaw)
    new_targets = _select(targets.external, targets, sampled)
    yaw = jnp.where(targets.external, targets.direction, random_yaw)
    home = self._new_episode(key_episode, new_targets, yaw)
    return self._maybe_demo_start(key_start, home, ~targets.external)

  def _maybe_demo_start(self, key: jax.Array, home: GaitActivationState, allowed: jnp.ndarray
                        ) -> GaitActivationState:
    """``home``, or where ``allowed`` [] with probability ``starts.probability`` a demo start."""
    starts = self._starts
    if starts is None or starts.probability <= 0.0:
      return home
    key_use, key_row, key_episode = jax.random.split(key, 3)
    use = allowed & (jax.random.uniform(key_use) < starts.probability)
    row = jnp.minimum(jnp.searchsorted(starts.cdf, jax.random.uniform(key_row), side="right"), len(starts) - 1)
    return _select(use, self.demo_start(key_episode, row), home)

  def demo_start(self, key: jax.Array, row: jnp.ndarray) -> GaitActivationState:
    """A fresh episode from row ``row`` [] int of ``starts``: its state, observation history and command
    (held for a random interval, then re-sampled as usual), new domain parameters. The hind thighs may touch
    the ground for ``sit_grace_s`` as after a sit (the row may be sitting).

    Raises:
      ValueError: the env has no demo starts.
    """
    if self._starts is None:
      raise ValueError("this gait env was built without demo starts (GaitActivationEnv(..., starts=...))")
    starts = self._starts
    key_domain, key_hold, key_next = jax.random.split(key, 3)
    command = starts.command[row]
    targets = Targets(
        direction=command[0], speed=command[1], height=command[2],
        steps_left=jax.random.randint(key_hold, (), self._interval_steps[0], self._interval_steps[1] + 1),
        external=jnp.zeros((), bool),
    )
    data = mjx.kinematics(self._physics.mjx_model,
                          self._template.replace(qpos=starts.qpos[row], qvel=starts.qvel[row]))
    return self._episode_state(key_domain, key_next, data, targets, starts.proprio_history[row],
                               starts.action_history[row], 0)


def _check_starts(starts: StartStates | None, robot, layout: observations.ObservationLayout) -> StartStates | None:
  if starts is None:
    return None
  n = len(starts)
  expected = {"qpos": (n, robot.model.nq), "qvel": (n, robot.model.nv),
              "proprio_history": (n, layout.history, layout.proprio_state_size),
              "action_history": (n, layout.history, robot.num_joints), "command": (n, COMMAND_SIZE), "cdf": (n,)}
  for name, shape in expected.items():
    got = tuple(np.shape(getattr(starts, name)))
    if got != shape:
      raise ValueError(f"StartStates.{name} must be {list(shape)} for this robot, got {list(got)}")
  if n == 0 or not 0.0 <= starts.probability <= 1.0:
    raise ValueError(f"StartStates needs N >= 1 rows and a probability in [0, 1], got N={n}, "
                     f"probability={starts.probability}")
  return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), starts)
