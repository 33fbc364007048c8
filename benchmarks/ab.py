"""Side-by-side A/B of stage-1 or stage-2 settings, ranked by window means of the periodic evaluations.

Every arm is warm-started from the same trained checkpoint (``--init-from``; stage 1: by default the
committed long-run state; stage 2: a train-gait run, whose stage 1 and demos the arms reuse), so an A/B tests
what a setting does to a policy that already does the easy part, at the source's cost per iteration; each arm
runs ``--seeds`` seeds (the seed changes the fresh envs' resets, clips or targets, domain draws and pushes)
for ``--iterations`` iterations with evaluations every ``--eval-every`` iterations (stage 1: nominal and the
evaluation protocol's randomized block; stage 2: ``train-gait --eval-every``, under the randomization as
trained: velocity tracking, heights, the stick square). The table ranks the arms by the mean, over seeds, of
each seed's mean over its evaluations in the last ``--window`` iterations; the spread is the range over
seeds. One final deterministic evaluation cannot rank settings that differ by < 0.1.

  python benchmarks/ab.py --arm control= --arm lr_floor_1e-5=ppo.min_learning_rate=1e-5 \\
      --seeds 1 2 --iterations 600 --parallel 2 --out benchmarks/results/ab_lr_floor
  python benchmarks/ab.py --stage 2 --init-from runs/stage2_max/gait --arm control= \\
      --arm height5=env.reward.coef_height=5 --iterations 200 --eval-every 25 --window 100 \\
      --out benchmarks/results/ab_stage2_height5

``--arm NAME=KEY=VALUE[,KEY=VALUE...]`` (``NAME=`` alone: the source run's own settings). ``--arm-clips
NAME=SPEC[,SPEC...]`` trains a stage-1 arm on other clips (e.g. the floor-repaired real Max clips, RESULTS.md
E34) while every arm is evaluated on the source's clips. ``--clip-group NAME=PATTERN[,PATTERN...]`` (stage
1) adds columns for the window means over the clips whose names match (fnmatch, e.g. ``real=dog_*``), from the
runs' per-clip evaluation records (``evals.jsonl``; runs from before it: the records kept in their
checkpoints). Rerunning a command with finished runs only remakes the table; rerunning it with a larger
``--iterations`` continues every run to the new budget (``--resume``) and remakes it. Runs go to
``--runs-dir`` (git-ignored); the table (``ab.md``), the per-run window means (``ab.json``) to ``--out``.
"""

from __future__ import annotations

import argparse
import fnmatch
import functools
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
GAITS = ("stand", "walk", "run", "jump", "sit")
# (key, column title) of the table; the first key ranks the arms.
STAGE1_KEYS = [("eval_randomized/normalized_return", "randomized all")] + [
    (f"eval_randomized/normalized_return_{g}", g) for g in GAITS] + [("eval/normalized_return", "nominal all")]
STAGE2_KEYS = [("eval/velocity_tracking", "Fig. 9 all"), ("eval/velocity_tracking_le_1_5", "Fig. 9 <= 1.5"),
               ("eval/height_sit", "sit height m"), ("eval/height_walk", "walk height m"),
               ("eval/apex_walk", "walk apex m"), ("eval/apex_jump", "jump apex m"),
               ("eval/square_heading_error_deg", "square heading deg"),
               ("eval/square_speed_error_m_s", "square speed m/s"), ("eval/fall_fraction", "falls")]


def parse_arm(text: str) -> tuple[str, list[str]]:
  """``NAME=KEY=VALUE,KEY=VALUE`` -> (NAME, ["KEY=VALUE", ...])."""
  if "=" not in text:
    raise SystemExit(f"--arm {text!r}: expected NAME= or NAME=KEY=VALUE[,KEY=VALUE...]")
  name, rest = text.split("=", 1)
  items, depth, current = [], 0, ""
  for ch in rest:  # commas inside brackets belong to a value: env.targets.sit_speed_range=[0.0,0.0]
    depth += (ch in "[(") - (ch in "])")
    if ch == "," and depth == 0:
      items.append(current)
      current = ""
    else:
      current += ch
  return name, [s for s in items + [current] if s]


