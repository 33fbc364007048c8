"""The procedural dog: published gait figures, determinism, ballistic jumps, planted feet, reach, paths."""

from __future__ import annotations

import numpy as np
import pytest

from vqloco.motion import keypoints as kp_lib
from vqloco.motion import synthetic as syn

SKELETON = syn.DogSkeleton()


@pytest.fixture(scope="module")
def library():
  return {c.name: c for c in syn.generate_library(seed=0)}


def centre(clip: kp_lib.KeypointClip) -> np.ndarray:
  return clip.keypoints(kp_lib.LEG_ROOT_KEYPOINTS).mean(axis=1)


def test_gait_figures_hand_computed():
  h = SKELETON.height  # 1.05 * 0.386 = 0.4053 m
  # Alexander & Jayes: lambda = 2.3 h (v^2 / g h)^0.3. At v = 3.2 m/s: Fr = 10.24 / (9.81 * 0.4053) = 2.575,
  # Fr^0.3 = 1.328, lambda = 2.3 * 0.4053 * 1.328 = 1.238 m, f = 3.2 / 1.238 = 2.585 Hz.
  np.testing.assert_allclose(syn.stride_frequency(np.array([3.2]), h), [2.585], atol=5e-3)
  # Heglund et al. 1974: 269 M^-0.14 strides/min = 2.78 Hz for 30 kg, within 10 % of ours.
  assert abs(syn.stride_frequency(np.array([3.2]), h)[0] / (269 * 30**-0.14 / 60) - 1) < 0.1
  duty = syn.duty_factor(np.array([0.0, 1.0, 2.2, 5.0]))
  # Knots (0.3, 0.75), (1.3, 0.6): 0.75 - 0.15 * 0.7 = 0.645; (1.7, 0.5), (3.0, 0.4): 0.5 - 0.1 * 0.5 / 1.3
  # = 0.4615; (3.4, 0.35), (6.0, 0.24): 0.35 - 0.11 * 1.6 / 2.6 = 0.2823.
  np.testing.assert_allclose(duty, [1.0, 0.645, 0.4615, 0.2823], atol=1e-4)
  w = syn.gait_weights(np.array([0.5, 2.2, 4.5]))
  np.testing.assert_allclose(w, [[1, 0, 0], [0, 1, 0], [0, 0, 1]])
  # Trot: diagonal pairs FR+HL and FL+HR touch down together (offsets equal mod 1).
  trot = np.mod(syn.TROT_OFFSETS, 1.0)
  assert trot[0] == trot[3] and trot[1] == trot[2] and abs(trot[0] - trot[1]) == 0.5


def test_deterministic_from_seed():
  a, b = syn.generate_clip("trot_circle", seed=3), syn.generate_clip("trot_circle", seed=3)
  np.testing.assert_array_equal(a.positions, b.positions)
  c = syn.generate_clip("trot_circle", seed=4)
  assert a.positions.shape != c.positions.shape or not np.allclose(a.positions, c.positions)
  with pytest.raises(ValueError, match="unknown synthetic recipe 'moonwalk'"):
    syn.generate_clip("moonwalk")


def test_library_covers_every_gait(library):
  assert set(library) == set(syn.RECIPES)
  seconds = sum(np.bincount(c.gait, minlength=5) for c in library.values()) / syn.FPS
  assert np.all(seconds > 5.0), seconds  # stand, walk, run, jump, sit all present
  total = sum(c.duration for c in library.values())
  assert 180 < total < 220, total  # measured 3.3 min of dog motion (6.5 min of robot clips with mirrors)
  jump_s = seconds[3]
  assert 18 < jump_s < 30, jump_s  # 22 jumps, ~1 s each (0.6-1 min with mirrors); measured 19.2 s
  for clip in library.values():
    assert clip.keypoint_names == kp_lib.DOG_MOCAP_KEYPOINTS and clip.fps == 60.0


JUMPS = {"jump_running": 6, "jump_standing": 6, "jump_long": 5, "jump_circle": 5}


def test_jumps_are_ballistic(library):
  for name, count in JUMPS.items():
    clip = library[name]
    airborne = ~kp_lib.detect_toe_contacts(clip).any(axis=1)
    runs = [(a, b) for a, b in kp_lib.find_runs(airborne, True)]
    flights = [(a, b) for a, b in runs if b - a >= 12]  # jumps (~0.4 s), not a trot's suspension
    assert len(flights) == count, (name, [b - a for a, b in runs])
    # After landing the gait resumes without a hop: every other airborne run is a trot suspension (the
    # jump_long gait at 1.8-2 m/s) or a frame or two at touch-down.
    assert max([b - a for a, b in runs if b - a < 12] or [0]) <= 4, (name, [b - a for a, b in runs])
    flight = np.zeros_like(airborne)
    for start, stop in flights:
      flight[start:stop] = True
    inner = flight[1:-1] & flight[:-2] & flight[2:]
    # Second difference of the leg-root centre height: z'' = -g in flight (exact for a parabola).
    accel = np.diff(centre(clip)[:, 2], 2) * syn.FPS**2
    np.testing.assert_allclose(accel[inner], -syn.GRAVITY, atol=1e-6)
    rise = centre(clip)[:, 2].max() - SKELETON.height
    assert 0.2 < rise < 0.3, (name, rise)


