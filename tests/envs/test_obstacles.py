"""Jump obstacles and geometric contact tests: parity with MuJoCo's own geom distance, and hand cases on
the robot's home pose."""

from __future__ import annotations

import math

import vqloco  # noqa: F401
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from vqloco import robot as robot_lib
from vqloco.envs import obstacles as obs_lib

_PAIR_XML = """
<mujoco>
  <worldbody>
    <body name="a" mocap="true"><geom name="box_a" type="box" size="0.1 0.1 0.1"/></body>
    <body name="b" mocap="true"><geom name="box_b" type="box" size="0.1 0.1 0.1"/></body>
    <body name="s" mocap="true"><geom name="ball" type="sphere" size="0.05"/></body>
  </worldbody>
</mujoco>
"""
NUM_PAIRS = 400


def _random_quat(rng: np.random.Generator) -> np.ndarray:
  q = rng.normal(size=4)
  return q / np.linalg.norm(q)


@pytest.fixture(scope="module")
def random_pairs():
  """Random box/box and sphere/box poses with MuJoCo's signed distance of each pair."""
  model = mujoco.MjModel.from_xml_string(_PAIR_XML)
  data = mujoco.MjData(model)
  rng = np.random.default_rng(0)
  out = {k: [] for k in ("ca", "ra", "ha", "cb", "rb", "hb", "ps", "rs", "d_box", "d_sphere")}
  for _ in range(NUM_PAIRS):
    ha, hb = rng.uniform(0.01, 0.3, 3), rng.uniform(0.01, 0.3, 3)
    model.geom_size[0], model.geom_size[1] = ha, hb
    model.geom_size[2, 0] = rs = rng.uniform(0.01, 0.1)
    for g, h in ((0, ha), (1, hb)):
      model.geom_rbound[g] = np.linalg.norm(h)
    model.geom_rbound[2] = rs
    data.mocap_pos[:] = rng.uniform(-0.4, 0.4, (3, 3))
    for b in range(3):
      data.mocap_quat[b] = _random_quat(rng)
    mujoco.mj_kinematics(model, data)
    out["d_box"].append(mujoco.mj_geomDistance(model, data, 0, 1, 10.0, None))
    out["d_sphere"].append(mujoco.mj_geomDistance(model, data, 2, 1, 10.0, None))
    for key, value in (("ca", data.geom_xpos[0]), ("cb", data.geom_xpos[1]), ("ps", data.geom_xpos[2])):
      out[key].append(value.copy())
    out["ra"].append(data.geom_xmat[0].reshape(3, 3).copy())
    out["rb"].append(data.geom_xmat[1].reshape(3, 3).copy())
    out["ha"].append(ha)
    out["hb"].append(hb)
    out["rs"].append(rs)
  return {k: np.asarray(v) for k, v in out.items()}


def test_box_box_overlap_matches_mujoco_distance(random_pairs):
  p = random_pairs
  hit = np.asarray(
      obs_lib.boxes_overlap(*(jnp.asarray(p[k]) for k in ("ca", "ra", "ha", "cb", "rb", "hb")))
  )
  clear = np.abs(p["d_box"]) > 1e-3  # leave out grazing pairs
  agree = hit[clear] == (p["d_box"][clear] < 0)
  print(f"box-box: {clear.sum()} pairs, {int((p['d_box'][clear] < 0).sum())} overlapping, "
        f"{int((~agree).sum())} disagreements")
  assert clear.sum() > 350 and 50 < (p["d_box"][clear] < 0).sum() < clear.sum() - 50
  assert agree.all()


def test_sphere_box_overlap_matches_mujoco_distance(random_pairs):
  p = random_pairs
  hit = np.asarray(
      obs_lib.sphere_box_overlap(*(jnp.asarray(p[k]) for k in ("ps", "rs", "cb", "rb", "hb")))
  )
  clear = np.abs(p["d_sphere"]) > 1e-3
  assert clear.sum() > 350 and (p["d_sphere"][clear] < 0).sum() > 30
  np.testing.assert_array_equal(hit[clear], p["d_sphere"][clear] < 0)


def test_parallel_boxes_face_to_face():
  # Two unit-aligned boxes, half-size 0.1, centres 0.19 apart overlap; 0.21 apart do not.
  eye, h = jnp.eye(3), jnp.full(3, 0.1)
  assert bool(obs_lib.boxes_overlap(jnp.zeros(3), eye, h, jnp.array([0.19, 0.0, 0.0]), eye, h))
  assert not bool(obs_lib.boxes_overlap(jnp.zeros(3), eye, h, jnp.array([0.21, 0.0, 0.0]), eye, h))


def test_lowest_corner_of_a_tilted_box():
  # Box half-sizes (0.2, 0.1, 0.05) rolled 90° about x: z extent is the y half-size 0.1; pitched 30°
  # about y: 0.2 sin30 + 0.05 cos30 = 0.1 + 0.0433 = 0.1433.
  h = jnp.array([0.2, 0.1, 0.05])
  roll = jnp.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
  a = math.radians(30)
  pitch = jnp.array([[math.cos(a), 0, math.sin(a)], [0, 1.0, 0], [-math.sin(a), 0, math.cos(a)]])
  c = jnp.array([0.0, 0.0, 0.5])
  assert float(obs_lib.box_lowest_z(c, roll, h)) == pytest.approx(0.4, abs=1e-6)
  assert float(obs_lib.box_lowest_z(c, pitch, h)) == pytest.approx(0.5 - 0.143301, abs=1e-6)
  assert bool(obs_lib.boxes_touch_ground(c - jnp.array([0, 0, 0.355]), pitch, h, 0.005))
  assert not bool(obs_lib.boxes_touch_ground(c - jnp.array([0, 0, 0.345]), pitch, h, 0.005))


