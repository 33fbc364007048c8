"""Training metrics on the host: a wide CSV plus TensorBoard, a throughput meter, and a tqdm progress bar.

``{run_dir}/metrics.csv`` is a *wide* CSV: the header is ``step`` followed by every metric key in the
order first seen, one row per :meth:`MetricsLogger.log` call. A cell is empty where that call did not
log the key, and ``nan`` / ``inf`` where the value was one. When a new key appears mid-run the file is
rewritten once (to a temporary file, then renamed over the old one) with the wider header; other calls
only append a line. It loads without pandas::

    data = numpy.genfromtxt("metrics.csv", delimiter=",", names=True)  # empty cells -> nan

or with :func:`read_metrics`, which also merges rows logged for the same step. Scalars also go to
TensorBoard event files under ``{run_dir}/tb/`` (tensorboardX).

Keys are ``namespace/name``: ``train/``, ``reward/``, ``vq/``, ``eval/`` (and e.g. ``env/``), with
``train/env_steps_per_s``, ``train/walltime_s`` and ``host/cpu_steal_fraction`` (the share of CPU time the
hypervisor took from this VM over the interval, from ``/proc/stat``; nan where unreadable: wall-clock learning
on a shared host compares only beside it) from :class:`ThroughputMeter`.

Resuming from a checkpoint at step ``k`` (``MetricsLogger(run_dir, resume_from_step=k)``) drops the CSV
rows with step > k, and the columns only they used, so the resumed run's CSV has the same rows and
header as an uninterrupted run's; TensorBoard is told to hide events with step > k (``purge_step``).
Only the host that logs (``jax.process_index() == 0``) should create a logger.

``{run_dir}/evals.jsonl`` (:class:`EvalRecordLog`) keeps what the scalars cannot: one JSON line per periodic
evaluation, ``{"step": k, "record": {...}}`` (for the trainers: the per-clip rows of every evaluation block),
so that a subset of clips (e.g. the real mocap clips) can be followed over a run; read it with
:func:`read_eval_records`. It is resumed and truncated like the CSV.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, TextIO

import numpy as np

from vqloco.fileio import write_text_atomic

METRICS_CSV = "metrics.csv"
EVALS_JSONL = "evals.jsonl"
TB_DIR = "tb"
_KEY = re.compile(r"^[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)+$")
DEFAULT_PROGRESS_KEYS = (
    "train/episode_return", "eval/normalized_return", "vq/perplexity", "train/env_steps_per_s",
)

PathLike = str | os.PathLike


# ------------------------------------------------------------------------------------------- CSV file


def _csv_path(run_dir_or_csv: PathLike) -> Path:
  path = Path(run_dir_or_csv)
  return path if path.suffix == ".csv" else path / METRICS_CSV


def _format(value: float) -> str:
  return repr(value)  # shortest text that reads back to the same float: 0.1, 1e-05, nan, inf, -inf


def _parse_csv(path: Path) -> tuple[list[str], list[list[str]]]:
  """(keys, rows of cells) of a metrics CSV; a final line without its newline (a torn write) is dropped.

  Raises:
    FileNotFoundError: no such file.
    ValueError: the header does not start with ``step`` or a row has the wrong number of cells.
  """
  if not path.is_file():
    raise FileNotFoundError(f"metrics CSV not found: {path}")
  text = path.read_text()
  lines = text.split("\n")[:-1]  # the last piece is "" after a final newline, or a torn line
  if not lines:
    raise ValueError(f"metrics CSV {path} is empty (expected a header line 'step,...')")
  header = lines[0].split(",")
  if header[0] != "step":
    raise ValueError(f"metrics CSV {path}: header must start with 'step', got {lines[0][:80]!r}")
  rows = []
  for number, line in enumerate(lines[1:], start=2):
    cells = line.split(",")
    if len(cells) != len(header):
      raise ValueError(
          f"metrics CSV {path} line {number}: {len(cells)} cells, expected {len(header)} (header)"
      )
    if not cells[0].isdigit():
      raise ValueError(f"metrics CSV {path} line {number}: step {cells[0]!r} is not an int >= 0")
    rows.append(cells)
  return header[1:], rows


def _write_csv_atomic(path: Path, keys: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
  lines = [",".join(["step", *keys])] + [",".join(r) for r in rows]
  write_text_atomic(path, "\n".join(lines) + "\n")


def _truncate(keys: list[str], rows: list[list[str]], last_step: int) -> tuple[list[str], list[list[str]]]:
  """Keeps rows with step <= last_step and the columns they use (in first-seen order)."""
  rows = [r for r in rows if int(r[0]) <= last_step]
  used = [j for j in range(len(keys)) if any(r[j + 1] != "" for r in rows)]
  return [keys[j] for j in used], [[r[0]] + [r[j + 1] for j in used] for r in rows]


def read_metrics(run_dir: PathLike) -> dict[str, np.ndarray]:
  """Reads ``metrics.csv`` into step-aligned columns.

  Args:
    run_dir: the run directory (or the CSV file itself).

  Returns:
    ``{"step": int64 [N], key: float64 [N], ...}`` with one entry per distinct step, ascending; rows
    logged for the same step are merged (a later value wins); NaN where a key was not logged.

  Raises:
    FileNotFoundError: the CSV is missing.
    ValueError: a malformed header, row or number, naming the file and line.
  """
  path = _csv_path(run_dir)
  keys, rows = _parse_csv(path)
  try:
    steps = np.array([int(r[0]) for r in rows], dtype=np.int64)
    values = np.array([[float(c) if c else np.nan for c in r[1:]] for r in rows], dtype=np.float64)
  except ValueError as e:
    raise ValueError(f"metrics CSV {path}: non-numeric cell ({e})") from e
  values = values.reshape(len(rows), len(keys))
  present = np.array([[c != "" for c in r[1:]] for r in rows], dtype=bool).reshape(values.shape)
  unique, index = np.unique(steps, return_inverse=True)
  merged = np.full((len(unique), len(keys)), np.nan)
  for i, row in enumerate(index):  # rows are in logging order, so later rows overwrite earlier ones
    merged[row, present[i]] = values[i, present[i]]
  return {"step": unique, **{k: merged[:, j] for j, k in enumerate(keys)}}


def steal_summary(metrics: dict[str, np.ndarray]) -> dict[str, float | None]:
  """``{"median", "max"}`` of ``host/cpu_steal_fraction`` over a run's rows (:func:`read_metrics`); None
  where it was never measured (older runs, hosts without ``/proc/stat``)."""
  values = np.asarray(metrics.get("host/cpu_steal_fraction", []), np.float64)
  values = values[np.isfinite(values)]
  if not values.size:
    return {"median": None, "max": None}
  return {"median": float(np.median(values)), "max": float(np.max(values))}


# ----------------------------------------------------------------------------------------- the logger


def _check_metrics(metrics: Mapping[str, Any]) -> dict[str, float]:
  out = {}
  for key, value in metrics.items():
    if not isinstance(key, str) or not _KEY.match(key):
      raise ValueError(
          f"metric key {key!r}: expected 'namespace/name' (e.g. 'train/kl'; letters, digits, _ . -)"
      )
    array = np.asarray(value)
    if array.size != 1 or not (np.issubdtype(array.dtype, np.number) or array.dtype == bool):
      raise ValueError(f"metric {key!r}: expected one number, got {type(value).__name__} {array.shape}")
    out[key] = float(array.reshape(()))
  return out


class MetricsLogger:
  """Appends metric rows to ``{run_dir}/metrics.csv`` and writes them to TensorBoard (``{run_dir}/tb``)."""

  def __init__(
      self,
      run_dir: PathLike,
      *,
      tensorboard: bool = True,
      csv: bool = True,
      resume_from_step: int | None = None,
      overwrite: bool = False,
  ):
    """Opens the logger.

    Args:
      run_dir: the run directory (created if missing).
      tensorboard: write TensorBoard event files.
      csv: write ``metrics.csv``.
      resume_from_step: continue a run whose checkpoint is at this step: rows with a larger step are
        dropped (CSV) or hidden (TensorBoard).
      overwrite: start afresh even though ``metrics.csv`` exists (without it, an existing file is an
        error unless resuming).

    Raises:
      FileExistsError: ``metrics.csv`` exists, and neither ``resume_from_step`` nor ``overwrite``.
      ValueError: a negative ``resume_from_step`` or a malformed existing CSV.
    """
    if resume_from_step is not None and (isinstance(resume_from_step, bool) or resume_from_step < 0):
      raise ValueError(f"resume_from_step must be None or an int >= 0, got {resume_from_step!r}")
    self.run_dir = Path(run_dir)
    self.run_dir.mkdir(parents=True, exist_ok=True)
    self.csv_path = self.run_dir / METRICS_CSV if csv else None
    self._keys: list[str] = []
    self._last_step: int | None = None
    self._file: TextIO | None = None
    if self.csv_path is not None:
      self._open_csv(resume_from_step, overwrite)
    self._writer = None
    if tensorboard:
      from tensorboardX import SummaryWriter  # noqa: PLC0415  (imported only when used)

      purge = 0 if overwrite else (None if resume_from_step is None else resume_from_step + 1)
      self._writer = SummaryWriter(
          logdir=str(self.run_dir / TB_DIR), purge_step=purge,
          filename_suffix=f".{os.getpid()}.{uuid.uuid4().hex[:8]}",  # resumes within a second don't clash
      )

  def _open_csv(self, resume_from_step: int | None, overwrite: bool) -> None:
    path = self.csv_path
    if path.exists() and not overwrite:
      if resume_from_step is None:
        raise FileExistsError(
            f"{path} exists: pass resume_from_step=<checkpoint step> to continue that run, or "
            "overwrite=True to start afresh"
        )
      keys, rows = _truncate(*_parse_csv(path), resume_from_step)
      _write_csv_atomic(path, keys, rows)
      self._keys = keys
      self._last_step = int(rows[-1][0]) if rows else None
    else:
      _write_csv_atomic(path, [], [])
    self._file = open(path, "a")

  @property
  def keys(self) -> tuple[str, ...]:
    """The CSV's metric columns, in first-seen order."""
    return tuple(self._keys)

  def log(self, step: int, metrics: Mapping[str, Any]) -> None:
    """Logs scalar metrics at ``step`` (several calls may share a step; steps never go back).

    Args:
      step: the x-axis value (e.g. the iteration or the env-step count), an int >= 0.
      metrics: ``{"namespace/name": scalar}``; jax/numpy scalars are fetched to the host.

    Raises:
      ValueError: a bad step, a step below the last logged one, a bad key, or a non-scalar value.
    """
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
      raise ValueError(f"step must be an int >= 0, got {step!r}")
    step = int(step)
    if self._last_step is not None and step < self._last_step:
      raise ValueError(f"step {step} is below the last logged step {self._last_step} ({self.run_dir})")
    values = _check_metrics(metrics)
    self._last_step = step
    if self._file is not None:
      self._append_row(step, values)
    if self._writer is not None:
      for key, value in values.items():
        self._writer.add_scalar(key, value, global_step=step)

  def _append_row(self, step: int, values: dict[str, float]) -> None:
    new = [k for k in values if k not in self._keys]
    if new:  # widen the header: rewrite the file once, atomically
      self._file.close()
      keys, rows = _parse_csv(self.csv_path)
      rows = [r + [""] * len(new) for r in rows]
      self._keys = keys + new
      _write_csv_atomic(self.csv_path, self._keys, rows)
      self._file = open(self.csv_path, "a")
    cells = [str(step)] + [_format(values[k]) if k in values else "" for k in self._keys]
    self._file.write(",".join(cells) + "\n")
    self._file.flush()

  def flush(self) -> None:
    """Pushes buffered TensorBoard events to disk (CSV rows are flushed on every log)."""
    if self._writer is not None:
      self._writer.flush()

  def close(self) -> None:
    """Flushes and closes the files; further :meth:`log` calls fail."""
    if self._file is not None:
      self._file.close()
      self._file = None
    if self._writer is not None:
      self._writer.close()
      self._writer = None
    self.csv_path = None

  def __enter__(self) -> MetricsLogger:
    return self

  def __exit__(self, *exc: Any) -> None:
    self.close()


