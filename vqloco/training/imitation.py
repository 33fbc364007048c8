"""Stage-1 training: motion imitation with the VQ encoder/decoder policy (paper Sec. II-B).

:func:`train_imitation` builds the motion library, the env (vqloco.envs.imitation) and the networks, then
runs a thin host loop around the jitted PPO iteration of vqloco.training.ppo_loop:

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
import fnmatch
import json
import time
from pathlib import Path
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from vqloco import fileio, paths
from vqloco import robot as robot_lib
from vqloco.envs import base
from vqloco.envs import imitation as imitation_env
from vqloco.motion import builtin as builtin_lib
from vqloco.motion import clip as clip_lib
from vqloco.motion import formats
from vqloco.training import checkpoint, evaluate, policy_io
from vqloco.training import logging as logging_lib
from vqloco.training.config import TrainConfig, read_config_file
from vqloco.training.ppo_loop import Trainer, make_train

ClipsArg = str | Path | clip_lib.MotionClip | Sequence[str | Path | clip_lib.MotionClip]
PROGRESS_KEYS = ("train/episode_return", "episode/normalized_return", "eval/normalized_return",
                 "vq/perplexity", "train/env_steps_per_s")
SUMMARY_FILE = "summary.json"
# A run saved before a training or env option existed ran with its default: resuming it with the default is
# allowed (vqloco.training.checkpoint.config_differences); a non-default value still refuses.
RUN_CONFIG_DEFAULTS = {
    "train": TrainConfig().to_dict(), "env": policy_io.env_config_to_dict(imitation_env.default_config())
}


# ------------------------------------------------------------------------------------- clips and env


def _builtin_subset(spec: str) -> list[clip_lib.MotionClip]:
  """``builtin`` or ``builtin:PATTERN,PATTERN`` (fnmatch on clip names, e.g. ``builtin:walk_*,trot_*``)."""
  clips = builtin_lib.builtin_clips()
  if spec == "builtin":
    return clips
  patterns = [p.strip() for p in spec.split(":", 1)[1].split(",") if p.strip()]
  if not patterns:
    raise ValueError(f"clips {spec!r}: expected builtin:PATTERN[,PATTERN...]")
  names = [c.name for c in clips]
  chosen = []
  for pattern in patterns:
    hits = [n for n in names if fnmatch.fnmatchcase(n, pattern)]
    if not hits:
      raise ValueError(f"clips {spec!r}: pattern {pattern!r} matches no built-in clip; they are {names}")
    chosen += [n for n in hits if n not in chosen]
  return [c for c in clips if c.name in chosen]


def resolve_clips(clips: ClipsArg) -> tuple[list[clip_lib.MotionClip], tuple[str, ...]]:
  """(clips, sources) from ``"builtin"``, ``"builtin:walk_*,trot_*"``, clip files / folders, MotionClips,
  or a list mixing them.

  Raises:
    FileNotFoundError: a missing file or folder.
    ValueError: an empty selection, a pattern matching nothing, duplicate names, or a bad file.
  """
  items = [clips] if isinstance(clips, (str, Path, clip_lib.MotionClip)) else list(clips)
  if not items:
    raise ValueError("clips: expected 'builtin', clip files/folders or MotionClips, got an empty list")
  out = []
  for item in items:
    if isinstance(item, clip_lib.MotionClip):
      out.append(item)
    elif str(item) == "builtin" or str(item).startswith("builtin:"):
      out += _builtin_subset(str(item))
    else:
      out += formats.load_clips([item])
  names = [c.name for c in out]
  repeated = sorted({n for n in names if names.count(n) > 1})
  if repeated:
    raise ValueError(f"clips: names must be unique, repeated: {repeated}")
  return out, clip_sources(items)


def clip_sources(clips: ClipsArg) -> tuple[str, ...]:
  """The ``sources`` :func:`resolve_clips` records for ``clips``, without reading any clip."""
  items = [clips] if isinstance(clips, (str, Path, clip_lib.MotionClip)) else list(clips)
  return tuple(
      f"clip:{item.name}" if isinstance(item, clip_lib.MotionClip)
      else str(item) if str(item) == "builtin" or str(item).startswith("builtin:")
      else str(Path(item).resolve())
      for item in items
  )


def _run_clips(
    run_dir: Path, clips: ClipsArg, resume: bool
) -> tuple[list[clip_lib.MotionClip], tuple[str, ...]]:
  """A resumed run's own clips (``clips.npz``; ``clips`` must name the same sources), else ``clips``."""
  if resume and (run_dir / checkpoint.RUN_CONFIG_FILE).is_file():
    saved = policy_io.load_run_config(run_dir)
    if clip_sources(clips) != saved.clip_sources:
      raise ValueError(f"cannot resume {run_dir}: it trained on clips {list(saved.clip_sources)}, "
                       f"got {list(clip_sources(clips))}")
    return read_run_clips(run_dir), saved.clip_sources
  return resolve_clips(clips)


