"""The one host loop both training stages run: budget, run directory and resume, metrics log, progress bar,
checkpoints, the evaluation hook and the run summary.

:func:`run_training` drives a jitted ``step(state) -> (state, metrics)`` (vqloco.training.imitation_ppo or
vqloco.training.gait_ppo):

* progress bar with ETA (iterations, or seconds for a ``minutes`` budget) and the stage's key metrics;
* metrics to ``run_dir/metrics.csv`` and TensorBoard at step = iteration, plus ``train/env_steps_per_s``
  (vqloco.training.metrics_log; the first iteration of a process, fresh or resumed, includes compilation, so it logs no rate,
  and checkpoint and evaluation time are not counted as training time);
* atomic orbax checkpoints of the whole state every ``checkpoint_every`` iterations and at the end, with the
  run config JSON and ``{"iteration", "env_steps", "walltime_s", "metrics"[, "eval"]}`` beside them
  (vqloco.training.checkpoint);
* an optional evaluation hook every ``eval_every`` iterations whose metrics are logged with the iteration's
  and whose record (the per-clip rows) is appended to ``run_dir/evals.jsonl`` (metrics_log.EvalRecordLog);
* ``run_dir/summary.json`` at the end.

Several processes (vqloco.distributed: ``vqloco launch`` or one process per host): every process runs the
loop on its own env shards of the global mesh; process 0 alone writes the logs and the summary and runs the
evaluations, every process writes its shards of the checkpoints (orbax), and the processes agree after every
iteration on whether to go on (a time budget or a signal seen by one process stops all at the same
iteration).

A resumed run (:func:`initial_state` from the latest checkpoint) continues the logs and the wall-time count;
the jitted step is a pure function of the state, so the result equals an uninterrupted run's (bitwise on CPU).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import jax
import numpy as np

from vqloco import distributed, fileio
from vqloco.training import checkpoint
from vqloco.training import metrics_log

SUMMARY_FILE = "summary.json"


def budget(
    num_iterations: int, iterations: int | None, minutes: float | None
) -> tuple[int | None, float | None]:
  """(iteration cap, seconds cap) of a run; neither given: ``num_iterations`` (the config's) iterations.

  Raises:
    ValueError: ``iterations`` not an int >= 1, or ``minutes`` not > 0.
  """
  if iterations is not None and (isinstance(iterations, bool) or iterations < 1):
    raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
  if minutes is not None and not minutes > 0:
    raise ValueError(f"minutes must be > 0, got {minutes!r}")
  if iterations is None and minutes is None:
    iterations = num_iterations
  return iterations, (None if minutes is None else 60.0 * minutes)


def scalars(metrics: Mapping[str, Any]) -> dict[str, float]:
  """Device metrics -> Python floats."""
  return {k: float(np.asarray(v)) for k, v in jax.device_get(dict(metrics)).items()}


def prepare_run_dir(run_dir: Path, config: Mapping[str, Any], resume: bool, *args: Any, **kwargs: Any) -> int | None:
  """vqloco.training.checkpoint.prepare_run_dir for one process or several: the callers have checked the
  folder in every process; process 0 alone prepares it and the others take its answer (the step to resume
  from, or None), so no process reads the folder while it is being written.

  Raises:
    RuntimeError: in the other processes, when process 0 failed (process 0 raises what
      checkpoint.prepare_run_dir raises).
  """
  if distributed.process_count() == 1:
    return checkpoint.prepare_run_dir(run_dir, config, resume, *args, **kwargs)
  distributed.barrier("vqloco_run_dir_checked")  # every process checked the folder before it changes
  failed, step = -2, -1
  if distributed.is_primary():
    try:
      found = checkpoint.prepare_run_dir(run_dir, config, resume, *args, **kwargs)
    except BaseException:
      distributed.from_primary(failed)
      raise
    step = -1 if found is None else found
  step = distributed.from_primary(step)
  if step == failed:
    raise RuntimeError(f"process 0 could not prepare the run directory {run_dir} (its error is above)")
  return None if step < 0 else step


def local_view(state: Any) -> Any:
  """``state`` with its replicated leaves (parameters, normaliser, ...) as numpy arrays, so that a program
  of one process (an evaluation) can read them; split leaves (the env shards) are left as they are."""
  if distributed.process_count() == 1:
    return state
  return jax.tree.map(lambda x: jax.device_get(x) if isinstance(x, jax.Array) and x.is_fully_replicated else x,
                      state)


def lay_out_like(state: Any, reference: Any) -> Any:
  """``state`` (same structure as ``reference``, e.g. a warm start read into one process) with every array
  laid out as ``reference``'s over the global mesh when several processes run; unchanged with one."""
  if distributed.process_count() == 1:
    return state
  return jax.tree.map(lambda x, like: distributed.to_global(x, like.sharding), state, reference)


def initial_state(
    init: Callable[[jax.Array], Any], seed: int, run_dir: Path, resume: bool,
    run_config: Mapping[str, Any], config_defaults: Mapping[str, Any] | None = None,
    config_upgrade: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
) -> tuple[Any, int, dict | None]:
  """(state, start iteration, the checkpoint's extra JSON: wall time and env steps so far): fresh from
  ``init(PRNGKey(seed))`` when not ``resume``, else restored from the newest intact checkpoint of ``run_dir``
  (damaged newer steps are reported and moved aside: vqloco.training.checkpoint.restore_newest_intact; the
  state's ``iteration`` field gives the start), whose saved config must equal ``run_config`` after
  ``config_upgrade``."""
  key = jax.random.PRNGKey(seed)
  if not resume:
    return init(key), 0, None
  target = jax.eval_shape(init, key)
  state, _, extra = checkpoint.restore_newest_intact(run_dir, target, expected_config=run_config,
                                                     config_defaults=config_defaults, config_upgrade=config_upgrade)
  return state, int(jax.device_get(state.iteration)), extra


@dataclasses.dataclass(frozen=True)
class Evaluation:
  """What an evaluation hook returns: ``metrics`` (``eval/*`` scalars, logged) and ``record`` (JSON-able, kept
  in the checkpoints' extra JSON under ``"eval"``)."""

  metrics: dict[str, float]
  record: dict[str, Any]


@dataclasses.dataclass(frozen=True)
class LoopConfig:
  """How :func:`run_training` runs.

  Attributes:
    run_dir: the run directory (prepared: vqloco.training.checkpoint.prepare_run_dir).
    run_config: the run's config JSON (saved with every checkpoint).
    steps_per_iteration: env steps per iteration (num_envs * unroll_length).
    checkpoint_every: iterations between checkpoints (0: only the final one).
    eval_every: iterations between evaluations (0: never).
    progress_keys: metrics shown on the progress bar.
    progress: show the progress bar (when stderr is a terminal).
  """

  run_dir: Path
  run_config: Mapping[str, Any]
  steps_per_iteration: int
  checkpoint_every: int
  eval_every: int = 0
  progress_keys: Sequence[str] = metrics_log.DEFAULT_PROGRESS_KEYS
  progress: bool = True


class _Session:
  """The host-side bookkeeping of one training call: logger, checkpointer, progress bar, throughput."""

  def __init__(self, cfg: LoopConfig, start: int, extra: dict | None, total: int, unit: str):
    self.cfg = cfg
    extra = extra or {}
    # A warm start (another run's state at another batch size) continues that run's count of env steps.
    self.env_step_offset = int(extra.get("env_steps", start * cfg.steps_per_iteration)) - start * cfg.steps_per_iteration
    self.meter = metrics_log.ThroughputMeter(env_steps=self.env_steps(start),
                                             walltime_s=float(extra.get("walltime_s", 0.0)))
    self.primary = distributed.is_primary()  # the process that writes logs and runs evaluations
    self.logger = (metrics_log.MetricsLogger(cfg.run_dir, resume_from_step=start or None, overwrite=not start)
                   if self.primary else None)
    self.checkpointer = checkpoint.Checkpointer(cfg.run_dir)  # every process writes its shards
    self.bar = metrics_log.ProgressBar(total, initial=0 if unit == "s" else start, keys=cfg.progress_keys,
                                       unit=unit, disable=None if cfg.progress and self.primary else True)
    self.last_eval: Evaluation | None = None
    self.eval_log = (metrics_log.EvalRecordLog(cfg.run_dir, resume_from_step=start or None)
                     if self.primary and cfg.eval_every else None)
    self.saved_step: int | None = None

  def env_steps(self, iteration: int) -> int:
    return iteration * self.cfg.steps_per_iteration + self.env_step_offset

  def save(self, state: Any, iteration: int, metrics: dict[str, float], with_eval: bool) -> None:
    if self.saved_step == iteration:
      return
    extra = {"iteration": iteration, "env_steps": self.env_steps(iteration),
             "walltime_s": self.meter.walltime_s, "metrics": metrics}
    if with_eval:
      extra["eval"] = None if self.last_eval is None else self.last_eval.record
    self.checkpointer.save(iteration, state, config=dict(self.cfg.run_config), extra_json=extra)
    self.saved_step = iteration

  def close(self) -> None:
    self.bar.close()
    if self.logger is not None:
      self.logger.close()
    self.checkpointer.close()


def run_training(
    cfg: LoopConfig, step: Callable[[Any], tuple[Any, Mapping]], state: Any, start: int, extra: dict | None,
    iterations: int | None, seconds: float | None,
    evaluate: Callable[[Any], Evaluation] | None = None, stop: Any = None, resumed: bool = False,
) -> dict[str, Any]:
  """Runs ``step`` from iteration ``start`` until ``iterations`` (in total) or ``seconds`` (in this call; the
  iteration running then completes), checkpointing, logging and evaluating (module docstring); the final
  state is always saved. ``stop``, when given, is an object whose truth ends the loop at the next iteration
  boundary (e.g. vqloco.interrupt.stop_on_signals; the final state is saved as after a budget). ``resumed``:
  ``state`` was restored from checkpoint ``start``, so a stop before the first iteration saves nothing new.

  Returns:
    ``{"run_dir", "iterations", "start_iteration", "env_steps", "walltime_s", "checkpoint_step",
    "metrics": the last iteration's metrics, "stopped_by": the stop's ``name`` or None}`` plus ``"eval"`` (the last evaluation's metrics or None) when
    ``evaluate`` is given; also written to ``run_dir/summary.json``.
  """
  total = int(seconds) if seconds is not None else iterations
  session = _Session(cfg, start, extra, total, "s" if seconds else "it")
  with_eval = evaluate is not None
  runs_eval = with_eval and session.primary
  if resumed:
    session.saved_step = start
  try:
    t0, iteration, metrics = time.perf_counter(), start, {}
    session.meter.mark(session.env_steps(start))
    first = True
    while distributed.all_agree(not stop and (iterations is None or iteration < iterations) and (
        seconds is None or time.perf_counter() - t0 < seconds)):
      state, raw = step(state)
      metrics = scalars(raw)
      iteration += 1
      rate = session.meter.metrics(session.env_steps(iteration))
      if first:  # the first iteration of a process (fresh or resumed) includes compilation: no rate
        del rate["train/env_steps_per_s"]
        first = False
      metrics.update(rate)
      if runs_eval and cfg.eval_every and iteration % cfg.eval_every == 0:
        session.last_eval = evaluate(local_view(state))
        metrics.update(session.last_eval.metrics)
        if session.eval_log is not None:
          session.eval_log.append(iteration, checkpoint.to_json_dict(session.last_eval.record, name="evaluation record"))
      if session.logger is not None:
        session.logger.log(iteration, metrics)
      if cfg.checkpoint_every and iteration % cfg.checkpoint_every == 0:
        session.save(state, iteration, metrics, with_eval)
      session.meter.mark(session.env_steps(iteration))  # evaluation and checkpoint time are not training time
      session.bar.update(int(time.perf_counter() - t0) if seconds else iteration, metrics)
    session.save(state, iteration, metrics, with_eval)  # the final state is always saved
  finally:
    session.close()
  summary = {
      "run_dir": str(cfg.run_dir), "iterations": iteration, "start_iteration": start,
      "env_steps": session.env_steps(iteration), "walltime_s": session.meter.walltime_s,
      "checkpoint_step": checkpoint.latest_step(cfg.run_dir), "metrics": metrics,
      "stopped_by": getattr(stop, "name", None),
  }
  if with_eval:
    summary["eval"] = None if session.last_eval is None else session.last_eval.metrics
  if session.primary:
    text = json.dumps(checkpoint.to_json_dict(summary), indent=2) + "\n"
    fileio.write_text_atomic(cfg.run_dir / SUMMARY_FILE, text)
  return summary
