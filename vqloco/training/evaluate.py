"""Deterministic evaluation of a stage-1 policy: every clip from its first grounded frame to its end.

Each evaluated episode starts clip c at its first grounded frame (t = 0 for every clip whose first frame has a
foot on the floor; :func:`clip_start_times`) in the reference state and runs the deterministic policy (mean
action of the nearest code) until the clip ends (success) or an early termination (a fall: ground contact,
root position / orientation error, obstacle, non-finite physics). Per clip:

* ``normalized_return``: Σ_t r_t / (r_max · T_clip), the env's ``episode/normalized_return`` in [0, 1]
  (T_clip: the clip's control steps, so an early fall scores the steps it missed as 0);
* ``success_rate``: fraction of episodes that reached the clip's end;
* ``joint_rmse_rad``: RMS joint-angle error against the reference over the episode's states, rad;
* ``root_pos_error_m``: mean root position error (world frame), m;
* ``stance_slip_m_s``: mean over the episode's steps of the stance feet's contact-point slip speed
  (vqloco.rewards.foot_slip; 0 at a step with no foot in stance), m/s;
* ``codebook``: per gait of the reference frames, the codes used, their perplexity and the step count;
* ``terminations``: fraction of episodes ended by each early-termination reason.

With domain randomization on, each clip runs ``episodes`` times with different domain parameters and
pushes; with it off the run is deterministic, so each clip runs once.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from vqloco import fileio, networks, rewards, robots
from vqloco.envs import imitation as imitation_env
from vqloco.envs import observations, randomize
from vqloco.motion import labels as labels_lib
from vqloco.motion.clip import GAITS, MotionLibrary
from vqloco.motion import clip_spec
from vqloco.motion.sampling import sample_reference
from vqloco.training import policy_io
from vqloco.validate import outputs, run_dirs

DEFAULT_EPISODES = 4
MAX_EPISODES = 1000  # randomized episodes per clip (the batch holds clips x episodes envs)
MAX_LOOP_SECONDS = 20.0  # a looping clip is evaluated for this long
REASONS = imitation_env.TERMINATION_REASONS
# The evaluation protocol's randomized block: the paper's domain randomization (Sec. II-D) whatever a run
# trained with -- floor friction U(0.9, 2.0) drawn uniformly, torque limits U(16, 20) N m (the robot spec's
# range for another robot: protocol_randomization), pushes of U(0, 10) N for 0.2 s every 2 s -- so that runs are
# compared under one setting.
PROTOCOL_RANDOMIZATION = randomize.RandomizationConfig()
# ... and both blocks score the normalized return on the paper's imitation reward (Peng et al. 2020's scales and
# kernels), whatever reward a run trained on, so that an A/B of a training-reward setting (e.g. a broader pose
# kernel) is ranked on the same measure as its control.
PROTOCOL_REWARD = rewards.ImitationRewardConfig()


def protocol_randomization(robot: str) -> randomize.RandomizationConfig:
  """:data:`PROTOCOL_RANDOMIZATION` for ``robot`` (a registered name): its own torque-limit range."""
  return dataclasses.replace(PROTOCOL_RANDOMIZATION, torque_limit_range=robots.get_spec(robot).torque_limit_range)


def trained_under_protocol(randomization: randomize.RandomizationConfig, robot: str) -> bool:
  """Whether a run that trained with ``randomization`` drew the protocol's randomization
  (:func:`protocol_randomization` for ``robot``; ``enabled`` aside, an evaluation turns it on or off itself)."""
  return dataclasses.replace(randomization, enabled=True) == protocol_randomization(robot)


def protocol_config(config: imitation_env.ImitationEnvConfig) -> imitation_env.ImitationEnvConfig:
  """``config`` under the evaluation protocol: :func:`protocol_randomization` for its robot (used when the
  randomized block is on) and the :data:`PROTOCOL_REWARD` that scores the normalized return."""
  return dataclasses.replace(config, randomization=protocol_randomization(config.robot), reward=PROTOCOL_REWARD)


GAIT_CLASS_ORDER: tuple[str, ...] = ("sit", "run", "walk", "stand")  # after jump, see clip_gait_class
# A reference frame is grounded when its lowest foot-sphere centre is at most this high, m (standing feet's
# centres sit at 0.017-0.025 m). Protocol episodes start at a clip's first grounded frame: the lifelike
# dog_jump_high_002 begins 0.38 s before its first touchdown, mid-leap with the feet 0.46 m up and a root
# that rises without ballistic deceleration (mocap), so every episode from its t = 0 fell onto the first
# apex's obstacle at 0.23 s (measured on checkpoint 15827; benchmarks/RESULTS.md L1).
GROUNDED_FOOT_HEIGHT_M = 0.05
GAIT_CLASS_MIN_FRACTION = 0.15
# A sit clip's held sit: the steps whose reference root is within this of the reference's lowest root, m.
SIT_HOLD_BAND_M = 0.03


@struct.dataclass
class EpisodeResult:
  """The first episode of every evaluation env ([B] leading axis).

  Attributes:
    normalized_return: [B] the env's normalized return of the episode.
    success: [B] bool, the episode ended at the clip's end (or the evaluation horizon), not by a fall.
    length: [B] control steps.
    joint_sq_error: [B] Σ over the episode's states of the mean squared joint error, rad².
    root_pos_error: [B] Σ over the episode's states of the root position error, m.
    stance_slip: [B] Σ over the episode's steps of the mean stance-foot slip speed, m/s.
    reasons: [B, R] bool, the termination reasons (vqloco.envs.imitation.TERMINATION_REASONS) at the end.
    code_counts: [B, G, K] steps each code was chosen while the reference was in each gait.
    root_height: [B, T] root height at each step's start, m (the jump apex metric).
    ref_root_height: [B, T] the reference's root height at each step's start, m.
    alive: [B, T] bool, the first episode had not ended before that step.
  """

  normalized_return: jnp.ndarray
  success: jnp.ndarray
  length: jnp.ndarray
  joint_sq_error: jnp.ndarray
  root_pos_error: jnp.ndarray
  stance_slip: jnp.ndarray
  reasons: jnp.ndarray
  code_counts: jnp.ndarray
  root_height: jnp.ndarray | None = None
  ref_root_height: jnp.ndarray | None = None
  alive: jnp.ndarray | None = None


def clip_start_times(library: MotionLibrary) -> np.ndarray:
  """[C] float32 protocol start time of every clip, s: the time of its first grounded frame (lowest reference
  foot-sphere centre <= :data:`GROUNDED_FOOT_HEIGHT_M`); 0 when the first frame is grounded, or none is."""
  lowest = np.asarray(library.foot_pos[..., 2]).min(axis=-1)  # [N]
  out = np.zeros(library.num_clips, np.float32)
  for c in range(library.num_clips):
    start, num = int(library.start_idx[c]), int(library.num_frames[c])
    grounded = lowest[start : start + num] <= GROUNDED_FOOT_HEIGHT_M
    if grounded.any():
      out[c] = np.float32(int(np.argmax(grounded)) / float(library.fps[c]))
  return out


def clip_steps(library: MotionLibrary, control_dt: float, max_loop_s: float = MAX_LOOP_SECONDS) -> np.ndarray:
  """[C] control steps of an episode started at a clip's first frame (the env's clip-end rule; one from a
  later start has fewer: the env counts them from its start time)."""
  duration = np.asarray(library.duration, np.float64)
  steps = np.maximum(np.floor(duration / control_dt + 1e-4), 1).astype(np.int64)
  return np.where(np.asarray(library.loop), int(math.ceil(max_loop_s / control_dt)), steps)


def make_eval_env(
    library: MotionLibrary,
    config: imitation_env.ImitationEnvConfig,
    randomization: bool,
    physics: Any | None = None,
    friction: float | None = None,
) -> imitation_env.ImitationEnv:
  """The env for evaluation: ``config`` with randomization on/off and episodes as long as the longest clip.

  ``friction`` fixes the floor friction (default: randomized when on, the MJCF floor's when off). With
  randomization off every other parameter stays nominal (the other ranges collapse to their nominal values),
  so ``friction`` = the MJCF floor's value reproduces the plain nominal evaluation.
  """
  rand = config.randomization
  rand = dataclasses.replace(rand, enabled=True) if randomization else rand.disabled()
  if friction is not None:
    rand = dataclasses.replace(rand, friction_range=(float(friction), float(friction)))
    if not randomization:
      limit = float(config.pd.torque_limit)
      rand = dataclasses.replace(
          rand, enabled=True, torque_limit_range=(limit, limit), push_force_range=(0.0, 0.0),
          max_latency_steps=0, trunk_mass_fraction=0.0, pd_gain_fraction=0.0,
      )
  horizon = int(clip_steps(library, config.pd.control_dt).max())
  config = dataclasses.replace(config, randomization=rand, max_episode_steps=horizon)
  return imitation_env.ImitationEnv(library, config, physics)


def reset_to(
    env: imitation_env.ImitationEnv, key: jax.Array, clip_id: jnp.ndarray, clip_time: jnp.ndarray
) -> imitation_env.ImitationState:
  """One env's first state of clip ``clip_id`` at ``clip_time`` s (the env's reset, clip and time forced).

  Uses ``env.reset_to`` when the env provides one; otherwise rebuilds the clip-dependent fields of a
  regular reset (reference state, histories, observation, obstacles, clip-end step count).
  """
  if hasattr(env, "reset_to"):
    return env.reset_to(key, clip_id, clip_time)
  state = env.reset(key)  # domain parameters and keys as a regular reset draws them
  lib, cfg, robot = env.library, env.config, env.physics.robot
  clip_id = jnp.asarray(clip_id, jnp.int32)
  clip_time = jnp.asarray(clip_time, jnp.float32)
  offsets = jnp.asarray((0.0,) + tuple(cfg.future_offsets_s), jnp.float32)
  refs = sample_reference(lib, jnp.broadcast_to(clip_id, offsets.shape), clip_time + offsets)
  ref, future = jax.tree.map(lambda x: x[0], refs), jax.tree.map(lambda x: x[1:], refs)
  data = env.reference_data(ref)
  proprio = jnp.tile(observations.proprio_from_state(robot, data.qpos, data.qvel)[None],
                     (state.proprio_history.shape[0], 1))
  actions = jnp.zeros_like(state.action_history)
  obs = observations.compute_observation(
      robot, data.qpos, data.qvel, future, observations.clip_phase(lib, clip_id, clip_time), proprio,
      actions, randomize.params_vector(state.domain, cfg.pd, robot.torque_scale),
  )
  duration = lib.duration[clip_id]
  steps_left = jnp.maximum(jnp.floor((duration - clip_time) / env.dt + 1e-4), 1.0).astype(jnp.int32)
  loop_steps = jnp.asarray(cfg.max_episode_steps, jnp.int32)  # looping clips end at the step limit
  episode = state.episode.replace(clip_steps=jnp.where(lib.loop[clip_id], loop_steps, steps_left))
  return state.replace(
      pipeline_state=data, obs=obs, clip_id=clip_id, clip_time=clip_time, proprio_history=proprio,
      action_history=actions, obstacles=env.obstacles_at(clip_id, clip_time), episode=episode,
      final_obs=obs,
  )


def make_rollout(
    env: imitation_env.ImitationEnv, nets: networks.VQPolicyNetworks, num_steps: int,
    grounded_start: bool = True,
) -> Callable[[Any, Any, jnp.ndarray, jax.Array], EpisodeResult]:
  """Jitted ``(params, normalizer, clip_ids [B], key) -> EpisodeResult``: one episode per env from its clip's
  protocol start (:func:`clip_start_times`; t = 0 for every clip without ``grounded_start``).

  ``num_steps`` must cover the longest episode (see :func:`clip_steps`); envs whose episode ended keep
  stepping (the env auto-resets) but no longer count.
  """
  lib, robot = env.library, env.physics.robot
  r = robot.root_qpos_adr
  num_gaits, num_codes = len(GAITS), nets.num_codes
  starts = jnp.asarray(clip_start_times(lib) if grounded_start else np.zeros(lib.num_clips, np.float32))

  def run(params, normalizer, clip_ids, key):
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(clip_ids.shape[0]))
    state = jax.vmap(lambda k, c: reset_to(env, k, c, starts[c]))(keys, clip_ids)
    b = clip_ids.shape[0]
    zeros = jnp.zeros(b)
    init = EpisodeResult(
        normalized_return=zeros, success=jnp.zeros(b, bool), length=zeros, joint_sq_error=zeros,
        root_pos_error=zeros, stance_slip=zeros, reasons=jnp.zeros((b, len(REASONS)), bool),
        code_counts=jnp.zeros((b, num_gaits, num_codes), jnp.int32),
    )

    def step(carry, _):
      state, alive, acc = carry
      obs = networks.make_observation(state.obs, nets.observation_sizes[0])
      out = nets.apply(params, normalizer, obs)
      ref = sample_reference(lib, state.clip_id, state.clip_time)
      qpos = state.pipeline_state.qpos
      joint_sq = jnp.mean((qpos[:, robot.joint_qpos_adr] - ref.joint_pos) ** 2, axis=-1)
      root_err = jnp.linalg.norm(qpos[:, r : r + 3] - ref.root_pos, axis=-1)
      nxt = jax.vmap(env.step)(state, out.mean)
      done = nxt.done > 0
      ends = alive & done
      live = alive.astype(jnp.float32)
      reasons = jnp.stack([nxt.metrics[f"termination/{x}"] > 0 for x in REASONS], axis=-1)
      acc = EpisodeResult(
          normalized_return=jnp.where(ends, nxt.metrics["episode/normalized_return"], acc.normalized_return),
          success=jnp.where(ends, nxt.truncation > 0, acc.success),
          length=acc.length + live,
          joint_sq_error=acc.joint_sq_error + live * joint_sq,
          root_pos_error=acc.root_pos_error + live * root_err,
          stance_slip=acc.stance_slip + live * nxt.metrics["env/stance_slip_speed"],
          reasons=jnp.where(ends[:, None], reasons, acc.reasons),
          code_counts=acc.code_counts.at[jnp.arange(b), ref.gait, out.quantized.index].add(
              alive.astype(jnp.int32)),
      )
      return (nxt, alive & ~done, acc), (qpos[:, r + 2], ref.root_pos[:, 2], alive)

    (_, _, acc), (height, ref_height, alive) = jax.lax.scan(
        step, (state, jnp.ones(b, bool), init), None, length=num_steps)
    return acc.replace(root_height=height.T, ref_root_height=ref_height.T, alive=alive.T)

  return jax.jit(run)


# -------------------------------------------------------------------------------------------- summaries


def codebook_usage(counts: np.ndarray) -> dict[str, dict[str, float]]:
  """Per gait with steps: ``{gait: {"steps", "codes_used", "perplexity"}}`` from counts [G, K]."""
  out = {}
  for g, name in enumerate(GAITS):
    row = np.asarray(counts[g], np.float64)
    total = row.sum()
    if total <= 0:
      continue
    p = row[row > 0] / total
    out[name] = {"steps": int(total), "codes_used": int(np.sum(row > 0)),
                 "perplexity": float(np.exp(-np.sum(p * np.log(p))))}
  return out


def clip_gait(library: MotionLibrary, clip: int) -> str:
  """The most frequent gait label of a clip's frames."""
  return GAITS[int(_gait_fractions(library, clip).argmax())]


