"""Deterministic evaluation of a stage-1 policy: every clip from its first frame to its end.

Each evaluated episode starts clip c at t = 0 in the reference state and runs the deterministic policy
(mean action of the nearest code) until the clip ends (success) or an early termination (a fall: ground
contact, root position / orientation error, obstacle, non-finite physics). Per clip:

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

from vqloco import fileio, networks
from vqloco.envs import imitation as imitation_env
from vqloco.envs import observations, randomize
from vqloco.motion.clip import GAITS, MotionLibrary
from vqloco.motion.sampling import sample_reference
from vqloco.validate import outputs, run_dirs

DEFAULT_EPISODES = 4
MAX_EPISODES = 1000  # randomized episodes per clip (the batch holds clips x episodes envs)
MAX_LOOP_SECONDS = 20.0  # a looping clip is evaluated for this long
REASONS = imitation_env.TERMINATION_REASONS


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
  """

  normalized_return: jnp.ndarray
  success: jnp.ndarray
  length: jnp.ndarray
  joint_sq_error: jnp.ndarray
  root_pos_error: jnp.ndarray
  stance_slip: jnp.ndarray
  reasons: jnp.ndarray
  code_counts: jnp.ndarray


def clip_steps(library: MotionLibrary, control_dt: float, max_loop_s: float = MAX_LOOP_SECONDS) -> np.ndarray:
  """[C] control steps of an episode started at a clip's first frame (the env's clip-end rule)."""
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
                     (observations.HISTORY_STEPS, 1))
  actions = jnp.zeros_like(state.action_history)
  obs = observations.compute_observation(
      robot, data.qpos, data.qvel, future, observations.clip_phase(lib, clip_id, clip_time), proprio,
      actions, randomize.params_vector(state.domain, cfg.pd),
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
    env: imitation_env.ImitationEnv, nets: networks.VQPolicyNetworks, num_steps: int
) -> Callable[[Any, Any, jnp.ndarray, jax.Array], EpisodeResult]:
  """Jitted ``(params, normalizer, clip_ids [B], key) -> EpisodeResult``: one episode per env from t = 0.

  ``num_steps`` must cover the longest episode (see :func:`clip_steps`); envs whose episode ended keep
  stepping (the env auto-resets) but no longer count.
  """
  lib, robot = env.library, env.physics.robot
  r = robot.root_qpos_adr
  num_gaits, num_codes = len(GAITS), nets.num_codes

  def run(params, normalizer, clip_ids, key):
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(clip_ids.shape[0]))
    state = jax.vmap(lambda k, c: reset_to(env, k, c, jnp.zeros(())))(keys, clip_ids)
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
      return (nxt, alive & ~done, acc), None

    (_, _, acc), _ = jax.lax.scan(step, (state, jnp.ones(b, bool), init), None, length=num_steps)
    return acc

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
  start, num = int(library.start_idx[clip]), int(library.num_frames[clip])
  labels = np.asarray(library.gait[start : start + num])
  return GAITS[int(np.bincount(labels, minlength=len(GAITS)).argmax())]