# ------------------------------------------------------------------------------------ evaluation records


def read_eval_records(run_dir: PathLike) -> list[dict[str, Any]]:
  """The records of ``{run_dir}/evals.jsonl`` (or of that file itself), oldest first.

  Returns:
    ``[{"step": int, "record": dict}, ...]`` in file order (steps ascending); ``[]`` when the file is missing.

  Raises:
    ValueError: a line that is not a JSON object with an int ``step`` and a dict ``record`` (file and line
      named), or steps that go back.
  """
  path = Path(run_dir)
  if path.is_dir() or not path.suffix:
    path = path / EVALS_JSONL
  if not path.is_file():
    return []
  out: list[dict[str, Any]] = []
  with open(path) as f:
    for number, line in enumerate(f, 1):
      if not line.strip():
        continue
      try:
        entry = json.loads(line)
      except json.JSONDecodeError as e:
        raise ValueError(f"{path}, line {number}: not JSON ({e.msg})") from None
      step = entry.get("step") if isinstance(entry, dict) else None
      if (isinstance(step, bool) or not isinstance(step, int) or step < 0
          or not isinstance(entry.get("record"), dict)):
        raise ValueError(f"{path}, line {number}: expected an object with an int step >= 0 and a dict record")
      if out and step < out[-1]["step"]:
        raise ValueError(f"{path}, line {number}: step {step} is below the previous line's {out[-1]['step']}")
      out.append({"step": step, "record": entry["record"]})
  return out


