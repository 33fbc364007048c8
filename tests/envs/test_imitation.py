"""The stage-1 imitation env on a small synthetic library: reference replay, observation layout, early
termination, truncation, auto-reset, prioritized sampling, NaN recovery, compile count and a random-action
run. Every step-based test shares one jitted reset/step at NUM_ENVS envs (one compile)."""

from __future__ import annotations

import dataclasses
import math

import vqloco  # noqa: F401
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vqloco import rewards as vq_rewards
from vqloco import robot as robot_lib
from vqloco.envs import imitation, observations
from vqloco.motion import kinematics as kin
from vqloco.motion.clip import GAITS, MotionClip, MotionLibrary
from vqloco.motion.sampling import sample_reference

NUM_ENVS = 64
HOP_SPEED, HOP_YAW, HOP_APEX_T = 2.0, 0.3, 1.5  # m/s, rad, s
LOOP_SPEED, LOOP_PERIOD = 2.0, 1.0  # m/s, s


def _stand_clip(home: np.ndarray) -> MotionClip:
  n = 61  # 2 s at 30 fps
  return MotionClip(
      "stand", "test", 30.0, np.tile([0.0, 0.0, 0.3235], (n, 1)), np.tile([1.0, 0, 0, 0], (n, 1)),
      np.tile(home, (n, 1)), np.full(n, GAITS.index("stand"), np.int8),
  )


def _hop_clip(home: np.ndarray) -> MotionClip:
  """3 s at 60 fps: straight line at 2 m/s heading 0.3 rad, root bump to 0.6 m at t = 1.5 s."""
  t = np.arange(181) / 60.0
  z = 0.3235 + 0.2765 * np.clip(1 - ((t - HOP_APEX_T) / 0.25) ** 2, 0, None)
  x = HOP_SPEED * t
  pos = np.stack([x * math.cos(HOP_YAW), x * math.sin(HOP_YAW), z], axis=1)
  quat = np.tile(np.asarray(kin.quat_from_yaw(HOP_YAW)), (len(t), 1))
  return MotionClip("hop", "test", 60.0, pos, quat, np.tile(home, (len(t), 1)), np.full(len(t), 3, np.int8))


def _loop_clip(home: np.ndarray) -> MotionClip:
  """One looping 1 s cycle of hops: forward at 2 m/s, root bump to 0.6 m at 0.5 s, knees swinging."""
  t = np.arange(31) / 30.0
  z = 0.3235 + 0.2765 * np.clip(1 - ((t - 0.5) / 0.25) ** 2, 0, None)
  pos = np.stack([LOOP_SPEED * t, 0 * t, z], axis=1)
  joints = np.tile(home, (len(t), 1))
  joints[:, 2::3] += 0.2 * np.sin(2 * np.pi * t / LOOP_PERIOD)[:, None]
  quat = np.tile([1.0, 0, 0, 0], (len(t), 1))
  return MotionClip("loop", "test", 30.0, pos, quat, joints, np.full(len(t), 3, np.int8), loop=True)


STAND, HOP, LOOP = 0, 1, 2


@pytest.fixture(scope="module")
def env(robot):
  home = robot.home_joint_angles
  lib = MotionLibrary.from_clips([_stand_clip(home), _hop_clip(home), _loop_clip(home)], robot)
  env = imitation.ImitationEnv(lib)  # apexes by vqloco.motion.labels: hop frame 90, loop frame 15
  return env


TRACES = {"step": 0}


def _counted_step(env):
  def step(state, action):
    TRACES["step"] += 1  # runs only while jax traces (i.e. compiles) the step
    return env.step(state, action)

  return step


@pytest.fixture(scope="module")
def fns(env):
  return {
      "reset": jax.jit(jax.vmap(env.reset)),
      "step": jax.jit(jax.vmap(_counted_step(env))),
      "update": jax.jit(env.update_sampler),
  }


@pytest.fixture(scope="module")
def first(fns):
  return fns["reset"](jax.random.split(jax.random.PRNGKey(0), NUM_ENVS))


@pytest.fixture(scope="module")
def replay_fn(env):
  def replay(clip_id, time):
    ref = sample_reference(env.library, clip_id, time)
    data = env.reference_data(ref)
    heights = env.reference_ground_heights(clip_id, time)
    return env.compute_tracking(data, ref, env.obstacles_at(clip_id, time), heights)

  return jax.jit(jax.vmap(replay))


