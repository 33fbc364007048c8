"""Batched MJX environments: the PD physics core (base), the stage-1 imitation env and its parts
(observations, domain randomization, prioritized clip sampling, jump obstacles)."""

from vqloco.envs.base import PDParams, Physics, make_data, make_physics, step_action, step_pd
from vqloco.envs.imitation import (
    ImitationEnv,
    ImitationEnvConfig,
    ImitationState,
    TerminationConfig,
    default_config,
    eval_config,
)
from vqloco.envs.gait_activation import (
    GaitActivationEnv,
    GaitActivationEnvConfig,
    GaitActivationState,
    GaitTerminationConfig,
    TargetConfig,
    Targets,
    default_gait_config,
    eval_gait_config,
)
from vqloco.envs.obstacles import ObstacleConfig
from vqloco.envs.randomize import RandomizationConfig
from vqloco.envs.sampler import SamplerConfig, SamplingMode

__all__ = [
    "PDParams",
    "Physics",
    "make_data",
    "make_physics",
    "step_action",
    "step_pd",
    "ImitationEnv",
    "ImitationEnvConfig",
    "ImitationState",
    "TerminationConfig",
    "default_config",
    "eval_config",
    "ObstacleConfig",
    "RandomizationConfig",
    "SamplerConfig",
    "SamplingMode",
    "GaitActivationEnv",
    "GaitActivationEnvConfig",
    "GaitActivationState",
    "GaitTerminationConfig",
    "TargetConfig",
    "Targets",
    "default_gait_config",
    "eval_gait_config",
]
