"""Stage-1 training end to end on a tiny config: train_imitation, resume, load_policy, evaluation, CLI."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vqloco
from vqloco import cli, networks, training
from vqloco import robot as robot_lib
from vqloco.envs import imitation as imitation_env
from vqloco.motion.clip import GAITS
from vqloco.training import checkpoint, evaluate, imitation, policy_io
from vqloco.training import metrics_log as logging_lib

CLIPS = "builtin:stand,walk_straight"
TINY = ["num_envs=2", "unroll_length=4", "num_minibatches=1", "update_epochs=1", "checkpoint_every=2",
        "latent_size=4", "num_codes=8", "encoder_hidden=16", "decoder_hidden=16", "value_hidden=16"]
ITERATIONS = 4
TIMING = ("train/env_steps_per_s", "train/walltime_s", "host/cpu_steal_fraction")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
  """Run A: 4 iterations uninterrupted (CLI). Run B: 2 iterations, "killed", then resumed to 4 (API)."""
  root = tmp_path_factory.mktemp("runs")
  a, b = root / "a", root / "b"
  argv = ["train-imitation", "--out", str(a), "--clips", CLIPS, "--iterations", str(ITERATIONS)]
  assert cli.main(argv + sum((["--set", s] for s in TINY), [])) == 0
  config = training.TrainConfig().with_overrides(TINY)
  first = imitation.train_imitation(config, clips=CLIPS, run_dir=b, iterations=2, progress=False)
  resumed = imitation.train_imitation(config, clips=CLIPS, run_dir=b, iterations=ITERATIONS, resume=True,
                                      progress=False)
  return a, b, first, resumed


def test_resumed_run_equals_the_uninterrupted_run_bitwise(runs):
  a, b, first, resumed = runs
  assert (first["iterations"], resumed["start_iteration"], resumed["iterations"]) == (2, 2, ITERATIONS)
  state_a, config_a = checkpoint.load_checkpoint(a)
  state_b, config_b = checkpoint.load_checkpoint(b)
  assert config_a == config_b
  leaves_a, leaves_b = jax.tree.leaves(state_a), jax.tree.leaves(state_b)
  assert len(leaves_a) == len(leaves_b) > 100  # params, optimizer, normaliser, env states, sampler, key
  for x, y in zip(leaves_a, leaves_b):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  metrics_a, metrics_b = logging_lib.read_metrics(a), logging_lib.read_metrics(b)
  np.testing.assert_array_equal(metrics_a["step"], [1, 2, 3, 4])
  assert set(metrics_a) == set(metrics_b)
  for key in set(metrics_a) - set(TIMING):
    np.testing.assert_array_equal(metrics_a[key], metrics_b[key], err_msg=key)


def test_run_directory_is_self_describing(runs):
  a, _, _, resumed = runs
  run = policy_io.load_run_config(a)
  assert run.train == training.TrainConfig().with_overrides(TINY)
  assert run.clip_names == ("stand", "walk_straight") and run.clip_sources == (CLIPS,)
  assert run.network_kwargs["num_codes"] == 8 and run.network_kwargs["proprio_size"] == 126
  assert run.env.action_space is robot_lib.ActionSpace.DELTA_QDOT and not hasattr(run.train, "action_space")
  assert checkpoint.all_steps(a) == [2, 4]  # every checkpoint_every = 2 iterations
  extra = checkpoint.load_extra_json(a)
  assert extra["iteration"] == 4 and extra["env_steps"] == 4 * 2 * 4  # iterations x envs x unroll
  metrics = logging_lib.read_metrics(a)
  for key in ("train/episode_return", "train/kl", "reward/reward_pose", "vq/perplexity",
              "eval/normalized_return", "eval/success_rate", "train/env_steps_per_s",
              "episode/normalized_return"):
    assert key in metrics, key
  assert np.isnan(metrics["train/env_steps_per_s"][0])  # iteration 1 includes compilation: no rate logged
  assert np.all(metrics["train/env_steps_per_s"][1:] > 0)
  assert np.isnan(metrics["eval/normalized_return"][0]) and np.isfinite(metrics["eval/normalized_return"][1])
  assert list((a / "tb").iterdir())
  summary = json.loads((a / imitation.SUMMARY_FILE).read_text())
  assert summary["iterations"] == 4 and summary["checkpoint_step"] == 4
  assert resumed["env_steps"] == summary["env_steps"] == 32


def test_load_training_state_and_checkpoint_round_trip(runs, tmp_path):
  a, _, _, _ = runs
  state, run = policy_io.load_training_state(a), policy_io.load_run_config(a)
  assert isinstance(state, training.TrainState) and int(state.iteration) == ITERATIONS
  assert state.env_state.sampler.normalized_return.shape == (2, 2)  # [num_envs, clips]
  raw, _ = checkpoint.load_checkpoint(a)
  np.testing.assert_array_equal(np.asarray(state.learner.params["codebook"]),
                                raw["learner"]["params"]["codebook"])
  # the typed state saves and restores unchanged
  checkpoint.save_checkpoint(tmp_path, 7, state, config=run.to_dict())
  again, _ = checkpoint.load_checkpoint(tmp_path, target=state)
  for x, y in zip(jax.tree.leaves(state), jax.tree.leaves(again)):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_load_policy_matches_the_networks(runs):
  a, _, _, _ = runs
  policy = vqloco.load_policy(a)
  assert policy.step == ITERATIONS
  raw, _ = checkpoint.load_checkpoint(a)
  obs = {k: jnp.asarray(v) for k, v in raw["env_state"]["obs"].items()}  # [2 envs, 210] and [2, 257]
  action = np.asarray(policy(obs))
  assert action.shape == (2, 12) and np.all(np.isfinite(action))
  # the same numbers as the brax-style inference function with the saved params and normaliser
  make_policy = networks.make_inference_fn(policy.nets)
  inference = make_policy((policy.normalizer, policy.params), deterministic=True)
  expected, extras = inference(obs, jax.random.PRNGKey(0))
  np.testing.assert_allclose(action, np.asarray(expected), rtol=1e-6, atol=1e-6)
  single = np.asarray(policy({k: v[1] for k, v in obs.items()}))
  np.testing.assert_allclose(single, action[1], rtol=1e-5, atol=1e-6)
  _, codes = policy.act(obs)
  np.testing.assert_array_equal(np.asarray(codes), np.asarray(extras["code_index"]))
  normalizer_mean = np.asarray(raw["learner"]["normalizer"]["mean"]["proprio"])
  np.testing.assert_array_equal(np.asarray(policy.normalizer.mean.proprio), normalizer_mean)


def test_evaluate_cli_json_has_the_keys_and_values_in_range(runs, tmp_path, capsys):
  a, _, _, _ = runs
  out = tmp_path / "eval.json"
  assert cli.main(["evaluate-imitation", str(a), "--json", str(out), "--episodes", "2"]) == 0
  result = json.loads(out.read_text())
  names = ["stand", "walk_straight"]
  assert result["meta"]["clips"] == names and result["meta"]["step"] == ITERATIONS
  dt = 1.0 / 30.0
  for name in names:
    row = result[name]
    assert row["gait"] in GAITS
    assert 0.0 <= row["normalized_return"] <= 1.0 and 0.0 <= row["success_rate"] <= 1.0
    assert row["joint_rmse_rad"] >= 0.0 and row["root_pos_error_m"] >= 0.0
    assert 0.0 <= row["stance_slip_m_s"] < 10.0  # m/s, mean contact-point slip of the stance feet
    assert row["randomization_on"]["episodes"] == 2 and row["randomization_off"]["episodes"] == 1
    # per-step reward <= r_max = 1, so the return is at most (steps survived) / (clip steps)
    clip_steps = np.floor(row["duration_s"] / dt + 1e-4)
    assert row["normalized_return"] <= row["episode_length_s"] / dt / clip_steps + 1e-6
    if row["success_rate"] < 1.0:  # a fall has a reason
      assert sum(row["terminations"].values()) > 0
    used = sum(g["steps"] for g in row["codebook"].values())
    assert used == round(row["episode_length_s"] / dt)  # every evaluated step chose a code
  assert result["stand"]["gait"] == "stand" and result["walk_straight"]["gait"] == "walk"
  np.testing.assert_allclose(result["mean_normalized_return"],
                             np.mean([result[n]["normalized_return"] for n in names]), rtol=1e-6)
  # the deterministic evaluation repeats the training loop's eval at the same checkpoint
  logged = logging_lib.read_metrics(a)["eval/normalized_return"][-1]
  np.testing.assert_allclose(result["summary"]["off"]["normalized_return"], logged, rtol=1e-5)
  # the evaluation protocol's blocks: per gait class means over the member clips, randomized = paper ranges
  assert result["stand"]["gait_class"] == "stand" and result["walk_straight"]["gait_class"] == "walk"
  for block, setting in (("randomized", "randomization_on"), ("nominal", "randomization_off")):
    by_gait = result[block]["by_gait"]
    assert sorted(by_gait) == ["stand", "walk"]
    for gait, name in (("stand", "stand"), ("walk", "walk_straight")):
      assert by_gait[gait]["clips"] == 1
      np.testing.assert_allclose(by_gait[gait]["normalized_return"], result[name][setting]["normalized_return"])
      np.testing.assert_allclose(by_gait[gait]["success_rate"], result[name][setting]["success_rate"])
    np.testing.assert_allclose(result[block]["mean_normalized_return"],
                               np.mean([result[n][setting]["normalized_return"] for n in names]), rtol=1e-6)
    assert "jump_apex_error_m" not in result[block]  # no clip here has a jump apex
  protocol = result["meta"]["protocol_randomization"]
  assert protocol["friction_range"] == [0.9, 2.0] and protocol["friction_power"] == 1.0
  assert protocol["torque_limit_range"] == [16.0, 20.0] and protocol["push_force_range"] == [0.0, 10.0]
  assert protocol["push_duration_s"] == 0.2 and result["meta"]["trained_randomization_is_protocol"]
  printed = capsys.readouterr().out
  assert re.search(r"^walk\s+1\s+[0-9.]+\s+[0-9.]+\s+[0-9.]+\s+[0-9.]+$", printed, re.M), printed


def test_evaluate_clips_it_never_trained_on_reports_the_jump_apex(runs, tmp_path, capsys):
  """``--clips`` evaluates the policy on other clips (here a jump clip) with the same keys, and jump clips
  report the Fig. 6 apex error (None in JSON when no apex window was lived through)."""
  a, _, _, _ = runs
  out = tmp_path / "eval.json"
  assert cli.main(["evaluate-imitation", str(a), "--json", str(out), "--clips", "builtin:jump_standing",
                   "--randomization", "on", "--episodes", "2"]) == 0
  result = json.loads(out.read_text())
  row = result["jump_standing"]
  assert result["meta"]["clips"] == ["jump_standing"] and row["gait_class"] == "jump"
  assert row["jump_apexes"] == 6 and 0.0 <= row["jump_apexes_reached"] <= 1.0
  block = result["randomized"]
  assert list(block["by_gait"]) == ["jump"] and "nominal" not in result
  assert block["jump_apexes_reached"] == row["jump_apexes_reached"]
  if row["jump_apexes_reached"] > 0:
    assert 0.0 <= block["jump_apex_error_m"] < 1.0 and result["jump_apex_error_m"] == block["jump_apex_error_m"]
  else:
    assert block["jump_apex_error_m"] is None and row["jump_apex_error_m"] is None
  assert "jump apex error (randomized)" in capsys.readouterr().out


def test_evaluate_at_a_fixed_floor_friction(runs, tmp_path):
  """--friction at the MJCF floor's value reproduces the nominal evaluation; another value changes it; a value
  below the feet's friction (which MuJoCo's max rule would ignore) is an error."""
  a, _, _, _ = runs
  robot = imitation.make_physics(policy_io.load_run_config(a).env).robot
  floor = float(robot.model.geom_friction[robot.floor_geom_id, 0])
  nominal = evaluate.evaluate_imitation(a, randomization=(False,))
  same = evaluate.evaluate_imitation(a, randomization=(False,), friction=floor)
  out = tmp_path / "eval.json"
  assert cli.main(["evaluate-imitation", str(a), "--json", str(out), "--randomization", "off",
                   "--friction", "2.0"]) == 0
  at_two = json.loads(out.read_text())
  assert at_two["meta"]["friction"] == 2.0 and same["meta"]["friction"] == floor
  keys = ("normalized_return", "joint_rmse_rad", "root_pos_error_m", "episode_length_s")
  for name in nominal["meta"]["clips"]:
    for key in keys:
      np.testing.assert_allclose(same[name][key], nominal[name][key], rtol=1e-6, err_msg=f"{name} {key}")
  differs = [abs(at_two[n]["root_pos_error_m"] - nominal[n]["root_pos_error_m"]) > 1e-6
             for n in nominal["meta"]["clips"]]
  assert any(differs)
  with pytest.raises(ValueError, match="below the foot friction"):
    evaluate.evaluate_imitation(a, randomization=(False,), friction=0.5)


@pytest.fixture(scope="module")
def tiny_env():
  clips, _ = imitation.resolve_clips(CLIPS)
  return imitation.make_env(clips, imitation_env.default_config())


def test_reset_to_matches_the_env_reset(tiny_env):
  """reset_to with the clip and time a regular reset drew rebuilds exactly that reset state."""
  env = tiny_env
  key = jax.random.PRNGKey(3)
  keys = jax.random.split(key, 4)
  states = jax.jit(jax.vmap(env.reset))(keys)
  rebuilt = jax.jit(jax.vmap(lambda k, c, t: evaluate.reset_to(env, k, c, t)))(
      keys, states.clip_id, states.clip_time)
  assert np.any(np.asarray(states.clip_time) > 0)  # random start times
  for name in ("obs", "final_obs", "proprio_history", "action_history", "obstacles", "episode", "domain",
               "clip_id", "clip_time"):
    for x, y in zip(jax.tree.leaves(getattr(states, name)), jax.tree.leaves(getattr(rebuilt, name))):
      np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-6, atol=1e-6, err_msg=name)
  for field in ("qpos", "qvel", "geom_xpos"):
    np.testing.assert_allclose(np.asarray(getattr(rebuilt.pipeline_state, field)),
                               np.asarray(getattr(states.pipeline_state, field)), rtol=1e-6, atol=1e-6)


def test_clip_steps_follow_the_env_clip_end_rule(tiny_env):
  lib = tiny_env.library
  steps = evaluate.clip_steps(lib, 1.0 / 30.0)
  # stand: 376 frames at 60 fps = 6.25 s -> floor(6.25 * 30) = 187;
  # walk_straight: 825 frames = 13.733 s -> floor(412.0) = 412
  np.testing.assert_array_equal(steps, [187, 412])


def test_env_config_round_trips_through_json():
  cfg = imitation_env.default_config()
  cfg = dataclasses.replace(cfg, action_scale=0.5, randomization=cfg.randomization.disabled())
  back = policy_io.env_config_from_dict(json.loads(json.dumps(policy_io.env_config_to_dict(cfg))))
  assert back == cfg
  over = policy_io.with_env_overrides(cfg, ["env.randomization.friction_range=[1.0, 1.5]",
                                            "env.sampler.mode=uniform", "env.max_episode_steps=90"])
  assert over.randomization.friction_range == (1.0, 1.5) and over.sampler.mode.value == "uniform"
  assert over.max_episode_steps == 90


def test_set_env_action_space_reaches_the_env(tiny_env):
  """``--set env.action_space=delta_q`` (and the older spelling ``--set action_space=delta_q``, or a config
  file's top-level ``action_space``) lands in the env config the run records and the env is built from; the
  training config has no action space to overwrite it with."""
  clips = [tiny_env.library.clip(i) for i in range(tiny_env.library.num_clips)]
  for extra in (["--set", "env.action_space=delta_q"], ["--set", "action_space=delta_q"]):
    args = cli.build_parser().parse_args(["train-imitation", "--out", "unused"] + extra + sum(
        (["--set", s] for s in TINY), []))
    train, env_config = imitation.load_configs(args.config, args.set)
    _, run = imitation.make_run(train, env_config, clips, (CLIPS,))
    assert run.to_dict()["env"]["action_space"] == "delta_q" and "action_space" not in run.to_dict()["train"]
    env = policy_io.make_env(clips, policy_io.RunConfig.from_dict(run.to_dict()).env)
    assert env.config.action_space is robot_lib.ActionSpace.DELTA_Q
  _, env_config = imitation.load_configs(None, ["env.action_scale=2"])
  assert env_config.action_space is robot_lib.ActionSpace.DELTA_QDOT  # the paper's default otherwise
  with pytest.raises(ValueError, match="config env.action_space: expected one of"):
    imitation.load_configs(None, ["action_space=torque"])


def test_format_1_run_configs_read_with_the_action_space_in_the_env():
  """Runs saved before the env config held the action space (format 1: ``train.action_space``) still load."""
  current = imitation.make_run(training.TrainConfig(), dataclasses.replace(
      imitation_env.default_config(), action_space="delta_q"), [], ())[1].to_dict()
  old = json.loads(json.dumps(current))
  old["format"] = 1
  old["train"]["action_space"] = old["env"]["action_space"]
  assert policy_io.upgrade_run_config(old) == current and old["format"] == 1  # the input is not modified
  assert policy_io.RunConfig.from_dict(old).env.action_space is robot_lib.ActionSpace.DELTA_Q
  assert checkpoint.config_differences(policy_io.upgrade_run_config(old), current) == []
  with pytest.raises(ValueError, match="reads formats"):
    policy_io.RunConfig.from_dict({**current, "format": 7})


def test_config_files_json_and_toml(tmp_path):
  values = {"seed": 3, "ppo": {"num_envs": 8}, "env": {"action_scale": 0.25}}
  (tmp_path / "c.json").write_text(json.dumps(values))
  (tmp_path / "c.toml").write_text("seed = 3\n[ppo]\nnum_envs = 8\n[env]\naction_scale = 0.25\n")
  for name in ("c.json", "c.toml"):
    train, env = imitation.load_configs(tmp_path / name, ["unroll_length=8", "env.max_episode_steps=60"])
    assert (train.seed, train.ppo.num_envs, train.ppo.unroll_length) == (3, 8, 8)
    assert (env.action_scale, env.max_episode_steps) == (0.25, 60)


@pytest.mark.parametrize("args, message", [
    (["--set", "num_envs=-1"], "ppo.num_envs: expected an integer >= 1"),
    (["--set", "num_envs=3", "--set", "num_minibatches=2", "--set", "unroll_length=1"],
     "ppo.num_minibatches"),
    (["--set", "bogus_key=1"], "unknown config key 'bogus_key'"),
    (["--set", "env.action_scale=fast"], "env.action_scale: expected a number"),
    (["--set", "env.no_such=1"], "unknown config key env.no_such"),
    (["--clips", "builtin:nothing_*"], "'nothing_\\*' matches no built-in clip"),
    (["--iterations", "0"], "iterations must be an int >= 1"),
])
def test_bad_config_values_are_clear_errors(tmp_path, capsys, args, message):
  assert cli.main(["train-imitation", "--out", str(tmp_path / "run")] + args) == 2
  err = capsys.readouterr().err
  assert re.search(message, err), err


def test_run_directory_misuse_is_a_clear_error(runs, tmp_path, capsys):
  a, _, _, _ = runs
  config = training.TrainConfig().with_overrides(TINY)
  with pytest.raises(FileExistsError, match="already holds a run"):
    imitation.train_imitation(config, clips=CLIPS, run_dir=a, iterations=1, progress=False)
  with pytest.raises(ValueError, match=r"config differs in \['train.seed'\]"):
    imitation.train_imitation(config.with_overrides(["seed=5"]), clips=CLIPS, run_dir=a, resume=True,
                              iterations=5, progress=False)
  with pytest.raises(ValueError, match="trained on clips"):
    imitation.train_imitation(config, clips="builtin:stand", run_dir=a, resume=True, progress=False)
  with pytest.raises(SystemExit):
    cli.main(["train-imitation", "--out", str(tmp_path), "--minutes", "1", "--iterations", "2"])
  assert cli.main(["evaluate-imitation", str(tmp_path / "missing"), "--json", str(tmp_path / "x.json")]) == 2
  assert "does not exist" in capsys.readouterr().err


@pytest.mark.data
def test_resolve_clips_reads_max_files(shared_data):
  path = shared_data / "lifelike_max_motions" / "dog_quad_walkrun_007_ret.txt"
  clips, sources = imitation.resolve_clips([path, "builtin:stand"])
  assert [c.name for c in clips] == ["dog_quad_walkrun_007_ret", "stand"]
  assert sources == (str(path.resolve()), "builtin:stand")
  assert clips[0].fps == 120 and clips[0].duration == pytest.approx(6.6, abs=0.1)  # data README: 6.6 s


def test_cli_resume_continues_with_the_run_config_and_clips(runs, tmp_path, capsys):
  _, b, _, _ = runs
  copy = tmp_path / "b"
  shutil.copytree(b, copy)
  # no --config, --set or --clips: the run's own config and clips are used
  assert cli.main(["train-imitation", "--out", str(copy), "--resume", "--iterations", "5"]) == 0
  assert "trained 5 iterations" in capsys.readouterr().out
  assert checkpoint.latest_step(copy) == 5
  assert logging_lib.read_metrics(copy)["step"].tolist() == [1, 2, 3, 4, 5]
  assert policy_io.load_run_config(copy) == policy_io.load_run_config(b)


def _drop_saved_key(run_dir, *keys):
  """Removes the nested key ``keys`` from the run's config.json and from every checkpoint's saved config."""
  folders = run_dir.glob(f"{checkpoint.CHECKPOINTS_DIR}/*/{checkpoint.CONFIG_ITEM}")
  paths = [run_dir / checkpoint.RUN_CONFIG_FILE] + sorted(f / checkpoint.CONFIG_FILE for f in folders)
  assert len(paths) >= 2, paths
  for path in paths:
    values = json.loads(path.read_text())
    node = values
    for key in keys[:-1]:
      node = node[key]
    del node[keys[-1]]
    path.write_text(json.dumps(values))


def test_resume_of_a_run_saved_before_an_option_existed(runs, tmp_path):
  """A saved config lacking an option resumes when the option holds its default, and refuses otherwise."""
  _, b, _, _ = runs
  config = training.TrainConfig().with_overrides(TINY)
  old = tmp_path / "old"
  shutil.copytree(b, old)
  _drop_saved_key(old, "train", "vq", "ema")  # default False, as the run used
  _drop_saved_key(old, "env", "action_prior_gain")  # default value too
  summary = imitation.train_imitation(config, clips=CLIPS, run_dir=old, iterations=5, resume=True,
                                      progress=False)
  assert (summary["start_iteration"], summary["iterations"]) == (ITERATIONS, 5)
  changed = tmp_path / "changed"
  shutil.copytree(b, changed)
  _drop_saved_key(changed, "train", "network", "latent_size")  # the run used 4, not the default 32
  with pytest.raises(ValueError, match=r"config differs in \['train.network.latent_size'\]"):
    imitation.train_imitation(config, clips=CLIPS, run_dir=changed, iterations=5, resume=True, progress=False)


def test_bundled_config_by_name():
  """``--config stage1_cpu`` reads vqloco/configs/stage1_cpu.toml; an unknown name lists the bundled ones."""
  train, env = imitation.load_configs("stage1_cpu", ["num_envs=16"])
  assert train.ppo.num_envs == 16 and train.ppo.teacher_coef == 1.0 and train.vq.dead_code_reinit
  assert (env.action_scale, env.action_prior_gain) == (10.0, 1.0)
  with pytest.raises(FileNotFoundError, match="bundled configs: .*stage1_cpu"):
    imitation.load_configs("no_such_config")


def test_policy_only_run_directory_loads_the_same_policy(runs, tmp_path):
  """vqloco.pretrained.write_stage1 turns a run into a policy-only run directory (config.json, clips.npz,
  policy.npz): it loads the same parameters, normaliser, clips and actions as the run's checkpoint."""
  from vqloco import pretrained

  a, _, _, _ = runs
  shipped = pretrained.write_stage1(a, tmp_path / "skills" / "stage1")
  assert sorted(p.name for p in shipped.iterdir()) == ["clips.npz", "config.json", "policy.npz"]
  original, loaded = policy_io.load_policy(a), policy_io.load_policy(shipped)
  assert loaded.step == original.step == ITERATIONS
  for x, y in zip(jax.tree.leaves((original.params, original.normalizer)),
                  jax.tree.leaves((loaded.params, loaded.normalizer))):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  p, f, c = original.nets.observation_sizes
  k1, k2 = jax.random.split(jax.random.PRNGKey(3))
  obs = {"state": jax.random.normal(k1, (5, p + f)), "privileged_state": jax.random.normal(k2, (5, c))}
  np.testing.assert_array_equal(np.asarray(original.act(obs)[0]), np.asarray(loaded.act(obs)[0]))
  assert [c.name for c in imitation.read_run_clips(shipped)] == ["stand", "walk_straight"]
  with pytest.raises(ValueError, match="policy-only run directory"):
    policy_io.load_policy(shipped, step=2)
  (shipped / "policy.npz").write_bytes(b"not a zip")
  with pytest.raises(ValueError, match=r"policy file .*policy.npz: not a readable .npz archive \(no zip signature"):
    policy_io.load_policy(shipped)


def test_warm_start_continues_another_run_at_another_batch_size(runs, tmp_path):
  """--init-from: a new run with twice the envs starts from run A's learner, sampler scores, iteration, env
  steps and wall time, with fresh envs, and trains on from there."""
  a, _, _, _ = runs
  out = tmp_path / "warm"
  argv = ["train-imitation", "--out", str(out), "--clips", CLIPS, "--iterations", str(ITERATIONS + 2),
          "--init-from", str(a)] + sum((["--set", s] for s in TINY + ["num_envs=4"]), [])
  source = policy_io.load_training_state(a)
  assert cli.main(argv) == 0
  assert checkpoint.latest_step(out) == ITERATIONS + 2
  steps = logging_lib.read_metrics(out)
  assert list(steps["step"]) == [ITERATIONS + 1, ITERATIONS + 2]
  per_iteration_a, per_iteration_new = 2 * 4, 4 * 4  # num_envs x unroll_length
  np.testing.assert_array_equal(steps["train/env_steps"],
                                ITERATIONS * per_iteration_a + per_iteration_new * np.array([1, 2]))
  assert steps["train/walltime_s"][0] > logging_lib.read_metrics(a)["train/walltime_s"][-1]
  # what it started from: run A's learner and sampler (the fresh state at iteration 4 is rebuilt here)
  config = training.TrainConfig().with_overrides(TINY + ["num_envs=4"])
  trainer = imitation.make_train(config, imitation.make_env(imitation.read_run_clips(a),
                                                            imitation_env.default_config()),
                                 policy_io.load_policy(a).nets)
  warm, iteration, extra = imitation.warm_start(trainer.init(jax.random.PRNGKey(0)), a)
  assert iteration == ITERATIONS and extra["env_steps"] == ITERATIONS * per_iteration_a
  for x, y in zip(jax.tree.leaves(source.learner), jax.tree.leaves(warm.learner)):
    np.testing.assert_array_equal(np.asarray(jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key)
                                             else x),
                                  np.asarray(jax.random.key_data(y) if jnp.issubdtype(y.dtype, jax.dtypes.prng_key)
                                             else y))
  np.testing.assert_array_equal(np.asarray(warm.env_state.sampler.normalized_return),
                                np.broadcast_to(np.asarray(source.env_state.sampler.normalized_return)[0], (4, 2)))
  assert warm.env_state.obs["state"].shape[0] == 4
  # a run with start-time bins starts from the same per-clip scores; its bins start unseen
  binned_env = dataclasses.replace(imitation_env.default_config(), sampler=imitation_env.sampler_lib.SamplerConfig(
      start_bins=3))
  binned = imitation.make_train(config, imitation.make_env(imitation.read_run_clips(a), binned_env),
                                policy_io.load_policy(a).nets)
  warm3, _, _ = imitation.warm_start(binned.init(jax.random.PRNGKey(0)), a)
  np.testing.assert_array_equal(np.asarray(warm3.env_state.sampler.normalized_return),
                                np.asarray(warm.env_state.sampler.normalized_return))
  assert warm3.env_state.sampler.bin_return.shape == (4, 2, 3)
  assert not np.any(np.asarray(warm3.env_state.sampler.bin_return))