def _gait_fractions(library: MotionLibrary, clip: int) -> np.ndarray:
  start, num = int(library.start_idx[clip]), int(library.num_frames[clip])
  labels = np.asarray(library.gait[start : start + num])
  return np.bincount(labels, minlength=len(GAITS)) / max(num, 1)


def clip_jump_apex_steps(library: MotionLibrary, clip: int, control_dt: float, start_s: float = 0.0) -> list[int]:
  """Control steps of a clip's reference jump apexes (vqloco.motion.labels.jump_apex_frames of the library's
  root heights), counted from an episode started at ``start_s`` s; apexes before it are left out."""
  start, num = int(library.start_idx[clip]), int(library.num_frames[clip])
  fps = float(library.fps[clip])
  heights = np.asarray(library.root_pos[start : start + num, 2])
  frames = labels_lib.jump_apex_frames(heights, fps)
  steps = [int(round((f / fps - start_s) / control_dt)) for f in frames if f / fps >= start_s]
  return steps


def clip_gait_class(library: MotionLibrary, clip: int, control_dt: float) -> str:
  """The gait class a clip counts toward in the per-gait means: the most dynamic of its gaits that holds
  at least :data:`GAIT_CLASS_MIN_FRACTION` of its frames, in the order jump > sit > run > walk > stand
  (a clip with a detected jump apex is a jump clip). The built-in ``jump_running`` is 65 % walk frames but
  is a jump clip; ``sprint_turns`` is run; the lifelike ``dog_back_002`` (33 % sit) is sit."""
  if clip_jump_apex_steps(library, clip, control_dt):
    return "jump"
  fractions = _gait_fractions(library, clip)
  for gait in GAIT_CLASS_ORDER:
    if fractions[GAITS.index(gait)] >= GAIT_CLASS_MIN_FRACTION:
      return gait
  return GAITS[int(fractions.argmax())]