def read_run_clips(run_dir: str | Path) -> list[clip_lib.MotionClip]:
  """The clips a run trained on (``run_dir/clips.npz``; ``run_dir`` may be ``pretrained:NAME``)."""
  path = paths.resolve_run_dir(run_dir) / policy_io.CLIPS_FILE
  if not path.is_file():
    raise FileNotFoundError(f"run clips not found: {path}")
  return clip_lib.read_clips_file(path)[0]


def make_physics(config: imitation_env.ImitationEnvConfig) -> base.Physics:
  """The MJX physics of the flat-ground scene with the env's PD config."""
  return base.make_physics(config.pd)


def make_library(clips: Sequence[clip_lib.MotionClip], robot: robot_lib.RobotModel) -> clip_lib.MotionLibrary:
  """The flat-array library (uniform clip weights)."""
  return clip_lib.MotionLibrary.from_clips(list(clips), robot)


def make_env(
    clips: Sequence[clip_lib.MotionClip], config: imitation_env.ImitationEnvConfig
) -> imitation_env.ImitationEnv:
  """The stage-1 env on ``clips``."""
  physics = make_physics(config)
  return imitation_env.ImitationEnv(make_library(clips, physics.robot), config, physics)


def env_config_for(
    config: TrainConfig, env_config: imitation_env.ImitationEnvConfig | None
) -> imitation_env.ImitationEnvConfig:
  """``env_config`` (default: the paper's) with the training config's action space."""
  return dataclasses.replace(env_config or imitation_env.default_config(), action_space=config.action_space)


def abstract_train_state(train: TrainConfig, env: imitation_env.ImitationEnv, nets: Any) -> Any:
  """Shape/dtype/sharding tree of the run's ``TrainState`` (the checkpoint restore target)."""
  return jax.eval_shape(make_train(train, env, nets).init, jax.random.PRNGKey(0))


def load_configs(
    config_file: str | Path | None = None, overrides: Sequence[str] = ()
) -> tuple[TrainConfig, imitation_env.ImitationEnvConfig]:
  """(training config, env config) from a JSON or TOML file (or a bundled config's name, e.g. ``stage1_cpu``:
  vqloco.configs) and ``key=value`` overrides.

  The file holds TrainConfig sections and keys (``{"seed": 1, "ppo": {"num_envs": 64}}``) and optionally an
  ``"env"`` section of ImitationEnvConfig fields; overrides starting with ``env.`` go to the env config
  (``env.action_scale=0.5``), the others to the training config (``num_envs=64``, ``vq.beta=0.5``).

  Raises:
    FileNotFoundError: no such config file.
    ValueError: unreadable file, unknown keys or bad values (naming the key).
  """
  values = read_config_file(config_file) if config_file is not None else {}
  values = dict(values)
  env_values = values.pop("env", {})
  train = TrainConfig.from_dict(values)
  env = policy_io.env_config_from_dict(env_values)
  env_overrides = [o for o in overrides if o.strip().startswith("env.")]
  train = train.with_overrides([o for o in overrides if not o.strip().startswith("env.")])
  return train, policy_io.with_env_overrides(env, env_overrides)


