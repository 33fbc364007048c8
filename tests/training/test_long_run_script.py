"""benchmarks/long_run.py: a branch keeps every earlier part's metrics (``concat_metrics``), and the recipe's
training command carries the recipe."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from tests.training import benchmark_scripts
from vqloco.training import metrics_log


@pytest.fixture(scope="module")
def long_run():
  return benchmark_scripts.load("long_run")


def _write(path: Path, header: list[str], rows: list[list]) -> Path:
  with open(path, "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(header)
    w.writerows(rows)
  return path


def test_a_second_branch_keeps_the_first_parts_metrics_with_the_union_of_columns(long_run, tmp_path):
  first = _write(tmp_path / "metrics_before.csv", ["step", "train/a"], [[1, 0.5], [2, 0.25]])
  second = _write(tmp_path / "metrics.csv", ["step", "train/b", "train/a"], [[3, 7.0, 0.125]])
  out = tmp_path / "out.csv"
  assert long_run.concat_metrics([first, second, tmp_path / "missing.csv"], out) == 3
  m = metrics_log.read_metrics(out)
  assert m["step"].tolist() == [1, 2, 3]
  assert m["train/a"].tolist() == [0.5, 0.25, 0.125]
  assert m["train/b"][2] == 7.0 and all(v != v for v in m["train/b"][:2])  # NaN where the part had no column


def test_a_metrics_file_without_a_step_column_is_named_in_the_error(long_run, tmp_path):
  bad = _write(tmp_path / "bad.csv", ["iteration", "x"], [[1, 2]])
  with pytest.raises(SystemExit, match="bad.csv.*'step'"):
    long_run.concat_metrics([bad], tmp_path / "out.csv")


def test_the_branch_command_carries_the_recipe_and_the_evaluation_protocol(long_run, tmp_path):
  cmd = long_run._train_command(tmp_path / "run", resume=False, init_from=tmp_path / "old")
  assert cmd[cmd.index("--init-from") + 1] == str(tmp_path / "old")
  assert "ppo.num_envs=512" in cmd and "ppo.min_learning_rate=1e-5" in cmd
  assert cmd[cmd.index("--eval-randomized-episodes") + 1] == "4"  # the protocol's >= 4 episodes per clip


def test_the_curves_and_window_means_cover_the_earlier_parts_of_a_branched_run(long_run, tmp_path):
  """``_read`` puts ``metrics_before.csv`` (its rows before the branch) in front of the branch's own metrics."""
  header = ["step", "train/env_steps", "eval_randomized/normalized_return"]
  _write(tmp_path / "metrics_before.csv", header, [[1, 10, 0.1], [2, 20, ""], [3, 30, 0.3]])
  _write(tmp_path / "metrics.csv", header[:2] + ["train/new"], [[3, 31, 1.0], [4, 40, 2.0]])
  m = long_run._read(tmp_path)
  assert m["step"].tolist() == [1, 2, 3, 4]  # the branch's own step 3 wins over the earlier part's
  assert m["train/env_steps"].tolist() == [10, 20, 31, 40]
  ev = m["eval_randomized/normalized_return"]
  assert ev[0] == 0.1 and all(v != v for v in ev[1:])
  rows = long_run.window_means(tmp_path, 2)
  assert [(r["iterations"], r["all"]) for r in rows] == [("1-2", 0.1)]
