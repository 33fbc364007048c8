"""Reward kernels and named reward tables (pure functions of arrays; envs scale and log them)."""

from vqloco.rewards.imitation import (
    REWARD_NAMES,
    ImitationRewardConfig,
    TrackingFeatures,
    compute_end_effector_error,
    compute_exp_reward,
    compute_foot_features,
    compute_imitation_terms,
    compute_root_pose_error,
    compute_root_velocity_error,
    compute_sum_sq,
    features_from_reference,
    features_from_state,
    scale_rewards,
)

__all__ = [
    "REWARD_NAMES",
    "ImitationRewardConfig",
    "TrackingFeatures",
    "compute_end_effector_error",
    "compute_exp_reward",
    "compute_foot_features",
    "compute_imitation_terms",
    "compute_root_pose_error",
    "compute_root_velocity_error",
    "compute_sum_sq",
    "features_from_reference",
    "features_from_state",
    "scale_rewards",
]