def _replay_clip(env, replay_fn, clip: int, num: int = 200):
  duration = float(env.library.duration[clip])
  times = jnp.linspace(0.0, duration * (3.0 if clip == LOOP else 1.0), num)
  return replay_fn(jnp.full(num, clip, jnp.int32), times)


@pytest.mark.parametrize("clip", [STAND, HOP, LOOP])
def test_reference_replay_scores_one_and_never_terminates(env, replay_fn, clip):
  terms, flags = _replay_clip(env, replay_fn, clip)
  worst = {name: float(jnp.min(v)) for name, v in terms.items()}
  print(f"clip {clip}: worst unscaled terms {worst}")
  for name, value in worst.items():
    assert value > 0.9999, name
  for reason, flag in flags.items():
    assert not bool(jnp.any(flag)), reason


def test_hop_obstacle_stands_under_the_apex(env):
  obstacles = env.obstacles_at(jnp.int32(HOP), jnp.float32(0.2))
  valid = np.asarray(obstacles.valid)
  assert valid.sum() == 1  # one apex; previous/next cycle slots are invalid for non-looping clips
  x = HOP_SPEED * HOP_APEX_T  # 3 m along heading 0.3 rad
  np.testing.assert_allclose(
      obstacles.center[valid][0], [x * math.cos(HOP_YAW), x * math.sin(HOP_YAW), 0.1], atol=1e-4
  )
  np.testing.assert_allclose(obstacles.yaw[valid][0], HOP_YAW, atol=1e-5)


def test_static_obstacle_table_matches_per_step_placement(env, robot):
  # Without a looping jump clip the env looks obstacles up in a per-clip table ([K] slots).
  lib = MotionLibrary.from_clips([env.library.clip(STAND), env.library.clip(HOP)], robot)
  static = imitation.ImitationEnv(lib, physics=env.physics)
  placed = static.obstacles_at(jnp.int32(HOP), jnp.float32(0.2))
  dynamic = env.obstacles_at(jnp.int32(HOP), jnp.float32(0.2))
  assert placed.center.shape == (1, 3) and dynamic.center.shape == (3, 3)
  np.testing.assert_allclose(placed.center[0], dynamic.center[np.asarray(dynamic.valid)][0], atol=1e-6)
  np.testing.assert_allclose(placed.yaw[0], HOP_YAW, atol=1e-5)
  assert not bool(static.obstacles_at(jnp.int32(STAND), jnp.float32(0.2)).valid[0])


def test_looping_obstacles_follow_the_cycles(env):
  # Apex at frame 15 = 0.5 s of a 1 s cycle moving 2 m per cycle: at t = 3.2 s (cycle 3) the obstacles
  # are those of cycles 2, 3, 4 at x = 1 + 2 k = 5, 7, 9 m.
  np.testing.assert_array_equal(env.apexes.valid, [[False], [True], [True]])
  np.testing.assert_allclose(env.apexes.time[1:, 0], [1.5, 0.5], atol=1e-6)
  obstacles = env.obstacles_at(jnp.int32(LOOP), jnp.float32(3.2))
  xs = np.sort(np.asarray(obstacles.center[np.asarray(obstacles.valid), 0]))
  np.testing.assert_allclose(xs, [5.0, 7.0, 9.0], atol=1e-4)


