"""The stage-2 discriminator D(sᵖ, a) (paper Sec. II-C and appendix): an MLP 2×256 ReLU with one output logit.

Input x = [sᵖ, a]: the proprioception [126] (``obs["state"]`` of the gait-activation env, the first 126
values of the imitation env's ``obs["state"]``) and the action [12] the policy chose there, optionally
normalised by brax running statistics over x [P + A] (AMP's observation normaliser). The output is one logit
per pair; vqloco.learning.amp trains it and vqloco.rewards.adversarial turns it into the style reward. The
output layer is named ``output`` (vqloco.networks.mlp), which is what the logit regulariser penalises.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics

from vqloco.networks import mlp as mlp_lib

Params = dict[str, Any]


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity (holds functions)
class DiscriminatorNetworks:
  """Pure functions of the discriminator (the only interface losses and loops see).

  Attributes:
    init: key -> params (the flax ``params`` collection of the MLP).
    apply: (params, normalizer | None, proprio [..., P], action [..., A]) -> logits [...].
    apply_inputs: (params, x [..., P + A] already normalised) -> logits [...]; the gradient penalty
      differentiates this with respect to x.
    make_inputs: (normalizer | None, proprio, action) -> x [..., P + A] (concatenated, normalised).
    input_size: P + A.
    kwargs: the factory's keyword arguments (JSON-able).
  """

  init: Callable[[jax.Array], Params]
  apply: Callable[[Params, Any, jnp.ndarray, jnp.ndarray], jnp.ndarray]
  apply_inputs: Callable[[Params, jnp.ndarray], jnp.ndarray]
  make_inputs: Callable[[Any, jnp.ndarray, jnp.ndarray], jnp.ndarray]
  input_size: int
  kwargs: dict[str, Any]


def make_discriminator_networks(
    proprio_size: int,
    action_size: int,
    hidden_sizes: Sequence[int] = (256, 256),
    activation: str = "relu",
    output_init_scale: float = 1.0,
) -> DiscriminatorNetworks:
  """Builds the discriminator (defaults: the paper's 2×256 ReLU; the paper's sᵖ has 126 values and 12 actions).

  Args:
    proprio_size: P, the size of sᵖ.
    action_size: A.
    hidden_sizes: hidden layer widths.
    activation: hidden activation name (vqloco.networks.mlp.ACTIVATIONS).
    output_init_scale: variance scale of the output kernel's initializer (fan-in, truncated normal).

  Raises:
    ValueError: non-positive sizes or scale, unknown activation.
  """
  kwargs = dict(
      proprio_size=proprio_size, action_size=action_size, hidden_sizes=list(hidden_sizes),
      activation=activation, output_init_scale=output_init_scale,
  )
  for name in ("proprio_size", "action_size"):
    if int(kwargs[name]) < 1:
      raise ValueError(f"make_discriminator_networks: {name} must be >= 1, got {kwargs[name]}")
  if not hidden_sizes or any(int(w) < 1 for w in hidden_sizes):
    raise ValueError(f"make_discriminator_networks: hidden_sizes must be positive widths, got {hidden_sizes}")
  if not output_init_scale > 0:
    raise ValueError(f"make_discriminator_networks: output_init_scale must be > 0, got {output_init_scale}")
  out_init = jax.nn.initializers.variance_scaling(output_init_scale, "fan_in", "truncated_normal")
  net = mlp_lib.MLP(tuple(hidden_sizes), 1, mlp_lib.get_activation(activation), output_kernel_init=out_init)
  input_size = proprio_size + action_size

  def init(key: jax.Array) -> Params:
    return net.init(key, jnp.zeros((1, input_size)))["params"]

  def make_inputs(normalizer: Any, proprio: jnp.ndarray, action: jnp.ndarray) -> jnp.ndarray:
    x = jnp.concatenate([proprio, action], axis=-1)
    return x if normalizer is None else running_statistics.normalize(x, normalizer)

  def apply_inputs(params: Params, x: jnp.ndarray) -> jnp.ndarray:
    return net.apply({"params": params}, x)[..., 0]

  def apply(params: Params, normalizer: Any, proprio: jnp.ndarray, action: jnp.ndarray) -> jnp.ndarray:
    return apply_inputs(params, make_inputs(normalizer, proprio, action))

  return DiscriminatorNetworks(
      init=init, apply=apply, apply_inputs=apply_inputs, make_inputs=make_inputs, input_size=input_size,
      kwargs=kwargs,
  )


def init_input_normalizer(networks: DiscriminatorNetworks) -> running_statistics.RunningStatisticsState:
  """Empty brax running statistics over the discriminator input [P + A] (update with
  ``running_statistics.update(state, x)`` on real and fake inputs before normalising)."""
  return running_statistics.init_state(jnp.zeros((networks.input_size,), jnp.float32))
