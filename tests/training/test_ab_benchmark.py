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
  assert (tmp_path / "source_config.json").is_file() and "--resume" not in cmd
  # a rerun with a larger budget continues a finished arm's run; one that reached it is left alone
  resumed = ab.run_command(source, tmp_path / "arm_s1", [], 1, 10, 5, 2, 1, stage=2, resume=True)
  assert resumed[-1] == "--resume" and f"--iterations {helpers.GAIT_ITERATIONS + 10}" in " ".join(resumed)
  assert ab.needs_more(source, source, 1) and not ab.needs_more(source, source, 0)
  assert not ab.needs_more(source, tmp_path / "never_ran", 10)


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


def _fake_stage1_run(run_dir, evals, jsonl=True):
  """A finished run whose evaluations at ``evals`` = {step: (real, builtin)} scored those normalized returns
  (randomized; nominal 0.1 lower) on the clips dog_a_ret, dog_b_ret (real) and walk (built-in)."""
  logger = metrics_log.MetricsLogger(run_dir, tensorboard=False)
  log = metrics_log.EvalRecordLog(run_dir) if jsonl else None
  for step in range(1, max(evals) + 1):
    values = {"train/x": 1.0}
    if step in evals:
      real, builtin = evals[step]
      values["eval/normalized_return"] = values["eval_randomized/normalized_return"] = (2 * real + builtin) / 3
      rows = lambda d: {"dog_a_ret": {"normalized_return": real - d}, "dog_b_ret": {"normalized_return": real - d},  # noqa: E731
                        "walk": {"normalized_return": builtin - d}}
      record = {"metrics": values, "clips": {"eval": rows(0.1), "eval_randomized": rows(0.0)}}
      if log:
        log.append(step, record)
    logger.log(step, values)
    if not jsonl and step % 4 == 0:
      from vqloco.training import checkpoint  # noqa: PLC0415
      last = max(s for s in evals if s <= step)
      real, builtin = evals[last]
      record = {"metrics": {}, "clips": {"eval": rows(0.1), "eval_randomized": rows(0.0)}}
      with checkpoint.Checkpointer(run_dir, keep=None) as ckpt:
        ckpt.save(step, {"w": np.zeros(1, np.float32)}, config={}, extra_json={"eval": record})
  logger.close()
  (run_dir / "summary.json").write_text("{}")


def test_clip_groups_rank_by_the_window_means_over_matching_clips(ab, tmp_path, capsys):
  """--clip-group real=dog_*: window means over the matching clips' per-clip records (evals.jsonl, or the
  checkpoints' records for older runs), randomized and nominal, as extra columns; a rerun remakes the table
  (with --arm-clips naming only some arms, the bug that crashed the table of E34's A/B)."""
  runs = tmp_path / "runs" / "abx"
  _fake_stage1_run(runs / "control_s1", {2: (0.1, 0.9), 4: (0.2, 0.9), 6: (0.3, 0.9), 8: (0.4, 0.9)})
  _fake_stage1_run(runs / "floor_s1", {2: (0.1, 0.9), 4: (0.3, 0.9), 6: (0.5, 0.9), 8: (0.7, 0.9)}, jsonl=False)
  # the window (last 4 iterations: 5-8) holds the evaluations of 6 and 8
  assert ab.window_group_mean(runs / "control_s1", 4, "eval_randomized", ["dog_*"]) == pytest.approx(0.35)
  assert ab.window_group_mean(runs / "control_s1", 4, "eval", ["dog_*"]) == pytest.approx(0.25)
  assert ab.window_group_mean(runs / "control_s1", 4, "eval_randomized", ["walk"]) == pytest.approx(0.9)
  assert [r["step"] for r in ab.eval_records(runs / "floor_s1")] == [4, 8]  # one record per checkpoint
  assert ab.window_group_mean(runs / "floor_s1", 4, "eval_randomized", ["dog_*"]) == pytest.approx(0.7)
  assert np.isnan(ab.window_group_mean(runs / "control_s1", 4, "eval_randomized", ["sprint*"]))
  assert np.isnan(ab.group_return({"clips": {"walk": {"normalized_return": 1.0}}}, "eval_randomized", ["walk"]))
  assert ab.group_return({"clips": {"walk": {"normalized_return": 1.0}}}, "eval", ["walk"]) == 1.0
  # today's records name their blocks, so even one block keyed by its prefix, or a clip called "eval", reads right
  named = {"blocks": ["eval"], "clips": {"eval": {"eval": {"normalized_return": 0.4}, "walk": {"normalized_return": 0.6}}}}
  assert ab.group_return(named, "eval", ["*"]) == pytest.approx(0.5)
  assert np.isnan(ab.group_return(named, "eval_randomized", ["*"]))
  out = tmp_path / "out"
  argv = ["--arm", "control=", "--arm", "floor=", "--seeds", "1", "--window", "4", "--init-from", str(tmp_path),
          "--runs-dir", str(tmp_path / "runs"), "--out", str(out / "abx"), "--arm-clips", "floor=builtin", "--clip-group", "real=dog_*"]
  assert ab.main(argv) == 0
  table = (out / "abx" / "ab.md").read_text()
  assert "| real randomized | real nominal |" in table
  arms = {r["arm"]: r for r in __import__("json").loads((out / "abx" / "ab.json").read_text())["arms"]}
  assert arms["floor"]["group:real:eval_randomized"]["mean"] == pytest.approx(0.7)
  assert arms["control"]["group:real:eval"]["mean"] == pytest.approx(0.25)
  assert arms["floor"]["overrides"] == ["clips=builtin"] and arms["control"]["overrides"] == []
  with pytest.raises(SystemExit):
    ab.main(argv[:-1] + ["real"])
  assert "expected NAME=PATTERN" in capsys.readouterr().err
