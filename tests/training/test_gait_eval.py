"""Stage-2 evaluation: the Fig. 9 grid layout, switch times by hand, evaluate_gait outputs, CLI smoke."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import vqloco  # noqa: F401
from tests.training import gait_helpers as helpers
from vqloco import cli
from vqloco.training import gait_eval

DT = 1.0 / 30.0
TINY = gait_eval.GaitEvalConfig(speeds=(1.0, 2.5), directions_deg=(0.0, 90.0, 270.0), seconds=0.5, switch_s=0.2,
                                settle_s=0.1)


def test_default_grid_is_the_papers_and_one_batch():
  config = gait_eval.GaitEvalConfig()
  commands, headings, cols = gait_eval.build_commands(config, DT)
  assert len(config.speeds) * len(config.directions_deg) == 6 * 16 == 96
  assert commands.shape == (150, 96 + 12 + 4, 3)  # 5 s; grid + 3 heights x 4 directions + 4 switches
  grid = commands[0, cols["grid"]]
  np.testing.assert_allclose(grid[:16, 0], np.radians(np.arange(16) * 22.5), rtol=1e-6)
  np.testing.assert_allclose(grid[::16, 1], [0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
  np.testing.assert_array_equal(headings[cols["grid"]], grid[:, 0])  # start facing the target
  height = commands[0, cols["height"]]  # sits are tested standing still, the others at height_speed
  np.testing.assert_allclose(height[:, 2], np.repeat([0.1, 0.3, 0.5], 4))
  np.testing.assert_allclose(height[:, 1], [0.0] * 4 + [1.0] * 8)
  switch = commands[:, cols["switch"]]
  k = int(round(config.switch_s / DT))
  np.testing.assert_allclose(switch[k - 1, 0, 1:], [1.0, 0.3])  # walk_to_run before ...
  np.testing.assert_allclose(switch[k, 0, 1:], [2.5, 0.3])  # ... and after the change


def test_switch_time_by_hand():
  # held 1.0 before step 10; target 2.5: nearer the new target once |v - 2.5| < |v - 1.0|, i.e. v > 1.75.
  values = np.concatenate([np.full(10, 1.0), [1.2, 1.5, 1.8, 2.4, 2.5]])
  assert gait_eval.switch_time(values, 1.0, 2.5, 10, DT) == pytest.approx(3 * DT)  # third step after
  assert gait_eval.switch_time(np.full(20, 1.0), 1.0, 2.5, 10, DT) is None


def test_evaluate_gait_writes_json_csv_and_polar_png(tmp_path):
  a = helpers.gait_runs()[0]
  result = gait_eval.evaluate_gait(a, json_path=tmp_path / "e.json", out_dir=tmp_path / "fig", config=TINY)
  assert len(result["grid"]) == 6 and set(result["grid"][0]) == {"speed", "direction_deg", "reward"}
  rewards = np.array([r["reward"] for r in result["grid"]])
  assert np.all((rewards >= 0) & (rewards <= 1))
  assert 0.0 <= result["mean_context_reward"] <= 1.0
  assert set(result["height"]) == {"0.1", "0.3", "0.5"} == set(result["height_apex"])
  for key, mean in result["height"].items():
    assert mean is None or result["height_apex"][key] >= mean - 1e-6
  assert result["height_separated"] in (True, False, None)
  assert set(result["switch_times"]) == set(gait_eval.SWITCHES)
  assert result["meta"]["num_envs"] == 6 + 12 + 4 and result["meta"]["step"] == 4
  assert json.loads((tmp_path / "e.json").read_text())["grid"] == result["grid"]
  with open(tmp_path / "fig" / "grid.csv") as f:
    rows = list(csv.DictReader(f))
  assert len(rows) == 6 and float(rows[0]["speed"]) == 1.0
  png = tmp_path / "fig" / "fig9_velocity_tracking.png"
  assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_evaluate_gait_cli_uses_the_full_grid(tmp_path, capsys):
  a = helpers.gait_runs()[0]
  out = tmp_path / "cli.json"
  assert cli.main(["evaluate-gait", str(a), "--json", str(out), "--seconds", "0.2"]) == 0
  result = json.loads(out.read_text())
  assert len(result["grid"]) == 96 and {"grid", "mean_context_reward", "height", "switch_times"} <= set(result)
  printed = capsys.readouterr().out
  assert "velocity tracking reward" in printed and "root height per target: 0.1 m -> " in printed
  assert cli._format_heights({"0.1": 0.25, "0.5": None}) == "0.1 m -> 0.250 m, 0.5 m -> fell"
  assert cli.main(["evaluate-gait", str(tmp_path / "nope"), "--json", str(out)]) == 2


def test_compare_gait_plots_grids_side_by_side_with_per_speed_means(tmp_path, capsys):
  def grid(scale):  # reward falls with speed, scaled per policy
    return [{"speed": s, "direction_deg": d, "reward": scale * (1.0 - s / 4)} for s in (0.5, 1.0, 1.5, 2.0)
            for d in (0.0, 90.0, 180.0, 270.0)]

  files = []
  for name, scale in (("dqdot", 1.0), ("dq", 0.5)):
    path = tmp_path / name / "eval.json"
    path.parent.mkdir()
    path.write_text(json.dumps({"grid": grid(scale), "mean_context_reward": 0.1}))
    files.append(str(path))
  out = tmp_path / "side.png"
  assert cli.main(["compare-gait", *files, "--labels", "Δq̇", "Δq", "--out", str(out)]) == 0
  printed = capsys.readouterr().out
  # Δq̇: speeds 0.5..1.5 -> 0.875, 0.75, 0.625, mean 0.75; Δq half of it
  assert "Δq̇: mean 0.688, at <= 1.5 m/s 0.750; per speed 0.5 / 1 / 1.5 / 2 m/s: 0.875 / 0.750 / 0.625 / 0.500" in printed
  assert "Δq: mean 0.344, at <= 1.5 m/s 0.375" in printed
  assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  wide = gait_eval.plot_polar_grids({"a": grid(1.0)}, tmp_path / "one.png")
  assert out.stat().st_size > wide.stat().st_size  # two panels
  (tmp_path / "bad.json").write_text(json.dumps({"grid": [{"speed": 1.0}]}))
  with pytest.raises(ValueError, match=r"bad.json: field 'grid' must be"):
    gait_eval.read_eval_grid(tmp_path / "bad.json")
  assert cli.main(["compare-gait", files[0], "--labels", "a", "b", "--out", str(out)]) == 2
  assert cli.main(["compare-gait", *files, "--out", str(out)]) == 0  # labels default to the folders
  assert "dqdot: mean 0.688" in capsys.readouterr().out


def test_height_separation_by_hand():
  mean = {"0.1": 0.20, "0.3": 0.31, "0.5": 0.30}  # a jump's mean can sit below walking (crouch, landing)
  assert gait_eval.height_separation(mean, {"0.1": 0.25, "0.3": 0.33, "0.5": 0.45}) is True
  assert gait_eval.height_separation(mean, {"0.1": 0.25, "0.3": 0.33, "0.5": 0.33}) is False  # no higher apex
  assert gait_eval.height_separation({**mean, "0.1": 0.31}, {"0.1": 0.3, "0.3": 0.33, "0.5": 0.45}) is False
  assert gait_eval.height_separation({**mean, "0.5": None}, {"0.1": 0.3, "0.3": 0.33, "0.5": None}) is None
