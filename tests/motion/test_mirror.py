"""Left-right mirroring: signs from the MJCF, exact involution, FK parity of the mirrored feet."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from vqloco import robot as robot_lib
from vqloco.motion import clip as clip_lib
from vqloco.motion import kinematics as kin
from vqloco.motion import mirror as mirror_lib


@pytest.fixture(scope="module")
def joint_mirror(robot):
  return mirror_lib.make_joint_mirror(robot)


def random_clip(robot, num: int = 40, seed: int = 0) -> clip_lib.MotionClip:
  rng = np.random.default_rng(seed)
  lo, hi = robot.joint_range[:, 0], robot.joint_range[:, 1]
  quat = rng.normal(size=(num, 4))
  return clip_lib.MotionClip(
      name="toy",
      source="test",
      fps=60.0,
      root_pos=rng.normal(size=(num, 3)),
      root_quat=quat / np.linalg.norm(quat, axis=1, keepdims=True),
      joint_pos=rng.uniform(lo, hi, size=(num, 12)),
      gait=rng.integers(0, len(clip_lib.GAITS), num),
  )


def test_signs_and_partners_from_the_mjcf(joint_mirror):
  # Hips turn about +x: reflected (axial) -> opposite sign; thighs/knees about +y keep theirs.
  np.testing.assert_array_equal(joint_mirror.sign, [-1, 1, 1] * 4)
  # FR <-> FL, HR <-> HL.
  np.testing.assert_array_equal(joint_mirror.partner, [3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8])


def test_mirroring_twice_is_identity(robot, joint_mirror):
  clip = random_clip(robot)
  back = mirror_lib.mirror_clip(mirror_lib.mirror_clip(clip, joint_mirror), joint_mirror)
  assert back.name == clip.name and back.source == clip.source
  for field in ("root_pos", "root_quat", "joint_pos", "gait"):
    np.testing.assert_array_equal(getattr(back, field), getattr(clip, field), err_msg=field)


def test_mirrored_feet_match_fk(robot, joint_mirror):
  clip = random_clip(robot, num=16, seed=1)
  mirrored = mirror_lib.mirror_clip(clip, joint_mirror)
  assert mirrored.name == "toy_mirror" and mirrored.source == "test (mirrored)"
  fk = kin.make_forward_kinematics(robot)
  feet = lambda c: np.asarray(kin.foot_positions(fk, *(jnp.asarray(x, jnp.float32) for x in (c.root_pos, c.root_quat, c.joint_pos))))  # noqa: E731
  np.testing.assert_allclose(feet(mirrored), mirror_lib.mirror_feet(feet(clip)), atol=2e-6)
  # Mirrored angles of in-range poses stay in range (the MJCF ranges are mirror images).
  q = mirrored.joint_pos
  assert np.all((q >= robot.joint_range[:, 0] - 1e-12) & (q <= robot.joint_range[:, 1] + 1e-12))


def test_quaternion_hand_computed():
  # Yaw +30 deg about z -> yaw -30 deg; pitch (about y) is its own mirror image.
  yaw = np.array([np.cos(np.pi / 12), 0.0, 0.0, np.sin(np.pi / 12)])
  np.testing.assert_allclose(mirror_lib.mirror_quats(yaw), [np.cos(np.pi / 12), 0, 0, -np.sin(np.pi / 12)])
  pitch = np.array([np.cos(0.2), 0.0, np.sin(0.2), 0.0])
  np.testing.assert_allclose(mirror_lib.mirror_quats(pitch), pitch)
  np.testing.assert_allclose(mirror_lib.mirror_positions(np.array([1.0, 2.0, 3.0])), [1.0, -2.0, 3.0])


def test_with_mirrors_doubles(robot):
  clips = [random_clip(robot, seed=s) for s in range(2)]
  clips[1] = dataclasses.replace(clips[1], name="other")
  doubled = mirror_lib.with_mirrors(clips, robot)
  assert [c.name for c in doubled] == ["toy", "other", "toy_mirror", "other_mirror"]
