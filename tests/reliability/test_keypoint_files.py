"""Hostile keypoint files (mutations of a real dog_mocap file, and keypoint .npz made from it) through
`retarget`, plus its output paths."""

from __future__ import annotations

import numpy as np
import pytest

from tests.reliability.conftest import expect_error, expect_success
from vqloco.motion import keypoints as kp_lib

CATEGORY = "keypoint files"
OUTPUTS = "output paths"


def _rows(path) -> np.ndarray:
  return np.loadtxt(path, delimiter=",", ndmin=2)


def _save_rows(path, rows) -> None:
  np.savetxt(path, rows, delimiter=",", fmt="%.6f")


TEXT_CASES = [
    ("millimetres", lambda r: r * 1000.0, r"the legs measure 404\.7 \(leg root to toe\).* mm or cm"),
    ("centimetres", lambda r: r * 100.0, r"the legs measure 40\.47 .* mm or cm"),
    ("inches", lambda r: r * 39.37, r"the legs measure 15\.9\d"),
    ("tiny_scale", lambda r: r * 0.01, r"the legs measure 0\.00\d+"),
    ("80_columns", lambda r: r[:, :80], r"expected 81 columns .* got 80"),
    ("84_columns", lambda r: np.c_[r, r[:, :3]], r"expected 81 columns .* got 84"),
    ("one_frame", lambda r: r[:1], r"clip has 1 frame\(s\); at least 2 are needed"),
    ("nan_value", lambda r: np.where(np.arange(r.size).reshape(r.shape) == 100, np.nan, r),
     r"non-finite keypoint values \(NaN/inf\) in 1 frame\(s\)"),
    ("inf_value", lambda r: np.where(np.arange(r.size).reshape(r.shape) == 500, np.inf, r),
     r"non-finite keypoint values"),
]


@pytest.mark.data
@pytest.mark.parametrize("name, mutate, message", TEXT_CASES, ids=[c[0] for c in TEXT_CASES])
def test_retarget_refuses_a_mutated_dog_mocap_file(keypoint_file, tmp_path, capsys, name, mutate, message):
  path = tmp_path / f"{name}_joint_pos.txt"
  _save_rows(path, mutate(_rows(keypoint_file)))
  out = tmp_path / "lib.npz"
  expect_error(["retarget", path, "--out", out, "--report", tmp_path / "r.json"], capsys, CATEGORY,
               rf"{path}.*{message}", absent=out)


RAW_CASES = [
    ("empty", b"", r"clip has 0 frame\(s\)"),
    ("blank_lines", b"\n\n  \n", r"clip has 0 frame\(s\)"),
    ("ragged_rows", None, r"rows have different column counts \[80, 81\]"),
    ("words", b"time,x,y,z\n1,2,3,4\n", r"cannot parse dog_mocap keypoints"),
    ("binary", bytes(range(256)) * 8, r"cannot parse dog_mocap keypoints"),
    ("semicolons", None, r"cannot parse dog_mocap keypoints|expected 81 columns"),
]


@pytest.mark.data
@pytest.mark.parametrize("name, content, message", RAW_CASES, ids=[c[0] for c in RAW_CASES])
def test_retarget_refuses_a_damaged_dog_mocap_file(keypoint_file, tmp_path, capsys, name, content, message):
  path = tmp_path / f"{name}_joint_pos.txt"
  lines = keypoint_file.read_text().splitlines()
  if name == "ragged_rows":
    lines[5] = ",".join(lines[5].split(",")[:80])
    content = "\n".join(lines).encode()
  elif name == "semicolons":
    content = "\n".join(ln.replace(",", ";") for ln in lines).encode()
  path.write_bytes(content)
  expect_error(["retarget", path, "--out", tmp_path / "lib.npz"], capsys, CATEGORY, rf"{path}.*{message}")


def _npz_arrays(keypoint_file) -> dict:
  clip = kp_lib.read_dog_mocap(keypoint_file)
  return {"positions": clip.positions.astype(np.float32), "keypoint_names": np.array(clip.keypoint_names),
          "fps": np.float64(clip.fps), "up_axis": np.array("z"), "name": np.array("dog")}


def _without(key):
  return lambda a: {k: v for k, v in a.items() if k != key}


def _with(**values):
  return lambda a: {**a, **{k: (v(a) if callable(v) else v) for k, v in values.items()}}


