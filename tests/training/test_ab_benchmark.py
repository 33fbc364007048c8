"""benchmarks/ab.py: arm parsing, the window means it ranks by, and the command lines of both stages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.training import benchmark_scripts
from tests.training import gait_helpers as helpers
from vqloco.training import metrics_log


@pytest.fixture(scope="module")
def ab():
  return benchmark_scripts.load("ab")


def test_arms_split_on_top_level_commas_only(ab):
  assert ab.parse_arm("control=") == ("control", [])
  assert ab.parse_arm("x=env.targets.sit_speed_range=[0.0,0.0],env.reward.coef_height=5") == (
      "x", ["env.targets.sit_speed_range=[0.0,0.0]", "env.reward.coef_height=5"])
  with pytest.raises(SystemExit, match="expected NAME="):
    ab.parse_arm("no_equals")


def test_window_mean_averages_the_evaluations_of_the_last_iterations(ab, tmp_path):
  logger = metrics_log.MetricsLogger(tmp_path, tensorboard=False)
  for step in range(1, 11):
    values = {"train/x": 1.0}
    if step % 2 == 0:
      values["eval/velocity_tracking"] = float(step)
    logger.log(step, values)
  logger.close()
  # iterations 7-10 hold the evaluations of 8 and 10
  assert ab.window_mean(tmp_path, 4, "eval/velocity_tracking") == pytest.approx(9.0)
  assert np.isnan(ab.window_mean(tmp_path, 4, "eval/missing"))


def test_stage2_command_branches_the_source_over_its_stage1_and_demos(ab, tmp_path):
  source = helpers.gait_runs()[0]
  cmd = ab.run_command(source, tmp_path / "arm_s1", ["env.reward.coef_height=5"], 1, 10, 5, 2, 1, stage=2)
  text = " ".join(cmd)
  assert "train-gait" in cmd and f"--init-from {source}" in text
  assert f"--stage1 {Path(helpers.stage1_run()).resolve()}" in text and f"--demos {helpers.demos_file().resolve()}" in text
  assert f"--iterations {helpers.GAIT_ITERATIONS + 10}" in text and "--eval-every 5" in text
  assert "--eval-episodes 2" in text and "--set seed=1" in text and "--set env.reward.coef_height=5" in text
  assert (tmp_path / "source_config.json").is_file()


def test_stage1_arm_on_other_clips_is_evaluated_on_the_sources(ab, tmp_path):
  """--arm-clips: the arm trains on its own clips, and every arm of such an A/B evaluates on the source's."""
  source = Path(ab.REPO) / "benchmarks" / "long_run" / "state"
  floor = ab.run_command(source, tmp_path / "floor_s1", [], 1, 10, 5, 4, 1, clips=["builtin", "repaired.npz"],
                         eval_on_source_clips=True)
  control = ab.run_command(source, tmp_path / "control_s1", [], 1, 10, 5, 4, 1, eval_on_source_clips=True)
  clips_of = lambda cmd: cmd[cmd.index("--clips") + 1 : cmd.index("--eval-randomized-episodes")]  # noqa: E731
  assert clips_of(floor) == ["builtin", "repaired.npz"] and clips_of(control) == [str(source / "clips.npz")]
  for cmd in (floor, control):
    assert cmd[cmd.index("--eval-clips") + 1] == str(source / "clips.npz") and "train-imitation" in cmd
  assert "--eval-clips" not in ab.run_command(source, tmp_path / "plain_s1", [], 1, 10, 5, 4, 1)
