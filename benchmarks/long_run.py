"""The long stage-1 run (the dynamic-skills recipe on the whole built-in library + the real Max clips): start,
snapshot into the repository, resume on a fresh machine, and its curves.

The run trains in a git-ignored folder (``runs/long_s1/run`` by default). ``snapshot`` copies its resumable
state -- ``config.json``, ``clips.npz``, ``metrics.csv`` and the newest complete orbax checkpoint (the whole
training state: parameters, optimizer, normaliser, sampler scores, env states, PRNG key; ~6 MB) -- into
``benchmarks/long_run/state/`` (committed), and writes the curves (``curves.png``, ``curves.csv``) and the
evaluation table of the newest periodic evaluation (``eval_table.md``) beside it. ``resume`` copies the
committed state back when the training folder is missing (a fresh machine) and starts the training in the
background with ``--resume``, which continues bitwise as if never interrupted.

  python benchmarks/long_run.py start      # a new run with the recipe below
  python benchmarks/long_run.py snapshot   # then: git add benchmarks/long_run && git commit
  python benchmarks/long_run.py resume     # on a fresh machine, or after a stop
  python benchmarks/long_run.py status     # iteration, env steps, hours, the newest evaluations
  python benchmarks/long_run.py ship       # evaluate the newest checkpoint and ship it as pretrained:max
  python benchmarks/long_run.py branch     # the run stopped: continue it under the current RECIPE (warm start)

``branch`` is how the recipe changes without losing the run: the stopped run's folder is kept as
``run_until_<step>``, and a new run in ``runs/long_s1/run`` starts from its newest checkpoint (``--init-from``:
parameters, optimizer, normaliser, sampler scores, iteration, env steps and wall time) on the same clips with
the RECIPE below; the earlier part's metrics go along as ``metrics_before.csv`` (committed by ``snapshot``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
RUN_DIR = REPO / "runs" / "long_s1" / "run"
STATE_DIR = REPO / "benchmarks" / "long_run" / "state"
OUT_DIR = REPO / "benchmarks" / "long_run"
# The recipe: the bundled CPU config with the paper's uniform friction draw (the evaluation protocol's), and
# from iteration 5200 on a learning-rate floor of 1e-5 (A/B E24 in RESULTS.md: window means 0.363 vs 0.342
# randomized over 2 seeds; the 1e-4 floor held the KL at 0.35 against its 0.1 target).
# From iteration 14307 on 512 envs per iteration instead of 128 (16,384 samples; A/B E30: window means 0.452 vs
# 0.446 at equal env steps and wall clock, 2 seeds each, the seeds' ranges apart).
RECIPE = ["--config", "stage1_cpu", "--set", "env.randomization.friction_power=1", "--set", "checkpoint_every=100",
          "--set", "ppo.min_learning_rate=1e-5", "--set", "ppo.num_envs=512"]
# What the run trained under before the current RECIPE (its branches), for a shipped checkpoint's provenance.
RECIPE_HISTORY = ("iterations 1-5205 without the learning-rate floor (ppo.min_learning_rate 1e-4, the config's); "
                  "branched at 5205 onto the floor 1e-5 (RESULTS.md L1, E24); iterations 5206-14307 with 128 envs "
                  "(the config's ppo.num_envs); branched at 14307 onto 512 envs (E30)")
BEFORE_METRICS = "metrics_before.csv"  # a branched run's earlier part (see the module docstring)
CLIPS = ["builtin", "MAX_CLIPS"]  # MAX_CLIPS: the shared data's lifelike_max_motions folder
# An evaluation every 100 iterations = 1.64 M env steps at 512 envs (every 400 at 128 envs before E30).
EVAL = ["--eval-every", "100", "--eval-randomized-episodes", "4"]
STATUS_WINDOW = 250  # iterations per window mean in ``status`` (4.1 M env steps at 512 envs)
CPU_DEVICES = os.environ.get("LONG_RUN_CPU_DEVICES", "2")
GAITS = ("stand", "walk", "run", "jump", "sit")


def _max_clips() -> str:
  sys.path.insert(0, str(REPO))
  from vqloco import paths  # noqa: PLC0415

  data = paths.shared_data_dir()
  if data is None:
    raise SystemExit("long_run: the shared motion data (../shared/data or $VQLOCO_DATA) is not found")
  return str(data / "lifelike_max_motions")


def _train_command(run_dir: Path, resume: bool, init_from: Path | None = None) -> list[str]:
  """The training command: a resume, a new run on the recipe's clips, or (``init_from``: branch) a new run
  on that run's clips starting from its newest checkpoint."""
  cmd = [sys.executable, "-m", "vqloco.cli", "--cpu-devices", CPU_DEVICES, "train-imitation", "--out", str(run_dir),
         "--minutes", "100000"] + EVAL
  if resume:
    return cmd + ["--resume"]
  if init_from is not None:
    return cmd + RECIPE + ["--clips", str(init_from / "clips.npz"), "--init-from", str(init_from)]
  return cmd + RECIPE + ["--clips"] + [_max_clips() if c == "MAX_CLIPS" else c for c in CLIPS]


