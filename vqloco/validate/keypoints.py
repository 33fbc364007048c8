"""Plausibility of animal keypoint clips (the retargeting input): frame rate and scale.

The scale check looks at leg length, the distance from each leg root (shoulder, hip) to its toe: the
dog_mocap dog's legs measure 0.33-0.39 m (90th percentile over frames; folded legs of a lying dog are
shorter, hence the percentile and the longest leg). :data:`LEG_LENGTH_RANGE` spans a toy dog to a
horse-sized robot; keypoints in millimetres (legs of ~380) or centimetres (~38) fall far outside it, where
the retargeter would otherwise rescale them silently and report an excellent fit.
"""

from __future__ import annotations

import numpy as np

from vqloco.validate import implausible
from vqloco.validate.motion import check_frame_rate

LEG_LENGTH_RANGE = (0.08, 1.5)  # m, leg root to toe of a dog or legged robot
LEG_LENGTH_PERCENTILE = 90.0


def leg_length(clip) -> float:
  """The longest leg's 90th-percentile root-to-toe distance over the frames of a KeypointClip, in its units."""
  from vqloco.motion import keypoints as kp_lib  # noqa: PLC0415

  legs = [np.linalg.norm(clip.keypoint(f"{leg}_root") - clip.keypoint(f"{leg}_toe"), axis=-1) for leg in kp_lib.LEGS]
  return float(max(np.percentile(d, LEG_LENGTH_PERCENTILE) for d in legs))


def check_keypoints(clip, force: bool = False) -> None:
  """Checks a :class:`vqloco.motion.keypoints.KeypointClip`'s frame rate and leg length (module docstring).

  Raises:
    ValueError: a frame rate outside the hard range. ImplausibleInputError: an implausible frame rate or
      scale, unless ``force``.
  """
  where = f"keypoints {clip.source}"
  check_frame_rate(clip.fps, where, force)
  length = leg_length(clip)
  lo, hi = LEG_LENGTH_RANGE
  if not lo <= length <= hi:
    implausible(force, f"{where}: the legs measure {length:.4g} (leg root to toe), a dog's or robot's measure "
                       f"{lo:g}-{hi:g} m; are the keypoints in mm or cm instead of metres?")