# ------------------------------------------------------------------------------------------- run state


def _budget(
    config: TrainConfig, iterations: int | None, minutes: float | None
) -> tuple[int | None, float | None]:
  """(iteration cap, seconds cap); neither given: ``ppo.num_iterations`` iterations."""
  if iterations is not None and (isinstance(iterations, bool) or iterations < 1):
    raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
  if minutes is not None and not minutes > 0:
    raise ValueError(f"minutes must be > 0, got {minutes!r}")
  if iterations is None and minutes is None:
    iterations = config.ppo.num_iterations
  return iterations, (None if minutes is None else 60.0 * minutes)


def _scalars(metrics: dict[str, Any]) -> dict[str, float]:
  return {k: float(np.asarray(v)) for k, v in jax.device_get(metrics).items()}


def _eval_metrics(rows: list[dict[str, Any]], classes: Sequence[str], prefix: str) -> dict[str, float]:
  """``<prefix>/*``: means over clips, the normalized return and success rate per gait class
  (vqloco.training.evaluate.protocol_block) and the jump apex error."""
  out = {f"{prefix}/{k}": v for k, v in evaluate.mean_metrics(rows).items()}
  block = evaluate.protocol_block(rows, classes)
  for gait, row in block["by_gait"].items():
    out[f"{prefix}/normalized_return_{gait}"] = row["normalized_return"]
    out[f"{prefix}/success_rate_{gait}"] = row["success_rate"]
  if "jump_apex_error_m" in block:
    out[f"{prefix}/jump_apex_error_m"] = block["jump_apex_error_m"]
  return out


class _Loop:
  """The host loop's bookkeeping: logger, checkpointer, progress bar, throughput and evaluation."""

  def __init__(self, run_dir: Path, run: policy_io.RunConfig, trainer: Trainer, start: int,
               extra: dict[str, Any] | None, evaluator, progress: bool, total: int, unit: str):
    self.run_dir, self.run, self.trainer, self.evaluator = run_dir, run, trainer, evaluator
    ppo = run.train.ppo
    self.steps_per_iteration = ppo.num_envs * ppo.unroll_length
    extra = extra or {}
    # a warm start (warm_start) continues another run's count of env steps at another batch size
    self.env_step_offset = int(extra.get("env_steps", start * self.steps_per_iteration)) \
        - start * self.steps_per_iteration
    self.meter = logging_lib.ThroughputMeter(env_steps=self.env_steps(start),
                                             walltime_s=float(extra.get("walltime_s", 0.0)))
    self.logger = logging_lib.MetricsLogger(
        run_dir, resume_from_step=start if start else None, overwrite=not start
    )
    self.checkpointer = checkpoint.Checkpointer(run_dir)
    self.bar = logging_lib.ProgressBar(total, initial=0 if unit == "s" else start, keys=PROGRESS_KEYS,
                                       unit=unit, disable=None if progress else True)
    self.last_eval: dict[str, Any] | None = None
    self.saved_step: int | None = None

  def env_steps(self, iteration: int) -> int:
    return iteration * self.steps_per_iteration + self.env_step_offset

  def save(self, state: Any, iteration: int, metrics: dict[str, float]) -> None:
    if self.saved_step == iteration:
      return
    extra = {"iteration": iteration, "env_steps": self.env_steps(iteration),
             "walltime_s": self.meter.walltime_s, "metrics": metrics, "eval": self.last_eval}
    self.checkpointer.save(iteration, state, config=self.run.to_dict(), extra_json=extra)
    self.saved_step = iteration

  def evaluate(self, state: Any) -> dict[str, float]:
    """Runs every evaluator (``{log prefix: Evaluator}``) on the state's policy; the metrics of all."""
    learner, metrics, clips = state.learner, {}, {}
    for prefix, evaluator in self.evaluator.items():
      rows = evaluator(learner.params, learner.normalizer)
      metrics.update(_eval_metrics(rows, evaluator.gait_classes(), prefix))
      clips[prefix] = dict(zip(evaluator.env.library.names, rows))
    self.last_eval = {"metrics": metrics, "clips": clips["eval"] if len(clips) == 1 else clips}
    return metrics

  def close(self) -> None:
    self.bar.close()
    self.logger.close()
    self.checkpointer.close()