def summarize(
    result: EpisodeResult, clip_ids: np.ndarray, num_clips: int, control_dt: float,
    apex_steps: Sequence[Sequence[int]] | None = None,
    sit_clips: Sequence[bool] | None = None,
) -> list[dict[str, Any]]:
  """Per clip (index order) means over its episodes of the module docstring's metrics.

  Args:
    result: the rollout's episodes [B].
    clip_ids: [B] clip of every episode.
    num_clips: C.
    control_dt: control step, s.
    apex_steps: per clip, the control steps of its reference jump apexes (:func:`clip_jump_apex_steps`);
      clips with apexes get ``jump_apex_error_m`` (mean |simulated peak − reference apex| over the apexes
      the episodes lived through, NaN when none), ``jump_apexes`` (per episode) and
      ``jump_apexes_reached`` (fraction of apex windows lived through).
    sit_clips: per clip, whether it is a sit clip (gait class sit); those get the depth of the held sit over
      the steps lived through whose reference root is within :data:`SIT_HOLD_BAND_M` of the episode's lowest
      reference root: ``sit_root_height_m`` (the robot's mean root height there), ``sit_ref_root_height_m``
      (the reference's) and ``sit_height_error_m`` (their difference, + = the robot sits too high; NaN when
      no episode lived to the held sit).
  """
  res = jax.tree.map(np.asarray, result)
  rows = []
  for c in range(num_clips):
    m = clip_ids == c
    length = np.maximum(res.length[m], 1.0)
    row = {
        "normalized_return": float(np.mean(res.normalized_return[m])),
        "success_rate": float(np.mean(res.success[m])),
        "joint_rmse_rad": float(np.sqrt(np.sum(res.joint_sq_error[m]) / np.sum(length))),
        "root_pos_error_m": float(np.sum(res.root_pos_error[m]) / np.sum(length)),
        "stance_slip_m_s": float(np.sum(res.stance_slip[m]) / np.sum(length)),
        "episode_length_s": float(np.mean(res.length[m])) * control_dt,
        "episodes": int(np.sum(m)),
        "terminations": {x: float(np.mean(res.reasons[m, i])) for i, x in enumerate(REASONS)},
        "codebook": codebook_usage(res.code_counts[m].sum(axis=0)),
    }
    if apex_steps is not None and apex_steps[c] and res.root_height is not None:
      half = int(round(labels_lib.APEX_HALF_WINDOW_S / control_dt))
      errors = [e["abs_error_m"]
                for i in np.flatnonzero(m)
                for e in labels_lib.apex_errors(res.ref_root_height[i], res.root_height[i], res.alive[i],
                                                apex_steps[c], half)]
      reached = [e for e in errors if np.isfinite(e)]
      row["jump_apex_error_m"] = float(np.mean(reached)) if reached else float("nan")
      row["jump_apexes"] = len(apex_steps[c])
      row["jump_apexes_reached"] = len(reached) / max(len(errors), 1)
    if sit_clips is not None and sit_clips[c] and res.root_height is not None:
      row.update(sit_depth(res.root_height[m], res.ref_root_height[m], res.alive[m]))
    rows.append(row)
  return rows


