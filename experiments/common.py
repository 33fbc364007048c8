"""Shared pieces of the paper-study scripts: budgets, arguments, output files, the training wrapper that
reuses run directories, and the plotting style.

Every study script is ``python experiments/<study>.py --budget small|full --out DIR`` and writes its PNGs,
CSVs and ``results.json`` under ``DIR``. Training runs go to ``--runs`` (default ``DIR/runs``) as
``<runs>/<spec name>_<budget>``; a run directory that already holds the requested iterations is reused, a
partial one is resumed (vqloco resumes bitwise), so ``reproduce.py`` trains each run once for all studies.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

import vqloco  # noqa: F401  (XLA flags and the compile cache before JAX work)
from vqloco import fileio, paths
from vqloco.motion import clip as clip_lib
from vqloco.motion import gaits
from vqloco.training import imitation, policy_io
from vqloco.training.config import TrainConfig, read_config_file

GAIT_COLORS = dict(zip(gaits.GAITS, gaits.GAIT_COLORS))  # the gait table's colours (vqloco.motion.gaits)
JOINT_COLORS = ("tab:red", "tab:blue", "tab:green")  # hip, thigh (upper leg), knee, as the paper's Fig. 4
RESULTS_FILE = "results.json"
SUMMARY_FILE = imitation.SUMMARY_FILE
MAIN_CLIPS = "builtin"
HIDDEN_BUDGETS = ("tiny",)  # for the tests: 1-2 iterations on 16 envs, a few evaluation steps


@dataclasses.dataclass(frozen=True)
class Budget:
  """How much training and evaluation a study gets.

  Attributes:
    name: ``tiny`` (tests), ``small`` (minutes on 2 cores) or ``full`` (hours; what the claims need).
    iterations: PPO iterations per training run.
    eval_points: evaluations along the main run (the learning-curve points; >= 1).
    train: TrainConfig overrides (``{"ppo": {...}, "network": {...}}``).
    eval_seconds: cap of every recorded episode, s (None: the whole clip).
    seeds: trials (mean ± std) of the joint-curve study.
    train_seeds: training seeds the joint-curve trials cycle through.
    trials: randomized trials of the action-space study.
    sprint_seconds: cap of the action-space study's episodes, s (None: the whole clip, as its success
      rate needs).
  """

  name: str
  iterations: int
  eval_points: int
  train: Mapping[str, Any]
  eval_seconds: float | None
  seeds: int
  train_seeds: int
  trials: int
  sprint_seconds: float | None = None

  def __post_init__(self):
    if self.iterations < 1 or self.eval_points < 1:
      raise ValueError(f"budget {self.name}: iterations and eval_points must be >= 1")
    if min(self.seeds, self.train_seeds, self.trials) < 1:
      raise ValueError(f"budget {self.name}: seeds, train_seeds and trials must be >= 1")


_TINY_NET = {"latent_size": 4, "num_codes": 8, "encoder_hidden": [16], "decoder_hidden": [16],
             "value_hidden": [16]}
BUDGETS: dict[str, Budget] = {
    "tiny": Budget("tiny", iterations=2, eval_points=1, eval_seconds=0.3, seeds=2, train_seeds=1, trials=2,
                   sprint_seconds=0.3,
                   train={"ppo": {"num_envs": 16, "unroll_length": 8, "num_minibatches": 2,
                                  "update_epochs": 1}, "network": _TINY_NET}),
    "small": Budget("small", iterations=30, eval_points=3, eval_seconds=8.0, seeds=3, train_seeds=1,
                    trials=5, train={"ppo": {"num_envs": 64, "unroll_length": 32, "num_minibatches": 4,
                                             "update_epochs": 4}}),
    "full": Budget("full", iterations=3000, eval_points=20, eval_seconds=None, seeds=3, train_seeds=3,
                   trials=5, train={"ppo": {"num_envs": 256, "unroll_length": 32, "num_minibatches": 4,
                                            "update_epochs": 4}}),
}


@dataclasses.dataclass(frozen=True)
class RunSpec:
  """One training run a study needs (shared between studies when the specs are equal).

  Attributes:
    name: run folder stem (``<runs>/<name>_<budget>``).
    clips: ``train_imitation``'s ``clips`` (``"builtin"``, patterns, files).
    train: TrainConfig overrides on top of the budget's (e.g. ``{"vq": {"beta": 0.5}}``).
    env: ImitationEnvConfig overrides (nested dicts, e.g. ``{"action_space": "delta_q"}`` or
      ``{"termination": {"early_termination": False}}``).
    seed: training seed.
  """

  name: str
  clips: str | tuple[str, ...] = MAIN_CLIPS
  train: Mapping[str, Any] = dataclasses.field(default_factory=dict)
  env: Mapping[str, Any] = dataclasses.field(default_factory=dict)
  seed: int = 0


# ------------------------------------------------------------------------------------------ arguments


def make_parser(description: str) -> argparse.ArgumentParser:
  """The common arguments: ``--budget``, ``--out``, ``--runs``."""
  parser = argparse.ArgumentParser(description=description)
  parser.add_argument("--budget", default="small", choices=sorted(BUDGETS),
                      help="small: minutes on 2 cores; full: hours (what the paper's claim needs)")
  parser.add_argument("--out", required=True, type=Path, help="output folder (PNG, CSV, results.json)")
  parser.add_argument("--runs", type=Path, default=None,
                      help="folder of the training runs, shared between studies (default: OUT/runs)")
  return parser


def budget_of(name: str) -> Budget:
  """The budget called ``name``.

  Raises:
    ValueError: an unknown name.
  """
  if name not in BUDGETS:
    raise ValueError(f"--budget {name!r}: expected one of {sorted(set(BUDGETS) - set(HIDDEN_BUDGETS))}")
  return BUDGETS[name]


def runs_dir(args: argparse.Namespace) -> Path:
  """``--runs`` or ``OUT/runs``."""
  return Path(args.runs) if args.runs is not None else Path(args.out) / "runs"


# ------------------------------------------------------------------------------------------- training


BASE_CONFIG = "stage1_cpu"  # the bundled CPU-tuned stage-1 config (vqloco/configs) every study starts from


def _base_values() -> dict[str, Any]:
  return read_config_file(BASE_CONFIG)


def train_config(budget: Budget, spec: RunSpec) -> TrainConfig:
  """The bundled CPU config with the budget's and the spec's overrides, its seed and the budget's iterations
  as the schedule length (kickstarting over the first third); one checkpoint per evaluation point."""
  base = {k: v for k, v in _base_values().items() if k != "env"}
  values = _merge(_merge(base, dict(budget.train)), dict(spec.train))
  every = max(1, budget.iterations // budget.eval_points)
  values = _merge(values, {"seed": spec.seed, "checkpoint_every": every,
                           "ppo": {"num_iterations": budget.iterations,
                                   "teacher_iterations": max(1, budget.iterations // 3)}})
  return TrainConfig.from_dict(values)


def env_config(spec: RunSpec) -> Any:
  """The bundled CPU config's env settings with the spec's overrides."""
  return policy_io.env_config_from_dict(_merge(dict(_base_values().get("env", {})), dict(spec.env)))


def segment_ends(budget: Budget) -> list[int]:
  """Iterations after which the main run is evaluated: ``eval_points`` evenly spread, ending at the
  budget's iterations (e.g. 12 iterations, 3 points: [4, 8, 12])."""
  points = min(budget.eval_points, budget.iterations)
  ends = [int(math.ceil(budget.iterations * (i + 1) / points)) for i in range(points)]
  return sorted(set(ends))


