"""Recorded rollouts of a stage-1 policy for the paper-study figures: the whole trajectory, not just sums.

vqloco.training.evaluate accumulates per-episode totals; the figures need the time series (joint angles,
root height, per-step reward, the reference's gait) of one episode per env started at a clip's t = 0.
:func:`make_trajectory_rollout` records them with the same env reset (``evaluate.reset_to``) and the same
deterministic policy (mean action of the nearest code). Analysis helpers (per-gait returns, jump apexes,
turn windows, high-frequency power) are plain NumPy on the recorded arrays.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

import vqloco  # noqa: F401  (XLA flags and the compile cache before JAX work)
from vqloco import networks, robots
from vqloco.motion import clip as clip_lib
from vqloco.motion import kinematics as kin
from vqloco.motion import labels as labels_lib
from vqloco.motion.sampling import sample_reference
from vqloco.training import evaluate, imitation

FRONT_LEFT = robots.MAX.joint_names[3:6]  # the Max's front-left leg (the studies use the paper's robot)


class Trajectory(NamedTuple):
  """One recorded episode per env, [T, B] leading axes (T control steps, B envs).

  Attributes:
    time_s: [T, B] clip time of the recorded state (step k: k · dt, the episode started at 0), s.
    joint_pos: [T, B, 12] simulated joint angles, rad.
    ref_joint_pos: [T, B, 12] reference joint angles at ``time_s`` (also after the episode ended), rad.
    root_pos: [T, B, 3] simulated root position (world), m.
    ref_root_pos: [T, B, 3] reference root position, m.
    reward: [T, B] reward of the step leaving the state, divided by r_max (in [0, 1]).
    gait: [T, B] int32 reference gait index (vqloco.motion.clip.GAITS) at the state.
    alive: [T, B] bool, the state belongs to the first episode (no fall and clip not over yet).
    fell: [T, B] bool, the episode ended by early termination on the step leaving the state.
  """

  time_s: Any
  joint_pos: Any
  ref_joint_pos: Any
  root_pos: Any
  ref_root_pos: Any
  reward: Any
  gait: Any
  alive: Any
  fell: Any


def make_trajectory_rollout(
    env: Any, nets: networks.VQPolicyNetworks, num_steps: int
) -> Callable[[Any, Any, jnp.ndarray, jax.Array], Trajectory]:
  """Jitted ``(params, normalizer, clip_ids [B], key) -> Trajectory`` of ``num_steps`` steps.

  Args:
    env: an evaluation env (``vqloco.training.evaluate.make_eval_env``).
    nets: the policy networks.
    num_steps: T, control steps recorded per env.
  """
  lib, robot = env.library, env.physics.robot
  r = robot.root_qpos_adr
  max_reward, dt = env.config.reward.max_reward, env.dt

  def run(params, normalizer, clip_ids, key):
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(clip_ids.shape[0]))
    state = jax.vmap(lambda k, c: evaluate.reset_to(env, k, c, jnp.zeros(())))(keys, clip_ids)

    def step(carry, k):
      state, alive = carry
      out = nets.apply(params, normalizer, networks.make_observation(state.obs, nets.observation_sizes[0]))
      # the env auto-resets a finished episode to a random clip time: time and reference follow the
      # evaluated clip instead, so curves stay aligned after a fall
      time_s = jnp.full(clip_ids.shape, k * dt, jnp.float32)
      ref = sample_reference(lib, clip_ids, time_s)
      qpos = state.pipeline_state.qpos
      nxt = jax.vmap(env.step)(state, out.mean)
      done = nxt.done > 0
      record = Trajectory(
          time_s=time_s, joint_pos=qpos[:, robot.joint_qpos_adr], ref_joint_pos=ref.joint_pos,
          root_pos=qpos[:, r : r + 3], ref_root_pos=ref.root_pos,
          reward=nxt.metrics["reward/imitation"] / max_reward,
          gait=ref.gait.astype(jnp.int32), alive=alive, fell=alive & done & (nxt.truncation <= 0),
      )
      return (nxt, alive & ~done), record

    alive = jnp.ones(clip_ids.shape[0], bool)
    _, traj = jax.lax.scan(step, (state, alive), jnp.arange(num_steps, dtype=jnp.float32))
    return traj

  return jax.jit(run)


class Recorder(NamedTuple):
  """A compiled recorder for one env and policy architecture (see :func:`make_recorder`).

  Attributes:
    env: the evaluation env.
    num_steps: T recorded per episode.
    rollout: the jitted rollout of :func:`make_trajectory_rollout`.
  """

  env: Any
  num_steps: int
  rollout: Callable

  def record(self, policy: Any, clip_ids: Sequence[int], seed: int = 0) -> Trajectory:
    """NumPy :class:`Trajectory` of ``policy`` (a LoadedPolicy) on ``clip_ids`` ([B] library indices)."""
    ids = jnp.asarray(np.asarray(clip_ids, np.int32))
    traj = self.rollout(policy.params, policy.normalizer, ids, jax.random.PRNGKey(seed))
    return jax.tree.map(np.asarray, jax.device_get(traj))


def make_recorder(
    clips: Sequence[clip_lib.MotionClip], env_config: Any, nets: networks.VQPolicyNetworks, *,
    randomization: bool, max_seconds: float | None = None,
) -> Recorder:
  """A :class:`Recorder` over ``clips`` with ``env_config`` (randomization on/off), episodes of the longest
  clip or ``max_seconds``, whichever is shorter.

  Raises:
    ValueError: no clips or a non-positive ``max_seconds``.
  """
  if not clips:
    raise ValueError("make_recorder: expected at least one clip")
  if max_seconds is not None and not max_seconds > 0:
    raise ValueError(f"make_recorder: max_seconds must be > 0, got {max_seconds!r}")
  physics = imitation.make_physics(env_config)
  library = imitation.make_library(list(clips), physics.robot)
  env = evaluate.make_eval_env(library, env_config, randomization, physics)
  steps = int(env.config.max_episode_steps)
  if max_seconds is not None:
    steps = max(1, min(steps, int(round(max_seconds / env.dt))))
  return Recorder(env=env, num_steps=steps, rollout=make_trajectory_rollout(env, nets, steps))


# ------------------------------------------------------------------------------------------- analysis


def joint_indices(names: Sequence[str] = FRONT_LEFT) -> list[int]:
  """Indices of joints ``names`` in the Max spec's joint order (vqloco.robots).

  Raises:
    ValueError: an unknown joint name.
  """
  order = list(robots.MAX.joint_names)
  missing = [n for n in names if n not in order]
  if missing:
    raise ValueError(f"unknown joint names {missing}; expected names from {order}")
  return [order.index(n) for n in names]


def clip_steps(traj: Trajectory, durations_s: Sequence[float], dt: float) -> np.ndarray:
  """[T, B] bool, the recorded step lies within its clip (t < clip duration)."""
  del dt  # the recorded clip time already is the step's time
  return traj.time_s < np.asarray(durations_s, np.float64)[None, :] - 1e-6


def per_gait_return(traj: Trajectory, in_clip: np.ndarray, gaits: Sequence[str]) -> dict[str, float]:
  """Mean normalized reward per reference gait over all clip steps, a fallen episode's steps scoring 0.

  Args:
    traj: the recorded episodes.
    in_clip: [T, B] steps that count (:func:`clip_steps`).
    gaits: names of the gait indices (vqloco.motion.clip.GAITS).

  Returns:
    ``{gait: mean of reward * alive}`` for the gaits with at least one counted step.
  """
  score = np.where(traj.alive, traj.reward, 0.0)
  out = {}
  for g, name in enumerate(gaits):
    mask = in_clip & (traj.gait == g)
    if mask.any():
      out[name] = float(score[mask].mean())
  return out


def masked_rmse(sim: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float:
  """RMS of ``sim - ref`` ([T, ...]) over the steps where ``mask`` ([T]) holds; NaN when none does."""
  mask = np.asarray(mask, bool)
  if not mask.any():
    return float("nan")
  return float(np.sqrt(np.mean((np.asarray(sim)[mask] - np.asarray(ref)[mask]) ** 2)))


def apex_steps(clip: clip_lib.MotionClip, dt: float) -> list[int]:
  """Control steps of the clip's jump apexes (vqloco.motion.labels.detect_jump_apexes)."""
  return [int(round(f / clip.fps / dt)) for f in labels_lib.detect_jump_apexes(clip)]