NPZ_CASES = [
    ("no_positions", _without("positions"), r"missing key 'positions'"),
    ("no_fps", _without("fps"), r"missing key 'fps'"),
    ("no_names", _without("keypoint_names"), r"missing key 'keypoint_names'"),
    ("fps_zero", _with(fps=np.float64(0.0)), r"fps must be a positive number, got 0"),
    ("fps_negative", _with(fps=np.float64(-60.0)), r"fps must be a positive number"),
    ("fps_nan", _with(fps=np.float64(np.nan)), r"fps must be a positive number, got nan"),
    ("fps_1e9", _with(fps=np.float64(1e9)), r"frame rate 1e\+09 fps is outside 1-10,000"),
    ("fps_2", _with(fps=np.float64(2.0)), r"frame rate 2 fps is outside the plausible 10-1,000"),
    ("fps_vector", _with(fps=np.array([60.0, 60.0])), r"'fps' one number"),
    ("fps_text", _with(fps=np.array("sixty")), r"'fps' one number"),
    ("positions_2d", _with(positions=lambda a: a["positions"].reshape(len(a["positions"]), -1)),
     r"positions must be \[T, K, 3\], got shape \(33, 81\)"),
    ("positions_text", _with(positions=np.array([["a", "b"]])), r"'positions' must be numbers"),
    ("positions_mm", _with(positions=lambda a: a["positions"] * 1000), r"the legs measure 404\.7"),
    ("names_short", _with(keypoint_names=lambda a: a["keypoint_names"][:-1]), r"26 keypoint names for 27"),
    ("names_duplicate", _with(keypoint_names=lambda a: np.r_[a["keypoint_names"][:-1], a["keypoint_names"][:1]]),
     r"keypoint names are not unique"),
    ("names_no_toes", _with(keypoint_names=lambda a: np.array([n.replace("toe", "paw") for n in a["keypoint_names"]])),
     r"required keypoint\(s\) \['FR_toe', 'FL_toe', 'HR_toe', 'HL_toe'\] missing"),
    ("up_axis_x", _with(up_axis=np.array("x")), r"up_axis must be 'y' or 'z', got 'x'"),
    ("gait_out_of_range", _with(gait=lambda a: np.full(len(a["positions"]), 9, np.int8)),
     r"gait must be \[T=33\] ints in \[0, 5\)"),
    ("gait_wrong_length", _with(gait=np.zeros(5, np.int8)), r"gait must be \[T=33\]"),
    ("gait_float", _with(gait=lambda a: np.zeros(len(a["positions"]))), r"'gait' must hold integer gait indices"),
    ("y_up_read_as_z_up", _with(positions=lambda a: a["positions"][..., [0, 2, 1]] * np.array([1, 1, -1])),
     r"the toes are not below the leg roots .* is the up axis Y"),
]


@pytest.mark.data
@pytest.mark.parametrize("name, mutate, message", NPZ_CASES, ids=[c[0] for c in NPZ_CASES])
def test_retarget_refuses_a_mutated_keypoint_npz(keypoint_file, tmp_path, capsys, name, mutate, message):
  path = tmp_path / f"{name}.npz"
  np.savez(path, **mutate(_npz_arrays(keypoint_file)))
  expect_error(["retarget", path, "--out", tmp_path / "lib.npz"], capsys, CATEGORY, rf"{path}.*{message}")


@pytest.mark.data
def test_force_retargets_millimetre_keypoints(keypoint_file, tmp_path, capsys):
  """--force accepts keypoints in mm (the user says the data really is like that) and writes the clip."""
  import json

  mm = tmp_path / "dog_trot_joint_pos.txt"
  _save_rows(mm, _rows(keypoint_file) * 1000.0)
  args = ["--out", tmp_path / "mm.npz", "--report", tmp_path / "mm.json", "--force"]
  expect_success(["retarget", mm] + args, capsys, CATEGORY, "accepted with --force")
  assert json.loads((tmp_path / "mm.json").read_text())["dog_trot"]["frames"] == 33
  expect_success(["retarget", keypoint_file, "--out", tmp_path / "m.npz"], capsys, CATEGORY, "real data accepted")


OUTPUT_CASES = [
    ("out_is_a_directory", lambda t, k: ["--out", t], r"--out .* is a directory; expected a file path"),
    ("out_wrong_suffix", lambda t, k: ["--out", t / "lib.json"], r"expected a file name ending in \.npz"),
    ("out_under_a_file", lambda t, k: ["--out", t / "file.txt" / "lib.npz"], r"is a file, so no folder can be made"),
    ("out_unwritable", lambda t, k: ["--out", "/sys/vqloco_lib.npz"], r"cannot write in /sys"),
    ("report_is_a_directory", lambda t, k: ["--out", t / "a.npz", "--report", t], r"--report .* is a directory"),
    ("report_wrong_suffix", lambda t, k: ["--out", t / "a.npz", "--report", t / "r.txt"], r"ending in \.json"),
    ("report_is_out", lambda t, k: ["--out", t / "a.npz", "--report", t / "a.npz"], r"ending in \.json"),
    ("out_is_the_input", lambda t, k: ["--out", k], r"is also an input of the command"),
]


@pytest.mark.data
@pytest.mark.parametrize("name, args, message", OUTPUT_CASES, ids=[c[0] for c in OUTPUT_CASES])
def test_retarget_refuses_a_bad_output_before_working(keypoint_file, tmp_path, capsys, name, args, message):
  src = tmp_path / "dog.npz"
  kp_lib.save_keypoint_npz(kp_lib.read_dog_mocap(keypoint_file), src)
  (tmp_path / "file.txt").write_text("a file")
  expect_error(["retarget", src] + args(tmp_path, src), capsys, OUTPUTS, message, unchanged=tmp_path)


def test_retarget_refuses_missing_inputs(tmp_path, capsys):
  expect_error(["retarget", tmp_path / "nope_joint_pos.txt", "--out", tmp_path / "l.npz"], capsys, CATEGORY,
               r"keypoint file not found")
  expect_error(["retarget", tmp_path, "--out", tmp_path / "l.npz"], capsys, CATEGORY,
               r"cannot tell the keypoint format from the name")
  (tmp_path / "take.csv").write_text("1,2,3")
  expect_error(["retarget", tmp_path / "take.csv", "--out", tmp_path / "l.npz"], capsys, CATEGORY,
               r"cannot tell the keypoint format")
