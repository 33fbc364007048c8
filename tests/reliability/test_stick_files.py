"""Hostile stick marker files (mutations of the built-in square path sampled at 120 Hz) through `stick`:
each is refused before the policy is loaded or a step is rolled out."""

from __future__ import annotations

import io

import numpy as np
import pytest

from tests.reliability.conftest import expect_error
from vqloco.commands import stick

CATEGORY = "stick marker files"


@pytest.fixture(scope="module")
def markers() -> np.ndarray:
  return stick.scripted_markers("square", rate_hz=120.0, noise_std=0.001)


def _csv(rows: np.ndarray, header: str = "t,x,y,z") -> str:
  buffer = io.StringIO()
  np.savetxt(buffer, rows, delimiter=",", header=header, comments="", fmt="%.6f")
  return buffer.getvalue()


def _scale(columns, factor):
  def mutate(m):
    m = m.copy()
    m[:, columns] *= factor
    return m
  return mutate


def _still(seconds: float, rows: int) -> np.ndarray:
  """A stick held still at walking height for ``seconds``."""
  t = np.linspace(0.0, seconds, rows)
  return np.c_[t, np.zeros((rows, 2)), np.full(rows, 0.3)]


CSV_CASES = [
    ("time_in_ms", _scale([0], 1000.0), r"samples are 8\.33\d s apart .* milliseconds"),
    ("time_in_minutes", _scale([0], 1 / 60.0), r"samples are 0\.000139 s apart \(7194 Hz\)"),
    ("positions_in_mm", _scale([1, 2], 1000.0), r"the stick moves at 8\d\d(\.\d+)? m/s .* mm or cm"),
    ("positions_in_cm", _scale([1, 2], 100.0), r"the stick moves at 8\d(\.\d+)? m/s"),
    ("height_in_mm", _scale([3], 1000.0), r"stick heights span 29\d.* outside -0.5-3 m"),
    ("one_hertz", lambda m: m[::120], r"samples are 1 s apart \(1 Hz\)"),
    ("two_hours", lambda m: _still(7200.0, 75601), r"the recording lasts 7200 s, longer than the 3600 s"),
    ("twenty_minutes", lambda m: _still(1200.0, 24001), r"the recording lasts 1200 s \(more than 600 s\)"),
    ("time_backwards", lambda m: m[::-1], r"column t must be strictly increasing"),
    ("time_repeated", lambda m: np.r_[m[:10], m[9:]], r"column t must be strictly increasing"),
    ("nan_position", lambda m: np.where(np.arange(m.size).reshape(m.shape) == 41, np.nan, m), r"non-finite values"),
    ("single_row", lambda m: m[:1], r"must be \[N >= 2, 4\] \(t, x, y, z\), got \(1, 4\)"),
]


@pytest.mark.parametrize("name, mutate, message", CSV_CASES, ids=[c[0] for c in CSV_CASES])
def test_stick_refuses_an_implausible_marker_csv(stage2_run, markers, tmp_path, capsys, name, mutate, message):
  path = tmp_path / f"{name}.csv"
  path.write_text(_csv(mutate(markers)))
  out = tmp_path / "out"
  expect_error(["stick", stage2_run, "--path", path, "--out", out], capsys, CATEGORY, rf"{path}.*{message}",
               absent=out, unchanged=stage2_run)


def test_force_does_not_lift_the_hard_duration_limit(stage2_run, markers, tmp_path, capsys):
  path = tmp_path / "ms.csv"
  path.write_text(_csv(_scale([0], 1000.0)(markers)))
  expect_error(["stick", stage2_run, "--path", path, "--out", tmp_path / "o", "--force"], capsys, CATEGORY,
               r"lasts 1\.2e\+04 s, longer than the 3600 s a stick rollout may take")