def summarize(
    result: EpisodeResult, clip_ids: np.ndarray, num_clips: int, control_dt: float
) -> list[dict[str, Any]]:
  """Per clip (index order) means over its episodes of the module docstring's metrics.

  Args:
    result: the rollout's episodes [B].
    clip_ids: [B] clip of every episode.
    num_clips: C.
    control_dt: control step, s.
  """
  res = jax.tree.map(np.asarray, result)
  rows = []
  for c in range(num_clips):
    m = clip_ids == c
    length = np.maximum(res.length[m], 1.0)
    rows.append({
        "normalized_return": float(np.mean(res.normalized_return[m])),
        "success_rate": float(np.mean(res.success[m])),
        "joint_rmse_rad": float(np.sqrt(np.sum(res.joint_sq_error[m]) / np.sum(length))),
        "root_pos_error_m": float(np.sum(res.root_pos_error[m]) / np.sum(length)),
        "stance_slip_m_s": float(np.sum(res.stance_slip[m]) / np.sum(length)),
        "episode_length_s": float(np.mean(res.length[m])) * control_dt,
        "episodes": int(np.sum(m)),
        "terminations": {x: float(np.mean(res.reasons[m, i])) for i, x in enumerate(REASONS)},
        "codebook": codebook_usage(res.code_counts[m].sum(axis=0)),
    })
  return rows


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
  """

  env: imitation_env.ImitationEnv
  clip_ids: np.ndarray
  rollout: Callable
  seed: int = 0

  def __call__(self, params: Any, normalizer: Any) -> list[dict[str, Any]]:
    """Per-clip metric dicts (clip index order)."""
    result = self.rollout(params, normalizer, jnp.asarray(self.clip_ids, jnp.int32),
                          jax.random.PRNGKey(self.seed))
    return summarize(jax.device_get(result), self.clip_ids, self.env.library.num_clips, self.env.dt)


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
) -> Evaluator:
  """An :class:`Evaluator` of every clip of ``library`` (``episodes`` each; 1 without randomization), at the
  floor ``friction`` if given (:func:`make_eval_env`).

  Raises:
    ValueError: ``episodes`` < 1.
  """
  if episodes < 1:
    raise ValueError(f"evaluation episodes must be >= 1, got {episodes}")
  env = make_eval_env(library, config, randomization, physics, friction)
  count = episodes if randomization else 1
  clip_ids = np.repeat(np.arange(library.num_clips), count)
  rollout = make_rollout(env, nets, env.config.max_episode_steps)
  return Evaluator(env=env, clip_ids=clip_ids, rollout=rollout, seed=seed)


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
    ``{clip name: {"gait", "normalized_return", "success_rate", "joint_rmse_rad", "root_pos_error_m",
    "stance_slip_m_s", "duration_s", "randomization_on": {...}, "randomization_off": {...}}, "mean_normalized_return",
    "mean_success_rate", "summary": {"on"|"off": means}, "meta": {...}}``. The per-clip top-level numbers
    and the ``mean_*`` values are those with randomization off when it was evaluated, else on.

  Raises:
    FileNotFoundError: no run directory / config / checkpoint / clips.
    ValueError: an empty ``randomization``, bad ``episodes``, or a ``friction`` below the feet's (MuJoCo
      takes the larger of floor and foot friction, so a lower floor value would not act).
  """
  from vqloco.training import imitation, policy_io  # noqa: PLC0415  (imitation imports this module)

  settings = tuple(dict.fromkeys(bool(r) for r in randomization))
  if not settings:
    raise ValueError("randomization must name at least one setting (True and/or False)")
  if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= MAX_EPISODES:
    raise ValueError(f"episodes must be an int in [1, {MAX_EPISODES}], got {episodes!r}")
  if json_path is not None:
    outputs.check_output_file(json_path, "evaluation JSON", (".json",))
  run_dirs.check_trained_run(run_dir, run_dirs.STAGE1)
  clip_list = imitation.read_run_clips(run_dir) if clips is None else imitation.resolve_clips(clips, force)[0]
  policy = policy_io.load_policy(run_dir, step)
  physics = imitation.make_physics(policy.run.env)
  library = imitation.make_library(clip_list, physics.robot)
  per_setting = {}
  for on in settings:
    evaluator = make_evaluator(library, policy.run.env, policy.nets, randomization=on, episodes=episodes,
                               seed=seed, physics=physics, friction=friction)
    per_setting["on" if on else "off"] = evaluator(policy.params, policy.normalizer)
  headline = "off" if "off" in per_setting else "on"
  out: dict[str, Any] = {}
  for c, name in enumerate(library.names):
    entry = {"gait": clip_gait(library, c), "duration_s": float(library.duration[c])}
    entry.update({k: v for k, v in per_setting[headline][c].items()})
    for label, rows in per_setting.items():
      entry[f"randomization_{label}"] = rows[c]
    out[name] = entry
  summary = {label: mean_metrics(rows) for label, rows in per_setting.items()}
  out["mean_normalized_return"] = summary[headline]["normalized_return"]
  out["mean_success_rate"] = summary[headline]["success_rate"]
  out["summary"] = summary
  out["meta"] = {
      "run_dir": str(run_dir), "step": policy.step, "episodes_randomized": episodes, "seed": seed,
      "headline": f"randomization_{headline}", "clips": list(library.names), "friction": friction,
  }
  if json_path is not None:
    fileio.write_text_atomic(json_path, json.dumps(out, indent=2) + "\n")
  return out
