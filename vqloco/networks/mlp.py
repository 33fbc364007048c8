"""A plain multilayer perceptron with named layers (``hidden_0``, ``hidden_1``, ..., ``output``).

Layer names are part of the checkpoint format: stage 2 reloads the stage-1 decoder by these names.
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn

ActivationFn = Callable[[jnp.ndarray], jnp.ndarray]
Initializer = Callable[..., jnp.ndarray]

ACTIVATIONS: dict[str, ActivationFn] = {
    "relu": nn.relu,
    "elu": nn.elu,
    "tanh": nn.tanh,
    "swish": nn.swish,
}


def get_activation(name: str) -> ActivationFn:
  """Returns the activation function called ``name`` (one of :data:`ACTIVATIONS`).

  Raises:
    ValueError: for an unknown name.
  """
  if name not in ACTIVATIONS:
    raise ValueError(f"unknown activation {name!r}; expected one of {sorted(ACTIVATIONS)}")
  return ACTIVATIONS[name]


class MLP(nn.Module):
  """Dense layers ``hidden_{i}`` with an activation after each, then a linear ``output`` layer.

  Attributes:
    hidden_sizes: width of each hidden layer, e.g. (256, 256).
    output_size: width of the final linear layer.
    activation: applied after every hidden layer (not after the output).
    kernel_init: initializer of the hidden kernels.
    output_kernel_init: initializer of the output kernel (a small scale keeps initial outputs near 0).
  """

  hidden_sizes: Sequence[int]
  output_size: int
  activation: ActivationFn = nn.relu
  kernel_init: Initializer = jax.nn.initializers.lecun_uniform()
  output_kernel_init: Initializer = jax.nn.initializers.lecun_uniform()

  @nn.compact
  def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
    """Maps [..., in] to [..., output_size]."""
    for i, size in enumerate(self.hidden_sizes):
      x = nn.Dense(size, kernel_init=self.kernel_init, name=f"hidden_{i}")(x)
      x = self.activation(x)
    return nn.Dense(self.output_size, kernel_init=self.output_kernel_init, name="output")(x)
