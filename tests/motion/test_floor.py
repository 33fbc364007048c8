"""Floor repair of retargeted clips (vqloco.motion.floor): feet kept above the floor, untouched legs and frames
bit for bit, smooth joints; on the real dog_idle_004 the 0.21 m penetration goes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vqloco import robot as robot_lib
from vqloco.motion import builtin, floor, formats


@pytest.fixture(scope="module")
def max_robot():
  return robot_lib.make_robot()


def test_a_sunk_stretch_is_lifted_and_nothing_else_moves(max_robot):
  """trot_straight with its root lowered 4 cm over frames 40-70 (the stance feet 1.5 cm under the floor): the
  repaired clip keeps every foot centre above radius - tolerance, the root motion exactly, and every frame
  outside the padded, ramped span bit for bit."""
  clip = next(c for c in builtin.builtin_clips() if c.name == "trot_straight")
  root = np.array(clip.root_pos)
  root[40:71, 2] -= 0.04
  sunk = dataclasses.replace(clip, root_pos=root)
  config = floor.FloorRepairConfig()
  radius = 0.025
  assert floor.foot_heights(sunk, max_robot).min() < radius - config.tolerance - 0.01
  out, report = floor.repair_floor_penetration(sunk, max_robot, config)
  after = floor.foot_heights(out, max_robot)
  assert after.min() >= radius - config.tolerance - 1e-3 and report["frames_below_after"] == 0.0
  np.testing.assert_array_equal(out.root_pos, sunk.root_pos)
  np.testing.assert_array_equal(out.root_quat, sunk.root_quat)
  reach = int(round((config.pad_s + config.ramp_s) * clip.fps)) + 1
  changed = np.flatnonzero(np.any(out.joint_pos != sunk.joint_pos, axis=1))
  assert changed.size and changed.min() >= 40 - reach and changed.max() <= 70 + reach
  assert report["max_joint_speed_after"] <= max(report["max_joint_speed_before"], 20.0) + 1e-6
  assert out.source.endswith("+floor") and out.name == clip.name


def test_a_clean_clip_comes_back_unchanged(max_robot):
  clip = next(c for c in builtin.builtin_clips() if c.name == "walk_straight")
  out, report = floor.repair_floor_penetration(clip, max_robot)
  assert out is clip and report["changed_fraction"] == 0.0


def test_bad_settings_name_the_field():
  with pytest.raises(ValueError, match="ramp_s"):
    floor.FloorRepairConfig(pad_s=0.02, ramp_s=0.05)
  with pytest.raises(ValueError, match="tolerance"):
    floor.FloorRepairConfig(tolerance=-1.0)


def test_the_real_idle_clip_loses_its_penetration_and_its_speed_spikes(shared_data, max_robot):
  clip = formats.load_max_json(shared_data / "lifelike_max_motions" / "dog_idle_004_ret.txt")
  out, report = floor.repair_floor_penetration(clip, max_robot)
  assert report["lowest_before_m"] < -0.2 and report["lowest_after_m"] > 0.0
  assert report["frames_outside_range_before"] > 0.01
  assert report["max_joint_speed_after"] < 0.5 * report["max_joint_speed_before"]
  assert report["changed_fraction"] < 0.15  # only the offending legs' spans
