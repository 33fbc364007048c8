"""Training: configuration and the pure-functional PPO loop (``make_train(config, env, nets) -> train(key)``)."""

from vqloco.training.config import (
    LR_SCHEDULES,
    NetworkConfig,
    PPOConfig,
    TrainConfig,
    VQConfig,
    validate_devices,
)
from vqloco.training.ppo_loop import (
    AXIS,
    LearnerState,
    Trainer,
    TrainState,
    Transition,
    adapt_learning_rate,
    check_env,
    init_train_state,
    make_batch,
    make_optimizer,
    make_train,
    minibatch_step,
    rollout,
    sgd_step,
    train_step,
)

__all__ = [
    "LR_SCHEDULES", "NetworkConfig", "PPOConfig", "TrainConfig", "VQConfig", "validate_devices",
    "AXIS", "LearnerState", "Trainer", "TrainState", "Transition", "adapt_learning_rate", "check_env",
    "init_train_state", "make_batch", "make_optimizer", "make_train", "minibatch_step", "rollout",
    "sgd_step", "train_step",
]