def test_observation_sizes_and_frame_offsets(env, first):
  assert env.observation_size == {"state": (210,), "privileged_state": (257,)}
  assert first.obs["state"].shape == (NUM_ENVS, 210)
  assert first.obs["privileged_state"].shape == (NUM_ENVS, 257)
  lib = env.library
  clip, t0 = np.asarray(first.clip_id), np.asarray(first.clip_time)
  obs = np.asarray(first.obs["state"])
  for i in range(NUM_ENVS):
    now = sample_reference(lib, clip[i], t0[i])
    p0, q0 = np.asarray(now.root_pos), np.asarray(now.root_quat)
    yaw = math.atan2(2 * (q0[0] * q0[3] + q0[1] * q0[2]), 1 - 2 * (q0[2] ** 2 + q0[3] ** 2))
    rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    # Proprio: three copies of the reference state at t0; actions zero.
    state = obs[i, :90].reshape(3, 30)
    np.testing.assert_allclose(state[0], state[2])
    np.testing.assert_allclose(state[2, :12], now.joint_pos, atol=1e-6)
    np.testing.assert_allclose(state[2, 27:30], np.asarray(kin.quat_to_matrix(q0)).T @ [0, 0, -1], atol=1e-5)
    np.testing.assert_array_equal(obs[i, 90:126], 0.0)
    for k, offset in enumerate(observations.FUTURE_OFFSETS_S):
      block = obs[i, 126 + 21 * k : 126 + 21 * (k + 1)]
      ahead = sample_reference(lib, clip[i], t0[i] + offset)
      rel = rz.T @ np.asarray(kin.quat_to_matrix(ahead.root_quat))
      np.testing.assert_allclose(block[:12], ahead.joint_pos, atol=1e-5)
      np.testing.assert_allclose(block[12:15], rz.T @ (np.asarray(ahead.root_pos) - p0), atol=1e-5)
      np.testing.assert_allclose(block[15:21], np.concatenate([rel[:, 0], rel[:, 1]]), atol=1e-5)
    critic = np.asarray(first.obs["privileged_state"][i])
    np.testing.assert_array_equal(critic[:210], obs[i])
    np.testing.assert_allclose(critic[213], p0[2], atol=1e-6)  # root height
    np.testing.assert_allclose(critic[214], t0[i] / float(lib.duration[clip[i]]) % 1.0, atol=1e-5)


def test_hop_future_offsets_hand_computed(env):
  # On the hop at t0 = 0.5 s (flat part): 0.3 s ahead is 0.6 m forward in the heading frame, same height,
  # same heading (6-D rotation of the identity); 1.0 s ahead (t = 1.5 s, the apex) is 2 m ahead, 0.2765 up.
  state = env._new_episode(jax.random.PRNGKey(0), env._sampler0, imitation.sampler_lib.make_tally(3))
  state = state.replace(clip_id=jnp.int32(HOP))
  ref, future = env._references(jnp.int32(HOP), jnp.float32(0.5))
  obs = env._observe(env.reference_data(ref), future, jnp.int32(HOP), jnp.float32(0.5),
                     state.proprio_history, state.action_history, state.domain)["state"]
  blocks = np.asarray(obs[126:]).reshape(4, 21)
  np.testing.assert_allclose(blocks[2, 12:15], [0.6, 0.0, 0.0], atol=1e-4)
  np.testing.assert_allclose(blocks[3, 12:15], [2.0, 0.0, 0.2765], atol=1e-4)
  np.testing.assert_allclose(blocks[:, 15:21], np.tile([1, 0, 0, 0, 1, 0], (4, 1)), atol=1e-5)


def _tracking(env, data, clip=STAND, time=0.5):
  ref = sample_reference(env.library, jnp.int32(clip), jnp.float32(time))
  clip, time = jnp.int32(clip), jnp.float32(time)
  heights = env.reference_ground_heights(clip, time)
  return env.compute_tracking(data, ref, env.obstacles_at(clip, time), heights)[1]


def _ref_data(env, clip=STAND, time=0.5, dpos=(0.0, 0.0, 0.0), yaw=0.0):
  ref = sample_reference(env.library, jnp.int32(clip), jnp.float32(time))
  ref = ref.replace(
      root_pos=ref.root_pos + jnp.asarray(dpos, jnp.float32),
      root_quat=kin.quat_multiply(kin.quat_from_yaw(jnp.float32(yaw)), ref.root_quat),
  )
  return env.reference_data(ref)


@pytest.mark.parametrize(
    "case, dpos, yaw, clip, time, expected",
    [
        ("root 1.1 m off", (1.1, 0, 0), 0.0, STAND, 0.5, {"root_position"}),
        ("root 0.9 m off", (0.0, 0.9, 0), 0.0, STAND, 0.5, set()),
        ("turned 0.55 pi", (0, 0, 0), 0.55 * math.pi, STAND, 0.5, {"root_orientation"}),
        ("turned 0.45 pi", (0, 0, 0), 0.45 * math.pi, STAND, 0.5, set()),
        # Standing, the thigh boxes' lowest corners are 0.1855 m up (knees), the trunk's 0.2685 m.
        ("body 0.27 m lower", (0, 0, -0.27), 0.0, STAND, 0.5, {"ground_contact"}),
        ("body 0.17 m lower", (0, 0, -0.17), 0.0, STAND, 0.5, set()),
        # Hop at t = 1.5 s with the root dropped to standing height, moved back 0.2 m along the heading:
        # the front feet stand in the obstacle. Moved back 0.5 m: clear of it.
        ("feet in the obstacle", (-0.2 * math.cos(HOP_YAW), -0.2 * math.sin(HOP_YAW), -0.2765), 0.0, HOP,
         1.5, {"obstacle"}),
        ("feet before the obstacle", (-0.5 * math.cos(HOP_YAW), -0.5 * math.sin(HOP_YAW), -0.2765), 0.0,
         HOP, 1.5, set()),
    ],
)
def test_each_termination_reason_in_a_constructed_case(env, case, dpos, yaw, clip, time, expected):
  flags = _tracking(env, _ref_data(env, clip, time, dpos, yaw), clip, time)
  triggered = {reason for reason, flag in flags.items() if bool(flag)}
  assert triggered == expected, case


