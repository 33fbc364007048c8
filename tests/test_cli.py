"""The ``vqloco`` command: demo and motions info."""

from __future__ import annotations

import pytest

from vqloco import cli


def test_demo_runs_and_robots_stand(capsys):
  assert cli.main(["demo", "--num-envs", "4", "--seconds", "0.5"]) == 0
  out = capsys.readouterr().out
  assert "control steps/s" in out and "trunk height" in out


@pytest.mark.data
def test_motions_info_on_real_max_clips(shared_data, capsys):
  folder = shared_data / "lifelike_max_motions"
  assert cli.main(["motions", "info", str(folder / "dog_jump_002_ret.txt"), str(folder / "dog_back_001_ret.txt")]) == 0
  out = capsys.readouterr().out
  row = next(line for line in out.splitlines() if line.startswith("dog_jump_002_ret"))
  fields = row.split()
  assert float(fields[1]) == pytest.approx(9.4, abs=0.1)  # duration, s (data README: 9.4 s)
  assert float(fields[2]) == 120  # fps
  assert int(fields[13]) == 3  # jumps (data README: 3)
  assert "2 clips" in out


def test_motions_info_missing_file_is_a_clear_error(tmp_path, capsys):
  missing = tmp_path / "nope.txt"
  assert cli.main(["motions", "info", str(missing)]) == 2
  err = capsys.readouterr().err
  assert str(missing) in err
