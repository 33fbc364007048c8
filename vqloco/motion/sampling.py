"""Reference state of a library clip at any continuous time, inside jit (MimicKit ``motion_lib`` style).

Between frames, positions and velocities are linearly interpolated and the root rotation is slerped.
Looping clips wrap in time; each completed cycle k moves the root by the clip's cycle transform applied k
times (horizontal displacement and heading change, see vqloco.motion.clip.compute_cycle_transform).
Non-looping clips clamp to their first/last frame outside [0, duration].

All functions broadcast over the leading dims of ``clip_id`` and ``time`` (or jax.vmap them).
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from vqloco.motion import kinematics as kin
from vqloco.motion.clip import MotionLibrary


@struct.dataclass
class ReferenceState:
  """Kinematic reference at one time (leading dims [...] of the query).

  Attributes:
    root_pos: [..., 3] world root position, m.
    root_quat: [..., 4] world root orientation (w, x, y, z).
    joint_pos: [..., J] joint angles, rad.
    joint_vel: [..., J] joint velocities, rad/s.
    root_lin_vel: [..., 3] world root linear velocity, m/s.
    root_ang_vel: [..., 3] world root angular velocity, rad/s.
    foot_pos: [..., 4, 3] world foot sphere centres, m.
    gait: [...] int32 index into vqloco.motion.GAITS (of the nearer frame).
  """

  root_pos: jnp.ndarray
  root_quat: jnp.ndarray
  joint_pos: jnp.ndarray
  joint_vel: jnp.ndarray
  root_lin_vel: jnp.ndarray
  root_ang_vel: jnp.ndarray
  foot_pos: jnp.ndarray
  gait: jnp.ndarray


def compute_frame_blend(
    lib: MotionLibrary, clip_id: jnp.ndarray, time: jnp.ndarray
) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray, jnp.ndarray]:
  """Frames around ``time`` and the completed-cycle count.

  Args:
    lib: the motion library.
    clip_id: [...] int clip index.
    time: [...] time since the clip start, s.

  Returns:
    (frame0 [...] and frame1 [...] flat frame indices, blend [...] in [0, 1], cycle [...] float count of
    completed cycles: floor(time / duration) for looping clips, 0 otherwise).
  """
  clip_id, time = jnp.broadcast_arrays(jnp.asarray(clip_id, jnp.int32), jnp.asarray(time, jnp.float32))
  num, fps, duration = lib.num_frames[clip_id], lib.fps[clip_id], lib.duration[clip_id]
  cycle = jnp.where(lib.loop[clip_id], jnp.floor(time / duration), 0.0)
  local = jnp.clip(time - cycle * duration, 0.0, duration)
  x = local * fps
  i0 = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, num - 2)
  blend = jnp.clip(x - i0, 0.0, 1.0)
  start = lib.start_idx[clip_id]
  return start + i0, start + i0 + 1, blend, cycle


def _cycle_shift(delta: jnp.ndarray, yaw: jnp.ndarray, cycle: jnp.ndarray) -> jnp.ndarray:
  """[..., 3] sum_{j<k} Rz(j yaw) delta for k = ``cycle`` (negative k: the inverse motion).

  Closed form of the geometric series: e^{i(k-1)θ/2} sin(kθ/2) / sin(θ/2), -> k as θ -> 0.
  """
  small = jnp.abs(yaw) < 1e-6
  half = 0.5 * jnp.where(small, 1.0, yaw)
  gain = jnp.where(small, cycle, jnp.sin(cycle * half) / jnp.sin(half))
  turn = jnp.where(small, 0.0, (cycle - 1.0) * half)
  c, s = jnp.cos(turn) * gain, jnp.sin(turn) * gain
  dx, dy = delta[..., 0], delta[..., 1]
  return jnp.stack([c * dx - s * dy, s * dx + c * dy, jnp.zeros_like(dx)], axis=-1)


def _rotate_z(yaw: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
  """Rotates [..., 3] vectors by ``yaw`` [...] rad about +z."""
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


def sample_reference(lib: MotionLibrary, clip_id: jnp.ndarray, time: jnp.ndarray) -> ReferenceState:
  """Interpolated reference state of clip ``clip_id`` [...] at ``time`` [...] s since its start."""
  f0, f1, blend, cycle = compute_frame_blend(lib, clip_id, time)
  clip_id = lib.frame_clip[f0]

  def lerp(x):
    b = blend.reshape(blend.shape + (1,) * (x.ndim - 1))
    return (1.0 - b) * x[f0] + b * x[f1]

  root_pos, foot_pos = lerp(lib.root_pos), lerp(lib.foot_pos)
  root_quat = kin.quat_slerp(lib.root_quat[f0], lib.root_quat[f1], blend)
  yaw = cycle * lib.cycle_yaw[clip_id]
  start = lib.cycle_start[clip_id]
  shift = start + _cycle_shift(lib.cycle_delta[clip_id], lib.cycle_yaw[clip_id], cycle)
  # Cycle k: x -> start + Rz(k yaw) (x - start) + shift_k, heights unchanged.
  root_pos = _rotate_z(yaw, root_pos - start) + shift
  foot_pos = _rotate_z(yaw[..., None], foot_pos - start[..., None, :]) + shift[..., None, :]
  return ReferenceState(
      root_pos=root_pos,
      root_quat=kin.quat_multiply(kin.quat_from_yaw(yaw), root_quat),
      joint_pos=lerp(lib.joint_pos),
      joint_vel=lerp(lib.joint_vel),
      root_lin_vel=_rotate_z(yaw, lerp(lib.root_lin_vel)),
      root_ang_vel=_rotate_z(yaw, lerp(lib.root_ang_vel)),
      foot_pos=foot_pos,
      gait=jnp.where(blend < 0.5, lib.gait[f0], lib.gait[f1]),
  )


def sample_root_height(lib: MotionLibrary, clip_id: jnp.ndarray, time: jnp.ndarray) -> jnp.ndarray:
  """[...] m: the reference root height of clip ``clip_id`` [...] at ``time`` [...] s, as
  :func:`sample_reference` gives it (cycles of a looping clip keep their heights), without the rest."""
  f0, f1, blend, _ = compute_frame_blend(lib, clip_id, time)
  return (1.0 - blend) * lib.root_pos[f0, 2] + blend * lib.root_pos[f1, 2]


def sample_references_ahead(
    lib: MotionLibrary, clip_id: jnp.ndarray, time: jnp.ndarray, offsets: jnp.ndarray
) -> ReferenceState:
  """References at ``time + offsets`` (e.g. the paper's future targets 0.03, 0.06, 0.3 and 1 s).

  Args:
    lib: the motion library.
    clip_id: [...] int clip index.
    time: [...] s.
    offsets: [K] time offsets, s.

  Returns:
    A ReferenceState with leading dims [..., K].
  """
  clip_id = jnp.asarray(clip_id)[..., None]
  return sample_reference(lib, clip_id, jnp.asarray(time)[..., None] + jnp.asarray(offsets))


def motion_ended(lib: MotionLibrary, clip_id: jnp.ndarray, time: jnp.ndarray) -> jnp.ndarray:
  """[...] bool: ``time`` is past the end of a non-looping clip (looping clips never end)."""
  return jnp.logical_and(~lib.loop[clip_id], time >= lib.duration[clip_id])