def _launch(run_dir: Path, resume: bool, init_from: Path | None = None) -> None:
  log = run_dir.parent / "stdout.log"
  run_dir.parent.mkdir(parents=True, exist_ok=True)
  cmd = _train_command(run_dir, resume, init_from)
  with open(log, "a") as f:
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
  (run_dir.parent / "pid").write_text(f"{proc.pid}\n")
  print(f"started pid {proc.pid}: {' '.join(cmd)}\nlog: {log}")


def concat_metrics(parts: list[Path], out: Path) -> int:
  """Writes the rows of the metrics CSVs ``parts`` (missing ones skipped), in order, as one CSV ``out`` whose
  header is the union of theirs (``step`` first; empty cells where a part had no such column), so a run
  branched twice keeps every earlier part in ``metrics_before.csv``. Returns the number of rows."""
  header, rows = ["step"], []
  for part in parts:
    if not part.is_file():
      continue
    with open(part, newline="") as f:
      reader = csv.DictReader(f)
      if not reader.fieldnames or reader.fieldnames[0] != "step":
        raise SystemExit(f"long_run: {part}: expected a metrics CSV whose first column is 'step'")
      header += [k for k in reader.fieldnames if k not in header]
      rows += list(reader)
  tmp = out.with_name(out.name + ".tmp")
  with open(tmp, "w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=header, restval="")
    writer.writeheader()
    writer.writerows(rows)
  tmp.replace(out)
  return len(rows)


def _complete_steps(run_dir: Path) -> list[int]:
  folder = run_dir / "checkpoints"
  if not folder.is_dir():
    return []
  return sorted(int(p.name) for p in folder.iterdir()
                if p.name.isdigit() and (p / "commit_success.txt").is_file() and (p / "state").is_dir())


def snapshot(run_dir: Path, state_dir: Path) -> int:
  """Copies the newest complete checkpoint (+ config, clips, metrics) into ``state_dir`` atomically."""
  steps = _complete_steps(run_dir)
  if not steps:
    raise SystemExit(f"long_run: {run_dir} has no complete checkpoint yet")
  step = steps[-1]
  tmp = state_dir.with_name(state_dir.name + ".tmp")
  shutil.rmtree(tmp, ignore_errors=True)
  (tmp / "checkpoints").mkdir(parents=True)
  for name in ("config.json", "clips.npz"):
    shutil.copy2(run_dir / name, tmp / name)
  if (run_dir / BEFORE_METRICS).is_file():
    shutil.copy2(run_dir / BEFORE_METRICS, tmp / BEFORE_METRICS)
  shutil.copytree(run_dir / "checkpoints" / f"{step:012d}", tmp / "checkpoints" / f"{step:012d}")
  _copy_metrics_up_to(run_dir / "metrics.csv", tmp / "metrics.csv", step)
  old = state_dir.with_name(state_dir.name + ".old")
  shutil.rmtree(old, ignore_errors=True)
  if state_dir.exists():
    state_dir.rename(old)
  tmp.rename(state_dir)
  shutil.rmtree(old, ignore_errors=True)
  return step


def _copy_metrics_up_to(src: Path, dst: Path, step: int) -> None:
  """The CSV rows with step <= ``step`` (what a resume from that checkpoint keeps)."""
  with open(src, newline="") as f:
    rows = list(csv.reader(f))
  with open(dst, "w", newline="") as f:
    writer = csv.writer(f)
    writer.writerow(rows[0])
    writer.writerows(r for r in rows[1:] if r and int(r[0]) <= step)


def _read(run_dir: Path) -> dict[str, np.ndarray]:
  """The whole run's metrics: a branched run's earlier parts (``metrics_before.csv``, the rows before the
  branch's first step) followed by its own ``metrics.csv``; NaN where a part did not log a key."""
  sys.path.insert(0, str(REPO))
  from vqloco.training import metrics_log as logging_lib  # noqa: PLC0415

  m = logging_lib.read_metrics(run_dir)
  if not (run_dir / BEFORE_METRICS).is_file():
    return m
  b = logging_lib.read_metrics(run_dir / BEFORE_METRICS)
  keep = b["step"] < (m["step"].min() if len(m["step"]) else np.inf)
  n_before, n = int(keep.sum()), len(m["step"])
  out = {"step": np.concatenate([b["step"][keep], m["step"]])}
  for k in (set(b) | set(m)) - {"step"}:
    out[k] = np.concatenate([b[k][keep] if k in b else np.full(n_before, np.nan),
                             m[k] if k in m else np.full(n, np.nan)])
  return out


def curves(run_dir: Path, out_dir: Path) -> dict[str, float]:
  """Writes ``curves.csv`` (the evaluation rows) and ``curves.png``; returns the newest evaluation row."""
  import matplotlib  # noqa: PLC0415

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # noqa: PLC0415

  m = _read(run_dir)
  env_steps = m["train/env_steps"] / 1e6
  hours = m["train/walltime_s"] / 3600
  keys = ["eval/normalized_return", "eval/success_rate"] + [f"eval/normalized_return_{g}" for g in GAITS]
  keys += [k.replace("eval/", "eval_randomized/") for k in keys] + ["eval_randomized/jump_apex_error_m",
                                                                   "eval/jump_apex_error_m"]
  keys = [k for k in keys if k in m]
  rows = np.flatnonzero(np.isfinite(m["eval/normalized_return"])) if "eval/normalized_return" in m else []
  out_dir.mkdir(parents=True, exist_ok=True)
  with open(out_dir / "curves.csv", "w", newline="") as f:
    writer = csv.writer(f)
    writer.writerow(["iteration", "env_steps_M", "train_hours"] + keys)
    for i in rows:
      writer.writerow([int(m["step"][i]), f"{env_steps[i]:.3f}", f"{hours[i]:.3f}"]
                      + [f"{m[k][i]:.4f}" for k in keys])
  fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
  window = min(50, len(env_steps))
  smooth = np.convolve(np.nan_to_num(m["episode/normalized_return"]), np.ones(window) / window, mode="valid")
  axes[0].plot(env_steps[window - 1:], smooth, lw=1)  # trailing means
  axes[0].set(title="training episodes: normalized return (50-it mean)", xlabel="env steps (M)")
  for ax, prefix in ((axes[1], "eval"), (axes[2], "eval_randomized")):
    for g in GAITS:
      k = f"{prefix}/normalized_return_{g}"
      if k in m:
        ok = np.isfinite(m[k])
        ax.plot(env_steps[ok], m[k][ok], marker=".", label=g)
    k = f"{prefix}/normalized_return"
    if k in m:
      ok = np.isfinite(m[k])
      ax.plot(env_steps[ok], m[k][ok], "k-", lw=2, label="all")
    ax.set(title=f"{prefix}: normalized return per gait class", xlabel="env steps (M)", ylim=(0, 1))
    ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(out_dir / "curves.png", dpi=90)
  plt.close(fig)
  last = int(rows[-1]) if len(rows) else -1
  return {k: float(m[k][last]) for k in ["step", "train/env_steps", "train/walltime_s"] + keys} if last >= 0 else {}


def window_means(run_dir: Path, window_iterations: int) -> list[dict[str, float]]:
  """Means of the periodic evaluations per window of ``window_iterations`` iterations (the A/B statistic)."""
  m = _read(run_dir)
  out = []
  for prefix in ("eval", "eval_randomized"):
    k = f"{prefix}/normalized_return"
    if k not in m:
      continue
    ok = np.isfinite(m[k])
    steps = m["step"][ok]
    for lo in range(0, int(steps.max()) + 1 if len(steps) else 0, window_iterations):
      sel = (steps > lo) & (steps <= lo + window_iterations)
      if sel.any():
        row = {"block": prefix, "iterations": f"{lo + 1}-{lo + window_iterations}", "evals": int(sel.sum())}
        for g in ("",) + tuple(f"_{x}" for x in GAITS):
          key = f"{prefix}/normalized_return{g}"
          vals = m[key][ok][sel] if key in m else np.array([])
          if np.isfinite(vals).any():  # a gait class an earlier part did not evaluate has no entry
            row[g.strip("_") or "all"] = float(np.nanmean(vals))
        out.append(row)
  return out


def eval_table(run_dir: Path, step: int) -> str:
  """Markdown table of the newest periodic evaluation stored with checkpoint ``step``."""
  extra = json.loads((run_dir / "checkpoints" / f"{step:012d}" / "extra" / "extra.json").read_text())
  ev = extra.get("eval") or {}
  metrics = ev.get("metrics", {})
  lines = [f"Periodic evaluation stored with checkpoint {step} (iteration {extra['iteration']}, "
           f"{extra['env_steps'] / 1e6:.1f} M env steps, {extra['walltime_s'] / 3600:.2f} h of training):", "",
           "| gait class | nominal return | nominal success | randomized return | randomized success |",
           "| --- | ---: | ---: | ---: | ---: |"]
  for g in GAITS + ("",):
    suffix = f"_{g}" if g else ""
    cells = []
    for prefix in ("eval", "eval_randomized"):
      r = metrics.get(f"{prefix}/normalized_return{suffix}")
      s = metrics.get(f"{prefix}/success_rate{suffix}")
      cells += [f"{r:.3f}" if r is not None else "", f"{s:.2f}" if s is not None else ""]
    lines.append(f"| {g or 'all'} | " + " | ".join(cells) + " |")
  for prefix in ("eval", "eval_randomized"):
    if f"{prefix}/jump_apex_error_m" in metrics:
      lines.append(f"\n{prefix} jump apex error: {metrics[f'{prefix}/jump_apex_error_m']:.3f} m")
  return "\n".join(lines) + "\n"


def ship(run_dir: Path, name: str, eval_json: Path | None = None) -> Path:
  """Evaluates the newest complete checkpoint under the evaluation protocol (randomized and nominal, 4
  episodes per clip) into ``benchmarks/long_run/eval_<iteration>.json`` and ships it as ``pretrained:<name>``
  (vqloco.pretrained.ship_stage1) with its provenance and that evaluation. ``eval_json``: that checkpoint's
  protocol evaluation made beforehand (``vqloco evaluate-imitation RUN --json``, the defaults), shipped
  instead of evaluating again (and copied to ``eval_<iteration>.json``)."""
  sys.path.insert(0, str(REPO))
  from vqloco import pretrained  # noqa: PLC0415
  from vqloco.training import evaluate  # noqa: PLC0415

  step = _complete_steps(run_dir)[-1]
  extra = json.loads((run_dir / "checkpoints" / f"{step:012d}" / "extra" / "extra.json").read_text())
  t0 = time.time()
  if eval_json is not None:
    result = json.loads(eval_json.read_text())
    meta = result.get("meta", {})
    if (meta.get("step") != step or "randomized" not in result or "nominal" not in result
        or meta.get("episodes_randomized", 0) < evaluate.DEFAULT_EPISODES):
      raise SystemExit(f"long_run ship: {eval_json} is not the protocol evaluation (randomized + nominal, >= "
                       f"{evaluate.DEFAULT_EPISODES} episodes per clip) of checkpoint {step}")
    if eval_json.resolve() != (OUT_DIR / f"eval_{step}.json").resolve():
      shutil.copy2(eval_json, OUT_DIR / f"eval_{step}.json")
  else:
    result = evaluate.evaluate_imitation(run_dir, step=step, json_path=OUT_DIR / f"eval_{step}.json")
    print(f"evaluated checkpoint {step} in {time.time() - t0:.0f} s")
  print(evaluate.format_protocol_table(result))
  provenance = {"run": "benchmarks/long_run (python benchmarks/long_run.py start)", "iteration": step,
                "env_steps": int(extra["env_steps"]), "train_walltime_h": extra["walltime_s"] / 3600,
                "cpu_hours_2core_host": 2 * extra["walltime_s"] / 3600,
                "shipped": time.strftime("%Y-%m-%d"), "recipe": " ".join(RECIPE), "recipe_history": RECIPE_HISTORY}
  return pretrained.ship_stage1(run_dir, name, step=step, provenance=provenance, evaluation=result)


def status(run_dir: Path) -> None:
  m = _read(run_dir)
  i = -1
  print(f"iteration {int(m['step'][i])}, {m['train/env_steps'][i] / 1e6:.1f} M env steps, "
        f"{m['train/walltime_s'][i] / 3600:.2f} h training, {np.nanmedian(m['train/env_steps_per_s'][-200:]):.0f} "
        f"env steps/s (median of the last 200)")
  for row in window_means(run_dir, STATUS_WINDOW)[-6:]:
    print("  ", row)


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("action", choices=["start", "snapshot", "resume", "status", "curves", "ship", "branch"])
  parser.add_argument("--name", default="max", help="ship: the skill set's name (pretrained:NAME)")
  parser.add_argument("--run-dir", default=str(RUN_DIR))
  parser.add_argument("--state-dir", default=str(STATE_DIR))
  parser.add_argument("--eval-json", default=None,
                      help="ship: the newest checkpoint's protocol evaluation made beforehand (evaluate-imitation "
                           "--json), instead of evaluating again")
  args = parser.parse_args(argv)
  run_dir, state_dir = Path(args.run_dir), Path(args.state_dir)
  if args.action == "start":
    if run_dir.exists():
      raise SystemExit(f"long_run: {run_dir} exists; use resume")
    _launch(run_dir, resume=False)
  elif args.action == "resume":
    if not (run_dir / "config.json").is_file():
      if not (state_dir / "config.json").is_file():
        raise SystemExit(f"long_run: neither {run_dir} nor the committed state {state_dir} holds a run")
      shutil.copytree(state_dir, run_dir)
      print(f"restored {run_dir} from {state_dir} (checkpoint {_complete_steps(run_dir)[-1]})")
    _launch(run_dir, resume=True)
  elif args.action == "snapshot":
    t0 = time.time()
    step = snapshot(run_dir, state_dir)
    last = curves(run_dir, OUT_DIR)
    (OUT_DIR / "eval_table.md").write_text(eval_table(run_dir, step))
    print(f"snapshot of checkpoint {step} -> {state_dir} ({time.time() - t0:.1f} s); newest eval: "
          f"{json.dumps({k: round(v, 3) for k, v in last.items()})}")
  elif args.action == "ship":
    print(f"shipped -> {ship(run_dir, args.name, Path(args.eval_json) if args.eval_json else None)}")
  elif args.action == "branch":
    pid_file = run_dir.parent / "pid"
    if pid_file.is_file() and Path(f"/proc/{pid_file.read_text().strip()}").exists():
      raise SystemExit(f"long_run: the run (pid {pid_file.read_text().strip()}) is still training; stop it first "
                       "(kill -INT: it saves a checkpoint)")
    step = _complete_steps(run_dir)[-1]
    old = run_dir.with_name(f"{run_dir.name}_until_{step}")
    run_dir.rename(old)
    run_dir.mkdir()
    concat_metrics([old / BEFORE_METRICS, old / "metrics.csv"], run_dir / BEFORE_METRICS)
    _launch(run_dir, resume=False, init_from=old)
  elif args.action == "curves":
    print(curves(run_dir, OUT_DIR))
  else:
    status(run_dir)
  return 0


if __name__ == "__main__":
  os.environ.setdefault("PYTHONPATH", str(REPO))
  sys.exit(main())
