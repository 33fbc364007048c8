"""Demonstrations for the stage-2 discriminator: (s^p, a) pairs of the trained stage-1 tracker.

:func:`record_demos` rolls the stage-1 policy deterministically (mean action of the nearest code) over its
own motion library in the stage-1 env: every clip starts at its first frame, ``episodes_per_clip`` times
(different domain parameters and pushes when ``randomization`` is on), for up to ``seconds_per_clip`` s or
until the episode ends; with ``starts_per_clip`` = S > 1 also at S − 1 more times spread evenly over the clip
(k / S of its duration), so the later parts of a clip (the jumps after the run-up) are recorded even when the
tracker falls before it gets there. A step (s^p_t, a_t) is kept only while the episode is alive and when it
does not end in a fall (the step that terminates is dropped), so the demos never show falling.

File layout (``.npz``, written atomically by vqloco.fileio.savez_atomic; no pickled objects)::

    proprio     [N, P] float32   s^p_t (raw, unnormalised; P = 126)
    action      [N, A] float32   a_t, the policy's action before the env's action scale (A = 12)
    gait        [N]    int32     gait label of the reference at t (index into ``gait_names``)
    clip_id     [N]    int32     index into ``clip_names``
    clip_names  [C]    str
    gait_names  [G]    str       vqloco.motion.clip.GAITS
    meta        []     str       JSON: stage-1 run, checkpoint step, seconds_per_clip, randomization, ...
    code        [N]    int32     (optional) the stage-1 encoder's code index k_t at t
    context     [N, 6] float32   (optional) s^c_t as the gait env defines it (vqloco.envs.gait_activation):
                                 the robot's heading-frame velocity and root height, and as targets what the
                                 reference does: its mean horizontal velocity over the next
                                 ``TARGET_WINDOW_S`` s, and the height class of what its root does next
                                 (:func:`lookahead_target_height`: sit from before it starts down until just
                                 before it gets up, jump when it rises above a jump's height within
                                 ``JUMP_LOOKAHEAD_S`` s, else walk)
    qpos        [N, nq]  float32 (optional) the robot's configuration at t, root moved to the world origin
    qvel        [N, nv]  float32 (optional) its velocities at t

``code`` and ``context`` label each pair with the code the stage-1 tracker chose and the command that
would ask for that motion; stage 2 can kickstart its context encoder on them (``ppo.teacher_coef`` of
vqloco.training.gait_config). ``qpos`` / ``qvel`` are the sim state behind s^p_t, so a stage-2 episode can
start there (vqloco.envs.gait_activation demo starts, ``demo_start_probability``). Files written before
they existed still load (None).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from vqloco import fileio, paths
from vqloco.envs import gait_activation as gait_env
from vqloco.envs import imitation as imitation_env
from vqloco.motion.clip import MotionLibrary
from vqloco.motion import gaits
from vqloco.motion.gaits import GAIT_TARGET_HEIGHT, GAITS  # noqa: F401  (re-exported)
from vqloco.motion.sampling import sample_reference, sample_root_height
from vqloco.networks import policy as policy_lib
from vqloco.training import evaluate, policy_io
from vqloco.validate import npz as npz_lib
from vqloco.validate import outputs, run_dirs

DEMO_KEYS: tuple[str, ...] = ("proprio", "action", "gait", "clip_id", "clip_names", "gait_names", "meta")
OPTIONAL_DEMO_KEYS: tuple[str, ...] = ("code", "context", "qpos", "qvel")
MAX_RECORDED_STEPS = 2_000_000  # env steps one recording rolls out (the whole rollout is held in memory)
TARGET_WINDOW_S = 0.5  # s: the demo's target velocity is the reference's mean velocity over this window
# The demo's target height class comes from the reference's root height ahead, so the command comes *before*
# the motion it asks for, while the robot is still at rest, as a person's command would: the built-in sit
# descent takes 1.25 s from standing to SIT_BELOW_M, so the sit command starts when the reference will be down
# SIT_LOOKAHEAD_S ahead, and it gives way to walk SIT_RELEASE_S before the reference gets up (the built-in
# clips label the whole sit segment, the standing before it and the rise included, "sit"). The jump command
# covers the crouch, take-off and flight: a rise above JUMP_ABOVE_M within JUMP_LOOKAHEAD_S.
SIT_LOOKAHEAD_S = 1.5  # s
SIT_RELEASE_S = 0.25  # s
JUMP_LOOKAHEAD_S = 0.75  # s
SIT_BELOW_M = gaits.SIT_BELOW  # m: the reference sits when its root is this low (the gait table's boundary)
JUMP_ABOVE_M = gaits.JUMP_ABOVE  # m: a jump when its root rises above this in the window


@dataclasses.dataclass(frozen=True)
class Demos:
  """A loaded demonstrations file (module docstring for the fields' shapes)."""

  proprio: np.ndarray
  action: np.ndarray
  gait: np.ndarray
  clip_id: np.ndarray
  clip_names: tuple[str, ...]
  gait_names: tuple[str, ...]
  meta: dict[str, Any]
  code: np.ndarray | None = None
  context: np.ndarray | None = None
  qpos: np.ndarray | None = None
  qvel: np.ndarray | None = None

  def __len__(self) -> int:
    return int(self.proprio.shape[0])

  def steps_per_gait(self) -> dict[str, int]:
    counts = np.bincount(self.gait, minlength=len(self.gait_names))
    return {name: int(c) for name, c in zip(self.gait_names, counts)}


def lookahead_target_height(ref_heights: jnp.ndarray, dt: float) -> jnp.ndarray:
  """[...] m: the target height class that asks for what the reference does next.

  ``ref_heights`` [..., W] reference root heights every ``dt`` s from now (index 0) to ``SIT_LOOKAHEAD_S``
  ahead, m. Sit (0.1 m) when the reference is below ``SIT_BELOW_M`` at ``SIT_RELEASE_S`` or at
  ``SIT_LOOKAHEAD_S`` ahead (about to sit down, sitting, not yet getting up), else jump (0.5 m) when it rises
  above ``JUMP_ABOVE_M`` within ``JUMP_LOOKAHEAD_S`` (take-off and flight), else the walk/run class (0.3 m:
  standing, walking, running, getting up).
  """
  sit, walk, jump = (GAIT_TARGET_HEIGHT[g] for g in ("sit", "walk", "jump"))
  release, jump_window = round(SIT_RELEASE_S / dt), round(JUMP_LOOKAHEAD_S / dt) + 1
  sitting = (ref_heights[..., release] < SIT_BELOW_M) | (ref_heights[..., -1] < SIT_BELOW_M)
  jumping = jnp.max(ref_heights[..., :jump_window], axis=-1) > JUMP_ABOVE_M
  return jnp.where(sitting, sit, jnp.where(jumping, jump, walk)).astype(jnp.float32)


def target_height_ahead(lib: MotionLibrary, clip_id: jnp.ndarray, time: jnp.ndarray, dt: float) -> jnp.ndarray:
  """[...] m: :func:`lookahead_target_height` of clip ``clip_id`` [...] at ``time`` [...] s, from its root
  height sampled every ``dt`` s over the next ``SIT_LOOKAHEAD_S`` s."""
  offsets = jnp.arange(round(SIT_LOOKAHEAD_S / dt) + 1) * dt  # [W] s
  heights = sample_root_height(lib, clip_id[..., None], time[..., None] + offsets)
  return lookahead_target_height(heights, dt)


def demo_context(
    qpos: jnp.ndarray, qvel: jnp.ndarray, root_qpos_adr: int, root_qvel_adr: int,
    ref_root_now: jnp.ndarray, ref_root_ahead: jnp.ndarray, target_height: jnp.ndarray,
) -> jnp.ndarray:
  """s^c [6] of one demo step: the robot's velocity and height, the reference's motion as the targets.

  Args:
    qpos, qvel: the robot's state.
    root_qpos_adr, root_qvel_adr: where its free joint starts in them.
    ref_root_now, ref_root_ahead: [3] reference root positions now and ``TARGET_WINDOW_S`` s ahead, m.
    target_height: [] the target height class, m (:func:`lookahead_target_height`).
  """
  r, v = root_qpos_adr, root_qvel_adr
  shift = (ref_root_ahead - ref_root_now)[:2] / TARGET_WINDOW_S
  targets = gait_env.Targets(direction=jnp.arctan2(shift[1], shift[0]), speed=jnp.linalg.norm(shift),
                             height=jnp.asarray(target_height, jnp.float32), steps_left=jnp.zeros((), jnp.int32),
                             external=jnp.ones((), bool))
  return gait_env.compute_context(qpos[r + 3 : r + 7], qvel[v : v + 3], qpos[r + 2], targets)


def _make_demo_rollout(env: imitation_env.ImitationEnv, nets: policy_lib.VQPolicyNetworks, num_steps: int):
  """Jitted ``(params, normalizer, clip_ids [B], start_times [B] s, key) -> (proprio [T, B, P], action, gait,
  keep [T, B], code [T, B], context [T, B, 6], qpos [T, B, nq] (root at the origin), qvel [T, B, nv])``."""
  lib, robot = env.library, env.physics.robot
  proprio_size = nets.observation_sizes[0]

  def run(params, normalizer, clip_ids, start_times, key):
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(clip_ids.shape[0]))
    state = jax.vmap(lambda k, c, t: evaluate.reset_to(env, k, c, t))(keys, clip_ids, start_times)

    def step(carry, _):
      state, alive = carry
      obs = policy_lib.make_observation(state.obs, proprio_size)
      out = nets.apply(params, normalizer, obs)
      ref = sample_reference(lib, state.clip_id, state.clip_time)
      ahead = sample_reference(lib, state.clip_id, state.clip_time + TARGET_WINDOW_S)
      data = state.pipeline_state
      context = jax.vmap(demo_context, in_axes=(0, 0, None, None, 0, 0, 0))(
          data.qpos, data.qvel, robot.root_qpos_adr, robot.root_qvel_adr, ref.root_pos, ahead.root_pos,
          target_height_ahead(lib, state.clip_id, state.clip_time, env.dt))
      nxt = jax.vmap(env.step)(state, out.mean)
      done = nxt.done > 0
      fell = done & ~(nxt.truncation > 0)
      qpos = data.qpos.at[:, robot.root_qpos_adr : robot.root_qpos_adr + 2].set(0.0)
      return (nxt, alive & ~done), (obs.proprio, out.mean, ref.gait.astype(jnp.int32), alive & ~fell,
                                    out.quantized.index.astype(jnp.int32), context, qpos, data.qvel)

    _, out = jax.lax.scan(step, (state, jnp.ones(clip_ids.shape, bool)), None, length=num_steps)
    return out

  return jax.jit(run)


