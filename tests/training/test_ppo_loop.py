"""The PPO loop on a toy Brax-API env: learning, truncation/termination plumbing, sampler hook, 2 devices."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import State
from flax import struct
from jax.sharding import PartitionSpec as P

from vqloco import networks, training
from vqloco.learning import sharded_ppo
from vqloco.training import imitation_ppo

ARENA = 2.0  # m, leaving |p|_inf > ARENA terminates
EPISODE_STEPS = 16  # truncation after this many steps
STEP = 0.2  # m per step at |a| = 1


class ReachEnv:
  """Move a 2-D point to a per-episode target; the target is only visible through s^f (the 'future').

  obs: proprio = p [2], future = g - p [2], critic = [p, g - p, t / EPISODE_STEPS] [5].
  action a [2] (raw Gaussian sample): p' = p + STEP * clip(a, -1, 1).
  reward exp(-4 |p' - g|^2). Episodes terminate outside the arena and are truncated after EPISODE_STEPS.
  The env auto-resets in step and reports info['truncation'] and info['final_obs'].
  """

  observation_sizes = (2, 2, 5)

  def _obs(self, p, g, t):
    return {
        "proprio": p,
        "future": g - p,
        "critic": jnp.concatenate([p, g - p, t[None] / EPISODE_STEPS]),
    }

  def _fresh(self, key):
    key_p, key_g = jax.random.split(key)
    return jax.random.uniform(key_p, (2,), minval=-1, maxval=1), jax.random.uniform(
        key_g, (2,), minval=-1, maxval=1)

  def reset(self, key: jax.Array) -> State:
    key, key_init = jax.random.split(key)
    p, g = self._fresh(key_init)
    t = jnp.zeros(())
    obs = self._obs(p, g, t)
    info = {"p": p, "g": g, "t": t, "rng": key, "truncation": jnp.zeros(()), "final_obs": obs,
            "episodes": jnp.zeros(()), "sampler_score": jnp.zeros(()),
            "empty": jnp.zeros((0,))}  # zero-size leaf, like MJX's Data.act for an actuator-free model
    return State(pipeline_state=None, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                 metrics={"distance": jnp.zeros(()), "episode/length": jnp.zeros(())}, info=info)

  def step(self, state: State, action: jax.Array) -> State:
    info = state.info
    p = info["p"] + STEP * jnp.clip(action, -1.0, 1.0)
    t = info["t"] + 1.0
    distance = jnp.linalg.norm(p - info["g"])
    reward = jnp.exp(-4.0 * distance**2)
    terminated = jnp.any(jnp.abs(p) > ARENA)
    truncated = (t >= EPISODE_STEPS) & ~terminated
    done = terminated | truncated
    final_obs = self._obs(p, info["g"], t)
    metrics = {"distance": distance, "episode/length": done * t}  # episode/*: set when an episode ends
    key, key_init = jax.random.split(info["rng"])
    p_new, g_new = self._fresh(key_init)
    p = jnp.where(done, p_new, p)
    g = jnp.where(done, g_new, info["g"])
    t = jnp.where(done, 0.0, t)
    info = {**info, "p": p, "g": g, "t": t, "rng": key, "truncation": truncated.astype(jnp.float32),
            "final_obs": final_obs, "episodes": info["episodes"] + done}
    return state.replace(obs=self._obs(p, g, t), reward=reward, done=done.astype(jnp.float32),
                         metrics=metrics, info=info)

  def update_sampler(self, state: State, axis_name: str | None = None) -> State:
    """Stand-in for the prioritized sampler: every env stores the global mean of finished episodes."""
    total = jnp.sum(state.info["episodes"])
    count = jnp.asarray(state.info["episodes"].shape[0], jnp.float32)
    if axis_name is not None:
      total, count = jax.lax.psum((total, count), axis_name)
    score = jnp.broadcast_to(total / count, state.info["episodes"].shape)
    return state.replace(info={**state.info, "sampler_score": score})


@struct.dataclass
class TypedState(State):
  """A State with the contract fields as typed attributes (the layout vqloco.envs.imitation uses)."""

  truncation: jnp.ndarray = 0.0
  final_obs: dict = struct.field(default_factory=dict)


class TypedReachEnv(ReachEnv):
  """ReachEnv with obs {"state": [s^p, s^f], "privileged_state"}, typed fields and a 1-arg sampler hook."""

  @staticmethod
  def _layout(obs):
    return {"state": jnp.concatenate([obs["proprio"], obs["future"]], -1), "privileged_state": obs["critic"]}

  def _typed(self, state: State) -> TypedState:
    info = {k: v for k, v in state.info.items() if k not in ("truncation", "final_obs")}
    return TypedState(pipeline_state=None, obs=self._layout(state.obs), reward=state.reward,
                      done=state.done, metrics=state.metrics, info=info,
                      truncation=state.info["truncation"], final_obs=self._layout(state.info["final_obs"]))

  def reset(self, key):
    return self._typed(super().reset(key))

  def step(self, state, action):
    inner = State(pipeline_state=None, obs=None, reward=state.reward, done=state.done,
                  metrics=state.metrics, info={**state.info, "truncation": state.truncation, "final_obs": None})
    return self._typed(super().step(inner, action))

  def update_sampler(self, state):
    return state


SMALL_NETS = ["latent_size=8", "num_codes=16", "encoder_hidden=32,32", "decoder_hidden=32,32",
              "value_hidden=32,32"]
LEARN = ["num_envs=64", "unroll_length=16", "num_minibatches=4", "update_epochs=4", "num_iterations=20",
         "lr_schedule=constant", "learning_rate=3e-3", "seed=0"] + SMALL_NETS
LEARN_ITERATIONS = 20


def make_nets(cfg: training.TrainConfig) -> networks.VQPolicyNetworks:
  return networks.make_vq_policy_networks(*ReachEnv.observation_sizes, action_size=2,
                                          **cfg.network.network_kwargs())


@pytest.fixture(scope="module")
def learned():
  """20 seeded PPO iterations on ReachEnv (64 envs x 16 steps each), shared by several tests."""
  cfg = training.TrainConfig().with_overrides(LEARN)
  trainer = training.make_train(cfg, ReachEnv(), make_nets(cfg))
  state = trainer.init(jax.random.PRNGKey(cfg.seed))
  history = []
  for _ in range(LEARN_ITERATIONS):
    state, metrics = trainer.step(state)
    history.append(jax.device_get(metrics))
  return trainer, state, history


def test_ppo_increases_return_on_the_toy_task(learned):
  _, state, history = learned
  returns = [float(m["train/episode_return"]) for m in history]
  # Random policy: ~2.0 per 16-step episode; seeds 0-3 reach ~10 by iteration 15-19 (measured).
  assert returns[0] < 3.0
  assert np.mean(returns[-3:]) > 7.0, returns
  assert float(history[-1]["env/distance"]) < 0.6 * float(history[0]["env/distance"])
  assert float(history[-1]["vq/perplexity"]) > 4.0  # the target is encoded in several codes, not one
  for m in history:
    assert all(np.isfinite(float(v)) for v in m.values())
    # the env's per-episode metric is averaged over finished episodes, like the loop's own count
    np.testing.assert_allclose(float(m["episode/length"]), float(m["train/episode_length"]), rtol=1e-6)
  assert int(state.iteration) == LEARN_ITERATIONS


def test_sampler_hook_sees_the_finished_episodes(learned):
  _, state, history = learned
  info = jax.device_get(state.env_state.info)
  # every env stores the global mean number of episodes finished so far
  np.testing.assert_allclose(info["sampler_score"], np.mean(info["episodes"]), rtol=1e-6)
  total = sum(float(m["train/episodes"]) for m in history)
  np.testing.assert_allclose(np.sum(info["episodes"]), total)


def test_rollout_bootstraps_truncation_from_the_true_final_observation(learned):
  trainer, state, _ = learned
  cfg = trainer.config.with_overrides(["unroll_length=40"])  # > EPISODE_STEPS: ends inside the unroll
  specs = sharded_ppo.state_specs(state)
  fn = jax.jit(jax.shard_map(
      lambda s: imitation_ppo.rollout(cfg, trainer.nets, trainer.env, s.learner, s, jax.random.PRNGKey(3)),
      mesh=trainer.mesh, in_specs=(specs,), out_specs=(specs, P(None, sharded_ppo.AXIS)), check_vma=False,
  ))
  _, data = jax.device_get(fn(state))
  trunc, term = data.truncation, data.termination
  assert trunc.sum() > 0 and np.all(trunc * term == 0)
  assert np.all(data.episode_length[trunc > 0] == EPISODE_STEPS)
  # Inside an episode V(s'_t) is V(s_{t+1}); at an end the next obs is a reset state, so it must differ.
  cont = (trunc[:-1] + term[:-1]) == 0
  np.testing.assert_allclose(data.next_value[:-1][cont], data.value[1:][cont], rtol=1e-5, atol=1e-5)
  # At truncations the bootstrap is V of the pre-reset state: p_f = p + STEP clip(a), t = EPISODE_STEPS.
  t_idx, e_idx = np.nonzero(trunc)
  p = data.obs.proprio[t_idx, e_idx]
  p_final = p + STEP * np.clip(data.policy.action[t_idx, e_idx], -1, 1)
  to_goal = data.obs.future[t_idx, e_idx] + p - p_final
  final = networks.Observation(p_final, to_goal, np.concatenate([p_final, to_goal, np.ones((len(p), 1))], 1))
  expected = trainer.nets.value_apply(state.learner.params, state.learner.normalizer, final)
  np.testing.assert_allclose(data.next_value[t_idx, e_idx], np.asarray(expected), rtol=1e-4, atol=1e-4)


def test_env_contract_and_device_errors():
  cfg = training.TrainConfig().with_overrides(["num_envs=4", "unroll_length=4", "num_minibatches=1"]
                                              + SMALL_NETS)

  class NoFinalObs(ReachEnv):
    def reset(self, key):
      state = super().reset(key)
      return state.replace(info={k: v for k, v in state.info.items() if k != "final_obs"})

  with pytest.raises(ValueError, match=r"State lacks \[.final_obs.\]"):
    training.make_train(cfg, NoFinalObs(), make_nets(cfg))
  wrong = networks.make_vq_policy_networks(3, 2, 5, action_size=2, **cfg.network.network_kwargs())
  with pytest.raises(ValueError, match=r"observation sizes .* = \(2, 2, 5\) but the networks expect \(3, 2, 5\)"):
    training.make_train(cfg, ReachEnv(), wrong)
  with pytest.raises(ValueError, match="devices exist"):
    training.make_train(cfg.with_overrides(["num_devices=4"]), ReachEnv(), make_nets(cfg))


def test_typed_state_fields_and_state_layout_match_the_info_layout():
  cfg = training.TrainConfig().with_overrides(["num_envs=8", "unroll_length=20", "num_minibatches=2",
                                               "update_epochs=1"] + SMALL_NETS)
  losses = []
  for env in (ReachEnv(), TypedReachEnv()):
    trainer = training.make_train(cfg, env, make_nets(cfg))
    state = trainer.init(jax.random.PRNGKey(0))
    state, metrics = trainer.step(state)
    losses.append((float(metrics["train/total_loss"]), float(metrics["train/episodes"])))
  assert losses[0][1] > 0  # episodes ended inside the unroll, so final_obs was used
  np.testing.assert_allclose(losses[1], losses[0], rtol=1e-5)


def test_ema_codebook_and_dead_code_reinit_in_the_loop():
  cfg = training.TrainConfig().with_overrides(["num_envs=8", "unroll_length=8", "num_minibatches=2",
                                               "update_epochs=2", "ema=true", "dead_code_reinit=true"]
                                              + SMALL_NETS)
  trainer = training.make_train(cfg, ReachEnv(), make_nets(cfg))
  state = trainer.init(jax.random.PRNGKey(1))
  start = np.asarray(state.learner.params["codebook"])
  state, metrics = trainer.step(state)
  # every code the rollout never chose was re-initialised (K = 16 codes, 64 samples: some are unused)
  assert float(metrics["vq/reinit_codes"]) == float(metrics["vq/dead_codes"]) > 0
  codebook = np.asarray(state.learner.params["codebook"])
  assert not np.allclose(codebook, start)
  # The codebook is the EMA estimate m_k / N~_k (re-initialised codes restart at N = 1, m = c), which an
  # Adam step on the (disabled) codebook loss would not produce.
  ema = jax.device_get(state.learner.ema)
  total = ema.cluster_size.sum()
  smoothed = (ema.cluster_size + cfg.vq.ema_eps) / (total + 16 * cfg.vq.ema_eps) * total
  np.testing.assert_allclose(codebook, ema.embed_sum / smoothed[:, None], rtol=1e-3, atol=1e-5)


def test_adaptive_learning_rate_rule():
  ppo = training.PPOConfig(desired_kl=0.01, min_learning_rate=1e-5, max_learning_rate=1e-2)
  lr = jnp.asarray(1e-3)
  np.testing.assert_allclose(float(training.adapt_learning_rate(ppo, lr, jnp.asarray(0.03))), 1e-3 / 1.5)
  np.testing.assert_allclose(float(training.adapt_learning_rate(ppo, lr, jnp.asarray(0.001))), 1.5e-3)
  np.testing.assert_allclose(float(training.adapt_learning_rate(ppo, lr, jnp.asarray(0.01))), 1e-3)
  np.testing.assert_allclose(float(training.adapt_learning_rate(ppo, jnp.asarray(1e-2), jnp.asarray(0.0))), 1e-2)


def test_minibatch_labels_are_balanced_and_device_count_independent():
  key, unroll, num_mb = jax.random.PRNGKey(5), 6, 4
  whole = np.asarray(sharded_ppo.minibatch_labels(key, jnp.arange(8), unroll, num_mb))  # [T, 8 envs]
  halves = [np.asarray(sharded_ppo.minibatch_labels(key, jnp.arange(4) + 4 * d, unroll, num_mb)) for d in (0, 1)]
  np.testing.assert_array_equal(whole, np.concatenate(halves, axis=1))
  for block in halves:  # each "device" holds 4 envs * 6 steps / 4 minibatches = 6 samples per minibatch
    np.testing.assert_array_equal(np.bincount(block.ravel(), minlength=num_mb), [6, 6, 6, 6])


def test_pure_train_equals_the_step_loop():
  cfg = training.TrainConfig().with_overrides(
      ["num_envs=8", "unroll_length=8", "num_minibatches=2", "update_epochs=1", "num_iterations=2",
       "latent_size=4", "num_codes=8", "encoder_hidden=16", "decoder_hidden=16", "value_hidden=16"])
  trainer = training.make_train(cfg, ReachEnv(), make_nets(cfg))
  final, metrics = jax.jit(trainer)(jax.random.PRNGKey(0))
  assert metrics["train/total_loss"].shape == (2,)
  state = trainer.init(jax.random.PRNGKey(0))
  for _ in range(2):
    state, _ = trainer.step(state)
  for a, b in zip(jax.tree.leaves(final.learner.params), jax.tree.leaves(state.learner.params)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


TWO_DEVICE_SCRIPT = r"""
import json, sys
import vqloco, jax, numpy as np
from vqloco import training
from tests.training.test_ppo_loop import ReachEnv, make_nets
assert jax.device_count() == 2, jax.devices()
out = {}
for devices in (1, 2):
  cfg = training.TrainConfig().with_overrides(sys.argv[1:] + [f"num_devices={devices}"])
  trainer = training.make_train(cfg, ReachEnv(), make_nets(cfg))
  state = trainer.init(jax.random.PRNGKey(0))
  losses = []
  for _ in range(cfg.ppo.num_iterations):
    state, m = trainer.step(state)
    losses.append(float(m["train/total_loss"]))
  params = jax.device_get(state.learner.params)
  out[devices] = dict(losses=losses, compiles=trainer.step._cache_size(), params=[np.asarray(x).tolist() for x in jax.tree.leaves(params)],
                      score=float(np.asarray(state.env_state.info["sampler_score"])[0]),
                      sharding=list(state.env_state.obs["proprio"].sharding.spec))
print("RESULT" + json.dumps(out))
"""


def test_two_devices_match_one_device():
  """shard_map over 2 forced CPU devices reproduces the 1-device run (EMA and dead-code re-init on)."""
  env = dict(os.environ)
  env["XLA_FLAGS"] = ("--xla_force_host_platform_device_count=2 "
                      "--xla_cpu_enable_concurrency_optimized_scheduler=false")
  root = Path(__file__).resolve().parents[2]
  env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
  args = ["num_envs=16", "unroll_length=8", "num_minibatches=4", "update_epochs=2", "num_iterations=3",
          "ema=true", "dead_code_reinit=true"] + SMALL_NETS
  proc = subprocess.run([sys.executable, "-c", TWO_DEVICE_SCRIPT, *args], cwd=root, env=env,
                        capture_output=True, text=True, timeout=300)
  assert proc.returncode == 0, proc.stderr[-3000:]
  result = json.loads(proc.stdout.split("RESULT", 1)[1])
  one, two = result["1"], result["2"]
  assert two["sharding"] == ["devices"]  # the env batch really is split over the 2 devices
  np.testing.assert_allclose(two["losses"], one["losses"], rtol=1e-4, atol=1e-5)
  for a, b in zip(one["params"], two["params"]):
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-4, atol=1e-5)
  assert two["score"] == one["score"]
  assert one["compiles"] == 1 and two["compiles"] == 1  # the step's output layout equals its input's