def done_iterations(run_dir: Path) -> int:
  """Iterations a run directory holds (from its summary.json; 0 when there is none)."""
  path = Path(run_dir) / SUMMARY_FILE
  if not path.is_file():
    return 0
  try:
    return int(json.loads(path.read_text())["iterations"])
  except (ValueError, KeyError) as e:
    raise ValueError(f"{path}: not a train_imitation summary ({e})") from e


SegmentHook = Callable[[Path, dict[str, Any]], None]


def ensure_run(
    spec: RunSpec, budget: Budget, root: Path, on_segment: SegmentHook | None = None, log: Callable = print
) -> Path:
  """Trains ``spec`` under ``budget`` in ``root`` unless the run is there already; returns the run dir.

  With ``on_segment`` the run is trained up to each of :func:`segment_ends` in turn (resuming between
  them) and ``on_segment(run_dir, summary)`` runs after each segment this call trains, e.g. an evaluation
  for a learning curve; without it the run trains in one go (each segment re-traces the trainer, ~1 min).

  Raises:
    ValueError: the folder holds a run of another config (``train_imitation`` names the differences).
  """
  run_dir = Path(root) / f"{spec.name}_{budget.name}"
  config, env = train_config(budget, spec), env_config(spec)
  ends = segment_ends(budget) if on_segment is not None else [budget.iterations]
  for end in ends:
    if done_iterations(run_dir) >= end:
      continue
    log(f"[train] {run_dir.name}: to iteration {end} of {budget.iterations}")
    summary = imitation.train_imitation(config, clips=spec.clips, run_dir=run_dir, iterations=end,
                                        resume=True, progress=False, env_config=env, eval_every=0)
    if on_segment is not None:
      on_segment(run_dir, summary)
  return run_dir


