"""The stage-2 gait-activation env: observation layout and sizes, target ranges and re-sampling, external
(stick) targets, falls with the sitting allowance, truncation, auto-reset, and a random-action run. Every
step-based test shares one jitted reset/step at NUM_ENVS envs (one compile)."""

from __future__ import annotations

import math

import vqloco  # noqa: F401
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from vqloco import commands
from vqloco.envs import gait_activation as ga
from vqloco.envs import observations
from vqloco.motion import kinematics as kin

NUM_ENVS = 64
TRACES = {"step": 0}
# A sitting pose: trunk pitched 0.5 rad nose-up at 0.15 m, hind thighs at 1.8 rad, hind knees at 1 rad
# (calves folded up, hind feet 16 cm high). By MuJoCo C (below), the hind thigh boxes reach 1.4 cm into the
# ground while the trunk stays 3.4 cm and the front thighs 5.2 cm above it.
SIT_PITCH, SIT_Z, SIT_THIGH, SIT_KNEE = -0.5, 0.15, 1.8, 1.0


@pytest.fixture(scope="module")
def env(physics):
  return ga.GaitActivationEnv(physics=physics)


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
      "set_targets": jax.jit(jax.vmap(env.set_targets)),
  }


@pytest.fixture(scope="module")
def first(fns):
  return fns["reset"](jax.random.split(jax.random.PRNGKey(0), NUM_ENVS))


def _like(first, **changes):
  """``first`` with ``changes``, checked to keep every leaf's type (so the jitted step does not recompile)."""
  state = first.replace(**changes)
  for new, old in zip(jax.tree.leaves(state), jax.tree.leaves(first)):
    assert jax.typeof(new) == jax.typeof(old), (jax.typeof(new), jax.typeof(old))
  return state


def _yaw(state) -> np.ndarray:
  return np.asarray(kin.yaw_of_quat(state.pipeline_state.qpos[..., 3:7]))


def test_observation_sizes_and_layout(env, first, robot):
  assert env.observation_size == {"state": (126,), "context": (6,), "privileged_state": (179,)}
  for name, (size,) in env.observation_size.items():
    assert first.obs[name].shape == (NUM_ENVS, size), name
  # sᵖ is stage 1's 126: three proprio states of the home pose (gravity (0, 0, -1): upright), zero actions.
  proprio = np.asarray(first.obs["state"][:, :90]).reshape(NUM_ENVS, 3, 30)
  np.testing.assert_allclose(proprio[:, :, :12], np.broadcast_to(robot.home_joint_angles, (NUM_ENVS, 3, 12)),
                             atol=1e-6)
  np.testing.assert_allclose(proprio[:, :, 27:30], np.broadcast_to([0, 0, -1.0], (NUM_ENVS, 3, 3)), atol=1e-6)
  np.testing.assert_array_equal(first.obs["state"][:, 90:], 0.0)
  # ... built exactly as stage 1 builds the first 126 values of its policy observation.
  stage1 = observations.assemble_observation(first.proprio_history[0], first.action_history[0] + 0.5,
                                             jnp.zeros((4, 21)), jnp.zeros(47))["state"]
  env0 = jax.tree.map(lambda x: x[0], first)
  ours = env._observe(env0.pipeline_state, env0.targets, env0.proprio_history, env0.action_history + 0.5,
                      env0.domain)
  np.testing.assert_array_equal(ours["state"], stage1[:126])
  # sᶜ at rest: velocity 0, home height 0.3235 m, target velocity v_d (cos, sin)(θ_d − yaw), target height.
  t = first.targets
  rel = np.asarray(t.direction) - _yaw(first)
  expected = np.stack([0 * rel, 0 * rel, np.full_like(rel, 0.3235), np.asarray(t.speed) * np.cos(rel),
                       np.asarray(t.speed) * np.sin(rel), np.asarray(t.height)], axis=-1)
  np.testing.assert_allclose(first.obs["context"], expected, atol=1e-5)
  # The critic sees sᵖ, sᶜ and stage 1's privileged block (its clock = hold time left / 4 s).
  critic = np.asarray(first.obs["privileged_state"])
  np.testing.assert_array_equal(critic[:, :132],
                                np.concatenate([first.obs["state"], first.obs["context"]], -1))
  np.testing.assert_allclose(critic[:, 132 + 3], 0.3235, atol=1e-6)  # root height
  np.testing.assert_allclose(critic[:, 132 + 4], np.asarray(t.steps_left) / 120, atol=1e-6)
  assert critic.shape[1] == 132 + observations.ObservationLayout(12).privileged_size == 132 + 47


