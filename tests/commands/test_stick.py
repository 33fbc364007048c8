"""The stick interface: hysteresis on the height class, velocity to direction and speed, the scripted paths
(times of every class switch hand-computed from their waypoints), and marker file reading."""

from __future__ import annotations

import math

import vqloco  # noqa: F401
import numpy as np
import pytest

from vqloco import commands

DT = 1.0 / 30.0


def _switches(classes: np.ndarray) -> int:
  return int(np.count_nonzero(np.diff(classes)))


def test_hysteresis_stops_flicker_around_a_boundary():
  rng = np.random.default_rng(0)
  z = 0.2 + rng.uniform(-0.045, 0.045, 600)  # a hand trembling ±4.5 cm around the sit/walk boundary
  held = commands.classify_heights(z, (0.2, 0.4), hysteresis=0.05)
  assert _switches(held) == 0  # inside the ±5 cm band nothing changes
  naive = commands.classify_heights(z, (0.2, 0.4), hysteresis=0.0)
  assert _switches(naive) > 200  # without hysteresis the gait would flicker
  # A real move through the boundary, with the same tremble, switches exactly once.
  descent = np.linspace(0.3, 0.1, 600) + rng.uniform(-0.045, 0.045, 600)
  classes = commands.classify_heights(descent, (0.2, 0.4), hysteresis=0.05)
  assert classes[0] == 1 and classes[-1] == 0 and _switches(classes) == 1


def test_hysteresis_thresholds_and_multi_level_jumps():
  boundaries = (0.2, 0.4)
  # Up from walk (1) only past 0.4 + 0.05; down only below 0.4 − 0.05; a leap from 0.1 to 0.6 goes 0 -> 2.
  z = np.array([0.3, 0.44, 0.46, 0.36, 0.34, 0.1, 0.6, 0.16, 0.14])
  np.testing.assert_array_equal(commands.classify_heights(z, boundaries, 0.05), [1, 1, 2, 2, 1, 0, 2, 1, 0])
  # From a given class: jump (2) holds at 0.37 m (above 0.4 − 0.05) and drops to walk (1) at 0.3 m.
  assert commands.classify_heights(np.array([0.37]), boundaries, 0.05, initial=2)[0] == 2
  assert commands.classify_heights(np.array([0.3]), boundaries, 0.05, initial=2)[0] == 1


def _at(command, t: float) -> int:
  return int(round(t / DT))


def test_square_path():
  cmd = commands.load_stick_commands("square")
  assert len(cmd) == 361 and cmd.as_array().shape == (361, 3) and cmd.as_array().dtype == np.float32
  # Mid-side (2.5 s per 2 m side): 0.8 m/s heading 0, 90, 180, 270 deg; the height stays walk/run (0.3 m).
  for t, heading in ((2.25, 0.0), (4.75, 0.5 * math.pi), (7.25, math.pi), (9.75, 1.5 * math.pi)):
    i = _at(cmd, t)
    assert cmd.speed[i] == pytest.approx(0.8, abs=1e-6)
    assert cmd.direction[i] == pytest.approx(heading, abs=1e-6)
  assert np.all(cmd.height == 0.3) and set(cmd.height_class_names) == {"walk_run"}
  # Still at the start (direction: the initial 0) and at the end (the last direction, 270 deg, held).
  assert cmd.speed[_at(cmd, 0.5)] == 0.0 and cmd.direction[_at(cmd, 0.5)] == 0.0
  assert cmd.speed[-1] == 0.0 and cmd.direction[-1] == pytest.approx(1.5 * math.pi, abs=1e-6)
  assert np.all((cmd.direction >= 0) & (cmd.direction < 2 * math.pi))


def test_stop_and_sit_path():
  cmd = commands.load_stick_commands("stop_and_sit")
  i = _at(cmd, 2.5)
  assert cmd.speed[i] == pytest.approx(1.0, abs=1e-6) and cmd.height[i] == 0.3
  # z = 0.3 − 0.4 (t − 5) from 5 to 5.5 s drops below 0.2 − 0.05 after t = 5.375 s: the first sit step is
  # 162 (5.4 s; step 161 at 5.367 s has z = 0.153). z = 0.1 + 0.4 (t − 8.5) passes 0.25 after 8.875 s: walk
  # again from step 267 (8.9 s; z(8.867) = 0.247).
  sit = np.flatnonzero(cmd.height_class == 0)
  assert sit[0] == 162 and sit[-1] == 266 and len(sit) == 266 - 162 + 1
  assert _switches(cmd.height_class) == 2
  np.testing.assert_array_equal(cmd.height[sit], 0.1)
  assert np.all(cmd.speed[_at(cmd, 4.5) : _at(cmd, 9.5)] == 0.0)  # standing and sitting still
  assert np.all(cmd.direction == 0.0)


