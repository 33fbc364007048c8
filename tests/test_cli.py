"""The ``vqloco`` command: demo and motions info."""

from __future__ import annotations

import pytest

from vqloco import cli


def test_demo_runs_and_robots_stand(capsys):
  assert cli.main(["demo", "--stand", "--num-envs", "4", "--seconds", "0.5"]) == 0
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


@pytest.mark.data
def test_retarget_then_info_and_plot(shared_data, tmp_path, capsys):
  import json

  src = shared_data / "dog_mocap" / "dog_trot_joint_pos.txt"
  lib, report = tmp_path / "lib.npz", tmp_path / "REPORT.json"
  assert cli.main(["retarget", str(src), "--out", str(lib), "--report", str(report)]) == 0
  rows = json.loads(report.read_text())
  row = rows["dog_trot"]
  assert row["frames"] == 33 and row["fps"] == 60
  assert row["foot_error_mm_mean"] < 2.0 and row["joint_limit_violations"] == 0
  assert row["footfall_agreement"] >= 0.9
  assert cli.main(["motions", "info", str(lib), "--plot", str(tmp_path / "stats.png")]) == 0
  assert cli.main(["motions", "plot", str(lib), "--clip", "dog_trot", "--out", str(tmp_path / "trot.png")]) == 0
  assert (tmp_path / "stats.png").stat().st_size > 10_000 and (tmp_path / "trot.png").stat().st_size > 10_000
  assert "dog_trot" in capsys.readouterr().out


def test_retarget_to_the_go2(shared_data, tmp_path, capsys):
  """``retarget --robot go2``: the dog mocap on the Go2's legs, a clip file that names its robot, and the
  motion plot of it drawn with the Go2's joints."""
  import json

  from vqloco.motion import clip as clip_lib

  src = shared_data / "dog_mocap" / "dog_trot_joint_pos.txt"
  lib, report = tmp_path / "go2.npz", tmp_path / "REPORT.json"
  assert cli.main(["retarget", str(src), "--robot", "go2", "--out", str(lib), "--report", str(report)]) == 0
  row = json.loads(report.read_text())["dog_trot"]
  assert row["foot_error_mm_mean"] < 1.0 and row["joint_limit_violations"] == 0 and row["footfall_agreement"] >= 0.9
  clip = clip_lib.read_clips_file(lib)[0][0]
  assert clip.robot == "go2" and clip.joint_pos.shape == (33, 12)
  assert cli.main(["motions", "plot", str(lib), "--clip", "dog_trot", "--out", str(tmp_path / "trot.png")]) == 0
  assert (tmp_path / "trot.png").stat().st_size > 10_000 and "to the go2" in capsys.readouterr().out


def test_retarget_bad_input_is_a_clear_error(tmp_path, capsys):
  bad = tmp_path / "bad_joint_pos.txt"
  bad.write_text("1,2,3\n4,5,6\n")
  assert cli.main(["retarget", str(bad), "--out", str(tmp_path / "x.npz")]) == 2
  err = capsys.readouterr().err
  assert str(bad) in err