def test_thigh_or_trunk_on_the_ground_terminates(env, robot):
  # Lowering the standing robot by 0.19 m puts the thigh boxes' lowest corners at 0.1855 - 0.19 =
  # -0.0045 m (touching) while the trunk's stays at 0.0785 m; by 0.27 m the trunk's is at -0.0015 m.
  from vqloco.envs import obstacles as obstacles_lib

  ids = np.concatenate([[robot.trunk_geom_id], robot.thigh_geom_ids])
  half = jnp.asarray(robot.model.geom_size[ids])
  for drop, trunk_z, thigh_z in ((0.19, 0.0785, -0.0045), (0.27, -0.0015, -0.0845)):
    data = _ref_data(env, dpos=(0, 0, -drop))
    assert bool(_tracking(env, data)["ground_contact"])
    lowest = np.asarray(obstacles_lib.box_lowest_z(data.geom_xpos[ids], data.geom_xmat[ids], half))
    np.testing.assert_allclose(lowest, [trunk_z] + [thigh_z] * 4, atol=2e-4)
  # Not while the reference's own boxes are on the ground (crouching, sitting): allowance 5 cm.
  ref = sample_reference(env.library, jnp.int32(STAND), jnp.float32(0.5))
  data, obstacles = _ref_data(env, dpos=(0, 0, -0.27)), env.obstacles_at(jnp.int32(STAND), jnp.float32(0.5))
  for ref_low, expected in ((0.06, True), (0.05, False), (-0.1, False)):  # eps + allowance = 0.055 m
    flags = env.compute_tracking(data, ref, obstacles, jnp.full(5, ref_low))[1]
    assert bool(flags["ground_contact"]) is expected, ref_low
  np.testing.assert_allclose(env.reference_ground_heights(jnp.int32(STAND), jnp.float32(0.5)),
                             [0.2685] + [0.1855] * 4, atol=2e-4)


def _like(first, **changes):
  """``first`` with ``changes``, checked to keep every leaf's type (so the jitted step does not recompile)."""
  state = first.replace(**changes)
  for new, old in zip(jax.tree.leaves(state), jax.tree.leaves(first)):
    assert jax.typeof(new) == jax.typeof(old), (jax.typeof(new), jax.typeof(old))
  return state


def test_termination_through_step_is_counted_and_resets(env, fns, first):
  data = first.pipeline_state
  moved = data.replace(qpos=data.qpos.at[:, 0].add(1.5))  # every root 1.5 m off its reference
  state = fns["step"](_like(first, pipeline_state=moved), jnp.zeros((NUM_ENVS, 12)))
  assert np.all(np.asarray(state.done) == 1.0)
  assert np.all(np.asarray(state.metrics["termination/root_position"]) == 1.0)
  assert np.all(np.asarray(state.truncation) == 0.0)
  # Really reset: fresh episodes with new clip times and domain parameters, not a cached first state.
  assert np.all(np.asarray(state.episode.length) == 0)
  assert np.all(np.asarray(state.clip_time) != np.asarray(first.clip_time))
  assert np.all(np.asarray(state.domain.friction) != np.asarray(first.domain.friction))
  assert len(np.unique(np.asarray(state.clip_time))) == NUM_ENVS
  # The new state is the reference at the new time, and final_obs keeps the finished episode's last obs.
  root = np.asarray(state.pipeline_state.qpos[:, :3])
  ref = jax.vmap(lambda c, t: sample_reference(env.library, c, t))(state.clip_id, state.clip_time)
  np.testing.assert_allclose(root, ref.root_pos, atol=1e-5)
  assert not np.allclose(np.asarray(state.final_obs["state"]), np.asarray(state.obs["state"]))
  # The tally counted every finished episode, per clip.
  clips_before = np.bincount(np.asarray(first.clip_id), minlength=3)
  np.testing.assert_array_equal(np.asarray(state.tally.count).sum(axis=0), clips_before)