def test_targets_in_range(first):
  t = first.targets
  direction, speed, height = (np.asarray(x) for x in (t.direction, t.speed, t.height))
  assert np.all((direction >= 0) & (direction < 2 * math.pi)) and np.ptp(direction) > 4.0
  assert np.all((speed >= 0) & (speed <= 3.0)) and np.ptp(speed) > 2.0
  assert set(np.round(height.astype(np.float64), 6).tolist()) == {0.1, 0.3, 0.5}
  # Hold times U(1.5, 4) s = 45..120 control steps; headings U(0, 2π).
  assert np.all((np.asarray(t.steps_left) >= 45) & (np.asarray(t.steps_left) <= 120))
  assert not np.any(np.asarray(t.external))
  assert np.ptp(_yaw(first)) > 4.0


def test_sit_targets_can_have_their_own_speed_range(physics):
  cfg = ga.GaitActivationEnvConfig(targets=ga.TargetConfig(sit_speed_range=(0.0, 0.2)))
  env = ga.GaitActivationEnv(cfg, physics=physics)
  t = jax.jit(jax.vmap(env.sample_targets))(jax.random.split(jax.random.PRNGKey(1), 600))
  speed, height = np.asarray(t.speed), np.asarray(t.height)
  sit = np.isclose(height, 0.1)
  assert 150 < sit.sum() < 250  # still a third of the targets
  assert np.all((speed[sit] >= 0) & (speed[sit] <= 0.2))
  assert speed[~sit].max() > 2.5  # the other classes keep U(0, 3)
  with pytest.raises(ValueError, match="sit_speed_range"):
    ga.TargetConfig(sit_speed_range=(-0.5, 0.2))


def test_turn_range_draws_directions_around_the_robots_heading(physics):
  """``turn_range``: the first target of an episode (reset) and every re-sample (step) lie within the range
  of the robot's facing direction at the draw; without a heading it is one clear error."""
  turn = (-0.5, 0.5)
  env = ga.GaitActivationEnv(ga.GaitActivationEnvConfig(targets=ga.TargetConfig(turn_range=turn)), physics=physics)

  def wrapped(angle):
    return (np.asarray(angle) + math.pi) % (2 * math.pi) - math.pi

  first = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(3), 16))
  relative = wrapped(np.asarray(first.targets.direction) - _yaw(first))
  assert np.all((relative >= turn[0] - 1e-5) & (relative <= turn[1] + 1e-5)) and np.ptp(relative) > 0.5
  assert np.ptp(_yaw(first)) > 3.0  # the headings themselves stay U(0, 2π)
  # Every target due at the next step: the re-sample is around the heading after that step.
  due = first.replace(targets=first.targets.replace(steps_left=jnp.ones_like(first.targets.steps_left)))
  stepped = jax.jit(jax.vmap(env.step))(due, jnp.zeros((16, 12)))
  fresh = np.asarray(stepped.done) == 0
  assert np.all(np.asarray(stepped.metrics["targets/resampled"])[fresh] == 1) and fresh.sum() >= 12
  relative = wrapped(np.asarray(stepped.targets.direction) - _yaw(stepped))[fresh]
  assert np.all((relative >= turn[0] - 1e-3) & (relative <= turn[1] + 1e-3))
  with pytest.raises(ValueError, match="pass heading"):
    env.sample_targets(jax.random.PRNGKey(0))
  for bad in ((0.5, -0.5), (-4.0, 0.0), (0.0, 4.0), (0.1,)):
    with pytest.raises(ValueError, match="turn_range"):
      ga.TargetConfig(turn_range=bad)


