"""Reference sampling: exact at frames, continuous, numpy parity, analytic velocities, loop offsets."""

from __future__ import annotations

import dataclasses
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vqloco.motion import kinematics as kin
from vqloco.motion import sampling
from vqloco.motion.clip import GAITS, MotionClip, MotionLibrary

RADIUS, SPEED = 2.0, 1.5  # m, m/s: yaw rate SPEED / RADIUS = 0.75 rad/s
YAW_RATE = SPEED / RADIUS
AMP, OMEGA = 0.5, 2 * np.pi * 1.25  # joint amplitude rad, frequency rad/s (period 0.8 s)


def circle_state(t):
  """Analytic state at times t [n]: root on a circle (centre (0, R)), heading tangent, joints sinusoids."""
  phi = YAW_RATE * t
  root_pos = np.stack([RADIUS * np.sin(phi), RADIUS * (1 - np.cos(phi)), 0.3 + 0.0 * t], axis=1)
  lin_vel = np.stack([SPEED * np.cos(phi), SPEED * np.sin(phi), 0.0 * t], axis=1)
  phase = OMEGA * t[:, None] + np.arange(12) * 0.3
  return {
      "root_pos": root_pos,
      "root_quat": np.asarray(kin.quat_from_yaw(phi), np.float64),
      "joint_pos": 0.2 + AMP * np.sin(phase),
      "joint_vel": AMP * OMEGA * np.cos(phase),
      "root_lin_vel": lin_vel,
      "root_ang_vel": np.stack([0.0 * t, 0.0 * t, YAW_RATE + 0.0 * t], axis=1),
  }


def circle_clip(name, duration, fps=60.0, loop=False):
  t = np.arange(int(round(duration * fps)) + 1) / fps
  s = circle_state(t)
  gait = np.where(t < duration / 2, GAITS.index("walk"), GAITS.index("run"))
  return MotionClip(name, "synthetic circle", fps, s["root_pos"], s["root_quat"], s["joint_pos"], gait, loop)


@pytest.fixture(scope="module")
def lib(robot):
  # 0: open 2 s arc; 1: one looping joint period (0.8 s) of the same circle: looping it must continue
  # the circle (the cycle transform turns the root by 0.6 rad and moves it along the chord each cycle).
  clips = [circle_clip("arc", 2.0), circle_clip("loop", 2 * np.pi / OMEGA, loop=True)]
  return MotionLibrary.from_clips(clips, robot)


@pytest.fixture(scope="module")
def sample_fn():
  return jax.jit(sampling.sample_reference)


FIELDS = ("root_pos", "joint_pos", "joint_vel", "root_lin_vel", "root_ang_vel")


def test_exact_at_frame_times(lib, sample_fn):
  frames = np.array([0, 1, 17, 60, 119, 120])
  ref = sample_fn(lib, jnp.zeros(6, jnp.int32), frames / 60.0)
  for field in ("root_pos", "joint_pos", "joint_vel", "root_lin_vel", "root_ang_vel", "foot_pos"):
    np.testing.assert_allclose(getattr(ref, field), np.asarray(getattr(lib, field))[frames], atol=2e-5)
  np.testing.assert_allclose(kin.quat_angle_between(ref.root_quat, lib.root_quat[frames]), 0.0, atol=1e-3)
  np.testing.assert_array_equal(ref.gait, np.asarray(lib.gait)[frames])


def test_matches_numpy_interpolation(lib, sample_fn):
  rng = np.random.default_rng(1)
  t = rng.uniform(0.0, 2.0, size=16)
  ref = sample_fn(lib, jnp.zeros(16, jnp.int32), t)
  grid = np.arange(121) / 60.0
  for field in FIELDS:
    table = np.asarray(getattr(lib, field))[:121]
    expected = np.stack([np.interp(t, grid, table[:, k]) for k in range(table.shape[1])], axis=1)
    np.testing.assert_allclose(getattr(ref, field), expected, atol=2e-5, err_msg=field)