def source_config_file(source: Path, path: Path, stage: int = 1) -> Path:
  """The source run's training + env config as a config file train-imitation / train-gait reads
  (``--config``)."""
  sys.path.insert(0, str(REPO))
  from vqloco.training import gait, policy_io  # noqa: PLC0415

  run = policy_io.load_run_config(source) if stage == 1 else gait.load_gait_run_config(source)
  path.parent.mkdir(parents=True, exist_ok=True)
  path.write_text(json.dumps({**run.train.to_dict(), "env": policy_io.env_config_to_dict(run.env)}, indent=2))
  return path


def run_command(source: Path, run_dir: Path, overrides: list[str], seed: int, iterations: int,
                eval_every: int, episodes: int, devices: int, stage: int = 1,
                clips: list[str] | None = None, eval_on_source_clips: bool = False,
                resume: bool = False) -> list[str]:
  """The ``vqloco`` command line of one arm's seed (``episodes``: randomized evaluation episodes). Stage 1:
  ``clips`` trains the arm on other clips than the source's (a clip spec list); ``eval_on_source_clips``
  evaluates it on the source's clips (``--eval-clips``), so arms of an A/B of training data are ranked on
  the same motions. ``resume``: continue the arm's existing run (same settings) up to the new budget."""
  sys.path.insert(0, str(REPO))
  from vqloco.training import checkpoint, gait  # noqa: PLC0415

  start = checkpoint.latest_step(source)
  config = source_config_file(source, run_dir.parent / "source_config.json", stage)
  head = [sys.executable, "-m", "vqloco.cli", "--cpu-devices", str(devices)]
  common = ["--out", str(run_dir), "--init-from", str(source), "--config", str(config),
            "--iterations", str(start + iterations), "--eval-every", str(eval_every), "--set", f"seed={seed}"]
  if stage == 1:
    cmd = head + ["train-imitation", *common, "--clips", *(clips or [str(source / "clips.npz")]),
                  "--eval-randomized-episodes", str(episodes)]
    if eval_on_source_clips:
      cmd += ["--eval-clips", str(source / "clips.npz")]
  else:
    run = gait.load_gait_run_config(source)
    cmd = head + ["train-gait", *common, "--stage1", str(run.stage1["run_dir"]), "--demos", str(run.demos["path"]),
                  "--eval-episodes", str(episodes)]
  for o in overrides:
    cmd += ["--set", o]
  return cmd + (["--resume"] if resume else [])


def needs_more(source: Path, run_dir: Path, iterations: int) -> bool:
  """Whether a finished arm's run stopped short of the source's checkpoint + ``iterations``: an A/B rerun with
  a larger ``--iterations`` continues its runs (``--resume``) instead of skipping them."""
  sys.path.insert(0, str(REPO))
  from vqloco.training import checkpoint  # noqa: PLC0415

  if not Path(source).is_dir() or not Path(run_dir).is_dir():
    return False
  start, done = checkpoint.latest_step(source), checkpoint.latest_step(run_dir)
  return start is not None and done is not None and done < start + iterations


@functools.lru_cache(maxsize=64)
def _read_metrics_at(run_dir: str, mtime_ns: int) -> dict:
  sys.path.insert(0, str(REPO))
  from vqloco.training import metrics_log as logging_lib  # noqa: PLC0415

  return logging_lib.read_metrics(run_dir)


def read_metrics(run_dir: Path) -> dict:
  """metrics_log.read_metrics of a run, read once per version of its metrics.csv (the table asks for ~20
  columns of each run)."""
  sys.path.insert(0, str(REPO))
  from vqloco.training import metrics_log as logging_lib  # noqa: PLC0415

  csv = Path(run_dir) / logging_lib.METRICS_CSV
  return _read_metrics_at(str(run_dir), csv.stat().st_mtime_ns if csv.is_file() else -1)


def window_mean(run_dir: Path, window: int, key: str) -> float:
  m = read_metrics(run_dir)
  if key not in m:
    return float("nan")
  ok = np.isfinite(m[key])
  steps, values = m["step"][ok], m[key][ok]
  sel = steps > steps.max() - window if len(steps) else ok[:0]
  return float(np.mean(values[sel])) if sel.any() else float("nan")


