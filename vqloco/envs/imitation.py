"""Stage-1 env: batched MJX motion imitation (paper Sec. II-B) with the Brax env API.

One env step = one control step (1/30 s, ``n_substeps`` PD physics steps, vqloco.envs.base):

1. the policy action (Δq̇ by default; Δq or absolute) is delayed by the env's latency, scaled and turned into
   PD targets; the periodic push and the randomized model (friction, trunk mass) apply;
2. the reference at the new clip time gives the imitation reward table (vqloco.rewards.imitation), each
   scaled term logged as ``reward/<name>``;
3. early termination: trunk or thigh box touching the ground, root position error > 1 m, root orientation
   error > 0.5π, a robot geom touching a jump obstacle (vqloco.envs.obstacles), or non-finite physics;
   reaching the end of a non-looping clip or the episode step limit is a *truncation* (``truncation`` = 1,
   bootstrapped by the learner), never a termination. Each reason is logged as ``termination/<reason>`` or
   ``truncation/<reason>``;
4. a done env is reset inside ``step``, from a fresh key carried in the state: a new clip drawn by the
   prioritized sampler (vqloco.envs.sampler), a uniform start time, new domain parameters. The returned state
   holds the new episode's first observation in ``obs`` and the last one of the finished episode in
   ``final_obs`` (so truncated episodes can be bootstrapped). Do not wrap it in Brax's AutoResetWrapper or
   EpisodeWrapper (they would replay a cached first state and overwrite ``truncation``); VmapWrapper is fine.

Observations are documented in vqloco.envs.observations. The prioritized sampler's statistics live in every
env's state; call :meth:`ImitationEnv.update_sampler` on the batched state between rollouts.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_env
from flax import struct

from vqloco import rewards
from vqloco import robot as robot_lib
from vqloco._runtime import import_mjx
from vqloco.envs import base, env_config, observations
from vqloco.envs import obstacles as obstacles_lib
from vqloco.envs import randomize
from vqloco.envs import sampler as sampler_lib
from vqloco.motion import kinematics as kin
from vqloco.motion import labels as labels_lib
from vqloco.motion.clip import MotionLibrary
from vqloco.motion.sampling import ReferenceState, compute_frame_blend, sample_reference

mjx = import_mjx()

TERMINATION_REASONS: tuple[str, ...] = (
    "ground_contact", "root_position", "root_orientation", "obstacle", "non_finite"
)
TRUNCATION_REASONS: tuple[str, ...] = ("clip_end", "time_limit")
_LOOP_STEPS = 2**30  # "never" for the clip-end step count of looping clips


@dataclasses.dataclass(frozen=True)
class TerminationConfig:
  """Early termination settings.

  Attributes:
    early_termination: the ET switch (off: only non-finite physics ends an episode early).
    ground_contact_eps: a trunk or thigh box whose lowest corner is at most this high touches the ground, m.
    ground_contact_allowance: a touching box does not end the episode while the reference's same box is
      itself within ``eps + allowance`` of the ground, m. The retargeted clips crouch and sit with hind
      thighs at (and through) the ground (dog_back_002: 16 cm), so a blind rule would end the reference's
      own sitting.
    max_root_position_error: root position error that ends the episode, m.
    max_root_angle_error: root orientation error that ends the episode, rad.
  """

  early_termination: bool = True
  ground_contact_eps: float = 0.005
  ground_contact_allowance: float = 0.05
  max_root_position_error: float = 1.0
  max_root_angle_error: float = 0.5 * math.pi


@dataclasses.dataclass(frozen=True)
class ImitationEnvConfig(env_config.RobotEnvConfig):
  """Everything the stage-1 env needs besides the motion library.

  Attributes:
    action_space, action_scale, action_prior_gain, pd, max_episode_steps, randomization: the shared
      settings (vqloco.envs.env_config.RobotEnvConfig).
    future_offsets_s: times of the future targets ahead of the current clip time, s.
    reward, termination, obstacles, sampler: the parts' configs.
    foot_slip: the stance-foot slip shaping term (vqloco.rewards.foot_slip; off by default, the paper's
      reward). It is added to the training reward, never to the normalized imitation return.
  """

  future_offsets_s: tuple[float, ...] = observations.FUTURE_OFFSETS_S
  reward: rewards.ImitationRewardConfig = dataclasses.field(default_factory=rewards.ImitationRewardConfig)
  termination: TerminationConfig = dataclasses.field(default_factory=TerminationConfig)
  obstacles: obstacles_lib.ObstacleConfig = dataclasses.field(default_factory=obstacles_lib.ObstacleConfig)
  sampler: sampler_lib.SamplerConfig = dataclasses.field(default_factory=sampler_lib.SamplerConfig)
  foot_slip: rewards.FootSlipRewardConfig = dataclasses.field(default_factory=rewards.FootSlipRewardConfig)

  def __post_init__(self):
    super().__post_init__()
    if not self.future_offsets_s or any(o < 0 for o in self.future_offsets_s):
      raise ValueError(
          f"ImitationEnvConfig.future_offsets_s must be non-negative, got {self.future_offsets_s}"
      )


def default_config() -> ImitationEnvConfig:
  """The paper's settings."""
  return ImitationEnvConfig()