def _yaw_quat(yaw: float) -> np.ndarray:
  return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def test_apex_table_pads_clips():
  table = obs_lib.make_apex_table([np.array([60, 240]), np.zeros(0, int)], [120.0, 30.0])
  assert table.num_slots == 2 and table.valid.tolist() == [[True, True], [False, False]]
  np.testing.assert_allclose(table.time[0], [0.5, 2.0])  # 60 / 120, 240 / 120
  with pytest.raises(ValueError, match="slots"):
    obs_lib.make_apex_table([np.arange(3)], [30.0], num_slots=2)
  with pytest.raises(ValueError, match="frame rates"):
    obs_lib.make_apex_table([np.arange(3)], [30.0, 60.0])


def test_obstacles_stand_on_the_ground_under_the_apex():
  config = obs_lib.ObstacleConfig()
  root = jnp.array([[1.0, 2.0, 0.6], [3.0, 0.0, 0.7]])
  quat = jnp.asarray(np.stack([_yaw_quat(0.5), _yaw_quat(-1.0)]))
  placed = obs_lib.place_obstacles(root, quat, jnp.array([True, False]), config)
  np.testing.assert_allclose(placed.center, [[1.0, 2.0, 0.1], [3.0, 0.0, 0.1]])
  np.testing.assert_allclose(placed.yaw, [0.5, -1.0], atol=1e-6)
  np.testing.assert_allclose(placed.half_size, [0.01, 0.25, 0.1])
  assert placed.valid.tolist() == [True, False]
  off = obs_lib.place_obstacles(root, quat, jnp.array([True, True]), obs_lib.ObstacleConfig(enabled=False))
  assert not bool(jnp.any(off.valid))
  with pytest.raises(ValueError, match="size"):
    obs_lib.ObstacleConfig(size=(0.02, 0.5))


@pytest.fixture(scope="module")
def home_geoms(robot):
  """Robot geoms (boxes: trunk, thighs, calves; spheres: feet) at the home pose, from MuJoCo C."""
  data = mujoco.MjData(robot.model)
  data.qpos[:] = robot.home_qpos
  mujoco.mj_kinematics(robot.model, data)
  boxes = np.concatenate([[robot.trunk_geom_id], robot.thigh_geom_ids, robot.calf_geom_ids])
  return dict(
      box_center=jnp.asarray(data.geom_xpos[boxes]),
      box_rot=jnp.asarray(data.geom_xmat[boxes].reshape(-1, 3, 3)),
      box_half=jnp.asarray(robot.model.geom_size[boxes]),
      sphere_center=jnp.asarray(data.geom_xpos[robot.foot_geom_ids]),
      sphere_radius=jnp.asarray(robot.model.geom_size[robot.foot_geom_ids, 0]),
  )


def _one_obstacle(x: float, y: float, yaw: float) -> obs_lib.Obstacles:
  return obs_lib.place_obstacles(
      jnp.array([[x, y, 0.6]]), jnp.asarray(_yaw_quat(yaw)[None]), jnp.array([True]), obs_lib.ObstacleConfig()
  )


@pytest.mark.parametrize(
    "x, y, yaw, hit",
    [
        # Home stance: front feet at x ≈ +0.20 m, front knees ≈ +0.03 m (0.19 m high), hind feet ≈ -0.19 m,
        # legs at y = ±0.15 m, trunk bottom 0.27 m (above the 0.2 m box).
        (0.20, 0.0, 0.0, True),  # under the front feet
        (-0.19, 0.0, 0.0, True),  # under the hind feet
        (-0.08, 0.0, 0.0, False),  # between front calves and hind feet
        (0.60, 0.0, 0.0, False),  # in front of the robot
        (-0.08, 0.0, math.pi / 2, False),  # turned along the body, between the legs (y = 0)
        (-0.08, 0.15, math.pi / 2, True),  # turned, under the left legs
        # Beside the left feet (centre y = 0.15, radius 0.025: they reach y = 0.175):
        (0.20, 0.42, 0.0, True),  # box spans y in [0.17, 0.67]: 5 mm into the feet
        (0.20, 0.43, 0.0, False),  # box spans y in [0.18, 0.68]: 5 mm clear
    ],
)
def test_robot_home_pose_hits_and_misses(home_geoms, x, y, yaw, hit):
  got = obs_lib.robot_touches_obstacles(**home_geoms, obstacles=_one_obstacle(x, y, yaw))
  assert bool(got) is hit


def test_invalid_slots_are_ignored(home_geoms):
  obstacle = _one_obstacle(0.2, 0.0, 0.0)
  assert bool(obs_lib.robot_touches_obstacles(**home_geoms, obstacles=obstacle))
  off = obstacle.replace(valid=jnp.zeros_like(obstacle.valid))
  assert not bool(obs_lib.robot_touches_obstacles(**home_geoms, obstacles=off))


def test_home_pose_does_not_touch_the_ground_but_a_low_trunk_does(home_geoms):
  c, r, h = home_geoms["box_center"], home_geoms["box_rot"], home_geoms["box_half"]
  lowest = np.asarray(obs_lib.box_lowest_z(c, r, h))
  print(f"home pose lowest box corners (trunk, thighs): {lowest[:5].round(4).tolist()}")
  assert not np.any(np.asarray(obs_lib.boxes_touch_ground(c[:5], r[:5], h[:5], 0.005)))
  low = c.at[0, 2].set(0.05)  # trunk centre 5 cm up: its bottom (half height 5.5 cm) is below ground
  assert bool(obs_lib.boxes_touch_ground(low[0], r[0], h[0], 0.005))
