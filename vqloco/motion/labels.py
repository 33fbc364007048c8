"""Automatic frame-level gait labels, jump apexes and clip statistics.

The paper labels gaits by hand; files without labels get rule-based ones here (:class:`GaitLabelConfig`):

1. horizontal root speed and yaw rate by central differences, smoothed by a centred moving average;
2. per frame: ``sit`` when the root is low and slow, ``stand`` when slow and not turning, else ``walk`` or
   ``run`` by speed;
3. segments shorter than ``min_segment_s`` are merged into their longer neighbour (no flicker);
4. ``jump`` overrides the ballistic window around every jump apex: the frames around the apex whose root
   height stays above ``jump_window_height``, padded by ``jump_pad_s`` for take-off push and landing.

Jump apexes follow the lifelike source's obstacle rule (``utils/obstacle.py``): root-height peaks above
0.5 m at least 1 s apart, i.e. ``scipy.signal.find_peaks(z, height=0.5, distance=fps)``, reimplemented in
NumPy by :func:`find_height_peaks`.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from vqloco.motion import kinematics as kin
from vqloco.motion import gaits
from vqloco.motion.clip import MotionClip
from vqloco.motion.gaits import GAITS, JUMP, RUN, SIT, STAND, WALK  # noqa: F401  (re-exported)


@dataclasses.dataclass(frozen=True)
class GaitLabelConfig:
  """Thresholds of the automatic gait labels (units in the names: m, s, m/s, rad/s).

  Attributes:
    smooth_s: width of the moving average applied to speed and yaw rate, s.
    stand_speed: horizontal root speed below which a frame is standing, m/s.
    stand_yaw_rate: |yaw rate| above which a slow frame is turning on the spot (``walk``), rad/s.
    run_speed: speed from which a frame is running rather than walking, m/s (dog walk→trot/gallop).
    sit_height: root height below which a slow frame is sitting, m (standing is 0.30–0.34 m).
    sit_speed: speed below which a low frame counts as sitting, m/s.
    min_segment_s: shortest non-jump segment kept; shorter ones merge into their longer neighbour, s.
    jump_apex_height: root-height peaks above this are jump apexes, m.
    jump_apex_spacing_s: minimum time between two apexes, s.
    jump_window_height: around an apex, frames with root height above this are airborne, m.
    jump_pad_s: frames added to each side of the airborne window (push-off, landing), s.
  """

  smooth_s: float = 0.25
  stand_speed: float = 0.25
  stand_yaw_rate: float = 0.5
  run_speed: float = 1.6
  sit_height: float = gaits.SIT_BELOW
  sit_speed: float = 0.5
  min_segment_s: float = 0.3
  jump_apex_height: float = 0.5
  jump_apex_spacing_s: float = 1.0
  jump_window_height: float = gaits.JUMP_ABOVE
  jump_pad_s: float = 0.1

  def __post_init__(self):
    for field in dataclasses.fields(self):
      value = getattr(self, field.name)
      if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"GaitLabelConfig.{field.name} must be finite and >= 0, got {value!r}")


# ------------------------------------------------------------------------------------------- signals


def _smooth(x: np.ndarray, width: int, loop: bool) -> np.ndarray:
  """Centred moving average of [T] ``x`` over ``width`` frames (edges padded, or wrapped for loops)."""
  if width <= 1:
    return x
  left = width // 2
  padded = np.pad(x, (left, width - 1 - left), mode="wrap" if loop else "edge")
  return np.convolve(padded, np.ones(width) / width, mode="valid")


def compute_root_speed(clip: MotionClip) -> tuple[np.ndarray, np.ndarray]:
  """(horizontal root speed [T] m/s, yaw rate [T] rad/s) by central differences (one-sided at the ends)."""
  xy = clip.root_pos[:, :2]
  yaw = np.unwrap(kin.np_yaw_of_quat(clip.root_quat))
  vel = np.gradient(xy, axis=0) * clip.fps
  return np.linalg.norm(vel, axis=1), np.gradient(yaw) * clip.fps


def find_height_peaks(heights: np.ndarray, min_height: float, min_distance: int) -> np.ndarray:
  """Indices of local maxima of [T] ``heights`` above ``min_height``, at least ``min_distance`` frames
  apart (higher peaks win), as ``scipy.signal.find_peaks(heights, height=..., distance=...)``.

  A flat top counts once, at its middle sample; the first and last samples are never peaks.
  """
  h = np.asarray(heights, dtype=np.float64)
  peaks = []
  i = 1
  while i < len(h) - 1:
    if h[i - 1] < h[i]:
      j = i
      while j + 1 < len(h) - 1 and h[j + 1] == h[i]:
        j += 1
      if h[j + 1] < h[i]:
        peaks.append((i + j) // 2)
      i = j
    i += 1
  peaks = np.array([p for p in peaks if h[p] >= min_height], dtype=np.int64)
  keep = np.ones(len(peaks), dtype=bool)
  for k in np.argsort(h[peaks], kind="stable")[::-1]:
    if keep[k]:
      close = np.abs(peaks - peaks[k]) < max(int(np.ceil(min_distance)), 1)
      keep[close] = False
      keep[k] = True
  return peaks[keep]


JUMP_APEX_MIN_HEIGHT_M, JUMP_APEX_SPACING_S = 0.5, 1.0  # the lifelike obstacle rule


def jump_apex_frames(root_height: np.ndarray, fps: float, min_height: float = JUMP_APEX_MIN_HEIGHT_M,
                     min_spacing_s: float = JUMP_APEX_SPACING_S) -> np.ndarray:
  """Frame indices of jump apexes in [T] root heights (m) at ``fps``: peaks above ``min_height`` m spaced at
  least ``min_spacing_s`` s apart (the lifelike obstacle rule)."""
  return find_height_peaks(root_height, min_height, int(round(min_spacing_s * fps)))


def detect_jump_apexes(clip: MotionClip, min_height: float = JUMP_APEX_MIN_HEIGHT_M,
                       min_spacing_s: float = JUMP_APEX_SPACING_S) -> np.ndarray:
  """Frame indices of the clip's jump apexes (:func:`jump_apex_frames` of its root heights)."""
  return jump_apex_frames(clip.root_pos[:, 2], clip.fps, min_height, min_spacing_s)