TEXT_CASES = [
    ("empty", "", r"empty stick trajectory file"),
    ("comments_only", "# nothing\n# here\n", r"empty stick trajectory file"),
    ("header_only", "t,x,y,z\n", r"must be \[N >= 2, 4\]"),
    ("header_without_z", "t,x,y\n0,0,0\n1,1,1\n", r"the header \['t', 'x', 'y'\] lacks column\(s\) \['z'\]"),
    ("three_columns", "0,0,0\n0.1,0,0\n", r"every row needs the numbers t, x, y, z"),
    ("words_in_rows", "t,x,y,z\n0,0,0,0.3\n0.1,left,0,0.3\n", r"every row needs the numbers t, x, y, z"),
    ("semicolons", "0;0;0;0.3\n0.1;0;0;0.3\n", r"the header .* lacks column"),
]


@pytest.mark.parametrize("name, text, message", TEXT_CASES, ids=[c[0] for c in TEXT_CASES])
def test_stick_refuses_a_malformed_marker_csv(stage2_run, tmp_path, capsys, name, text, message):
  path = tmp_path / f"{name}.csv"
  path.write_text(text)
  expect_error(["stick", stage2_run, "--path", path, "--out", tmp_path / "o"], capsys, CATEGORY,
               rf"{path}.*{message}")


def test_stick_refuses_binary_and_odd_files(stage2_run, markers, tmp_path, capsys):
  binary = tmp_path / "bin.csv"
  binary.write_bytes(bytes(range(256)))
  expect_error(["stick", stage2_run, "--path", binary, "--out", tmp_path / "o"], capsys, CATEGORY,
               r"not a text CSV file")
  npy = tmp_path / "wrong.npy"
  np.save(npy, markers[:, :3])
  expect_error(["stick", stage2_run, "--path", npy, "--out", tmp_path / "o"], capsys, CATEGORY,
               r"must be \[N >= 2, 4\] .* got \(1441, 3\)")
  text_npy = tmp_path / "text.npy"
  text_npy.write_text("0,0,0,0\n")
  expect_error(["stick", stage2_run, "--path", text_npy, "--out", tmp_path / "o"], capsys, CATEGORY,
               r"not a .npy array file \(it looks like a text file\)")
  keys = tmp_path / "keys.npz"
  np.savez(keys, time=markers[:, 0], pos=markers[:, 1:])
  expect_error(["stick", stage2_run, "--path", keys, "--out", tmp_path / "o"], capsys, CATEGORY,
               r"expected an array 'markers' \[N, 4\] or arrays t, x, y, z; has \['pos', 'time'\]")
  ragged = tmp_path / "ragged.npz"
  np.savez(ragged, t=markers[:, 0], x=markers[:, 1], y=markers[:-1, 2], z=markers[:, 3])
  expect_error(["stick", stage2_run, "--path", ragged, "--out", tmp_path / "o"], capsys, CATEGORY,
               r"arrays t, x, y, z have different lengths")
  truncated = tmp_path / "cut.npz"
  np.savez(truncated, markers=markers)
  truncated.write_bytes(truncated.read_bytes()[:500])
  expect_error(["stick", stage2_run, "--path", truncated, "--out", tmp_path / "o"], capsys, CATEGORY,
               r"truncated or damaged")
  (tmp_path / "markers.txt").write_text("0,0,0,0")
  expect_error(["stick", stage2_run, "--path", tmp_path / "markers.txt", "--out", tmp_path / "o"], capsys, CATEGORY,
               r"unknown stick trajectory format '.txt'")
  expect_error(["stick", stage2_run, "--path", tmp_path, "--out", tmp_path / "o"], capsys, CATEGORY,
               r"is a directory, expected a .csv, .npy or .npz file")
  expect_error(["stick", stage2_run, "--path", tmp_path / "gone.csv", "--out", tmp_path / "o"], capsys, CATEGORY,
               r"gone.csv' is neither a scripted path .* nor an existing marker file")
  expect_error(["stick", stage2_run, "--path", "zigzag", "--out", tmp_path / "o"], capsys, CATEGORY,
               r"stick path 'zigzag' is neither a scripted path \['square', 'stop_and_sit', 'run', 'jump'\]")