def test_velocities_match_analytic(lib, sample_fn):
  # Off-frame times, away from the open clip's first and last interval (one-sided differences there,
  # error A ω² h / 2 = 0.26 rad/s). Errors (h = 1/60 s): central difference A ω (ω h)²/6 = 0.013 rad/s
  # for the joints, v (ω_yaw h)²/6 = 4e-5 m/s for the root; lerp adds A ω³ h²/8 = 0.0095 rad/s.
  # Measured: 0.0196 rad/s, 6.6e-5 m/s, 2.7e-6 rad/s.
  t = np.linspace(0.037, 1.963, 25)
  ref = sample_fn(lib, jnp.zeros(25, jnp.int32), t)
  truth = circle_state(t)
  np.testing.assert_allclose(ref.joint_vel, truth["joint_vel"], atol=0.025)
  np.testing.assert_allclose(ref.root_lin_vel, truth["root_lin_vel"], atol=2e-4)
  np.testing.assert_allclose(ref.root_ang_vel, truth["root_ang_vel"], atol=1e-4)
  # Positions: lerp error A ω² h²/8 = 1.2e-3 rad, chord sag R (ω_yaw h)²/8 = 2e-5 m.
  np.testing.assert_allclose(ref.joint_pos, truth["joint_pos"], atol=1.5e-3)
  np.testing.assert_allclose(ref.root_pos, truth["root_pos"], atol=5e-5)
  np.testing.assert_allclose(kin.quat_angle_between(ref.root_quat, truth["root_quat"]), 0.0, atol=1e-3)


def test_continuous_in_time(lib, sample_fn):
  # Across a frame boundary (t = 30/60 s) a 1e-4 s step moves the state by about rate · 1e-4.
  t = np.array([0.5 - 5e-5, 0.5 + 5e-5])
  ref = sample_fn(lib, jnp.zeros(2, jnp.int32), t)
  assert np.abs(np.diff(ref.root_pos, axis=0)).max() < SPEED * 1e-4 * 1.5
  assert np.abs(np.diff(ref.joint_pos, axis=0)).max() < AMP * OMEGA * 1e-4 * 1.5
  assert float(kin.quat_angle_between(ref.root_quat[0], ref.root_quat[1])) < YAW_RATE * 1e-4 * 1.5


def test_looping_continues_the_circle(lib, sample_fn):
  # Two and a half cycles later the looped clip must still follow the analytic circle.
  period = 2 * np.pi / OMEGA
  t = np.array([0.1, 1.0, 2.3, 2.5 * period, 3 * period, 7.3 * period])
  ref = sample_fn(lib, jnp.ones(6, jnp.int32), t)
  truth = circle_state(t)
  np.testing.assert_allclose(ref.root_pos, truth["root_pos"], atol=2e-4)
  np.testing.assert_allclose(ref.root_lin_vel, truth["root_lin_vel"], atol=3e-4)
  np.testing.assert_allclose(ref.joint_pos, truth["joint_pos"], atol=2e-3)
  np.testing.assert_allclose(kin.quat_angle_between(ref.root_quat, truth["root_quat"]), 0.0, atol=1e-3)
  # Feet follow the same rigid cycle motion: relative to the root they turn with the accumulated yaw.
  base = sample_fn(lib, jnp.ones(6, jnp.int32), np.mod(t, period))
  yaw = YAW_RATE * (t - np.mod(t, period))
  c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
  rel = np.asarray(base.foot_pos - base.root_pos[:, None, :])
  turned = np.stack([c * rel[..., 0] - s * rel[..., 1], s * rel[..., 0] + c * rel[..., 1], rel[..., 2]], -1)
  np.testing.assert_allclose(ref.foot_pos - ref.root_pos[:, None, :], turned, atol=2e-4)


def test_non_looping_clamps(lib, sample_fn):
  ref = sample_fn(lib, jnp.zeros(2, jnp.int32), np.array([-1.0, 5.0]))
  np.testing.assert_allclose(ref.root_pos, np.asarray(lib.root_pos)[[0, 120]], atol=1e-6)
  np.testing.assert_allclose(ref.root_lin_vel, np.asarray(lib.root_lin_vel)[[0, 120]], atol=1e-6)
  ended = sampling.motion_ended(lib, jnp.array([0, 0, 1]), jnp.array([1.9, 2.0, 100.0]))
  np.testing.assert_array_equal(ended, [False, True, False])