def sit_depth(root_height: np.ndarray, ref_root_height: np.ndarray, alive: np.ndarray,
              band: float = SIT_HOLD_BAND_M) -> dict[str, float]:
  """The depth of a sit clip's held sit over episodes [E, T] (root heights, m; ``alive`` bool): the means of
  the robot's and the reference's root heights over the alive steps whose reference root is within ``band``
  of its lowest, ``{"sit_root_height_m", "sit_ref_root_height_m", "sit_height_error_m", "sit_steps"}`` (NaN
  heights when no alive step is in the band)."""
  ref = np.asarray(ref_root_height, np.float64)
  held = np.asarray(alive, bool) & (ref <= ref.min(axis=1, keepdims=True) + band)
  if not held.any():
    return {"sit_root_height_m": float("nan"), "sit_ref_root_height_m": float("nan"),
            "sit_height_error_m": float("nan"), "sit_steps": 0}
  sim = float(np.mean(np.asarray(root_height, np.float64)[held]))
  target = float(np.mean(ref[held]))
  return {"sit_root_height_m": sim, "sit_ref_root_height_m": target, "sit_height_error_m": sim - target,
          "sit_steps": int(held.sum())}


def protocol_block(rows: Sequence[dict[str, Any]], gait_classes: Sequence[str]) -> dict[str, Any]:
  """One block of the evaluation protocol: means over clips, per gait class, and the pooled jump apex error.

  Args:
    rows: per-clip metric dicts (:func:`summarize`).
    gait_classes: per clip, its :func:`clip_gait_class`.

  Returns:
    ``{"mean_normalized_return", "mean_success_rate", "by_gait": {class: {"normalized_return",
    "success_rate", "clips"}}, "jump_apex_error_m", "jump_apexes_reached", "sit_root_height_m",
    "sit_height_error_m"}``; the apex numbers are means over the jump clips (weighted by their apexes; NaN /
    absent when no clip has an apex), the sit numbers over the sit clips' held-sit steps (weighted by them;
    absent when no row has them).
  """
  by_gait: dict[str, dict[str, Any]] = {}
  for gait in GAITS:
    members = [r for r, g in zip(rows, gait_classes) if g == gait]
    if members:
      by_gait[gait] = {"normalized_return": float(np.mean([r["normalized_return"] for r in members])),
                       "success_rate": float(np.mean([r["success_rate"] for r in members])),
                       "clips": len(members)}
  out = {"mean_normalized_return": float(np.mean([r["normalized_return"] for r in rows])),
         "mean_success_rate": float(np.mean([r["success_rate"] for r in rows])),
         "by_gait": by_gait}
  jumps = [r for r in rows if "jump_apexes" in r]
  if jumps:
    weights = np.array([r["jump_apexes"] * r["episodes"] * r["jump_apexes_reached"] for r in jumps])
    errors = np.array([r["jump_apex_error_m"] for r in jumps])
    ok = weights > 0
    out["jump_apex_error_m"] = float(np.sum(errors[ok] * weights[ok]) / np.sum(weights[ok])) if ok.any() \
        else float("nan")
    total = sum(r["jump_apexes"] * r["episodes"] for r in jumps)
    out["jump_apexes_reached"] = float(np.sum(weights) / max(total, 1))
  sits = [r for r in rows if r.get("sit_steps")]
  if sits:
    steps = np.array([r["sit_steps"] for r in sits], np.float64)
    for key in ("sit_root_height_m", "sit_height_error_m"):
      out[key] = float(np.sum(np.array([r[key] for r in sits]) * steps) / np.sum(steps))
  return out


