"""Training: configuration, the pure-functional PPO loop (``make_train(config, env, nets) -> train(key)``),
atomic checkpoints and metrics logging."""

from vqloco.training.config import (
    LR_SCHEDULES,
    NetworkConfig,
    PPOConfig,
    TrainConfig,
    VQConfig,
    validate_devices,
)
from vqloco.training.checkpoint import (
    Checkpointer,
    all_steps,
    config_differences,
    latest_step,
    load_extra_json,
    read_run_config,
    save_checkpoint,
    to_json_dict,
    write_run_config,
)
from vqloco.training.metrics_log import MetricsLogger, ProgressBar, ThroughputMeter, read_metrics
from vqloco.training.policy_io import LoadedPolicy, RunConfig, load_policy, load_run_config, load_training_state
from vqloco.training.policy_io import load_training_state as load_checkpoint
from vqloco.training.imitation import load_configs, resolve_clips, train_imitation
from vqloco.training.evaluate import Evaluator, evaluate_imitation, make_evaluator
from vqloco.training.demo_pairs import Demos, load_demos, record_demos
from vqloco.training.gait_config import AMPConfig, ContextNetworkConfig, GaitTrainConfig, load_gait_configs
from vqloco.training.gait import (
    GaitRunConfig,
    LoadedGaitPolicy,
    load_gait_policy,
    load_gait_run_config,
    train_gait_activation,
)
from vqloco.training.gait_eval import GaitEvalConfig, evaluate_gait
from vqloco.training.imitation_ppo import (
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
    "Checkpointer", "all_steps", "config_differences", "latest_step", "load_extra_json", "read_run_config",
    "save_checkpoint", "to_json_dict", "write_run_config",
    "MetricsLogger", "ProgressBar", "ThroughputMeter", "read_metrics",
    "LoadedPolicy", "RunConfig", "load_policy", "load_run_config", "load_training_state", "load_checkpoint",
    "load_configs", "resolve_clips", "train_imitation", "Evaluator", "evaluate_imitation", "make_evaluator",
    "Demos", "load_demos", "record_demos", "AMPConfig", "ContextNetworkConfig", "GaitTrainConfig",
    "load_gait_configs", "GaitRunConfig", "LoadedGaitPolicy", "load_gait_policy", "load_gait_run_config",
    "train_gait_activation", "GaitEvalConfig", "evaluate_gait",
]
