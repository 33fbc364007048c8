"""AMP discriminator losses: hand-computed classification terms, the gradient penalty against finite
differences, the loss assembly, and a discriminator that separates real from fake on a toy distribution."""

from __future__ import annotations

import math

import vqloco  # noqa: F401
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from brax.training.acme import running_statistics

from vqloco import learning, networks, rewards

P, A = 126, 12  # the paper's sᵖ and action sizes


@pytest.fixture(scope="module")
def nets():
  return networks.make_discriminator_networks(P, A)


def test_discriminator_shapes_and_names(nets):
  params = nets.init(jax.random.PRNGKey(0))
  assert set(params) == {"hidden_0", "hidden_1", "output"}
  assert params["hidden_0"]["kernel"].shape == (P + A, 256)
  assert params["hidden_1"]["kernel"].shape == (256, 256)
  assert params["output"]["kernel"].shape == (256, 1)
  logits = nets.apply(params, None, jnp.zeros((5, 7, P)), jnp.zeros((5, 7, A)))
  assert logits.shape == (5, 7)
  with pytest.raises(ValueError, match="hidden_sizes"):
    networks.make_discriminator_networks(P, A, hidden_sizes=())


def test_classification_loss_hand_computed():
  zero = jnp.zeros(4)

  def loss(objective, real, fake):
    return float(learning.compute_classification_loss(objective, real, fake))

  # BCE: ½ (−log σ(0) − log(1 − σ(0))) = ½ (log 2 + log 2) = log 2 = 0.693147.
  assert loss("sigmoid_ce", zero, zero) == pytest.approx(math.log(2), rel=1e-6)
  # BCE of sure answers d_real = 10, d_fake = −10: ½ (softplus(−10) + softplus(−10)) = 4.5398e-5.
  assert loss("sigmoid_ce", zero + 10, zero - 10) == pytest.approx(4.5398e-5, rel=1e-3)
  # Least squares: (0 − 1)² + (0 + 1)² = 2; at the targets ±1: 0; real 0.5, fake 0: 0.25 + 1 = 1.25.
  assert loss("least_squares", zero, zero) == pytest.approx(2.0)
  assert loss("least_squares", zero + 1, zero - 1) == pytest.approx(0.0)
  assert loss("least_squares", zero + 0.5, zero) == pytest.approx(1.25)


def _finite_difference_penalty(apply_inputs, params, x: np.ndarray, eps: float) -> np.ndarray:
  """Per-sample ‖∇ₓd‖² [N] by central differences, one batched apply over all 2·N·D perturbations."""
  n, dim = x.shape
  offsets = eps * np.eye(dim, dtype=np.float32)
  plus = (x[:, None, :] + offsets[None]).reshape(-1, dim)
  minus = (x[:, None, :] - offsets[None]).reshape(-1, dim)
  d_plus, d_minus = (np.asarray(apply_inputs(params, jnp.asarray(x))) for x in (plus, minus))
  grads = (d_plus - d_minus).reshape(n, dim) / (2 * eps)
  return np.sum(grads**2, axis=-1)


@pytest.mark.parametrize("activation, eps, rtol", [("tanh", 1e-2, 1e-3), ("relu", 1e-3, 1e-2)])
def test_gradient_penalty_equals_finite_differences(activation, eps, rtol):
  nets = networks.make_discriminator_networks(P, A, activation=activation)
  params = nets.init(jax.random.PRNGKey(1))
  x = np.asarray(jax.random.normal(jax.random.PRNGKey(2), (4, P + A)))
  fd = _finite_difference_penalty(nets.apply_inputs, params, x, eps)
  per_sample = [float(learning.compute_gradient_penalty(nets.apply_inputs, params, jnp.asarray(x[i : i + 1])))
                for i in range(4)]
  print(f"{activation}: ‖∇d‖² autodiff {np.round(per_sample, 5)} finite differences {np.round(fd, 5)}")
  np.testing.assert_allclose(per_sample, fd, rtol=rtol)
  batch = float(learning.compute_gradient_penalty(nets.apply_inputs, params, jnp.asarray(x)))
  assert batch == pytest.approx(float(np.mean(fd)), rel=rtol)  # the penalty is the batch mean


def _toy_batch(key: jax.Array, n: int) -> learning.DiscriminatorBatch:
  """Real and fake pairs that differ only in two of the 138 inputs: the first action component is
  N(+1, 0.5²) for real and N(−1, 0.5²) for fake, sᵖ[0] N(0.5, 1) vs N(−0.5, 1); everything else N(0, 1)."""
  keys = jax.random.split(key, 4)
  real_p, fake_p = (jax.random.normal(k, (n, P)) for k in keys[:2])
  real_a, fake_a = (jax.random.normal(k, (n, A)) for k in keys[2:])
  return learning.DiscriminatorBatch(
      real_proprio=real_p.at[:, 0].add(0.5), real_action=real_a.at[:, 0].set(1.0 + 0.5 * real_a[:, 0]),
      fake_proprio=fake_p.at[:, 0].add(-0.5), fake_action=fake_a.at[:, 0].set(-1.0 + 0.5 * fake_a[:, 0]),
  )


