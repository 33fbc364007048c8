"""Plausibility of robot motion clips: frame rate, joint angles, root speed and root height.

The ranges come from the data: the 13 lifelike Max clips run at 120 fps, their root moves at up to 4.5 m/s,
stands at a median 0.30-0.32 m, and their hip angles pass the MJCF's joint range by up to 0.86 rad (the
data's dogs spread their legs wider than the robot can); the dog_mocap keypoints are 60 fps. Values far
outside (milli- or centimetres for metres, degrees for radians, a frame duration in ms or ns) are units
errors that would otherwise train or report silently on nonsense.

Frame rates outside :data:`FPS_HARD_RANGE` are refused even with ``force``: the gait-label smoothing and the
glitch repair work in frames, so 10⁹ fps would mean a 2.5·10⁸-frame smoothing window (memory blow-up).
"""

from __future__ import annotations

import functools

import numpy as np

from vqloco.validate import implausible

FPS_RANGE = (10.0, 1000.0)  # fps that motion capture and retargeted clips have (30-240 in practice)
FPS_HARD_RANGE = (1.0, 10_000.0)  # fps beyond which the per-frame computations break down
JOINT_LIMIT_MARGIN = 1.0  # rad beyond the MJCF joint range still accepted (real clips: 0.86)
MAX_ROOT_SPEED = 10.0  # m/s, root speed no clip should have (real clips: <= 4.5; a greyhound ~18)
ROOT_HEIGHT_RANGE = (0.05, 1.5)  # m, plausible median root height (the Max stands at 0.32)
HARD_MAX_COORDINATE = 1e5  # m, root coordinates beyond which float32 physics and the statistics overflow


def check_frame_rate(fps: float, where: str, force: bool = False) -> None:
  """Checks a frame rate (fps) against :data:`FPS_RANGE` (forcible) and :data:`FPS_HARD_RANGE` (not).

  Raises:
    ValueError: outside the hard range. ImplausibleInputError: outside the plausible range, unless ``force``.
  """
  fps = float(fps)
  lo, hi = FPS_HARD_RANGE
  if not (np.isfinite(fps) and lo <= fps <= hi):
    raise ValueError(f"{where}: frame rate {fps:.4g} fps is outside {lo:g}-{hi:,.0f} fps, where vqloco's "
                     "per-frame processing works; is the frame time in another unit than seconds?")
  lo, hi = FPS_RANGE
  if not lo <= fps <= hi:
    implausible(force, f"{where}: frame rate {fps:.4g} fps is outside the plausible {lo:g}-{hi:,.0f} fps (is the "
                       "frame time in another unit than seconds?)")


@functools.lru_cache(maxsize=1)
def _joint_range() -> np.ndarray:
  from vqloco import robot as robot_lib  # noqa: PLC0415

  return robot_lib.make_robot().joint_range


def check_joint_angles(joint_pos: np.ndarray, where: str, force: bool = False) -> None:
  """Checks [T, 12] joint angles (rad) against the MJCF joint range ± :data:`JOINT_LIMIT_MARGIN`."""
  from vqloco import robot as robot_lib  # noqa: PLC0415

  lo, hi = _joint_range().T
  names = robot_lib.make_robot().spec.joint_names
  excess = np.maximum(lo - JOINT_LIMIT_MARGIN - joint_pos, joint_pos - hi - JOINT_LIMIT_MARGIN)
  if np.any(excess > 0):
    frame, joint = np.unravel_index(int(np.argmax(excess)), excess.shape)
    bad = int((excess > 0).any(axis=1).sum())
    implausible(force, f"{where}: joint {names[joint]} is at {joint_pos[frame, joint]:.3g} rad at "
                       f"frame {frame} ({bad} frames out of range), beyond its range [{lo[joint]:.2f}, "
                       f"{hi[joint]:.2f}] rad ± {JOINT_LIMIT_MARGIN:g}; are the angles in degrees?")


def check_root_motion(root_pos: np.ndarray, fps: float, where: str, force: bool = False) -> None:
  """Checks [T, 3] root positions (m) at ``fps``: coordinates within :data:`HARD_MAX_COORDINATE` (not
  forcible), speed below :data:`MAX_ROOT_SPEED`, median height in :data:`ROOT_HEIGHT_RANGE`."""
  far = np.abs(root_pos).max(axis=1)
  if far.max() > HARD_MAX_COORDINATE:
    frame = int(np.argmax(far))
    raise ValueError(f"{where}: root coordinate {far[frame]:.4g} m at frame {frame} is beyond "
                     f"{HARD_MAX_COORDINATE:g} m, where vqloco's float32 physics works")
  speed = np.linalg.norm(np.diff(root_pos, axis=0), axis=1) * fps
  if len(speed) and speed.max() > MAX_ROOT_SPEED:
    frame = int(np.argmax(speed))
    implausible(force, f"{where}: the root moves at {speed[frame]:.4g} m/s at frame {frame} (more than "
                       f"{MAX_ROOT_SPEED:g} m/s); are the positions in mm or cm, or the frame time wrong?")
  height = float(np.median(root_pos[:, 2]))
  lo, hi = ROOT_HEIGHT_RANGE
  if not lo <= height <= hi:
    implausible(force, f"{where}: median root height {height:.4g} m is outside {lo:g}-{hi:g} m; are the "
                       "positions in mm or cm, or is the up axis not Z?")


def check_clip(clip, force: bool = False, where: str | None = None) -> None:
  """All checks of this module on a :class:`vqloco.motion.clip.MotionClip` (``where`` names it in errors)."""
  where = where or f"clip {clip.name!r} ({clip.source})"
  check_frame_rate(clip.fps, where, force)
  check_joint_angles(clip.joint_pos, where, force)
  check_root_motion(clip.root_pos, clip.fps, where, force)
