"""Plausibility of stick marker trajectories [N, 4] (t s, x, y, z m): time stamps, speed and height.

A hand-held stick tracked by motion capture is sampled at 30-240 Hz, moves at walking to running pace
(the policy's targets stop at 3 m/s) and stays within reach above the floor. Time stamps in milliseconds
(samples ~8 "s" apart at 120 Hz) or positions in millimetres are units errors: the first would roll the
policy out for hours, the second would command the fastest run throughout. A recording longer than
:data:`HARD_MAX_DURATION_S` is refused even with ``force`` (the rollout keeps every step in memory).
"""

from __future__ import annotations

import numpy as np

from vqloco.validate import implausible

SAMPLE_RATE_RANGE = (10.0, 1000.0)  # Hz, marker sample rates (median time step 1-100 ms)
MAX_DURATION_S = 600.0  # s, longest plausible stick recording
HARD_MAX_DURATION_S = 3600.0  # s, longest rollout vqloco runs at all
MAX_SPEED = 10.0  # m/s, fastest plausible stick motion (over SPEED_WINDOW_S)
SPEED_WINDOW_S = 0.05  # s, speeds are displacements over this time (per-sample jitter averages out)
HEIGHT_RANGE = (-0.5, 3.0)  # m, stick heights within reach of a person


def check_markers(markers: np.ndarray, where: str, force: bool = False) -> None:
  """Checks a finite [N >= 2, 4] marker trajectory with increasing t (module docstring).

  Raises:
    ValueError: a recording longer than :data:`HARD_MAX_DURATION_S`. ImplausibleInputError: a sample
      rate, duration, speed or height outside the plausible ranges, unless ``force``.
  """
  t = markers[:, 0]
  duration = float(t[-1] - t[0])
  step = float(np.median(np.diff(t)))
  lo, hi = SAMPLE_RATE_RANGE
  if not 1.0 / hi <= step <= 1.0 / lo:
    unit = " (are the time stamps in milliseconds?)" if step > 1.0 / lo else ""
    implausible(force, f"{where}: samples are {step:.4g} s apart ({1.0 / step:.4g} Hz); a tracked stick is "
                       f"sampled at {lo:g}-{hi:,.0f} Hz with t in seconds{unit}")
  if duration > HARD_MAX_DURATION_S:
    raise ValueError(f"{where}: the recording lasts {duration:.4g} s, longer than the {HARD_MAX_DURATION_S:g} s "
                     "a stick rollout may take; split it or check the time unit")
  if duration > MAX_DURATION_S:
    implausible(force, f"{where}: the recording lasts {duration:.4g} s (more than {MAX_DURATION_S:g} s); is t in "
                       "seconds?")
  grid = np.arange(t[0], t[-1], SPEED_WINDOW_S)
  if len(grid) >= 2:
    xy = np.stack([np.interp(grid, t, markers[:, i]) for i in (1, 2)], axis=-1)
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / SPEED_WINDOW_S
    at = int(np.argmax(speed))
    if speed[at] > MAX_SPEED:
      implausible(force, f"{where}: the stick moves at {speed[at]:.4g} m/s at t = {grid[at]:.3f} s (more than "
                         f"{MAX_SPEED:g} m/s); are x, y in mm or cm instead of metres?")
  z = markers[:, 3]
  lo, hi = HEIGHT_RANGE
  if z.min() < lo or z.max() > hi:
    implausible(force, f"{where}: stick heights span {z.min():.4g} to {z.max():.4g} m, outside {lo:g}-{hi:g} m; "
                       "is z in mm or cm instead of metres, or is the up axis not Z?")