def _run_iterations(loop: _Loop, state: Any, start: int, iterations: int | None, seconds: float | None,
                    eval_every: int, checkpoint_every: int) -> tuple[Any, int, dict[str, float]]:
  """The host loop proper; returns (state, last iteration, last metrics)."""
  t0, iteration, metrics = time.perf_counter(), start, {}
  loop.meter.mark(loop.env_steps(start))
  first = True
  while (iterations is None or iteration < iterations) and (
      seconds is None or time.perf_counter() - t0 < seconds):
    state, raw = loop.trainer.step(state)
    metrics = _scalars(raw)
    iteration += 1
    rate = loop.meter.metrics(loop.env_steps(iteration))
    if first:  # the first iteration of a session includes compilation: no rate
      del rate["train/env_steps_per_s"]
      first = False
    metrics.update(rate)
    if eval_every and iteration % eval_every == 0:
      metrics.update(loop.evaluate(state))
    loop.logger.log(iteration, metrics)
    if checkpoint_every and iteration % checkpoint_every == 0:
      loop.save(state, iteration, metrics)
    loop.meter.mark(loop.env_steps(iteration))  # evaluation and checkpoint time are not training time
    loop.bar.update(int(time.perf_counter() - t0) if seconds else iteration, metrics)
  return state, iteration, metrics