def test_clip_end_is_a_truncation(env, fns, first):
  # Put every env on the standing clip one step before its end (clip_steps = 1): a truncation, no
  # termination (the stance holds for one step).
  episode = first.episode.replace(clip_steps=jnp.ones(NUM_ENVS, jnp.int32))
  stand = jnp.full(NUM_ENVS, STAND, jnp.int32)
  end = jnp.full(NUM_ENVS, 1.95, jnp.float32)
  data = jax.vmap(lambda t: env.reference_data(sample_reference(env.library, STAND, t)))(end)
  state = _like(first, episode=episode, clip_id=stand, clip_time=end, pipeline_state=data)
  out = fns["step"](state, jnp.zeros((NUM_ENVS, 12)))
  np.testing.assert_array_equal(out.done, 1.0)
  np.testing.assert_array_equal(out.truncation, 1.0)
  np.testing.assert_array_equal(out.info["truncation"], 1.0)
  np.testing.assert_array_equal(out.metrics["truncation/clip_end"], 1.0)
  for reason in imitation.TERMINATION_REASONS:
    np.testing.assert_array_equal(out.metrics[f"termination/{reason}"], 0.0)
  # One step of near-perfect standing: R̄ = r / r_max over 1 possible step.
  assert float(jnp.min(out.metrics["episode/normalized_return"])) > 0.8


def test_nan_physics_is_reset_without_poisoning_the_batch(env, fns, first):
  actions = jnp.zeros((NUM_ENVS, 12))
  clean = fns["step"](first, actions)
  data = first.pipeline_state
  poisoned = _like(first, pipeline_state=data.replace(qvel=data.qvel.at[3, 7].set(jnp.nan)))
  out = fns["step"](poisoned, actions)
  assert float(out.done[3]) == 1.0 and float(out.metrics["termination/non_finite"][3]) == 1.0
  assert float(out.metrics["termination/non_finite"].sum()) == 1.0
  for leaf in jax.tree.leaves(out):
    if jnp.issubdtype(leaf.dtype, jnp.floating):
      assert bool(jnp.all(jnp.isfinite(leaf))), "a non-finite value survived the reset"
  others = np.arange(NUM_ENVS) != 3
  np.testing.assert_allclose(out.pipeline_state.qpos[others], clean.pipeline_state.qpos[others], atol=1e-6)
  np.testing.assert_allclose(out.reward[others], clean.reward[others], atol=1e-6)
  assert float(out.reward[3]) == 0.0


def test_feedback_policy_stands_on_the_standing_clip(env, fns, first):
  # A hand-written Δq̇ policy from the observation alone: a = (q_ref(+0.03 s) − q) / Δt − q̇ makes the PD
  # target q* = q + (q̇ + a) Δt equal the reference's next angles. On the standing clip (with pushes and
  # randomized limits on) the robot stays up and scores high.
  dt = env.dt
  stand = jnp.full(NUM_ENVS, STAND, jnp.int32)
  start = jnp.zeros(NUM_ENVS, jnp.float32)
  data = jax.vmap(lambda t: env.reference_data(sample_reference(env.library, STAND, t)))(start)
  state = _like(first, clip_id=stand, clip_time=start, pipeline_state=data,
                episode=first.episode.replace(clip_steps=jnp.full(NUM_ENVS, 60, jnp.int32)))
  rewards = []
  for _ in range(45):
    obs = state.obs["state"]
    action = (obs[:, 126:138] - obs[:, 60:72]) / dt - obs[:, 72:84]
    state = fns["step"](state, action)
    rewards.append(np.asarray(state.reward))
  rewards = np.stack(rewards)
  print(f"standing feedback policy: mean reward {rewards.mean():.3f}, min {rewards.min():.3f}, stance-foot slip "
        f"{float(jnp.mean(state.metrics['env/stance_slip_speed'])):.4f} m/s")
  assert float(jnp.sum(state.metrics["episode/done"])) == 0.0 and np.all(np.asarray(state.clip_id) == STAND)
  assert rewards.mean() > 0.85
  # The foot-slip shaping term is off by default: the reward is the imitation reward alone.
  np.testing.assert_array_equal(np.asarray(state.metrics["reward/reward_foot_slip"]), 0.0)
  np.testing.assert_allclose(np.asarray(state.reward), np.asarray(state.metrics["reward/imitation"]), rtol=1e-6)
  assert float(jnp.max(state.metrics["env/stance_slip_speed"])) < 0.05  # m/s: standing feet stay planted


