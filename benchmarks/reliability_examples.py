"""Runs the hostile inputs and interruptions of issue 27 through the real ``vqloco`` command, one subprocess
each, and prints every command with its exit status, seconds and stderr (one line each, the goal).

  python benchmarks/reliability_examples.py [--data ../shared/data] [--work /tmp/vqloco_reliability]

It builds a tiny stage-1 run, its demos and a tiny stage-2 run in ``--work`` first (a few minutes of CPU),
then mutates copies of the real data there (the data folder is only read).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import vqloco  # noqa: E402,F401  (XLA flags first)
from vqloco.commands import stick  # noqa: E402
from vqloco.training import checkpoint, demos, gait, gait_config, imitation, TrainConfig  # noqa: E402

STAGE1 = ["num_envs=2", "unroll_length=4", "num_minibatches=1", "update_epochs=1", "checkpoint_every=2",
          "latent_size=4", "num_codes=8", "encoder_hidden=16", "decoder_hidden=16", "value_hidden=16"]
GAIT = ["num_envs=4", "unroll_length=4", "ppo.num_minibatches=2", "ppo.update_epochs=1", "amp.num_minibatches=2",
        "encoder_hidden=16", "value_hidden=16", "amp.hidden=16", "checkpoint_every=2"]
CLIPS = "builtin:stand,walk_straight"


def _sets(overrides):
  return sum((["--set", s] for s in overrides), [])


def run(argv, *, signal_after_row=None, signum=None, metrics=None) -> None:
  """Runs ``vqloco argv``; optionally sends ``signum`` once ``metrics`` (a run folder) logged a row."""
  env = {**os.environ, "PYTHONPATH": str(REPO)}
  cmd = [sys.executable, "-m", "vqloco.cli", *map(str, argv)]
  t0 = time.perf_counter()
  proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
  if signum is not None:
    csv = Path(metrics) / "metrics.csv"
    while proc.poll() is None and (not csv.is_file() or len(csv.read_text().splitlines()) <= signal_after_row):
      time.sleep(0.05)
    proc.send_signal(signum)
  out, err = proc.communicate()
  shown = " ".join(str(a) for a in argv)
  lines = [ln for ln in err.splitlines() if ln.strip()]
  print(f"$ vqloco {shown}" + (f"   # {signal.Signals(signum).name} after iteration {signal_after_row}"
                                if signum else ""))
  print(f"  exit {proc.returncode}, {time.perf_counter() - t0:.1f} s, {len(lines)} stderr line(s)")
  for line in lines:
    print(f"  {line}")
  sys.stdout.flush()


def _damage_latest(run_dir: Path) -> None:
  """Inverts 16 bytes in the middle of the largest array file of the run's latest checkpoint."""
  step = checkpoint.step_dir(run_dir, checkpoint.latest_step(run_dir))
  biggest = max((p for p in (step / "state").rglob("*") if p.is_file() and p.parent.name == "d"),
                key=lambda p: p.stat().st_size)
  raw = bytearray(biggest.read_bytes())
  middle = len(raw) // 2
  raw[middle: middle + 16] = bytes(b ^ 0xFF for b in raw[middle: middle + 16])
  biggest.write_bytes(bytes(raw))


