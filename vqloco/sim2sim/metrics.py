"""The training env's own scores of native MuJoCo episodes, computed afterwards from the recorded states.

Each recorded control tick gets MJX kinematics (geom poses) from its qpos, then the env's reward table and
fall tests exactly as in training: stage 1 vqloco.envs.ImitationEnv's step scoring (imitation reward, early
termination, stance slip), stage 2 vqloco.envs.GaitActivationEnv's context reward and falls (with the sit
allowance). An episode ends at its first termination (or a diverged simulation, counted as ``non_finite``),
so the per-clip and Fig. 9 summaries are vqloco.training.evaluate's and vqloco.training.gait_eval's.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from vqloco._runtime import import_mjx
from vqloco.envs import base as env_base
from vqloco.envs import gait_activation as gait_env
from vqloco.envs import imitation as imitation_env
from vqloco.envs.imitation import EpisodeStats
from vqloco.motion.clip import GAITS
from vqloco.motion.sampling import sample_reference
from vqloco.sim2sim.rollout import NativeRecord
from vqloco.training import evaluate, gait_eval

mjx = import_mjx()


def _kinematics(env: Any):
  template = mjx.make_data(env.physics.mjx_model, device=env_base.local_device())

  def run(qpos, qvel):
    return mjx.kinematics(env.physics.mjx_model, template.replace(qpos=qpos, qvel=qvel))

  return run


def make_imitation_scorer(env: imitation_env.ImitationEnv):
  """Jitted ``(qpos [T+1, B, nq], qvel, clip_ids [B]) -> per step [T, B]: reward, flags [R], slip, and per
  state [T, B]: joint squared error, root error, reference gait, reference root height`` (the env's scoring of
  each transition)."""
  kinematics, robot, dt = _kinematics(env), env.physics.robot, env.dt
  r = robot.root_qpos_adr

  def transition(qpos0, qvel0, qpos1, qvel1, clip_id, k):
    previous, data = kinematics(qpos0, qvel0), kinematics(qpos1, qvel1)
    episode = EpisodeStats(imitation_return=jnp.zeros(()), length=k, clip_steps=jnp.asarray(2**30, jnp.int32))
    score = env._score(previous, data, clip_id, (k + 1) * dt, episode)  # noqa: SLF001
    ref = sample_reference(env.library, clip_id, k * dt)  # the state leaving the step, as evaluate counts it
    joint_sq = jnp.mean((qpos0[robot.joint_qpos_adr] - ref.joint_pos) ** 2)
    root_err = jnp.linalg.norm(qpos0[r : r + 3] - ref.root_pos)
    reasons = jnp.stack([score.terminations[x] for x in imitation_env.TERMINATION_REASONS])
    return (score.imitation_reward, reasons, score.stance_slip_speed, joint_sq, root_err, ref.gait,
            ref.root_pos[2])

  per_env = jax.vmap(transition, in_axes=(0, 0, 0, 0, 0, None))

  def run(qpos, qvel, clip_ids):
    qpos, qvel = jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32)
    steps = jnp.arange(qpos.shape[0] - 1, dtype=jnp.int32)
    return jax.lax.map(lambda x: per_env(x[0], x[1], x[2], x[3], clip_ids, x[4]),
                       (qpos[:-1], qvel[:-1], qpos[1:], qvel[1:], steps))

  return jax.jit(run)


def episode_ends(terminated: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """(length [B], terminated_at_end [B] bool) of episodes with per-transition termination flags [T, B] and
  clip lengths ``steps`` [B]: the first terminated transition (1-based) or the clip's end."""
  t = terminated.shape[0]
  live = np.arange(1, t + 1)[:, None] <= steps[None, :]
  hit = terminated & live
  first = np.where(hit.any(axis=0), hit.argmax(axis=0) + 1, steps)
  return first.astype(np.int64), hit.any(axis=0)