class EvalRecordLog:
  """Appends evaluation records to ``{run_dir}/evals.jsonl``, one line per evaluation (module docstring)."""

  def __init__(self, run_dir: PathLike, *, resume_from_step: int | None = None):
    """Opens the log: afresh (an existing file is replaced) unless ``resume_from_step`` is given, which keeps
    the lines with step <= it (a resumed run's file equals an uninterrupted run's).

    Raises:
      ValueError: a negative ``resume_from_step``, or a malformed existing file when resuming.
    """
    if resume_from_step is not None and (isinstance(resume_from_step, bool) or resume_from_step < 0):
      raise ValueError(f"resume_from_step must be None or an int >= 0, got {resume_from_step!r}")
    self.path = Path(run_dir) / EVALS_JSONL
    self.path.parent.mkdir(parents=True, exist_ok=True)
    kept = [] if resume_from_step is None else [
        e for e in read_eval_records(self.path) if e["step"] <= resume_from_step]
    self._last_step = kept[-1]["step"] if kept else None
    write_text_atomic(self.path, "".join(_record_line(e["step"], e["record"]) for e in kept))

  def append(self, step: int, record: Mapping[str, Any]) -> None:
    """Appends ``record`` (JSON-serialisable: plain dicts, lists, numbers, strings) at ``step``.

    Raises:
      ValueError: a bad step or one below the last appended, or a record that is not JSON-serialisable.
    """
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
      raise ValueError(f"step must be an int >= 0, got {step!r}")
    if self._last_step is not None and step < self._last_step:
      raise ValueError(f"step {step} is below the last evaluation record's {self._last_step} ({self.path})")
    line = _record_line(int(step), record)
    with open(self.path, "a") as f:
      f.write(line)
    self._last_step = int(step)