def build_runs(work: Path) -> tuple[Path, Path, Path]:
  stage1, demos_path, stage2 = work / "stage1", work / "demos.npz", work / "stage2"
  if not stage1.is_dir() or checkpoint.latest_step(stage1) is None:
    shutil.rmtree(stage1, ignore_errors=True)
    imitation.train_imitation(TrainConfig().with_overrides(STAGE1), clips=CLIPS, run_dir=stage1, iterations=2,
                              progress=False, eval_every=0)
  if not demos_path.is_file():
    demos.record_demos(stage1, demos_path, seconds_per_clip=1.0)
  if not stage2.is_dir():
    gait.train_gait_activation(gait_config.GaitTrainConfig().with_overrides(GAIT), stage1, demos=demos_path,
                               run_dir=stage2, iterations=2, progress=False)
  return stage1, demos_path, stage2


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--data", default=str(REPO.parent / "shared" / "data"))
  parser.add_argument("--work", default="/tmp/vqloco_reliability")
  args = parser.parse_args()
  data, work = Path(args.data), Path(args.work)
  work.mkdir(parents=True, exist_ok=True)
  stage1, demos_path, stage2 = build_runs(work)
  cases = work / "cases"
  shutil.rmtree(cases, ignore_errors=True)
  cases.mkdir()

  clip = json.loads((data / "lifelike_max_motions" / "dog_back_001_ret.txt").read_text())
  for value in (1e-9, 1e-300):
    (cases / f"fd_{value:g}.txt").write_text(json.dumps({**clip, "FrameDuration": value}))
    run(["motions", "info", cases / f"fd_{value:g}.txt"])
  run(["train-imitation", "--out", cases / "run_fd", "--clips", cases / "fd_1e-09.txt"])

  rows = np.loadtxt(data / "dog_mocap" / "dog_trot_joint_pos.txt", delimiter=",")
  np.savetxt(cases / "mm_joint_pos.txt", rows * 1000.0, delimiter=",")
  run(["retarget", cases / "mm_joint_pos.txt", "--out", cases / "mm.npz", "--report", cases / "mm.json"])

  markers = stick.scripted_markers("square")
  np.savetxt(cases / "ms.csv", np.c_[markers[:, 0] * 1000.0, markers[:, 1:]], delimiter=",", header="t,x,y,z",
             comments="")
  run(["stick", stage2, "--path", cases / "ms.csv", "--out", cases / "stick"])

  run(["--cpu-devices", "2", "train-imitation", "--out", cases / "run_dev", "--set", "num_envs=3",
       "--set", "unroll_length=4", "--set", "num_minibatches=1"])
  print(f"  {cases / 'run_dev'} exists afterwards: {(cases / 'run_dev').exists()}")
  run(["train-imitation", "--out", cases / "no_such_run", "--resume"])
  no_config = cases / "no_config"
  shutil.copytree(stage1, no_config)
  (no_config / "config.json").unlink()
  before = (no_config / "metrics.csv").read_text()
  run(["train-imitation", "--out", no_config, "--resume"])
  print(f"  metrics.csv unchanged: {(no_config / 'metrics.csv').read_text() == before}")
  run(["evaluate-imitation", stage1, "--json", cases])

  (cases / "empty.npz").write_bytes(b"")
  run(["motions", "info", cases / "empty.npz"])
  shutil.copy(demos_path, cases / "truncated.npz")
  (cases / "truncated.npz").write_bytes(demos_path.read_bytes()[:3000])
  run(["train-gait", "--stage1", stage1, "--demos", cases / "truncated.npz", "--out", cases / "gait"])

  for signum in (signal.SIGINT, signal.SIGTERM):
    out = cases / f"stopped_{signal.Signals(signum).name}"
    run(["train-imitation", "--out", out, "--clips", CLIPS, "--iterations", "3", "--eval-every", "0",
         *_sets(STAGE1)], signal_after_row=1, signum=signum, metrics=out)
    summary = json.loads((out / "summary.json").read_text())
    print(f"  checkpoints {checkpoint.all_steps(out)}, summary.json stopped_by {summary['stopped_by']}")
  out = cases / "stopped_SIGINT"
  resume = ["train-imitation", "--out", out, "--resume", "--eval-every", "0", "--iterations"]
  run(resume + ["3"])
  print(f"  checkpoints {checkpoint.all_steps(out)}")
  _damage_latest(out)
  run(resume + ["4"])
  print(f"  checkpoints {checkpoint.all_steps(out)}, moved aside: "
        f"{sorted(p.name for p in (out / checkpoint.CORRUPT_DIR).iterdir())}")
  _damage_latest(out)
  run(["evaluate-imitation", out, "--json", cases / "e.json"])
  gait_out = cases / "gait_sigterm"
  run(["train-gait", "--stage1", stage1, "--demos", demos_path, "--out", gait_out, "--iterations", "3",
       *_sets(GAIT)], signal_after_row=1, signum=signal.SIGTERM, metrics=gait_out)


if __name__ == "__main__":
  main()
