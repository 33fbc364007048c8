"""Max-robot JSON reader: convention mapping, error messages, glitch repair, real clips (feet on the ground)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from vqloco import robot as robot_lib
from vqloco.motion import formats
from vqloco.motion import kinematics as kin
from vqloco.motion.clip import GAITS, save_clips

# A standing Max frame (typical stand: (0, -1.0, +1.7) per leg in Max convention), quaternion (x, y, z, w)
# with w < 0: -(0, 0, sin 0.05, cos 0.05) is a 0.1 rad yaw written with the opposite sign.
STAND_ROW = [0.0, 0.0, 0.32, 0.0, 0.0, -np.sin(0.05), -np.cos(0.05)] + [0.1, -1.0, 1.7] * 4


def write_json(tmp_path, frames=None, name="clip.txt", **overrides):
  data = {"FrameDuration": 1 / 120, "LegOrder": ["FR", "FL", "HR", "HL"], "Frames": frames or [STAND_ROW] * 3}
  data.update(overrides)
  for key in [k for k, v in data.items() if v is None]:
    del data[key]
  path = tmp_path / name
  path.write_text(json.dumps(data))
  return path


def test_mapping_to_our_conventions(tmp_path):
  clip = formats.load_max_json(write_json(tmp_path))
  assert clip.name == "clip" and clip.fps == pytest.approx(120.0) and not clip.loop
  assert clip.source.endswith("/clip.txt")
  # (x, y, z, w) = (0, 0, -sin 0.05, -cos 0.05) -> (w, x, y, z), standardised to w >= 0: (cos, 0, 0, sin).
  np.testing.assert_allclose(clip.root_quat[0], [np.cos(0.05), 0, 0, np.sin(0.05)], atol=1e-12)
  assert float(kin.yaw_of_quat(clip.root_quat[0])) == pytest.approx(0.1, abs=1e-6)
  # Thigh and knee flip sign: (0.1, -1.0, 1.7) -> (0.1, 1.0, -1.7).
  np.testing.assert_allclose(clip.joint_pos[0], [0.1, 1.0, -1.7] * 4)
  np.testing.assert_allclose(clip.root_pos[:, 2], 0.32)
  assert set(clip.gait) == {GAITS.index("stand")}


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"FrameDuration": None}, "missing key 'FrameDuration'"),
        ({"LegOrder": None}, r"missing key 'LegOrder', expected \['FR', 'FL', 'HR', 'HL'\]"),
        ({"Frames": None}, "missing key 'Frames'"),
        ({"FrameDuration": -1}, "FrameDuration must be a number > 0, got -1"),
        ({"LegOrder": ["FR", "FL", "RR", "RL"]}, r"unknown legs \['RL', 'RR'\]"),
        ({"LegOrder": ["FL", "FR", "HR", "HL"]}, "mis-ordered legs"),
        ({"Frames": [STAND_ROW, STAND_ROW[:18], STAND_ROW]}, "frame 1 has 18 columns, expected 19"),
        ({"Frames": [STAND_ROW]}, "at least 2 rows"),
    ],
)
def test_errors_name_file_and_problem(tmp_path, overrides, message):
  path = write_json(tmp_path, **overrides)
  with pytest.raises(ValueError, match=message) as err:
    formats.load_max_json(path)
  assert str(path) in str(err.value)


def test_non_finite_and_bad_files(tmp_path):
  bad = list(STAND_ROW)
  bad[4] = float("nan")  # json.dumps writes NaN, which Python's json reads back
  path = write_json(tmp_path, frames=[STAND_ROW, STAND_ROW, bad])
  with pytest.raises(ValueError, match=r"non-finite value nan at frame 2, column 4 \(quat_y\)"):
    formats.load_max_json(path)
  broken = tmp_path / "broken.txt"
  broken.write_text('{"FrameDuration": 0.1, "Frames": [')
  with pytest.raises(ValueError, match="broken.txt: invalid JSON"):
    formats.load_max_json(broken)
  with pytest.raises(FileNotFoundError, match="nothere.txt: motion file not found"):
    formats.load_max_json(tmp_path / "nothere.txt")
  tilted = list(STAND_ROW)
  tilted[3:7] = [0.0, 0.0, 0.0, 0.5]
  with pytest.raises(ValueError, match=r"tilted.txt: MotionClip 'tilted': root_quat must be unit"):
    formats.load_max_json(write_json(tmp_path, frames=[tilted] * 2, name="tilted.txt"))


def test_repair_joint_glitches():
  # 120 fps, 60 rad/s -> 0.5 rad per frame allowed. Frames 3-4 jump by 2π (a branch flip) and back.
  q = np.zeros((8, 12))
  q[:, 0] = np.arange(8) * 0.1
  q[3:5, 0] += 2 * np.pi
  repaired, glitches = formats.repair_joint_glitches(q, 120.0)
  np.testing.assert_array_equal(glitches, [3, 4])
  np.testing.assert_allclose(repaired[:, 0], np.arange(8) * 0.1, atol=1e-12)
  # Trailing glitch: held at the last good frame.
  q[6:, 0] = 5.0
  repaired, glitches = formats.repair_joint_glitches(q, 120.0)
  np.testing.assert_array_equal(glitches, [3, 4, 6, 7])
  np.testing.assert_allclose(repaired[6:, 0], 0.5)


def test_load_clips_dispatch(tmp_path):
  write_json(tmp_path, name="a.txt")
  (tmp_path / "LICENSE.txt").write_text("MIT licence text")
  (tmp_path / "notes.md").write_text("ignored")
  save_clips(tmp_path / "b.npz", [dataclasses.replace(formats.load_max_json(tmp_path / "a.txt"), name="b")])
  clips = formats.load_clips(tmp_path)
  assert [c.name for c in clips] == ["a", "b"]  # LICENSE.txt skipped: not JSON
  assert [c.name for c in formats.load_clips([tmp_path / "b.npz", tmp_path / "a.txt"])] == ["b", "a"]
  with pytest.raises(ValueError, match="unsupported motion file type '.md'"):
    formats.load_clips(tmp_path / "notes.md")
  with pytest.raises(FileNotFoundError, match="no such motion file or directory"):
    formats.load_clips(tmp_path / "missing")
  empty = tmp_path / "empty"
  empty.mkdir()
  with pytest.raises(ValueError, match="directory holds no .npz or JSON"):
    formats.load_clips(empty)
  # An explicit non-JSON .txt is a format error, named.
  with pytest.raises(ValueError, match="LICENSE.txt: invalid JSON"):
    formats.load_clips(tmp_path / "LICENSE.txt")


# ------------------------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def fk(robot):
  return kin.make_forward_kinematics(robot)


@pytest.mark.data
def test_standing_frame_feet_on_the_ground(shared_data, fk):
  # dog_idle_002_ret starts standing still (speed < 0.05 m/s, root 0.337 m).
  clip = formats.load_max_json(shared_data / "lifelike_max_motions" / "dog_idle_002_ret.txt")
  assert clip.gait[0] == GAITS.index("stand")
  feet = np.asarray(kin.foot_positions(fk, clip.root_pos[0], clip.root_quat[0], clip.joint_pos[0]))
  # Measured: centres z = (0.0241, 0.0273, 0.0215, 0.0247) m -> sphere bottoms -3.5 .. +2.3 mm.
  bottoms = feet[:, 2] - 0.025  # the Max's foot sphere radius (assets/quadruped.xml)
  np.testing.assert_allclose(bottoms, 0.0, atol=0.01)
  # All four feet below the hips and spread like a standing robot (|y| ~ 0.15 m in the trunk frame).
  local = np.asarray(kin.foot_positions_in_trunk(fk, clip.joint_pos[0]))
  np.testing.assert_allclose(np.abs(local[:, 1]), 0.15, atol=0.03)


@pytest.mark.data
def test_real_clips_have_plausible_ranges(shared_data, robot):
  clips = formats.load_clips(shared_data / "lifelike_max_motions")
  assert len(clips) == 13  # LICENSE_lifelike_MIT.txt is skipped
  for clip in clips:
    assert clip.fps == pytest.approx(120.0)
    z = clip.root_pos[:, 2]
    assert 0.1 < z.min() and z.max() < 0.8, clip.name
    speed = np.linalg.norm(np.diff(clip.root_pos[:, :2], axis=0), axis=1) * clip.fps
    assert speed.max() < 6.0, clip.name
    assert np.all(clip.root_quat[:, 0] >= 0)
    # After glitch repair no joint moves faster than 60 rad/s (+1 frame of rounding).
    assert np.abs(np.diff(clip.joint_pos, axis=0)).max() * clip.fps < 61.0, clip.name
  jump = next(c for c in clips if c.name == "dog_jump_high_002_ret")
  assert jump.root_pos[:, 2].max() == pytest.approx(0.77, abs=0.01)  # README: max z 0.77


@pytest.mark.data
def test_laikago_file_is_rejected_clearly(shared_data):
  path = shared_data / "laikago_motions" / "dog_pace.txt"
  with pytest.raises(ValueError, match="laikago_motions files are for another robot"):
    formats.load_max_json(path)


@pytest.mark.data
def test_mapping_minimises_stance_foot_slip(shared_data, fk):
  # The right convention keeps stance feet still: on dog_back_001_ret (walking backwards) the median
  # horizontal speed of the two lowest feet is 0.037 m/s with our mapping, 0.275 m/s with the hip sign
  # flipped and 0.285 m/s with the quaternion conjugated (measured).
  clip = formats.load_max_json(shared_data / "lifelike_max_motions" / "dog_back_001_ret.txt")

  def stance_slip(quat, joints):
    feet = np.asarray(kin.foot_positions(fk, clip.root_pos, quat, joints))
    speed = np.linalg.norm(np.diff(feet[..., :2], axis=0), axis=-1) * clip.fps
    z = feet[:-1, :, 2]
    return float(np.median(speed[z <= np.sort(z, axis=1)[:, [1]]]))

  ours = stance_slip(clip.root_quat, clip.joint_pos)
  assert ours < 0.06
  assert ours < 0.3 * stance_slip(clip.root_quat, clip.joint_pos * np.array([-1.0, 1, 1] * 4))
  assert ours < 0.3 * stance_slip(clip.root_quat * np.array([1.0, -1, -1, -1]), clip.joint_pos)
