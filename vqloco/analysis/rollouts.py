"""Policy rollouts for codebook analysis: which code a stage-1 policy picks on its clips, and what the frozen
decoder does with a hand-picked code sequence.

* :func:`collect_codes` runs the deterministic policy (mean action of the nearest code) on every clip of a
  run from its first frame, randomization off, in the evaluation env of ``vqloco.training.evaluate``
  (``make_eval_env`` / ``reset_to``), and records per control step the chosen code index and the gait label
  of the reference frame, until the clip ends or the robot falls.
* :func:`rollout_code_sequence` skips the encoder: the decoder gets a given code k_t at every step and the
  robot's own proprioception, from the home pose, in the stage-2 env (``vqloco.envs.gait_activation``,
  the env in which the frozen decoder runs) with randomization and early termination off, so the whole
  sequence plays out; falls are recorded, not acted on.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vqloco import networks
from vqloco.envs import gait_activation as gait_env
from vqloco.envs import imitation as imitation_env
from vqloco.motion import gaits
from vqloco.motion.clip import MotionClip, MotionLibrary
from vqloco.motion.sampling import sample_reference
from vqloco.training import evaluate, imitation, policy_io



@dataclasses.dataclass(frozen=True, eq=False)
class AnalysisRun:
  """A stage-1 run loaded once for analysis.

  Attributes:
    run_dir: the run directory.
    policy: the trained policy (``vqloco.load_policy``).
    clips: the clips the run trained on (``run_dir/clips.npz``).
    library: those clips as a flat-array library.
  """

  run_dir: Path
  policy: policy_io.LoadedPolicy
  clips: tuple[MotionClip, ...]
  library: MotionLibrary

  @property
  def codebook(self) -> np.ndarray:
    """[K, D] the codebook."""
    return np.asarray(self.policy.params["codebook"])

  @property
  def num_codes(self) -> int:
    return self.policy.nets.num_codes

  @property
  def control_dt(self) -> float:
    """Control step, s."""
    return float(self.policy.run.env.pd.control_dt)


def load_analysis_run(run_dir: str | Path, step: int | None = None) -> AnalysisRun:
  """Loads a stage-1 run's policy (latest or ``step`` checkpoint) and clips.

  Raises:
    FileNotFoundError: no run directory, config, checkpoint or clips file.
  """
  policy = policy_io.load_policy(run_dir, step)
  clips = tuple(imitation.read_run_clips(run_dir))
  library = imitation.make_library(clips, imitation.make_physics(policy.run.env).robot)
  return AnalysisRun(run_dir=Path(run_dir), policy=policy, clips=clips, library=library)


def _as_run(run: str | Path | AnalysisRun) -> AnalysisRun:
  return run if isinstance(run, AnalysisRun) else load_analysis_run(run)


class CodeTrace(NamedTuple):
  """Codes chosen on every clip of a run (C clips, T steps, padded past each clip's episode).

  Attributes:
    names: [C] clip names.
    codes: [C, T] int code index per control step.
    gaits: [C, T] int gait label of the reference frame (``GAITS`` order).
    valid: [C, T] bool, the step belongs to the episode (before its clip end or fall).
    control_dt: control step, s.
  """

  names: tuple[str, ...]
  codes: np.ndarray
  gaits: np.ndarray
  valid: np.ndarray
  control_dt: float

  def clip(self, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(codes [T_c], gaits [T_c]) of the episode of clip ``name``.

    Raises:
      ValueError: no clip of that name.
    """
    if name not in self.names:
      raise ValueError(f"no clip {name!r} in the trace; clips: {list(self.names)}")
    c = self.names.index(name)
    return self.codes[c][self.valid[c]], self.gaits[c][self.valid[c]]

  def flat(self) -> tuple[np.ndarray, np.ndarray]:
    """(codes [N], gaits [N]) of all valid steps of all clips."""
    return self.codes[self.valid], self.gaits[self.valid]


def make_code_rollout(
    env: imitation_env.ImitationEnv, nets: networks.VQPolicyNetworks, num_steps: int
) -> Callable[[Any, Any, jnp.ndarray, jax.Array], tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]]:
  """Jitted ``(params, normalizer, clip_ids [B], key) -> (codes, gaits, valid)`` each [num_steps, B]: one
  deterministic episode per env from t = 0 of its clip (``vqloco.training.evaluate.reset_to``)."""

  def run(params, normalizer, clip_ids, key):
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(clip_ids.shape[0]))
    state = jax.vmap(lambda k, c: evaluate.reset_to(env, k, c, jnp.zeros(())))(keys, clip_ids)

    def step(carry, _):
      state, alive = carry
      out = nets.apply(params, normalizer, networks.make_observation(state.obs, nets.observation_sizes[0]))
      gait = sample_reference(env.library, state.clip_id, state.clip_time).gait
      nxt = jax.vmap(env.step)(state, out.mean)
      return (nxt, alive & (nxt.done <= 0)), (out.quantized.index, gait, alive)

    alive = jnp.ones(clip_ids.shape, bool)
    _, outputs = jax.lax.scan(step, (state, alive), None, length=num_steps)
    return outputs

  return jax.jit(run)


