"""Gait labels on synthetic clips, peak finding against hand values and scipy, jump apexes on real data."""

from __future__ import annotations

import numpy as np
import pytest

from vqloco.motion import kinematics as kin
from vqloco.motion import labels
from vqloco.motion.clip import GAITS, MotionClip
from vqloco.motion.formats import load_max_json

FPS = 60.0


def make_clip(x, z=None, yaw=None, name="synthetic", fps=FPS):
  """Clip whose root follows x(t) along +x (m), height z(t) (default 0.32 m), heading yaw(t) rad."""
  num = len(x)
  z = np.full(num, 0.32) if z is None else z
  yaw = np.zeros(num) if yaw is None else yaw
  return MotionClip(
      name,
      "test",
      fps,
      np.stack([x, np.zeros(num), z], axis=1),
      np.asarray(kin.quat_from_yaw(yaw), np.float64),
      np.tile([0.0, 0.9, -1.7] * 4, (num, 1)),
      np.zeros(num, np.int8),
  )


def constant_speed(speed, seconds=2.0):
  return make_clip(speed * np.arange(int(seconds * FPS) + 1) / FPS)


def names(gait):
  return set(labels.gait_names(gait))


@pytest.mark.parametrize("speed, gait", [(0.0, "stand"), (0.1, "stand"), (1.0, "walk"), (2.5, "run")])
def test_constant_speed_labels(speed, gait):
  assert names(labels.compute_gait_labels(constant_speed(speed))) == {gait}


def test_sitting_and_turning_on_the_spot():
  num = 121
  sit = make_clip(np.zeros(num), z=np.full(num, 0.15))
  assert names(labels.compute_gait_labels(sit)) == {"sit"}
  # Standing still but turning at 1 rad/s (> stand_yaw_rate 0.5): stepping on the spot is walking.
  turn = make_clip(np.zeros(num), yaw=np.arange(num) / FPS * 1.0)
  assert names(labels.compute_gait_labels(turn)) == {"walk"}


def test_speed_ramp_orders_gaits():
  # Speed v(t) = t / 2 m/s for 4 s (x = t² / 4): stand until 0.5 s, walk until 3.2 s, then run.
  t = np.arange(241) / FPS
  gait = labels.compute_gait_labels(make_clip(0.25 * t**2))
  segments = labels._segments(gait)
  assert [GAITS[g] for _, _, g in segments] == ["stand", "walk", "run"]
  # A centred moving average of a linear ramp is unbiased, so the switches land on the thresholds.
  assert segments[1][0] / FPS == pytest.approx(0.5, abs=1.5 / FPS)
  assert segments[2][0] / FPS == pytest.approx(3.2, abs=1.5 / FPS)


