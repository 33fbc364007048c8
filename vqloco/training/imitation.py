"""Stage-1 training: motion imitation with the VQ encoder/decoder policy (paper Sec. II-B).

:func:`train_imitation` builds the motion library, the env (vqloco.envs.imitation) and the networks, then
runs the host loop (vqloco.training.host_loop) around the jitted PPO iteration of
vqloco.training.imitation_ppo:

* progress bar with ETA (iterations, or seconds for a ``minutes`` budget) and the key metrics;
* metrics to ``run_dir/metrics.csv`` and TensorBoard (``train/``, ``reward/``, ``vq/``, ``eval/``,
  ``termination/``, ``truncation/``, ``episode/`` and ``train/env_steps_per_s``) at step = iteration;
* atomic orbax checkpoints every ``checkpoint_every`` iterations and at the end: the whole ``TrainState``
  (params, optimizer, normaliser, EMA codebook statistics, env states with the sampler scores, PRNG key,
  iteration) plus the run config JSON (vqloco.training.policy_io.RunConfig, with the network kwargs);
* deterministic evaluation (vqloco.training.evaluate, randomization off, every clip once) every
  ``eval_every`` iterations, logged as ``eval/*``.

``resume=True`` restores the latest checkpoint and continues; the jitted iteration is a pure function of
the state, so the result equals an uninterrupted run's (bitwise on CPU). ``train/env_steps_per_s`` counts
only the training iterations (compilation, checkpoints and evaluations are left out).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from vqloco import interrupt
from vqloco import robot as robot_lib
from vqloco.configs import engine
from vqloco.envs import env_config as env_config_lib
from vqloco.envs import imitation as imitation_env
from vqloco.envs import sampler as sampler_lib
from vqloco.motion import clip as clip_lib
from vqloco.learning import sharded_ppo
from vqloco.motion.clip_spec import ClipsArg, clip_sources, resolve_clips  # noqa: F401  (re-exported)
from vqloco.training import checkpoint, evaluate, host_loop, policy_io
from vqloco.training.config import TrainConfig
from vqloco.training.host_loop import SUMMARY_FILE  # noqa: F401  (re-exported)
from vqloco.training.imitation_ppo import make_train
from vqloco.training.policy_io import (  # noqa: F401  (re-exported: the run directory's env)
    abstract_train_state, make_env, make_library, make_physics, read_run_clips,
)
from vqloco.validate import run_dirs

# Keys older configs and command lines gave the training config that the env config now holds (one place:
# the env consumes them); load_configs moves them there.
MOVED_TO_ENV: tuple[str, ...] = ("action_space",)
PROGRESS_KEYS = ("train/episode_return", "episode/normalized_return", "eval/normalized_return",
                 "vq/perplexity", "train/env_steps_per_s")
# A run saved before a training or env option existed ran with its default: resuming it with the default is
# allowed (vqloco.training.checkpoint.config_differences); a non-default value still refuses.
RUN_CONFIG_DEFAULTS = {
    "train": TrainConfig().to_dict(), "env": policy_io.env_config_to_dict(imitation_env.default_config())
}


# ------------------------------------------------------------------------------------- clips and env


def _run_clips(
    run_dir: Path, clips: ClipsArg, resume: bool, robot: str, force: bool = False
) -> tuple[list[clip_lib.MotionClip], tuple[str, ...]]:
  """A resumed run's own clips (``clips.npz``; ``clips`` must name the same sources), else ``clips`` (built-in
  clips retargeted to ``robot``)."""
  if resume and (run_dir / checkpoint.RUN_CONFIG_FILE).is_file():
    saved = policy_io.load_run_config(run_dir)
    if clip_sources(clips) != saved.clip_sources:
      raise ValueError(f"cannot resume {run_dir}: it trained on clips {list(saved.clip_sources)}, "
                       f"got {list(clip_sources(clips))}")
    return read_run_clips(run_dir), saved.clip_sources
  return resolve_clips(clips, robot_lib.make_robot(spec=robot), force)


EVAL_CLIPS_FILE = "eval_clips.npz"  # a run's evaluation clips when they are not its training clips


def _eval_clips(
    run_dir: Path, eval_clips: ClipsArg | None, resume: bool, robot: str, force: bool = False
) -> list[clip_lib.MotionClip] | None:
  """The clips to save as ``eval_clips.npz`` on a new run (None: evaluate on the training clips). A resumed
  run keeps the ones it saved; ``eval_clips`` given then must name the same clips."""
  saved = run_dir / EVAL_CLIPS_FILE
  if resume and (run_dir / checkpoint.RUN_CONFIG_FILE).is_file():
    if eval_clips is not None:
      names = [c.name for c in resolve_clips(eval_clips, robot_lib.make_robot(spec=robot), force)[0]]
      had = [c.name for c in clip_lib.read_clips_file(saved)[0]] if saved.is_file() else None
      if names != had:
        raise ValueError(f"cannot resume {run_dir}: it evaluated on "
                         f"{'its training clips' if had is None else had}, got eval clips {names}")
    return None
  if eval_clips is None:
    return None
  return resolve_clips(eval_clips, robot_lib.make_robot(spec=robot), force)[0]


def load_configs(
    config_file: str | Path | None = None, overrides: Sequence[str] = (), robot: str | None = None
) -> tuple[TrainConfig, imitation_env.ImitationEnvConfig]:
  """(training config, env config) from a JSON or TOML file (or a bundled config's name, e.g. ``stage1_cpu``:
  vqloco.configs) and ``key=value`` overrides.

  The file holds TrainConfig sections and keys (``{"seed": 1, "ppo": {"num_envs": 64}}``) and optionally an
  ``"env"`` section of ImitationEnvConfig fields; overrides starting with ``env.`` go to the env config
  (``env.action_scale=0.5``), the others to the training config (``num_envs=64``, ``vq.beta=0.5``). The keys
  of :data:`MOVED_TO_ENV` (``action_space``), which older configs gave the training config, go to the env.
  ``robot`` (or an ``env.robot`` key of the file or the overrides) picks the robot; its gains and torque
  limits (vqloco.envs.env_config.for_robot) are the defaults the file and the overrides then change.

  Raises:
    FileNotFoundError: no such config file.
    ValueError: unreadable file, unknown keys or bad values (naming the key).
  """
  values = dict(engine.read_config_file(config_file) if config_file is not None else {})
  env_values = dict(values.pop("env", {}))
  for key in MOVED_TO_ENV:
    if key in values:
      env_values.setdefault(key, values.pop(key))
  env_items, train_items = engine.split_overrides(overrides, "env")
  robot = robot or engine.parse_overrides([i for i in env_items if i.split("=", 1)[0].strip() == "robot"]).get(
      "robot", env_values.get("robot"))
  base = imitation_env.default_config()
  env = policy_io.env_config_from_dict(env_values, base if robot is None else env_config_lib.for_robot(base, robot))
  moved = [item for item in train_items if item.split("=", 1)[0].strip() in MOVED_TO_ENV]
  train_items = [item for item in train_items if item not in moved]
  env = engine.with_overrides(env, [item.strip() for item in moved] + env_items, "env")
  if robot is not None and env.robot != robot:
    raise ValueError(f"config env.robot: expected {robot!r} (the robot asked for), got {env.robot!r}")
  return TrainConfig.from_dict(values).with_overrides(train_items), env


def make_run(
    config: TrainConfig, env_config: imitation_env.ImitationEnvConfig, clips: Sequence[clip_lib.MotionClip],
    sources: Sequence[str],
) -> tuple[Any, policy_io.RunConfig]:
  """(the stage-1 networks, the run config) of a run training with ``config`` on ``clips`` in the env of
  ``env_config`` (used as given: it holds the actuation)."""
  nets = policy_io.make_networks(config, env_config)
  run = policy_io.RunConfig(train=config, env=env_config, network_kwargs=nets.kwargs,
                            clip_names=tuple(c.name for c in clips), clip_sources=tuple(sources))
  return nets, run


def _eval_metrics(rows: list[dict[str, Any]], classes: Sequence[str], prefix: str) -> dict[str, float]:
  """``<prefix>/*``: means over clips, the normalized return and success rate per gait class
  (vqloco.training.evaluate.protocol_block), the jump apex error and the depth of the sit clips' held sit."""
  out = {f"{prefix}/{k}": v for k, v in evaluate.mean_metrics(rows).items()}
  block = evaluate.protocol_block(rows, classes)
  for gait, row in block["by_gait"].items():
    out[f"{prefix}/normalized_return_{gait}"] = row["normalized_return"]
    out[f"{prefix}/success_rate_{gait}"] = row["success_rate"]
  if "jump_apex_error_m" in block:
    out[f"{prefix}/jump_apex_error_m"] = block["jump_apex_error_m"]
  for key in ("sit_root_height_m", "sit_height_error_m"):
    if key in block:
      out[f"{prefix}/{key}"] = block[key]
  return out


def _sampler_by_clip_name(saved: dict[str, np.ndarray], fresh: Any, source_names: Sequence[str],
                          new_names: Sequence[str]) -> dict[str, np.ndarray]:
  """The saved sampler's per-clip rows laid out for the clips ``new_names``: a clip the source also trained
  on keeps its scores (found by name), a new one keeps ``fresh``'s (one env's sampler, unseen); the clip
  weights are always the new library's. Start-time bins carry over only when both have the same count."""
  index = np.asarray([list(source_names).index(n) if n in source_names else -1 for n in new_names])
  out = {}
  for name, old in saved.items():
    if not hasattr(fresh, name):
      continue
    new = np.asarray(getattr(fresh, name))
    if name == "clip_weights" or old.shape[1:] != new.shape[1:]:
      out[name] = new
      continue
    rows = old[np.maximum(index, 0)]
    keep = (index >= 0).reshape((-1,) + (1,) * (rows.ndim - 1))
    out[name] = np.where(keep, rows, new).astype(new.dtype)
  return out


def warm_start(fresh: Any, source_run: str | Path, clip_names: Sequence[str] | None = None
               ) -> tuple[Any, int, dict[str, Any]]:
  """``fresh`` (a new run's initial ``TrainState``) with the learner (parameters, optimizer, normaliser, EMA
  statistics, key), the prioritized sampler's per-clip scores (and start-time bin scores when both runs have
  bins; a source without bins leaves the new bins unseen) and the iteration of ``source_run``'s latest
  checkpoint; the envs stay ``fresh``'s (any batch size). Returns (state, iteration, the source's extra
  JSON with its wall time and env steps).

  ``clip_names``: the new run's clips. When they differ from the source's (e.g. a fine-tune on a few of its
  clips), the per-clip scores are carried over by clip name (:func:`_sampler_by_clip_name`); without them
  the clips must be the same ones, in order.

  Raises:
    FileNotFoundError: no such run or checkpoint.
    ValueError: the source's networks, optimizer or clips differ from the new run's (shapes named).
  """
  source_run = Path(source_run)
  saved, _ = checkpoint.load_checkpoint(source_run)
  step = checkpoint.latest_step(source_run)
  learner = policy_io.fill_like(fresh.learner, saved["learner"], f"{source_run} learner")
  sampler = fresh.env_state.sampler
  saved_sampler = jax.tree.map(lambda x: np.asarray(x)[0], saved["env_state"]["sampler"])  # same in every env
  single = jax.tree.map(lambda x: x[0], sampler)
  if clip_names is not None:
    source_names = [c.name for c in read_run_clips(source_run)]
    if list(source_names) != list(clip_names):
      saved_sampler = _sampler_by_clip_name(saved_sampler, single, source_names, clip_names)
  if sampler_lib.has_bins(single) and "bin_return" not in saved_sampler:
    # a source without start-time bins (sampler.start_bins = 1): its per-clip scores carry over, the new
    # bins start as never seen (uniform over bins until their first episodes finish)
    names = [f.name for f in dataclasses.fields(sampler_lib.SamplerState)]
    clips = policy_io.fill_like(sampler_lib.SamplerState(**{n: getattr(single, n) for n in names}), saved_sampler,
                                f"{source_run} sampler (same clips?)")
    restored = single.replace(**{n: getattr(clips, n) for n in names})
  else:
    restored = policy_io.fill_like(single, saved_sampler, f"{source_run} sampler (same clips?)")
  sampler = jax.tree.map(lambda new, old: jnp.broadcast_to(old, new.shape).astype(new.dtype), sampler, restored)
  iteration = int(np.asarray(saved["iteration"]))
  state = fresh.replace(learner=learner, env_state=fresh.env_state.replace(sampler=sampler),
                        iteration=jnp.asarray(iteration, fresh.iteration.dtype))
  extra = checkpoint.load_extra_json(source_run, step) or {}
  return state, iteration, {"walltime_s": float(extra.get("walltime_s", 0.0)),
                            "env_steps": int(extra.get("env_steps", 0)), "warm_start": str(source_run)}


def train_imitation(
    config: TrainConfig,
    *,
    clips: ClipsArg = "builtin",
    run_dir: str | Path,
    iterations: int | None = None,
    minutes: float | None = None,
    resume: bool = False,
    progress: bool = True,
    env_config: imitation_env.ImitationEnvConfig | None = None,
    eval_every: int | None = None,
    eval_randomized_episodes: int = 0,
    init_from: str | Path | None = None,
    force: bool = False,
    stop: interrupt.StopRequest | None = None,
    eval_clips: ClipsArg | None = None,
) -> dict[str, Any]:
  """Trains the stage-1 policy (see module docstring) and returns a run summary. The run directory, the
  device split and the clips are checked before anything is written.

  Args:
    config: training config (``ppo.num_iterations`` is the default budget and the linear-schedule length).
    clips: ``"builtin"``, ``"builtin:walk_*,trot_*"``, clip files / folders, MotionClips, or a list.
    run_dir: the run directory (created; must not hold a run unless ``resume``).
    iterations: stop after this many iterations in total (counting those before a resume).
    minutes: stop after this much wall time in this call (the iteration running then completes).
    resume: continue from the newest intact checkpoint of ``run_dir`` (same config required; damaged newer
      steps are reported and moved aside, vqloco.training.checkpoint.restore_newest_intact); starts afresh
      when the folder holds no checkpoint yet (or no run: the CLI's ``--resume`` refuses that).
    progress: show the progress bar (when stderr is a terminal).
    env_config: env settings, the actuation (action space, scale, PD) included (default: the paper's).
    eval_every: iterations between evaluations (default: ``checkpoint_every``; 0: never).
    eval_randomized_episodes: with ``eval_every``, also evaluate under the evaluation protocol's
      randomization (vqloco.training.evaluate.PROTOCOL_RANDOMIZATION) with this many episodes per clip,
      logged as ``eval_randomized/*`` (0: only the nominal ``eval/*``).
    init_from: a new run starts from this run directory's latest checkpoint (:func:`warm_start`: its
      learner, sampler scores, iteration and wall time; fresh envs), e.g. to continue on another batch size
      or device, or to branch an A/B from a trained run. Ignored when resuming ``run_dir`` itself.
    force: accept clips that fail the plausibility checks (vqloco.validate.motion).
    stop: when set (vqloco.interrupt.stop_on_signals: SIGINT / SIGTERM), training ends at the next
      iteration boundary; the state is saved as usual and the summary names the signal.
    eval_clips: evaluate on these clips instead of the training clips (an A/B of training data ranked on
      the same motions), saved as ``eval_clips.npz`` in the run directory; a resume reuses the saved ones
      (``eval_clips`` given then must name the same clips).

  Returns:
    ``{"run_dir", "iterations", "start_iteration", "env_steps", "walltime_s", "checkpoint_step",
    "metrics": last iteration's metrics, "eval": last evaluation's eval/* metrics or None, "stopped_by":
    the stop signal's name or None}``, also written to ``run_dir/summary.json``.

  Raises:
    FileExistsError: ``run_dir`` holds a run and ``resume`` is False.
    FileNotFoundError: missing clip files.
    ValueError: bad budget, clips, config or device split; a resume with a different config or of a folder
      with a run's files but no config.json.
  """
  iterations, seconds = host_loop.budget(config.ppo.num_iterations, iterations, minutes)
  eval_every = config.checkpoint_every if eval_every is None else eval_every
  if eval_every < 0:
    raise ValueError(f"eval_every must be >= 0, got {eval_every}")
  if eval_randomized_episodes < 0:
    raise ValueError(f"eval_randomized_episodes must be >= 0, got {eval_randomized_episodes}")
  run_dir = Path(run_dir)
  run_dirs.check_training_run_dir(run_dir, resume, run_dirs.STAGE1)
  if init_from is not None:
    run_dirs.check_trained_run(init_from, run_dirs.STAGE1, "--init-from")
  sharded_ppo.select_devices(config.ppo)  # the device split is checked before anything is written
  env_cfg = env_config or imitation_env.default_config()
  clip_list, sources = _run_clips(run_dir, clips, resume, env_cfg.robot, force)
  eval_list = _eval_clips(run_dir, eval_clips, resume, env_cfg.robot, force)
  nets, run = make_run(config, env_cfg, clip_list, sources)

  def write_clips(folder: Path) -> None:
    clip_lib.save_clips(folder / policy_io.CLIPS_FILE, clip_list)
    if eval_list is not None:
      clip_lib.save_clips(folder / EVAL_CLIPS_FILE, eval_list)

  start_step = host_loop.prepare_run_dir(
      run_dir, run.to_dict(), resume, write_clips, defaults=RUN_CONFIG_DEFAULTS,
      upgrade=policy_io.upgrade_run_config,
  )
  # Train on the clips as read back from the run directory, so a resumed run's library is identical.
  env = make_env(read_run_clips(run_dir), env_cfg)
  eval_library = env.library
  if (run_dir / EVAL_CLIPS_FILE).is_file():
    eval_library = make_library(clip_lib.read_clips_file(run_dir / EVAL_CLIPS_FILE)[0], env.physics.robot)
  trainer = make_train(config, env, nets)
  if start_step is None and init_from is not None:
    fresh = trainer.init(jax.random.PRNGKey(config.seed))
    state, start, extra = warm_start(fresh, init_from, [str(n) for n in env.library.names])
    state = host_loop.lay_out_like(state, fresh)
  else:
    state, start, extra = host_loop.initial_state(trainer.init, config.seed, run_dir, start_step is not None,
                                                  run.to_dict(),
                                                  RUN_CONFIG_DEFAULTS, policy_io.upgrade_run_config)
  evaluators = {}  # log prefix -> Evaluator
  if eval_every:
    evaluators["eval"] = evaluate.make_evaluator(eval_library, env_cfg, nets, randomization=False,
                                                 physics=env.physics)
    if eval_randomized_episodes:
      evaluators["eval_randomized"] = evaluate.make_evaluator(
          eval_library, env_cfg, nets, randomization=True, episodes=eval_randomized_episodes,
          physics=env.physics)

  def evaluation(state) -> host_loop.Evaluation:
    """Every evaluator on the state's policy: the metrics of all; the per-clip rows kept for the checkpoint and
    evals.jsonl, ``{"metrics", "blocks": [prefix, ...], "clips": {prefix: {clip: row}}}`` (older records,
    written before 2026-12-22's stop 37, have no ``blocks`` and, with one block, ``clips`` as ``{clip: row}``)."""
    metrics, clips = {}, {}
    for prefix, evaluator in evaluators.items():
      rows = evaluator(state.learner.params, state.learner.normalizer)
      metrics.update(_eval_metrics(rows, evaluator.gait_classes(), prefix))
      clips[prefix] = dict(zip(evaluator.env.library.names, rows))
    return host_loop.Evaluation(metrics, {"metrics": metrics, "blocks": list(clips), "clips": clips})

  loop = host_loop.LoopConfig(
      run_dir=run_dir, run_config=run.to_dict(), steps_per_iteration=config.ppo.num_envs * config.ppo.unroll_length,
      checkpoint_every=config.checkpoint_every, eval_every=eval_every, progress_keys=PROGRESS_KEYS, progress=progress,
  )
  return host_loop.run_training(loop, trainer.step, state, start, extra, iterations, seconds, evaluation,
                                stop=stop, resumed=start_step is not None)