def test_eval_clips_rank_a_run_on_other_clips_than_it_trains_on(runs, tmp_path):
  """--eval-clips: a run training on stand + walk_straight evaluates on stand + sit (saved as eval_clips.npz,
  logged per gait class of those clips, reused on resume); a resume naming other eval clips is refused."""
  a, _, _, _ = runs
  out = tmp_path / "evalclips"
  argv = ["train-imitation", "--out", str(out), "--clips", CLIPS, "--iterations", str(ITERATIONS + 2),
          "--init-from", str(a), "--eval-every", "2", "--eval-clips", "builtin:stand,sit"]
  assert cli.main(argv + sum((["--set", s] for s in TINY), [])) == 0
  saved = [c.name for c in imitation.clip_lib.read_clips_file(out / imitation.EVAL_CLIPS_FILE)[0]]
  assert saved == ["stand", "sit"]
  assert [c.name for c in imitation.read_run_clips(out)] == ["stand", "walk_straight"]  # trains on its own
  metrics = logging_lib.read_metrics(out)
  assert np.isfinite(metrics["eval/normalized_return_sit"]).any()
  assert "eval/normalized_return_walk" not in metrics or not np.isfinite(metrics["eval/normalized_return_walk"]).any()
  records = logging_lib.read_eval_records(out)  # the per-clip rows of each evaluation, at its iteration
  assert [r["step"] for r in records] == [ITERATIONS + 2] == list(metrics["step"][-1:])
  assert records[-1]["record"]["blocks"] == ["eval"] and sorted(records[-1]["record"]["clips"]["eval"]) == ["sit", "stand"]
  assert records[-1]["record"]["clips"]["eval"]["sit"]["normalized_return"] == pytest.approx(
      metrics["eval/normalized_return_sit"][-1])
  config = training.TrainConfig().with_overrides(TINY)
  resumed = imitation.train_imitation(config, clips=CLIPS, run_dir=out, iterations=ITERATIONS + 4, resume=True,
                                      progress=False, eval_every=2)
  assert resumed["eval"] is not None and "eval/normalized_return_sit" in resumed["eval"]
  assert [r["step"] for r in logging_lib.read_eval_records(out)] == [ITERATIONS + 2, ITERATIONS + 4]
  with pytest.raises(ValueError, match="eval clips"):
    imitation.train_imitation(config, clips=CLIPS, run_dir=out, iterations=ITERATIONS + 6, resume=True,
                              progress=False, eval_clips="builtin:stand")