APEX_HALF_WINDOW_S = 0.3  # a simulated jump's peak is looked for within this much of the reference apex


def apex_errors(
    ref_height: np.ndarray, sim_height: np.ndarray, alive: np.ndarray, apex_steps: Sequence[int],
    half_window: int,
) -> list[dict[str, float]]:
  """Per reference jump apex (paper Fig. 6): the reference apex and the simulated peak height within
  ±``half_window`` steps ([T] arrays of one episode, m). A window the episode did not live through has a
  NaN peak and error; apexes at or after the episode's last step are left out."""
  rows = []
  for step in apex_steps:
    lo, hi = max(0, step - half_window), min(len(sim_height), step + half_window + 1)
    if step >= len(sim_height):
      continue
    lived = bool(np.all(alive[lo:hi]))
    peak = float(np.max(sim_height[lo:hi])) if lived else float("nan")
    rows.append({"step": int(step), "ref_apex_m": float(ref_height[step]), "sim_peak_m": peak,
                 "abs_error_m": abs(peak - float(ref_height[step])) if lived else float("nan")})
  return rows


# ------------------------------------------------------------------------------------------- labels


def _segments(labels: np.ndarray) -> list[list[int]]:
  """[[start, stop, label], ...] runs of equal labels."""
  edges = np.flatnonzero(np.diff(labels)) + 1
  starts, stops = np.r_[0, edges], np.r_[edges, len(labels)]
  return [[int(a), int(b), int(labels[a])] for a, b in zip(starts, stops)]


def merge_short_segments(labels: np.ndarray, min_frames: int) -> np.ndarray:
  """[T] labels with every run shorter than ``min_frames`` relabelled as its longer neighbour run
  (shortest runs first), so that no run but a whole-clip one is shorter than ``min_frames``."""
  segs = _segments(np.asarray(labels))
  while len(segs) > 1:
    lengths = [b - a for a, b, _ in segs]
    i = int(np.argmin(lengths))
    if lengths[i] >= min_frames:
      break
    left = lengths[i - 1] if i > 0 else -1
    right = lengths[i + 1] if i + 1 < len(segs) else -1
    segs[i][2] = segs[i - 1][2] if left >= right else segs[i + 1][2]
    out = np.concatenate([np.full(b - a, g) for a, b, g in segs])
    segs = _segments(out)
  return np.concatenate([np.full(b - a, g) for a, b, g in segs]).astype(np.int8)


