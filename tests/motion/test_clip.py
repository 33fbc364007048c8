"""MotionClip validation, .npz round trips and MotionLibrary layout, velocities and FK feet."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vqloco.motion import clip as clip_lib
from vqloco.motion import kinematics as kin
from vqloco.motion.clip import GAITS, MotionClip, MotionLibrary


def line_clip(name="line", num=31, fps=30.0, speed=1.0, x0=0.0, loop=False, joint_rate=0.5):
  """Root moving along +x at ``speed`` m/s at height 0.3 m; every joint at home + joint_rate · t."""
  t = np.arange(num) / fps
  root_pos = np.stack([x0 + speed * t, np.zeros(num), np.full(num, 0.3)], axis=1)
  joint_pos = np.tile([0.0, 0.9, -1.7] * 4, (num, 1)) + joint_rate * t[:, None]
  return MotionClip(
      name=name,
      source="test",
      fps=fps,
      root_pos=root_pos,
      root_quat=np.tile([1.0, 0, 0, 0], (num, 1)),
      joint_pos=joint_pos,
      gait=np.full(num, GAITS.index("walk")),
      loop=loop,
  )


def test_gaits_constant():
  assert GAITS == ("stand", "walk", "run", "jump", "sit")


@pytest.mark.parametrize(
    "change, message",
    [
        ({"root_pos": np.zeros((31, 2))}, r"'line': root_pos must have shape \[T, 3\]"),
        ({"joint_pos": np.zeros((30, 12))}, r"joint_pos must have shape \[T, 12\] with T = 31"),
        ({"fps": 0.0}, "fps must be finite and > 0"),
        ({"gait": np.full(31, 7)}, r"gait must index GAITS .* frame 0 has 7"),
        ({"gait": np.zeros(31)}, "gait must be an integer array"),
    ],
)
def test_validation_messages(change, message):
  with pytest.raises(ValueError, match=message):
    dataclasses.replace(line_clip(), **change)


def test_validation_finds_bad_frames():
  clip = line_clip()
  pos = clip.root_pos.copy()
  pos[7, 1] = np.nan
  with pytest.raises(ValueError, match="root_pos has non-finite values at frame 7"):
    dataclasses.replace(clip, root_pos=pos)
  quat = clip.root_quat.copy()
  quat[4] = [2.0, 0, 0, 0]
  with pytest.raises(ValueError, match=r"unit quaternions .* frame 4 has \|q\| = 2.000000"):
    dataclasses.replace(clip, root_quat=quat)
  with pytest.raises(ValueError, match="at least 2 frames"):
    line_clip(num=1)


def test_quaternions_are_normalised_and_timing():
  clip = line_clip()
  quat = clip.root_quat * (1 + 5e-4)  # within tolerance: normalised
  clip = dataclasses.replace(clip, root_quat=quat)
  np.testing.assert_allclose(np.linalg.norm(clip.root_quat, axis=1), 1.0, atol=1e-12)
  assert clip.num_frames == 31
  assert clip.duration == pytest.approx(1.0)  # (31 - 1) / 30
  assert clip.gait.dtype == np.int8


def test_npz_round_trip(tmp_path):
  clips = [line_clip("a"), line_clip("b", num=12, fps=60.0, loop=True)]
  path = clip_lib.save_clips(tmp_path / "clips.npz", clips)
  back, weights = clip_lib.read_clips_file(path)
  assert weights is None
  for c, b in zip(clips, back):
    assert (b.name, b.source, b.fps, b.loop) == (c.name, c.source, c.fps, c.loop)
    for field in ("root_pos", "root_quat", "joint_pos", "gait"):
      np.testing.assert_array_equal(getattr(b, field), getattr(c, field))
  single = clip_lib.save_clips(tmp_path / "one.npz", clips[:1])
  assert clip_lib.load_clip(single).name == "a"
  with pytest.raises(ValueError, match="expected a single clip, the file holds 2"):
    clip_lib.load_clip(path)


def test_npz_errors(tmp_path):
  with pytest.raises(FileNotFoundError, match="motion clips file not found: .*missing.npz"):
    clip_lib.read_clips_file(tmp_path / "missing.npz")
  bad = tmp_path / "bad.npz"
  bad.write_text("not a zip")
  with pytest.raises(ValueError, match="bad.npz: not a readable .npz"):
    clip_lib.read_clips_file(bad)
  partial = tmp_path / "partial.npz"
  np.savez(partial, metadata=np.array(json.dumps({"format": clip_lib.FILE_FORMAT})))
  with pytest.raises(ValueError, match=r"partial.npz: clips file is missing arrays \['num_frames'"):
    clip_lib.read_clips_file(partial)
  with pytest.raises(ValueError, match="must end in .npz"):
    clip_lib.save_clips(tmp_path / "x.txt", [line_clip()])


@pytest.fixture(scope="module")
def library(robot):
  clips = [
      line_clip("slow", num=31, fps=30.0, speed=1.0),
      # Starts 100 m away: differences across the clip boundary would give a huge velocity.
      line_clip("far", num=21, fps=60.0, speed=-2.0, x0=100.0, joint_rate=-1.0),
  ]
  return MotionLibrary.from_clips(clips, robot, weights=[1.0, 3.0])


def test_library_layout(library):
  np.testing.assert_array_equal(library.start_idx, [0, 31])
  np.testing.assert_array_equal(library.num_frames, [31, 21])
  np.testing.assert_allclose(library.duration, [1.0, 20 / 60])
  np.testing.assert_allclose(library.weights, [0.25, 0.75])
  np.testing.assert_array_equal(np.asarray(library.frame_clip)[[0, 30, 31, 51]], [0, 0, 1, 1])
  assert library.root_pos.shape == (52, 3) and library.foot_pos.shape == (52, 4, 3)
  assert library.total_frames == 52 and library.num_clips == 2
  assert library.clip_index("far") == 1
  with pytest.raises(ValueError, match="no clip 'nope'"):
    library.clip_index("nope")


def test_velocities_stay_within_clips(library):
  # Constant velocities, so every finite difference (one-sided at the ends) is exact.
  lin = np.asarray(library.root_lin_vel)
  np.testing.assert_allclose(lin[:31], np.tile([1.0, 0, 0], (31, 1)), atol=1e-5)
  np.testing.assert_allclose(lin[31:], np.tile([-2.0, 0, 0], (21, 1)), atol=1e-5)
  np.testing.assert_allclose(library.joint_vel[:31], 0.5, atol=1e-5)
  np.testing.assert_allclose(library.joint_vel[31:], -1.0, atol=1e-5)
  np.testing.assert_allclose(library.root_ang_vel, 0.0, atol=1e-6)


def test_looping_clip_velocities_wrap():
  # One period of cos(2π t) (T = 21 frames at 20 fps, h = 0.05 s, duration 1 s).
  fps, num, h = 20.0, 21, 0.05
  t = np.arange(num) / fps
  clip = line_clip(num=num, fps=fps, loop=True)
  clip = dataclasses.replace(clip, joint_pos=np.cos(2 * np.pi * t)[:, None] * np.ones(12))
  looped, _, _ = clip_lib.compute_clip_velocities(clip)
  opened, _, _ = clip_lib.compute_clip_velocities(dataclasses.replace(clip, loop=False))
  # Looping: frame 0's neighbours are frame 1 and frame T-2 (t = -h): (cos 2πh - cos 2πh) / 2h = 0,
  # the true derivative; the last frame wraps to the same value.
  np.testing.assert_allclose(looped[[0, -1]], 0.0, atol=1e-12)
  # Open clip: forward difference (cos 2πh - 1) / h = (0.9510565 - 1) / 0.05 = -0.978870.
  np.testing.assert_allclose(opened[0], -0.978870, atol=1e-6)
  np.testing.assert_allclose(opened[-1], 0.978870, atol=1e-6)
  # Inside, both are central: at t = 0.25, -sin(2πh) / h · sin(π/2) = -0.309017 / 0.05 = -6.180340.
  np.testing.assert_allclose(looped[5], -6.180340, atol=1e-6)
  np.testing.assert_allclose(opened[5], looped[5], atol=1e-12)


def test_cycle_transform_of_turning_loop():
  # Quarter circle of radius 1 m from (0, 0) to (1, 1), heading turning 0 -> 90°.
  num = 11
  phi = np.linspace(0, np.pi / 2, num)
  root_pos = np.stack([np.sin(phi), 1 - np.cos(phi), np.full(num, 0.3)], axis=1)
  quat = np.asarray(kin.quat_from_yaw(phi), np.float64)
  clip = dataclasses.replace(line_clip(num=num, loop=True), root_pos=root_pos, root_quat=quat)
  start, delta, yaw = clip_lib.compute_cycle_transform(clip)
  np.testing.assert_allclose(start, 0.0, atol=1e-12)
  np.testing.assert_allclose(delta, [1.0, 1.0, 0.0], atol=1e-12)
  assert yaw == pytest.approx(np.pi / 2, abs=1e-6)
  _, _, nonloop_yaw = clip_lib.compute_cycle_transform(dataclasses.replace(clip, loop=False))
  assert nonloop_yaw == 0.0


def test_foot_positions_are_fk(library, robot):
  fk = kin.make_forward_kinematics(robot)
  expected = kin.foot_positions(fk, library.root_pos[40], library.root_quat[40], library.joint_pos[40])
  np.testing.assert_allclose(library.foot_pos[40], expected, atol=1e-6)


def test_library_is_a_pytree(library):
  fn = jax.jit(lambda lib, i: lib.root_pos[lib.start_idx[i]])
  np.testing.assert_allclose(fn(library, 1), [100.0, 0.0, 0.3], atol=1e-5)
  leaves = jax.tree_util.tree_leaves(library)
  assert all(isinstance(x, jnp.ndarray) for x in leaves) and len(leaves) == 18


def test_library_round_trips(library, robot, tmp_path):
  back = library.clip(1)
  assert back.name == "far" and back.num_frames == 21 and back.fps == 60.0
  np.testing.assert_allclose(back.root_pos[0], [100.0, 0, 0.3], atol=1e-5)
  path = library.save(tmp_path / "lib.npz")
  loaded = MotionLibrary.load(path, robot)
  assert loaded.names == library.names
  np.testing.assert_allclose(loaded.weights, library.weights, atol=1e-7)
  np.testing.assert_allclose(loaded.joint_vel, library.joint_vel, atol=1e-5)


def test_library_errors(robot):
  with pytest.raises(ValueError, match=r"unique, repeated: \['line'\]"):
    MotionLibrary.from_clips([line_clip(), line_clip()], robot)
  with pytest.raises(ValueError, match="weights must be 1 finite values >= 0"):
    MotionLibrary.from_clips([line_clip()], robot, weights=[-1.0])
  with pytest.raises(ValueError, match="at least one clip"):
    MotionLibrary.from_clips([], robot)