def test_loss_adds_up_the_terms(nets):
  params = nets.init(jax.random.PRNGKey(3))
  batch = _toy_batch(jax.random.PRNGKey(4), 32)
  for objective, coef in (("sigmoid_ce", 5.0), ("least_squares", 5.0)):  # LS: w_gp / 2 = 10 / 2
    config = learning.AMPLossConfig(objective=objective, logit_reg=0.05)
    assert config.grad_penalty_coef == coef
    loss, m = learning.compute_discriminator_loss(params, None, batch, nets=nets, config=config)
    expected = m["amp/classification"] + coef * m["amp/grad_penalty"] + 0.05 * m["amp/logit_loss"]
    assert float(loss) == pytest.approx(float(expected), rel=1e-6)
    kernel_sq = float(jnp.sum(params["output"]["kernel"] ** 2))
    assert float(m["amp/logit_loss"]) == pytest.approx(kernel_sq, rel=1e-6)
    # The penalty is differentiable in the parameters (second-order autodiff through the input gradient).
    grads = jax.grad(
        lambda p: learning.compute_discriminator_loss(p, None, batch, nets=nets, config=config)[0]
    )(params)
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree.leaves(grads))
    assert float(jnp.abs(grads["hidden_0"]["kernel"]).sum()) > 0
  with pytest.raises(ValueError, match="objective"):
    learning.AMPLossConfig(objective="wasserstein")
  assert learning.AMPLossConfig().grad_penalty == 5.0
  assert learning.AMPLossConfig(objective="least_squares").grad_penalty == 10.0


@pytest.mark.parametrize("objective", ["sigmoid_ce", "least_squares"])
def test_discriminator_separates_real_from_fake(nets, objective):
  config = learning.AMPLossConfig(objective=objective)
  reward_config = rewards.AdversarialRewardConfig(objective=objective)
  optimizer = optax.adam(1e-3)
  params = nets.init(jax.random.PRNGKey(5))
  # Input normaliser over both kinds of sample, as AMP keeps one.
  sample = _toy_batch(jax.random.PRNGKey(6), 2048)
  normalizer = running_statistics.update(
      networks.init_input_normalizer(nets),
      jnp.concatenate([jnp.concatenate([sample.real_proprio, sample.real_action], -1),
                       jnp.concatenate([sample.fake_proprio, sample.fake_action], -1)]),
  )

  @jax.jit
  def update(params, opt_state, key):
    batch = _toy_batch(key, 256)
    grads, metrics = jax.grad(learning.compute_discriminator_loss, has_aux=True)(
        params, normalizer, batch, nets=nets, config=config
    )
    updates, opt_state = optimizer.update(grads, opt_state)
    return optax.apply_updates(params, updates), opt_state, metrics

  opt_state = optimizer.init(params)
  for i in range(300):
    params, opt_state, metrics = update(params, opt_state, jax.random.PRNGKey(100 + i))
  held_out = _toy_batch(jax.random.PRNGKey(7), 4096)
  _, m = learning.compute_discriminator_loss(params, normalizer, held_out, nets=nets, config=config)
  style = {kind: float(jnp.mean(learning.compute_style_reward(
      params, normalizer, getattr(held_out, f"{kind}_proprio"), getattr(held_out, f"{kind}_action"),
      nets=nets, config=reward_config))) for kind in ("real", "fake")}
  print(f"{objective}: held-out accuracy real {float(m['amp/real_accuracy']):.3f} fake "
        f"{float(m['amp/fake_accuracy']):.3f}, logits {float(m['amp/real_logit']):.2f} / "
        f"{float(m['amp/fake_logit']):.2f}, grad penalty {float(m['amp/grad_penalty']):.4f}, "
        f"style reward {style}")
  # Bayes accuracy of the two cues combined is Φ(√(4² + 1²) / 2) = Φ(2.06) = 0.980 (measured after 300 steps:
  # 0.96 for both objectives); ask for 0.93 on 4096 fresh pairs of each kind.
  assert float(m["amp/real_accuracy"]) > 0.93 and float(m["amp/fake_accuracy"]) > 0.93
  assert style["real"] > style["fake"] + 0.05  # the penalty keeps logits small: real pairs still earn more
