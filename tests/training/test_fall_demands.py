"""benchmarks/fall_demands.py: the reference's joint and root speeds before a failure map's falls."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.training import benchmark_scripts
from vqloco import robots
from vqloco.motion import clip as clip_lib


@pytest.fixture(scope="module")
def demands():
  return benchmark_scripts.load("fall_demands")


def _clip(name="fast_knee", fps=30.0, seconds=4.0):
  """A standing clip whose root moves at 1 m/s and whose first knee flicks from -2.2 to -0.87 rad and back at
  frame 60 (2.0 s): 40 rad/s between frames, 1.2x the knee's 33 rad/s limit; at rest otherwise."""
  t = np.arange(int(seconds * fps)) / fps
  joints = np.tile([0.0, 0.8, -2.2], (len(t), 4))
  joints[60, 2] = -2.2 + 40.0 / fps
  root = np.stack([t * 1.0, np.zeros_like(t), np.full_like(t, 0.3)], axis=1)
  quat = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
  return clip_lib.MotionClip(name, "test", fps, root, quat, joints, np.zeros(len(t), np.int8))


def test_falls_after_a_fast_moment_read_over_the_limit_and_others_not(demands):
  limit = np.asarray(robots.get_spec("max").per_joint(robots.get_spec("max").velocity_limits), np.float64)
  row = demands.clip_demands(_clip(), [2.25, 1.0], limit, window_s=0.3)
  assert row["falls"] == 2 and row["falls_at_or_over_limit"] == 1
  assert row["joint_speed_ratio_per_fall"][0] == pytest.approx(40.0 / 33.0, rel=1e-6)
  assert row["joint_speed_ratio_per_fall"][1] == pytest.approx(0.0, abs=1e-9)
  assert row["joint_speed_ratio_max"] == pytest.approx(40.0 / 33.0, rel=1e-6)
  # base windows (0.3 s, every 0.1 s from 0.3 s to the end, 37 of them): those ending 2.0-2.2 s see the flick
  # (and the one ending 2.3 s where rounding puts 2.0 s inside)
  assert 3 / 37 - 1e-9 <= row["base_at_or_over_limit_fraction"] <= 4 / 37 + 1e-9
  assert row["root_speed_m_s_at_falls"] == pytest.approx(1.0) == row["root_speed_max_m_s"]
  none = demands.clip_demands(_clip(), [], limit, window_s=0.3)
  assert none["falls"] == 0 and np.isnan(none["joint_speed_ratio_at_falls"])


def test_cli_writes_the_rows_and_names_bad_input(demands, tmp_path, capsys):
  clips = clip_lib.save_clips(tmp_path / "clips.npz", [_clip()])
  fmap = tmp_path / "map.json"
  fmap.write_text(json.dumps({"clips": {"fast_knee": {"gait_class": "walk", "fall_times_s": [2.25]}}}))
  out = tmp_path / "out.json"
  assert demands.main([str(fmap), "--clips", str(clips), "--json", str(out)]) == 0
  saved = json.loads(out.read_text())
  assert saved["rows"]["fast_knee"]["falls_at_or_over_limit"] == 1 and saved["velocity_limit_rad_s"][2] == 33.0
  assert "1 of 1" in capsys.readouterr().out
  bad = tmp_path / "bad.json"
  bad.write_text("[1, 2]")
  for argv, message in (([str(bad), "--clips", str(clips)], "expected a failure map JSON with a 'clips' object"),
                        ([str(tmp_path / "none.json"), "--clips", str(clips)], "expected a failure map JSON"),
                        ([str(fmap), "--clips", str(clips), "--window", "0"], "--window must be > 0"),
                        ([str(fmap), "--clips", str(clips), "--robot", "nope"], "unknown robot 'nope'")):
    with pytest.raises(SystemExit):
      demands.main(argv)
    assert message in capsys.readouterr().err
  fmap.write_text(json.dumps({"clips": {"other": {"fall_times_s": [1.0]}}}))
  with pytest.raises(SystemExit):
    demands.main([str(fmap), "--clips", str(clips)])
  assert "lacks the failure map's clips ['other']" in capsys.readouterr().err
