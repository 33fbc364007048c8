"""SIGINT / SIGTERM during train-imitation and train-gait: a checkpoint and summary.json are saved, the
exit status is 130 / 143 with one line, and the resumed run equals the uninterrupted one bitwise; a damaged
latest checkpoint is reported and the run resumes from the newest intact step; signals and unexpected
exceptions in other commands give one line too."""

from __future__ import annotations

import json
import os
import shutil
import signal

import jax
import numpy as np
import pytest

from tests.reliability.conftest import expect_error, run_cli, tally
from tests.reliability.test_checkpoints import _flip_bytes
from tests.training import gait_helpers
from vqloco import interrupt
from vqloco.training import checkpoint
from vqloco.training import metrics_log as logging_lib

CATEGORY = "signals and resume"
UNEXPECTED = "unexpected exceptions"
TIMING = ("train/env_steps_per_s", "train/walltime_s", "host/cpu_steal_fraction")
STAGE1_ARGS = ["--clips", gait_helpers.STAGE1_CLIPS, "--eval-every", "0"] + sum(
    (["--set", s] for s in gait_helpers.STAGE1_TINY), [])
GAIT_ARGS = sum((["--set", s] for s in gait_helpers.GAIT_TINY), [])


def _signal_after(monkeypatch, iteration: int, signum: int, times: int = 1) -> None:
  """Makes the host loop receive ``signum`` (``times`` times) right after it logs ``iteration``."""
  log = logging_lib.MetricsLogger.log

  def log_then_signal(self, step, metrics):
    log(self, step, metrics)
    if step == iteration:
      for _ in range(times):
        os.kill(os.getpid(), signum)

  monkeypatch.setattr(logging_lib.MetricsLogger, "log", log_then_signal)


def assert_same_run(a, b) -> None:
  """The latest checkpoints of two runs hold bitwise equal states; their metrics agree but for timing."""
  state_a, config_a = checkpoint.load_checkpoint(a)
  state_b, config_b = checkpoint.load_checkpoint(b)
  assert config_a == config_b
  leaves_a, leaves_b = jax.tree.leaves(state_a), jax.tree.leaves(state_b)
  assert len(leaves_a) == len(leaves_b) > 50
  for x, y in zip(leaves_a, leaves_b):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  metrics_a, metrics_b = logging_lib.read_metrics(a), logging_lib.read_metrics(b)
  np.testing.assert_array_equal(metrics_a["step"], metrics_b["step"])
  assert set(metrics_a) - set(TIMING) == set(metrics_b) - set(TIMING)
  for key in set(metrics_a) - set(TIMING):
    np.testing.assert_array_equal(metrics_a[key], metrics_b[key], err_msg=key)


@pytest.fixture(scope="module")
def stage1_stopped(tmp_path_factory, stage1_run):
  """A stage-1 run (the tiny config of ``stage1_run``) stopped by SIGINT after iteration 1, as left then."""
  import _pytest.monkeypatch

  run = tmp_path_factory.mktemp("sigint") / "run"
  with _pytest.monkeypatch.MonkeyPatch.context() as patch:
    _signal_after(patch, 1, signal.SIGINT)
    from vqloco import cli

    import io
    import contextlib

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
      rc = cli.main(["train-imitation", "--out", str(run), "--iterations", "2"] + STAGE1_ARGS)
  saved = tmp_path_factory.mktemp("sigint_copy") / "run"
  shutil.copytree(run, saved)
  return run, saved, rc, err.getvalue()


def test_sigint_saves_a_checkpoint_and_summary_and_exits_130(stage1_stopped):
  _, saved, rc, err = stage1_stopped
  lines = [ln for ln in err.splitlines() if ln.strip()]
  assert rc == 130 and len(lines) == 1, err
  assert lines[0].startswith("vqloco train-imitation: stopped by SIGINT after iteration 1: saved checkpoint 1 and "
                             "summary.json in "), lines[0]
  assert checkpoint.all_steps(saved) == [1]  # checkpoint_every is 2: this one is the stop's
  summary = json.loads((saved / "summary.json").read_text())
  assert summary["stopped_by"] == "SIGINT" and summary["iterations"] == 1 and summary["checkpoint_step"] == 1
  assert logging_lib.read_metrics(saved)["step"].tolist() == [1]
  tally(CATEGORY, "SIGINT: saved, exit 130")


