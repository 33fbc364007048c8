"""Networks: MLPs with named layers, the vector quantizer and the stage-1 encoder/decoder/value networks."""

from vqloco.networks.context import (
    CodeSample,
    ContextPolicyNetworks,
    FrozenDecoder,
    GaitObservation,
    categorical_entropy,
    categorical_kl,
    categorical_log_prob,
    make_context_networks,
    make_frozen_decoder,
    make_gait_observation,
    sample_codes,
)
from vqloco.networks.discriminator import (
    DiscriminatorNetworks,
    init_input_normalizer,
    make_discriminator_networks,
)
from vqloco.networks.mlp import ACTIVATIONS, MLP, get_activation
from vqloco.networks.policy import (
    ActionSample,
    Observation,
    PolicyOutput,
    VQPolicyNetworks,
    make_inference_fn,
    make_observation,
    make_vq_policy_networks,
    normalize_observation,
    sample_actions,
)
from vqloco.networks.vq import (
    EMAState,
    Quantized,
    code_counts,
    codebook_metrics,
    dead_code_mask,
    ema_update,
    init_codebook,
    init_ema_state,
    lookup_codes,
    nearest_code,
    perplexity,
    quantize,
    reinit_dead_codes,
    reset_ema_codes,
    squared_distances,
    straight_through,
)

__all__ = [
    "ACTIVATIONS", "MLP", "get_activation",
    "ActionSample", "Observation", "PolicyOutput", "VQPolicyNetworks", "make_inference_fn",
    "make_observation", "make_vq_policy_networks", "normalize_observation", "sample_actions",
    "EMAState", "Quantized", "code_counts", "codebook_metrics", "dead_code_mask", "ema_update",
    "init_codebook", "init_ema_state", "lookup_codes", "nearest_code", "perplexity", "quantize",
    "reinit_dead_codes", "reset_ema_codes", "squared_distances", "straight_through",
    "DiscriminatorNetworks", "init_input_normalizer", "make_discriminator_networks",
    "CodeSample", "ContextPolicyNetworks", "FrozenDecoder", "GaitObservation", "categorical_entropy",
    "categorical_kl", "categorical_log_prob", "make_context_networks", "make_frozen_decoder",
    "make_gait_observation", "sample_codes",
]