def collect_codes(
    run: str | Path | AnalysisRun, max_seconds: float | None = None, seed: int = 0
) -> CodeTrace:
  """Rolls the deterministic policy over every clip of the run (randomization off) and records its codes.

  Args:
    run: a run directory or a loaded :class:`AnalysisRun`.
    max_seconds: cut every episode after this long, s (default: the clip's own length; looping clips
      run ``vqloco.training.evaluate.MAX_LOOP_SECONDS``).
    seed: PRNG seed of the (unused with randomization off) env keys.

  Raises:
    ValueError: a non-positive ``max_seconds``.
  """
  run = _as_run(run)
  if max_seconds is not None and not max_seconds > 0:
    raise ValueError(f"max_seconds must be > 0, got {max_seconds}")
  steps = int(evaluate.clip_steps(run.library, run.control_dt).max())
  if max_seconds is not None:
    steps = min(steps, max(1, int(round(max_seconds / run.control_dt))))
  env, rollout = _code_rollout(run, steps)
  clip_ids = jnp.arange(run.library.num_clips, dtype=jnp.int32)
  codes, gaits, valid = jax.device_get(
      rollout(run.policy.params, run.policy.normalizer, clip_ids, jax.random.PRNGKey(seed)))
  return CodeTrace(names=tuple(run.library.names), codes=np.asarray(codes).T, gaits=np.asarray(gaits).T,
                   valid=np.asarray(valid).T, control_dt=env.dt)


class CodeRollout(NamedTuple):
  """The robot driven by the frozen decoder under a given code sequence (T control steps).

  Attributes:
    codes: [T] the code index fed at every step.
    qpos: [T + 1, nq] MuJoCo positions, the home pose first.
    joint_pos: [T + 1, J] joint angles, rad.
    root_pos: [T + 1, 3] trunk position, world frame, m.
    actions: [T, J] decoder mean actions (policy units, before the env's action scale).
    fallen: [T] bool, the stage-2 fall test (trunk/thigh on the ground or tilt) after each step.
    control_dt: control step, s.
  """

  codes: np.ndarray
  qpos: np.ndarray
  joint_pos: np.ndarray
  root_pos: np.ndarray
  actions: np.ndarray
  fallen: np.ndarray
  control_dt: float


def _same_kind(a: Any, b: Any) -> bool:
  """Values of the same type, or both real numbers (a config's 2 and 2.0 are the same setting)."""
  def is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)

  return (is_number(a) and is_number(b)) or type(a) is type(b)


def decoder_env_config(
    env_config: imitation_env.ImitationEnvConfig, num_steps: int
) -> gait_env.GaitActivationEnvConfig:
  """The stage-2 env config that runs a stage-1 decoder like its training env: every field the two configs
  share with the same type (action space, scale, PD, ...) copied, randomization and early termination off,
  facing world +x, episodes longer than ``num_steps``."""
  default = gait_env.default_gait_config()
  shared = {
      f.name: getattr(env_config, f.name) for f in dataclasses.fields(default)
      if hasattr(env_config, f.name) and _same_kind(getattr(env_config, f.name), getattr(default, f.name))
  }
  config = dataclasses.replace(default, **shared)
  return dataclasses.replace(
      config, randomization=config.randomization.disabled(), max_episode_steps=num_steps + 1,
      termination=dataclasses.replace(config.termination, early_termination=False),
      targets=dataclasses.replace(config.targets, random_initial_heading=False),
  )