def record_demos(
    stage1_run: str | Path,
    out_path: str | Path,
    *,
    seconds_per_clip: float = 10.0,
    randomization: bool = False,
    episodes_per_clip: int = 1,
    seed: int = 0,
    starts_per_clip: int = 1,
) -> dict[str, Any]:
  """Records the stage-1 tracker's (s^p, a) pairs to ``out_path`` (module docstring).

  Args:
    stage1_run: a stage-1 run directory (vqloco.training.imitation.train_imitation).
    out_path: the ``.npz`` to write (atomically).
    seconds_per_clip: longest rollout per episode, s (shorter clips end at their end).
    randomization: domain randomization and pushes on.
    episodes_per_clip: episodes per clip and start time (only useful with randomization).
    seed: PRNG seed of the resets.
    starts_per_clip: S start times per clip, k / S of its duration for k = 0..S−1.

  Returns:
    ``{"path", "pairs", "steps_per_gait", "steps_per_clip"}``.

  Raises:
    FileNotFoundError: no stage-1 run there.
    ValueError: non-positive seconds or episodes, or no step survived.
  """
  if not (np.isfinite(seconds_per_clip) and seconds_per_clip > 0) or episodes_per_clip < 1 or starts_per_clip < 1:
    raise ValueError(f"record_demos needs seconds_per_clip > 0, episodes_per_clip >= 1 and starts_per_clip >= 1, "
                     f"got {seconds_per_clip}, {episodes_per_clip} and {starts_per_clip}")
  outputs.check_output_file(out_path, "demos file")
  run_dirs.check_trained_run(stage1_run, run_dirs.STAGE1, "stage-1 run")
  clips = policy_io.read_run_clips(stage1_run)
  config = policy_io.load_run_config(stage1_run).env
  num_steps = max(1, int(math.ceil(seconds_per_clip / config.pd.control_dt - 1e-6)))
  pairs = num_steps * len(clips) * starts_per_clip * episodes_per_clip
  if pairs > MAX_RECORDED_STEPS:
    raise ValueError(f"record_demos would roll out {pairs:,} steps ({len(clips)} clips x {starts_per_clip} starts x "
                     f"{episodes_per_clip} episodes x {num_steps} steps), more than the {MAX_RECORDED_STEPS:,} it "
                     "holds in memory; lower --seconds-per-clip, --starts-per-clip or --episodes-per-clip")
  policy = policy_io.load_policy(stage1_run)
  env = evaluate.make_eval_env(policy_io.make_library(clips, policy_io.make_physics(config).robot), config,
                               randomization)
  env = imitation_env.ImitationEnv(env.library, dataclasses.replace(env.config, max_episode_steps=num_steps),
                                   env.physics)
  durations = np.asarray([c.root_pos.shape[0] / c.fps for c in clips], np.float32)
  per_clip = starts_per_clip * episodes_per_clip
  clip_ids = np.repeat(np.arange(len(clips), dtype=np.int32), per_clip)
  fractions = np.tile(np.repeat(np.arange(starts_per_clip) / starts_per_clip, episodes_per_clip), len(clips))
  start_times = (durations[clip_ids] * fractions).astype(np.float32)
  rollout = _make_demo_rollout(env, policy.nets, num_steps)
  proprio, action, gait, keep, code, context, qpos, qvel = jax.device_get(
      rollout(policy.params, policy.normalizer, jnp.asarray(clip_ids), jnp.asarray(start_times),
              jax.random.PRNGKey(seed)))
  keep = np.asarray(keep)
  if not keep.any():
    raise ValueError(f"record_demos: the stage-1 policy of {stage1_run} fell at the first step of every clip")
  ids = np.broadcast_to(np.asarray(clip_ids)[None], keep.shape)
  named = str(stage1_run)
  meta = {"stage1_run": named if named.startswith(paths.PRETRAINED_PREFIX) else str(Path(stage1_run).resolve()),
          "stage1_step": policy.step,
          "seconds_per_clip": seconds_per_clip, "randomization": randomization,
          "episodes_per_clip": episodes_per_clip, "starts_per_clip": starts_per_clip, "seed": seed,
          "control_dt": config.pd.control_dt}
  path = fileio.savez_atomic(
      out_path, proprio=np.asarray(proprio)[keep].astype(np.float32),
      action=np.asarray(action)[keep].astype(np.float32), gait=np.asarray(gait)[keep].astype(np.int32),
      clip_id=ids[keep].astype(np.int32), clip_names=np.asarray([c.name for c in clips]),
      gait_names=np.asarray(GAITS), meta=np.asarray(json.dumps(meta)),
      code=np.asarray(code)[keep].astype(np.int32), context=np.asarray(context)[keep].astype(np.float32),
      qpos=np.asarray(qpos)[keep].astype(np.float32), qvel=np.asarray(qvel)[keep].astype(np.float32),
  )
  demos = load_demos(path)
  per_clip = np.bincount(demos.clip_id, minlength=len(clips))
  return {"path": str(path), "pairs": len(demos), "steps_per_gait": demos.steps_per_gait(),
          "steps_per_clip": {c.name: int(n) for c, n in zip(clips, per_clip)}}