def _stand_action(obs: dict, home: jnp.ndarray) -> jnp.ndarray:
  """Δq̇ that makes the PD controller pull towards the home pose: q̇* = (q_home − q) / Δt."""
  q, qd = obs["state"][:, 60:72], obs["state"][:, 72:84]  # the latest proprio state's q, q̇
  return 30.0 * (home - q) - qd


def _rollout(fns, state, steps: int, key: jax.Array, noise: float, home: jnp.ndarray | None = None):
  record = []
  for i in range(steps):
    action = noise * jax.random.normal(jax.random.fold_in(key, i), (NUM_ENVS, 12))
    if home is not None:
      action = action + _stand_action(state.obs, home)
    state = fns["step"](state, action)
    record.append({"done": np.asarray(state.done), "direction": np.asarray(state.targets.direction),
                   "resampled": np.asarray(state.metrics["targets/resampled"]), "obs": state.obs,
                   "reward": np.asarray(state.reward)})
  return state, record


@pytest.fixture(scope="module")
def random_run(fns, first):
  """100 steps of N(0, 1) actions: the robot collapses within ~10 steps and is reset again and again."""
  cached = fns["step"]._cache_size()
  state, record = _rollout(fns, first, 100, jax.random.PRNGKey(1), noise=1.0)
  return {"state": state, "record": record, "cached": cached}


@pytest.fixture(scope="module")
def stand_run(fns, first, robot):
  """100 steps of the home-pose PD pull plus N(0, 0.5²) noise: the robot stands (episodes last)."""
  home = jnp.asarray(robot.home_joint_angles, jnp.float32)
  return _rollout(fns, first, 100, jax.random.PRNGKey(2), noise=0.5, home=home)[1]


def test_random_actions_64_envs_100_steps_no_nan_one_compile(fns, random_run):
  record = random_run["record"]
  for i, r in enumerate(record):
    for name, x in r["obs"].items():
      assert np.all(np.isfinite(np.asarray(x))), (i, name)
    assert np.all(np.isfinite(r["reward"])), i
  state = random_run["state"]
  assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree.leaves(state.pipeline_state)
             if jnp.issubdtype(leaf.dtype, jnp.floating))
  dones = sum(float(r["done"].sum()) for r in record)
  rewards = np.stack([r["reward"] for r in record])
  print(f"100 random steps x {NUM_ENVS} envs: {dones:.0f} episodes ended, mean reward {rewards.mean():.3f}")
  assert dones > NUM_ENVS  # falls are detected (and every env was reset at least once on average)
  assert np.all((rewards > 0) & (rewards <= 1))
  assert TRACES["step"] == 1  # one trace (= one compile) for every step of every test in this module
  assert fns["step"]._cache_size() == max(random_run["cached"], 1)


def test_targets_resampled_after_their_hold_time(first, stand_run):
  record = stand_run
  done = np.stack([r["done"] for r in record])  # [T, B]
  resampled = np.stack([r["resampled"] for r in record])
  hold = np.asarray(first.targets.steps_left)
  checked = 0
  for b in range(NUM_ENVS):
    if hold[b] > len(record) or done[: hold[b], b].any():
      continue  # not due within the run, or the episode ended before
    checked += 1
    # Re-sampled exactly at the step that used up the hold (step index hold − 1), never before.
    assert resampled[: hold[b] - 1, b].sum() == 0 and resampled[hold[b] - 1, b] == 1, b
    assert record[hold[b] - 1]["direction"][b] != float(first.targets.direction[b]), b
  assert checked >= 20, checked


def test_external_targets_follow_a_stick_command(env, fns, first):
  command = jnp.asarray(commands.load_stick_commands("jump").as_array()[:40])  # [40, 3]
  state = first
  for t in range(len(command)):
    state = fns["set_targets"](state, jnp.broadcast_to(command[t], (NUM_ENVS, 3)))
    np.testing.assert_allclose(state.targets.command(), np.broadcast_to(command[t], (NUM_ENVS, 3)))
    assert np.all(np.asarray(state.targets.external))
    # The policy sees the new target at once: target speed and height in sᶜ.
    target_speed = np.linalg.norm(state.obs["context"][:, 3:5], axis=-1)
    np.testing.assert_allclose(target_speed, command[t, 1], atol=1e-5)
    np.testing.assert_allclose(state.obs["context"][:, 5], command[t, 2], atol=1e-6)
    np.testing.assert_allclose(state.obs["privileged_state"][:, 132 + 4], 1.0)  # no re-sample coming
    state = fns["step"](state, jnp.zeros((NUM_ENVS, 12)))
    assert not np.any(np.asarray(state.metrics["targets/resampled"]))
    np.testing.assert_allclose(state.targets.command(), np.broadcast_to(command[t], (NUM_ENVS, 3)))


