"""Stage-1 training throughput of 1 process x 2 devices against 2 processes x 1 device (vqloco launch), in
interleaved rounds on the same config, plus the gradient all-reduce each way (benchmarks/allreduce.py).

Every round trains a fresh run of ``--iterations`` iterations each way through the real command
(``vqloco --cpu-devices 2 train-imitation`` and ``vqloco launch --processes 2 -- train-imitation``) and reads
``train/env_steps_per_s`` of its iterations after the first ``--skip`` (compilation, warm-up) from
metrics.csv. A first, untimed round compiles both into the persistent cache. Alternating the two in every
round lets the host's drift (other runs sharing the cores) hit both alike.

  python benchmarks/scaling.py --rounds 3 --iterations 8 --json benchmarks/results/scaling.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MODES = {
    "1 process x 2 devices": ["--cpu-devices", "2"],
    "2 processes x 1 device": ["launch", "--processes", "2", "--", "--cpu-devices", "1"],
    "2 processes x 1 device, unpinned": ["launch", "--processes", "2", "--no-pin", "--", "--cpu-devices", "1"],
}
BASELINE, PINNED = list(MODES)[:2]  # two_over_one: pinned 2 processes over 1 process x 2 devices


def _env() -> dict[str, str]:
  env = {k: v for k, v in os.environ.items() if not k.startswith("VQLOCO_") or k == "VQLOCO_JAX_CACHE"}
  env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
  return env


def train(mode: str, out: Path, args: argparse.Namespace) -> list[float]:
  """env steps/s of one fresh run's iterations after the first ``args.skip``."""
  shutil.rmtree(out, ignore_errors=True)
  argv = [sys.executable, "-m", "vqloco.cli", *MODES[mode], "train-imitation", "--config", args.config,
          "--clips", args.clips, "--out", str(out), "--iterations", str(args.iterations), "--eval-every", "0",
          "--set", f"checkpoint_every={10 * args.iterations}"]
  result = subprocess.run(argv, env=_env(), capture_output=True, text=True)
  if result.returncode != 0:
    raise SystemExit(f"scaling: {mode} failed: {result.stderr[-2000:]}")
  sys.path.insert(0, str(ROOT))
  from vqloco.training import metrics_log  # noqa: PLC0415

  rates = metrics_log.read_metrics(out)["train/env_steps_per_s"][args.skip:]
  return [float(r) for r in rates if r == r]


def allreduce(mode: str, out: Path, config: str) -> dict:
  script = str(ROOT / "benchmarks" / "allreduce.py")
  if mode.startswith("1 process"):
    argv = [sys.executable, script, "--cpu-devices", "2", "--config", config, "--json", str(out)]
  else:  # vqloco launch runs vqloco commands; the library's launcher runs the script
    code = ("import sys; from vqloco import launch; "
            f"argv = [sys.executable, {script!r}, '--config', {config!r}, '--json', {str(out)!r}]; "
            "sys.exit(launch.launch([argv] * 2, launch.child_environments(2, launch.free_port())))")
    argv = [sys.executable, "-c", code]
  result = subprocess.run(argv, env=_env(), capture_output=True, text=True)
  if result.returncode != 0:
    raise SystemExit(f"scaling: all-reduce {mode} failed: {result.stderr[-2000:]}")
  return json.loads(out.read_text())


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--config", default="stage1_cpu")
  parser.add_argument("--clips", default="builtin")
  parser.add_argument("--rounds", type=int, default=3)
  parser.add_argument("--iterations", type=int, default=8)
  parser.add_argument("--skip", type=int, default=2, help="first iterations of a run left out")
  parser.add_argument("--work", default="/tmp/vqloco_scaling", help="scratch folder for the runs")
  parser.add_argument("--json", default=None)
  args = parser.parse_args()
  work = Path(args.work)
  work.mkdir(parents=True, exist_ok=True)
  for i, mode in enumerate(MODES):  # compile every mode into the persistent cache
    t0 = time.perf_counter()
    train(mode, work / f"warmup{i}", argparse.Namespace(**{**vars(args), "iterations": 2}))
    print(f"warm-up {mode}: {time.perf_counter() - t0:.0f} s", flush=True)
  rates: dict[str, list[float]] = {mode: [] for mode in MODES}
  per_round = []
  for r in range(args.rounds):
    row = {}
    for i, mode in enumerate(MODES if r % 2 == 0 else reversed(list(MODES))):
      got = train(mode, work / f"run{i}", args)
      rates[mode] += got
      row[mode] = float(np.median(got))
    per_round.append(row)
    print(f"round {r + 1}/{args.rounds}: " + ", ".join(f"{m} {v:.0f}" for m, v in row.items()), flush=True)
  comm = {mode: allreduce(mode, work / f"allreduce{i}.json", args.config) for i, mode in enumerate(MODES)
          if mode in (BASELINE, PINNED)}
  one, two = (float(np.median(rates[m])) for m in (BASELINE, PINNED))
  result = dict(config=args.config, clips=args.clips, rounds=args.rounds, iterations=args.iterations,
                skip=args.skip, median_env_steps_per_s={m: float(np.median(v)) for m, v in rates.items()},
                samples=rates, per_round=per_round, two_over_one=two / one, allreduce=comm,
                cpu_count=os.cpu_count())
  print(json.dumps({k: v for k, v in result.items() if k != "samples"}, indent=2))
  if args.json:
    Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
  main()