def _fail(path: Path, what: str) -> None:
  raise ValueError(f"demos file {path}: {what}")


def load_demos(path: str | Path, proprio_size: int | None = None, action_size: int | None = None) -> Demos:
  """Reads and validates a demos file (module docstring).

  Args:
    path: the ``.npz``.
    proprio_size, action_size: when given, the sizes P and A the file must have.

  Raises:
    FileNotFoundError: no such file.
    ValueError: not an npz, missing keys, wrong shapes or dtypes, non-finite values, labels out of range,
      or sizes other than ``proprio_size`` / ``action_size``; the message names the file and the field.
  """
  path = Path(path)
  arrays = npz_lib.read_npz(path, "demos file")
  files = sorted(arrays)
  arrays = {k: v for k, v in arrays.items() if k in DEMO_KEYS + OPTIONAL_DEMO_KEYS}
  missing = [k for k in DEMO_KEYS if k not in files]
  if missing:
    _fail(path, f"missing array(s) {missing}; it has {files} (write it with record_demos)")
  return _validate(path, arrays, proprio_size, action_size)


def _validate(path: Path, a: dict[str, np.ndarray], proprio_size: int | None, action_size: int | None) -> Demos:
  proprio, action, gait, clip_id = a["proprio"], a["action"], a["gait"], a["clip_id"]
  if proprio.ndim != 2 or proprio.shape[0] == 0:
    _fail(path, f"'proprio' must be [N >= 1, P], got shape {proprio.shape}")
  n = proprio.shape[0]
  if action.ndim != 2 or action.shape[0] != n:
    _fail(path, f"'action' must be [N={n}, A], got shape {action.shape}")
  for name, arr in (("gait", gait), ("clip_id", clip_id)):
    if arr.shape != (n,) or not np.issubdtype(arr.dtype, np.integer):
      _fail(path, f"'{name}' must be an integer array [N={n}], got {arr.dtype} {arr.shape}")
  for name, size in (("proprio", proprio_size), ("action", action_size)):
    if size is not None and a[name].shape[1] != size:
      _fail(path, f"'{name}' has {a[name].shape[1]} columns, the networks expect {size}")
  if not (np.all(np.isfinite(proprio)) and np.all(np.isfinite(action))):
    _fail(path, "'proprio' / 'action' hold non-finite values")
  clip_names, gait_names = tuple(str(x) for x in a["clip_names"]), tuple(str(x) for x in a["gait_names"])
  if np.any(gait < 0) or np.any(gait >= len(gait_names)):
    _fail(path, f"'gait' labels must be in [0, {len(gait_names)}) (gait_names {gait_names})")
  if np.any(clip_id < 0) or np.any(clip_id >= len(clip_names)):
    _fail(path, f"'clip_id' must be in [0, {len(clip_names)}) (clip_names)")
  code, context = a.get("code"), a.get("context")
  if (code is None) != (context is None):
    _fail(path, "has only one of 'code' / 'context'; a file holds both or neither")
  if code is not None:
    if code.shape != (n,) or not np.issubdtype(code.dtype, np.integer) or np.any(code < 0):
      _fail(path, f"'code' must be a non-negative integer array [N={n}], got {code.dtype} {code.shape}")
    if context.shape != (n, gait_env.CONTEXT_SIZE) or not np.all(np.isfinite(context)):
      _fail(path, f"'context' must be finite [N={n}, {gait_env.CONTEXT_SIZE}], got shape {context.shape}")
    code, context = code.astype(np.int32), context.astype(np.float32)
  qpos, qvel = a.get("qpos"), a.get("qvel")
  if (qpos is None) != (qvel is None):
    _fail(path, "has only one of 'qpos' / 'qvel'; a file holds both or neither")
  if qpos is not None:
    for name, arr in (("qpos", qpos), ("qvel", qvel)):
      if arr.ndim != 2 or arr.shape[0] != n or not np.all(np.isfinite(arr)):
        _fail(path, f"'{name}' must be finite [N={n}, {'nq' if name == 'qpos' else 'nv'}], got shape {arr.shape}")
    qpos, qvel = qpos.astype(np.float32), qvel.astype(np.float32)
  try:
    meta = json.loads(str(a["meta"]))
  except json.JSONDecodeError as err:
    raise ValueError(f"demos file {path}: 'meta' is not JSON ({err})") from err
  return Demos(proprio=proprio.astype(np.float32), action=action.astype(np.float32), gait=gait.astype(np.int32),
               clip_id=clip_id.astype(np.int32), clip_names=clip_names, gait_names=gait_names, meta=meta,
               code=code, context=context, qpos=qpos, qvel=qvel)
