"""NumPy rotations for the exported-policy runtime: the quaternion maths the observations need, without JAX.

These mirror vqloco.motion.kinematics (the JAX versions the training env uses); tests/deploy checks them
against it on random inputs. Quaternions are (w, x, y, z), unit length, broadcast over leading dims [...].
"""

from __future__ import annotations

import numpy as np


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
  """Hamilton product a ⊗ b of [..., 4] quaternions (rotate by b, then by a)."""
  aw, ax, ay, az = np.moveaxis(np.asarray(a), -1, 0)
  bw, bx, by, bz = np.moveaxis(np.asarray(b), -1, 0)
  return np.stack([
      aw * bw - ax * bx - ay * by - az * bz,
      aw * bx + ax * bw + ay * bz - az * by,
      aw * by - ax * bz + ay * bw + az * bx,
      aw * bz + ax * by - ay * bx + az * bw,
  ], axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
  """[..., 4] (w, -x, -y, -z): the inverse of a unit quaternion."""
  return np.asarray(q) * np.array([1.0, -1.0, -1.0, -1.0], dtype=np.asarray(q).dtype)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
  """R(q) v for [..., 4] quaternions and [..., 3] vectors."""
  q, v = np.asarray(q), np.asarray(v)
  w, u = q[..., :1], q[..., 1:]
  t = 2.0 * np.cross(u, v)
  return v + w * t + np.cross(u, t)


def quat_rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
  """R(q)ᵀ v for [..., 4] quaternions and [..., 3] vectors."""
  return quat_rotate(quat_conjugate(q), v)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
  """[..., 4] quaternions (normalised first) -> [..., 3, 3] rotation matrices."""
  q = np.asarray(q)
  q = q / np.linalg.norm(q, axis=-1, keepdims=True)
  w, x, y, z = np.moveaxis(q, -1, 0)
  rows = [
      [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
  ]
  return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def yaw_of_quat(q: np.ndarray) -> np.ndarray:
  """[...] heading, rad in (-π, π]: the body x axis projected on the ground, measured from world +x."""
  w, x, y, z = np.moveaxis(np.asarray(q), -1, 0)
  return np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def quat_from_yaw(yaw: np.ndarray) -> np.ndarray:
  """[..., 4] rotation of ``yaw`` [...] rad about world +z."""
  half = 0.5 * np.asarray(yaw)
  zero = np.zeros_like(half)
  return np.stack([np.cos(half), zero, zero, np.sin(half)], axis=-1)


def heading_quat(q: np.ndarray) -> np.ndarray:
  """[..., 4] yaw-only part of [..., 4] orientations."""
  return quat_from_yaw(yaw_of_quat(q))


def gravity_in_body(q: np.ndarray) -> np.ndarray:
  """[..., 3] unit gravity direction (world −z) in the body frame of orientations [..., 4]."""
  q = np.asarray(q)
  down = np.broadcast_to(np.array([0.0, 0.0, -1.0], dtype=q.dtype), q.shape[:-1] + (3,))
  return quat_rotate_inverse(q, down)


def vector_to_heading_frame(vec: np.ndarray, root_quat: np.ndarray) -> np.ndarray:
  """[..., 3] world vectors seen in the heading frame of ``root_quat`` [..., 4] (x forward, y left)."""
  return quat_rotate_inverse(heading_quat(root_quat), vec)


def rotation_6d(q: np.ndarray) -> np.ndarray:
  """[..., 6] first two columns of R(q), column-major (r00, r10, r20, r01, r11, r21)."""
  m = quat_to_matrix(q)
  return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)
