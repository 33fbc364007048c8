"""Stage-2 training end to end on tiny configs: bitwise resume, the frozen stage-1 decoder, the run
directory, configs; and a seeded run of the stage-2 loop that learns a context task (toy env)."""

from __future__ import annotations

import dataclasses
import json

import os
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vqloco  # noqa: F401
from tests.training import gait_helpers as helpers
from vqloco import networks, robot as robot_lib
from vqloco.networks import context as context_lib
from vqloco.networks import discriminator as disc_lib
from vqloco.envs import imitation as imitation_env
from vqloco.training import checkpoint, gait, gait_config, gait_ppo, policy_io
from vqloco.training import metrics_log as logging_lib

TIMING = ("train/env_steps_per_s", "train/walltime_s", "host/cpu_steal_fraction")


@pytest.fixture(scope="module")
def runs():
  return helpers.gait_runs()


def test_resumed_gait_run_equals_the_uninterrupted_run_bitwise(runs):
  a, b, first, resumed = runs
  assert (first["iterations"], resumed["start_iteration"], resumed["iterations"]) == (2, 2, 4)
  state_a, config_a = checkpoint.load_checkpoint(a)
  state_b, config_b = checkpoint.load_checkpoint(b)
  assert config_a == config_b
  leaves_a, leaves_b = jax.tree.leaves(state_a), jax.tree.leaves(state_b)
  assert len(leaves_a) == len(leaves_b) > 100  # params, two optimizers, discriminator, normalisers, envs, key
  for x, y in zip(leaves_a, leaves_b):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  metrics_a, metrics_b = logging_lib.read_metrics(a), logging_lib.read_metrics(b)
  np.testing.assert_array_equal(metrics_a["step"], [1, 2, 3, 4])
  for key in set(metrics_a) - set(TIMING):
    np.testing.assert_array_equal(metrics_a[key], metrics_b[key], err_msg=key)


def test_frozen_decoder_and_codebook_are_the_stage1_ones_bitwise(runs):
  a = runs[0]
  stage1 = policy_io.load_policy(helpers.stage1_run())
  loaded = gait.load_gait_policy(a)
  assert loaded.step == 4
  raw, _ = checkpoint.load_checkpoint(a)  # what the run saved after 4 iterations of training
  for name in ("codebook", "log_std"):
    np.testing.assert_array_equal(np.asarray(raw["frozen"]["params"][name]), np.asarray(stage1.params[name]))
  for x, y in zip(jax.tree.leaves(loaded.frozen.params["decoder"]), jax.tree.leaves(stage1.params["decoder"])):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  np.testing.assert_array_equal(np.asarray(loaded.frozen.proprio_mean), np.asarray(stage1.normalizer.mean.proprio))
  np.testing.assert_array_equal(np.asarray(loaded.frozen.proprio_std), np.asarray(stage1.normalizer.std.proprio))
  # The trainable part did change, and the optimizer state holds only it.
  assert set(raw["learner"]["params"]) == {"encoder", "value"}
  opt_leaves = len(jax.tree.leaves(raw["learner"]["opt_state"]))
  assert opt_leaves < 3 * len(jax.tree.leaves(raw["learner"]["params"])) + 10  # Adam mu, nu + counters


