"""Stage-1 networks: paper sizes, named layers, straight-through into the encoder, adapter, sampling."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics

from vqloco import networks
from vqloco.networks import vq

P, F, C, A = 126, 60, 200, 12  # s^p and actions per the paper; F, C are placeholders for the env's layout


@pytest.fixture(scope="module")
def paper_nets():
  nets = networks.make_vq_policy_networks(P, F, C, action_size=A)
  return nets, nets.init(jax.random.PRNGKey(0))


def _obs(batch: int, key: int = 0) -> networks.Observation:
  k1, k2, k3 = jax.random.split(jax.random.PRNGKey(key), 3)
  return networks.Observation(
      jax.random.normal(k1, (batch, P)), jax.random.normal(k2, (batch, F)), jax.random.normal(k3, (batch, C))
  )


def test_paper_sizes_and_layer_names(paper_nets):
  nets, params = paper_nets
  shapes = jax.tree.map(lambda x: x.shape, params)
  assert shapes["encoder"]["hidden_0"]["kernel"] == (P + F, 256)
  assert shapes["encoder"]["hidden_1"]["kernel"] == (256, 256)
  assert shapes["encoder"]["output"]["kernel"] == (256, 32)
  assert shapes["codebook"] == (256, 32)
  assert shapes["decoder"]["hidden_0"]["kernel"] == (P + 32, 256)
  assert shapes["decoder"]["output"]["kernel"] == (256, 12)
  assert shapes["log_std"] == (12,)
  assert shapes["value"]["hidden_0"]["kernel"] == (C, 256)
  assert shapes["value"]["output"]["kernel"] == (256, 1)
  assert nets.num_codes == 256 and nets.latent_size == 32 and nets.action_size == 12


def test_apply_decodes_the_nearest_code(paper_nets):
  nets, params = paper_nets
  obs = _obs(5)
  out = nets.apply(params, None, obs)
  assert out.mean.shape == (5, 12) and out.std.shape == (5, 12)
  assert out.quantized.z.shape == (5, 32) and out.quantized.index.shape == (5,)
  z = nets.encode(params, obs)
  np.testing.assert_array_equal(np.asarray(out.quantized.index), np.asarray(vq.nearest_code(z, params["codebook"])))
  mean, _ = nets.decode(params, obs.proprio, params["codebook"][out.quantized.index])
  np.testing.assert_allclose(np.asarray(out.mean), np.asarray(mean), atol=1e-5)
  # state-independent std, initialised at init_std = 1
  np.testing.assert_allclose(np.asarray(out.std), 1.0)
  assert nets.value_apply(params, None, obs).shape == (5,)


def test_straight_through_gradient_reaches_the_encoder(paper_nets):
  nets, params = paper_nets
  obs = _obs(4, key=1)
  grads = jax.grad(lambda p: jnp.sum(nets.apply(p, None, obs).mean))(params)
  enc_norm = sum(float(jnp.sum(jnp.abs(g))) for g in jax.tree.leaves(grads["encoder"]))
  assert enc_norm > 0.0  # the decoder's gradient passes the argmin onto z
  # ...and none of it lands on the codebook: only the VQ loss trains the codes
  assert float(jnp.max(jnp.abs(grads["codebook"]))) == 0.0


def test_normalizer_is_applied_before_the_networks(paper_nets):
  nets, params = paper_nets
  obs = _obs(6, key=2)
  stats = running_statistics.update(running_statistics.init_state(jax.tree.map(lambda x: x[0], obs)), obs)
  manual = jax.tree.map(lambda x, m, s: (x - m) / s, obs, stats.mean, stats.std)
  np.testing.assert_allclose(
      np.asarray(nets.apply(params, stats, obs).mean), np.asarray(nets.apply(params, None, manual).mean), atol=1e-5
  )
  np.testing.assert_allclose(
      np.asarray(nets.value_apply(params, stats, obs)), np.asarray(nets.value_apply(params, None, manual)), atol=1e-5
  )


def test_sample_actions_log_prob_matches_the_gaussian_density(paper_nets):
  nets, params = paper_nets
  obs = _obs(3, key=3)
  sample = networks.sample_actions(nets, params, None, obs, jax.random.PRNGKey(7))
  mean, std, a = map(np.asarray, (sample.mean, sample.std, sample.action))
  expected = np.sum(-0.5 * ((a - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi), axis=-1)
  np.testing.assert_allclose(np.asarray(sample.log_prob), expected, rtol=1e-5)
  det = networks.sample_actions(nets, params, None, obs, jax.random.PRNGKey(7), deterministic=True)
  np.testing.assert_allclose(np.asarray(det.action), mean)
  policy = networks.make_inference_fn(nets)((None, params), deterministic=True)
  action, extras = policy({"proprio": obs.proprio, "future": obs.future, "critic": obs.critic}, jax.random.PRNGKey(0))
  np.testing.assert_allclose(np.asarray(action), mean, atol=1e-6)
  assert extras["code_index"].shape == (3,)


def test_make_observation_layouts_and_errors():
  p, f, x = jnp.ones((2, 3)), 2 * jnp.ones((2, 4)), 3 * jnp.ones((2, 5))
  direct = networks.make_observation({"proprio": p, "future": f, "critic": x})
  assert direct.critic.shape == (2, 5)
  built = networks.make_observation({"proprio": p, "future": f, "privileged": x})
  assert built.critic.shape == (2, 12)  # [s^p (3), s^f (4), privileged (5)]
  np.testing.assert_allclose(np.asarray(built.critic[0]), [1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 3])
  assert networks.make_observation({"proprio": p, "future": f}).critic.shape == (2, 7)
  pair = networks.make_observation(({"proprio": p, "future": f}, x))
  assert pair.critic.shape == (2, 5)
  assert networks.make_observation(direct) is direct
  flat = networks.make_observation({"state": jnp.concatenate([p, f], -1), "privileged_state": x}, proprio_size=3)
  np.testing.assert_allclose(np.asarray(flat.proprio), np.asarray(p))
  np.testing.assert_allclose(np.asarray(flat.future), np.asarray(f))
  assert flat.critic.shape == (2, 5)
  with pytest.raises(ValueError, match="proprio_size"):
    networks.make_observation({"state": p, "privileged_state": x})
  with pytest.raises(ValueError, match="missing key"):
    networks.make_observation({"proprio": p})
  with pytest.raises(ValueError, match="proprio"):
    networks.make_observation(jnp.ones(3))


def test_invalid_sizes_raise():
  with pytest.raises(ValueError, match="num_codes"):
    networks.make_vq_policy_networks(4, 4, 4, 2, num_codes=0)
  with pytest.raises(ValueError, match="encoder_hidden"):
    networks.make_vq_policy_networks(4, 4, 4, 2, encoder_hidden=(16, -1))
  with pytest.raises(ValueError, match="init_std"):
    networks.make_vq_policy_networks(4, 4, 4, 2, init_std=0.0)
  with pytest.raises(ValueError, match="activation"):
    networks.make_vq_policy_networks(4, 4, 4, 2, activation="gelu2")
