"""The robot registry: every spec resolves against its MJCF, the Go2's figures, the named observation layout."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from vqloco import robot as robot_lib
from vqloco import robots
from vqloco.envs import observations, randomize
from vqloco.motion import mirror


@pytest.fixture(scope="module")
def go2():
  return robot_lib.make_robot(spec="go2")


@pytest.mark.parametrize("name", sorted(robots.REGISTRY))
def test_every_registered_robot_resolves_in_its_mjcf(name):
  spec = robots.get_spec(name)
  robot = robot_lib.make_robot(spec=spec)
  model = robot.model
  assert robot.num_joints == spec.num_joints == model.nu == 12 and model.nq == 19
  assert [model.joint(int(i)).name for i in np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)] == list(
      spec.joint_names)  # the MJCF holds the joints in the data's leg order
  assert [model.actuator(int(i)).name for i in robot.actuator_ids] == list(spec.actuator_names)
  colliding = sorted(model.geom(g).name for g in range(model.ngeom)
                     if model.geom_contype[g] or model.geom_conaffinity[g])
  assert colliding == sorted(list(spec.leg_names(spec.foot_pattern)) + [spec.floor_geom])  # only feet + floor
  data = mujoco.MjData(model)
  mujoco.mj_resetDataKeyframe(model, data, 0)
  mujoco.mj_kinematics(model, data)
  bottoms = data.geom_xpos[robot.foot_geom_ids, 2] - model.geom_size[robot.foot_geom_ids, 0]
  np.testing.assert_allclose(bottoms, 0.0, atol=1.5e-3)  # the home keyframe stands on its feet
  partner = mirror.make_joint_mirror(robot).partner  # left/right symmetric axes
  np.testing.assert_array_equal(partner, spec.joint_mirror_partner())
  assert np.all(model.actuator_ctrlrange[robot.actuator_ids, 1] >= robot.torque_scale * spec.torque_limit_range[1]
                - 1e-3)  # the actuators let the largest randomized limit through


def test_go2_figures(go2):
  """The Go2 MJCF carries mujoco_menagerie's figures (go2_mjx.xml / go2.xml)."""
  assert go2.total_mass == pytest.approx(15.206, abs=1e-3)
  assert go2.spec.legs == ("FR", "FL", "RR", "RL") and go2.spec.joint_parts == ("hip", "thigh", "calf")
  np.testing.assert_allclose(go2.joint_range[:3], [[-1.0472, 1.0472], [-1.5708, 3.4907], [-2.7227, -0.83776]])
  np.testing.assert_allclose(go2.joint_range[7], [-0.5236, 4.5379])  # the hind hips' range
  np.testing.assert_allclose(go2.home_joint_angles, [0.0, 0.9, -1.8] * 4)
  np.testing.assert_allclose(go2.torque_scale * go2.spec.torque_limit, [23.7, 23.7, 45.43] * 4)
  np.testing.assert_allclose(go2.model.geom_size[go2.foot_geom_ids, 0], 0.022)
  np.testing.assert_allclose(go2.model.dof_damping[go2.joint_qvel_adr], 2.0)


def test_go2_holds_its_home_pose_under_the_default_gains(go2):
  """Native MuJoCo, PD at the spec's Kp 100 / Kd 1 for 2 s: the 15 kg Go2 sags 1.5 cm (the Max 1.4 cm)."""
  model, data = go2.model, mujoco.MjData(go2.model)
  mujoco.mj_resetDataKeyframe(model, data, 0)
  q0, limit = go2.home_joint_angles, go2.torque_scale * go2.spec.torque_limit
  for _ in range(480):
    q, qd = data.qpos[go2.joint_qpos_adr], data.qvel[go2.joint_qvel_adr]
    data.ctrl[go2.actuator_ids] = np.clip(go2.spec.kp * (q0 - q) - go2.spec.kd * qd, -limit, limit)
    mujoco.mj_step(model, data)
  sag = go2.home_height - data.qpos[go2.root_qpos_adr + 2]
  assert 0.005 < sag < 0.02, sag
  np.testing.assert_allclose(data.qpos[go2.root_qpos_adr + 3], 1.0, atol=1e-3)  # upright


def test_registry_errors_and_pd_config():
  with pytest.raises(ValueError, match="unknown robot 'spot'; registered robots: \\['go2', 'max'\\]"):
    robots.get_spec("spot")
  assert robot_lib.PDConfig() == robot_lib.pd_config_for("max")  # the defaults are the default robot's
  assert robot_lib.pd_config_for("go2").torque_limit == 23.7
  with pytest.raises(ValueError, match="legs must name"):
    robots.RobotSpec("x", "x.xml", "x.xml", ("FR",), ("a", "b", "c"), (1, 1, 1), 1.0, (1.0, 1.0), 1.0, 1.0)


def test_observation_layout_names_every_slice():
  """The layout of a 12-joint robot is the paper's 126 / 210 / 257; its named slices tile both vectors."""
  layout = observations.ObservationLayout(12)
  assert (layout.proprio_size, layout.future_size, layout.policy_size, layout.critic_size) == (126, 84, 210, 257)
  assert layout.proprio_field("joint_pos") == slice(60, 72) and layout.proprio_field("joint_vel", 2) == slice(72, 84)
  assert layout.action(-1) == slice(114, 126) and layout.future_field("joint_pos", 1) == slice(21, 33)
  assert layout.privileged_field("domain").stop - layout.privileged_field("domain").start == (
      randomize.params_vector_size(12))
  covered = np.zeros(layout.critic_size, int)
  for s in layout.slices().values():
    covered[s] += 1
  np.testing.assert_array_equal(covered, 1)  # every value has exactly one name
  assert observations.ObservationLayout(8, 2).policy_size == 3 * (2 * 8 + 6 + 8) + 2 * (8 + 9)
