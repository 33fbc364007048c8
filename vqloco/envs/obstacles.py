"""Jump obstacles (paper Sec. II-B) and cheap geometric contact tests of the robot's geoms.

Under every jump apex of a clip stands a box, 0.02 m along the path × 0.5 m across it × 0.2 m high (the
paper's size), on the ground below the reference root at the apex and turned with the reference heading
there. The obstacles are not physical contact pairs: :func:`robot_touches_obstacles` tests the robot's trunk,
thigh and calf boxes (separating-axis test, exact for boxes) and foot spheres (closest point, exact) against
them, from MJX's ``geom_xpos`` / ``geom_xmat``. :func:`boxes_touch_ground` is the fall test: the lowest
corner of a box at or below ``eps`` above the flat ground (z = 0); :func:`reference_box_heights` gives the
same heights for every frame of a motion library (the env tolerates contacts the reference makes itself).

Placement: :func:`make_apex_table` packs per-clip apex times; :func:`make_obstacle_table` places every clip's
boxes once (non-looping clips); :func:`place_clip_obstacles` places them per cycle for looping clips.

Conventions: a box is (centre [3] m, rotation [3, 3] whose columns are the box axes in world, half-sizes
[3] m), MuJoCo's box geom. Obstacle axes: x along the heading at the apex, y across, z up.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from vqloco import robot as robot_lib
from vqloco.motion import kinematics as kin
from vqloco.motion.clip import MotionLibrary
from vqloco.motion.sampling import sample_reference

_NEXT = np.array([1, 2, 0])  # (i + 1) % 3
_PREV = np.array([2, 0, 1])  # (i + 2) % 3


@dataclasses.dataclass(frozen=True)
class ObstacleConfig:
  """Jump obstacle settings.

  Attributes:
    enabled: place obstacles (and end episodes that touch them).
    size: full box size (along the path, across it, height), m; the paper's 0.02 × 0.5 × 0.2.
    active_window_s: an obstacle ends episodes only within this long of its apex time, s (None: always).
      A standing jump's robot stands where its obstacle is before and after the jump: with an always-on
      obstacle every built-in ``jump_standing`` episode ended at its first step (measured). 0.25 s covers
      the flight of the built-in jumps (0.22 s from take-off to apex).
  """

  enabled: bool = True
  size: tuple[float, float, float] = (0.02, 0.5, 0.2)
  active_window_s: float | None = 0.25

  def __post_init__(self):
    if len(self.size) != 3 or not all(s > 0 for s in self.size):
      raise ValueError(f"ObstacleConfig.size must be 3 positive lengths (m), got {self.size!r}")
    if self.active_window_s is not None and not self.active_window_s > 0:
      raise ValueError(f"ObstacleConfig.active_window_s must be None or > 0 s, got {self.active_window_s!r}")

  @property
  def half_size(self) -> np.ndarray:
    """[3] half-sizes, m."""
    return 0.5 * np.asarray(self.size, dtype=np.float32)


@struct.dataclass
class Obstacles:
  """A fixed number K of obstacle slots (unused slots are invalid).

  Attributes:
    center: [..., K, 3] box centres, world, m (z = half the height: the box stands on the ground).
    yaw: [..., K] heading of each box about world z, rad.
    valid: [..., K] bool, whether the slot holds an obstacle.
    half_size: [..., 3] half-sizes (along, across, height), m.
  """

  center: jnp.ndarray
  yaw: jnp.ndarray
  valid: jnp.ndarray
  half_size: jnp.ndarray

  @property
  def rotation(self) -> jnp.ndarray:
    """[..., K, 3, 3] box rotations (yaw about z)."""
    return yaw_matrix(self.yaw)


def yaw_matrix(yaw: jnp.ndarray) -> jnp.ndarray:
  """[..., 3, 3] rotation about +z by ``yaw`` [...] rad."""
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  zero, one = jnp.zeros_like(c), jnp.ones_like(c)
  rows = [jnp.stack([c, -s, zero], -1), jnp.stack([s, c, zero], -1), jnp.stack([zero, zero, one], -1)]
  return jnp.stack(rows, axis=-2)


@struct.dataclass
class ApexTable:
  """Jump apex times of every clip, padded to K slots.

  Attributes:
    time: [C, K] apex times since the clip start, s (0 in unused slots).
    valid: [C, K] bool, whether the slot holds an apex.
  """

  time: jnp.ndarray
  valid: jnp.ndarray

  @property
  def num_slots(self) -> int:
    return int(self.time.shape[-1])


def make_apex_table(
    apex_frames: Sequence[np.ndarray], fps: Sequence[float], num_slots: int | None = None
) -> ApexTable:
  """Packs per-clip apex frame indices (vqloco.motion.labels.detect_jump_apexes) into an :class:`ApexTable`.

  Args:
    apex_frames: per clip, [n_c] frame indices of its jump apexes.
    fps: per clip, frames per second.
    num_slots: slots per clip (default: the largest n_c, at least 1).

  Raises:
    ValueError: mismatched lengths, or a clip with more apexes than ``num_slots``.
  """
  if len(apex_frames) != len(fps):
    raise ValueError(f"{len(apex_frames)} apex lists but {len(fps)} clip frame rates")
  frames = [np.asarray(f, dtype=np.float64).reshape(-1) for f in apex_frames]
  counts = [len(f) for f in frames]
  slots = max([1] + counts) if num_slots is None else num_slots
  if max([0] + counts) > slots:
    raise ValueError(f"a clip has {max(counts)} jump apexes but only {slots} obstacle slots")
  time = np.zeros((len(frames), slots), np.float32)
  valid = np.zeros((len(frames), slots), bool)
  for c, f in enumerate(frames):
    time[c, : len(f)] = f / float(fps[c])
    valid[c, : len(f)] = True
  return ApexTable(time=jnp.asarray(time), valid=jnp.asarray(valid))


def place_obstacles(
    apex_root_pos: jnp.ndarray, apex_root_quat: jnp.ndarray, valid: jnp.ndarray, config: ObstacleConfig
) -> Obstacles:
  """Boxes on the ground under reference apexes, turned with the reference heading there.

  Args:
    apex_root_pos: [..., K, 3] reference root positions at the apexes, m.
    apex_root_quat: [..., K, 4] reference root orientations there.
    valid: [..., K] bool.
    config: box size; ``enabled=False`` marks every slot invalid.
  """
  half = jnp.asarray(config.half_size)
  center = jnp.concatenate(
      [apex_root_pos[..., :2], jnp.broadcast_to(half[2], apex_root_pos.shape[:-1] + (1,))], axis=-1
  )
  return Obstacles(
      center=center,
      yaw=kin.yaw_of_quat(apex_root_quat),
      valid=jnp.logical_and(valid, config.enabled),
      half_size=jnp.broadcast_to(half, apex_root_pos.shape[:-2] + (3,)),
  )


def boxes_overlap(
    c1: jnp.ndarray,
    r1: jnp.ndarray,
    h1: jnp.ndarray,
    c2: jnp.ndarray,
    r2: jnp.ndarray,
    h2: jnp.ndarray,
    eps: float = 1e-6,
) -> jnp.ndarray:
  """Whether two oriented boxes overlap (touching counts), by the separating-axis theorem (15 axes).

  Args:
    c1, c2: [..., 3] centres, m.
    r1, r2: [..., 3, 3] rotations (columns = box axes in world).
    h1, h2: [..., 3] half-sizes, m.
    eps: added to |R| against round-off when edges are nearly parallel (Ericson, RTCD §4.4).

  Returns:
    bool [...].
  """
  rot = jnp.einsum("...ki,...kj->...ij", r1, r2)  # R_ij = a_i · b_j
  t = jnp.einsum("...ki,...k->...i", r1, c2 - c1)  # c2 - c1 in box-1 coordinates
  abs_rot = jnp.abs(rot) + eps
  h1c, h2r = h1[..., :, None], h2[..., None, :]
  sep_a = jnp.abs(t) > h1 + jnp.sum(abs_rot * h2r, axis=-1)
  sep_b = jnp.abs(jnp.einsum("...i,...ij->...j", t, rot)) > jnp.sum(abs_rot * h1c, axis=-2) + h2
  ra = h1[..., _NEXT, None] * abs_rot[..., _PREV, :] + h1[..., _PREV, None] * abs_rot[..., _NEXT, :]
  rb = h2[..., None, _NEXT] * abs_rot[..., :, _PREV] + h2[..., None, _PREV] * abs_rot[..., :, _NEXT]
  dist = jnp.abs(t[..., _PREV, None] * rot[..., _NEXT, :] - t[..., _NEXT, None] * rot[..., _PREV, :])
  sep_edge = dist > ra + rb
  separated = jnp.any(sep_a, -1) | jnp.any(sep_b, -1) | jnp.any(sep_edge, (-2, -1))
  return ~separated


def sphere_box_overlap(
    p: jnp.ndarray, radius: jnp.ndarray, c: jnp.ndarray, r: jnp.ndarray, h: jnp.ndarray
) -> jnp.ndarray:
  """Whether a sphere (centre p [..., 3], radius [...]) touches an oriented box (c, r, h) -> bool [...]."""
  local = jnp.einsum("...ki,...k->...i", r, p - c)
  gap = local - jnp.clip(local, -h, h)
  return jnp.sum(gap * gap, axis=-1) <= jnp.square(radius)


def box_lowest_z(c: jnp.ndarray, r: jnp.ndarray, h: jnp.ndarray) -> jnp.ndarray:
  """World z [...] of the lowest corner of oriented boxes (c [..., 3], r [..., 3, 3], h [..., 3]), m."""
  return c[..., 2] - jnp.sum(jnp.abs(r[..., 2, :]) * h, axis=-1)


def boxes_touch_ground(
    c: jnp.ndarray, r: jnp.ndarray, h: jnp.ndarray, eps: float
) -> jnp.ndarray:
  """bool [...]: the lowest corner of each box is at or below ``eps`` m above the ground z = 0."""
  return box_lowest_z(c, r, h) <= eps


def robot_touches_obstacles(
    box_center: jnp.ndarray,
    box_rot: jnp.ndarray,
    box_half: jnp.ndarray,
    sphere_center: jnp.ndarray,
    sphere_radius: jnp.ndarray,
    obstacles: Obstacles,
) -> jnp.ndarray:
  """Whether any robot geom touches any valid obstacle (one env; vmap for a batch).

  Args:
    box_center: [N, 3] robot box geom centres (geom_xpos), m.
    box_rot: [N, 3, 3] their rotations (geom_xmat).
    box_half: [N, 3] their half-sizes (geom_size), m.
    sphere_center: [M, 3] foot sphere centres, m.
    sphere_radius: [M] foot radii, m.
    obstacles: K slots, center [K, 3], yaw [K], valid [K], half_size [3].

  Returns:
    bool [].
  """
  oc, orot, valid = obstacles.center, obstacles.rotation, obstacles.valid
  oh = jnp.broadcast_to(obstacles.half_size, oc.shape)
  box_hit = boxes_overlap(
      box_center[:, None], box_rot[:, None], box_half[:, None], oc[None], orot[None], oh[None]
  )
  sphere_hit = sphere_box_overlap(
      sphere_center[:, None], sphere_radius[:, None], oc[None], orot[None], oh[None]
  )
  return jnp.any(box_hit & valid[None]) | jnp.any(sphere_hit & valid[None])


def reference_box_heights(
    lib: MotionLibrary, robot: robot_lib.RobotModel, geom_ids: np.ndarray
) -> np.ndarray:
  """Lowest-corner heights of box geoms at every library frame, by MuJoCo C kinematics.

  Args:
    lib: the motion library (frames [N]).
    robot: the robot (its model and qpos addresses).
    geom_ids: [G] box geom ids.

  Returns:
    [N, G] lowest-corner z of each box, m.
  """
  model, data = robot.model, mujoco.MjData(robot.model)
  root_pos, root_quat, joint_pos = (np.asarray(x) for x in (lib.root_pos, lib.root_quat, lib.joint_pos))
  r, num = robot.root_qpos_adr, lib.total_frames
  pos, rot = np.zeros((num, len(geom_ids), 3)), np.zeros((num, len(geom_ids), 3, 3))
  qpos = robot.home_qpos.copy()
  for i in range(num):
    qpos[r : r + 3], qpos[r + 3 : r + 7], qpos[robot.joint_qpos_adr] = root_pos[i], root_quat[i], joint_pos[i]
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    pos[i], rot[i] = data.geom_xpos[geom_ids], data.geom_xmat[geom_ids].reshape(-1, 3, 3)
  return pos[..., 2] - np.sum(np.abs(rot[..., 2, :]) * model.geom_size[geom_ids], axis=-1)


def make_obstacle_table(
    lib: MotionLibrary, apexes: ApexTable, config: ObstacleConfig
) -> Obstacles | None:
  """Every clip's obstacles [C, K], placed once, when no looping clip has an apex; else None (looping
  clips need :func:`place_clip_obstacles` per step)."""
  has_apex = np.any(np.asarray(apexes.valid), axis=1)
  if np.any(has_apex & np.asarray(lib.loop)):
    return None
  clip_ids = jnp.broadcast_to(jnp.arange(lib.num_clips)[:, None], apexes.time.shape)
  ref = sample_reference(lib, clip_ids, apexes.time)
  return place_obstacles(ref.root_pos, ref.root_quat, apexes.valid, config)


def clip_obstacle_times(
    lib: MotionLibrary, apexes: ApexTable, clip_id: jnp.ndarray, clip_time: jnp.ndarray
) -> jnp.ndarray:
  """[3K] apex times (clip time, s) of the slots of :func:`place_clip_obstacles`: the previous, current and
  next cycle's apexes of a looping clip; cycle 0 (repeated) for a non-looping one."""
  loop, duration = lib.loop[clip_id], lib.duration[clip_id]
  cycle = jnp.where(loop, jnp.floor(clip_time / duration), 0.0)
  shift = jnp.array([0.0, -1.0, 1.0])[:, None]
  return (apexes.time[clip_id][None] + (cycle + shift) * duration).reshape(-1)


def place_clip_obstacles(
    lib: MotionLibrary,
    apexes: ApexTable,
    clip_id: jnp.ndarray,
    clip_time: jnp.ndarray,
    config: ObstacleConfig,
) -> Obstacles:
  """Obstacles [3K] of the previous, current and next cycle of clip ``clip_id`` at ``clip_time``.

  Cycle k's apex is the reference at apex time + k·duration, so vqloco.motion.sampling's cycle transform
  moves the obstacles with a looping motion; non-looping clips use cycle 0 only.
  """
  k = apexes.num_slots
  times = clip_obstacle_times(lib, apexes, clip_id, clip_time).reshape(3, k)
  shift = jnp.array([0.0, -1.0, 1.0])[:, None]
  valid = apexes.valid[clip_id][None] & (lib.loop[clip_id] | (shift == 0.0))
  ref = sample_reference(lib, clip_id, times)
  return place_obstacles(
      ref.root_pos.reshape(3 * k, 3), ref.root_quat.reshape(3 * k, 4), valid.reshape(3 * k), config
  )