def test_reset_external_faces_the_command(env):
  state = jax.jit(env.reset_external)(jax.random.PRNGKey(4), jnp.array([2.0, 1.5, 0.5]))
  assert float(kin.yaw_of_quat(state.pipeline_state.qpos[3:7])) == pytest.approx(2.0, abs=1e-5)
  np.testing.assert_allclose(state.obs["context"], [0, 0, 0.3235, 1.5, 0, 0.5], atol=1e-5)
  assert bool(state.targets.external)


def _sit_qpos(robot) -> np.ndarray:
  qpos = robot.home_qpos.copy()
  r = robot.root_qpos_adr
  qpos[r + 2], qpos[r + 3 : r + 7] = SIT_Z, [math.cos(SIT_PITCH / 2), 0, math.sin(SIT_PITCH / 2), 0]
  qpos[robot.joint_qpos_adr[[7, 10]]] = SIT_THIGH  # HR, HL thighs
  qpos[robot.joint_qpos_adr[[8, 11]]] = SIT_KNEE  # HR, HL knees
  return qpos


def test_sitting_pose_geometry_by_mujoco_c(robot):
  model, data = robot.model, mujoco.MjData(robot.model)
  data.qpos[:] = _sit_qpos(robot)
  mujoco.mj_kinematics(model, data)
  boxes = np.concatenate([[robot.trunk_geom_id], robot.thigh_geom_ids])
  rot = data.geom_xmat[boxes].reshape(-1, 3, 3)
  low = data.geom_xpos[boxes, 2] - np.sum(np.abs(rot[:, 2, :]) * model.geom_size[boxes], axis=-1)
  np.testing.assert_allclose(low, [0.034, 0.052, 0.052, -0.014, -0.014], atol=1e-3)
  np.testing.assert_allclose(data.geom_xpos[robot.foot_geom_ids[2:], 2], 0.16, atol=5e-3)


def test_falls_and_the_sitting_allowance(env, physics, robot):
  from vqloco._runtime import import_mjx

  mjx = import_mjx()
  template = mjx.make_data(physics.mjx_model)

  @jax.jit
  def falls(qpos, sit_allowed):
    return env.compute_falls(mjx.kinematics(physics.mjx_model, template.replace(qpos=qpos)), sit_allowed)

  sit = jnp.asarray(_sit_qpos(robot), jnp.float32)
  assert not bool(falls(sit, jnp.array(True))["ground_contact"])  # haunches down: a sit
  assert bool(falls(sit, jnp.array(False))["ground_contact"])  # the same pose when not sitting
  low = sit.at[2].set(0.04).at[3:7].set(jnp.array([1.0, 0, 0, 0]))  # level trunk 1.5 cm into the ground
  assert bool(falls(low, jnp.array(True))["ground_contact"])  # the trunk never may
  assert not bool(falls(sit, jnp.array(True))["tilt"])
  assert float(ga.compute_tilt(jnp.asarray(kin.quat_from_yaw(1.0)))) == pytest.approx(0.0, abs=1e-3)
  roll = jnp.array([math.cos(1.0), math.sin(1.0), 0.0, 0.0])  # 2 rad about x
  assert float(ga.compute_tilt(roll)) == pytest.approx(2.0, abs=1e-5)


