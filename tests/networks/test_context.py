"""Stage-2 context networks: categorical log-prob / entropy / KL by hand, decoding through the frozen
stage-1 decoder, no gradient into the frozen part."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics

import vqloco  # noqa: F401
from vqloco import networks
from vqloco.networks import context as context_lib

P, F, C, X, K, D = 6, 4, 9, 3, 5, 2


@pytest.fixture(scope="module")
def setup():
  stage1 = networks.make_vq_policy_networks(P, F, C, action_size=3, latent_size=D, num_codes=K,
                                            encoder_hidden=(8,), decoder_hidden=(8,), value_hidden=(8,))
  params1 = stage1.init(jax.random.PRNGKey(0))
  obs1 = networks.Observation(jnp.arange(P, dtype=jnp.float32), jnp.ones(F), jnp.ones(C))
  norm1 = running_statistics.update(running_statistics.init_state(jax.tree.map(jnp.zeros_like, obs1)),
                                    jax.tree.map(lambda x: jnp.stack([x, 2 * x + 1]), obs1))
  nets = context_lib.make_context_networks(stage1, X, C + X, encoder_hidden=(8,), value_hidden=(8,))
  frozen = context_lib.make_frozen_decoder(params1, norm1, P)
  return stage1, params1, norm1, nets, frozen


def test_categorical_log_prob_entropy_and_kl_by_hand():
  logits = jnp.log(jnp.array([0.5, 0.25, 0.25]))  # p = (1/2, 1/4, 1/4)
  np.testing.assert_allclose(context_lib.categorical_log_prob(logits, jnp.array(1)), math.log(0.25), rtol=1e-6)
  # H = -(1/2 log 1/2 + 2 * 1/4 log 1/4) = 1.5 log 2 = 1.0397
  np.testing.assert_allclose(context_lib.categorical_entropy(logits), 1.5 * math.log(2.0), rtol=1e-6)
  # KL(p || uniform) = log 3 - H(p) = 1.0986 - 1.0397 = 0.0589
  kl = context_lib.categorical_kl(logits, jnp.zeros(3))
  np.testing.assert_allclose(kl, math.log(3.0) - 1.5 * math.log(2.0), rtol=1e-5)
  assert float(context_lib.categorical_kl(logits, logits + 7.0)) == pytest.approx(0.0, abs=1e-7)  # shift-free
  batch = jnp.stack([logits, jnp.zeros(3)])
  np.testing.assert_allclose(context_lib.categorical_log_prob(batch, jnp.array([0, 2])),
                             [math.log(0.5), -math.log(3.0)], rtol=1e-6)


def test_sampled_codes_follow_the_softmax():
  logits = jnp.log(jnp.array([0.7, 0.2, 0.1]))
  draws = jax.random.categorical(jax.random.PRNGKey(1), logits, shape=(20000,))
  freq = np.bincount(np.asarray(draws), minlength=3) / 20000
  np.testing.assert_allclose(freq, [0.7, 0.2, 0.1], atol=0.01)


def test_action_is_the_frozen_decoder_mean_of_the_chosen_code(setup):
  stage1, params1, norm1, nets, frozen = setup
  params = nets.init(jax.random.PRNGKey(2))
  assert set(params) == {"encoder", "value"}  # nothing of stage 1 is trainable
  obs = context_lib.GaitObservation(jnp.linspace(-1, 1, 2 * P).reshape(2, P), jnp.ones((2, X)), jnp.ones((2, C + X)))
  logits = nets.logits(params, None, obs)
  assert logits.shape == (2, K)
  assert float(jnp.max(jnp.abs(logits))) < 0.5  # small output init: near uniform over the codes
  sample = context_lib.sample_codes(nets, params, None, frozen, obs, jax.random.PRNGKey(3), deterministic=True)
  np.testing.assert_array_equal(sample.index, jnp.argmax(logits, -1))
  proprio_n = (obs.proprio - norm1.mean.proprio) / norm1.std.proprio
  expected, _ = stage1.decode(params1, proprio_n, params1["codebook"][sample.index])
  np.testing.assert_allclose(sample.action, expected, rtol=1e-6, atol=1e-7)
  np.testing.assert_allclose(sample.log_prob, context_lib.categorical_log_prob(logits, sample.index))
  assert nets.value_apply(params, None, obs).shape == (2,)


def test_no_gradient_reaches_the_frozen_decoder(setup):
  _, _, _, nets, frozen = setup
  proprio = jnp.ones((4, P))
  grads = jax.grad(lambda f: jnp.sum(nets.decode(f, proprio, jnp.array([0, 1, 2, 3]))))(frozen)
  assert all(float(jnp.max(jnp.abs(g))) == 0.0 for g in jax.tree.leaves(grads))


def test_bad_observation_and_sizes_raise(setup):
  stage1 = setup[0]
  with pytest.raises(ValueError, match="privileged_state"):
    context_lib.make_gait_observation({"state": jnp.zeros(3)})
  with pytest.raises(ValueError, match="sizes must be >= 1"):
    context_lib.make_context_networks(stage1, 0, 4)