def test_run_path_and_speed_clip():
  cmd = commands.load_stick_commands("run")
  assert cmd.speed[_at(cmd, 4.5)] == pytest.approx(2.5, abs=1e-6) and cmd.speed.max() == pytest.approx(2.5)
  assert cmd.speed[_at(cmd, 1.5)] == pytest.approx(1.0, abs=1e-6)
  clipped = commands.load_stick_commands("run", commands.StickConfig(max_speed=2.0))
  assert clipped.speed.max() == pytest.approx(2.0) and clipped.speed[_at(cmd, 1.5)] == pytest.approx(1.0)
  assert np.all(cmd.height_class == 1)


def test_jump_path():
  cmd = commands.load_stick_commands("jump")
  # z rises 0.3 -> 0.5 over 3.0-3.2 s (z = 0.3 + (t − 3)), above 0.45 after 3.15 s: first jump step 95
  # (3.167 s); it falls 0.5 -> 0.3 over 4.0-4.2 s, below 0.35 after 4.15 s: last jump step 124 (4.133 s).
  jump = np.flatnonzero(cmd.height_class == 2)
  np.testing.assert_array_equal(jump, np.arange(95, 125))
  np.testing.assert_array_equal(cmd.height[jump], 0.5)
  assert cmd.speed[_at(cmd, 3.6)] == pytest.approx(1.0, abs=1e-6)  # still trotting at 1 m/s


def test_noisy_markers_keep_the_commands():
  # 5 mm of position noise at 120 Hz: the height class never flickers, the speed stays near 0.8 m/s.
  noisy = commands.stick_commands(commands.scripted_markers("square", noise_std=0.005, seed=1))
  clean = commands.load_stick_commands("square")
  np.testing.assert_array_equal(noisy.height_class, clean.height_class)
  mid_sides = (2.25, 4.75, 7.25, 9.75)
  sides = np.concatenate([np.arange(_at(clean, t - 0.8), _at(clean, t + 0.8)) for t in mid_sides])
  assert np.max(np.abs(noisy.speed[sides] - 0.8)) < 0.15


def test_marker_files(tmp_path):
  markers = commands.scripted_markers("jump", rate_hz=60.0)
  reference = commands.stick_commands(markers)
  header = tmp_path / "stick.csv"
  header.write_text("t,x,y,z\n" + "\n".join(",".join(f"{v:.9f}" for v in row) for row in markers))
  shuffled = tmp_path / "shuffled.csv"
  shuffled.write_text("# stick\nz, t, y, x\n" + "\n".join(f"{r[3]:.9f},{r[0]:.9f},{r[2]:.9f},{r[1]:.9f}"
                                                         for r in markers))
  bare = tmp_path / "bare.csv"
  bare.write_text("\n".join(",".join(f"{v:.9f}" for v in row) for row in markers))
  np.save(tmp_path / "stick.npy", markers)
  np.savez(tmp_path / "markers.npz", markers=markers)
  np.savez(tmp_path / "columns.npz", t=markers[:, 0], x=markers[:, 1], y=markers[:, 2], z=markers[:, 3])
  for name in ("stick.csv", "shuffled.csv", "bare.csv", "stick.npy", "markers.npz", "columns.npz"):
    cmd = commands.load_stick_commands(tmp_path / name)
    np.testing.assert_allclose(cmd.as_array(), reference.as_array(), atol=1e-5, err_msg=name)


def test_bad_marker_files_raise(tmp_path):
  with pytest.raises(FileNotFoundError, match="missing.csv"):
    commands.load_marker_trajectory(tmp_path / "missing.csv")
  (tmp_path / "stick.txt").write_text("0,0,0,0\n1,1,0,0\n")
  with pytest.raises(ValueError, match="stick.txt.*format"):
    commands.load_marker_trajectory(tmp_path / "stick.txt")
  (tmp_path / "back.csv").write_text("t,x,y,z\n0,0,0,0\n1,1,0,0\n0.5,2,0,0\n")
  with pytest.raises(ValueError, match="back.csv.*increasing"):
    commands.load_marker_trajectory(tmp_path / "back.csv")
  (tmp_path / "cols.csv").write_text("t,x,y\n0,0,0\n1,1,0\n")
  with pytest.raises(ValueError, match="cols.csv.*lacks column"):
    commands.load_marker_trajectory(tmp_path / "cols.csv")
  np.save(tmp_path / "flat.npy", np.zeros((5, 3)))
  with pytest.raises(ValueError, match="flat.npy.*\\[N >= 2, 4\\]"):
    commands.load_marker_trajectory(tmp_path / "flat.npy")
  np.savez(tmp_path / "other.npz", positions=np.zeros((5, 4)))
  with pytest.raises(ValueError, match="other.npz.*markers"):
    commands.load_marker_trajectory(tmp_path / "other.npz")
  with pytest.raises(ValueError, match="scripted stick path"):
    commands.scripted_markers("dance")
  with pytest.raises(ValueError, match="height_boundaries"):
    commands.StickConfig(height_boundaries=(0.2, 0.25))
