"""Stage-2 demo starts: the demos hold the sim state behind each pair, and a training episode can start there
under the pair's command (vqloco.envs.gait_activation, GaitTrainConfig.demo_start_probability)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.training import gait_helpers as helpers
from vqloco.envs import gait_activation as gait_env
from vqloco.envs import observations
from vqloco.training import demo_pairs as demos, gait, gait_config, policy_io
from vqloco.validate import npz as npz_lib


@pytest.fixture(scope="module")
def loaded():
  return demos.load_demos(helpers.demos_file())


@pytest.fixture(scope="module")
def env_cfg():
  stage1 = policy_io.load_run_config(helpers.stage1_run()).env
  return gait.gait_env_config_from_stage1(stage1)


def _config(*overrides):
  return gait_config.GaitTrainConfig().with_overrides(list(overrides))


def test_recorded_demos_hold_the_state_behind_each_pair(loaded, physics):
  robot = physics.robot
  n = len(loaded)
  assert loaded.qpos.shape == (n, robot.model.nq) and loaded.qvel.shape == (n, robot.model.nv)
  r = robot.root_qpos_adr
  np.testing.assert_array_equal(loaded.qpos[:, r : r + 2], 0.0)  # root moved to the origin
  # the newest proprio state in each pair's s^p is the one of its recorded (qpos, qvel)
  latest = np.asarray(jax.vmap(lambda q, v: observations.proprio_from_state(robot, q, v))(
      jnp.asarray(loaded.qpos), jnp.asarray(loaded.qvel)))
  np.testing.assert_allclose(loaded.proprio[:, 60:90], latest, atol=1e-5)
  # heights vary (the walk moves the root), so these are the real states, not one pose repeated
  assert np.ptp(loaded.qpos[:, r + 2]) > 1e-3


def test_demo_starts_restore_the_recorded_state_observation_and_command(loaded, env_cfg):
  config = _config("demo_start_probability=1", 'demo_start_heights=["walk_run"]')
  base = gait_env.GaitActivationEnv(env_cfg)
  starts = gait.make_start_states(loaded, config, helpers.demos_file(), base.physics.robot)
  assert len(starts) == len(loaded) and starts.probability == 1.0  # the tiny clips command only walking
  env = gait_env.GaitActivationEnv(env_cfg, base.physics, starts)
  state = jax.jit(env.reset)(jax.random.PRNGKey(3))
  qpos = np.asarray(state.pipeline_state.qpos)
  row = int(np.argmin(np.abs(loaded.qpos - qpos).sum(axis=1)))
  np.testing.assert_allclose(qpos, loaded.qpos[row], atol=1e-6)
  np.testing.assert_allclose(np.asarray(state.pipeline_state.qvel), loaded.qvel[row], atol=1e-6)
  # the policy sees exactly the tracker's s^p at that step, and the demo's command (s^c targets)
  np.testing.assert_allclose(np.asarray(state.obs["state"]), loaded.proprio[row], atol=1e-6)
  np.testing.assert_allclose(np.asarray(state.obs["context"])[3:], loaded.context[row, 3:], atol=1e-5)
  assert not bool(state.targets.external) and int(state.steps_since_sit) == 0
  # a few different keys start from different rows (a draw, not always the first)
  rows = {int(np.argmin(np.abs(loaded.qpos - np.asarray(jax.jit(env.reset)(jax.random.PRNGKey(k))
                                                          .pipeline_state.qpos)).sum(axis=1)))
          for k in range(6)}
  assert len(rows) >= 3, rows


def test_demo_starts_only_for_training_targets_and_at_their_probability(loaded, env_cfg, physics):
  base = gait_env.GaitActivationEnv(env_cfg, physics)
  home_qpos = np.asarray(physics.robot.home_qpos)
  r = physics.robot.root_qpos_adr

  def started_from_demo(state):  # the home pose has no joint offsets from home_qpos
    return not np.allclose(np.asarray(state.pipeline_state.qpos)[r + 7 :], home_qpos[r + 7 :], atol=1e-6)

  off = gait.make_start_states(loaded, _config(), helpers.demos_file(), base.physics.robot)
  assert off is None
  half = gait.make_start_states(loaded, _config("demo_start_probability=0.5", 'demo_start_heights=["walk_run"]'),
                                helpers.demos_file(), base.physics.robot)
  env = gait_env.GaitActivationEnv(env_cfg, physics, half)
  states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 64))
  share = np.mean([started_from_demo(jax.tree.map(lambda x: x[i], states)) for i in range(64)])
  assert 0.3 < share < 0.7, share
  # a stick's command (external targets) always restarts at the home pose, facing the command
  always = gait_env.GaitActivationEnv(env_cfg, physics, half.replace(probability=1.0))
  command = jnp.array([0.5, 1.0, 0.3])
  external = always.reset_external(jax.random.PRNGKey(1), command)
  assert not started_from_demo(external)
  fresh = jax.jit(always._reset_in_step)(jax.random.PRNGKey(2), external.targets)
  assert not started_from_demo(fresh) and bool(fresh.targets.external)
  trained = jax.jit(always._reset_in_step)(jax.random.PRNGKey(2), always.sample_targets(jax.random.PRNGKey(4), 0.0))
  assert started_from_demo(trained)


def test_demo_start_settings_and_files_are_checked(loaded, env_cfg, tmp_path):
  with pytest.raises(ValueError, match="demo_start_probability"):
    _config("demo_start_probability=1.5")
  with pytest.raises(ValueError, match="demo_start_heights"):
    _config('demo_start_heights=["fly"]')
  base = gait_env.GaitActivationEnv(env_cfg)
  on = _config("demo_start_probability=0.3", 'demo_start_heights=["walk_run"]')
  arrays = npz_lib.read_npz(helpers.demos_file())
  legacy = tmp_path / "legacy.npz"
  np.savez(legacy, **{k: v for k, v in arrays.items() if k not in ("qpos", "qvel")})
  with pytest.raises(ValueError, match=f"demos file {legacy} has no 'qpos'.*re-record"):
    gait.make_start_states(demos.load_demos(legacy), on, legacy, base.physics.robot)
  half = tmp_path / "half.npz"
  np.savez(half, **{k: v for k, v in arrays.items() if k != "qvel"})
  with pytest.raises(ValueError, match="only one of 'qpos' / 'qvel'"):
    demos.load_demos(half)
  narrow = tmp_path / "narrow.npz"
  np.savez(narrow, **{**arrays, "qpos": arrays["qpos"][:, :7]})
  with pytest.raises(ValueError, match="robot has nq=19"):
    gait.make_start_states(demos.load_demos(narrow), on, narrow, base.physics.robot)
  with pytest.raises(ValueError, match=r"demo_start_heights \['sit', 'jump'\].*no pair commanding"):
    gait.make_start_states(loaded, _config("demo_start_probability=0.3"), helpers.demos_file(), base.physics.robot)
  starts = gait.make_start_states(loaded, on, helpers.demos_file(), base.physics.robot)
  with pytest.raises(ValueError, match=r"StartStates.qvel must be \[\d+, 18\]"):
    gait_env.GaitActivationEnv(env_cfg, base.physics, starts.replace(qvel=starts.qvel[:, :5]))


def test_training_with_demo_starts_runs_and_records_the_setting(tmp_path):
  config = helpers.gait_config_tiny().with_overrides(["demo_start_probability=0.5", 'demo_start_heights=["walk_run"]'])
  out = gait.train_gait_activation(config, helpers.stage1_run(), demos=helpers.demos_file(), run_dir=tmp_path / "g",
                                   iterations=2, progress=False)
  assert out["iterations"] == 2 and np.isfinite(out["metrics"]["reward/reward_context"])
  run = gait.load_gait_run_config(tmp_path / "g")
  assert run.train.demo_start_probability == 0.5 and run.train.demo_start_heights == ("walk_run",)


def test_demo_heights_script_summarizes_the_recorded_root_heights(loaded, tmp_path):
  from tests.training import benchmark_scripts

  script = benchmark_scripts.load("demo_heights")
  out = script.demo_heights(helpers.demos_file())
  assert set(out["by_command"]) == {"walk_run"}  # the tiny stand / walk clips command neither sit nor jump
  walk = out["by_command"]["walk_run"]
  heights = loaded.qpos[:, 2]
  assert walk["pairs"] == len(loaded) and walk["min_m"] == pytest.approx(float(heights.min()))
  assert walk["share_below_sit_goal"] == pytest.approx(float(np.mean(heights < 0.18)))
  assert walk["min_m"] <= walk["p5_m"] <= walk["median_m"] <= walk["p95_m"] <= walk["max_m"]
  assert sum(v["walk_run"]["pairs"] for v in out["by_clip"].values()) == len(loaded)
  legacy = tmp_path / "legacy.npz"
  np.savez(legacy, **{k: v for k, v in npz_lib.read_npz(helpers.demos_file()).items() if k not in ("qpos", "qvel")})
  with pytest.raises(ValueError, match="no 'qpos'"):
    script.demo_heights(legacy)