def test_policy_only_stage2_directory_loads_the_same_policy_and_ships(runs, tmp_path):
  """vqloco.pretrained.write_stage2 / ship_stage2: config.json + policy.npz (params, normaliser, frozen
  decoder) load as the same stage-2 policy; shipping needs the skill set's stage 1 and records stage 2."""
  from vqloco import pretrained  # noqa: PLC0415

  a = runs[0]
  with pytest.raises(FileNotFoundError, match="ship its stage 1 first"):
    pretrained.ship_stage2(a, "toy", root=tmp_path)
  pretrained.write_stage1(helpers.stage1_run(), tmp_path / "toy" / "stage1")
  (tmp_path / "toy" / pretrained.RECORD_FILE).write_text(json.dumps({"name": "toy"}))
  evaluation = {"grid": [{"speed": 1.0, "direction_deg": 0.0, "reward": 0.5}], "mean_velocity_tracking_reward": 0.5,
                "nominal": {"grid": [], "mean_velocity_tracking_reward": 0.4}}
  folder = pretrained.ship_stage2(a, "toy", root=tmp_path, provenance={"iteration": 4}, evaluation=evaluation)
  assert sorted(p.name for p in folder.iterdir()) == ["config.json", "policy.npz"]
  record = json.loads((tmp_path / "toy" / pretrained.RECORD_FILE).read_text())
  assert record["stage2"] == {"provenance": {"iteration": 4}, "evaluation": {
      "mean_velocity_tracking_reward": 0.5, "nominal": {"mean_velocity_tracking_reward": 0.4}}}
  original, shipped = gait.load_gait_policy(a), gait.load_gait_policy(folder)
  assert shipped.step == original.step == 4
  # The shipped config names the skill set's stage 1 by name (the run named its training run directory).
  assert original.run.stage1["run_dir"] != "pretrained:toy" and shipped.run.stage1["run_dir"] == "pretrained:toy"
  assert shipped.run.to_dict() == {**original.run.to_dict(),
                                   "stage1": {**original.run.to_dict()["stage1"], "run_dir": "pretrained:toy"}}
  for tree in ("params", "normalizer", "frozen"):
    left, right = jax.tree.leaves(getattr(original, tree)), jax.tree.leaves(getattr(shipped, tree))
    assert len(left) == len(right) > 0, tree
    for x, y in zip(left, right):
      np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  with pytest.raises(ValueError, match="policy-only run directory"):
    gait.load_gait_policy(folder, step=2)
  # A skill set whose stage 1 is not the one the run was trained over (its codebook changed) is refused, and
  # what was shipped stays.
  other = policy_io.load_policy(tmp_path / "toy" / "stage1")
  other = dataclasses.replace(other, params={**other.params, "codebook": other.params["codebook"] + 1e-3})
  policy_io.save_policy_file(other, tmp_path / "toy" / "stage1" / policy_io.POLICY_FILE)
  with pytest.raises(ValueError, match=r"frozen stage-1 decoder .* is not that of the stage 1 it would ship with"):
    pretrained.ship_stage2(a, "toy", root=tmp_path)
  assert gait.load_gait_policy(folder).step == 4
  # Shipping a stage 1 keeps a stage 2 trained over it and removes one that was not (with its export).
  assert not pretrained.drop_stale_stage2(tmp_path / "toy", policy_io.load_policy(helpers.stage1_run()))
  assert (folder / "config.json").is_file()
  (tmp_path / "toy" / "export_stage2").mkdir()
  assert pretrained.drop_stale_stage2(tmp_path / "toy", other)
  assert not folder.exists() and not (tmp_path / "toy" / "export_stage2").exists()
  assert not pretrained.drop_stale_stage2(tmp_path / "toy", other)  # nothing left to drop


def test_gait_run_directory_is_self_describing(runs):
  a = runs[0]
  run = gait.load_gait_run_config(a)
  assert run.train == helpers.gait_config_tiny()
  assert run.stage1["step"] == 2 and run.stage1["network_kwargs"]["num_codes"] == 8
  assert run.demos["pairs"] > 0 and run.network_kwargs["context_size"] == 6
  assert run.network_kwargs["critic_size"] == 179 and run.discriminator_kwargs["proprio_size"] == 126
  stage1_space = policy_io.load_run_config(helpers.stage1_run()).env.action_space
  assert run.env.action_space is robot_lib.ActionSpace(stage1_space)
  assert checkpoint.all_steps(a) == [2, 4]
  metrics = logging_lib.read_metrics(a)
  for key in ("train/episode_return", "train/kl", "train/entropy", "reward/reward_context",
              "reward/adversarial", "amp/loss", "amp/real_accuracy", "vq/perplexity", "context/speed_error"):
    assert key in metrics and np.all(np.isfinite(metrics[key])), key
  assert np.all(metrics["train/entropy"] <= np.log(8) + 1e-5)  # a categorical over the 8 stage-1 codes
  summary = json.loads((a / "summary.json").read_text())
  assert summary["iterations"] == 4 and summary["checkpoint_step"] == 4
  with pytest.raises(FileExistsError, match="already holds a run"):
    gait.train_gait_activation(helpers.gait_config_tiny(), helpers.stage1_run(), demos=helpers.demos_file(),
                               run_dir=a, iterations=5, progress=False)
  other = helpers.gait_config_tiny().with_overrides(["amp.learning_rate=0.5"])
  with pytest.raises(ValueError, match="differs in"):
    gait.train_gait_activation(other, helpers.stage1_run(), demos=helpers.demos_file(), run_dir=a,
                               iterations=5, resume=True, progress=False)


