"""Quaternion helpers against hand-computed values, FK parity against mujoco.mj_kinematics, FK gradients."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from vqloco import robot as robot_lib
from vqloco import robots
from vqloco.motion import kinematics as kin

RNG = np.random.default_rng(0)


def random_quats(n: int) -> np.ndarray:
  q = RNG.normal(size=(n, 4))
  return q / np.linalg.norm(q, axis=-1, keepdims=True)


def same_rotation(q0, q1, atol=1e-5):
  """Quaternions equal up to sign."""
  q0, q1 = np.asarray(q0), np.asarray(q1)
  err = np.minimum(np.abs(q0 - q1).max(-1), np.abs(q0 + q1).max(-1))
  return np.all(err < atol)


# ------------------------------------------------------------------------------------------- quaternions


def test_multiply_and_rotate_match_matrices():
  a, b = random_quats(16), random_quats(16)
  v = RNG.normal(size=(16, 3))
  ra, rb = np.asarray(kin.quat_to_matrix(a)), np.asarray(kin.quat_to_matrix(b))
  np.testing.assert_allclose(kin.quat_to_matrix(kin.quat_multiply(a, b)), ra @ rb, atol=1e-5)
  np.testing.assert_allclose(kin.quat_rotate(a, v), np.einsum("nij,nj->ni", ra, v), atol=1e-5)
  np.testing.assert_allclose(kin.quat_rotate_inverse(a, kin.quat_rotate(a, v)), v, atol=1e-5)
  # MuJoCo C as reference for the product convention.
  expected = np.zeros(4)
  mujoco.mju_mulQuat(expected, a[0], b[0])
  np.testing.assert_allclose(kin.quat_multiply(a[0], b[0]), expected, atol=1e-6)


def test_hand_computed_rotations():
  # 90° about +z maps x to y: q = (cos 45°, 0, 0, sin 45°).
  qz = kin.quat_from_axis_angle(jnp.array([0.0, 0.0, 1.0]), jnp.pi / 2)
  np.testing.assert_allclose(qz, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-7)
  np.testing.assert_allclose(kin.quat_rotate(qz, jnp.array([1.0, 0, 0])), [0, 1, 0], atol=1e-6)
  np.testing.assert_allclose(kin.quat_from_yaw(jnp.pi / 2), qz, atol=1e-7)
  identity = jnp.array([1.0, 0, 0, 0])
  np.testing.assert_allclose(kin.quat_angle_between(identity, qz), np.pi / 2, atol=1e-6)
  # -q is the same rotation: geodesic angle 0.
  np.testing.assert_allclose(kin.quat_angle_between(qz, -qz), 0.0, atol=1e-6)
  axis, angle = kin.quat_to_axis_angle(qz)
  np.testing.assert_allclose(axis, [0, 0, 1], atol=1e-6)
  np.testing.assert_allclose(angle, np.pi / 2, atol=1e-6)
  np.testing.assert_allclose(kin.quat_to_rotvec(qz), [0, 0, np.pi / 2], atol=1e-6)


def test_matrix_quat_round_trip_including_half_turns():
  q = np.concatenate([random_quats(32), [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0]]])
  back = kin.matrix_to_quat(kin.quat_to_matrix(q))
  assert same_rotation(back, q)
  assert np.all(np.asarray(back)[:, 0] >= 0)


def test_rotvec_round_trip_and_small_angles():
  r = RNG.normal(size=(32, 3)) * 1.0
  np.testing.assert_allclose(kin.quat_to_rotvec(kin.quat_from_rotvec(r)), r, atol=1e-5)
  tiny = jnp.array([1e-12, -2e-12, 0.0])
  np.testing.assert_allclose(kin.quat_to_rotvec(kin.quat_from_rotvec(tiny)), tiny, atol=1e-15)
  np.testing.assert_allclose(kin.quat_from_rotvec(jnp.zeros(3)), [1, 0, 0, 0])


def test_singular_points_have_finite_gradients():
  q = kin.quat_normalize(jnp.array([1.0, 0.2, -0.1, 0.3]))
  grads = [
      jax.grad(lambda p: kin.quat_angle_between(q, p))(q),
      jax.grad(lambda p: kin.quat_to_rotvec(p).sum())(jnp.array([1.0, 0, 0, 0])),
      jax.grad(lambda r: kin.quat_from_rotvec(r).sum())(jnp.zeros(3)),
      jax.grad(lambda t: kin.quat_slerp(q, q, t).sum())(0.3),
  ]
  for g in grads:
    assert np.all(np.isfinite(g))


def test_slerp_midpoint_and_shortest_path():
  identity = jnp.array([1.0, 0, 0, 0])
  qz = kin.quat_from_yaw(jnp.pi / 2)
  mid = kin.quat_slerp(identity, qz, 0.5)
  np.testing.assert_allclose(mid, kin.quat_from_yaw(jnp.pi / 4), atol=1e-6)
  # -qz is the same rotation: slerp must take the short way and give the same midpoint (up to sign).
  assert same_rotation(kin.quat_slerp(identity, -qz, 0.5), mid)
  np.testing.assert_allclose(kin.quat_slerp(identity, qz, 0.0), identity, atol=1e-7)
  assert same_rotation(kin.quat_slerp(identity, qz, 1.0), qz)
  # Batched t: angle grows linearly with t (90° · t).
  t = jnp.linspace(0, 1, 5)
  angles = kin.quat_angle_between(identity, kin.quat_slerp(identity[None], qz[None], t))
  np.testing.assert_allclose(angles, np.pi / 2 * np.asarray(t), atol=1e-5)


def test_heading_of_tilted_body():
  # yaw 0.7 rad, then pitch 0.4 rad about the body y axis: the heading stays 0.7.
  q = kin.quat_multiply(kin.quat_from_yaw(0.7), kin.quat_from_axis_angle(jnp.array([0.0, 1, 0]), 0.4))
  np.testing.assert_allclose(kin.yaw_of_quat(q), 0.7, atol=1e-6)
  np.testing.assert_allclose(kin.heading_quat(q), kin.quat_from_yaw(0.7), atol=1e-6)
  np.testing.assert_allclose(kin.yaw_of_quat(kin.remove_heading(q)), 0.0, atol=1e-6)
  # +0.4 rad about body y tips the nose down; gravity in the body frame is
  # R^T (0, 0, -1) = (sin 0.4, 0, -cos 0.4).
  np.testing.assert_allclose(kin.gravity_in_body(q), [np.sin(0.4), 0, -np.cos(0.4)], atol=1e-6)


def test_heading_frame():
  root_pos = jnp.array([1.0, 2.0, 0.3])
  root_quat = kin.quat_from_yaw(jnp.pi / 2)  # facing world +y
  # A point 1 m along world +y from the root, on the ground, is 1 m straight ahead: (1, 0, 0).
  point = jnp.array([1.0, 3.0, 0.0])
  local = kin.world_to_heading_frame(point, root_pos, root_quat)
  np.testing.assert_allclose(local, [1, 0, 0], atol=1e-6)
  np.testing.assert_allclose(kin.heading_frame_to_world(local, root_pos, root_quat), point, atol=1e-6)
  # World velocity +x is to the robot's right: (0, -1, 0).
  east = jnp.array([1.0, 0, 0])
  np.testing.assert_allclose(kin.vector_to_heading_frame(east, root_quat), [0, -1, 0], atol=1e-6)
  np.testing.assert_allclose(
      kin.vector_from_heading_frame(jnp.array([0.0, -1, 0]), root_quat), [1, 0, 0], atol=1e-6
  )


def test_numpy_twins_match_jnp():
  a, b = random_quats(16), random_quats(16)
  np.testing.assert_allclose(kin.np_quat_multiply(a, b), kin.quat_multiply(a, b), atol=1e-6)
  np.testing.assert_allclose(kin.np_quat_to_rotvec(a), kin.quat_to_rotvec(a), atol=1e-5)
  np.testing.assert_allclose(kin.np_quat_to_rotvec(np.array([1.0, 0, 0, 0])), 0.0)
  yaw = RNG.uniform(-3, 3, size=16)
  np.testing.assert_allclose(kin.np_quat_from_yaw(yaw), kin.quat_from_yaw(yaw), atol=1e-6)
  np.testing.assert_allclose(kin.np_yaw_of_quat(a), kin.yaw_of_quat(a), atol=1e-5)


# ------------------------------------------------------------------------------------------- kinematics


@pytest.fixture(scope="module")
def fk(robot):
  return kin.make_forward_kinematics(robot)


@pytest.fixture(scope="module")
def fk_fns(fk):
  return {
      "poses": jax.jit(kin.body_poses),
      "feet": jax.jit(kin.foot_positions),
      "feet_trunk": jax.jit(kin.foot_positions_in_trunk),
  }


def random_configurations(robot, n):
  lo, hi = robot.joint_range[:, 0], robot.joint_range[:, 1]
  joints = RNG.uniform(lo, hi, size=(n, 12))
  root_pos = RNG.normal(size=(n, 3))
  return root_pos, random_quats(n), joints


def test_fk_reads_the_tree(fk, robot):
  assert fk.body_names[0] == robots.MAX.trunk_body
  assert fk.num_bodies == 13
  assert [fk.body_names[b] for b in fk.foot_bodies] == [f"{leg}_calf" for leg in robots.MAX.legs]
  assert fk.body_index("FL_thigh") == 5  # trunk, FR hip/thigh/calf, FL hip, FL thigh
  with pytest.raises(ValueError, match="no body 'nose'"):
    fk.body_index("nose")


def test_fk_matches_mujoco(fk, fk_fns, robot):
  model = robot.model
  data = mujoco.MjData(model)
  root_pos, root_quat, joints = random_configurations(robot, 8)
  pos, quat = fk_fns["poses"](fk, root_pos, root_quat, joints)
  feet = fk_fns["feet"](fk, root_pos, root_quat, joints)
  ids = np.array(fk.body_ids)
  worst = 0.0
  for i in range(len(joints)):
    data.qpos[robot.root_qpos_adr : robot.root_qpos_adr + 3] = root_pos[i]
    data.qpos[robot.root_qpos_adr + 3 : robot.root_qpos_adr + 7] = root_quat[i]
    data.qpos[robot.joint_qpos_adr] = joints[i]
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(pos[i], data.xpos[ids], atol=1e-5)
    assert same_rotation(quat[i], data.xquat[ids])
    np.testing.assert_allclose(feet[i], data.geom_xpos[robot.foot_geom_ids], atol=1e-5)
    worst = max(worst, float(np.abs(feet[i] - data.geom_xpos[robot.foot_geom_ids]).max()))
  assert worst < 1e-5


def test_home_feet_hand_computed(fk, fk_fns, robot):
  # FR: hip (0.195, -0.06, 0) + thigh offset (0, -0.09, 0); thigh 0.9 rad about +y moves the calf origin
  # by R_y(0.9)(0, 0, -0.2115) = (-0.2115 sin 0.9, 0, -0.2115 cos 0.9) = (-0.16567, 0, -0.13147);
  # the foot by R_y(0.9 - 1.7)(0, 0, -0.24) = (0.24 sin 0.8, 0, -0.24 cos 0.8) = (0.17217, 0, -0.16721).
  # Foot = (0.20150, -0.15, -0.29868); at root height 0.3235 the sphere centre is at z = 0.02482 ≈ r.
  feet = fk_fns["feet_trunk"](fk, jnp.asarray(robot.home_joint_angles, jnp.float32))
  np.testing.assert_allclose(feet[0], [0.20150, -0.15, -0.29868], atol=1e-5)
  np.testing.assert_allclose(feet[:, 2] + robot.home_height, 0.02482, atol=1e-5)
  # Mirror symmetry of the home pose: FL = FR with y negated; hind legs at x = -0.195 + 0.00650.
  np.testing.assert_allclose(feet[1], [0.20150, 0.15, -0.29868], atol=1e-5)
  np.testing.assert_allclose(feet[2:, 0], -0.18850, atol=1e-5)


def test_fk_jacobian_matches_finite_differences(fk, fk_fns, robot):
  root_pos, root_quat, joints = random_configurations(robot, 1)
  args = (jnp.asarray(root_pos[0]), jnp.asarray(root_quat[0]), jnp.asarray(joints[0], jnp.float32))
  jac = jax.jit(jax.jacfwd(kin.foot_positions, argnums=3))(fk, *args)  # [4, 3, 12]
  h = 1e-2
  eye = np.eye(12, dtype=np.float32) * h
  plus = fk_fns["feet"](fk, args[0], args[1], args[2] + eye)  # [12, 4, 3]: one batched call
  minus = fk_fns["feet"](fk, args[0], args[1], args[2] - eye)
  fd = np.moveaxis((np.asarray(plus) - np.asarray(minus)) / (2 * h), 0, -1)
  # Central differences: truncation error ~ h² |f'''| / 6 ~ 0.5 m · 1e-4 / 6 < 1e-4.
  np.testing.assert_allclose(jac, fd, atol=2e-4)
  # Gradient w.r.t. the root quaternion is finite too (normalisation inside).
  g = jax.jit(jax.grad(lambda q: kin.foot_positions(fk, args[0], q, args[2]).sum()))(args[1])
  assert np.all(np.isfinite(g))


def test_fk_broadcasts_batch_dims(fk, fk_fns):
  joints = jnp.zeros((2, 3, 12))
  feet = fk_fns["feet"](fk, jnp.zeros(3), jnp.array([1.0, 0, 0, 0]), joints)
  assert feet.shape == (2, 3, 4, 3)
  # Straight legs: foot centre 0.2115 + 0.24 = 0.4515 m below the hip.
  np.testing.assert_allclose(feet[..., 2], -0.4515, atol=1e-6)