def test_foot_slip_of_planted_and_sliding_reference_feet(env):
  # Consecutive reference poses: the standing clip's feet are planted; the synthetic looping clip moves its
  # root at 2 m/s with the legs near home, so whenever its feet are down they slide at about that speed.
  def slip(clip, time):
    ref0, ref1 = (sample_reference(env.library, clip, t) for t in (time, time + env.dt))
    return env.compute_foot_slip(env.reference_data(ref0), env.reference_data(ref1))

  times = jnp.linspace(0.0, 1.0, 30)
  fn = jax.jit(jax.vmap(slip, in_axes=(None, 0)))
  stand_terms, stand_speed = fn(jnp.int32(STAND), times)
  loop_terms, loop_speed = fn(jnp.int32(LOOP), times)
  print(f"stance-foot slip of the reference: stand max {float(jnp.max(stand_speed)):.4f}, loop max "
        f"{float(jnp.max(loop_speed)):.3f} m/s")
  assert float(jnp.max(stand_speed)) < 1e-3
  assert float(jnp.min(stand_terms["reward_foot_slip"])) > 0.999
  assert 1.5 < float(jnp.max(loop_speed)) < 2.5
  assert float(jnp.min(loop_terms["reward_foot_slip"])) < 0.01


def test_foot_slip_term_adds_to_the_reward_but_not_the_imitation_return(env, first):
  config = dataclasses.replace(env.config, foot_slip=vq_rewards.FootSlipRewardConfig(scale=0.2, coef=40.0))
  shaped = imitation.ImitationEnv(env.library, config)
  out = jax.jit(jax.vmap(shaped.step))(first, jnp.zeros((NUM_ENVS, 12)))
  m = jax.device_get(out.metrics)
  imitation_reward = sum(m[f"reward/{n}"] for n in vq_rewards.REWARD_NAMES)
  np.testing.assert_allclose(m["reward/imitation"], imitation_reward, rtol=1e-5)
  np.testing.assert_allclose(np.asarray(out.reward), imitation_reward + m["reward/reward_foot_slip"], rtol=1e-5)
  assert np.all((m["reward/reward_foot_slip"] >= 0.0) & (m["reward/reward_foot_slip"] <= 0.2 + 1e-6))
  assert np.any(m["reward/reward_foot_slip"] > 0.1)  # the standing clip's envs
  alive = np.asarray(out.done) == 0
  np.testing.assert_allclose(
      np.asarray(out.episode.imitation_return)[alive], imitation_reward[alive] / config.reward.max_reward, rtol=1e-5
  )


def test_prioritized_sampler_updates_from_finished_episodes(env, fns, first):
  data = first.pipeline_state
  moved = _like(first, pipeline_state=data.replace(qpos=data.qpos.at[:, 0].add(1.5)))
  failed = fns["step"](moved, jnp.zeros((NUM_ENVS, 12)))
  updated = fns["update"](failed)
  clip = np.asarray(first.clip_id)
  counts = np.bincount(clip, minlength=3)
  np.testing.assert_array_equal(np.asarray(updated.sampler.episodes[0]), counts)
  np.testing.assert_array_equal(np.asarray(updated.tally.count), 0.0)
  # Each clip's statistic is the mean R̄ of its episodes (first batch); scores 1 / max(R̄, 0.05).
  ret = np.asarray(failed.metrics["episode/normalized_return"])
  mean = np.array([ret[clip == c].mean() for c in range(3)])
  np.testing.assert_allclose(updated.sampler.normalized_return[0], mean, rtol=1e-5)
  score = 1.0 / np.maximum(mean, env.config.sampler.floor)
  np.testing.assert_allclose(env.clip_probabilities(updated), score / score.sum(), rtol=1e-5)
  print(f"R̄ per clip after one failed step {mean.round(4).tolist()} -> "
        f"p {(score / score.sum()).round(3).tolist()}")