def _jump_mask(clip: MotionClip, config: GaitLabelConfig) -> np.ndarray:
  z = clip.root_pos[:, 2]
  mask = np.zeros(clip.num_frames, dtype=bool)
  pad = int(round(config.jump_pad_s * clip.fps))
  for apex in detect_jump_apexes(clip, config.jump_apex_height, config.jump_apex_spacing_s):
    lo, hi = apex, apex
    while lo > 0 and z[lo - 1] > config.jump_window_height:
      lo -= 1
    while hi < len(z) - 1 and z[hi + 1] > config.jump_window_height:
      hi += 1
    mask[max(lo - pad, 0) : hi + pad + 1] = True
  return mask


def compute_gait_labels(clip: MotionClip, config: GaitLabelConfig | None = None) -> np.ndarray:
  """[T] int8 GAITS indices for every frame of ``clip`` by the rules of the module docstring."""
  config = config or GaitLabelConfig()
  width = max(int(round(config.smooth_s * clip.fps)), 1)
  speed, yaw_rate = compute_root_speed(clip)
  speed, yaw_rate = _smooth(speed, width, clip.loop), _smooth(yaw_rate, width, clip.loop)
  height = clip.root_pos[:, 2]
  labels = np.where(speed >= config.run_speed, RUN, WALK)
  labels = np.where((speed < config.stand_speed) & (np.abs(yaw_rate) < config.stand_yaw_rate), STAND, labels)
  labels = np.where((height < config.sit_height) & (speed < config.sit_speed), SIT, labels)
  labels = merge_short_segments(labels, int(round(config.min_segment_s * clip.fps)))
  return np.where(_jump_mask(clip, config), JUMP, labels).astype(np.int8)


def gait_names(gait: np.ndarray) -> list[str]:
  """[T] GAITS indices as names."""
  return [GAITS[int(g)] for g in gait]


def label_clip(clip: MotionClip, config: GaitLabelConfig | None = None) -> MotionClip:
  """The clip with its ``gait`` replaced by :func:`compute_gait_labels`."""
  return dataclasses.replace(clip, gait=compute_gait_labels(clip, config))


# ------------------------------------------------------------------------------------------- summaries


def gait_minutes(clips: Sequence[MotionClip]) -> dict[str, float]:
  """Minutes of data per gait over ``clips`` (each frame counts 1 / fps), every gait of GAITS listed."""
  seconds = np.zeros(len(GAITS))
  for clip in clips:
    seconds += np.bincount(clip.gait, minlength=len(GAITS))[: len(GAITS)] / clip.fps
  return {g: float(s / 60.0) for g, s in zip(GAITS, seconds)}


def clip_stats(clip: MotionClip) -> dict[str, object]:
  """Summary of one clip for ``vqloco motions info`` (plain JSON-able values; m, s, m/s, rad)."""
  speed, yaw_rate = compute_root_speed(clip)
  yaw = np.unwrap(kin.np_yaw_of_quat(clip.root_quat))
  z = clip.root_pos[:, 2]
  return {
      "name": clip.name,
      "source": clip.source,
      "fps": clip.fps,
      "num_frames": clip.num_frames,
      "duration_s": clip.duration,
      "loop": clip.loop,
      "speed_min": float(speed.min()),
      "speed_median": float(np.median(speed)),
      "speed_p95": float(np.percentile(speed, 95)),
      "speed_max": float(speed.max()),
      "yaw_rate_max_abs": float(np.abs(yaw_rate).max()),
      "joint_speed_max": float(np.abs(np.diff(clip.joint_pos, axis=0)).max() * clip.fps),
      "total_yaw_change_rad": float(yaw[-1] - yaw[0]),
      "height_min": float(z.min()),
      "height_median": float(np.median(z)),
      "height_max": float(z.max()),
      "num_jumps": int(len(detect_jump_apexes(clip))),
      "gait_seconds": {g: float(m * 60.0) for g, m in gait_minutes([clip]).items()},
  }