def test_gait_config_overrides_and_errors():
  cfg = gait_config.GaitTrainConfig().with_overrides(
      ["num_envs=32", "amp.scale_adversarial=0.5", "encoder_hidden=64,64", "objective=least_squares"])
  assert (cfg.ppo.num_envs, cfg.amp.scale_adversarial, cfg.network.encoder_hidden) == (32, 0.5, (64, 64))
  assert cfg.amp.reward_config().objective.value == "least_squares"
  assert cfg.amp.loss_config().grad_penalty == 10.0  # the least-squares default
  assert gait_config.GaitTrainConfig.from_dict(cfg.to_dict()) == cfg
  with pytest.raises(ValueError, match="ambiguous"):
    cfg.with_overrides(["num_minibatches=2"])
  with pytest.raises(ValueError, match="unknown gait config key 'scale_adversary'"):
    cfg.with_overrides(["scale_adversary=1"])
  with pytest.raises(ValueError, match="amp.scale_adversarial"):
    cfg.with_overrides(["amp.scale_adversarial=-1"])
  with pytest.raises(ValueError, match="amp.objective"):
    cfg.with_overrides(["amp.objective=wasserstein"])


def test_env_config_follows_the_stage1_actuation():
  stage1_env = policy_io.load_run_config(helpers.stage1_run()).env
  train, env = gait_config.load_gait_configs(None, ["env.max_episode_steps=50", "num_envs=8"], stage1_env)
  assert env.max_episode_steps == 50 and train.ppo.num_envs == 8
  assert env.action_space == stage1_env.action_space and env.pd == stage1_env.pd
  with pytest.raises(ValueError, match="action_scale"):
    gait_config.load_gait_configs(None, ["env.action_scale=0.25"], stage1_env)
  with pytest.raises(ValueError, match="env.nope"):
    gait_config.load_gait_configs(None, ["env.nope=1"], stage1_env)
  bad = dataclasses.replace(stage1_env, action_scale=stage1_env.action_scale * 2)
  with pytest.raises(ValueError, match="frozen decoder"):
    gait_config.check_env_matches_stage1(env, bad)


class ToyState(NamedTuple):
  """A toy env state meeting the stage-2 loop's env contract (obs, reward, done, metrics, info, ...)."""

  obs: dict
  reward: jnp.ndarray
  done: jnp.ndarray
  metrics: dict
  info: dict
  truncation: jnp.ndarray
  final_obs: dict
  key: jax.Array
  target: jnp.ndarray
  t: jnp.ndarray


class ToyContextEnv:
  """The context asks for one of the K codes (one-hot [K]); r_c = 1 when the executed action is the frozen
  decoder's action of that code (nearest of the K decoded actions), else 0. Random code choice scores 1/K;
  learning which code the context asks for scores 1. Episodes last 8 steps (truncation)."""

  def __init__(self, code_actions: jnp.ndarray, proprio_size: int):
    self.code_actions, self.p = code_actions, proprio_size

  def _obs(self, target):
    context = jax.nn.one_hot(target, self.code_actions.shape[0])
    state = jnp.zeros(self.p)
    return {"state": state, "context": context, "privileged_state": jnp.concatenate([state, context])}

  def reset(self, key):
    key, sub = jax.random.split(key)
    target = jax.random.randint(sub, (), 0, self.code_actions.shape[0])
    zero = jnp.zeros(())
    obs = self._obs(target)
    return ToyState(obs, zero, zero, {"reward/reward_context": zero}, {"truncation": zero}, zero, obs, key,
                    target, jnp.zeros((), jnp.int32))

  def step(self, state, action):
    nearest = jnp.argmin(jnp.sum(jnp.square(self.code_actions - action), -1))
    reward = (nearest == state.target).astype(jnp.float32)
    key, sub = jax.random.split(state.key)
    target = jax.random.randint(sub, (), 0, self.code_actions.shape[0])
    t = state.t + 1
    done = (t >= 8).astype(jnp.float32)
    obs = self._obs(target)
    return ToyState(obs, reward, done, {"reward/reward_context": reward}, {"truncation": done}, done, obs, key,
                    target, jnp.where(done > 0, 0, t))


