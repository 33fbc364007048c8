"""vqloco export and sim2sim on the shared tiny runs (tests/training/gait_helpers): the files, one clear error
per bad target, the native MuJoCo test bed, observations along native episodes against the training env's
functions, JAX / NumPy / ONNX Runtime agreement on 1,000 rollout observations, and both CLIs."""

from __future__ import annotations

import functools
import json
import shutil

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import vqloco  # noqa: F401
from tests.training import gait_helpers as helpers
from vqloco import cli
from vqloco import robot as robot_lib
from vqloco.deploy import load_exported, read_spec
from vqloco.envs import gait_activation, observations
from vqloco.export import export as export_lib
from vqloco.motion.sampling import sample_reference
from vqloco.sim2sim import native, rollout
from vqloco.training import gait, imitation, policy_io

CLIPS = ["stand", "walk_straight", "walk_straight"]


@functools.lru_cache(maxsize=None)
def exports() -> tuple:
  """(stage-1 export dir, stage-2 export dir), written once by the CLI."""
  out1, out2 = helpers.root() / "export_s1", helpers.root() / "export_s2"
  assert cli.main(["export", str(helpers.stage1_run()), "--out", str(out1)]) == 0
  assert cli.main(["export", str(helpers.gait_runs()[0]), "--out", str(out2)]) == 0
  return out1, out2


def test_export_writes_the_four_files_and_checks_itself(capsys):
  out1, out2 = exports()
  assert sorted(p.name for p in out1.iterdir()) == ["policy.json", "policy.npz", "policy.onnx", "reference.npz"]
  assert sorted(p.name for p in out2.iterdir()) == ["policy.json", "policy.npz", "policy.onnx"]
  for out, stage, size in ((out1, 1, 210), (out2, 2, 132)):
    spec = read_spec(out)
    assert spec.stage == stage and spec.observation_size == size
    check = spec.sections["export_check"]
    assert check["numpy_max_abs_action_error"] < 1e-5 and check["onnxruntime_max_abs_action_error"] < 1e-5
    assert check["numpy_code_agreement"] == 1.0 == check["onnxruntime_code_agreement"]
    assert spec.pd["kp"] == 100.0 and spec.action["space"] == "delta_qdot"
    assert spec.sections["joints"]["names"][0] == "FR_hip_joint" and len(spec.action["home_joint_angles"]) == 12
  assert spec.sections["stage2"]["target_heights"] == [0.1, 0.3, 0.5]


def test_reference_table_is_the_envs_sampler():
  exported = load_exported(exports()[0])
  clips = imitation.read_run_clips(helpers.stage1_run())
  library = imitation.make_library(clips, robot_lib.make_robot())
  walk = exported.reference["walk_straight"]
  i = library.clip_index("walk_straight")
  assert walk.steps == int(np.floor(float(library.duration[i]) * 30 + 1e-4))
  k = 37
  times = jnp.asarray(k / 30 + np.array([0.0, 0.03, 0.06, 0.3, 1.0]), jnp.float32)
  ref = sample_reference(library, jnp.full(5, i), times)
  np.testing.assert_allclose(walk.joint_pos[k], ref.joint_pos, atol=1e-5)
  np.testing.assert_allclose(walk.root_pos[k], ref.root_pos, atol=1e-5)
  with pytest.raises(ValueError, match="no clip named 'nope'"):
    exported.reference["nope"]  # noqa: B018


