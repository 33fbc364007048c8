"""The stick interface live: one marker position per control step in, one gait-activation command out.

vqloco.commands.stick turns a whole recorded trajectory into commands; a live marker (the ``vqloco play``
page) arrives one sample at a time. :class:`LiveStick` keeps the last ``smoothing_s`` of samples and applies
the same functions to them: the velocity is stick.estimate_velocity's moving average (trailing, since the
future is unknown), the speed clip and the held direction are stick.compute_direction_speed's, and the height
class is stick.classify_heights' Schmitt trigger continued from the previous class.
"""

from __future__ import annotations

import collections

import numpy as np

from vqloco.commands import stick as stick_lib


class LiveStick:
  """A marker stream -> (direction rad, speed m/s, height m) commands (module docstring).

  Args:
    config: the stick settings (control step, smoothing, speed limits, height boundaries and hysteresis).
    position: [3] the marker's first position, world frame, m.
  """

  def __init__(self, config: stick_lib.StickConfig, position: np.ndarray):
    self.config = config
    self.reset(position)

  def reset(self, position: np.ndarray) -> None:
    """Forgets the history: the marker is still at ``position``."""
    width = max(2, int(round(self.config.smoothing_s / self.config.control_dt)) + 2)
    self._samples: collections.deque = collections.deque(maxlen=width)
    self._samples.append(np.array(position, np.float64))  # a copy: callers move their marker in place
    self.direction = float(self.config.initial_direction)
    self.height_class = int(np.searchsorted(np.asarray(self.config.height_boundaries), position[2]))
    self.speed = 0.0

  def update(self, position: np.ndarray) -> np.ndarray:
    """Adds the marker position of this control step; returns the command [3]."""
    cfg = self.config
    self._samples.append(np.array(position, np.float64))  # a copy: callers move their marker in place
    positions = np.stack(self._samples)
    velocity = stick_lib.estimate_velocity(positions, cfg.control_dt, cfg.smoothing_s)[-1:]
    direction, speed = stick_lib.compute_direction_speed(velocity, cfg.max_speed, cfg.min_speed, self.direction)
    self.direction, self.speed = float(direction[0]), float(speed[0])
    self.height_class = int(stick_lib.classify_heights(positions[-1:, 2], cfg.height_boundaries, cfg.hysteresis,
                                                       initial=self.height_class)[0])
    return self.command

  @property
  def command(self) -> np.ndarray:
    """[3] (direction rad, speed m/s, target height m) of the latest sample."""
    return np.array([self.direction, self.speed, cfg_height(self.config, self.height_class)])


def cfg_height(config: stick_lib.StickConfig, height_class: int) -> float:
  """hᵈ, m, of a height class."""
  return float(config.target_heights[height_class])