def train_toy(iterations: int = 40, num_devices: int = 1, overrides: tuple[str, ...] = (),
              kickstart: bool = False):
  """The stage-2 loop on :class:`ToyContextEnv`: (trainer, final state, frozen decoder, per-iteration r_c, last
  metrics); ``kickstart`` labels the demos with each code's context and index (for ``ppo.teacher_coef``)."""
  k, p = 6, 4
  stage1 = networks.make_vq_policy_networks(p, 2, 3, action_size=3, latent_size=2, num_codes=k,
                                            encoder_hidden=(8,), decoder_hidden=(16,), value_hidden=(8,),
                                            decoder_output_scale=1.0, codebook_init_scale=1.0)
  frozen = context_lib.make_frozen_decoder(stage1.init(jax.random.PRNGKey(0)), None, p)
  nets = context_lib.make_context_networks(stage1, k, p + k, encoder_hidden=(32,), value_hidden=(32,))
  code_actions = nets.decode(frozen, jnp.zeros((k, p)), jnp.arange(k))
  disc_nets = disc_lib.make_discriminator_networks(p, 3, hidden_sizes=(16,))
  config = gait_config.GaitTrainConfig().with_overrides(
      ["num_envs=16", "unroll_length=8", "ppo.num_minibatches=2", "ppo.update_epochs=4", "amp.num_minibatches=2",
       "ppo.learning_rate=3e-3", "ppo.lr_schedule=constant", "ppo.entropy_coef=0",
       "ppo.normalize_observations=false", f"ppo.num_devices={num_devices}", *overrides])
  trainer = gait_ppo.make_gait_train(config, ToyContextEnv(code_actions, p), nets, disc_nets, frozen)
  demo_pairs = gait_ppo.DemoPairs(jnp.zeros((k, p)), code_actions)  # every code's action is "real": r_g is no hint
  if kickstart:  # demo k: the context that asks for code k, labelled with code k
    demo_pairs = demo_pairs._replace(code=jnp.arange(k), context=jnp.eye(k))
  state = trainer.init(jax.random.PRNGKey(1))
  rewards, history = [], []
  for _ in range(iterations):
    state, metrics = trainer.step(state, demo_pairs)
    rewards.append(float(metrics["reward/reward_context"]))
    history.append({key: float(v) for key, v in metrics.items() if key.startswith("train/teacher")})
  metrics["history"] = history
  return trainer, state, frozen, rewards, metrics


def test_seeded_gait_loop_learns_to_pick_the_code_the_context_asks_for():
  trainer, state, frozen, rewards, metrics = train_toy()
  first, last = np.mean(rewards[:3]), np.mean(rewards[-3:])
  print(f"toy context reward: first 3 iterations {first:.3f}, last 3 {last:.3f}")
  assert abs(first - 1.0 / 6) < 0.1, first  # 1/6 at random
  assert last > 0.8, (first, last)
  # The learner's reward is r = r_c + γ r_g (γ = amp.scale_adversarial = 1): so are its per-step means.
  gamma = trainer.model.config.amp.scale_adversarial
  total = metrics["reward/reward_context"] + gamma * metrics["reward/adversarial"]
  np.testing.assert_allclose(float(metrics["train/step_reward"]), float(total), rtol=1e-5)
  assert float(metrics["reward/adversarial"]) > 0
  for name in ("codebook", "log_std"):  # the frozen part went through 40 jitted iterations unchanged
    np.testing.assert_array_equal(np.asarray(state.frozen.params[name]), np.asarray(frozen.params[name]))