def test_the_resumed_run_equals_the_uninterrupted_one(stage1_stopped, stage1_run, capsys):
  run, _, _, _ = stage1_stopped
  got = run_cli(["train-imitation", "--out", run, "--resume", "--iterations", "2", "--eval-every", "0"], capsys)
  assert got.rc == 0 and not got.err_lines, got.err_lines
  assert checkpoint.all_steps(run) == [1, 2]
  assert_same_run(run, stage1_run)
  tally(CATEGORY, "resumed bitwise equal")


def test_a_damaged_latest_checkpoint_is_reported_and_the_resume_still_equal(stage1_stopped, stage1_run, tmp_path,
                                                                           capsys):
  run, _, _, _ = stage1_stopped
  if checkpoint.all_steps(run) != [1, 2]:
    pytest.skip("needs the resumed run of test_the_resumed_run_equals_the_uninterrupted_one")
  damaged = tmp_path / "damaged"
  shutil.copytree(run, damaged)
  _flip_bytes(checkpoint.step_dir(damaged, 2))
  got = run_cli(["train-imitation", "--out", damaged, "--resume", "--iterations", "2", "--eval-every", "0"], capsys)
  assert got.rc == 0, got.err_lines
  assert len(got.err_lines) == 1, got.err_lines
  assert got.err_lines[0].startswith("vqloco: warning: checkpoint step 2 of "), got.err_lines
  assert "newest intact step 1" in got.err_lines[0] and "corrupt_checkpoints/000000000002" in got.err_lines[0]
  assert (damaged / checkpoint.CORRUPT_DIR / "000000000002" / "state").is_dir()  # kept, not deleted
  assert_same_run(damaged, stage1_run)
  tally(CATEGORY, "damaged latest: reported, resumed equal")


def test_sigterm_stops_train_gait_with_143_and_the_resume_equals(stage1_run, demos_file, stage2_run, tmp_path,
                                                                monkeypatch, capsys):
  run = tmp_path / "gait"
  argv = ["train-gait", "--stage1", stage1_run, "--demos", demos_file, "--out", run,
          "--iterations", str(gait_helpers.GAIT_ITERATIONS)] + GAIT_ARGS
  _signal_after(monkeypatch, 1, signal.SIGTERM)
  got = run_cli(argv, capsys)
  monkeypatch.undo()
  assert got.rc == 143 and len(got.err_lines) == 1, got.err_lines
  assert got.err_lines[0].startswith("vqloco train-gait: stopped by SIGTERM after iteration 1: saved checkpoint 1")
  assert json.loads((run / "summary.json").read_text())["stopped_by"] == "SIGTERM"
  tally(CATEGORY, "SIGTERM: saved, exit 143")
  got = run_cli(argv + ["--resume"], capsys)
  assert got.rc == 0 and not got.err_lines, got.err_lines
  assert_same_run(run, stage2_run)
  tally(CATEGORY, "resumed bitwise equal")


# ---------------------------------------------------------------------------- the interrupt module


def test_first_signal_sets_the_flag_second_stops_at_once():
  previous = signal.getsignal(signal.SIGTERM)
  with interrupt.stop_on_signals() as stop:
    assert not stop
    os.kill(os.getpid(), signal.SIGTERM)
    assert stop and stop.name == "SIGTERM" and interrupt.exit_code(stop.signum) == 143
    with pytest.raises(interrupt.StopNow) as err:
      os.kill(os.getpid(), signal.SIGINT)
    assert err.value.signum == signal.SIGINT and isinstance(err.value, KeyboardInterrupt)
  assert signal.getsignal(signal.SIGTERM) is previous
  tally(CATEGORY, "flag, then stop at once")


def test_sigterm_in_any_other_command_is_one_line_and_leaves_no_partial_file(tmp_path, monkeypatch, capsys):
  from vqloco.motion import labels

  def terminated(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGTERM)
    return None

  monkeypatch.setattr(labels, "clip_stats", terminated)
  monkeypatch.setattr("vqloco.motion.clip_stats", terminated, raising=False)
  expect_error(["motions", "info", "builtin", "--plot", tmp_path / "p.png"], capsys, CATEGORY,
               r"vqloco motions info: stopped at once by SIGTERM; temporary files were removed", rc=143,
               unchanged=tmp_path)