def _record_line(step: int, record: Mapping[str, Any]) -> str:
  try:
    return json.dumps({"step": step, "record": record}, allow_nan=True) + "\n"
  except (TypeError, ValueError) as e:
    raise ValueError(f"evaluation record at step {step} is not JSON-serialisable (convert it first, e.g. with "
                     f"vqloco.training.checkpoint.to_json_dict): {e}") from None


# ------------------------------------------------------------------------------------ throughput, bar


def read_cpu_steal(path: str = "/proc/stat") -> tuple[float, float] | None:
  """(steal, total) CPU time in clock ticks since boot, summed over the host's CPUs, from the ``cpu`` line of
  ``/proc/stat`` (user nice system idle iowait irq softirq steal ...); None where it cannot be read."""
  try:
    with open(path) as f:
      fields = f.readline().split()
  except OSError:
    return None
  if len(fields) < 9 or fields[0] != "cpu":
    return None
  ticks = [float(x) for x in fields[1:9]]
  return ticks[7], sum(ticks)


class ThroughputMeter:
  """Env steps per second between calls, the host's CPU steal over the same interval, and wall time
  accumulated over resumed runs.

  Resume with the counts saved in the checkpoint so ``train/walltime_s`` continues instead of restarting.
  """

  def __init__(
      self, *, env_steps: int = 0, walltime_s: float = 0.0, clock: Callable[[], float] = time.perf_counter,
      cpu_times: Callable[[], tuple[float, float] | None] = read_cpu_steal,
  ):
    """Starts the clock now, at ``env_steps`` steps and ``walltime_s`` seconds already spent; ``cpu_times``
    gives (steal, total) CPU ticks (:func:`read_cpu_steal`)."""
    self._clock = clock
    self._cpu_times = cpu_times
    self._t = clock()
    self._cpu = cpu_times()
    self._steps = int(env_steps)
    self.walltime_s = float(walltime_s)

  def mark(self, env_steps: int) -> None:
    """Restarts the rate interval without reporting (e.g. to leave compilation out of the rate)."""
    now = self._clock()
    self.walltime_s += now - self._t
    self._t, self._steps, self._cpu = now, int(env_steps), self._cpu_times()

  def metrics(self, env_steps: int) -> dict[str, float]:
    """``{"train/env_steps_per_s", "train/walltime_s", "train/env_steps", "host/cpu_steal_fraction"}`` at the
    total ``env_steps``."""
    now, cpu = self._clock(), self._cpu_times()
    dt = now - self._t
    rate = (int(env_steps) - self._steps) / dt if dt > 0 else math.nan
    steal = math.nan
    if cpu is not None and self._cpu is not None and cpu[1] > self._cpu[1]:
      steal = (cpu[0] - self._cpu[0]) / (cpu[1] - self._cpu[1])
    self.walltime_s += dt
    self._t, self._steps, self._cpu = now, int(env_steps), cpu
    return {
        "train/env_steps_per_s": rate,
        "train/walltime_s": self.walltime_s,
        "train/env_steps": float(env_steps),
        "host/cpu_steal_fraction": steal,
    }


