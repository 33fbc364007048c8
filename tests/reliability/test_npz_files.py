"""Damaged and malformed ``.npz`` clip libraries (made from a real Max clip) through `motions info`,
`motions plot` and `train-imitation --clips`; every reader of .npz files shares vqloco.validate.npz."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from tests.reliability.conftest import expect_error
from vqloco.motion import clip as clip_lib
from vqloco.motion import formats

CATEGORY = "npz clip libraries"


@pytest.fixture(scope="module")
def library_file(max_clip, tmp_path_factory):
  """A one-clip library .npz of the real Max clip (in a temporary folder)."""
  path = tmp_path_factory.mktemp("npz") / "walkrun.npz"
  clip_lib.save_clips(path, [formats.load_max_json(max_clip)])
  return path


def _arrays(path) -> dict:
  with np.load(path) as data:
    return {k: data[k] for k in data.files}


def _meta(arrays) -> dict:
  return json.loads(str(arrays["metadata"]))


def _with_meta(change):
  def mutate(a):
    meta = _meta(a)
    change(meta)
    return {**a, "metadata": np.array(json.dumps(meta))}
  return mutate


def _entry(**values):
  return _with_meta(lambda m: m["clips"][0].update(values))


def _array(key, value):
  return lambda a: {**a, key: value(a[key]) if callable(value) else value}


ARRAY_CASES = [
    ("no_root_pos", lambda a: {k: v for k, v in a.items() if k != "root_pos"}, r"missing arrays \['root_pos'\]"),
    ("no_metadata", lambda a: {k: v for k, v in a.items() if k != "metadata"}, r"missing arrays \['metadata'\]"),
    ("metadata_not_json", _array("metadata", np.array("{oops")), r"metadata is not valid JSON"),
    ("metadata_wrong_format", _with_meta(lambda m: m.update(format="other")), r"metadata format must be"),
    ("clips_not_a_list", _with_meta(lambda m: m.update(clips="walk")), r"metadata 'clips' must list one object"),
    ("clips_two_entries", _with_meta(lambda m: m.update(clips=m["clips"] * 2)), r"got 2 entries for 1 clips"),
    ("entry_without_name", _with_meta(lambda m: m["clips"][0].pop("name")), r"is incomplete or malformed \(KeyError"),
    ("entry_fps_text", _entry(fps="fast"), r"malformed|fps"),
    ("entry_fps_zero", _entry(fps=0), r"fps must be finite and > 0, got 0"),
    ("entry_fps_1e9", _entry(fps=1e9), r"frame rate 1e\+09 fps is outside 1-10,000"),
    ("entry_fps_2", _entry(fps=2.0), r"frame rate 2 fps is outside the plausible"),
    ("num_frames_mismatch", _array("num_frames", lambda n: n + 5), r"num_frames sums to \d+ but root_pos has"),
    ("num_frames_float", _array("num_frames", lambda n: n.astype(float)), r"num_frames must be a 1-D array"),
    ("num_frames_negative", _array("num_frames", lambda n: -n), r"num_frames must be a 1-D array"),
    ("root_pos_scalar", _array("root_pos", np.float64(1.0)), r"root_pos must be an array of frames"),
    ("root_pos_nan", _array("root_pos", lambda r: np.where(np.arange(r.size).reshape(r.shape) == 7, np.nan, r)),
     r"root_pos has non-finite values at frame 2"),
    ("root_pos_mm", _array("root_pos", lambda r: r * 1000.0), r"the root moves at .* mm or cm"),
    ("joint_pos_degrees", _array("joint_pos", lambda q: np.degrees(q)), r"are the angles in degrees"),
    ("joint_pos_wrong_width", _array("joint_pos", lambda q: q[:, :11]), r"joint_pos must have shape \[T, 12\]"),
    ("root_quat_zero", _array("root_quat", lambda q: q * 0), r"root_quat must be unit quaternions"),
    ("gait_out_of_range", _array("gait", lambda g: g + 7), r"gait must index GAITS"),
    ("gait_float", _array("gait", lambda g: g.astype(float)), r"gait must be an integer array"),
    ("weights_text", _entry(weight="heavy"), r"clip weights must be numbers"),
]


@pytest.mark.data
@pytest.mark.parametrize("name, mutate, message", ARRAY_CASES, ids=[c[0] for c in ARRAY_CASES])
def test_motions_info_refuses_a_malformed_library(library_file, tmp_path, capsys, name, mutate, message):
  path = tmp_path / f"{name}.npz"
  np.savez(path, **mutate(_arrays(library_file)))
  expect_error(["motions", "info", path], capsys, CATEGORY, rf"{path}.*{message}")


def _damage(raw: bytes, name: str) -> bytes:
  if name == "empty":
    return b""
  if name == "truncated_half":
    return raw[: len(raw) // 2]
  if name == "truncated_tail":
    return raw[:-40]
  if name == "bit_flips":
    middle = bytearray(raw)
    middle[len(raw) // 3: len(raw) // 3 + 64] = bytes(64)
    return bytes(middle)
  if name == "text":
    return b"t,x,y,z\n0,0,0,0.3\n"
  if name == "npy":
    import io

    buffer = io.BytesIO()
    np.save(buffer, np.zeros((3, 4)))
    return buffer.getvalue()
  if name == "pickled":
    import io

    buffer = io.BytesIO()
    np.savez(buffer, metadata=np.array([{"format": clip_lib.FILE_FORMAT}], dtype=object))
    return buffer.getvalue()
  if name == "python_pickle":
    return pickle.dumps({"root_pos": [1, 2, 3]})
  raise KeyError(name)


DAMAGE_CASES = [
    ("empty", r"is empty \(0 bytes\)"),
    ("truncated_half", r"truncated or damaged"),
    ("truncated_tail", r"truncated or damaged"),
    ("bit_flips", r"not a readable .npz of arrays \((BadZipFile|error|truncated)"),
    ("text", r"not a readable .npz archive \(no zip signature; it looks like a text file\)"),
    ("npy", r"it holds a single .npy array"),
    ("pickled", r"pickled Python objects"),
    ("python_pickle", r"no zip signature; a binary file"),
]
COMMANDS = {
    "info": lambda p, t: ["motions", "info", p],
    "plot": lambda p, t: ["motions", "plot", p, "--clip", "x", "--out", t / "fig.png"],
    "train": lambda p, t: ["train-imitation", "--out", t / "run", "--clips", p, "--iterations", "1"],
}


@pytest.mark.data
@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("name, message", DAMAGE_CASES, ids=[c[0] for c in DAMAGE_CASES])
def test_a_damaged_library_is_one_clear_error(library_file, tmp_path, capsys, command, name, message):
  path = tmp_path / "lib.npz"
  path.write_bytes(_damage(library_file.read_bytes(), name))
  expect_error(COMMANDS[command](path, tmp_path), capsys, CATEGORY, rf"{path}.*{message}",
               absent=tmp_path / "run")
