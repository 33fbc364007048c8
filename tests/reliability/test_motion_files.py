"""Hostile Max clip files (mutations of a real lifelike clip) through `motions info` and `train-imitation`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.reliability.conftest import expect_error, expect_success

CATEGORY = "Max clip files"


def _scale_columns(data, columns, factor):
  data["Frames"] = [[x * factor if i in columns else x for i, x in enumerate(row)] for row in data["Frames"]]


def _set_columns(data, values):
  data["Frames"] = [[values.get(i, x) for i, x in enumerate(row)] for row in data["Frames"]]


def _set(key, value):
  return lambda d: d.__setitem__(key, value)


def _drop(key):
  def mutate(d):
    del d[key]
  return mutate


def _frame(i, value):
  def mutate(d):
    d["Frames"][i] = value
  return mutate


def _cell(i, k, value):
  def mutate(d):
    d["Frames"][i][k] = value
  return mutate


# (id, mutation of the parsed JSON, expected message, accepted with --force)
JSON_CASES = [
    ("frame_duration_1e-9", _set("FrameDuration", 1e-9), r"frame rate 1e\+09 fps is outside 1-10,000", False),
    ("frame_duration_1e-300", _set("FrameDuration", 1e-300), r"frame rate 1e\+300 fps is outside 1-10,000", False),
    ("frame_duration_1e9", _set("FrameDuration", 1e9), r"frame rate 1e-09 fps is outside 1-10,000", False),
    ("frame_duration_ms", _set("FrameDuration", 8.333), r"0\.12 fps is outside 1-10,000", False),
    ("frame_duration_0.5", _set("FrameDuration", 0.5), r"2 fps is outside the plausible 10-1,000 fps", True),
    ("frame_duration_5000fps", _set("FrameDuration", 1 / 5000), r"5000 fps is outside the plausible", True),
    ("frame_duration_zero", _set("FrameDuration", 0), r"FrameDuration must be a number > 0, got 0", False),
    ("frame_duration_negative", _set("FrameDuration", -1 / 120), r"FrameDuration must be a number > 0", False),
    ("frame_duration_string", _set("FrameDuration", "fast"), r"FrameDuration must be a number > 0, got 'fast'",
     False),
    ("frame_duration_bool", _set("FrameDuration", True), r"FrameDuration must be a number > 0, got True", False),
    ("frame_duration_null", _set("FrameDuration", None), r"FrameDuration must be a number > 0, got None", False),
    ("frame_duration_nan", _set("FrameDuration", math.nan), r"FrameDuration must be a number > 0, got nan", False),
    ("frame_duration_inf", _set("FrameDuration", math.inf), r"FrameDuration must be a number > 0, got inf", False),
    ("frame_duration_missing", _drop("FrameDuration"), r"missing key 'FrameDuration'", False),
    ("leg_order_missing", _drop("LegOrder"), r"missing key 'LegOrder'", False),
    ("leg_order_swapped", _set("LegOrder", ["FL", "FR", "HR", "HL"]), r"mis-ordered legs", False),
    ("leg_order_unknown", _set("LegOrder", ["FR", "FL", "RR", "HL"]), r"unknown legs \['RR'\]", False),
    ("leg_order_string", _set("LegOrder", "FR,FL,HR,HL"), r"LegOrder 'FR,FL,HR,HL'", False),
    ("frames_missing", _drop("Frames"), r"missing key 'Frames'", False),
    ("frames_empty", _set("Frames", []), r"Frames must be a list of at least 2 rows", False),
    ("frames_one_row", lambda d: d.__setitem__("Frames", d["Frames"][:1]), r"at least 2 rows", False),
    ("frames_not_a_list", _set("Frames", {"0": [0] * 19}), r"Frames must be a list", False),
    ("row_18_columns", _frame(5, [0.0] * 18), r"frame 5 has 18 columns, expected 19", False),
    ("row_20_columns", _frame(7, [0.0] * 20), r"frame 7 has 20 columns, expected 19", False),
    ("row_not_a_list", _frame(3, 1.5), r"frame 3 has float columns", False),
    ("cell_string", _cell(10, 4, "x"), r"Frames must hold numbers only", False),
    ("cell_null", _cell(10, 8, None), r"non-finite value nan at frame 10, column 8 \(FR_thigh\)", False),
    ("cell_nested", _cell(2, 9, [1, 2]), r"Frames must hold numbers only", False),
    ("cell_nan", _cell(40, 12, math.nan), r"non-finite value nan at frame 40, column 12 \(FL_knee\)", False),
    ("cell_inf", _cell(41, 0, math.inf), r"non-finite value inf at frame 41, column 0 \(pos_x\)", False),
    ("cell_huge", _cell(42, 0, 1e300), r"root coordinate 1e\+300 m at frame 42 is beyond 100000 m", False),
    ("cell_far", _cell(42, 0, 5e3), r"the root moves at 6e\+05 m/s at frame 4[12]", True),
    ("positions_mm", lambda d: _scale_columns(d, {0, 1, 2}, 1000.0), r"the root moves at .* m/s .* mm or cm", True),
    ("positions_cm", lambda d: _scale_columns(d, {0, 1, 2}, 100.0), r"the root moves at .* m/s .* mm or cm", True),
    ("height_mm_standing", lambda d: _set_columns(d, {0: 0.0, 1: 0.0, 2: 320.0}),
     r"median root height 320 m is outside 0.05-1.5 m", True),
    ("angles_degrees", lambda d: _scale_columns(d, set(range(7, 19)), 180 / math.pi), r"are the angles in degrees",
     True),
    ("quaternion_zero", lambda d: _scale_columns(d, {3, 4, 5, 6}, 0.0), r"root_quat must be unit quaternions", False),
    ("quaternion_doubled", lambda d: _scale_columns(d, {3, 4, 5, 6}, 2.0), r"\|q\| = 2\.000000", False),
    ("top_level_list", lambda d: [d], r"expected a JSON object with FrameDuration", False),
    ("top_level_string", lambda d: "FrameDuration", r"expected a JSON object with FrameDuration", False),
]


@pytest.fixture(scope="module")
def clip_json(max_clip) -> dict:
  return json.loads(max_clip.read_text())


def _write(tmp_path, name, data) -> str:
  path = tmp_path / f"{name}.txt"
  path.write_text(json.dumps(data))
  return str(path)


@pytest.mark.data
@pytest.mark.parametrize("name, mutate, message, forcible", JSON_CASES, ids=[c[0] for c in JSON_CASES])
def test_motions_info_refuses_a_mutated_clip(clip_json, tmp_path, capsys, name, mutate, message, forcible):
  data = json.loads(json.dumps(clip_json))
  result = mutate(data)  # in place, or a replacement document
  path = _write(tmp_path, name, data if result is None or isinstance(result, tuple) else result)
  expect_error(["motions", "info", path], capsys, CATEGORY, rf"{path}.*{message}")


FORCED = [c for c in JSON_CASES if c[3]]


@pytest.mark.data
@pytest.mark.parametrize("name, mutate, message, forcible", FORCED, ids=[c[0] for c in FORCED])
def test_force_accepts_an_implausible_clip(clip_json, tmp_path, capsys, name, mutate, message, forcible):
  data = json.loads(json.dumps(clip_json))
  mutate(data)
  path = _write(tmp_path, name, data)
  got = expect_success(["motions", "info", path, "--force"], capsys, CATEGORY, "accepted with --force")
  assert f"{name[:28]}" in got.out and "1 clips" in got.out


RAW_CASES = [
    ("empty_file", b"", r"invalid JSON \(Expecting value at line 1 column 1\)"),
    ("truncated_json", None, r"invalid JSON \("),
    ("binary_garbage", bytes(range(256)) * 4, r"cannot read motion file|invalid JSON"),
    ("latin1_text", "{\"FrameDuration\": \"\xe9\"}".encode("latin-1"), r"cannot read motion file"),
    ("json_number", b"42", r"expected a JSON object"),
]


@pytest.mark.data
@pytest.mark.parametrize("name, content, message", RAW_CASES, ids=[c[0] for c in RAW_CASES])
def test_motions_info_refuses_a_damaged_file(max_clip, tmp_path, capsys, name, content, message):
  path = tmp_path / f"{name}.txt"
  path.write_bytes(max_clip.read_bytes()[: max_clip.stat().st_size // 2] if content is None else content)
  expect_error(["motions", "info", str(path)], capsys, CATEGORY, rf"{path}.*{message}")


def test_motions_info_refuses_missing_and_empty_inputs(tmp_path, capsys):
  expect_error(["motions", "info", str(tmp_path / "nope.txt")], capsys, CATEGORY, r"no such motion file")
  (tmp_path / "notes").mkdir()
  (tmp_path / "notes" / "README.md").write_text("no clips here")
  expect_error(["motions", "info", str(tmp_path / "notes")], capsys, CATEGORY, r"holds no .npz or JSON")
  (tmp_path / "clip.bvh").write_text("HIERARCHY")
  expect_error(["motions", "info", str(tmp_path / "clip.bvh")], capsys, CATEGORY, r"unsupported motion file type")


# A subset through train-imitation --clips: refused before the run directory is created.
TRAIN_CASES = ["frame_duration_1e-9", "frame_duration_1e-300", "frame_duration_0.5", "positions_mm", "angles_degrees",
               "cell_nan", "leg_order_swapped", "quaternion_zero", "frames_one_row", "row_18_columns"]


@pytest.mark.data
@pytest.mark.parametrize("name", TRAIN_CASES)
def test_train_imitation_refuses_a_mutated_clip_before_writing(clip_json, tmp_path, capsys, name):
  mutate, message = next((c[1], c[2]) for c in JSON_CASES if c[0] == name)
  data = json.loads(json.dumps(clip_json))
  mutate(data)
  path = _write(tmp_path, name, data)
  run = tmp_path / "run"
  expect_error(["train-imitation", "--out", run, "--clips", path, "--iterations", "1"], capsys,
               CATEGORY, message, absent=run)


@pytest.mark.data
def test_the_real_clips_pass_every_check(data_root, capsys):
  """The plausibility ranges accept all 13 real Max clips (no false alarms)."""
  got = expect_success(["motions", "info", data_root / "lifelike_max_motions"], capsys, CATEGORY,
                       "real data accepted")
  assert "13 clips" in got.out
  rows = [ln.split() for ln in got.out.splitlines() if ln.startswith("dog_")]
  assert len(rows) == 13 and all(float(r[2]) == 120 for r in rows)
  assert np.isfinite([float(r[1]) for r in rows]).all()