def make_decoder_rollout(
    env: gait_env.GaitActivationEnv, nets: networks.VQPolicyNetworks
) -> Callable[[Any, Any, jnp.ndarray, jax.Array], tuple[jnp.ndarray, ...]]:
  """Jitted ``(params, normalizer, codes [T], heading []) -> (qpos [T, nq], actions [T, J], fallen [T])``
  of one env from the home pose (the states *after* each step)."""
  proprio_size, future_size, critic_size = nets.observation_sizes

  def run(params, normalizer, codes, heading):
    # the (unused) stage-2 target; the decoder never sees it
    command = jnp.stack([heading, jnp.zeros(()), jnp.asarray(gaits.WALK_HEIGHT)])
    state = env.reset_external(jax.random.PRNGKey(0), command, heading)
    no_sit = jnp.zeros((), bool)

    def step(state, k):
      proprio = state.obs["state"]
      obs = networks.Observation(proprio, jnp.zeros(future_size), jnp.zeros(critic_size))
      normalized = nets.normalize(normalizer, obs).proprio
      action, _ = nets.decode(params, normalized, networks.lookup_codes(params["codebook"], k))
      nxt = env.step(state, action)
      fallen = jnp.any(jnp.stack(list(env.compute_falls(nxt.pipeline_state, no_sit).values())))
      return nxt, (nxt.pipeline_state.qpos, action, fallen)

    first = state.pipeline_state.qpos
    _, (qpos, actions, fallen) = jax.lax.scan(step, state, codes)
    return jnp.concatenate([first[None], qpos]), actions, fallen

  return jax.jit(run)


def rollout_code_sequence(
    run: str | Path | AnalysisRun, codes: np.ndarray, heading: float = 0.0
) -> CodeRollout:
  """Drives the robot from the home pose with the frozen decoder fed the code ``codes[t]`` at step t.

  Args:
    run: a run directory or a loaded :class:`AnalysisRun`.
    codes: [T] int code indices in [0, K) (e.g. ``np.repeat([3, 17], 30)``: 1 s of each at 30 Hz).
    heading: initial yaw, rad.

  Raises:
    ValueError: ``codes`` empty, not 1-D integers, or out of range.
  """
  run = _as_run(run)
  codes = np.asarray(codes)
  if codes.ndim != 1 or codes.size == 0 or not np.issubdtype(codes.dtype, np.integer):
    raise ValueError(f"codes must be a non-empty 1-D integer array [T], got shape {codes.shape}, "
                     f"dtype {codes.dtype}")
  if codes.min() < 0 or codes.max() >= run.num_codes:
    raise ValueError(f"codes must lie in [0, {run.num_codes}), got range [{codes.min()}, {codes.max()}]")
  env, rollout = _decoder_rollout(run, codes.size)
  qpos, actions, fallen = jax.device_get(rollout(run.policy.params, run.policy.normalizer,
                                                 jnp.asarray(codes, jnp.int32), jnp.float32(heading)))
  robot = env.physics.robot
  qpos = np.asarray(qpos)
  r = robot.root_qpos_adr
  return CodeRollout(codes=codes.astype(np.int64), qpos=qpos, joint_pos=qpos[:, robot.joint_qpos_adr],
                     root_pos=qpos[:, r : r + 3], actions=np.asarray(actions), fallen=np.asarray(fallen),
                     control_dt=env.dt)


# Compiled rollouts are kept per loaded run (by identity) and length, so repeated calls do not recompile.


@functools.lru_cache(maxsize=8)
def _code_rollout(run: AnalysisRun, num_steps: int) -> tuple[imitation_env.ImitationEnv, Callable]:
  config = run.policy.run.env
  env = evaluate.make_eval_env(run.library, config, randomization=False,
                               physics=imitation.make_physics(config))
  return env, make_code_rollout(env, run.policy.nets, num_steps)


@functools.lru_cache(maxsize=8)
def _decoder_rollout(run: AnalysisRun, num_steps: int) -> tuple[gait_env.GaitActivationEnv, Callable]:
  env = gait_env.GaitActivationEnv(decoder_env_config(run.policy.run.env, num_steps))
  return env, make_decoder_rollout(env, run.policy.nets)


def render_rollout(rollout: CodeRollout, width: int = 320, height: int = 240) -> np.ndarray | None:
  """uint8 frames [T + 1, H, W, 3] of a code rollout via ``vqloco.render.render_frames``, or None when that
  module is missing or reports that no offscreen OpenGL backend works here.

  Raises:
    ValueError: from the renderer, e.g. a bad frame size.
  """
  try:
    from vqloco import render  # noqa: PLC0415  (optional: needs an offscreen GL backend)
  except ImportError:
    return None
  unavailable = getattr(render, "RenderingUnavailableError", RuntimeError)
  try:
    return np.asarray(render.render_frames(rollout.qpos, None, width=width, height=height))
  except unavailable:
    return None