def eval_config(config: ImitationEnvConfig | None = None) -> ImitationEnvConfig:
  """``config`` (default: the paper's) with every domain randomization off."""
  return (config or default_config()).without_randomization()


@struct.dataclass
class EpisodeStats:
  """Running statistics of the current episode.

  Attributes:
    imitation_return: [] Σ_t r_t / r_max so far.
    length: [] int32 control steps so far.
    clip_steps: [] int32 steps from the start time to the clip's end (huge for looping clips).
  """

  imitation_return: jnp.ndarray
  length: jnp.ndarray
  clip_steps: jnp.ndarray


@struct.dataclass(kw_only=True)
class ImitationState(brax_env.State):
  """Brax env state plus the typed fields of motion imitation (one env; vmap for a batch).

  Attributes:
    key: PRNG key for pushes and resets.
    clip_id: [] int32 clip being imitated.
    clip_time: [] time in the clip of the current sim state, s.
    proprio_history: [3, 2J + 6] proprio states t−2..t.
    action_history: [3, J] policy actions t−3..t−1.
    domain: this episode's randomized parameters.
    obstacles: the jump obstacles near the current clip time ([3K] slots).
    episode: running episode statistics.
    sampler: prioritized-sampler statistics (identical in every env).
    tally: finished episodes per clip since the last :meth:`ImitationEnv.update_sampler`.
    truncation: [] 1.0 when the episode ended by truncation at this step.
    final_obs: the last observation of an episode that ended at this step (= ``obs`` otherwise).
  """

  key: jax.Array
  clip_id: jnp.ndarray
  clip_time: jnp.ndarray
  proprio_history: jnp.ndarray
  action_history: jnp.ndarray
  domain: randomize.DomainParams
  obstacles: obstacles_lib.Obstacles
  episode: EpisodeStats
  sampler: sampler_lib.SamplerState
  tally: sampler_lib.EpisodeTally
  truncation: jnp.ndarray
  final_obs: dict


def metric_names() -> tuple[str, ...]:
  """Names of the per-step metrics in ``State.metrics``."""
  return (
      tuple(f"reward/{n}" for n in rewards.imitation_reward_table(
          rewards.ImitationRewardConfig(), rewards.FootSlipRewardConfig()))
      + ("reward/total", "reward/imitation", "env/stance_slip_speed")
      + tuple(f"termination/{r}" for r in TERMINATION_REASONS)
      + tuple(f"truncation/{r}" for r in TRUNCATION_REASONS)
      + ("episode/done", "episode/normalized_return", "episode/length")
  )


@struct.dataclass
class StepScore:
  """What one control step scored (one env).

  Attributes:
    rewards: ``{name: []}`` every term of the reward table, scaled (logged as ``reward/<name>``).
    imitation_reward: [] the sum of the terms that count toward the normalized imitation return.
    reward: [] the training reward: that plus the shaping terms.
    terminations: ``{reason: bool []}`` early-termination tests (ET switch and non-finite physics applied).
    truncations: ``{reason: bool []}`` the clip-end and time-limit tests at the new clip time.
    future: the future references [K] at the new clip time (for the observation).
    stance_slip_speed: [] the stance feet's mean contact-point slip speed, m/s.
  """

  rewards: dict
  imitation_reward: jnp.ndarray
  reward: jnp.ndarray
  terminations: dict
  truncations: dict
  future: ReferenceState
  stance_slip_speed: jnp.ndarray


