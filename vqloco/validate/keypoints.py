"""Plausibility of animal keypoint clips (the retargeting input): frame rate and scale.

The up-axis check asks that the toes lie below the leg roots: the median over frames of the legs' mean
root-minus-toe height is 0.22-0.89 leg lengths in the dog_mocap files (lying takes lowest) and -0.58 to 0.03
when their Y-up positions are read as Z-up, so :data:`MIN_UPRIGHTNESS` = 0.1 separates the two.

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
MIN_UPRIGHTNESS = 0.1  # median (leg root height - toe height) / leg length of an upright animal, at least


def leg_length(clip) -> float:
  """The longest leg's 90th-percentile root-to-toe distance over the frames of a KeypointClip, in its units."""
  from vqloco.motion import keypoints as kp_lib  # noqa: PLC0415

  legs = [np.linalg.norm(clip.keypoint(f"{leg}_root") - clip.keypoint(f"{leg}_toe"), axis=-1) for leg in kp_lib.LEGS]
  return float(max(np.percentile(d, LEG_LENGTH_PERCENTILE) for d in legs))


def uprightness(clip) -> float:
  """Median over frames of the legs' mean (root height - toe height), in leg lengths (module docstring)."""
  from vqloco.motion import keypoints as kp_lib  # noqa: PLC0415

  drop = np.mean([clip.keypoint(f"{leg}_root")[:, 2] - clip.keypoint(f"{leg}_toe")[:, 2] for leg in kp_lib.LEGS],
                 axis=0)
  return float(np.median(drop)) / max(leg_length(clip), 1e-12)


def check_keypoints(clip, force: bool = False) -> None:
  """Checks a :class:`vqloco.motion.keypoints.KeypointClip`'s frame rate, leg length and up axis (module
  docstring).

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
  upright = uprightness(clip)
  if upright < MIN_UPRIGHTNESS:
    implausible(force, f"{where}: the toes are not below the leg roots (median drop {upright:.2f} leg lengths, an "
                       f"animal on its feet has at least {MIN_UPRIGHTNESS:g}); is the up axis Y (up_axis 'y' in a "
                       "keypoint .npz) rather than Z?")
