"""The exported policy's observation layout: ordered, named slices with units and frames (policy.json).

A policy input vector is, oldest first (the training env's layout, vqloco.envs.observations and
vqloco.envs.gait_activation; tests/deploy checks both the sizes and the values against them):

* three proprio states at t−2, t−1, t, each q [12] rad, q̇ [12] rad/s (joint order of policy.json),
  root angular velocity [3] rad/s in the body frame, unit gravity direction [3] in the body frame;
* the policy's own previous actions at t−3, t−2, t−1 [3×12], in policy units (before the action scale);
* stage 1: the reference at t + each future offset, each its joint angles [12] rad, its root position minus
  the robot's [3] m in the robot's heading frame (x forward, y left, z up), its root orientation relative to
  the robot's heading as the first two columns of the rotation matrix [6], column-major;
* stage 2: the command context sᶜ [6]: the root's horizontal velocity in the heading frame [2] m/s, the root
  height [1] m, the target horizontal velocity in the heading frame [2] m/s, the target height [1] m.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Sequence

NUM_JOINTS = 12
HISTORY_STEPS = 3
CONTEXT_SIZE = 6

# (name, size, units, frame, meaning) of each part of one proprio state, future target and the context.
PROPRIO_FIELDS: tuple[tuple[str, int, str, str, str], ...] = (
    ("q", NUM_JOINTS, "rad", "joint", "joint angles"),
    ("qd", NUM_JOINTS, "rad/s", "joint", "joint velocities"),
    ("ang_vel", 3, "rad/s", "body", "root angular velocity (MuJoCo free-joint qvel[3:6])"),
    ("gravity", 3, "1", "body", "unit gravity direction; (0, 0, -1) when upright"),
)
FUTURE_FIELDS: tuple[tuple[str, int, str, str, str], ...] = (
    ("q", NUM_JOINTS, "rad", "joint", "reference joint angles"),
    ("position", 3, "m", "heading", "reference root position minus the robot's"),
    ("rotation_6d", 6, "1", "heading",
     "first two columns of R_heading(robot)^T R_ref, column-major (r00, r10, r20, r01, r11, r21)"),
)
CONTEXT_FIELDS: tuple[tuple[str, int, str, str, str], ...] = (
    ("velocity", 2, "m/s", "heading", "root horizontal linear velocity"),
    ("height", 1, "m", "world", "root height above the floor"),
    ("target_velocity", 2, "m/s", "heading", "target speed times (cos, sin) of target direction minus heading"),
    ("target_height", 1, "m", "world", "target root height (sit 0.1, walk/run 0.3, jump 0.5)"),
)
PROPRIO_STATE_SIZE = sum(f[1] for f in PROPRIO_FIELDS)
FUTURE_TARGET_SIZE = sum(f[1] for f in FUTURE_FIELDS)
PROPRIO_SIZE = HISTORY_STEPS * (PROPRIO_STATE_SIZE + NUM_JOINTS)


@dataclasses.dataclass(frozen=True)
class ObservationSlice:
  """One named part of the policy input: ``obs[..., start:stop]``.

  Attributes:
    name: e.g. ``proprio[t-2].q``, ``action[t-1]``, ``future[0.3s].position``, ``context.height``.
    start, stop: the slice.
    units: ``rad``, ``rad/s``, ``m``, ``m/s`` or ``1``.
    frame: ``joint`` (policy.json joint order), ``body``, ``heading`` (yaw-only robot frame), ``world`` or
      ``policy`` (policy units).
    meaning: what the values are.
  """

  name: str
  start: int
  stop: int
  units: str
  frame: str
  meaning: str

  def to_dict(self) -> dict[str, Any]:
    return dataclasses.asdict(self)

  @classmethod
  def from_dict(cls, values: Mapping[str, Any], where: str) -> "ObservationSlice":
    names = [f.name for f in dataclasses.fields(cls)]
    missing = [k for k in names if k not in values]
    if missing:
      raise ValueError(f"{where}: observation slice misses field(s) {missing}")
    item = cls(**{k: values[k] for k in names})
    if not 0 <= item.start < item.stop:
      raise ValueError(f"{where}: observation slice {item.name!r} has start {item.start}, stop {item.stop}")
    return item


def _append(out: list[ObservationSlice], prefix: str, fields) -> None:
  for name, size, units, frame, meaning in fields:
    start = out[-1].stop if out else 0
    out.append(ObservationSlice(f"{prefix}.{name}", start, start + size, units, frame, meaning))


def proprio_layout() -> list[ObservationSlice]:
  """The [126] proprio part: three proprio states then three previous actions."""
  out: list[ObservationSlice] = []
  for k in range(HISTORY_STEPS):
    _append(out, f"proprio[t-{HISTORY_STEPS - 1 - k}]".replace("[t-0]", "[t]"), PROPRIO_FIELDS)
  for k in range(HISTORY_STEPS):
    start = out[-1].stop
    out.append(ObservationSlice(f"action[t-{HISTORY_STEPS - k}]", start, start + NUM_JOINTS, "policy",
                                "policy", "the policy's own output of that control step"))
  return out


def stage1_layout(future_offsets_s: Sequence[float]) -> tuple[ObservationSlice, ...]:
  """Proprio [126] ⊕ one future target [21] per offset (seconds ahead, nearest first)."""
  out = proprio_layout()
  for offset in future_offsets_s:
    _append(out, f"future[{float(offset):g}s]", FUTURE_FIELDS)
  return tuple(out)


def stage2_layout() -> tuple[ObservationSlice, ...]:
  """Proprio [126] ⊕ the command context [6]."""
  out = proprio_layout()
  _append(out, "context", CONTEXT_FIELDS)
  return tuple(out)


def check_contiguous(slices: Sequence[ObservationSlice], size: int, where: str) -> None:
  """Raises ValueError unless ``slices`` tile [0, size) in order."""
  stop = 0
  for item in slices:
    if item.start != stop:
      raise ValueError(f"{where}: observation slice {item.name!r} starts at {item.start}, expected {stop}")
    stop = item.stop
  if stop != size:
    raise ValueError(f"{where}: observation slices cover {stop} values, the policy input has {size}")