def test_sitting_allowance_through_step(env, fns, first, robot):
  # Env 0: sit target; env 1: walk target right after a sit (10 steps ago, grace 30 steps); env 2: walk
  # target, no sit before; env 3: walk target 31 steps after a sit. All start in the sitting pose.
  qpos = first.pipeline_state.qpos.at[:4].set(jnp.asarray(_sit_qpos(robot), jnp.float32))
  qvel = jnp.zeros_like(first.pipeline_state.qvel)
  height = first.targets.height.at[:4].set(jnp.array([0.1, 0.3, 0.3, 0.3]))
  since = first.steps_since_sit.at[:4].set(jnp.array([ga._NEVER, 9, ga._NEVER, 30], jnp.int32))
  state = _like(first, pipeline_state=first.pipeline_state.replace(qpos=qpos, qvel=qvel),
                targets=first.targets.replace(height=height), steps_since_sit=since)
  out = fns["step"](state, jnp.zeros((NUM_ENVS, 12)))
  contact = np.asarray(out.metrics["termination/ground_contact"])[:4]
  np.testing.assert_array_equal(contact, [0, 0, 1, 1])
  np.testing.assert_array_equal(np.asarray(out.steps_since_sit)[:2], [0, 10])


def test_time_limit_is_a_truncation_and_resets(env, fns, first):
  episode = first.episode.replace(length=jnp.full(NUM_ENVS, env.config.max_episode_steps - 1, jnp.int32))
  out = fns["step"](_like(first, episode=episode), jnp.zeros((NUM_ENVS, 12)))
  np.testing.assert_array_equal(out.done, 1.0)
  np.testing.assert_array_equal(out.truncation, 1.0)
  np.testing.assert_array_equal(out.metrics["truncation/time_limit"], 1.0)
  np.testing.assert_array_equal(out.episode.length, 0)
  assert np.all(np.asarray(out.metrics["episode/length"]) == env.config.max_episode_steps)
  # Fresh episodes: new targets, headings and domain parameters; final_obs keeps the last observation.
  assert np.all(np.asarray(out.targets.direction) != np.asarray(first.targets.direction))
  assert np.all(np.asarray(out.domain.friction) != np.asarray(first.domain.friction))
  np.testing.assert_allclose(out.pipeline_state.qpos[:, 2], 0.3235, atol=1e-6)
  assert not np.allclose(np.asarray(out.final_obs["state"]), np.asarray(out.obs["state"]))
  mean = np.asarray(out.metrics["episode/mean_context_reward"])
  assert np.all((mean > 0) & (mean <= 1))


def test_reset_under_external_targets_keeps_the_command(env, fns, first):
  command = jnp.broadcast_to(jnp.array([1.0, 2.0, 0.3]), (NUM_ENVS, 3))
  state = fns["set_targets"](first, command)
  episode = state.episode.replace(length=jnp.full(NUM_ENVS, env.config.max_episode_steps - 1, jnp.int32))
  out = fns["step"](_like(state, episode=episode), jnp.zeros((NUM_ENVS, 12)))
  np.testing.assert_array_equal(out.done, 1.0)
  np.testing.assert_allclose(out.targets.command(), command)
  assert np.all(np.asarray(out.targets.external))
  np.testing.assert_allclose(_yaw(out), 1.0, atol=1e-5)


def test_config_validation(env):
  with pytest.raises(ValueError, match="height_probabilities"):
    ga.TargetConfig(height_probabilities=(0.5, 0.5))
  with pytest.raises(ValueError, match="speed_range"):
    ga.TargetConfig(speed_range=(-1.0, 3.0))
  with pytest.raises(ValueError, match="max_episode_steps"):
    ga.GaitActivationEnvConfig(max_episode_steps=0)
  with pytest.raises(ValueError, match="direction, speed, height"):
    env.external_targets(jnp.zeros(2))


def test_brax_api_and_vmap_wrapper(env, first):
  from brax.envs import base as brax_env
  from brax.envs.wrappers.training import VmapWrapper

  assert isinstance(env, brax_env.Env) and isinstance(first, brax_env.State)
  assert env.action_size == 12 and env.backend == "mjx" and env.dt == pytest.approx(1 / 30)
  state = jax.jit(VmapWrapper(env, batch_size=4).reset)(jax.random.PRNGKey(3))
  assert state.obs["state"].shape == (4, 126) and state.obs["context"].shape == (4, 6)
  assert state.info["truncation"].shape == (4,) and state.targets.direction.shape == (4,)
  assert set(first.metrics) == set(ga.metric_names())