def test_gait_of_nearer_frame(lib, sample_fn):
  # Clip 0 switches walk -> run at t = 1 s (frame 60).
  ref = sample_fn(lib, jnp.zeros(3, jnp.int32), np.array([0.99, 59.4 / 60, 59.6 / 60]))
  np.testing.assert_array_equal(ref.gait, [GAITS.index("walk"), GAITS.index("walk"), GAITS.index("run")])


def test_root_height_alone_matches_the_full_sample(robot, sample_fn):
  bobbing = []
  for name, loop in (("bob", False), ("bob_loop", True)):  # the root bobs 0.3 + 0.1 sin(2 pi t) m
    clip = circle_clip(name, 2.0, loop=loop)
    z = 0.3 + 0.1 * np.sin(2 * np.pi * np.arange(clip.root_pos.shape[0]) / clip.fps)
    bobbing.append(dataclasses.replace(clip, root_pos=np.concatenate([clip.root_pos[:, :2], z[:, None]], 1)))
  lib = MotionLibrary.from_clips(bobbing, robot)
  clip_ids, times = jnp.array([0, 0, 1, 1]), np.array([0.013, 1.7, 0.4, 5.3])  # 5.3 s: a later loop cycle
  heights = jax.jit(sampling.sample_root_height)(lib, clip_ids, times)
  np.testing.assert_allclose(heights, sample_fn(lib, clip_ids, times).root_pos[:, 2], atol=1e-6)
  np.testing.assert_allclose(heights, 0.3 + 0.1 * np.sin(2 * np.pi * np.array([0.013, 1.7, 0.4, 1.3])), atol=2e-3)


def test_vmap_and_future_offsets(lib):
  ids = jnp.array([0, 1, 1, 0])
  times = jnp.array([0.0, 0.3, 5.0, 1.7])
  vmapped = jax.jit(jax.vmap(sampling.sample_reference, in_axes=(None, 0, 0)))(lib, ids, times)
  assert vmapped.foot_pos.shape == (4, 4, 3) and vmapped.joint_pos.shape == (4, 12)
  offsets = jnp.array([1 / 30, 1 / 15, 1 / 3, 1.0])
  ahead = jax.jit(sampling.sample_references_ahead)(lib, ids, times, offsets)
  assert ahead.root_pos.shape == (4, 4, 3) and ahead.gait.shape == (4, 4)
  direct = sampling.sample_reference(lib, ids[2], times[2] + offsets[3])
  np.testing.assert_allclose(ahead.root_pos[2, 3], direct.root_pos, atol=1e-5)


@pytest.mark.data
def test_real_library_sampling(shared_data, robot):
  from vqloco.motion.formats import load_clips

  names = ("dog_jump_002_ret.txt", "dog_quad_walkrun_007_ret.txt")
  paths = [shared_data / "lifelike_max_motions" / n for n in names]
  real = MotionLibrary.from_clips(load_clips(paths), robot)
  ids = jnp.array([0, 0, 1, 1])
  times = jnp.array([0.0, 176 / 120, 3.3, 100.0])  # frame 0, the first jump apex, mid-clip, past the end
  ref = jax.jit(sampling.sample_reference)(real, ids, times)
  np.testing.assert_allclose(ref.root_pos[1, 2], 0.589, atol=1e-3)  # apex height of the first jump
  assert int(ref.gait[1]) == GAITS.index("jump")
  last = int(real.start_idx[1] + real.num_frames[1] - 1)
  np.testing.assert_allclose(ref.root_pos[3], real.root_pos[last], atol=1e-6)
  speed = np.linalg.norm(np.asarray(ref.root_lin_vel)[:, :2], axis=1)
  assert np.all(speed < 6.0)
  assert np.all(np.isfinite(np.asarray(ref.foot_pos)))
