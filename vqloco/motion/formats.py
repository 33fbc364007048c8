"""Readers for motion files from outside vqloco, mapped to our conventions.

* Max-robot JSON (lifelike_max_motions/*_ret.txt, data README section 3): ``FrameDuration``, ``LegOrder``
  (must be FR, FL, HR, HL) and ``Frames`` rows of 19 floats: base position xyz (m, Z up), base quaternion
  (x, y, z, w), 12 Max-URDF joint angles. We reorder the quaternion to (w, x, y, z), sign-standardise it
  (w >= 0), flip the thigh/knee signs (vqloco.robots.MAX.source_joint_sign) and label gaits automatically
  (vqloco.motion.labels). The files are long takes, so clips are non-looping.
* vqloco clips ``.npz`` (vqloco.motion.clip).

The laikago_motions JSON files (data README section 2) are for the Laikago robot, whose joint space and
link lengths differ from ours; they need retargeting and are rejected here with a message saying so.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable

import numpy as np

from vqloco import robots
from vqloco.motion import labels as labels_lib
from vqloco.motion.clip import MotionClip, read_clips_file
from vqloco.validate import motion as motion_checks

MAX_LEG_ORDER = robots.MAX.legs  # the files' LegOrder
MAX_ROW_WIDTH = 7 + robots.MAX.num_joints
_MAX_COLUMNS = ["pos_x", "pos_y", "pos_z", "quat_x", "quat_y", "quat_z", "quat_w"] + [
    f"{leg}_{part}" for leg in MAX_LEG_ORDER for part in robots.MAX.joint_parts
]


def max_to_ours(q_max: np.ndarray) -> np.ndarray:
  """Converts [..., 12] Max URDF joint angles (legs FR, FL, HR, HL) to the Max MJCF's convention."""
  return np.asarray(q_max) * robots.MAX.per_joint(robots.MAX.source_joint_sign)


def ours_to_max(q: np.ndarray) -> np.ndarray:
  """Inverse of :func:`max_to_ours` (the map is its own inverse)."""
  return max_to_ours(q)
MAX_JSON_SUFFIXES = (".txt", ".json")


def _read_json(path: Path) -> dict:
  if not path.is_file():
    raise FileNotFoundError(f"{path}: motion file not found")
  try:
    text = path.read_text()
  except (OSError, UnicodeDecodeError) as err:
    raise ValueError(f"{path}: cannot read motion file: {err}") from err
  try:
    data = json.loads(text)
  except json.JSONDecodeError as err:
    raise ValueError(f"{path}: invalid JSON ({err.msg} at line {err.lineno} column {err.colno})") from err
  if not isinstance(data, dict):
    raise ValueError(f"{path}: expected a JSON object with FrameDuration, LegOrder and Frames")
  return data


def _frame_duration(path: Path, data: dict) -> float:
  if "FrameDuration" not in data:
    raise ValueError(f"{path}: missing key 'FrameDuration' (s per frame, 1/120 for Max clips)")
  value = data["FrameDuration"]
  if isinstance(value, bool) or not isinstance(value, (int, float)) or not (np.isfinite(value) and value > 0):
    raise ValueError(f"{path}: FrameDuration must be a number > 0, got {value!r}")
  return float(value)


def _check_leg_order(path: Path, data: dict) -> None:
  if "LegOrder" not in data:
    hint = " (laikago_motions files are for another robot: retarget them)" if "LoopMode" in data else ""
    raise ValueError(f"{path}: missing key 'LegOrder', expected {list(MAX_LEG_ORDER)}{hint}")
  order = data["LegOrder"]
  if not isinstance(order, list) or [str(o) for o in order] != list(MAX_LEG_ORDER):
    unknown = sorted({str(o) for o in order} - set(MAX_LEG_ORDER)) if isinstance(order, list) else order
    what = f"unknown legs {unknown}" if unknown else "mis-ordered legs"
    raise ValueError(f"{path}: LegOrder {order!r} has {what}; expected exactly {list(MAX_LEG_ORDER)}")


def _frames(path: Path, data: dict) -> np.ndarray:
  if "Frames" not in data:
    raise ValueError(f"{path}: missing key 'Frames' (list of {MAX_ROW_WIDTH}-float rows)")
  rows = data["Frames"]
  if not isinstance(rows, list) or len(rows) < 2:
    raise ValueError(f"{path}: Frames must be a list of at least 2 rows")
  for i, row in enumerate(rows):
    if not isinstance(row, list) or len(row) != MAX_ROW_WIDTH:
      got = len(row) if isinstance(row, list) else type(row).__name__
      raise ValueError(f"{path}: frame {i} has {got} columns, expected {MAX_ROW_WIDTH}")
  try:
    frames = np.array(rows, dtype=np.float64)
  except (TypeError, ValueError) as err:
    raise ValueError(f"{path}: Frames must hold numbers only: {err}") from err
  bad = np.argwhere(~np.isfinite(frames))
  if bad.size:
    i, k = bad[0]
    raise ValueError(
        f"{path}: non-finite value {frames[i, k]} at frame {i}, column {k} ({_MAX_COLUMNS[k]}); "
        f"{len(bad)} such values"
    )
  return frames


