"""Quaternions, heading frames and forward kinematics of our MJCF, in pure ``jnp`` (jit/vmap/grad-friendly).

Quaternions are (w, x, y, z), MuJoCo's order, and act on column vectors: ``quat_rotate(q, v) = R(q) v``.
Products compose like rotation matrices: ``quat_multiply(a, b)`` rotates by ``b`` first, then ``a``.

Functions with a singular point (zero rotation, antipodal slerp) use the "double where" pattern so that
values *and* gradients stay finite there.

Forward kinematics reads every offset, orientation and joint axis from the compiled MuJoCo model and
reproduces ``mujoco.mj_kinematics`` for the robot's subtree (free root joint + hinges); see
tests/motion/test_kinematics.py for the parity check against MuJoCo C.
"""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from vqloco import robot as robot_lib

_EPS = 1e-9

# ------------------------------------------------------------------------------------------- quaternions


def quat_multiply(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
  """Hamilton product a ⊗ b of [..., 4] (w, x, y, z) quaternions (rotate by b, then by a)."""
  aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
  bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
  return jnp.stack(
      [
          aw * bw - ax * bx - ay * by - az * bz,
          aw * bx + ax * bw + ay * bz - az * by,
          aw * by - ax * bz + ay * bw + az * bx,
          aw * bz + ax * by - ay * bx + az * bw,
      ],
      axis=-1,
  )


def quat_conjugate(q: jnp.ndarray) -> jnp.ndarray:
  """[..., 4] conjugate (w, -x, -y, -z): the inverse of a unit quaternion."""
  return q * jnp.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: jnp.ndarray) -> jnp.ndarray:
  """[..., 4] quaternion scaled to unit norm."""
  return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def quat_standardize(q: jnp.ndarray) -> jnp.ndarray:
  """[..., 4] sign-standardised quaternion (w >= 0); same rotation."""
  return jnp.where(q[..., :1] < 0, -q, q)