def _select(pred: jnp.ndarray, on_true, on_false):
  return jax.tree.map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


class ImitationEnv(base.RobotEnv):
  """The stage-1 motion-imitation env (see module docstring). Pure: ``reset`` and ``step`` jit and vmap."""

  def __init__(
      self,
      library: MotionLibrary,
      config: ImitationEnvConfig | None = None,
      physics: base.Physics | None = None,
      apex_frames: Sequence[np.ndarray] | None = None,
  ):
    """Builds the env.

    Args:
      library: the reference clips.
      config: env settings (default: :func:`default_config`).
      physics: MJX physics (default: the flat-ground scene with ``config.pd``); its PD config must match.
      apex_frames: per clip, jump-apex frame indices for the obstacles (default:
        vqloco.motion.labels.detect_jump_apexes of each clip).
    """
    self._config = config = config or default_config()
    self._physics = physics = base.physics_for(config, physics)
    robot = self._robot = physics.robot
    self._layout = observations.ObservationLayout(robot.num_joints, len(config.future_offsets_s))
    if robot.floor_geom_id is None:
      raise ValueError("the imitation env needs an MJCF with a 'floor' geom (use the scene, not the robot)")
    randomize.check_friction_range(config.randomization, robot)
    if library.robot != robot.spec.name:
      raise ValueError(f"the motion library is for robot {library.robot!r}, the env config for {robot.spec.name!r}")
    self._lib = library
    if apex_frames is None:
      apex_frames = [labels_lib.detect_jump_apexes(library.clip(i)) for i in range(library.num_clips)]
    self._apexes = obstacles_lib.make_apex_table(apex_frames, np.asarray(library.fps))
    self._any_obstacles = config.obstacles.enabled and bool(np.any(np.asarray(self._apexes.valid)))
    self._obstacle_table = obstacles_lib.make_obstacle_table(library, self._apexes, config.obstacles)
    self._sampler0 = sampler_lib.make_sampler_state(library.weights, config.sampler.start_bins)
    self._boxes = np.concatenate([[robot.trunk_geom_id], robot.thigh_geom_ids, robot.calf_geom_ids])
    self._box_half = jnp.asarray(robot.model.geom_size[self._boxes], jnp.float32)
    self._foot_radius = jnp.asarray(robot.model.geom_size[robot.foot_geom_ids, 0], jnp.float32)
    self._nominal_friction = float(robot.model.geom_friction[robot.floor_geom_id, 0])
    heights = obstacles_lib.reference_box_heights(library, robot, self._boxes[:5])
    self._ref_box_low = jnp.asarray(heights, jnp.float32)  # [N, 5] trunk and thighs
    template = mjx.make_data(physics.mjx_model, device=base.local_device())
    self._template = template.replace(time=jnp.zeros((), jnp.float32))
    self._offsets = jnp.asarray((0.0,) + tuple(config.future_offsets_s), jnp.float32)
    self._reward_table = rewards.imitation_reward_table(config.reward, config.foot_slip)
    self._max_imitation_reward = float(sum(t.scale for t in self._reward_table.values() if t.imitation))

  @property
  def config(self) -> ImitationEnvConfig:
    return self._config

  @property
  def library(self) -> MotionLibrary:
    return self._lib

  @property
  def apexes(self) -> obstacles_lib.ApexTable:
    return self._apexes

  @property
  def layout(self) -> observations.ObservationLayout:
    """The named layout of this env's observations."""
    return self._layout

  @property
  def observation_size(self) -> dict[str, tuple[int]]:
    return {"state": (self._layout.policy_size,), "privileged_state": (self._layout.critic_size,)}

  # ----------------------------------------------------------------------------------------- building blocks

  def reference_ground_heights(self, clip_id: jnp.ndarray, clip_time: jnp.ndarray) -> jnp.ndarray:
    """[5] the reference's lowest trunk and thigh corners at ``clip_time`` (interpolated), m."""
    f0, f1, blend, _ = compute_frame_blend(self._lib, clip_id, clip_time)
    return (1.0 - blend) * self._ref_box_low[f0] + blend * self._ref_box_low[f1]

  def reference_data(self, ref: ReferenceState) -> "mjx.Data":
    """MJX data whose state is the reference ``ref`` (one pose), with kinematics computed."""
    robot = self._robot
    r, v = robot.root_qpos_adr, robot.root_qvel_adr
    qpos = self._template.qpos.at[r : r + 3].set(ref.root_pos).at[r + 3 : r + 7].set(ref.root_quat)
    qpos = qpos.at[robot.joint_qpos_adr].set(ref.joint_pos)
    body_ang_vel = kin.quat_rotate_inverse(ref.root_quat, ref.root_ang_vel)
    qvel = self._template.qvel.at[v : v + 3].set(ref.root_lin_vel).at[v + 3 : v + 6].set(body_ang_vel)
    qvel = qvel.at[robot.joint_qvel_adr].set(ref.joint_vel)
    return mjx.kinematics(self._physics.mjx_model, self._template.replace(qpos=qpos, qvel=qvel))

  def obstacles_at(self, clip_id: jnp.ndarray, clip_time: jnp.ndarray) -> obstacles_lib.Obstacles:
    """The jump obstacles of clip ``clip_id`` near ``clip_time``: a per-clip table lookup ([K] slots), or
    placed per cycle ([3K] slots) when the library has looping jump clips (vqloco.envs.obstacles)."""
    if self._obstacle_table is not None:
      return jax.tree.map(lambda x: x[clip_id], self._obstacle_table)
    return obstacles_lib.place_clip_obstacles(
        self._lib, self._apexes, clip_id, clip_time, self._config.obstacles
    )

  def active_obstacles(self, clip_id: jnp.ndarray, clip_time: jnp.ndarray) -> obstacles_lib.Obstacles:
    """:meth:`obstacles_at` with the slots outside ``ObstacleConfig.active_window_s`` of their apex made
    invalid (the obstacles the termination test uses)."""
    obstacles = self.obstacles_at(clip_id, clip_time)
    window = self._config.obstacles.active_window_s
    if window is None:
      return obstacles
    if self._obstacle_table is not None:
      times = self._apexes.time[clip_id]
    else:
      times = obstacles_lib.clip_obstacle_times(self._lib, self._apexes, clip_id, clip_time)
    return obstacles.replace(valid=obstacles.valid & (jnp.abs(times - clip_time) <= window))

  def tracking_features(self, data: "mjx.Data") -> rewards.TrackingFeatures:
    """The robot's reward features from MJX data (kinematics must be current)."""
    robot = self._robot
    r, v = robot.root_qpos_adr, robot.root_qvel_adr
    return rewards.features_from_state(
        data.qpos[robot.joint_qpos_adr], data.qvel[robot.joint_qvel_adr], data.qpos[r : r + 3],
        data.qpos[r + 3 : r + 7], data.qvel[v : v + 3], data.qvel[v + 3 : v + 6],
        data.geom_xpos[robot.foot_geom_ids],
    )

  def compute_tracking(
      self,
      data: "mjx.Data",
      ref: ReferenceState,
      obstacles: obstacles_lib.Obstacles,
      ref_ground_heights: jnp.ndarray,
  ) -> tuple[dict[str, jnp.ndarray], dict[str, jnp.ndarray]]:
    """Unscaled reward terms ``{name: []}`` and early-termination tests ``{reason: bool []}`` (all reasons
    but ``non_finite``) of the sim state ``data`` against the reference ``ref``.

    Args:
      data: MJX data with current kinematics.
      ref: the reference at the same time.
      obstacles: the jump obstacles there (:meth:`obstacles_at`).
      ref_ground_heights: [5] the reference's lowest trunk/thigh corners (:meth:`reference_ground_heights`).
    """
    sim = self.tracking_features(data)
    terms = rewards.compute_imitation_terms(self._config.reward, sim, rewards.features_from_reference(ref))
    return terms, self.compute_termination_flags(data, sim, ref, obstacles, ref_ground_heights)

  def compute_termination_flags(
      self, data: "mjx.Data", sim: rewards.TrackingFeatures, ref: ReferenceState,
      obstacles: obstacles_lib.Obstacles, ref_ground_heights: jnp.ndarray,
  ) -> dict[str, jnp.ndarray]:
    """The early-termination tests ``{reason: bool []}`` (all reasons but ``non_finite``) of the sim state
    ``data`` (its tracking features ``sim``) against the reference ``ref`` (arguments as
    :meth:`compute_tracking`'s)."""
    cfg = self._config.termination
    box_pos, box_rot = data.geom_xpos[self._boxes], data.geom_xmat[self._boxes]
    touching = obstacles_lib.boxes_touch_ground(  # trunk and thighs
        box_pos[:5], box_rot[:5], self._box_half[:5], cfg.ground_contact_eps
    )
    ref_touching = ref_ground_heights <= cfg.ground_contact_eps + cfg.ground_contact_allowance
    obstacle = jnp.zeros((), bool)
    if self._any_obstacles:
      feet = data.geom_xpos[self._robot.foot_geom_ids]
      obstacle = obstacles_lib.robot_touches_obstacles(
          box_pos, box_rot, self._box_half, feet, self._foot_radius, obstacles
      )
    angle = kin.quat_angle_between(sim.root_quat, ref.root_quat)
    return {
        "ground_contact": jnp.any(touching & ~ref_touching),
        "root_position": jnp.linalg.norm(sim.root_pos - ref.root_pos) > cfg.max_root_position_error,
        "root_orientation": angle > cfg.max_root_angle_error,
        "obstacle": obstacle,
    }

  def _observe(
      self,
      data: "mjx.Data",
      future: ReferenceState,
      clip_id: jnp.ndarray,
      clip_time: jnp.ndarray,
      proprio_history: jnp.ndarray,
      action_history: jnp.ndarray,
      domain: randomize.DomainParams,
  ) -> dict[str, jnp.ndarray]:
    return observations.compute_observation(
        self._robot, data.qpos, data.qvel, future, observations.clip_phase(self._lib, clip_id, clip_time),
        proprio_history, action_history, randomize.params_vector(domain, self._config.pd, self._robot.torque_scale),
    )

  def _references(
      self, clip_id: jnp.ndarray, clip_time: jnp.ndarray
  ) -> tuple[ReferenceState, ReferenceState]:
    """(reference now [], future targets [K]) in one batched lookup."""
    refs = sample_reference(self._lib, clip_id, clip_time + self._offsets)
    return jax.tree.map(lambda x: x[0], refs), jax.tree.map(lambda x: x[1:], refs)

  # ----------------------------------------------------------------------------------------- episodes

  def _new_episode(
      self, key: jax.Array, sampler: sampler_lib.SamplerState, tally: sampler_lib.EpisodeTally
  ) -> ImitationState:
    """A fresh episode: prioritized clip, start time (uniform, or by start-time bin priority with
    ``sampler.start_bins`` > 1), new domain parameters."""
    cfg, lib, dt = self._config, self._lib, self.dt
    key_clip, key_time, key_domain, key_next = jax.random.split(key, 4)
    clip_id = sampler_lib.sample_clip(cfg.sampler, sampler, key_clip)
    duration, loop = lib.duration[clip_id], lib.loop[clip_id]
    span = sampler_lib.start_span(duration, loop, dt)
    clip_time = sampler_lib.sample_start_time(cfg.sampler, sampler, clip_id, span, key_time)
    steps_left = jnp.maximum(jnp.floor((duration - clip_time) / dt + 1e-4), 1.0).astype(jnp.int32)
    ref, future = self._references(clip_id, clip_time)
    data = self.reference_data(ref)
    domain = randomize.sample_params(cfg.randomization, cfg.pd, self._nominal_friction, key_domain,
                                     self._robot.torque_scale)
    proprio = jnp.tile(observations.proprio_from_state(self._robot, data.qpos, data.qvel)[None],
                       (self._layout.history, 1))
    actions = jnp.zeros((self._layout.history, self._robot.num_joints))
    obs = self._observe(data, future, clip_id, clip_time, proprio, actions, domain)
    zero = jnp.zeros(())
    return ImitationState(
        pipeline_state=data, obs=obs, reward=zero, done=zero,
        metrics={name: zero for name in metric_names()}, info={"truncation": zero},
        key=key_next, clip_id=clip_id, clip_time=clip_time, proprio_history=proprio,
        action_history=actions, domain=domain, obstacles=self.obstacles_at(clip_id, clip_time),
        episode=EpisodeStats(
            imitation_return=zero, length=jnp.zeros((), jnp.int32),
            clip_steps=jnp.where(loop, _LOOP_STEPS, steps_left),
        ),
        sampler=sampler, tally=tally, truncation=zero, final_obs=obs,
    )

  def reset(self, rng: jax.Array) -> ImitationState:
    """A first episode for one env (vmap over keys for a batch)."""
    return self._new_episode(rng, self._sampler0,
                             sampler_lib.make_tally(self._lib.num_clips, self._config.sampler.start_bins))

  def foot_frames(self, data: "mjx.Data") -> rewards.FootFrames:
    """The foot spheres' centres and rotations in ``data``."""
    feet = self._robot.foot_geom_ids
    return rewards.FootFrames(center=data.geom_xpos[feet], rot=data.geom_xmat[feet])

  def compute_foot_slip(
      self, previous: "mjx.Data", data: "mjx.Data"
  ) -> tuple[dict[str, jnp.ndarray], jnp.ndarray]:
    """Unscaled ``{"reward_foot_slip": []}`` and the mean stance-foot slip speed [] (m/s) of the control step
    from ``previous`` to ``data`` (vqloco.rewards.foot_slip)."""
    before, after = self.foot_frames(previous), self.foot_frames(data)
    return rewards.compute_foot_slip_terms(self._config.foot_slip, before.center, before.rot, after.center,
                                           after.rot, self._foot_radius, self.dt)

  def _score(
      self, previous: "mjx.Data", data: "mjx.Data", clip_id: jnp.ndarray, clip_time: jnp.ndarray,
      episode: EpisodeStats,
  ) -> StepScore:
    """The :class:`StepScore` of the control step from ``previous`` to ``data`` at the new clip time."""
    cfg = self._config
    ref, future = self._references(clip_id, clip_time)
    sim = self.tracking_features(data)
    inputs = rewards.RewardInputs(sim=sim, ref=rewards.features_from_reference(ref),
                                  feet_before=self.foot_frames(previous), feet_after=self.foot_frames(data),
                                  foot_radius=self._foot_radius, dt=self.dt)
    flags = self.compute_termination_flags(data, sim, ref, self.active_obstacles(clip_id, clip_time),
                                           self.reference_ground_heights(clip_id, clip_time))
    finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
    terms, (_, slip_speed) = jax.tree.map(
        lambda x: jnp.where(finite, x, 0.0),
        (rewards.compute_terms(self._reward_table, inputs), self.compute_foot_slip(previous, data)),
    )
    scaled = {name: term.scale * terms[name] for name, term in self._reward_table.items()}
    imitation_reward, reward = rewards.split_reward(self._reward_table, scaled)
    if not cfg.termination.early_termination:
      flags = {reason: jnp.zeros((), bool) for reason in flags}
    flags["non_finite"] = ~finite
    length = episode.length + 1
    ends = {"clip_end": length >= episode.clip_steps, "time_limit": length >= cfg.max_episode_steps}
    return StepScore(rewards=scaled, imitation_reward=imitation_reward, reward=reward, terminations=flags,
                     truncations=ends, future=future, stance_slip_speed=slip_speed)

  def step(self, state: ImitationState, action: jnp.ndarray) -> ImitationState:
    """One control step, with auto-reset of a done env (see module docstring)."""
    cfg = self._config
    key_push, key_reset, key_next = jax.random.split(state.key, 3)
    data, domain = randomize.step_env_physics(self._physics, self._config, state, action, key_push)
    clip_time = state.clip_time + self.dt
    score = self._score(state.pipeline_state, data, state.clip_id, clip_time, state.episode)
    flags, ends, future = score.terminations, score.truncations, score.future
    imitation_reward, reward = score.imitation_reward, score.reward
    terminated = jnp.any(jnp.stack(list(flags.values())))
    truncated = (ends["clip_end"] | ends["time_limit"]) & ~terminated
    done = terminated | truncated
    action_history = observations.push_history(state.action_history, action)
    proprio = observations.push_history(
        state.proprio_history, observations.proprio_from_state(self._robot, data.qpos, data.qvel)
    )
    obs = self._observe(data, future, state.clip_id, clip_time, proprio, action_history, domain)
    obs = jax.tree.map(lambda x: jnp.where(jnp.isfinite(x), x, 0.0), obs)
    episode = state.episode.replace(
        imitation_return=state.episode.imitation_return + imitation_reward / self._max_imitation_reward,
        length=state.episode.length + 1,
    )
    possible = jnp.minimum(episode.clip_steps, cfg.max_episode_steps).astype(jnp.float32)
    normalized_return = episode.imitation_return / possible
    bin_id = None
    if sampler_lib.has_bins(state.tally):  # the episode's start time: now minus the steps it has run
      duration = self._lib.duration[state.clip_id]
      span = sampler_lib.start_span(duration, self._lib.loop[state.clip_id], self.dt)
      start = jnp.mod(clip_time - episode.length * self.dt + 1e-4, jnp.maximum(duration, 1e-6))
      bin_id = sampler_lib.start_bin(start, span, cfg.sampler.start_bins)
    tally = sampler_lib.record_episode(
        state.tally, state.clip_id, normalized_return, episode.imitation_return / episode.length, done, bin_id
    )
    stepped = dict(pipeline_state=data, obs=obs, clip_id=state.clip_id, clip_time=clip_time,
                   proprio_history=proprio, action_history=action_history, domain=domain,
                   obstacles=self.obstacles_at(state.clip_id, clip_time), episode=episode)
    fresh = self._new_episode(key_reset, state.sampler, tally)
    merged = {f: _select(done, getattr(fresh, f), value) for f, value in stepped.items()}
    done_f, trunc_f = done.astype(jnp.float32), truncated.astype(jnp.float32)
    metrics = {f"reward/{n}": v for n, v in score.rewards.items()}
    metrics.update({f"termination/{r}": (f & terminated).astype(jnp.float32) for r, f in flags.items()})
    metrics.update({f"truncation/{r}": (e & truncated).astype(jnp.float32) for r, e in ends.items()})
    metrics.update({"reward/total": reward, "reward/imitation": imitation_reward,
                    "env/stance_slip_speed": score.stance_slip_speed, "episode/done": done_f,
                    "episode/normalized_return": done_f * normalized_return,
                    "episode/length": done_f * episode.length})
    return state.replace(**merged, reward=reward, done=done_f, metrics=metrics,
                         info={"truncation": trunc_f}, key=key_next, tally=tally, truncation=trunc_f,
                         final_obs=obs)

  def teacher_action(self, proprio: jnp.ndarray, future: jnp.ndarray) -> jnp.ndarray:
    """[..., J] the kickstarting teacher (beyond the paper), in policy units: PD tracking of the nearest
    future reference, i.e. the action whose PD targets are q* = q_ref(t + 0.03 s).

    Args:
      proprio: [..., P] raw proprio observation (:attr:`layout`).
      future: [..., F] raw future targets.
    """
    cfg, layout = self._config, self._layout
    q, qd = proprio[..., layout.proprio_field("joint_pos")], proprio[..., layout.proprio_field("joint_vel")]
    q_ref = future[..., layout.future_field("joint_pos", 0)]
    action = robot_lib.compute_hold_action(cfg.action_space, q, qd, q_ref, self.dt)
    if cfg.action_prior_gain:
      home = jnp.asarray(self._robot.home_joint_angles, jnp.float32)
      action = action - cfg.action_prior_gain * robot_lib.compute_hold_action(
          cfg.action_space, q, qd, home, self.dt
      )
    return action / cfg.action_scale

  # ----------------------------------------------------------------------------------------- sampler

  def update_sampler(self, state: ImitationState, axis_name: str | None = None) -> ImitationState:
    """Merges a batch's finished-episode tallies into the sampler statistics (state batched [B]).

    Jittable; call between rollouts. Every env gets the same new statistics and an empty tally. Under
    data parallelism pass the device axis: tallies are summed over it so every device's sampler sees the
    episodes of all devices and the scores stay identical everywhere.
    """
    tally = sampler_lib.merge_tallies(state.tally)
    if axis_name is not None:
      tally = jax.lax.psum(tally, axis_name)
    current = jax.tree.map(lambda x: x[0], state.sampler)
    new = sampler_lib.update_sampler(self._config.sampler, current, tally)
    batch = state.clip_id.shape[0]
    return state.replace(
        sampler=jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), new),
        tally=jax.tree.map(jnp.zeros_like, state.tally),
    )

  def clip_probabilities(self, state: ImitationState) -> jnp.ndarray:
    """[C] current sampling probabilities (from env 0 of a batched state, or an unbatched state)."""
    sampler = state.sampler
    if sampler.normalized_return.ndim == 2:
      sampler = jax.tree.map(lambda x: x[0], sampler)
    return sampler_lib.compute_clip_probabilities(self._config.sampler, sampler)
