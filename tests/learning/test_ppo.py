"""PPO kernels: GAE by hand (incl. truncation) and against brax/numpy, surrogate, value loss, entropy, KL."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.agents.ppo import losses as brax_losses

from vqloco import learning, networks


def test_gae_hand_computed_with_truncation_and_termination():
  # gamma = 0.9, lambda = 0.8 -> gamma * lambda = 0.72. Three envs (columns), T = 3:
  # rewards [1, 2, 3], V(s) [.5, 1, 1.5], V(s') [1, 1.5, 2] in every column, except:
  #   col 0: no episode end.
  #     d = [1 + .9*1 - .5, 2 + .9*1.5 - 1, 3 + .9*2 - 1.5] = [1.4, 2.35, 3.3]
  #     A2 = 3.3, A1 = 2.35 + .72*3.3 = 4.726, A0 = 1.4 + .72*4.726 = 4.80272
  #   col 1: truncated after t=1, the true next obs has V = 4 (step 2 is a new episode)
  #     d1 = 2 + .9*4 - 1 = 4.6, A2 = 3.3, A1 = 4.6 (cut), A0 = 1.4 + .72*4.6 = 4.712
  #   col 2: terminated after t=1: d1 = 2 - 1 = 1, A1 = 1, A0 = 1.4 + .72*1 = 2.12
  rewards = jnp.array([[1.0] * 3, [2.0] * 3, [3.0] * 3])
  values = jnp.array([[0.5] * 3, [1.0] * 3, [1.5] * 3])
  next_values = jnp.array([[1.0] * 3, [1.5, 4.0, 1.5], [2.0] * 3])
  termination = jnp.array([[0.0] * 3, [0.0, 0.0, 1.0], [0.0] * 3])
  truncation = jnp.array([[0.0] * 3, [0.0, 1.0, 0.0], [0.0] * 3])
  returns, adv = learning.compute_gae(rewards, values, next_values, termination, truncation, 0.9, 0.8)
  expected = np.array([[4.80272, 4.712, 2.12], [4.726, 4.6, 1.0], [3.3, 3.3, 3.3]])
  np.testing.assert_allclose(np.asarray(adv), expected, rtol=1e-6)
  np.testing.assert_allclose(np.asarray(returns), expected + np.asarray(values), rtol=1e-6)


def _numpy_gae(r, v, nv, term, trunc, gamma, lam):
  adv = np.zeros_like(r)
  acc = np.zeros(r.shape[1])
  for t in reversed(range(r.shape[0])):
    delta = r[t] + gamma * (1 - term[t]) * nv[t] - v[t]
    acc = delta + gamma * lam * (1 - term[t]) * (1 - trunc[t]) * acc
    adv[t] = acc
  return adv


def test_gae_matches_numpy_loop_and_brax_without_truncation():
  rng = np.random.default_rng(0)
  t_len, batch = 7, 5
  r, v = rng.normal(size=(t_len, batch)), rng.normal(size=(t_len, batch))
  bootstrap = rng.normal(size=batch)
  ends = rng.random((t_len, batch)) < 0.2
  trunc = (ends & (rng.random((t_len, batch)) < 0.5)).astype(np.float64)
  term = ends.astype(np.float64) - trunc
  nv = rng.normal(size=(t_len, batch))
  _, adv = learning.compute_gae(*map(jnp.asarray, (r, v, nv, term, trunc)), 0.97, 0.9)
  np.testing.assert_allclose(np.asarray(adv), _numpy_gae(r, v, nv, term, trunc, 0.97, 0.9), rtol=1e-5, atol=1e-5)
  # With terminations only, V(s'_t) = V(s_{t+1}) (or the bootstrap) reproduces brax's compute_gae.
  nv_chain = np.concatenate([v[1:], bootstrap[None]], axis=0)
  zeros = np.zeros_like(r)
  vs, _ = learning.compute_gae(*map(jnp.asarray, (r, v, nv_chain, term, zeros)), 0.97, 0.9)
  brax_vs, _ = brax_losses.compute_gae(
      jnp.asarray(zeros), jnp.asarray(term), jnp.asarray(r), jnp.asarray(v), jnp.asarray(bootstrap), 0.9, 0.97
  )
  np.testing.assert_allclose(np.asarray(vs), np.asarray(brax_vs), rtol=1e-5, atol=1e-5)


def test_clipped_surrogate_hand_computed():
  # ratio = 1.5 (> 1 + 0.2): A = +1 -> min(1.5, 1.2) = 1.2; A = -1 -> min(-1.5, -1.2) = -1.5
  # loss = -mean([1.2, -1.5]) = 0.15; both samples are clipped-ratio samples -> clip_fraction 1
  old = jnp.zeros(2)
  new = jnp.log(jnp.array([1.5, 1.5]))
  loss, metrics = learning.compute_policy_loss(new, old, jnp.array([1.0, -1.0]), 0.2)
  np.testing.assert_allclose(float(loss), 0.15, rtol=1e-6)
  assert float(metrics["train/clip_fraction"]) == 1.0
  # ratio 1: the loss is -mean(A)
  loss, _ = learning.compute_policy_loss(old, old, jnp.array([2.0, 4.0]), 0.2)
  np.testing.assert_allclose(float(loss), -3.0)


def test_value_loss_hand_computed():
  # 0.5 * mean([(1-3)^2, (2-3)^2]) = 0.5 * 2.5 = 1.25
  loss, _ = learning.compute_value_loss(jnp.array([1.0, 2.0]), jnp.array([3.0, 3.0]))
  np.testing.assert_allclose(float(loss), 1.25)
  # clipped around old [0.9, 1.5] with eps 0.2: clipped V = [1.0, 1.7] -> errors^2 [4, 1.69]
  # max with unclipped [4, 1] -> [4, 1.69] -> 0.5 * 5.69 / 2 = 1.4225
  loss, _ = learning.compute_value_loss(jnp.array([1.0, 2.0]), jnp.array([3.0, 3.0]), jnp.array([0.9, 1.5]), 0.2)
  np.testing.assert_allclose(float(loss), 1.4225, rtol=1e-6)


def test_entropy_and_kl_closed_forms():
  # H(N(., 1)) = 0.5 + 0.5 ln(2 pi) = 1.4189385 per dim
  np.testing.assert_allclose(float(learning.gaussian_entropy(jnp.ones(3))), 3 * 1.4189385, rtol=1e-6)
  # KL(N(0, 1) || N(1, 2)) = ln 2 + (1 + 1) / (2 * 4) - 0.5 = 0.4431472
  kl = learning.gaussian_kl(jnp.zeros(1), jnp.ones(1), jnp.ones(1), 2 * jnp.ones(1))
  np.testing.assert_allclose(float(kl), 0.4431472, rtol=1e-6)
  assert float(learning.gaussian_kl(jnp.ones(2), jnp.ones(2), jnp.ones(2), jnp.ones(2))) == pytest.approx(0.0)


def test_advantage_normalization_is_global_over_devices():
  adv = jnp.array([[1.0, 2.0], [3.0, 10.0]])  # two "devices"
  local = jax.vmap(lambda a: learning.normalize_advantages(a, "d"), axis_name="d")(adv)
  flat = np.asarray(adv).ravel()
  np.testing.assert_allclose(np.asarray(local).ravel(), (flat - flat.mean()) / flat.std(), rtol=1e-5)


def test_ppo_loss_adds_up_its_terms_and_trains_the_encoder():
  nets = networks.make_vq_policy_networks(3, 2, 4, action_size=2, latent_size=4, num_codes=8,
                                          encoder_hidden=(16,), decoder_hidden=(16,), value_hidden=(16,))
  params = nets.init(jax.random.PRNGKey(0))
  k = jax.random.split(jax.random.PRNGKey(1), 4)
  obs = networks.Observation(jax.random.normal(k[0], (6, 3)), jax.random.normal(k[1], (6, 2)),
                             jax.random.normal(k[2], (6, 4)))
  sample = networks.sample_actions(nets, params, None, obs, k[3])
  batch = learning.PPOBatch(obs=obs, action=sample.action, log_prob=sample.log_prob, mean=sample.mean,
                            std=sample.std, value=jnp.zeros(6), advantage=jnp.arange(6.0) - 2.5,
                            target=jnp.ones(6))
  coefs = learning.LossConfig(entropy_coef=0.01, value_coef=0.5)
  loss_fn = functools.partial(learning.compute_ppo_loss, nets=nets, coefs=coefs)
  loss, m = jax.jit(loss_fn)(params, None, batch)
  parts = m["train/policy_loss"] + 0.5 * m["train/value_loss"] - 0.01 * m["train/entropy"] + m["vq/loss"]
  np.testing.assert_allclose(float(loss), float(parts), rtol=1e-6)
  assert float(m["train/kl"]) == pytest.approx(0.0, abs=1e-6)  # evaluated at the behaviour params
  assert float(m["train/clip_fraction"]) == 0.0
  grads, _ = jax.jit(jax.grad(loss_fn, has_aux=True))(params, None, batch)
  assert all(float(jnp.sum(jnp.abs(g))) > 0 for g in jax.tree.leaves(grads["encoder"]))
  assert float(jnp.sum(jnp.abs(grads["codebook"]))) > 0  # from the VQ codebook term
  assert float(jnp.sum(jnp.abs(grads["log_std"]))) > 0


def test_teacher_loss_hand_computed():
  from vqloco.learning import ppo as ppo_lib  # noqa: PLC0415

  mean = jnp.array([[1.0, 2.0], [0.0, 0.0]])
  teacher = jnp.array([[0.0, 0.0], [1.0, 1.0]])
  std = jnp.array([[1.0, 1.0], [0.5, 0.5]])
  weight = jnp.array([1.0, 0.5])
  # sample 0: mean((1, 4) / 2) = 1.25; sample 1: mean((1, 1) / (2 * 0.25)) = 2; (1.25 + 0.5 * 2) / 2 = 1.125
  np.testing.assert_allclose(ppo_lib.compute_teacher_loss(mean, std, teacher, weight), 1.125, rtol=1e-6)
  grads = jax.grad(lambda t, s: ppo_lib.compute_teacher_loss(mean, s, t, weight), argnums=(0, 1))(teacher, std)
  np.testing.assert_allclose(grads[0], 0.0)  # neither the teacher nor the std gets a gradient
  np.testing.assert_allclose(grads[1], 0.0)


def test_teacher_weight_decays_linearly_to_zero():
  from vqloco.learning import sharded_ppo  # noqa: PLC0415

  ppo = sharded_ppo.PPOConfig(teacher_coef=2.0, teacher_iterations=10)
  weights = [float(sharded_ppo.teacher_weight(ppo, jnp.int32(i))) for i in (0, 5, 10, 20)]
  np.testing.assert_allclose(weights, [2.0, 1.0, 0.0, 0.0])
