"""The built-in motion library that ships with vqloco (no mocap files needed).

The real dog data may not be copied into the project, so vqloco generates its own default: the
procedural Labrador of :mod:`vqloco.motion.synthetic` (every recipe: stand, walk, trot, sprint with sharp
turns, 22 running, long, circling and standing jumps, a deep sit) retargeted to the robot by
:mod:`vqloco.motion.retarget` with one scaling for the whole skeleton, gait labels from the generator,
plus the left-right mirror of every clip (:mod:`vqloco.motion.mirror`). 6.5 minutes of robot motion
(stand 1.35, walk 2.30, run 1.76, jump 0.65, sit 0.43 min; 26 clips, 3.6 MB as .npz); building it takes
2-3 s on 2 cores after JAX start-up.

The clips are cached on first use in ``$VQLOCO_CACHE`` (default ``~/.cache/vqloco``) under
``builtin/<key>.npz`` with the retargeting report beside it (``<key>.json``). The key hashes the seed,
the mirror flag, the robot model's kinematics and the source of every module the build uses, so a
change to any of them rebuilds the library.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from vqloco import robot as robot_lib
from vqloco.motion import clip as clip_lib
from vqloco.motion import ik, keypoints, mirror, retarget, synthetic

CACHE_ENV = "VQLOCO_CACHE"
_SOURCES = (synthetic, retarget, ik, keypoints, mirror, clip_lib)


def cache_dir() -> Path:
  """``$VQLOCO_CACHE`` or ``~/.cache/vqloco``."""
  return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "vqloco")


def _model_digest(robot: robot_lib.RobotModel) -> bytes:
  model = robot.model
  arrays = (model.body_pos, model.body_quat, model.jnt_axis, model.jnt_range, model.geom_size, robot.home_qpos)
  return b"".join(np.ascontiguousarray(a, dtype=np.float64).tobytes() for a in arrays)


def cache_key(robot: robot_lib.RobotModel, seed: int, mirrored: bool) -> str:
  """Hex digest identifying one build (seed, mirror flag, robot kinematics, generator/retarget code)."""
  digest = hashlib.sha256(f"seed={seed};mirror={mirrored};".encode())
  digest.update(_model_digest(robot))
  for source in [Path(m.__file__) for m in _SOURCES] + [Path(__file__)]:
    digest.update(source.read_bytes())
  return digest.hexdigest()[:16]


def build_builtin_clips(
    seed: int = 0, mirrored: bool = True, robot: robot_lib.RobotModel | None = None
) -> tuple[list[clip_lib.MotionClip], dict]:
  """Generates and retargets the built-in clips (no cache). Returns (clips, retargeting report)."""
  robot = robot or robot_lib.make_robot()
  sources = synthetic.generate_library(seed)
  retargeter = retarget.make_retargeter(robot)
  scaling = retarget.estimate_scaling(sources, retargeter.legs, retargeter.config)
  clips, report = [], {}
  for kp in sources:
    result = retarget.retarget_clip(retargeter, kp, scaling=scaling)
    clips.append(result.clip)
    report[kp.name] = result.report
  if mirrored:
    clips = mirror.with_mirrors(clips, robot)
  return clips, report


def builtin_clips(
    seed: int = 0, mirrored: bool = True, robot: robot_lib.RobotModel | None = None, cache: bool = True
) -> list[clip_lib.MotionClip]:
  """The built-in robot clips, read from the cache or built (and cached) on first use."""
  robot = robot or robot_lib.make_robot()
  path = cache_dir() / "builtin" / f"{cache_key(robot, seed, mirrored)}.npz"
  if cache and path.is_file():
    try:
      return clip_lib.read_clips_file(path)[0]
    except ValueError:
      pass  # unreadable (e.g. a partial write): rebuild below
  clips, report = build_builtin_clips(seed, mirrored, robot)
  if cache:
    _write_atomically(path, clips, report)
  return clips


def _write_atomically(path: Path, clips: list[clip_lib.MotionClip], report: dict) -> None:
  try:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    clip_lib.save_clips(tmp, clips)
    os.replace(tmp, path)
    path.with_suffix(".json").write_text(json.dumps(report, indent=2) + "\n")
  except OSError:
    pass  # a read-only cache only costs a rebuild next time


def builtin_report(seed: int = 0, mirrored: bool = True, robot: robot_lib.RobotModel | None = None) -> dict:
  """The retargeting report of the built-in clips (clip name -> metrics), building them if needed."""
  robot = robot or robot_lib.make_robot()
  path = cache_dir() / "builtin" / f"{cache_key(robot, seed, mirrored)}.json"
  if not path.is_file():
    builtin_clips(seed, mirrored, robot)
  if path.is_file():
    return json.loads(path.read_text())
  return build_builtin_clips(seed, mirrored, robot)[1]


def builtin_library(
    robot: robot_lib.RobotModel | None = None, seed: int = 0, mirrored: bool = True, cache: bool = True
) -> clip_lib.MotionLibrary:
  """The built-in :class:`~vqloco.motion.clip.MotionLibrary` (uniform clip weights)."""
  robot = robot or robot_lib.make_robot()
  return clip_lib.MotionLibrary.from_clips(builtin_clips(seed, mirrored, robot, cache), robot)