def _merge(base: dict[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
  """Nested-dict merge (``extra`` wins), without touching either input."""
  out = dict(base)
  for key, value in extra.items():
    if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
      out[key] = _merge(dict(out[key]), value)
    else:
      out[key] = value
  return out


# ------------------------------------------------------------------------------------------ clips


def run_clips(run_dir: Path) -> list[clip_lib.MotionClip]:
  """The clips a run trained on."""
  return imitation.read_run_clips(run_dir)


def clip_by_name(clips: Sequence[clip_lib.MotionClip], name: str) -> clip_lib.MotionClip:
  """The clip called ``name``.

  Raises:
    ValueError: no such clip (the message lists the names).
  """
  for clip in clips:
    if clip.name == name:
      return clip
  raise ValueError(f"no clip named {name!r}; the clips are {[c.name for c in clips]}")


def slice_clip(clip: clip_lib.MotionClip, start: int, stop: int) -> clip_lib.MotionClip:
  """Frames ``[start, stop)`` of ``clip`` as a clip named ``<name>[start:stop]`` (not looping).

  Raises:
    ValueError: an empty or out-of-range slice.
  """
  if not 0 <= start < stop - 1 < clip.num_frames:
    raise ValueError(f"slice [{start}:{stop}] of clip {clip.name!r} ({clip.num_frames} frames): expected "
                     f"0 <= start < stop - 1 < {clip.num_frames}")
  return clip_lib.MotionClip(
      name=f"{clip.name}[{start}:{stop}]", source=f"{clip.source}[{start}:{stop}]", fps=clip.fps,
      root_pos=clip.root_pos[start:stop], root_quat=clip.root_quat[start:stop],
      joint_pos=clip.joint_pos[start:stop], gait=clip.gait[start:stop], loop=False,
  )


def shared_clip_file(relative: str) -> Path | None:
  """``<shared data>/<relative>`` when the shared data folder and the file exist, else None."""
  folder = paths.shared_data_dir()
  if folder is None:
    return None
  path = Path(folder) / relative
  return path if path.is_file() else None


# ------------------------------------------------------------------------------------------ outputs


def output_dir(args: argparse.Namespace) -> Path:
  """``--out``, created."""
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  return out


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
  """Writes dict rows (the union of their keys as header, in first-seen order) atomically."""
  keys: list[str] = []
  for row in rows:
    keys += [k for k in row if k not in keys]
  buffer = io.StringIO()
  writer = csv.DictWriter(buffer, fieldnames=keys, restval="", lineterminator="\n")
  writer.writeheader()
  writer.writerows(rows)
  fileio.write_text_atomic(path, buffer.getvalue())
  return path


def read_csv(path: Path) -> list[dict[str, str]]:
  """The rows of a CSV written by :func:`write_csv`."""
  with open(path, newline="") as f:
    return list(csv.DictReader(f))


def write_json(path: Path, payload: Mapping[str, Any]) -> Path:
  """Writes JSON atomically (NaN becomes null)."""
  fileio.write_text_atomic(path, json.dumps(_plain(payload), indent=2, allow_nan=False) + "\n")
  return path


def _plain(value: Any) -> Any:
  if isinstance(value, Mapping):
    return {str(k): _plain(v) for k, v in value.items()}
  if isinstance(value, (list, tuple)):
    return [_plain(v) for v in value]
  if isinstance(value, (np.generic, np.ndarray)):
    return _plain(value.tolist())
  if isinstance(value, float) and not math.isfinite(value):
    return None
  if isinstance(value, Path):
    return str(value)
  return value


def figure_axes(rows: int = 1, cols: int = 1, size: tuple[float, float] = (6.0, 3.5), **kwargs: Any):
  """``(fig, axes)`` from matplotlib's non-interactive backend (``axes`` squeezed like plt.subplots)."""
  import matplotlib  # noqa: PLC0415

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # noqa: PLC0415

  return plt.subplots(rows, cols, figsize=(size[0] * cols, size[1] * rows), **kwargs)


def plot_band(
    ax: Any, time_s: np.ndarray, values: np.ndarray, color: str, label: str, style: str = "--"
) -> tuple[np.ndarray, np.ndarray]:
  """Plots mean ± std over trials of ``values`` ([N, T], NaN where a trial is over) against ``time_s``
  ([T]); returns (mean [T], std [T]), NaN where no trial is left."""
  values = np.asarray(values, np.float64)
  counted = np.isfinite(values).any(axis=0)
  filled = np.where(np.isfinite(values), values, 0.0)
  n = np.maximum(np.isfinite(values).sum(axis=0), 1)
  mean = np.where(counted, filled.sum(axis=0) / n, np.nan)
  squared = np.where(np.isfinite(values), (values - mean) ** 2, 0.0)
  std = np.sqrt(np.where(counted, squared.sum(axis=0) / n, np.nan))
  ax.plot(time_s, mean, style, color=color, label=label)
  ax.fill_between(time_s, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)
  return mean, std


def save_figure(fig: Any, path: Path) -> Path:
  """Saves ``fig`` as PNG (tight layout, 120 dpi) and closes it."""
  import matplotlib.pyplot as plt  # noqa: PLC0415

  fig.tight_layout()
  fig.savefig(path, dpi=120)
  plt.close(fig)
  return path


def finish(out: Path, study: str, budget: Budget, payload: Mapping[str, Any]) -> dict[str, Any]:
  """Writes ``out/results.json`` (``{"study", "budget", ...payload}``) and returns it."""
  result = {"study": study, "budget": budget.name, **payload}
  write_json(out / RESULTS_FILE, result)
  return json.loads((out / RESULTS_FILE).read_text())


# ------------------------------------------------------------------------------------- the main run

MAIN_RUN = RunSpec("main")  # all built-in clips, the bundled config (PS + ET, Δq̇): shared by every study
GAIT_CURVE_FILE = "gait_curve.csv"  # in the main run's folder: the per-gait return at each segment end
_RECORDERS: dict[tuple[str, float | None], Any] = {}


def main_run_spec(seed: int = 0) -> RunSpec:
  """The main run with training seed ``seed``."""
  return dataclasses.replace(MAIN_RUN, name="main" if seed == 0 else f"main_seed{seed}", seed=seed)


def ensure_main_run(budget: Budget, root: Path, seed: int = 0, log: Callable = print) -> Path:
  """The main run (trained if needed); seed 0 records its per-gait learning curve while it trains."""
  hook = (lambda run_dir, summary: record_gait_point(run_dir, summary, budget)) if seed == 0 else None
  return ensure_run(main_run_spec(seed), budget, root, on_segment=hook, log=log)


def record_gait_point(run_dir: Path, summary: Mapping[str, Any], budget: Budget) -> dict[str, Any]:
  """Evaluates the run's latest policy on every clip (randomization off, deterministic) and appends the
  per-gait normalized return to ``run_dir/gait_curve.csv``; returns the new row."""
  from experiments import rollout  # noqa: PLC0415

  policy = policy_io.load_policy(run_dir)
  clips = run_clips(run_dir)
  key = (str(Path(run_dir).resolve()), budget.eval_seconds)
  if key not in _RECORDERS:
    _RECORDERS[key] = rollout.make_recorder(clips, policy.run.env, policy.nets, randomization=False,
                                            max_seconds=budget.eval_seconds)
  recorder = _RECORDERS[key]
  traj = recorder.record(policy, range(len(clips)))
  in_clip = rollout.clip_steps(traj, [c.duration for c in clips], recorder.env.dt)
  per_gait = rollout.per_gait_return(traj, in_clip, clip_lib.GAITS)
  row = {"iteration": int(summary["iterations"]), "env_steps": int(summary["env_steps"]),
         "walltime_h": float(summary["walltime_s"]) / 3600.0}
  row.update({f"return_{g}": per_gait.get(g, float("nan")) for g in clip_lib.GAITS})
  path = Path(run_dir) / GAIT_CURVE_FILE
  old = [r for r in read_csv(path) if int(r["iteration"]) < row["iteration"]] if path.is_file() else []
  write_csv(path, old + [row])
  return row


def read_gait_curve(run_dir: Path) -> list[dict[str, float]]:
  """The main run's per-gait learning curve (rows of floats, by iteration).

  Raises:
    FileNotFoundError: the run was trained without recording it.
  """
  path = Path(run_dir) / GAIT_CURVE_FILE
  if not path.is_file():
    raise FileNotFoundError(f"{path}: no per-gait learning curve (train the run via ensure_main_run)")
  rows = [{k: float(v) if v not in ("", "nan") else float("nan") for k, v in r.items()}
          for r in read_csv(path)]
  return sorted(rows, key=lambda r: r["iteration"])