def test_warm_start_over_other_clips_carries_the_sampler_scores_by_clip_name():
  """--init-from a run over other clips (a fine-tune on a few of them): a clip both runs train on keeps the
  source's scores, a new one starts unseen, the weights are the new library's; bins of another count start
  unseen."""
  from vqloco.envs import sampler as sampler_lib

  saved = {"normalized_return": np.array([0.1, 0.2, 0.3], np.float32), "mean_reward": np.array([0.4, 0.5, 0.6]),
           "episodes": np.array([7.0, 8.0, 9.0]), "clip_weights": np.array([1.0, 1.0, 1.0]),
           "bin_return": np.ones((3, 4), np.float32)}
  fresh = sampler_lib.BinnedSamplerState(
      normalized_return=jnp.zeros(2), mean_reward=jnp.zeros(2), episodes=jnp.zeros(2),
      clip_weights=jnp.array([2.0, 3.0]), bin_return=jnp.zeros((2, 2)), bin_episodes=jnp.zeros((2, 2)))
  out = imitation._sampler_by_clip_name(saved, fresh, ["stand", "walk", "sit"], ["sit", "new_clip"])
  np.testing.assert_allclose(out["normalized_return"], [0.3, 0.0])
  np.testing.assert_allclose(out["mean_reward"], [0.6, 0.0])
  np.testing.assert_allclose(out["episodes"], [9.0, 0.0])
  np.testing.assert_allclose(out["clip_weights"], [2.0, 3.0])  # the new library's
  np.testing.assert_allclose(out["bin_return"], np.zeros((2, 2)))  # 4 bins saved, 2 now: unseen
  assert out["normalized_return"].dtype == np.float32
