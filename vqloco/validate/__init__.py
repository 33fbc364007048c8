"""Checks of inputs and outputs before any work: one module per kind of data, each raising one clear error.

* :mod:`vqloco.validate.npz`: ``.npz`` files that are empty, truncated, not zip archives or hold pickles;
* :mod:`vqloco.validate.outputs`: output files and folders (a directory where a file is expected, a folder
  that cannot be written, an output that would overwrite an input);
* :mod:`vqloco.validate.run_dirs`: run folders in the state a command expects (a fresh run, a resume, a
  finished stage-1 or stage-2 run to read);
* :mod:`vqloco.validate.motion`: frame rates, joint angles, root speeds and heights of robot motion clips;
* :mod:`vqloco.validate.keypoints`: frame rates and the scale (leg lengths) of animal keypoint clips;
* :mod:`vqloco.validate.stick`: time stamps, speeds and heights of stick marker trajectories.

Plausibility checks raise :class:`ImplausibleInputError` (a ValueError) when a value lies outside the range
real data has; ``force=True`` (the CLI's ``--force``) turns them off where a user may legitimately go beyond.
Hard limits, beyond which the computations themselves break down (e.g. smoothing windows of 10⁸ frames),
raise a plain ValueError whatever ``force`` says.
"""

from __future__ import annotations

FORCE_HINT = "(--force accepts it)"


class ImplausibleInputError(ValueError):
  """An input outside the range real data has; its message ends with :data:`FORCE_HINT`."""

  def __init__(self, message: str):
    super().__init__(f"{message} {FORCE_HINT}")


def implausible(force: bool, message: str) -> None:
  """Raises :class:`ImplausibleInputError` with ``message`` unless ``force``."""
  if not force:
    raise ImplausibleInputError(message)