def test_sit_pose_hand_computed(library):
  pose = syn.SitPose()
  # Front roots: x = 0.231 cos 0.6 = 0.19065, z = 0.205 + 0.231 sin 0.6 = 0.33543; the toe 0.98 * 0.5061 =
  # 0.49598 m away on the floor: sqrt(0.49598^2 - 0.33543^2) = 0.36535 m ahead; 0.19065 + 0.36535 - 0.231
  # (standing) = 0.32500.
  # Hind: -0.19065 - 0.235 + 0.231 = -0.19465.
  np.testing.assert_allclose(pose.toe_offsets(SKELETON)[:, 0], [0.325, 0.325, -0.19465, -0.19465], atol=2e-5)
  clip = library["sit"]
  sitting = clip.gait == syn.GAIT_INDEX["sit"]
  c, roots = centre(clip), clip.keypoints(kp_lib.LEG_ROOT_KEYPOINTS)
  held = sitting & (c[:, 2] < c[sitting, 2].min() + 1e-9)
  assert held.sum() > 2 * 60  # two sits, each held >= 2 s
  # The recipe draws height 0.2-0.21 m and pitch 0.56-0.64 rad: hind roots 0.2 - 0.231 sin 0.64 = 0.062 m
  # at the lowest, front roots 0.2 + 0.231 sin 0.56 = 0.323 m or more.
  assert 0.2 - 1e-9 < c[held, 2].min() < 0.21
  assert np.all(roots[held][:, 2:, 2] > 0.06) and np.all(roots[held][:, 2:, 2] < 0.085)
  assert np.all(roots[held][:, :2, 2] > 0.32)
  toes = clip.keypoints(kp_lib.TOE_KEYPOINTS)
  assert np.all(toes[held][..., 2] < 1e-9)  # all four paws planted while sitting


def test_planted_toes_do_not_slide_and_stay_in_reach(library):
  front, hind = SKELETON.scale * np.sum(SKELETON.front_bones), SKELETON.scale * np.sum(SKELETON.hind_bones)
  for clip in library.values():
    toes, roots = clip.keypoints(kp_lib.TOE_KEYPOINTS), clip.keypoints(kp_lib.LEG_ROOT_KEYPOINTS)
    assert toes[..., 2].min() >= 0.0
    reach = np.linalg.norm(toes - roots, axis=-1)
    # Legs never stretch beyond their bones by more than 4 % (two-bone IK absorbs the rest).
    assert reach[:, :2].max() < 1.04 * front and reach[:, 2:].max() < 1.04 * hind, clip.name
    on_floor = toes[..., 2] < 1e-9
    still = on_floor[1:] & on_floor[:-1]
    slide = np.linalg.norm(np.diff(toes, axis=0), axis=-1)
    assert slide[still].max() < 1e-9, clip.name  # a planted toe does not move at all


def test_bones_keep_their_lengths(library):
  clip = library["walk_straight"]
  s = SKELETON.scale
  for leg, (a, b, length) in {
      "FL": ("FL_elbow", "FL_wrist", SKELETON.front_bones[2]),
      "HR": ("HR_root", "HR_knee", SKELETON.hind_bones[0]),
  }.items():
    bone = np.linalg.norm(clip.keypoint(a) - clip.keypoint(b), axis=-1)
    np.testing.assert_allclose(np.median(bone), s * length, rtol=1e-3, err_msg=leg)


def test_paths_and_speeds(library):
  # Sprint: three straight runs and two 180 deg turns, peaking near 5.2 m/s (robot ~4 m/s after scaling).
  xy = centre(library["sprint_turns"])[:, :2]
  speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) * syn.FPS
  assert 4.8 < speed.max() < 5.4
  heading = np.unwrap(np.arctan2(*np.diff(xy[::6], axis=0).T[::-1]))
  assert abs(heading[-5] - heading[5]) < 0.3  # back on the first heading after +180 and -180 deg
  # A square lap turns by 2 pi in total and ends next to where it started.
  square = centre(library["walk_square"])[:, :2]
  moving = np.linalg.norm(np.diff(square, axis=0), axis=1) > 0.3 / syn.FPS
  lap = square[1:][moving]
  turn = np.unwrap(np.arctan2(*np.diff(lap[::6], axis=0).T[::-1]))
  np.testing.assert_allclose(abs(turn[-1] - turn[0]), 2 * np.pi, atol=0.3)
  assert np.linalg.norm(lap[-1] - lap[0]) < 1.0