def _is_tty(stream: Any) -> bool:
  try:
    return bool(stream.isatty())
  except (AttributeError, ValueError):
    return False


class ProgressBar:
  """A tqdm bar over training steps with ETA and a few metrics; off when not on a terminal."""

  def __init__(
      self,
      total_steps: int,
      *,
      initial: int = 0,
      keys: Sequence[str] = DEFAULT_PROGRESS_KEYS,
      desc: str = "train",
      unit: str = "it",
      disable: bool | None = None,
      file: TextIO | None = None,
      mininterval: float = 1.0,
  ):
    """Creates the bar.

    Args:
      total_steps: the step at which training ends.
      initial: the step it starts from (a resumed run), so the ETA counts only what is left.
      keys: metrics to show when present in :meth:`update`, labelled by their name after the namespace.
      desc: label in front of the bar.
      unit: what a step is called.
      disable: True hides the bar; None (default) hides it when ``file`` is not a terminal.
      file: the stream (default stderr).
      mininterval: seconds between redraws.
    """
    from tqdm import tqdm  # noqa: PLC0415

    if isinstance(total_steps, bool) or not isinstance(total_steps, (int, np.integer)) or total_steps < 0:
      raise ValueError(f"total_steps must be an int >= 0, got {total_steps!r}")
    file = sys.stderr if file is None else file
    self.disabled = (not _is_tty(file)) if disable is None else bool(disable)
    names = [k.rsplit("/", 1)[-1] for k in keys]
    self._labels = {k: (n if names.count(n) == 1 else k) for k, n in zip(keys, names)}
    self._bar = tqdm(
        total=int(total_steps), initial=int(initial), desc=desc, unit=unit, file=file,
        disable=self.disabled, mininterval=mininterval, dynamic_ncols=True,
    )
    self.step = int(initial)

  def update(self, step: int, metrics: Mapping[str, Any] | None = None) -> None:
    """Moves the bar to ``step`` (absolute) and shows the selected ``metrics``."""
    self.step = int(step)
    if self.disabled:
      return
    if metrics:
      shown = {label: f"{float(np.asarray(metrics[k])):.4g}" for k, label in self._labels.items()
               if k in metrics}
      self._bar.set_postfix(shown, refresh=False)
    self._bar.update(self.step - self._bar.n)

  def close(self) -> None:
    """Finishes the bar."""
    self._bar.close()

  def __enter__(self) -> ProgressBar:
    return self

  def __exit__(self, *exc: Any) -> None:
    self.close()