def score_clips(env: imitation_env.ImitationEnv, record: NativeRecord, clip_ids: np.ndarray,
                steps: np.ndarray, num_codes: int) -> evaluate.EpisodeResult:
  """The :class:`~vqloco.training.evaluate.EpisodeResult` of native stage-1 episodes (robot b: clip
  ``clip_ids[b]``, ``steps[b]`` control steps)."""
  scorer = make_imitation_scorer(env)
  out = jax.device_get(scorer(record.qpos, record.qvel, jnp.asarray(clip_ids, jnp.int32)))
  reward, reasons, slip, joint_sq, root_err, gait, ref_height = (np.asarray(x) for x in out)
  reasons = reasons.copy()
  reasons[..., imitation_env.TERMINATION_REASONS.index("non_finite")] |= record.failed
  length, fell = episode_ends(reasons.any(axis=-1), steps)
  t, b = reward.shape
  alive = np.arange(t)[:, None] < length[None, :]  # transitions counted (states 0..L-1 leave them)
  max_reward = env.config.reward.max_reward
  counts = np.zeros((b, len(GAITS), num_codes), np.int32)
  for j in range(b):
    np.add.at(counts[j], (gait[alive[:, j], j], record.code[alive[:, j], j]), 1)
  end_reasons = reasons[np.clip(length - 1, 0, t - 1), np.arange(b)] & fell[:, None]
  return evaluate.EpisodeResult(
      normalized_return=np.sum(alive * reward, axis=0) / max_reward / steps, success=~fell,
      length=length.astype(np.float32), joint_sq_error=np.sum(alive * joint_sq, axis=0),
      root_pos_error=np.sum(alive * root_err, axis=0), stance_slip=np.sum(alive * slip, axis=0),
      reasons=end_reasons, code_counts=counts,
      root_height=record.qpos[:-1, :, env.physics.robot.root_qpos_adr + 2].T, ref_root_height=ref_height.T,
      alive=alive.T)


def sit_allowed(heights: np.ndarray, config: gait_env.GaitActivationEnvConfig, dt: float) -> np.ndarray:
  """[T, B] bool: the hind thighs may touch the ground at step k (a sit target now or within the grace
  time), the gait env's rule for commanded heights [T, B]."""
  grace = int(round(config.termination.sit_grace_s / dt))
  is_sit = heights < config.termination.sit_height_threshold
  since = np.full(heights.shape[1], 2**20, np.int64)
  out = np.zeros(heights.shape, bool)
  for k in range(heights.shape[0]):
    since = np.where(is_sit[k], 0, np.minimum(since, 2**20) + 1)
    out[k] = since <= grace
  return out


def make_gait_scorer(env: gait_env.GaitActivationEnv):
  """Jitted ``(qpos [T, B, nq], qvel, commands [T, B, 3], sit_allowed [T, B]) -> (tracking, context reward,
  fell) [T, B]`` of the states after each step under the command of that step."""
  kinematics = _kinematics(env)

  def one(qpos, qvel, command, allowed):
    data = kinematics(qpos, qvel)
    targets = env.external_targets(command)
    terms, metrics = env.compute_context_reward(data, targets)
    falls = env.compute_falls(data, allowed)
    finite = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(qvel))
    fell = (falls["ground_contact"] | falls["tilt"]) & env.config.termination.early_termination
    return (metrics["context/direction_factor"] * metrics["context/speed_factor"],
            terms["reward_context"], fell | ~finite)

  per_env = jax.vmap(one)
  return jax.jit(lambda q, v, c, a: jax.lax.map(lambda x: per_env(*x), (jnp.asarray(q, jnp.float32),
                                                                            jnp.asarray(v, jnp.float32),
                                                                            jnp.asarray(c, jnp.float32), a)))


def score_commands(env: gait_env.GaitActivationEnv, record: NativeRecord, commands: np.ndarray) -> gait_eval.StepRecord:
  """The :class:`~vqloco.training.gait_eval.StepRecord` of native stage-2 episodes under ``commands``."""
  allowed = sit_allowed(np.asarray(commands)[..., 2], env.config, env.dt)
  tracking, reward, fell = (np.asarray(x) for x in jax.device_get(
      make_gait_scorer(env)(record.qpos[1:], record.qvel[1:], commands, jnp.asarray(allowed))))
  alive = np.logical_and.accumulate(~(fell | record.failed), axis=0)
  r, v = env.physics.robot.root_qpos_adr, env.physics.robot.root_qvel_adr
  return gait_eval.StepRecord(velocity=record.qvel[1:, :, v : v + 2], position=record.qpos[1:, :, r : r + 2],
                              height=record.qpos[1:, :, r + 2],
                              tracking=tracking, context_reward=reward, code_index=record.code, alive=alive)