def test_bad_export_targets_give_one_clear_error(tmp_path, capsys):
  run = helpers.stage1_run()
  cases = [(tmp_path / "missing", "run directory not found"), (tmp_path, "run config not found"),
           ("pretrained:nope", "pretrained:nope")]
  bad = tmp_path / "bad_layout"
  shutil.copytree(run, bad)
  config = json.loads((bad / "config.json").read_text())
  config["env"]["future_offsets_s"] = [0.03, 0.3, 1.0]
  (bad / "config.json").write_text(json.dumps(config))
  cases.append((bad, "its networks take 84 future values, 3 future offsets describe 63"))
  for target, message in cases:
    assert cli.main(["export", str(target), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err, err
  (tmp_path / "busy").mkdir()
  (tmp_path / "busy" / "notes.txt").write_text("keep me")
  assert cli.main(["export", str(run), "--out", str(tmp_path / "busy")]) == 2
  assert "holds other files ['notes.txt']" in capsys.readouterr().err
  assert (tmp_path / "busy" / "notes.txt").read_text() == "keep me"


# ------------------------------------------------------------------------------------------- native


def test_native_model_has_every_collision_and_default_solver():
  model, robot = native.make_native_model(native.NativeConfig())
  defaults = mujoco.MjModel.from_xml_string("<mujoco/>").opt
  assert model.opt.timestep == 0.001 and model.opt.iterations == defaults.iterations == 100
  assert model.opt.ls_iterations == defaults.ls_iterations and model.opt.disableflags == 0  # eulerdamp on
  boxes = [robot.trunk_geom_id, *robot.thigh_geom_ids, *robot.calf_geom_ids]
  assert np.all(model.geom_contype[boxes] == 1) and np.all(model.geom_conaffinity[boxes] == 1)
  training, _ = native.make_native_model(native.NativeConfig(physics="training"))
  assert training.opt.iterations == 1 and np.all(training.geom_contype[boxes] == 0)
  for m, contacts in ((model, 4), (training, 0)):  # upside down on the floor: the trunk box touches it
    data = mujoco.MjData(m)
    data.qpos[:] = robot.home_qpos
    data.qpos[robot.root_qpos_adr + 2], data.qpos[robot.root_qpos_adr + 3 : robot.root_qpos_adr + 7] = 0.03, [0, 1, 0, 0]
    mujoco.mj_forward(m, data)
    assert data.ncon == contacts and (contacts == 0 or robot.trunk_geom_id in data.contact.geom)
  ticks = native.control_ticks(30, 1 / 30, 0.001)
  assert ticks[-1] == 1000 and set(np.diff(ticks)) == {33, 34}


def test_native_pd_stance_stands_on_its_feet_only():
  pd = {"kp": 100.0, "kd": 1.0, "torque_limit": 18.0}
  sim = native.NativeSim(2, native.NativeConfig(threads=1), pd, 1 / 30)
  r = sim.robot
  sim.reset(np.tile(r.home_qpos, (2, 1)), np.zeros((2, sim.model.nv)))
  home = np.tile(r.home_joint_angles, (2, 1))
  for _ in range(30):
    sim.advance(home, np.zeros_like(home))
  assert sim.step_count == 30
  height = sim.qpos[:, r.root_qpos_adr + 2]
  np.testing.assert_allclose(height, 0.3096, atol=0.002)  # the MJX PD stance: 0.3094 m (benchmarks/RESULTS.md, solver options)
  data = sim.batch.get_data(0)
  mujoco.mj_forward(sim.model, data)
  assert data.ncon == 4 and set(data.contact.geom[:, 1]) <= set(r.foot_geom_ids.tolist())


def test_latency_delays_the_targets_and_the_torque_speed_curve_by_hand():
  pd = {"kp": 100.0, "kd": 1.0, "torque_limit": 18.0}
  for latency, steps_until_new in ((0.02, 1), (0.04, 2)):
    sim = native.NativeSim(1, native.NativeConfig(latency_s=latency, threads=1), pd, 1 / 30)
    r = sim.robot
    sim.reset(r.home_qpos[None], np.zeros((1, sim.model.nv)))
    new = (r.home_joint_angles[None] + 0.1, np.zeros((1, 12)))
    sim.advance(*new)
    assert np.array_equal(sim.targets[0], new[0]) == (steps_until_new == 1)
    sim.advance(*new)
    np.testing.assert_array_equal(sim.targets[0], new[0])
  # driving at 15 of 20 rad/s: 2 * 18 * (1 - 15/20) = 9 N m; braking (tau * qd < 0) keeps the full 18 N m.
  tau = native.limit_torque(np.array([[30.0, -30.0, 10.0]]), np.array([[15.0, 15.0, -15.0]]), np.full((1, 3), 18.0),
                            np.full(3, 20.0), 2.0)
  np.testing.assert_allclose(tau, [[9.0, -18.0, 10.0]])
  np.testing.assert_allclose(native.limit_torque(np.array([[30.0]]), np.array([[15.0]]), np.array([[18.0]]),
                                                 None, 2.0), [[18.0]])


@functools.lru_cache(maxsize=None)
def native_clips():
  exported = load_exported(exports()[0])
  record, refs = rollout.run_clips(exported, native.NativeConfig(threads=1), CLIPS, record_obs=True)
  return exported, record, refs


def test_native_observations_are_the_training_envs():
  exported, record, refs = native_clips()
  policy = policy_io.load_policy(helpers.stage1_run())
  library = imitation.make_library(imitation.read_run_clips(helpers.stage1_run()), robot_lib.make_robot())
  robot = robot_lib.make_robot()
  offsets = jnp.asarray(policy.run.env.future_offsets_s, jnp.float32)
  proprio = jax.vmap(jax.vmap(lambda q, v: observations.proprio_from_state(robot, q, v)))(
      jnp.asarray(record.qpos, jnp.float32), jnp.asarray(record.qvel, jnp.float32))
  r = robot.root_qpos_adr
  for b, name in enumerate(CLIPS):
    clip_id = library.clip_index(name)
    for k in (0, 1, 2, 5, 40, refs[b].steps - 1):
      hist = jnp.stack([proprio[max(j, 0), b] for j in (k - 2, k - 1, k)])
      acts = np.stack([record.action[j, b] if j >= 0 else np.zeros(12) for j in (k - 3, k - 2, k - 1)])
      future = sample_reference(library, jnp.full(offsets.shape, clip_id), k / 30 + offsets)
      targets = observations.compute_future_target(future, jnp.asarray(record.qpos[k, b, r : r + 3], jnp.float32),
                                                   jnp.asarray(record.qpos[k, b, r + 3 : r + 7], jnp.float32))
      want = np.concatenate([np.ravel(hist), np.ravel(acts), np.ravel(targets)])
      np.testing.assert_allclose(record.obs[k, b], want, atol=2e-4, err_msg=f"{name} step {k}")


def test_jax_numpy_onnx_agree_on_1000_rollout_observations():
  exported, record, _ = native_clips()
  obs = record.obs.reshape(-1, record.obs.shape[-1])[:1000]
  assert obs.shape[0] == 1000 and np.std(obs[:, :12], axis=0).max() > 0.01  # the robots moved
  want_action, want_code = export_lib.jax_forward(*export_lib.load_run_policy(helpers.stage1_run()))(obs)
  onnx = load_exported(exports()[0], backend="onnx")
  for fn in (exported.policy, onnx.policy):
    action, code = fn(obs)
    np.testing.assert_array_equal(code, want_code)
    # float32: the tiny run's actions reach |a| = 13 policy units on these off-distribution inputs, where
    # 1e-5 absolute is below the rounding of a 210-input network (measured: 2.3e-5 at |a| = 13.4)
    np.testing.assert_allclose(action, want_action, atol=1e-5, rtol=1e-5)


def test_stage2_native_context_and_agreement_on_1000_rollout_observations():
  exported = load_exported(exports()[1])
  commands = np.zeros((250, 4, 3), np.float32)
  commands[..., 0] = np.array([0.0, 1.5, 3.0, 4.5])
  commands[..., 1], commands[..., 2] = 1.0, np.array([0.1, 0.3, 0.5, 0.3])
  record = rollout.run_commands(exported, native.NativeConfig(threads=1), commands, commands[0, :, 0],
                                record_obs=True)
  robot = robot_lib.make_robot()
  r, v = robot.root_qpos_adr, robot.root_qvel_adr
  k = 100
  targets = gait_activation.Targets(direction=commands[k, :, 0], speed=commands[k, :, 1], height=commands[k, :, 2],
                                    steps_left=None, external=None)
  q = jnp.asarray(record.qpos[k], jnp.float32)
  want = jax.vmap(gait_activation.compute_context)(q[:, r + 3 : r + 7], jnp.asarray(record.qvel[k, :, v : v + 3]),
                                                   q[:, r + 2], targets)
  np.testing.assert_allclose(record.obs[k, :, 126:], want, atol=2e-5)
  obs = record.obs.reshape(-1, 132)
  policy = gait.load_gait_policy(helpers.gait_runs()[0])
  want_action, want_code = export_lib.jax_forward(export_lib.KIND_STAGE2, policy)(obs)
  for fn in (exported.policy, load_exported(exports()[1], backend="onnx").policy):
    action, code = fn(obs)
    np.testing.assert_array_equal(code, want_code)
    np.testing.assert_allclose(action, want_action, atol=1e-5, rtol=1e-5)


def test_sim2sim_cli_writes_native_and_mjx_numbers(tmp_path, capsys):
  out1, out2 = exports()
  path = tmp_path / "s2s.json"
  argv = ["sim2sim", str(out1), "--clip", "stand", "--json", str(path), "--latency-ms", "20", "--obs-noise", "1"]
  assert cli.main(argv) == 0
  result = json.loads(path.read_text())
  row = result["clips"]["stand"]
  for side in ("native", "mjx"):
    assert 0.0 <= row[side]["normalized_return"] <= 1.0 and row[side]["episodes"] == 1
  assert row["gap"]["normalized_return"] == pytest.approx(
      row["native"]["normalized_return"] - row["mjx"]["normalized_return"])
  assert result["per_gait"]["stand"]["clips"] == 1 and result["meta"]["native"]["latency_s"] == 0.02
  assert "stand" in capsys.readouterr().out
  assert cli.main(["sim2sim", str(out2), "--stick", "square", "--json", str(path), "--backend", "onnx",
                   "--no-mjx"]) == 0
  result = json.loads(path.read_text())
  assert result["native"]["steps"] == 361 and "mjx" not in result
  assert 0.0 <= result["native"]["mean_context_reward"] <= 1.0
  assert cli.main(["sim2sim", str(out2), "--clip", "stand", "--json", str(path)]) == 2
  assert "--clip needs a stage-1 export" in capsys.readouterr().err


@pytest.mark.slow  # compiles the MJX stick rollout and its scorer: ~2 min on 2 cores
def test_sim2sim_stage2_reports_the_mjx_side_and_the_gap(tmp_path):
  path = tmp_path / "s2s.json"
  assert cli.main(["sim2sim", str(exports()[1]), "--stick", "square", "--json", str(path)]) == 0
  result = json.loads(path.read_text())
  assert result["native"]["steps"] == result["mjx"]["steps"] == 361
  assert result["gap"]["mean_speed_error"] == pytest.approx(
      result["native"]["mean_speed_error"] - result["mjx"]["mean_speed_error"])
