"""Learning: PPO (GAE, clipped surrogate, value and entropy terms) and the paper's VQ loss, all pure.

Observation normalisation reuses brax's running statistics (``brax.training.acme.running_statistics``)
directly, so there is no normalizer module here.
"""

from vqloco.learning.ppo import (
    LossConfig,
    PPOBatch,
    TeacherTargets,
    compute_gae,
    compute_policy_loss,
    compute_ppo_loss,
    compute_value_loss,
    gaussian_entropy,
    gaussian_kl,
    normalize_advantages,
)
from vqloco.learning.vq_loss import compute_vq_loss
from vqloco.learning.amp import (
    AMPLossConfig,
    DiscriminatorBatch,
    compute_classification_loss,
    compute_discriminator_loss,
    compute_gradient_penalty,
    compute_logit_loss,
    compute_style_reward,
)

__all__ = [
    "LossConfig", "PPOBatch", "TeacherTargets", "compute_gae", "compute_policy_loss", "compute_ppo_loss",
    "compute_value_loss", "gaussian_entropy", "gaussian_kl", "normalize_advantages", "compute_vq_loss",
    "AMPLossConfig", "DiscriminatorBatch", "compute_classification_loss", "compute_discriminator_loss",
    "compute_gradient_penalty", "compute_logit_loss", "compute_style_reward",
]
