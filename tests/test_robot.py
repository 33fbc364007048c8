"""The MJCF, the ids looked up by name, and PD control in both action spaces."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from vqloco import envs, robot as robot_lib, robots
from vqloco.motion import formats
from vqloco._runtime import import_mjx

mjx = import_mjx()


def _urdf_model(shared_data):
  """max.urdf loaded directly by MuJoCo (visuals stripped, a floating root so the trunk keeps its mass)."""
  src = (shared_data / "max_robot" / "max.urdf").read_text()
  src = re.sub(r"<visual>.*?</visual>", "", src, flags=re.S)
  src = src.replace(
      '<robot name="x_leopard">',
      '<robot name="x_leopard"><mujoco><compiler discardvisual="true"/></mujoco><link name="world"/>'
      '<joint name="root" type="floating"><parent link="world"/><child link="body"/></joint>',
  )
  return mujoco.MjModel.from_xml_string(src)


def test_mjcf_loads_with_12_actuators(robot):
  model = robot.model
  assert model.nu == 12 and model.njnt == 13 and model.nq == 19
  assert [model.actuator(i).name for i in robot.actuator_ids] == list(robots.MAX.actuator_names)
  np.testing.assert_allclose(model.actuator_ctrlrange[robot.actuator_ids], [[-20, 20]] * 12)
  mx = mjx.put_model(model)
  assert mx.nu == 12


@pytest.mark.data
def test_mass_and_figures_match_urdf(robot, shared_data):
  urdf = _urdf_model(shared_data)
  urdf_mass = urdf.body_subtreemass[1]  # 13.0002 kg
  assert abs(robot.total_mass - urdf_mass) / urdf_mass < 0.02
  assert abs(robot.total_mass - 13.0) < 0.01
  # Joint ranges map through the sign convention: ours = sign * max, so [lo, hi] -> sorted(sign * [lo, hi]).
  sign = robots.MAX.per_joint(robots.MAX.source_joint_sign)
  for i, name in enumerate(robots.MAX.joint_names):
    leg, part = name.split("_")[:2]
    urdf_joint = urdf.joint(f"joint_{leg}{robots.MAX.joint_parts.index(part) + 1}")
    expected = np.sort(sign[i] * urdf_joint.range)
    np.testing.assert_allclose(robot.joint_range[i], expected, atol=1e-4)
  # The same joint angles put the feet in the same place in both models (convention mapping + offsets).
  rng = np.random.default_rng(0)
  q_max = rng.uniform(-0.5, 0.5, 12) + np.array([0, -0.9, 1.7] * 4)
  ours, theirs = mujoco.MjData(robot.model), mujoco.MjData(urdf)
  ours.qpos[robot.joint_qpos_adr] = formats.max_to_ours(q_max)
  theirs.qpos[7:] = q_max
  ours.qpos[:7] = theirs.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
  mujoco.mj_kinematics(robot.model, ours)
  mujoco.mj_kinematics(urdf, theirs)
  urdf_feet = np.array([theirs.xpos[urdf.body(f"link_{leg}3").id] + theirs.xmat[urdf.body(f"link_{leg}3").id]
                        .reshape(3, 3) @ [0, 0, -0.24] for leg in robots.MAX.legs])
  np.testing.assert_allclose(ours.geom_xpos[robot.foot_geom_ids], urdf_feet, atol=1e-6)


def test_only_feet_collide(robot):
  model = robot.model
  colliding = [g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]]
  names = sorted(model.geom(g).name for g in colliding)
  assert names == sorted(list(robots.MAX.leg_names(robots.MAX.foot_pattern)) + ["floor"])
  np.testing.assert_allclose(model.geom_size[robot.foot_geom_ids, 0], 0.025)


def test_home_keyframe_stands_on_feet(robot):
  data = mujoco.MjData(robot.model)
  mujoco.mj_resetDataKeyframe(robot.model, data, 0)
  mujoco.mj_kinematics(robot.model, data)
  assert 0.30 <= robot.home_height <= 0.34
  foot_bottom = data.geom_xpos[robot.foot_geom_ids, 2] - robot.model.geom_size[robot.foot_geom_ids, 0]
  np.testing.assert_allclose(foot_bottom, 0.0, atol=1e-3)


def test_pd_holds_home_pose_in_mjx_batched(physics):
  """PD at the home pose for 2 s of simulated time, 8 envs in MJX: trunk within 2 cm of home height."""
  batch, seconds = 8, 2.0
  qpos = jnp.tile(jnp.asarray(physics.robot.home_qpos), (batch, 1))
  data = jax.vmap(lambda q: envs.make_data(physics, q))(qpos)
  params = envs.PDParams.nominal(physics.pd, physics.robot)
  home_q = jnp.asarray(physics.robot.home_joint_angles)
  steps = int(round(seconds / physics.control_dt))

  @jax.jit
  def rollout(d):
    def body(d, _):
      d = jax.vmap(lambda x: envs.step_action(physics, x, home_q, "absolute", params))(d)
      return d, d.qpos[:, 2]

    return jax.lax.scan(body, d, None, length=steps)

  data, heights = rollout(data)
  heights = np.asarray(heights)
  assert np.isfinite(heights).all()
  # Measured: settles at 0.3094 m (home 0.3235 m): 1.4 cm sag under Kp=100, Kd=1.
  assert np.abs(heights[-1] - physics.robot.home_height).max() < 0.02
  assert np.abs(heights[-30:] - heights[-1]).max() < 2e-3  # at rest over the last second


def test_action_space_targets():
  q = jnp.array([0.1] * 12)
  qd = jnp.array([2.0] * 12)
  a = jnp.array([0.5] * 12)
  dt = 1 / 30
  qt, qdt = robot_lib.compute_pd_targets("delta_q", a, q, qd, dt)
  np.testing.assert_allclose(qt, 0.6)  # q* = q + a
  np.testing.assert_allclose(qdt, 0.0)  # q̇* = 0
  qt, qdt = robot_lib.compute_pd_targets("delta_qdot", a, q, qd, dt)
  np.testing.assert_allclose(qdt, 2.5)  # q̇* = q̇ + a
  np.testing.assert_allclose(qt, 0.1 + 2.5 / 30, rtol=1e-6)  # q* = q + q̇* Δt
  qt, qdt = robot_lib.compute_pd_targets("absolute", a, q, qd, dt)
  np.testing.assert_allclose(qt, 0.5)
  np.testing.assert_allclose(qdt, 0.0)
  with pytest.raises(ValueError):
    robot_lib.compute_pd_targets("torque", a, q, qd, dt)


def test_home_pose_prior_targets():
  q = jnp.array([0.1] * 12)
  qd = jnp.array([2.0] * 12)
  home = jnp.array([0.4] * 12)
  dt = 1 / 30
  zero = jnp.zeros(12)
  # κ = 1 and a zero action: every space holds the home pose, q* = q₀.
  for space in ("delta_q", "delta_qdot", "absolute"):
    qt, _ = robot_lib.compute_pd_targets(space, zero, q, qd, dt, prior_gain=1.0, home_q=home)
    np.testing.assert_allclose(qt, 0.4, rtol=1e-6)
  _, qdt = robot_lib.compute_pd_targets("delta_qdot", zero, q, qd, dt, prior_gain=1.0, home_q=home)
  np.testing.assert_allclose(qdt, (0.4 - 0.1) * 30, rtol=1e-5)  # q̇* = (q₀ − q)/Δt
  # κ = 0.5, a = 0.5 in Δq̇: q̇* = q̇ + a + 0.5((q₀ − q)/Δt − q̇) = 2 + 0.5 + 0.5(9 − 2) = 6.0.
  a = jnp.array([0.5] * 12)
  qt, qdt = robot_lib.compute_pd_targets("delta_qdot", a, q, qd, dt, prior_gain=0.5, home_q=home)
  np.testing.assert_allclose(qdt, 6.0, rtol=1e-5)
  np.testing.assert_allclose(qt, 0.1 + 6.0 / 30, rtol=1e-5)
  with pytest.raises(ValueError, match="home_q"):
    robot_lib.compute_pd_targets("delta_q", a, q, qd, dt, prior_gain=1.0)


def test_pd_torque_and_clipping():
  q_target = jnp.array([1.0, -1.0, 0.01])
  q, qd, qd_target = jnp.zeros(3), jnp.array([0.0, 0.0, 1.0]), jnp.zeros(3)
  tau = robot_lib.compute_pd_torque(q_target, qd_target, q, qd, kp=100.0, kd=1.0, torque_limit=18.0)
  # 100*1 = 100 -> clipped to 18; -100 -> -18; 100*0.01 - 1*1 = 0.
  np.testing.assert_allclose(tau, [18.0, -18.0, 0.0], atol=1e-6)
  per_env_limit = jnp.array([16.0, 20.0, 5.0])
  tau = robot_lib.compute_pd_torque(q_target, qd_target, q, qd, 100.0, 1.0, per_env_limit)
  np.testing.assert_allclose(tau, [16.0, -20.0, 0.0], atol=1e-6)


def test_torque_is_recomputed_each_substep_and_clipped(physics):
  """One control step in MJX equals native MuJoCo running the PD law at every substep (targets held)."""
  robot = physics.robot
  limit = np.array([16.0] * 6 + [20.0] * 6)
  q_target = robot.home_joint_angles + np.array([0.3, -0.2, 0.25] * 4)  # 0.3 rad * 100 = 30 N m: saturates
  params = envs.PDParams.nominal(physics.pd, physics.robot).replace(torque_limit=jnp.asarray(limit))
  data = envs.make_data(physics, jnp.asarray(robot.home_qpos))
  out = jax.jit(lambda d: envs.step_pd(physics, d, jnp.asarray(q_target), jnp.zeros(12), params))(data)

  native = mujoco.MjData(robot.model)
  mujoco.mj_resetDataKeyframe(robot.model, native, 0)
  for _ in range(physics.n_substeps):
    q, qd = native.qpos[robot.joint_qpos_adr], native.qvel[robot.joint_qvel_adr]
    native.ctrl[robot.actuator_ids] = np.clip(100.0 * (q_target - q) - 1.0 * qd, -limit, limit)
    mujoco.mj_step(robot.model, native)
  # The last substep's torque, recomputed from that substep's state, is what ctrl holds.
  np.testing.assert_allclose(np.asarray(out.ctrl), native.ctrl, atol=0.05)
  np.testing.assert_allclose(np.asarray(out.qpos), native.qpos, atol=2e-3)
  assert np.all(np.abs(np.asarray(out.ctrl)) <= limit + 1e-5)
  assert np.isclose(np.abs(np.asarray(out.ctrl))[:6].max(), 16.0, atol=1e-4)  # saturated at the per-env limit
  # Holding a torque computed once at the start would differ: the state moved during the step.
  assert np.abs(np.asarray(out.qpos) - robot.home_qpos).max() > 1e-3


def test_substeps_must_divide_control_step(robot):
  assert robot.substeps(1 / 30) == 8  # timestep 1/240 s
  with pytest.raises(ValueError, match="whole multiple"):
    robot.substeps(0.01)


def test_pd_config_rejects_bad_values():
  with pytest.raises(ValueError, match="kp"):
    robot_lib.PDConfig(kp=-1.0)