def repair_joint_glitches(
    joint_pos: np.ndarray, fps: float, max_joint_speed: float = 60.0
) -> tuple[np.ndarray, np.ndarray]:
  """Replaces isolated joint-angle glitches by linear interpolation between the good frames around them.

  Some retargeted files jump by up to 2π within one frame and back a few frames later (inverse-kinematics
  branch flips; e.g. dog_idle_004_ret frames 705-712, dog_jump_003_ret 543-546). A frame is a glitch when
  some joint is further from the last good frame than ``max_joint_speed`` x elapsed time allows (default
  60 rad/s, 3x the Max's 20 rad/s limit). The first frame is assumed good; trailing glitches are held at
  the last good frame.

  Args:
    joint_pos: [T, 12] joint angles, rad.
    fps: frames per second.
    max_joint_speed: largest believable joint speed, rad/s.

  Returns:
    (repaired [T, 12] joint angles rad, glitch frame indices [G]).
  """
  step = max_joint_speed / fps
  good = np.ones(len(joint_pos), dtype=bool)
  last = 0
  for i in range(1, len(joint_pos)):
    if np.abs(joint_pos[i] - joint_pos[last]).max() > step * (i - last):
      good[i] = False
    else:
      last = i
  keep = np.flatnonzero(good)
  frames = np.arange(len(joint_pos))
  repaired = np.stack([np.interp(frames, keep, joint_pos[keep, k]) for k in range(joint_pos.shape[1])], 1)
  return repaired, np.flatnonzero(~good)


def load_max_json(
    path: str | Path,
    label_config: labels_lib.GaitLabelConfig | None = None,
    repair_glitches: bool = True,
    force: bool = False,
) -> MotionClip:
  """Reads a Max-robot retargeted JSON file as a clip in our conventions, with automatic gait labels.

  Args:
    path: a lifelike ``*_ret.txt`` (JSON) file.
    label_config: gait-label thresholds (default :class:`vqloco.motion.labels.GaitLabelConfig`).
    repair_glitches: interpolate over joint-angle glitch frames (:func:`repair_joint_glitches`).
    force: accept frame rates, joint angles and root motion outside the plausible ranges of
      vqloco.validate.motion (not its hard frame-rate limits).

  Raises:
    FileNotFoundError: the file does not exist.
    ValueError: unreadable file, invalid JSON, missing key, wrong LegOrder, a row without 19 columns,
      non-finite values, a non-unit quaternion, or implausible values (vqloco.validate.motion); the
      message names the file (and frame/column).
  """
  path = Path(path)
  data = _read_json(path)
  duration = _frame_duration(path, data)
  motion_checks.check_frame_rate(1.0 / duration, f"{path}: FrameDuration {duration:g} s", force)
  _check_leg_order(path, data)
  frames = _frames(path, data)
  quat = frames[:, [6, 3, 4, 5]]  # (x, y, z, w) -> (w, x, y, z)
  quat = np.where(quat[:, :1] < 0, -quat, quat)
  joint_pos = max_to_ours(frames[:, 7:MAX_ROW_WIDTH])
  if repair_glitches:
    joint_pos, _ = repair_joint_glitches(joint_pos, 1.0 / duration)
  try:
    clip = MotionClip(
        name=path.stem,
        source=f"{path.parent.name}/{path.name}",
        fps=1.0 / duration,
        root_pos=frames[:, 0:3],
        root_quat=quat,
        joint_pos=joint_pos,
        gait=np.zeros(len(frames), dtype=np.int8),
        loop=False,
    )
  except ValueError as err:
    raise ValueError(f"{path}: {err}") from err
  motion_checks.check_clip(clip, force, where=str(path))
  return labels_lib.label_clip(clip, label_config)


def _looks_like_json(path: Path) -> bool:
  with open(path, "rb") as f:
    return f.read(64).lstrip()[:1] == b"{"


def _expand(item: str | Path) -> list[Path]:
  path = Path(item)
  if path.is_dir():
    found = sorted(p for p in path.iterdir() if p.suffix == ".npz" or p.suffix in MAX_JSON_SUFFIXES)
    # Directories may hold licences and notes next to the data: keep only JSON-looking text files.
    return [p for p in found if p.suffix == ".npz" or _looks_like_json(p)]
  if not path.exists():
    raise FileNotFoundError(f"{path}: no such motion file or directory")
  return [path]


def load_clips(
    paths_or_dirs: str | Path | Iterable[str | Path],
    label_config: labels_lib.GaitLabelConfig | None = None,
    force: bool = False,
) -> list[MotionClip]:
  """Reads clips from files and directories, dispatching by extension.

  ``.npz``: vqloco clip/library files. ``.txt`` / ``.json``: Max-robot JSON. A directory contributes its
  ``.npz`` files and its ``.txt`` / ``.json`` files that start with ``{`` (sorted by name; not recursive).
  Every clip is checked for plausibility (vqloco.validate.motion; ``force`` accepts implausible ones).

  Raises:
    FileNotFoundError: a path does not exist.
    ValueError: an unsupported extension, a directory without motion files, a bad file or an implausible
      clip.
  """
  items = [paths_or_dirs] if isinstance(paths_or_dirs, (str, Path)) else list(paths_or_dirs)
  clips = []
  for item in items:
    files = _expand(item)
    if not files:
      raise ValueError(f"{item}: directory holds no .npz or JSON .txt/.json motion files")
    for path in files:
      if path.suffix == ".npz":
        for clip in read_clips_file(path)[0]:
          motion_checks.check_clip(clip, force, where=f"{path}: clip {clip.name!r}")
          clips.append(clip)
      elif path.suffix in MAX_JSON_SUFFIXES:
        clips.append(load_max_json(path, label_config, force=force))
      else:
        raise ValueError(f"{path}: unsupported motion file type {path.suffix!r} (use .npz, .txt or .json)")
  return clips