def test_sampler_update_sums_tallies_over_the_device_axis(env, fns, first):
  """Split over 2 'devices' (a named vmap axis), every device gets the statistics of the whole batch."""
  data = first.pipeline_state
  moved = _like(first, pipeline_state=data.replace(qpos=data.qpos.at[:, 0].add(1.5)))
  failed = fns["step"](moved, jnp.zeros((NUM_ENVS, 12)))
  whole = fns["update"](failed)
  halves = jax.tree.map(lambda x: x.reshape((2, NUM_ENVS // 2) + x.shape[1:]), failed)
  split = jax.jit(jax.vmap(lambda s: env.update_sampler(s, axis_name="devices"), axis_name="devices"))(halves)
  for device in range(2):
    np.testing.assert_allclose(split.sampler.normalized_return[device, 0], whole.sampler.normalized_return[0],
                               rtol=1e-6)
    np.testing.assert_array_equal(split.sampler.episodes[device, 0], whole.sampler.episodes[0])


def test_random_actions_300_steps_one_compile_no_nan(env, fns, first):
  key = jax.random.PRNGKey(1)
  state, dones, finite = first, 0.0, True
  cached = fns["step"]._cache_size()
  for i in range(300):
    action = 2.0 * jax.random.normal(jax.random.fold_in(key, i), (NUM_ENVS, 12))
    state = fns["step"](state, action)
    dones += float(jnp.sum(state.done))
    finite &= bool(jnp.all(jnp.isfinite(state.obs["privileged_state"]))) and bool(
        jnp.all(jnp.isfinite(state.reward))
    )
  reasons = {
      k: float(v.sum()) for k, v in state.metrics.items() if k.startswith(("termination", "truncation"))
  }
  print(f"300 random steps x {NUM_ENVS} envs: {dones:.0f} episodes ended; last-step reasons {reasons}")
  assert finite
  assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree.leaves(state.pipeline_state)
             if jnp.issubdtype(leaf.dtype, jnp.floating))
  assert dones > 0
  # One trace (= one compile) for every step of every test in this module, none added by the loop.
  assert TRACES["step"] == 1
  assert fns["step"]._cache_size() == max(cached, 1)


@pytest.mark.data
def test_real_max_clips_replay_scores_one_and_clears_the_obstacles(shared_data, robot):
  from vqloco.motion import formats

  files = sorted((shared_data / "lifelike_max_motions").glob("*_ret.txt"))
  assert len(files) == 13
  lib = MotionLibrary.from_clips([formats.load_max_json(f) for f in files], robot)
  env = imitation.ImitationEnv(lib)
  apexes = dict(zip(lib.names, np.asarray(env.apexes.valid).sum(axis=1).tolist()))
  assert apexes["dog_jump_002_ret"] == 3 and apexes["dog_jump_high_002_ret"] == 4
  assert sum(apexes.values()) == 13  # 3 + 3 + 3 + 4, none in the other clips

  def replay(clip_id, time):
    ref = sample_reference(lib, clip_id, time)
    heights = env.reference_ground_heights(clip_id, time)
    return env.compute_tracking(env.reference_data(ref), ref, env.obstacles_at(clip_id, time), heights)

  replay_fn = jax.jit(jax.vmap(replay))
  worst, flagged = {}, {}
  for c in range(lib.num_clips):
    times = jnp.linspace(0.0, float(lib.duration[c]), 512)
    terms, flags = replay_fn(jnp.full(512, c, jnp.int32), times)
    worst[lib.names[c]] = min(float(jnp.min(v)) for v in terms.values())
    flagged[lib.names[c]] = {r: int(jnp.sum(f)) for r, f in flags.items() if int(jnp.sum(f))}
  print(f"real clips: worst unscaled term per clip {worst}; flagged frames {flagged}")
  assert not any(flagged.values())  # no termination reason fires, jump obstacles cleared
  assert min(worst.values()) > 0.98  # < 1 only from interpolating FK feet between fast frames


def test_brax_api_and_vmap_wrapper(env, first):
  from brax.envs import base as brax_env
  from brax.envs.wrappers.training import VmapWrapper

  assert isinstance(env, brax_env.Env) and isinstance(first, brax_env.State)
  assert env.action_size == 12 and env.backend == "mjx" and env.dt == pytest.approx(1 / 30)
  wrapped = VmapWrapper(env, batch_size=4)
  state = jax.jit(wrapped.reset)(jax.random.PRNGKey(3))
  assert state.obs["state"].shape == (4, 210) and state.info["truncation"].shape == (4,)
  assert isinstance(state.pipeline_state, type(first.pipeline_state))


@pytest.mark.parametrize("space, scale, prior", [("delta_qdot", 1.0, 0.0), ("delta_qdot", 10.0, 1.0),
                                                 ("delta_q", 0.5, 0.5), ("absolute", 2.0, 1.0)])
def test_teacher_action_tracks_the_nearest_future_reference(env, first, space, scale, prior):
  """The kickstarting teacher's action, scaled and through the prior, gives PD targets q* = q_ref(t+0.03)."""
  import dataclasses  # noqa: PLC0415

  cfg = dataclasses.replace(env.config, action_space=space, action_scale=scale, action_prior_gain=prior)
  teacher_env = imitation.ImitationEnv(env.library, cfg, physics=env.physics, apex_frames=None)
  obs = np.asarray(first.obs["state"])
  proprio, future = obs[:, :126], obs[:, 126:]
  action = teacher_env.teacher_action(jnp.asarray(proprio), jnp.asarray(future))
  q, qd = proprio[:, 60:72], proprio[:, 72:84]  # the latest proprio state (t)
  home = jnp.asarray(env.physics.robot.home_joint_angles, jnp.float32)
  q_target, _ = robot_lib.compute_pd_targets(space, scale * action, q, qd, env.dt, prior_gain=prior,
                                             home_q=home)
  np.testing.assert_allclose(q_target, future[:, :12], atol=1e-5)


@pytest.mark.parametrize("time, expected", [(1.5, True), (1.3, True), (1.2, False), (1.8, False)])
def test_obstacles_end_episodes_only_near_their_apex(env, time, expected):
  """The robot with its front feet in the hop's obstacle (the "feet in the obstacle" pose at the apex, 1.5 s):
  a termination within ObstacleConfig.active_window_s = 0.25 s of the apex only."""
  dpos = (-0.2 * math.cos(HOP_YAW), -0.2 * math.sin(HOP_YAW), -0.2765)
  data = _ref_data(env, HOP, 1.5, dpos)
  clip, t = jnp.int32(HOP), jnp.float32(time)
  ref = sample_reference(env.library, clip, t)
  flags = env.compute_tracking(data, ref, env.active_obstacles(clip, t), env.reference_ground_heights(clip, t))[1]
  assert bool(flags["obstacle"]) == expected
  assert bool(env.obstacles_at(clip, t).valid[0])  # the obstacle itself is always placed


def test_start_time_bins_record_where_each_episode_started(env):
  """With ``sampler.start_bins`` = 4, an episode that ends is tallied in the bin of its start time, and the
  update gives each (clip, bin) the mean R̄ of the episodes that started there."""
  config = dataclasses.replace(env.config, sampler=dataclasses.replace(env.config.sampler, start_bins=4))
  binned = imitation.ImitationEnv(env.library, config)
  n = 16
  first = jax.jit(jax.vmap(binned.reset))(jax.random.split(jax.random.PRNGKey(3), n))
  assert first.sampler.bin_return.shape == (n, 3, 4) and first.tally.bin_count.shape == (n, 3, 4)
  data = first.pipeline_state
  moved = first.replace(pipeline_state=data.replace(qpos=data.qpos.at[:, 0].add(1.5)))
  failed = jax.jit(jax.vmap(binned.step))(moved, jnp.zeros((n, 12)))
  assert np.all(np.asarray(failed.done) == 1.0)
  lib = binned.library
  clip, start = np.asarray(first.clip_id), np.asarray(first.clip_time)
  span = np.where(np.asarray(lib.loop)[clip], np.asarray(lib.duration)[clip],
                  np.maximum(np.asarray(lib.duration)[clip] - binned.dt, 0.0))
  bins = np.minimum((start / span * 4).astype(int), 3)
  expected = np.zeros((3, 4))
  np.add.at(expected, (clip, bins), 1.0)
  np.testing.assert_array_equal(np.asarray(failed.tally.bin_count).sum(axis=0), expected)
  updated = jax.jit(binned.update_sampler)(failed)
  ret = np.asarray(failed.metrics["episode/normalized_return"])
  for c, b in zip(*np.nonzero(expected)):
    np.testing.assert_allclose(updated.sampler.bin_return[0, c, b], ret[(clip == c) & (bins == b)].mean(),
                               rtol=1e-5)
  assert np.all(np.asarray(updated.sampler.bin_return)[0][expected == 0] == 0.0)