def eval_records(run_dir: Path) -> list[dict]:
  """A stage-1 run's per-clip evaluation records, ``[{"step", "record"}]`` by step: its ``evals.jsonl``, or
  for a run from before that file, the record kept in each of its checkpoints (that of the last evaluation
  at or before the checkpoint, placed at that evaluation's step in ``metrics.csv``)."""
  sys.path.insert(0, str(REPO))
  from vqloco.training import checkpoint  # noqa: PLC0415
  from vqloco.training import metrics_log as logging_lib  # noqa: PLC0415

  records = logging_lib.read_eval_records(run_dir)
  if records or not (run_dir / logging_lib.METRICS_CSV).is_file():
    return records
  m = read_metrics(run_dir)
  evals = m["step"][np.isfinite(m.get("eval/normalized_return", np.full(len(m["step"]), np.nan)))]
  out = {}
  for step in checkpoint.all_steps(run_dir):
    extra = checkpoint.load_extra_json(run_dir, step) or {}
    before = evals[evals <= step]
    if extra.get("eval") and len(before):
      out[int(before.max())] = extra["eval"]
  return [{"step": k, "record": out[k]} for k in sorted(out)]


def group_return(record: dict, prefix: str, patterns: list[str]) -> float:
  """The mean normalized return over the clips of one evaluation block (``prefix``: ``eval`` nominal,
  ``eval_randomized``) whose names match any of ``patterns``; nan when none does."""
  clips = record.get("clips") or {}
  if "blocks" in record:  # {prefix: {clip: row}}, the blocks named
    clips = clips.get(prefix, {})
  else:  # records from before "blocks": several blocks {prefix: {clip: row}}; one (nominal) {clip: row}
    by_block = clips and all(k in ("eval", "eval_randomized") and isinstance(v, dict) for k, v in clips.items())
    if by_block:
      clips = clips.get(prefix, {})
    elif prefix != "eval":
      return float("nan")
  values = [row["normalized_return"] for name, row in clips.items()
            if isinstance(row, dict) and "normalized_return" in row
            and any(fnmatch.fnmatchcase(name, p) for p in patterns)]
  return float(np.mean(values)) if values else float("nan")