def test_kickstarting_from_demo_codes_teaches_the_context_encoder_before_any_reward():
  """ppo.teacher_coef > 0: the cross-entropy against the demos' stage-1 codes pulls the encoder to the code
  each context asks for, so the toy task is solved in a few iterations; the weight decays linearly to 0."""
  fast = ("ppo.learning_rate=1e-2",)
  kick = fast + ("ppo.teacher_coef=2", "ppo.teacher_iterations=8")
  _, _, _, rewards, metrics = train_toy(10, overrides=kick, kickstart=True)
  history = metrics["history"]
  print("kickstart r_c", np.round(rewards, 3), "teacher loss", [round(h["train/teacher_loss"], 3) for h in history])
  np.testing.assert_allclose([h["train/teacher_weight"] for h in history[:9]], 2 * (1 - np.arange(9) / 8), atol=1e-5)
  assert history[0]["train/teacher_loss"] > 1.5  # ~log 6 = 1.79 at the near-uniform start
  assert history[7]["train/teacher_loss"] < 0.5 and history[7]["train/teacher_accuracy"] == 1.0
  _, _, _, plain, _ = train_toy(10, overrides=fast)
  print("plain r_c", np.round(plain, 3))
  assert np.mean(rewards[-3:]) > 0.8 and np.mean(rewards[-3:]) > np.mean(plain[-3:]) + 0.2, (rewards, plain)
  with pytest.raises(TypeError):  # kickstarting without labelled demos cannot silently run
    train_toy(1, overrides=kick, kickstart=False)


TWO_DEVICE_SCRIPT = r"""
import json
import vqloco, jax, numpy as np
from tests.training.test_gait_training import train_toy
assert jax.device_count() == 2, jax.devices()
trainer, state, frozen, rewards, _ = train_toy(40, num_devices=2)
print("RESULT" + json.dumps({"rewards": rewards, "sharding": list(state.env_state.obs["context"].sharding.spec),
                             "compiles": trainer.step._cache_size()}))
"""


def test_gait_loop_on_two_devices_learns_the_toy_task():
  """shard_map over 2 forced CPU devices: the env batch is split, gradients averaged, and it still learns."""
  env = dict(os.environ)
  env["XLA_FLAGS"] = ("--xla_force_host_platform_device_count=2 "
                      "--xla_cpu_enable_concurrency_optimized_scheduler=false")
  root = Path(__file__).resolve().parents[2]
  env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
  proc = subprocess.run([sys.executable, "-c", TWO_DEVICE_SCRIPT], cwd=root, env=env, capture_output=True,
                        text=True, timeout=300)
  assert proc.returncode == 0, proc.stderr[-3000:]
  result = json.loads(proc.stdout.split("RESULT", 1)[1])
  assert result["sharding"] == ["devices"] and result["compiles"] == 1
  assert np.mean(result["rewards"][-3:]) > 0.8, result["rewards"]


def test_gait_config_file_json_and_toml(tmp_path):
  stage1_env = imitation_env.default_config()
  path = tmp_path / "gait.json"
  path.write_text(json.dumps({"ppo": {"num_envs": 8}, "amp": {"scale_adversarial": 0.5},
                              "env": {"max_episode_steps": 40}}))
  train, env = gait_config.load_gait_configs(path, ["seed=3"], stage1_env)
  assert (train.ppo.num_envs, train.amp.scale_adversarial, train.seed, env.max_episode_steps) == (8, 0.5, 3, 40)
  toml = tmp_path / "gait.toml"
  toml.write_text("seed = 2\n[amp]\nlearning_rate = 0.001\n")
  assert gait_config.load_gait_configs(toml, [], stage1_env)[0].amp.learning_rate == 0.001
  path.write_text("{")
  with pytest.raises(ValueError, match="not valid JSON"):
    gait_config.load_gait_configs(path, [], stage1_env)
  with pytest.raises(FileNotFoundError, match="config file not found"):
    gait_config.load_gait_configs(tmp_path / "missing.json", [], stage1_env)


def test_bundled_stage2_config_by_name():
  train, env = gait_config.load_gait_configs("stage2_cpu", ["num_envs=16"], imitation_env.default_config())
  assert train.ppo.num_envs == 16 and train.amp.balance_gaits and train.amp.scale_adversarial == 0.5
  assert env.targets.sit_speed_range == (0.0, 0.3)
