"""The paper's human interface (Sec. III-C): a tracked stick's motion becomes gait-activation targets.

The stick's horizontal velocity is the target velocity (direction θᵈ and speed vᵈ) and its height picks the
target height class (sit 0.1 m, walk/run 0.3 m, jump 0.5 m). The result is one command per control step,
[T, 3] = (θᵈ rad in [0, 2π), vᵈ m/s, hᵈ m), the layout vqloco.envs.GaitActivationEnv.set_targets takes.

Pipeline (:func:`stick_commands`), all host-side NumPy:

1. the marker trajectory (t, x, y, z) is linearly resampled at the control times t0, t0 + dt, ...;
2. the horizontal velocity is the central difference of x, y, smoothed by a centred moving average of
   ``smoothing_s``; the speed is clipped to ``max_speed``; below ``min_speed`` the stick counts as still
   (vᵈ = 0) and the last direction is held, so a still stick does not spin the target;
3. the height class comes from a multi-level Schmitt trigger on the stick height: the class goes up past
   boundary b only when z > b + ``hysteresis`` and down only when z < b − ``hysteresis``, so a hand
   trembling around a boundary does not flicker gaits.

Inputs: a marker file (:func:`load_marker_trajectory`: CSV with columns ``t, x, y, z`` in s and m, world
frame Z up, optional header line; a ``.npy`` array [N, 4] of the same columns; or a ``.npz`` holding it as
``markers`` or as the four arrays ``t``, ``x``, ``y``, ``z``), or a built-in scripted path
(:data:`SCRIPTED_PATHS`: walk a square, stop and sit, run, jump; :func:`scripted_markers`).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from vqloco.motion.gaits import HEIGHT_BOUNDARIES, HEIGHT_CLASS_NAMES, TARGET_HEIGHTS
from vqloco.validate import npz as npz_lib
from vqloco.validate import stick as stick_checks

MARKER_COLUMNS: tuple[str, ...] = ("t", "x", "y", "z")
SIT_Z, WALK_Z, JUMP_Z = TARGET_HEIGHTS  # stick heights of the scripted paths: the classes' targets, m

# Waypoints (t s, x m, y m, z m) of the scripted paths; the stick moves linearly between them.
_SCRIPTS: dict[str, tuple[tuple[float, float, float, float], ...]] = {
    # 1 s still, a 2 m square at 0.8 m/s (2.5 s a side: headings 0, 90, 180, 270 deg), 1 s still.
    "square": ((0.0, 0, 0, WALK_Z), (1.0, 0, 0, WALK_Z), (3.5, 2, 0, WALK_Z), (6.0, 2, 2, WALK_Z),
               (8.5, 0, 2, WALK_Z), (11.0, 0, 0, WALK_Z), (12.0, 0, 0, WALK_Z)),
    # walk 3 m at 1 m/s, stand 1 s, lower the stick to sit for 3 s, raise it and stand.
    "stop_and_sit": ((0.0, 0, 0, WALK_Z), (1.0, 0, 0, WALK_Z), (4.0, 3, 0, WALK_Z), (5.0, 3, 0, WALK_Z),
                     (5.5, 3, 0, SIT_Z), (8.5, 3, 0, SIT_Z), (9.0, 3, 0, WALK_Z), (10.0, 3, 0, WALK_Z)),
    # speed up 1 -> 2 -> 2.5 m/s along +x, hold 2.5 m/s for 3 s, slow to 1 m/s, stop.
    "run": ((0.0, 0, 0, WALK_Z), (1.0, 0, 0, WALK_Z), (2.0, 1, 0, WALK_Z), (3.0, 3, 0, WALK_Z),
            (6.0, 10.5, 0, WALK_Z), (7.0, 11.5, 0, WALK_Z), (8.0, 11.5, 0, WALK_Z)),
    # trot at 1 m/s, raise the stick to jump height for 0.8 s while moving, lower it, trot on, stop.
    "jump": ((0.0, 0, 0, WALK_Z), (1.0, 0, 0, WALK_Z), (3.0, 2, 0, WALK_Z), (3.2, 2.2, 0, JUMP_Z),
             (4.0, 3.0, 0, JUMP_Z), (4.2, 3.2, 0, WALK_Z), (6.0, 5.0, 0, WALK_Z), (7.0, 5.0, 0, WALK_Z)),
}
SCRIPTED_PATHS: tuple[str, ...] = tuple(_SCRIPTS)


@dataclasses.dataclass(frozen=True)
class StickConfig:
  """How stick motion becomes targets (module docstring).

  Attributes:
    control_dt: command period, s (the env's control step).
    smoothing_s: width of the velocity's centred moving average, s (0: none).
    max_speed: target speeds are clipped to this, m/s (the training range's top).
    min_speed: slower stick motion counts as still: speed 0, direction held, m/s.
    height_boundaries: stick heights separating the height classes (ascending, one fewer than the
      classes), m.
    hysteresis: half-width of the dead band around each boundary, m.
    target_heights: hᵈ of each height class, m (sit, walk/run, jump).
    initial_direction: direction before the stick first moves, rad.
  """

  control_dt: float = 1.0 / 30.0
  smoothing_s: float = 0.2
  max_speed: float = 3.0
  min_speed: float = 0.1
  height_boundaries: tuple[float, ...] = HEIGHT_BOUNDARIES
  hysteresis: float = 0.05
  target_heights: tuple[float, ...] = TARGET_HEIGHTS
  initial_direction: float = 0.0

  def __post_init__(self):
    if not self.control_dt > 0 or self.smoothing_s < 0 or not self.max_speed > 0 or self.min_speed < 0:
      raise ValueError(
          f"StickConfig needs control_dt > 0, smoothing_s >= 0, max_speed > 0, min_speed >= 0; got "
          f"{self.control_dt}, {self.smoothing_s}, {self.max_speed}, {self.min_speed}"
      )
    bounds = np.asarray(self.height_boundaries, dtype=np.float64)
    if len(bounds) != len(self.target_heights) - 1 or np.any(np.diff(bounds) <= 2 * self.hysteresis):
      raise ValueError(
          f"StickConfig.height_boundaries must be {len(self.target_heights) - 1} ascending heights more than "
          f"2 * hysteresis = {2 * self.hysteresis} m apart, got {self.height_boundaries}"
      )
    if self.hysteresis < 0:
      raise ValueError(f"StickConfig.hysteresis must be >= 0 m, got {self.hysteresis}")


@dataclasses.dataclass(frozen=True)
class StickCommand:
  """Per-control-step targets from a stick.

  Attributes:
    time: [T] control times, s.
    stick_position: [T, 3] resampled stick position, world frame, m.
    velocity: [T, 2] smoothed horizontal stick velocity, m/s (before the speed clip).
    direction: [T] θᵈ in [0, 2π), rad.
    speed: [T] vᵈ, m/s.
    height_class: [T] int index into ``HEIGHT_CLASS_NAMES`` (sit, walk_run, jump).
    height: [T] hᵈ, m.
  """

  time: np.ndarray
  stick_position: np.ndarray
  velocity: np.ndarray
  direction: np.ndarray
  speed: np.ndarray
  height_class: np.ndarray
  height: np.ndarray

  def __len__(self) -> int:
    return len(self.time)

  def as_array(self) -> np.ndarray:
    """[T, 3] float32 (direction rad, speed m/s, height m): one env command per control step."""
    return np.stack([self.direction, self.speed, self.height], axis=-1).astype(np.float32)

  @property
  def height_class_names(self) -> list[str]:
    return [HEIGHT_CLASS_NAMES[c] for c in self.height_class]


def _check_markers(markers: np.ndarray, source: str) -> np.ndarray:
  try:
    markers = np.asarray(markers, dtype=np.float64)
  except (TypeError, ValueError) as err:
    raise ValueError(f"{source}: a stick trajectory must hold numbers t, x, y, z ({err})") from err
  if markers.ndim != 2 or markers.shape[1] != 4 or len(markers) < 2:
    raise ValueError(f"{source}: a stick trajectory must be [N >= 2, 4] (t, x, y, z), got {markers.shape}")
  if not np.all(np.isfinite(markers)):
    raise ValueError(f"{source}: the stick trajectory has non-finite values")
  if np.any(np.diff(markers[:, 0]) <= 0):
    raise ValueError(f"{source}: column t must be strictly increasing (seconds)")
  return markers


def _read_csv(path: Path) -> np.ndarray:
  try:
    text = path.read_text()
  except UnicodeDecodeError as err:
    raise ValueError(f"{path}: not a text CSV file ({err.reason} at byte {err.start})") from err
  lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
  if not lines:
    raise ValueError(f"{path}: empty stick trajectory file")
  first = [c.strip().lower() for c in lines[0].split(",")]
  order = list(range(4))
  if not _is_number(first[0]):
    missing = [c for c in MARKER_COLUMNS if c not in first]
    if missing:
      raise ValueError(f"{path}: the header {first} lacks column(s) {missing}; expected t, x, y, z")
    order, lines = [first.index(c) for c in MARKER_COLUMNS], lines[1:]
  try:
    rows = [[float(row.split(",")[i]) for i in order] for row in lines]
  except (ValueError, IndexError) as err:
    raise ValueError(f"{path}: every row needs the numbers t, x, y, z ({err})") from err
  return np.asarray(rows)


def _is_number(text: str) -> bool:
  try:
    float(text)
  except ValueError:
    return False
  return True


def load_marker_trajectory(path: str | Path, force: bool = False) -> np.ndarray:
  """Reads a stick marker trajectory [N, 4] (t s, x m, y m, z m) from CSV, .npy or .npz (module docstring)
  and checks its time stamps, speeds and heights (vqloco.validate.stick; ``force`` accepts implausible ones).

  Raises:
    FileNotFoundError: no such file.
    ValueError: unknown suffix, an unreadable file, missing columns or keys, wrong shape, non-finite values,
      t not increasing, or implausible values.
  """
  path = Path(path)
  if path.is_dir():
    raise IsADirectoryError(f"stick trajectory {path} is a directory, expected a .csv, .npy or .npz file")
  if not path.is_file():
    raise FileNotFoundError(f"stick trajectory file not found: {path}")
  suffix = path.suffix.lower()
  if suffix == ".csv":
    markers = _read_csv(path)
  elif suffix == ".npy":
    markers = npz_lib.read_npy(path, "stick trajectory")
  elif suffix == ".npz":
    data = npz_lib.read_npz(path, "stick trajectory")
    if "markers" in data:
      markers = data["markers"]
    elif all(c in data for c in MARKER_COLUMNS):
      columns = [np.ravel(data[c]) for c in MARKER_COLUMNS]
      if len({len(c) for c in columns}) > 1:
        raise ValueError(f"{path}: arrays t, x, y, z have different lengths {[len(c) for c in columns]}")
      markers = np.stack(columns, axis=-1)
    else:
      raise ValueError(f"{path}: expected an array 'markers' [N, 4] or arrays t, x, y, z; has {sorted(data)}")
  else:
    raise ValueError(f"{path}: unknown stick trajectory format {suffix!r}; expected .csv, .npy or .npz")
  markers = _check_markers(markers, str(path))
  stick_checks.check_markers(markers, str(path), force)
  return markers


def scripted_markers(
    name: str, rate_hz: float = 120.0, noise_std: float = 0.0, seed: int = 0
) -> np.ndarray:
  """The marker trajectory [N, 4] (t, x, y, z) of a built-in path (:data:`SCRIPTED_PATHS`), sampled at
  ``rate_hz`` (a motion-capture rate) with optional Gaussian position noise of ``noise_std`` m.

  Raises:
    ValueError: unknown ``name``.
  """
  if name not in _SCRIPTS:
    raise ValueError(f"unknown scripted stick path {name!r}; expected one of {SCRIPTED_PATHS}")
  way = np.asarray(_SCRIPTS[name], dtype=np.float64)
  t = np.arange(0.0, way[-1, 0] + 0.5 / rate_hz, 1.0 / rate_hz)
  xyz = np.stack([np.interp(t, way[:, 0], way[:, i]) for i in (1, 2, 3)], axis=-1)
  if noise_std > 0:
    xyz = xyz + np.random.default_rng(seed).normal(0.0, noise_std, xyz.shape)
  return np.concatenate([t[:, None], xyz], axis=-1)


def resample_markers(markers: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
  """(times [T] s, positions [T, 3] m): the trajectory [N, 4] linearly resampled every ``dt`` s."""
  markers = _check_markers(markers, "stick trajectory")
  t = markers[:, 0]
  times = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
  return times, np.stack([np.interp(times, t, markers[:, i]) for i in (1, 2, 3)], axis=-1)


def estimate_velocity(positions: np.ndarray, dt: float, smoothing_s: float) -> np.ndarray:
  """[T, 2] horizontal velocity (m/s) of positions [T, 3] sampled every ``dt`` s: central differences,
  then a centred moving average over ``smoothing_s`` (edges padded with the end values)."""
  velocity = np.gradient(positions[:, :2], dt, axis=0)
  width = max(1, int(round(smoothing_s / dt)) | 1)  # odd, so the average stays centred
  if width == 1:
    return velocity
  padded = np.pad(velocity, ((width // 2, width // 2), (0, 0)), mode="edge")
  kernel = np.ones(width) / width
  return np.stack([np.convolve(padded[:, i], kernel, mode="valid") for i in range(2)], axis=-1)


def compute_direction_speed(
    velocity: np.ndarray, max_speed: float, min_speed: float, initial_direction: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
  """(direction [T] rad in [0, 2π), speed [T] m/s) of velocities [T, 2]: speed clipped to ``max_speed``;
  below ``min_speed`` the speed is 0 and the previous direction is held (``initial_direction`` at first)."""
  speed = np.linalg.norm(velocity, axis=-1)
  moving = speed >= max(min_speed, 1e-9)
  raw = np.mod(np.arctan2(velocity[:, 1], velocity[:, 0]), 2.0 * math.pi)
  # Index of the latest moving step at or before each step (-1 before the first).
  last = np.maximum.accumulate(np.where(moving, np.arange(len(speed)), -1))
  held = np.where(last >= 0, raw[np.maximum(last, 0)], np.mod(initial_direction, 2.0 * math.pi))
  return held, np.where(moving, np.minimum(speed, max_speed), 0.0)


def classify_heights(
    z: np.ndarray, boundaries: tuple[float, ...], hysteresis: float, initial: int | None = None
) -> np.ndarray:
  """[T] int height class of stick heights z [T] m by a multi-level Schmitt trigger (module docstring).

  Args:
    z: stick heights, m.
    boundaries: ascending class boundaries, m (K − 1 of them for K classes).
    hysteresis: half-width of the dead band around each boundary, m.
    initial: the class before the first sample (default: z[0]'s class by the plain boundaries).
  """
  bounds = np.asarray(boundaries, dtype=np.float64)
  current = int(np.searchsorted(bounds, z[0])) if initial is None else int(initial)
  classes = np.empty(len(z), dtype=np.int32)
  for i, height in enumerate(np.asarray(z, dtype=np.float64)):
    while current < len(bounds) and height > bounds[current] + hysteresis:
      current += 1
    while current > 0 and height < bounds[current - 1] - hysteresis:
      current -= 1
    classes[i] = current
  return classes


def stick_commands(markers: np.ndarray, config: StickConfig | None = None) -> StickCommand:
  """Per-control-step targets from a stick trajectory [N, 4] (t s, x, y, z m); see the module docstring."""
  config = config or StickConfig()
  times, positions = resample_markers(markers, config.control_dt)
  velocity = estimate_velocity(positions, config.control_dt, config.smoothing_s)
  direction, speed = compute_direction_speed(
      velocity, config.max_speed, config.min_speed, config.initial_direction
  )
  height_class = classify_heights(positions[:, 2], config.height_boundaries, config.hysteresis)
  return StickCommand(
      time=times, stick_position=positions, velocity=velocity, direction=direction, speed=speed,
      height_class=height_class, height=np.asarray(config.target_heights, np.float64)[height_class],
  )


def load_stick_commands(
    source: str | Path, config: StickConfig | None = None, force: bool = False
) -> StickCommand:
  """Targets from a scripted path name (:data:`SCRIPTED_PATHS`) or a marker file path (``force``: accept
  an implausible one, :func:`load_marker_trajectory`)."""
  if str(source) in _SCRIPTS:
    return stick_commands(scripted_markers(str(source)), config)
  if not Path(source).exists():
    raise FileNotFoundError(f"stick path {str(source)!r} is neither a scripted path {list(SCRIPTED_PATHS)} nor an "
                            "existing marker file")
  return stick_commands(load_marker_trajectory(source, force), config)