def window_group_mean(run_dir: Path, window: int, prefix: str, patterns: list[str]) -> float:
  """:func:`window_mean` of :func:`group_return` over a run's evaluation records (the window ends at the
  run's last logged iteration)."""
  records = eval_records(run_dir)
  if not records:
    return float("nan")
  last = int(read_metrics(run_dir)["step"].max())
  values = [group_return(r["record"], prefix, patterns) for r in records if r["step"] > last - window]
  values = [v for v in values if np.isfinite(v)]
  return float(np.mean(values)) if values else float("nan")


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--arm", action="append", required=True, help="NAME=KEY=VALUE[,KEY=VALUE...]")
  parser.add_argument("--stage", type=int, choices=[1, 2], default=1)
  parser.add_argument("--init-from", default=None,
                      help="the source run (stage 1 default: the committed long-run state; stage 2: required)")
  parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
  parser.add_argument("--iterations", type=int, default=600)
  parser.add_argument("--eval-every", type=int, default=100)
  parser.add_argument("--episodes", type=int, default=None,
                      help="randomized evaluation episodes per clip / command (default: 4 stage 1, 2 stage 2)")
  parser.add_argument("--window", type=int, default=300, help="iterations of the ranking window (the last ones)")
  parser.add_argument("--parallel", type=int, default=2, help="runs at a time (each on one CPU device)")
  parser.add_argument("--out", required=True)
  parser.add_argument("--runs-dir", default=str(REPO / "runs" / "ab"))
  parser.add_argument("--arm-clips", action="append", default=[], metavar="NAME=SPEC[,SPEC...]",
                      help="stage 1: arm NAME trains on these clips instead of the source's; then every arm is "
                           "evaluated on the source's clips (--eval-clips)")
  parser.add_argument("--clip-group", action="append", default=[], metavar="NAME=PATTERN[,PATTERN...]",
                      help="stage 1: also rank by the window means over the clips matching (fnmatch), "
                           "randomized and nominal, e.g. real=dog_*")
  args = parser.parse_args(argv)
  groups = {}
  for text in args.clip_group:
    name, _, spec = text.partition("=")
    if not name or not spec or args.stage != 1:
      parser.error(f"--clip-group {text!r}: expected NAME=PATTERN[,PATTERN...], stage 1 only")
    groups[name] = spec.split(",")
  if args.init_from is None:
    if args.stage == 2:
      parser.error("--stage 2 needs --init-from (a train-gait run)")
    args.init_from = str(REPO / "benchmarks" / "long_run" / "state")
  episodes = args.episodes or (4 if args.stage == 1 else 2)
  source, out, runs = Path(args.init_from), Path(args.out), Path(args.runs_dir) / Path(args.out).name
  arms = dict(parse_arm(a) for a in args.arm)
  arm_clips = {}
  for text in args.arm_clips:
    name, _, spec = text.partition("=")
    if name not in arms or not spec or args.stage != 1:
      parser.error(f"--arm-clips {text!r}: expected NAME=SPEC[,SPEC...] naming an --arm, stage 1 only")
    arm_clips[name] = spec.split(",")
  # Seed-major order: an A/B stopped part-way has whole seeds of every arm, not every seed of the first arms.
  jobs = [(name, seed, runs / f"{name}_s{seed}") for seed in args.seeds for name in arms]
  pending, active, t0 = list(jobs), [], time.time()
  while pending or active:
    while pending and len(active) < args.parallel:
      name, seed, run_dir = pending.pop(0)
      resume = (run_dir / "summary.json").is_file()
      if resume and not needs_more(source, run_dir, args.iterations):
        continue
      run_dir.parent.mkdir(parents=True, exist_ok=True)
      cmd = run_command(source, run_dir, arms[name], seed, args.iterations, args.eval_every, episodes, 1,
                        args.stage, arm_clips.get(name), eval_on_source_clips=bool(arm_clips), resume=resume)
      log = open(run_dir.with_suffix(".log"), "a" if resume else "w")
      active.append((subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT), run_dir))
      print(f"[{(time.time() - t0) / 60:5.1f} min] started {run_dir.name}", flush=True)
    time.sleep(10)
    for proc, run_dir in list(active):
      if proc.poll() is not None:
        active.remove((proc, run_dir))
        print(f"[{(time.time() - t0) / 60:5.1f} min] {run_dir.name} ended with {proc.returncode}", flush=True)
  rows = []
  columns = STAGE1_KEYS if args.stage == 1 else STAGE2_KEYS
  group_columns = [(f"group:{g}:{prefix}", f"{g} {title}") for g in groups
                   for prefix, title in (("eval_randomized", "randomized"), ("eval", "nominal"))]
  columns = columns[:-1] + group_columns + columns[-1:]
  keys = [k for k, _ in columns]

  def measure(run_dir: Path, key: str) -> float:
    if key.startswith("group:"):
      _, group, prefix = key.split(":")
      return window_group_mean(run_dir, args.window, prefix, groups[group])
    return window_mean(run_dir, args.window, key)

  for name in arms:
    per_seed = {seed: {k: measure(runs / f"{name}_s{seed}", k) for k in keys} for seed in args.seeds}
    clips = [f"clips={','.join(arm_clips[name])}"] if name in arm_clips else []
    row = {"arm": name, "overrides": arms[name] + clips, "seeds": per_seed}
    for k in keys:
      vals = np.array([per_seed[s][k] for s in args.seeds])
      row[k] = {"mean": float(np.nanmean(vals)), "min": float(np.nanmin(vals)), "max": float(np.nanmax(vals))}
    rows.append(row)
  rows.sort(key=lambda r: -r[keys[0]]["mean"])
  out.mkdir(parents=True, exist_ok=True)
  (out / "ab.json").write_text(json.dumps({"stage": args.stage, "source": str(source), "iterations": args.iterations,
                                           "window": args.window, "seeds": args.seeds, "clip_groups": groups,
                                           "arms": rows}, indent=2))
  lines = [f"A/B (stage {args.stage}) from `{source}` + {args.iterations} iterations, seeds {args.seeds}; window "
           f"means of the last {args.window} iterations' evaluations (mean over seeds, [min, max] for the first "
           f"and last columns)", "",
           "| arm | overrides | " + " | ".join(title for _, title in columns) + " |",
           "| --- | --- | " + " | ".join("---" for _ in columns) + " |"]
  for r in rows:
    cell = lambda k: f"{r[k]['mean']:.3f} [{r[k]['min']:.3f}, {r[k]['max']:.3f}]"  # noqa: E731
    lines.append(f"| {r['arm']} | `{' '.join(r['overrides']) or '(source)'}` | {cell(keys[0])} | "
                 + " | ".join(f"{r[k]['mean']:.3f}" for k in keys[1:-1]) + f" | {cell(keys[-1])} |")
  (out / "ab.md").write_text("\n".join(lines) + "\n")
  print("\n".join(lines))
  return 0


if __name__ == "__main__":
  sys.exit(main())
