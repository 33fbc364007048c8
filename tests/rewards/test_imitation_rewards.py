"""Imitation reward kernels against hand-computed values."""

from __future__ import annotations

import math

import vqloco  # noqa: F401
import jax.numpy as jnp
import numpy as np
import pytest

from vqloco import rewards


def _yaw_quat(yaw: float) -> np.ndarray:
  return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _features(**overrides) -> rewards.TrackingFeatures:
  base = dict(
      joint_pos=jnp.zeros(12),
      joint_vel=jnp.zeros(12),
      root_pos=jnp.array([0.0, 0.0, 0.3]),
      root_quat=jnp.array([1.0, 0.0, 0.0, 0.0]),
      root_lin_vel=jnp.zeros(3),
      root_ang_vel=jnp.zeros(3),
      foot=jnp.zeros((4, 3)),
  )
  base.update({k: jnp.asarray(v, dtype=jnp.float32) for k, v in overrides.items()})
  return rewards.TrackingFeatures(**base)


def test_default_scales_are_peng_2020_and_sum_to_one():
  config = rewards.ImitationRewardConfig()
  assert config.scales == {
      "reward_pose": 0.5,
      "reward_velocity": 0.05,
      "reward_end_effector": 0.2,
      "reward_root_pose": 0.15,
      "reward_root_velocity": 0.1,
  }
  assert config.max_reward == pytest.approx(1.0)
  assert tuple(config.scales) == rewards.REWARD_NAMES


def test_terms_are_one_on_a_perfect_match():
  f = _features(joint_pos=np.full(12, 0.3), foot=np.ones((4, 3)))
  terms = rewards.compute_imitation_terms(rewards.ImitationRewardConfig(), f, f)
  for name, value in terms.items():
    assert float(value) == pytest.approx(1.0, abs=1e-6), name


def test_terms_match_hand_computed_values():
  ref = _features()
  foot = np.zeros((4, 3))
  foot[0, 0] = 0.05  # dx = 0.05 -> 0.0025
  foot[1, 2] = 0.02  # dz = 0.02 -> 3 * 0.0004 = 0.0012
  sim = _features(
      joint_pos=np.full(12, 0.1),  # Σ = 12 * 0.01 = 0.12
      joint_vel=np.array([1.0, -1.0] + [0.0] * 10),  # Σ = 2
      foot=foot,
      root_pos=[0.1, 0.0, 0.3],  # |Δp|² = 0.01
      root_quat=_yaw_quat(0.2),  # θ = 0.2 -> 0.5 θ² = 0.02
      root_lin_vel=[0.5, 0.0, 0.0],  # 0.25
      root_ang_vel=[0.0, 0.0, 1.0],  # 0.1 * 1 = 0.1
  )
  config = rewards.ImitationRewardConfig()
  terms = rewards.compute_imitation_terms(config, sim, ref)
  expected = {
      "reward_pose": math.exp(-5 * 0.12),  # 0.548812
      "reward_velocity": math.exp(-0.1 * 2),  # 0.818731
      "reward_end_effector": math.exp(-40 * 0.0037),  # 0.862431
      "reward_root_pose": math.exp(-20 * 0.03),  # 0.548812
      "reward_root_velocity": math.exp(-2 * 0.35),  # 0.496585
  }
  for name, value in expected.items():
    assert float(terms[name]) == pytest.approx(value, rel=1e-5), name
  scaled = rewards.scale_rewards(terms, config.scales)
  # 0.274406 + 0.040937 + 0.172486 + 0.082322 + 0.049659 = 0.619809
  assert float(sum(scaled.values())) == pytest.approx(0.619809, rel=1e-5)


def test_foot_features_use_the_heading_frame_and_world_height():
  # Root facing +y (yaw 90°); a foot 0.2 m in world +y is 0.2 m ahead (dx), at height 0.05 m.
  foot = jnp.array([[1.0, 2.2, 0.05]] * 4)
  feat = rewards.compute_foot_features(
      foot, jnp.array([1.0, 2.0, 0.3]), jnp.asarray(_yaw_quat(math.pi / 2))
  )
  np.testing.assert_allclose(np.asarray(feat), [[0.2, 0.0, 0.05]] * 4, atol=1e-6)


def test_bad_config_and_missing_scale_raise():
  with pytest.raises(ValueError, match="coef_pose"):
    rewards.ImitationRewardConfig(coef_pose=0.0)
  with pytest.raises(ValueError, match="scale_velocity"):
    rewards.ImitationRewardConfig(scale_velocity=-1.0)
  with pytest.raises(ValueError, match="no scale"):
    rewards.scale_rewards({"reward_x": jnp.ones(())}, {"reward_pose": 1.0})