def test_flicker_is_merged():
  # Speed alternating 1.5 / 1.7 m/s every 0.1 s around run_speed 1.6; smoothed over 0.25 s it stays near
  # 1.6 and would flicker, but no run shorter than 0.3 s survives.
  v = np.where((np.arange(240) // 6) % 2 == 0, 1.5, 1.7)
  gait = labels.compute_gait_labels(make_clip(np.concatenate([[0], np.cumsum(v) / FPS])))
  lengths = [b - a for a, b, _ in labels._segments(gait)]
  assert min(lengths) >= 0.3 * FPS


def test_merge_short_segments_hand_example():
  # Runs: 0x4, 1x1, 0x3, 2x5. min 3: the lone 1 joins its longer neighbour (left, 4 > 3).
  out = labels.merge_short_segments(np.array([0, 0, 0, 0, 1, 0, 0, 0, 2, 2, 2, 2, 2]), 3)
  np.testing.assert_array_equal(out, [0] * 8 + [2] * 5)
  # min 6: then the 0-run (8) beats the 2-run (5): 2s are merged into 0s.
  np.testing.assert_array_equal(labels.merge_short_segments(out, 6), [0] * 13)


def test_jump_window_on_ballistic_hop():
  # 1 m/s run-up at 0.32 m, then a ballistic hop: z = 0.32 + 2.4 t - 4.905 t² (apex 0.614 m at 0.245 s,
  # above 0.4 m for t in ((2.4 -+ sqrt(2.4² - 4 · 4.905 · 0.08)) / 9.81) = (0.0360, 0.4533) s), then 1 m/s.
  t_hop = np.arange(int(0.489 * FPS) + 1) / FPS
  z_hop = 0.32 + 2.4 * t_hop - 4.905 * t_hop**2
  z = np.concatenate([np.full(90, 0.32), z_hop, np.full(90, 0.32)])
  clip = make_clip(np.arange(len(z)) / FPS * 1.0, z=z)
  apexes = labels.detect_jump_apexes(clip)
  np.testing.assert_array_equal(apexes, [90 + 15])  # 0.245 s · 60 = 14.7 -> frame 15 of the hop
  gait = labels.compute_gait_labels(clip)
  jump = np.flatnonzero(gait == GAITS.index("jump"))
  # Above 0.4 m: hop frames 3..27 (t = 0.050..0.450 s); padded by 0.1 s = 6 frames each side.
  assert (jump[0], jump[-1]) == (90 + 3 - 6, 90 + 27 + 6)
  assert names(gait) == {"walk", "jump"}


def test_find_height_peaks_hand_example():
  h = np.array([0, 1, 0, 2, 2, 0, 0.6, 0])
  # Peaks: 1 (h 1), plateau 3-4 -> its middle (3 + 4) // 2 = 3, and 6 (h 0.6).
  np.testing.assert_array_equal(labels.find_height_peaks(h, 0.5, 1), [1, 3, 6])
  # distance 3: the highest (3) removes 1 (|3 - 1| = 2 < 3) but keeps 6 (|6 - 3| = 3).
  np.testing.assert_array_equal(labels.find_height_peaks(h, 0.5, 3), [3, 6])
  np.testing.assert_array_equal(labels.find_height_peaks(h, 1.5, 1), [3])
  # Edges are never peaks.
  assert len(labels.find_height_peaks(np.array([3.0, 1, 2]), 0.0, 1)) == 0


def test_find_height_peaks_matches_scipy():
  signal = pytest.importorskip("scipy.signal")
  rng = np.random.default_rng(3)
  for trial in range(20):
    h = rng.uniform(0, 1, size=300)
    for i in rng.integers(0, 297, size=30):  # flat tops of 2-3 samples (distinct heights: no ties)
      h[i + 1 : i + 1 + rng.integers(1, 3)] = h[i]
    for distance in (1, 5, 40):
      expected, _ = signal.find_peaks(h, height=0.6, distance=distance)
      np.testing.assert_array_equal(labels.find_height_peaks(h, 0.6, distance), expected, err_msg=f"{trial}")


def test_gait_minutes_and_stats():
  clip = constant_speed(1.0)  # 121 frames of walk at 60 fps
  minutes = labels.gait_minutes([labels.label_clip(clip), labels.label_clip(constant_speed(0.0))])
  assert list(minutes) == list(GAITS)
  assert minutes["walk"] == pytest.approx(121 / 60 / 60)
  assert minutes["stand"] == pytest.approx(121 / 60 / 60)
  stats = labels.clip_stats(labels.label_clip(clip))
  assert stats["duration_s"] == pytest.approx(2.0)
  assert stats["speed_median"] == pytest.approx(1.0)
  assert stats["height_max"] == pytest.approx(0.32)
  assert stats["num_jumps"] == 0 and stats["gait_seconds"]["walk"] == pytest.approx(121 / 60)


def test_config_validation():
  with pytest.raises(ValueError, match="GaitLabelConfig.run_speed must be finite and >= 0"):
    labels.GaitLabelConfig(run_speed=-1.0)


# README section 3 table: jumps = base-height peaks above 0.5 m spaced >= 1 s.
JUMP_COUNTS = {
    "dog_jump_002_ret": 3,
    "dog_jump_003_ret": 3,
    "dog_jump_007_ret": 3,
    "dog_jump_high_002_ret": 4,
    "dog_fast_run_02_004_ret": 0,
    "dog_quad_walkrun_001_ret": 0,
    "dog_quad_walkrun_005_ret": 0,
    "dog_quad_walkrun_006_ret": 0,
    "dog_quad_walkrun_007_ret": 0,
    "dog_idle_002_ret": 0,
}


@pytest.mark.data
@pytest.mark.parametrize("name, count", sorted(JUMP_COUNTS.items()))
def test_jump_apexes_on_real_data(shared_data, name, count):
  clip = load_max_json(shared_data / "lifelike_max_motions" / f"{name}.txt")
  apexes = labels.detect_jump_apexes(clip)
  assert len(apexes) == count
  assert np.all(clip.root_pos[apexes, 2] > 0.5)
  assert np.all(np.diff(apexes) >= clip.fps)
  jump_frames = np.flatnonzero(clip.gait == GAITS.index("jump"))
  assert (len(jump_frames) > 0) == (count > 0)
  if count:
    assert set(apexes) <= set(jump_frames)
    # ~0.5-0.8 s labelled jump per apex (measured: 0.70 s on dog_jump_002_ret).
    assert 0.4 * count < len(jump_frames) / clip.fps < 1.0 * count
