"""Stick rollouts of a stage-2 policy: the command reaches the env every step; CSV / PNG outputs; CLI."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import vqloco  # noqa: F401
from tests.training import gait_helpers as helpers
from vqloco import cli
from vqloco.commands import stick, stick_rollout


def test_stick_rollout_follows_the_command_file(tmp_path):
  # A 1 s marker file: still for 0.3 s, then +y at 1 m/s with the stick lowered to sit height.
  t = np.arange(0.0, 1.0 + 1e-9, 1.0 / 120.0)
  y = np.clip(t - 0.3, 0.0, None)
  z = np.where(t < 0.3, 0.3, 0.1)
  markers = tmp_path / "markers.csv"
  np.savetxt(markers, np.stack([t, 0 * t, y, z], -1), delimiter=",", header="t,x,y,z", comments="")
  info = stick_rollout.run_stick(helpers.gait_runs()[0], markers, tmp_path / "out")
  command = stick.load_stick_commands(markers)
  assert info["steps"] == len(command) == 31
  with open(info["csv"]) as f:
    rows = list(csv.DictReader(f))
  assert list(rows[0]) == list(stick_rollout.CSV_COLUMNS) and len(rows) == 31
  np.testing.assert_allclose([float(r["cmd_speed"]) for r in rows], command.speed, atol=1e-5)
  np.testing.assert_allclose([float(r["cmd_height"]) for r in rows], command.height, atol=1e-6)
  assert float(rows[-1]["cmd_height"]) == pytest.approx(0.1) and float(rows[0]["cmd_height"]) == pytest.approx(0.3)
  heights = np.array([float(r["height"]) for r in rows])
  assert np.all((heights > 0.0) & (heights < 0.6))  # the robot starts standing at the home pose
  assert (tmp_path / "out" / "stick_rollout.png").read_bytes()[:4] == b"\x89PNG"
  # the commanded path: the commanded velocity integrated from the robot's start (+y at 1 m/s after 0.3 s)
  cmd_y = np.array([float(r["cmd_y"]) for r in rows])
  y0 = float(rows[0]["y"])
  assert cmd_y[-1] - y0 == pytest.approx(np.sum(command.speed) / 30.0, abs=1e-4)
  summary = json.loads((tmp_path / "out" / "summary.json").read_text())
  assert summary["steps"] == 31 and {"speed_error_m_s", "heading_error_deg", "stalled_s", "fell"} <= set(summary)


def test_unwrapped_directions_and_commanded_path():
  commanded = np.mod(np.radians([350.0, 355.0, 0.0, 5.0, 10.0]), 2 * np.pi)  # crosses 0 / 2π
  achieved = np.mod(np.radians([352.0, 1.0, 2.0, 6.0, 200.0]), 2 * np.pi)
  speed = np.array([1.0, 1.0, 1.0, 1.0, 0.05])
  cmd, got = stick_rollout.unwrapped_directions(commanded, achieved, speed)
  assert np.all(np.abs(np.diff(cmd)) < np.radians(6))  # no 2π jump
  np.testing.assert_allclose(np.degrees(got[:4]) - np.degrees(cmd[:4]), [2.0, 6.0, 2.0, 1.0], atol=1e-9)
  assert np.isnan(got[4])  # too slow to have a direction
  path = stick_rollout.commanded_path(np.array([0.0, np.pi / 2]), np.array([1.0, 2.0]), 0.5, np.array([1.0, 1.0]))
  np.testing.assert_allclose(path, [[1.5, 1.0], [1.5, 2.0]], atol=1e-12)


def test_fall_is_marked_where_the_robot_last_stood_not_where_the_env_reset_it():
  # the fall's own row holds the reset state (the path's start); the marker goes at the last alive step
  columns = {"time_s": np.array([0.0, 0.1, 0.2, 0.3]), "alive": np.array([1, 1, 0, 0]),
             "x": np.array([0.0, 0.5, 0.0, 0.01]), "y": np.array([0.0, 0.2, 0.0, 0.0])}
  assert stick_rollout.fall_point(columns) == (0.2, 0.5, 0.2)
  assert stick_rollout.fall_point({**columns, "alive": np.ones(4, int)}) is None
  assert stick_rollout.fall_point({**columns, "alive": np.zeros(4, int)}) == (0.0, 0.0, 0.0)
  assert stick_rollout.fall_text(None) == "no fall" and stick_rollout.fall_text(9.8) == "fell at 9.8 s"


def test_stick_cli_and_scripted_alias(tmp_path, capsys):
  assert stick_rollout.resolve_command("stop_sit").height.min() == pytest.approx(0.1)
  out = tmp_path / "cli"
  assert cli.main(["stick", str(helpers.gait_runs()[0]), "--path", "jump", "--out", str(out)]) == 0
  assert "steps" in capsys.readouterr().out and (out / "stick_rollout.csv").is_file()
  assert cli.main(["stick", str(helpers.gait_runs()[0]), "--path", "zigzag", "--out", str(out)]) == 2
