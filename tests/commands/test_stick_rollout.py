"""Stick rollouts of a stage-2 policy: the command reaches the env every step; CSV / PNG outputs; CLI."""

from __future__ import annotations

import csv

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


def test_stick_cli_and_scripted_alias(tmp_path, capsys):
  assert stick_rollout.resolve_command("stop_sit").height.min() == pytest.approx(0.1)
  out = tmp_path / "cli"
  assert cli.main(["stick", str(helpers.gait_runs()[0]), "--path", "jump", "--out", str(out)]) == 0
  assert "steps" in capsys.readouterr().out and (out / "stick_rollout.csv").is_file()
  assert cli.main(["stick", str(helpers.gait_runs()[0]), "--path", "zigzag", "--out", str(out)]) == 2