def quat_rotate(q: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
  """Rotates [..., 3] vectors by [..., 4] unit quaternions: R(q) v."""
  w, u = q[..., :1], q[..., 1:]
  t = 2.0 * jnp.cross(u, v)
  return v + w * t + jnp.cross(u, t)


def quat_rotate_inverse(q: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
  """Rotates [..., 3] vectors by the inverse of [..., 4] unit quaternions: R(q)^T v."""
  return quat_rotate(quat_conjugate(q), v)


def quat_to_matrix(q: jnp.ndarray) -> jnp.ndarray:
  """[..., 4] quaternion (normalised first) to [..., 3, 3] rotation matrix."""
  w, x, y, z = jnp.moveaxis(quat_normalize(q), -1, 0)
  rows = [
      [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
  ]
  return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quat(m: jnp.ndarray) -> jnp.ndarray:
  """[..., 3, 3] rotation matrix to [..., 4] unit quaternion with w >= 0 (Shepperd's method)."""
  m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
  trace = m00 + m11 + m22

  def root(x):
    return 2.0 * jnp.sqrt(jnp.maximum(x, 1e-12))

  s_w, s_x, s_y, s_z = root(1 + trace), root(1 + m00 - m11 - m22), root(1 - m00 + m11 - m22), root(
      1 - m00 - m11 + m22
  )
  d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
  a01, a02, a12 = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
  candidates = jnp.stack(
      [
          jnp.stack([s_w / 4, d21 / s_w, d02 / s_w, d10 / s_w], -1),
          jnp.stack([d21 / s_x, s_x / 4, a01 / s_x, a02 / s_x], -1),
          jnp.stack([d02 / s_y, a01 / s_y, s_y / 4, a12 / s_y], -1),
          jnp.stack([d10 / s_z, a02 / s_z, a12 / s_z, s_z / 4], -1),
      ],
      axis=-2,
  )  # [..., 4 candidates, 4]
  best = jnp.argmax(jnp.stack([trace, m00, m11, m22], -1), axis=-1)
  q = jnp.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
  return quat_standardize(quat_normalize(q))


def quat_from_axis_angle(axis: jnp.ndarray, angle: jnp.ndarray) -> jnp.ndarray:
  """Rotation of ``angle`` [...] rad about unit ``axis`` [..., 3] -> [..., 4]."""
  half = 0.5 * jnp.asarray(angle)[..., None]
  axis = jnp.asarray(axis)
  return jnp.concatenate(
      [jnp.broadcast_to(jnp.cos(half), half.shape), axis * jnp.sin(half)], axis=-1
  )


def _safe_norm(v: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
  """(norm [...], nonzero mask [...]) of [..., n] vectors with a finite gradient at zero."""
  sq = jnp.sum(v * v, axis=-1)
  nonzero = sq > _EPS * _EPS
  return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, sq, 1.0)), 0.0), nonzero


def quat_to_axis_angle(q: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
  """[..., 4] unit quaternion to (unit axis [..., 3], angle [...] in [0, π] rad); axis x for no rotation."""
  q = quat_standardize(q)
  s, nonzero = _safe_norm(q[..., 1:])
  angle = 2.0 * jnp.arctan2(s, q[..., 0])
  axis = jnp.where(
      nonzero[..., None], q[..., 1:] / jnp.where(nonzero, s, 1.0)[..., None], jnp.array([1.0, 0, 0])
  )
  return axis, angle


def quat_to_rotvec(q: jnp.ndarray) -> jnp.ndarray:
  """[..., 4] unit quaternion to [..., 3] rotation vector (axis · angle, angle in [0, π] rad)."""
  q = quat_standardize(q)
  s, nonzero = _safe_norm(q[..., 1:])
  w = q[..., 0]
  # angle / s -> 2 / w as s -> 0 (first order of 2 atan2(s, w) / s).
  scale = jnp.where(nonzero, 2.0 * jnp.arctan2(s, w) / jnp.where(nonzero, s, 1.0), 2.0 / w)
  return q[..., 1:] * scale[..., None]


def quat_from_rotvec(r: jnp.ndarray) -> jnp.ndarray:
  """[..., 3] rotation vector (axis · angle, rad) to [..., 4] unit quaternion."""
  angle, nonzero = _safe_norm(r)
  safe = jnp.where(nonzero, angle, 1.0)
  # sin(θ/2) / θ -> 1/2 - θ²/48 as θ -> 0.
  scale = jnp.where(nonzero, jnp.sin(0.5 * safe) / safe, 0.5 - angle * angle / 48.0)
  return jnp.concatenate([jnp.cos(0.5 * angle)[..., None], r * scale[..., None]], axis=-1)


def quat_angle_between(q0: jnp.ndarray, q1: jnp.ndarray) -> jnp.ndarray:
  """Geodesic angle [...] in [0, π] rad between the rotations of [..., 4] unit quaternions q0, q1."""
  d = quat_multiply(quat_conjugate(q0), q1)
  s, _ = _safe_norm(d[..., 1:])
  return 2.0 * jnp.arctan2(s, jnp.abs(d[..., 0]))


def quat_slerp(q0: jnp.ndarray, q1: jnp.ndarray, t: jnp.ndarray) -> jnp.ndarray:
  """Shortest-path spherical interpolation of [..., 4] unit quaternions at fraction ``t`` [...].

  Returns q0 at t = 0 and q1 (up to sign) at t = 1. Nearly equal inputs fall back to normalised lerp.
  """
  t = jnp.asarray(t)[..., None]
  dot = jnp.sum(q0 * q1, axis=-1, keepdims=True)
  q1 = jnp.where(dot < 0, -q1, q1)
  dot = jnp.abs(dot)
  linear = dot > 0.9995
  theta = jnp.arccos(jnp.where(linear, 0.5, jnp.minimum(dot, 1.0)))
  sin_theta = jnp.sin(theta)
  w0 = jnp.where(linear, 1.0 - t, jnp.sin((1.0 - t) * theta) / sin_theta)
  w1 = jnp.where(linear, t, jnp.sin(t * theta) / sin_theta)
  return quat_normalize(w0 * q0 + w1 * q1)


# ------------------------------------------------------------------------------------------- heading


def quat_from_yaw(yaw: jnp.ndarray) -> jnp.ndarray:
  """Rotation of ``yaw`` [...] rad about world +z -> [..., 4]."""
  half = 0.5 * jnp.asarray(yaw)
  zero = jnp.zeros_like(half)
  return jnp.stack([jnp.cos(half), zero, zero, jnp.sin(half)], axis=-1)


def yaw_of_quat(q: jnp.ndarray) -> jnp.ndarray:
  """Heading [...] rad in (-π, π]: angle of the body x axis projected on the ground, from world +x."""
  w, x, y, z = jnp.moveaxis(q, -1, 0)
  return jnp.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def heading_quat(q: jnp.ndarray) -> jnp.ndarray:
  """[..., 4] yaw-only part of [..., 4] orientations (rotation about +z by :func:`yaw_of_quat`)."""
  return quat_from_yaw(yaw_of_quat(q))


def remove_heading(q: jnp.ndarray) -> jnp.ndarray:
  """[..., 4] orientation in its own heading frame, heading_quat(q)^-1 ⊗ q: roll and pitch only."""
  return quat_multiply(quat_conjugate(heading_quat(q)), q)


def gravity_in_body(q: jnp.ndarray) -> jnp.ndarray:
  """[..., 3] unit gravity direction (world -z) expressed in the body frame of orientation q [..., 4]."""
  return quat_rotate_inverse(q, jnp.broadcast_to(jnp.array([0.0, 0.0, -1.0]), q.shape[:-1] + (3,)))


def world_to_heading_frame(
    point: jnp.ndarray, root_pos: jnp.ndarray, root_quat: jnp.ndarray
) -> jnp.ndarray:
  """Expresses world points in the robot heading frame (origin at the root's xy on z = 0, yaw only).

  Args:
    point: [..., 3] world points, m.
    root_pos: [..., 3] root position, m (broadcast against ``point``; add axes for [..., K, 3] points).
    root_quat: [..., 4] root orientation.

  Returns:
    [..., 3] points: x forward along the heading, y left, z = world height.
  """
  origin = root_pos * jnp.array([1.0, 1.0, 0.0])
  return quat_rotate_inverse(heading_quat(root_quat), point - origin)


def heading_frame_to_world(
    point: jnp.ndarray, root_pos: jnp.ndarray, root_quat: jnp.ndarray
) -> jnp.ndarray:
  """Inverse of :func:`world_to_heading_frame`: [..., 3] heading-frame points to world, m."""
  origin = root_pos * jnp.array([1.0, 1.0, 0.0])
  return quat_rotate(heading_quat(root_quat), point) + origin


def vector_to_heading_frame(vec: jnp.ndarray, root_quat: jnp.ndarray) -> jnp.ndarray:
  """Rotates [..., 3] world vectors (velocities, offsets) into the heading frame of root_quat [..., 4]."""
  return quat_rotate_inverse(heading_quat(root_quat), vec)


def vector_from_heading_frame(vec: jnp.ndarray, root_quat: jnp.ndarray) -> jnp.ndarray:
  """Inverse of :func:`vector_to_heading_frame`: [..., 3] heading-frame vectors to world."""
  return quat_rotate(heading_quat(root_quat), vec)


# ------------------------------------------------------------------------------------------- NumPy twins
# Host-side data processing (clip loading, library building) in float64 without per-shape XLA compiles.


def np_quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
  """NumPy float64 :func:`quat_multiply` of [..., 4] quaternions."""
  aw, ax, ay, az = np.moveaxis(np.asarray(a, np.float64), -1, 0)
  bw, bx, by, bz = np.moveaxis(np.asarray(b, np.float64), -1, 0)
  return np.stack(
      [
          aw * bw - ax * bx - ay * by - az * bz,
          aw * bx + ax * bw + ay * bz - az * by,
          aw * by - ax * bz + ay * bw + az * bx,
          aw * bz + ax * by - ay * bx + az * bw,
      ],
      axis=-1,
  )


def np_quat_to_rotvec(q: np.ndarray) -> np.ndarray:
  """NumPy float64 :func:`quat_to_rotvec`: [..., 4] unit quaternions to [..., 3] axis · angle, rad."""
  q = np.asarray(q, np.float64)
  q = np.where(q[..., :1] < 0, -q, q)
  s = np.linalg.norm(q[..., 1:], axis=-1)
  safe = np.where(s > _EPS, s, 1.0)
  scale = np.where(s > _EPS, 2.0 * np.arctan2(s, q[..., 0]) / safe, 2.0 / q[..., 0])
  return q[..., 1:] * scale[..., None]


def np_quat_from_yaw(yaw: np.ndarray) -> np.ndarray:
  """NumPy float64 :func:`quat_from_yaw`: [...] rad to [..., 4]."""
  half = 0.5 * np.asarray(yaw, np.float64)
  zero = np.zeros_like(half)
  return np.stack([np.cos(half), zero, zero, np.sin(half)], axis=-1)


def np_yaw_of_quat(q: np.ndarray) -> np.ndarray:
  """NumPy float64 :func:`yaw_of_quat`: [..., 4] to heading [...] rad."""
  w, x, y, z = np.moveaxis(np.asarray(q, np.float64), -1, 0)
  return np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


# ------------------------------------------------------------------------------------------- kinematics


@struct.dataclass
class ForwardKinematics:
  """The robot's kinematic tree, read from a compiled MuJoCo model (build with make_forward_kinematics).

  Bodies are the root (trunk, free joint) and its subtree, in MuJoCo order (parents before children);
  index 0 is the root. Arrays are pytree leaves; the tree structure is static.

  Attributes:
    body_pos: [B, 3] body origin in its parent frame, m (MjModel.body_pos; unused for the root).
    body_quat: [B, 4] body orientation in its parent frame (MjModel.body_quat).
    joint_axis: [B, 3] hinge axis in the body frame (zeros for bodies welded to their parent).
    joint_anchor: [B, 3] hinge anchor in the body frame, m (MjModel.jnt_pos).
    foot_offsets: [4, 3] foot sphere centres in their calf frames, m (legs FR, FL, HR, HL).
    parents: [B] local index of each body's parent (-1 for the root).
    joint_index: [B] column of ``joint_pos`` (the robot spec's joint order) driving each body, or -1.
    foot_bodies: [4] local index of the body carrying each foot.
    body_names: [B] MuJoCo body names.
    body_ids: [B] MuJoCo body ids.
  """

  body_pos: jnp.ndarray
  body_quat: jnp.ndarray
  joint_axis: jnp.ndarray
  joint_anchor: jnp.ndarray
  foot_offsets: jnp.ndarray
  parents: tuple[int, ...] = struct.field(pytree_node=False)
  joint_index: tuple[int, ...] = struct.field(pytree_node=False)
  foot_bodies: tuple[int, ...] = struct.field(pytree_node=False)
  body_names: tuple[str, ...] = struct.field(pytree_node=False)
  body_ids: tuple[int, ...] = struct.field(pytree_node=False)

  @property
  def num_bodies(self) -> int:
    return len(self.body_ids)

  def body_index(self, name: str) -> int:
    """Local index of the body called ``name``; raises ValueError when the robot has none."""
    if name not in self.body_names:
      raise ValueError(f"robot has no body {name!r}; bodies are {list(self.body_names)}")
    return self.body_names.index(name)


def make_forward_kinematics(robot: robot_lib.RobotModel) -> ForwardKinematics:
  """Reads the robot's kinematic tree (offsets, axes, parents, foot offsets) from ``robot.model``.

  Raises:
    ValueError: when the root body has no free joint, a body has more than one joint or a non-hinge
      joint, or a joint is not one of the robot spec's joints.
  """
  model = robot.model
  root = robot.trunk_body_id
  if model.body_jntnum[root] != 1 or model.jnt_type[model.body_jntadr[root]] != mujoco.mjtJoint.mjJNT_FREE:
    raise ValueError(f"MJCF root body {model.body(root).name!r} must have exactly one free joint")
  ids = [b for b in range(model.nbody) if model.body_rootid[b] == root]
  local = {b: i for i, b in enumerate(ids)}
  qpos_to_col = {int(a): k for k, a in enumerate(robot.joint_qpos_adr)}
  axis, anchor, joint_index = np.zeros((len(ids), 3)), np.zeros((len(ids), 3)), []
  for i, b in enumerate(ids):
    if b == root or model.body_jntnum[b] == 0:
      joint_index.append(-1)
      continue
    name, j = model.body(b).name, model.body_jntadr[b]
    if model.body_jntnum[b] > 1 or model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
      raise ValueError(f"MJCF body {name!r}: forward kinematics supports one hinge joint per body")
    if int(model.jnt_qposadr[j]) not in qpos_to_col:
      raise ValueError(f"MJCF joint {model.joint(j).name!r} is not one of {robot.joint_names}")
    joint_index.append(qpos_to_col[int(model.jnt_qposadr[j])])
    axis[i], anchor[i] = model.jnt_axis[j], model.jnt_pos[j]
  return ForwardKinematics(
      body_pos=jnp.asarray(model.body_pos[ids], dtype=jnp.float32),
      body_quat=jnp.asarray(model.body_quat[ids], dtype=jnp.float32),
      joint_axis=jnp.asarray(axis, dtype=jnp.float32),
      joint_anchor=jnp.asarray(anchor, dtype=jnp.float32),
      foot_offsets=jnp.asarray(robot.foot_offsets, dtype=jnp.float32),
      parents=tuple(-1 if b == root else local[int(model.body_parentid[b])] for b in ids),
      joint_index=tuple(joint_index),
      foot_bodies=tuple(local[int(b)] for b in robot.foot_body_ids),
      body_names=tuple(model.body(b).name for b in ids),
      body_ids=tuple(int(b) for b in ids),
  )


def body_poses(
    fk: ForwardKinematics, root_pos: jnp.ndarray, root_quat: jnp.ndarray, joint_pos: jnp.ndarray
) -> tuple[jnp.ndarray, jnp.ndarray]:
  """World pose of every robot body (MuJoCo's xpos / xquat).

  Args:
    fk: the kinematic tree.
    root_pos: [..., 3] root (trunk) position, m.
    root_quat: [..., 4] root orientation (normalised here, as MuJoCo does).
    joint_pos: [..., J] joint angles, rad, the robot spec's joint order.

  Returns:
    (positions [..., B, 3] m, orientations [..., B, 4]), bodies in ``fk.body_names`` order.
  """
  batch = jnp.broadcast_shapes(root_pos.shape[:-1], root_quat.shape[:-1], joint_pos.shape[:-1])
  pos = [jnp.broadcast_to(root_pos, batch + (3,))]
  quat = [jnp.broadcast_to(quat_normalize(root_quat), batch + (4,))]
  for b in range(1, fk.num_bodies):
    p = fk.parents[b]
    xq = quat_multiply(quat[p], fk.body_quat[b])
    xp = pos[p] + quat_rotate(quat[p], jnp.broadcast_to(fk.body_pos[b], batch + (3,)))
    j = fk.joint_index[b]
    if j >= 0:
      anchor_local = jnp.broadcast_to(fk.joint_anchor[b], batch + (3,))
      anchor = xp + quat_rotate(xq, anchor_local)
      xq = quat_multiply(xq, quat_from_axis_angle(fk.joint_axis[b], joint_pos[..., j]))
      xp = anchor - quat_rotate(xq, anchor_local)
    pos.append(xp)
    quat.append(xq)
  return jnp.stack(pos, axis=-2), jnp.stack(quat, axis=-2)


def foot_positions_in_trunk(fk: ForwardKinematics, joint_pos: jnp.ndarray) -> jnp.ndarray:
  """[..., 4, 3] foot sphere centres in the trunk frame, m, from joint angles [..., 12] rad."""
  joint_pos = jnp.asarray(joint_pos)
  zero = jnp.zeros(joint_pos.shape[:-1] + (3,), dtype=joint_pos.dtype)
  identity = jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0, 0.0], dtype=joint_pos.dtype), zero.shape[:-1] + (4,))
  pos, quat = body_poses(fk, zero, identity, joint_pos)
  feet = jnp.array(fk.foot_bodies)
  return pos[..., feet, :] + quat_rotate(quat[..., feet, :], fk.foot_offsets)


def foot_positions(
    fk: ForwardKinematics, root_pos: jnp.ndarray, root_quat: jnp.ndarray, joint_pos: jnp.ndarray
) -> jnp.ndarray:
  """[..., 4, 3] world foot sphere centres, m (legs FR, FL, HR, HL).

  Args:
    fk: the kinematic tree.
    root_pos: [..., 3] root position, m.
    root_quat: [..., 4] root orientation.
    joint_pos: [..., 12] joint angles, rad.
  """
  local = foot_positions_in_trunk(fk, joint_pos)
  return root_pos[..., None, :] + quat_rotate(quat_normalize(root_quat)[..., None, :], local)
