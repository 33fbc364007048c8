"""The context reward r_c = exp(cos(θ − θᵈ) − 1) · exp(−|v − vᵈ|) · exp(−|h − hᵈ|) against hand-computed
values."""

from __future__ import annotations

import math

import vqloco  # noqa: F401
import jax.numpy as jnp
import numpy as np
import pytest

from vqloco import rewards


def _reward(heading, velocity, height, direction, speed, target_height, **config):
  args = [jnp.asarray(x, jnp.float32) for x in (heading, velocity, height, direction, speed, target_height)]
  return float(rewards.compute_context_reward(*args, config=rewards.ContextRewardConfig(**config)))


def test_perfect_tracking_scores_one():
  # Facing and moving at 1 m/s along θᵈ = 0.7 rad, at the target height: every factor exp(0) = 1.
  v = [math.cos(0.7), math.sin(0.7)]
  assert _reward(0.7, v, 0.3, 0.7, 1.0, 0.3) == pytest.approx(1.0, abs=1e-6)


def test_hand_computed_values():
  # Facing 90° off the target: exp(cos(π/2) − 1) = e^−1 = 0.367879; speed 0.5 vs 1.5 m/s: e^−1;
  # height 0.25 vs 0.3 m: e^−0.05 = 0.951229. Product e^−2.05 = 0.128735.
  assert _reward(math.pi / 2, [0.5, 0.0], 0.25, 0.0, 1.5, 0.3) == pytest.approx(0.128735, rel=1e-5)
  # Facing away (Δθ = π): e^−2 = 0.135335; speed ‖(0.6, 0.8)‖ = 1 = vᵈ and height match: 1.
  assert _reward(math.pi, [0.6, 0.8], 0.5, 0.0, 1.0, 0.5) == pytest.approx(0.135335, rel=1e-5)
  # Sitting target 0.1 m at 0.3235 m standing still, target speed 0: e^−0.2235 = 0.799718.
  assert _reward(0.0, [0.0, 0.0], 0.3235, 0.0, 0.0, 0.1) == pytest.approx(0.799718, rel=1e-5)


def test_direction_wraps_around():
  # θ = −3, θᵈ = 3: Δθ = −6 rad ≡ 0.283185 rad; exp(cos(6) − 1) = exp(0.960170 − 1) = 0.960953.
  assert _reward(-3.0, [0.0, 0.0], 0.3, 3.0, 0.0, 0.3) == pytest.approx(0.960953, rel=1e-5)
  assert _reward(-3.0, [0.0, 0.0], 0.3, 3.0, 0.0, 0.3) == pytest.approx(
      _reward(0.0, [0.0, 0.0], 0.3, 2 * math.pi - 6.0, 0.0, 0.3), rel=1e-6
  )


def test_speed_versus_vector_velocity_error():
  # Facing +x with target (θᵈ = 0, vᵈ = 1) but moving sideways at 1 m/s: the paper compares speeds (error 0,
  # reward 1); the vector variant sees ‖(0, 1) − (1, 0)‖ = √2 and gives e^−1.414214 = 0.243117.
  assert _reward(0.0, [0.0, 1.0], 0.3, 0.0, 1.0, 0.3) == pytest.approx(1.0, abs=1e-6)
  assert _reward(0.0, [0.0, 1.0], 0.3, 0.0, 1.0, 0.3, velocity_error="vector") == pytest.approx(
      0.243117, rel=1e-5
  )


def test_coefficients_and_factors():
  config = rewards.ContextRewardConfig(coef_direction=2.0, coef_speed=2.0, coef_height=10.0)
  factors = rewards.compute_context_factors(
      config, jnp.float32(math.pi / 3), jnp.array([0.5, 0.0]), jnp.float32(0.2), jnp.float32(0.0),
      jnp.float32(1.0), jnp.float32(0.3),
  )
  # direction exp(2 (cos 60° − 1)) = e^−1; speed exp(−2 · 0.5) = e^−1; height exp(−10 · 0.1) = e^−1.
  for name in rewards.CONTEXT_FACTOR_NAMES:
    assert float(factors[name]) == pytest.approx(math.exp(-1.0), rel=1e-5), name
  terms = rewards.compute_context_terms(factors)
  assert float(terms["reward_context"]) == pytest.approx(math.exp(-3.0), rel=1e-5)  # 0.049787
  scaled = rewards.scale_rewards(terms, rewards.ContextRewardConfig(scale_context=0.5).scales)
  assert float(scaled["reward_context"]) == pytest.approx(0.5 * math.exp(-1.0) ** 3, rel=1e-5)


def test_batched_shapes_broadcast():
  heading = jnp.zeros((2, 3))
  velocity = jnp.broadcast_to(jnp.array([1.0, 0.0]), (2, 3, 2))
  speeds = jnp.array([[0.0, 1.0, 2.0], [3.0, 1.0, 1.5]])
  out = rewards.compute_context_reward(heading, velocity, jnp.full((2, 3), 0.3), jnp.zeros((2, 3)),
                                       speeds, jnp.full((2, 3), 0.3))
  assert out.shape == (2, 3)
  np.testing.assert_allclose(out, np.exp(-np.abs(1.0 - np.asarray(speeds))), rtol=1e-6)


def test_bad_config_raises():
  with pytest.raises(ValueError, match="coef_speed"):
    rewards.ContextRewardConfig(coef_speed=0.0)
  with pytest.raises(ValueError, match="velocity_error"):
    rewards.ContextRewardConfig(velocity_error="angle")
  with pytest.raises(ValueError, match="scale_context"):
    rewards.ContextRewardConfig(scale_context=-1.0)