def turn_windows(
    clip: clip_lib.MotionClip, min_yaw_rate: float = 1.0, min_duration_s: float = 0.3
) -> list[tuple[float, float]]:
  """[(start_s, end_s)] spans where the reference's |yaw rate| exceeds ``min_yaw_rate`` rad/s for at
  least ``min_duration_s`` s (yaw from the root quaternion, unwrapped, central differences)."""
  yaw = np.unwrap(kin.np_yaw_of_quat(clip.root_quat))
  fast = np.abs(np.gradient(yaw) * clip.fps) > min_yaw_rate
  edges = np.flatnonzero(np.diff(np.r_[0, fast.astype(np.int8), 0]))
  spans = [(a / clip.fps, (b - 1) / clip.fps) for a, b in zip(edges[::2], edges[1::2])]
  return [(a, b) for a, b in spans if b - a >= min_duration_s]


def high_frequency_power(signal: np.ndarray, dt: float, cutoff_hz: float = 5.0) -> float:
  """Mean power per sample of ``signal`` ([T], rad) above ``cutoff_hz`` (linear trend removed, Hann
  window, one-sided periodogram; a sine of amplitude a above the cutoff gives a²/2), rad²; 0 for fewer
  than 4 samples."""
  x = np.asarray(signal, np.float64)
  if x.size < 4:
    return 0.0
  t = np.arange(x.size)
  x = x - np.polyval(np.polyfit(t, x, 1), t)
  w = np.hanning(x.size)
  spectrum = np.abs(np.fft.rfft(x * w)) ** 2 / np.sum(w**2)
  freqs = np.fft.rfftfreq(x.size, dt)
  spectrum[(freqs > 0) & (freqs < 0.5 / dt)] *= 2.0  # one-sided: the negative frequencies' share
  return float(np.sum(spectrum[freqs > cutoff_hz]) / x.size)


def mask_dead(values: np.ndarray, alive: np.ndarray) -> np.ndarray:
  """``values`` ([T, B, ...]) as float with NaN where the episode is over (``alive`` [T, B] False)."""
  values = np.asarray(values, np.float64)
  mask = np.asarray(alive, bool).reshape(alive.shape + (1,) * (values.ndim - alive.ndim))
  return np.where(mask, values, np.nan)


def gait_window(
    clip: clip_lib.MotionClip, gait: int, length_s: float, lead_s: float = 0.5
) -> tuple[float, float]:
  """(start_s, end_s): ``length_s`` s starting ``lead_s`` s before the clip's first frame of ``gait``
  (the clip's start when the gait is absent), clamped to the clip."""
  frames = np.flatnonzero(np.asarray(clip.gait) == gait)
  start = max(0.0, (frames[0] / clip.fps if frames.size else 0.0) - lead_s)
  start = min(start, max(0.0, clip.duration - length_s))
  return float(start), float(min(clip.duration, start + length_s))


def robot_joint_name(index: int) -> str:
  """The name of joint ``index`` (the Max spec's joint order)."""
  return robots.MAX.joint_names[index]