def test_a_second_signal_in_training_stops_at_once(tmp_path, monkeypatch, capsys):
  """Ctrl-C twice (here while the run folder is being set up): the command stops at once with one line, and
  what it wrote is a run folder --resume continues."""
  prepare = checkpoint.prepare_run_dir

  def prepare_then_signal_twice(*args, **kwargs):
    step = prepare(*args, **kwargs)
    os.kill(os.getpid(), signal.SIGINT)
    os.kill(os.getpid(), signal.SIGINT)
    return step

  monkeypatch.setattr(checkpoint, "prepare_run_dir", prepare_then_signal_twice)
  run = tmp_path / "run"
  expect_error(["train-imitation", "--out", run, "--iterations", "2"] + STAGE1_ARGS, capsys, CATEGORY,
               rf"vqloco train-imitation: stopped at once by SIGINT; {run} continues from its last checkpoint "
               "with --resume", rc=130)
  assert checkpoint.latest_step(run) is None and (run / "config.json").is_file()


# ----------------------------------------------------------------------------- unexpected exceptions


UNEXPECTED_CASES = [
    ("motions_info", "vqloco.motion.labels.clip_stats", ZeroDivisionError("float division by zero"),
     ["motions", "info", "builtin"], r"vqloco motions info: unexpected ZeroDivisionError: float division by zero "
     r"\(input: builtin\); rerun with --debug for the traceback"),
    ("retarget", "vqloco.motion.retarget.retarget_clip", KeyError("FR_toe"),
     ["retarget", "{kp}", "--out", "{tmp}/l.npz"], r"vqloco retarget: unexpected KeyError: 'FR_toe' \(input: .*"
     r"dog_trot_joint_pos.txt, --out .*l.npz\); rerun with --debug"),
    ("compare_gait", "vqloco.training.gait_eval.plot_polar_grids", TypeError("unsupported operand"),
     ["compare-gait", "{grid}", "--out", "{tmp}/f.png"], r"vqloco compare-gait: unexpected TypeError: unsupported "
     r"operand \(input: .*grid.json, --out .*f.png\)"),
    ("stick", "vqloco.commands.stick_rollout.resolve_command", IndexError("index 3 is out of bounds"),
     ["stick", "{tmp}/run", "--path", "square", "--out", "{tmp}/o"], r"vqloco stick: unexpected IndexError: index 3"),
    ("evaluate", "vqloco.training.evaluate.evaluate_imitation", AssertionError(),
     ["evaluate-imitation", "{tmp}/run", "--json", "{tmp}/e.json"], r"vqloco evaluate-imitation: unexpected "
     r"AssertionError \(input: .*run, --json .*e.json\); rerun with --debug"),
    ("multi_line_message", "vqloco.motion.labels.clip_stats", AttributeError("first line\nsecond line\n\tthird"),
     ["motions", "info", "builtin"], r"unexpected AttributeError: first line second line third \(input: builtin\)"),
]


@pytest.mark.data
@pytest.mark.parametrize("name, target, error, argv, message", UNEXPECTED_CASES, ids=[c[0] for c in UNEXPECTED_CASES])
def test_an_unexpected_exception_is_one_line_with_the_debug_hint(keypoint_file, tmp_path, monkeypatch, capsys, name,
                                                                 target, error, argv, message):
  def boom(*args, **kwargs):
    raise error

  module, attr = target.rsplit(".", 1)
  monkeypatch.setattr(f"{module}.{attr}", boom)
  if attr == "clip_stats":
    monkeypatch.setattr("vqloco.motion.clip_stats", boom)
  (tmp_path / "grid.json").write_text(json.dumps({"grid": [{"speed": 1.0, "direction_deg": 0.0, "reward": 0.5}]}))
  argv = [a.format(kp=keypoint_file, tmp=tmp_path, grid=tmp_path / "grid.json") for a in argv]
  expect_error(argv, capsys, UNEXPECTED, message, rc=1)
  with pytest.raises(type(error)):
    from vqloco import cli

    cli.main(["--debug"] + argv)
  tally(UNEXPECTED, "--debug shows the traceback")
