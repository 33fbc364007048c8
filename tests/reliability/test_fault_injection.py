"""Fault injection: `train-imitation` / `train-gait` in a subprocess, killed (SIGKILL) or stopped (SIGTERM /
SIGINT) at a random moment, then rerun as a user would (``--resume`` when the folder holds a run, else the
same command afresh): the final state equals the uninterrupted run's bitwise, a stop loses no iteration and
a kill at most ``checkpoint_every``.

A moment is "after the loop logged iteration k, plus a random delay" (k = 0: from the launch, during
imports, setup and compilation), drawn from a seeded generator (``$VQLOCO_FAULT_SEED``, default 0) so a
failure can be replayed. The default suite kills one stage-1 run; ``-m slow`` runs many moments of both
stages.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.reliability.conftest import run_cli, tally
from tests.reliability.test_interruptions import GAIT_ARGS, STAGE1_ARGS, assert_same_run
from tests.training import gait_helpers
from vqloco._runtime import INTERRUPTED_WHILE_STARTING
from vqloco.training import checkpoint
from vqloco.training import metrics_log as logging_lib

CATEGORY = "fault injection"
REPO = Path(__file__).resolve().parents[2]
LAUNCH_TIMEOUT_S = 600.0
CHECKPOINT_EVERY = 2  # gait_helpers' tiny configs


def _rng(salt: int) -> np.random.Generator:
  return np.random.default_rng([int(os.environ.get("VQLOCO_FAULT_SEED", "0")), salt])


def _logged(run: Path) -> int:
  """Iterations metrics.csv holds (0 when there is none yet)."""
  try:
    return len(logging_lib.read_metrics(run)["step"])
  except (FileNotFoundError, ValueError):
    return 0


def _interrupt(argv: list[str], run: Path, signum: int, after: int, delay_s: float) -> tuple[int, str]:
  """Launches ``vqloco argv`` and sends ``signum`` ``delay_s`` after it logged iteration ``after``."""
  env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
  proc = subprocess.Popen([sys.executable, "-m", "vqloco.cli", *map(str, argv)], cwd=REPO, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
  t0 = time.monotonic()
  while proc.poll() is None and _logged(run) < after and time.monotonic() - t0 < LAUNCH_TIMEOUT_S:
    time.sleep(0.05)
  time.sleep(delay_s)
  if proc.poll() is None:
    proc.send_signal(signum)
  _, err = proc.communicate(timeout=LAUNCH_TIMEOUT_S)
  return proc.returncode, err


def _check_loss_and_rerun(argv: list[str], run: Path, signum: int, rc: int, err: str, capsys) -> str:
  """Checks what the interrupted run left, reruns it to the end; returns the outcome's name."""
  lines = [ln for ln in err.splitlines() if ln.strip()]
  logged, saved = _logged(run), (checkpoint.latest_step(run) or 0) if run.is_dir() else 0
  if rc == 0:
    outcome = "finished before the signal"
  elif rc == -signum:  # SIGKILL, or SIGTERM before vqloco installed its handlers (while importing)
    assert "Traceback" not in err, err
    assert logged - saved <= CHECKPOINT_EVERY, f"{logged} iterations logged, {saved} saved"
    assert signum == signal.SIGKILL or logged == 0, (rc, err)
    outcome = "killed: at most checkpoint_every lost"
  elif lines == [INTERRUPTED_WHILE_STARTING]:
    assert rc == 130 and not run.exists(), (rc, err)
    outcome = "stopped while starting"
  else:
    assert rc == 128 + signum and len(lines) == 1, (rc, err)
    assert "Traceback" not in err
    if lines[0].startswith(f"vqloco {argv[0]}: stopped by"):
      assert saved == logged, f"a stop lost {logged - saved} iterations"
      outcome = "stopped: nothing lost"
    else:  # before the training loop's handlers were installed: nothing was trained yet
      assert "stopped at once" in lines[0] and saved == 0, lines
      outcome = "stopped during start-up"
  resume = ["--resume"] if (run / checkpoint.RUN_CONFIG_FILE).is_file() else []
  got = run_cli(argv + resume, capsys)
  assert got.rc == 0, got.err_lines
  return outcome


def _inject(argv, run, reference, signum, salt, iterations, capsys) -> None:
  rng = _rng(salt)
  after, delay = int(rng.integers(0, iterations)), float(rng.uniform(0.0, 1.5))
  if after == 0:
    delay = float(rng.uniform(0.0, 20.0))  # somewhere in the imports, setup and compilation
  rc, err = _interrupt(argv, run, signum, after, delay)
  outcome = _check_loss_and_rerun(argv, run, signum, rc, err, capsys)
  assert_same_run(run, reference)
  tally(CATEGORY, f"{outcome}; resumed bitwise equal")


def _stage1_argv(run: Path, iterations: int) -> list[str]:
  return ["train-imitation", "--out", run, "--iterations", str(iterations)] + STAGE1_ARGS


def test_a_stage1_run_killed_at_a_random_moment_resumes_bitwise(stage1_run, tmp_path, capsys):
  run = tmp_path / "run"
  _inject(_stage1_argv(run, 2), run, stage1_run, signal.SIGKILL, salt=1, iterations=2, capsys=capsys)


@pytest.fixture(scope="module")
def stage1_reference(tmp_path_factory):
  """An uninterrupted 4-iteration run of the tiny stage-1 config."""
  from vqloco import cli

  run = tmp_path_factory.mktemp("reference") / "run"
  assert cli.main([str(a) for a in _stage1_argv(run, 4)]) == 0
  return run


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(9))
def test_stage1_interrupted_at_random_moments_resumes_bitwise(stage1_reference, tmp_path, capsys, trial):
  signum = (signal.SIGKILL, signal.SIGTERM, signal.SIGINT)[trial % 3]
  run = tmp_path / "run"
  _inject(_stage1_argv(run, 4), run, stage1_reference, signum, salt=100 + trial, iterations=4, capsys=capsys)


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(6))
def test_stage2_interrupted_at_random_moments_resumes_bitwise(stage1_run, demos_file, stage2_run, tmp_path, capsys,
                                                              trial):
  signum = (signal.SIGKILL, signal.SIGTERM, signal.SIGINT)[trial % 3]
  run = tmp_path / "gait"
  argv = ["train-gait", "--stage1", stage1_run, "--demos", demos_file, "--out", run,
          "--iterations", str(gait_helpers.GAIT_ITERATIONS)] + GAIT_ARGS
  _inject(argv, run, stage2_run, signum, salt=200 + trial, iterations=gait_helpers.GAIT_ITERATIONS, capsys=capsys)