def warm_start(fresh: Any, source_run: str | Path) -> tuple[Any, int, dict[str, Any]]:
  """``fresh`` (a new run's initial ``TrainState``) with the learner (parameters, optimizer, normaliser, EMA
  statistics, key), the prioritized sampler's per-clip scores and the iteration of ``source_run``'s latest
  checkpoint; the envs stay ``fresh``'s (any batch size). Returns (state, iteration, the source's extra
  JSON with its wall time and env steps).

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
) -> dict[str, Any]:
  """Trains the stage-1 policy (see module docstring) and returns a run summary.

  Args:
    config: training config (``ppo.num_iterations`` is the default budget and the linear-schedule length).
    clips: ``"builtin"``, ``"builtin:walk_*,trot_*"``, clip files / folders, MotionClips, or a list.
    run_dir: the run directory (created; must not hold a run unless ``resume``).
    iterations: stop after this many iterations in total (counting those before a resume).
    minutes: stop after this much wall time in this call (the iteration running then completes).
    resume: continue from the latest checkpoint of ``run_dir`` (same config required); starts afresh
      when the directory holds no checkpoint.
    progress: show the progress bar (when stderr is a terminal).
    env_config: env settings (default: the paper's); its action space is replaced by ``config``'s.
    eval_every: iterations between evaluations (default: ``checkpoint_every``; 0: never).
    eval_randomized_episodes: with ``eval_every``, also evaluate under the evaluation protocol's
      randomization (vqloco.training.evaluate.PROTOCOL_RANDOMIZATION) with this many episodes per clip,
      logged as ``eval_randomized/*`` (0: only the nominal ``eval/*``).
    init_from: a new run starts from this run directory's latest checkpoint (:func:`warm_start`: its
      learner, sampler scores, iteration and wall time; fresh envs), e.g. to continue on another batch size
      or device, or to branch an A/B from a trained run. Ignored when resuming ``run_dir`` itself.

  Returns:
    ``{"run_dir", "iterations", "start_iteration", "env_steps", "walltime_s", "checkpoint_step",
    "metrics": last iteration's metrics, "eval": last evaluation's eval/* metrics or None}``, also written
    to ``run_dir/summary.json``.

  Raises:
    FileExistsError: ``run_dir`` holds a run and ``resume`` is False.
    ValueError: bad budget, clips or config; a resume with a different config.
  """
  iterations, seconds = _budget(config, iterations, minutes)
  eval_every = config.checkpoint_every if eval_every is None else eval_every
  if eval_every < 0:
    raise ValueError(f"eval_every must be >= 0, got {eval_every}")
  if eval_randomized_episodes < 0:
    raise ValueError(f"eval_randomized_episodes must be >= 0, got {eval_randomized_episodes}")
  run_dir = Path(run_dir)
  env_cfg = env_config_for(config, env_config)
  clip_list, sources = _run_clips(run_dir, clips, resume)
  nets = policy_io.make_networks(config, policy_io.observation_size(env_cfg), robot_lib.NUM_JOINTS)
  run = policy_io.RunConfig(train=config, env=env_cfg, network_kwargs=nets.kwargs,
                            clip_names=tuple(c.name for c in clip_list), clip_sources=sources)
  start_step = checkpoint.prepare_run_dir(
      run_dir, run.to_dict(), resume, lambda d: clip_lib.save_clips(d / policy_io.CLIPS_FILE, clip_list),
      defaults=RUN_CONFIG_DEFAULTS,
  )
  # Train on the clips as read back from the run directory, so a resumed run's library is identical.
  env = make_env(read_run_clips(run_dir), env_cfg)
  trainer = make_train(config, env, nets)
  extra = None
  if start_step is None and init_from is not None:
    state, start, extra = warm_start(trainer.init(jax.random.PRNGKey(config.seed)), init_from)
  elif start_step is None:
    state, start = trainer.init(jax.random.PRNGKey(config.seed)), 0
  else:
    target = jax.eval_shape(trainer.init, jax.random.PRNGKey(config.seed))
    state, _ = checkpoint.load_checkpoint(run_dir, start_step, target=target, expected_config=run.to_dict(),
                                          config_defaults=RUN_CONFIG_DEFAULTS)
    start, extra = int(jax.device_get(state.iteration)), checkpoint.load_extra_json(run_dir, start_step)
  evaluator = {}
  if eval_every:
    evaluator["eval"] = evaluate.make_evaluator(env.library, env_cfg, nets, randomization=False,
                                                physics=env.physics)
    if eval_randomized_episodes:
      evaluator["eval_randomized"] = evaluate.make_evaluator(
          env.library, env_cfg, nets, randomization=True, episodes=eval_randomized_episodes,
          physics=env.physics)
  total = int(seconds) if seconds is not None else iterations
  loop = _Loop(run_dir, run, trainer, start, extra, evaluator, progress, total, "s" if seconds else "it")
  try:
    state, iteration, metrics = _run_iterations(loop, state, start, iterations, seconds, eval_every,
                                                config.checkpoint_every)
    loop.save(state, iteration, metrics)  # the final state is always saved
  finally:
    loop.close()
  summary = {
      "run_dir": str(run_dir), "iterations": iteration, "start_iteration": start,
      "env_steps": loop.env_steps(iteration), "walltime_s": loop.meter.walltime_s,
      "checkpoint_step": checkpoint.latest_step(run_dir), "metrics": metrics,
      "eval": None if loop.last_eval is None else loop.last_eval["metrics"],
  }
  text = json.dumps(checkpoint.to_json_dict(summary), indent=2) + "\n"
  fileio.write_text_atomic(run_dir / SUMMARY_FILE, text)
  return summary
