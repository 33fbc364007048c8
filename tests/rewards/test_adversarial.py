"""Adversarial rewards from discriminator logits: −log(1 − D) with the clamp, and AMP's least-squares form."""

from __future__ import annotations

import math

import vqloco  # noqa: F401
import jax.numpy as jnp
import numpy as np
import pytest

from vqloco import rewards


def _sigmoid_ce(logits, **config):
  return np.asarray(rewards.compute_adversarial_reward(jnp.asarray(logits, jnp.float32),
                                                       rewards.AdversarialRewardConfig(**config)))


def test_sigmoid_ce_hand_computed():
  # d = 0: D = 0.5, −log(0.5) = 0.693147; d = 2: 1 − σ(2) = 0.119203, −log = 2.126928;
  # d = −3: 1 − σ(−3) = 0.952574, −log = 0.048587; d = 20: 1 − D = 2.06e-9 < 1e-4, clamped to
  # −log(1e-4) = 9.210340.
  np.testing.assert_allclose(_sigmoid_ce([0.0, 2.0, -3.0, 20.0]), [0.693147, 2.126928, 0.048587, 9.210340],
                             rtol=1e-5)


def test_sigmoid_ce_matches_the_naive_formula_in_float64():
  d = np.linspace(-30.0, 30.0, 601)
  naive = -np.log(np.maximum(1.0 - 1.0 / (1.0 + np.exp(-d)), 1e-4))
  np.testing.assert_allclose(_sigmoid_ce(d), naive, rtol=1e-5, atol=1e-6)
  assert np.all(np.diff(_sigmoid_ce(d)) >= 0)  # monotone in the logit, flat beyond the clamp
  # A looser clamp: 1 − D >= 0.01 caps the reward at −log(0.01) = 4.605170.
  assert _sigmoid_ce([50.0], min_one_minus_d=0.01)[0] == pytest.approx(4.605170, rel=1e-6)


def test_least_squares_hand_computed():
  # max(0, 1 − 0.25 (d − 1)²): d = 1 -> 1; 0 and 2 -> 0.75; −0.5 -> 1 − 0.25 · 2.25 = 0.4375; −1 and 3 -> 0;
  # −2 -> max(0, 1 − 2.25) = 0.
  out = _sigmoid_ce([1.0, 0.0, 2.0, -0.5, -1.0, 3.0, -2.0], objective="least_squares")
  np.testing.assert_allclose(out, [1.0, 0.75, 0.75, 0.4375, 0.0, 0.0, 0.0], atol=1e-6)


def test_terms_table_and_scale():
  config = rewards.AdversarialRewardConfig(scale_adversarial=0.5)
  terms = rewards.compute_adversarial_terms(jnp.zeros(3), config)
  assert tuple(terms) == rewards.ADVERSARIAL_REWARD_NAMES
  scaled = rewards.scale_rewards(terms, config.scales)
  np.testing.assert_allclose(scaled["reward_adversarial"], 0.5 * math.log(2.0), rtol=1e-6)
  assert rewards.AdversarialRewardConfig().scales == {"reward_adversarial": 1.0}  # the paper's γ = 1


def test_bad_config_raises():
  with pytest.raises(ValueError, match="objective"):
    rewards.AdversarialRewardConfig(objective="hinge")
  with pytest.raises(ValueError, match="min_one_minus_d"):
    rewards.AdversarialRewardConfig(min_one_minus_d=0.0)
  assert rewards.AdversarialRewardConfig(objective="least_squares").objective is (
      rewards.DiscriminatorObjective.LEAST_SQUARES
  )