def mean_metrics(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
  """Means over clips of the scalar metrics (the ``eval/`` numbers of the training log)."""
  keys = ("normalized_return", "success_rate", "joint_rmse_rad", "root_pos_error_m", "stance_slip_m_s")
  return {k: float(np.mean([r[k] for r in rows])) for k in keys}


@dataclasses.dataclass(frozen=True, eq=False)
class Evaluator:
  """A compiled evaluation of one policy architecture on one env: ``evaluator(params, normalizer)``.

  Attributes:
    env: the evaluation env (see :func:`make_eval_env`).
    clip_ids: [B] clip of every evaluation env (``episodes`` per clip).
    rollout: the jitted rollout (:func:`make_rollout`).
    seed: PRNG seed of the domain parameters and pushes.
    start_times: [C] start time of every clip's episodes, s (:func:`clip_start_times`; None: all 0).
  """

  env: imitation_env.ImitationEnv
  clip_ids: np.ndarray
  rollout: Callable
  seed: int = 0
  start_times: np.ndarray | None = None

  def __call__(self, params: Any, normalizer: Any) -> list[dict[str, Any]]:
    """Per-clip metric dicts (clip index order), each with its episodes' start time ``start_s``."""
    result = self.rollout(params, normalizer, jnp.asarray(self.clip_ids, jnp.int32),
                          jax.random.PRNGKey(self.seed))
    lib = self.env.library
    starts = np.zeros(lib.num_clips, np.float32) if self.start_times is None else self.start_times
    apexes = [clip_jump_apex_steps(lib, c, self.env.dt, float(starts[c])) for c in range(lib.num_clips)]
    sits = [g == "sit" for g in self.gait_classes()]
    rows = summarize(jax.device_get(result), self.clip_ids, lib.num_clips, self.env.dt, apexes, sits)
    for row, start in zip(rows, starts):
      row["start_s"] = float(start)
    return rows

  def gait_classes(self) -> list[str]:
    """Per clip, the gait class it counts toward (:func:`clip_gait_class`)."""
    return [clip_gait_class(self.env.library, c, self.env.dt) for c in range(self.env.library.num_clips)]


def make_evaluator(
    library: MotionLibrary,
    config: imitation_env.ImitationEnvConfig,
    nets: networks.VQPolicyNetworks,
    *,
    randomization: bool,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    physics: Any | None = None,
    friction: float | None = None,
    protocol: bool = True,
    grounded_start: bool = True,
) -> Evaluator:
  """An :class:`Evaluator` of every clip of ``library`` (``episodes`` each; 1 without randomization), at the
  floor ``friction`` if given (:func:`make_eval_env`). With ``protocol`` (the default, :func:`protocol_config`)
  randomization on means :data:`PROTOCOL_RANDOMIZATION` (the paper's ranges) and the normalized return is scored
  on :data:`PROTOCOL_REWARD`, whatever ``config`` trained with; without it, ``config``'s own ranges and reward.
  Episodes start at each clip's first grounded frame (:func:`clip_start_times`), or at t = 0 for
  every clip without ``grounded_start`` (a comparison with rollouts that start there).

  Raises:
    ValueError: ``episodes`` < 1.
  """
  if episodes < 1:
    raise ValueError(f"evaluation episodes must be >= 1, got {episodes}")
  if protocol:
    config = protocol_config(config)
  env = make_eval_env(library, config, randomization, physics, friction)
  count = episodes if randomization else 1
  clip_ids = np.repeat(np.arange(library.num_clips), count)
  rollout = make_rollout(env, nets, env.config.max_episode_steps, grounded_start)
  starts = clip_start_times(library) if grounded_start else np.zeros(library.num_clips, np.float32)
  return Evaluator(env=env, clip_ids=clip_ids, rollout=rollout, seed=seed, start_times=starts)


def randomization_settings(randomization: Sequence[bool]) -> tuple[bool, ...]:
  """The distinct settings of ``randomization`` in order (True: randomized, False: nominal).

  Raises:
    ValueError: none given.
  """
  settings = tuple(dict.fromkeys(bool(r) for r in randomization))
  if not settings:
    raise ValueError("randomization must name at least one setting (True and/or False)")
  return settings


def evaluate_imitation(
    run_dir: str | Path,
    *,
    clips: Any = None,
    episodes: int = DEFAULT_EPISODES,
    randomization: Sequence[bool] = (True, False),
    step: int | None = None,
    seed: int = 0,
    json_path: str | Path | None = None,
    friction: float | None = None,
    force: bool = False,
) -> dict[str, Any]:
  """Evaluates a run's policy on every clip with domain randomization on and/or off. The run, the clips and
  the output path are checked before any rollout.

  Args:
    run_dir: a stage-1 run directory (vqloco.training.imitation.train_imitation).
    clips: clips to evaluate (as ``train_imitation``'s ``clips``); default: the run's own clips.
    episodes: episodes per clip with randomization on (off is deterministic: one episode).
    randomization: which settings to evaluate (True = on, False = off).
    step: checkpoint step (default: the latest).
    seed: PRNG seed of the randomized episodes.
    json_path: also write the result here.
    friction: evaluate at this floor friction (both settings; :func:`make_eval_env`); default: the run's
      randomized range when on, the MJCF floor's value when off.
    force: accept ``clips`` that fail the plausibility checks (vqloco.validate.motion).

  Returns:
    ``{clip name: {"gait", "gait_class", "normalized_return", "success_rate", "joint_rmse_rad",
    "root_pos_error_m", "stance_slip_m_s", "duration_s", "randomization_on": {...}, "randomization_off":
    {...}}, "mean_normalized_return", "mean_success_rate", "summary": {"on"|"off": means},
    "randomized": block, "nominal": block, "jump_apex_error_m", "meta": {...}}``, a block being
    :func:`protocol_block` (means, ``by_gait`` per gait class, jump apex error). The evaluation protocol's
    headline is ``randomized``: randomization on means :data:`PROTOCOL_RANDOMIZATION` (the paper's ranges),
    ``episodes`` per clip; ``nominal`` is the MJCF floor with every randomization off, one episode per clip.
    The per-clip top-level numbers and the ``mean_*`` values are those with randomization off when it was
    evaluated, else on (kept for older readers); ``jump_apex_error_m`` is the randomized block's when it ran.

  Raises:
    FileNotFoundError: no run directory / config / checkpoint / clips.
    ValueError: an empty ``randomization``, bad ``episodes``, or a ``friction`` below the feet's (MuJoCo
      takes the larger of floor and foot friction, so a lower floor value would not act).
  """
  settings = randomization_settings(randomization)
  if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= MAX_EPISODES:
    raise ValueError(f"episodes must be an int in [1, {MAX_EPISODES}], got {episodes!r}")
  if json_path is not None:
    outputs.check_output_file(json_path, "evaluation JSON", (".json",))
  run_dirs.check_trained_run(run_dir, run_dirs.STAGE1)
  policy = policy_io.load_policy(run_dir, step)
  physics = policy_io.make_physics(policy.run.env)
  clip_list = (policy_io.read_run_clips(run_dir) if clips is None
               else clip_spec.resolve_clips(clips, physics.robot, force)[0])
  library = policy_io.make_library(clip_list, physics.robot)
  per_setting, classes, starts = {}, [], None
  for on in settings:
    evaluator = make_evaluator(library, policy.run.env, policy.nets, randomization=on, episodes=episodes,
                               seed=seed, physics=physics, friction=friction)
    per_setting["on" if on else "off"] = evaluator(policy.params, policy.normalizer)
    classes, starts = evaluator.gait_classes(), evaluator.start_times
  headline = "off" if "off" in per_setting else "on"
  out: dict[str, Any] = {}
  for c, name in enumerate(library.names):
    entry = {"gait": clip_gait(library, c), "gait_class": classes[c], "duration_s": float(library.duration[c]),
             "start_s": float(starts[c])}
    entry.update({k: v for k, v in per_setting[headline][c].items()})
    for label, rows in per_setting.items():
      entry[f"randomization_{label}"] = rows[c]
    out[name] = entry
  summary = {label: mean_metrics(rows) for label, rows in per_setting.items()}
  out["mean_normalized_return"] = summary[headline]["normalized_return"]
  out["mean_success_rate"] = summary[headline]["success_rate"]
  out["summary"] = summary
  for label, block in (("on", "randomized"), ("off", "nominal")):
    if label in per_setting:
      out[block] = protocol_block(per_setting[label], classes)
  first = out.get("randomized", out.get("nominal"))
  if "jump_apex_error_m" in first:
    out["jump_apex_error_m"] = first["jump_apex_error_m"]
  out["meta"] = {
      "run_dir": str(run_dir), "step": policy.step, "episodes_randomized": episodes, "seed": seed,
      "headline": f"randomization_{headline}", "clips": list(library.names), "friction": friction,
      "protocol_randomization": dataclasses.asdict(protocol_randomization(policy.run.env.robot)),
      "trained_randomization_is_protocol": trained_under_protocol(policy.run.env.randomization, policy.run.env.robot),
      "protocol_reward": dataclasses.asdict(PROTOCOL_REWARD),
      "trained_reward_is_protocol": policy.run.env.reward == PROTOCOL_REWARD,
  }
  if json_path is not None:
    fileio.write_text_atomic(json_path, json.dumps(json_safe(out), indent=2, allow_nan=False) + "\n")
  return out


def json_safe(value: Any) -> Any:
  """``value`` with every non-finite float replaced by None (strict JSON has no NaN)."""
  if isinstance(value, dict):
    return {k: json_safe(v) for k, v in value.items()}
  if isinstance(value, (list, tuple)):
    return [json_safe(v) for v in value]
  if isinstance(value, float) and not math.isfinite(value):
    return None
  return value


def format_protocol_table(result: dict[str, Any]) -> str:
  """The per-gait-class table of an :func:`evaluate_imitation` result: randomized (the headline) and nominal
  normalized return / success per class, the means, the jump apex error and the held sit's depth."""
  blocks = [b for b in ("randomized", "nominal") if b in result]
  gaits = [g for g in GAITS if any(g in result[b]["by_gait"] for b in blocks)]
  head = f"{'gait class':10s} {'clips':>5s}" + "".join(f" {b + ' return':>17s} {b[:4] + ' success':>12s}"
                                                         for b in blocks)
  lines = [head]
  for g in gaits:
    first = next(result[b]["by_gait"][g] for b in blocks if g in result[b]["by_gait"])
    line = f"{g:10s} {first['clips']:5d}"
    for b in blocks:
      row = result[b]["by_gait"].get(g)
      line += f" {row['normalized_return']:17.3f} {row['success_rate']:12.2f}" if row else " " * 31
    lines.append(line)
  line = f"{'all':10s} {len(result['meta']['clips']):5d}"
  for b in blocks:
    line += f" {result[b]['mean_normalized_return']:17.3f} {result[b]['mean_success_rate']:12.2f}"
  lines.append(line)
  for b in blocks:
    if "jump_apex_error_m" in result[b]:
      lines.append(f"jump apex error ({b}): {result[b]['jump_apex_error_m']:.3f} m over the apexes reached "
                   f"({result[b]['jump_apexes_reached']:.0%} of them)")
  for b in blocks:
    if "sit_root_height_m" in result[b]:
      lines.append(f"held sit ({b}): root {result[b]['sit_root_height_m']:.3f} m, "
                   f"{result[b]['sit_height_error_m']:+.3f} m from the reference's")
  return "\n".join(lines)
