"""The paper's vector-quantization term (Sec. II-B, after van den Oord et al. 2017).

    L_vq = alpha * ( ||sg[z] - c_k||^2 + beta * ||z - sg[c_k]||^2 ),   alpha = 1, beta = 0.25 (App.)

The paper writes the negated term as a "vector quantized reward" r^q added to the imitation reward with
weight alpha. Its value is -(1 + beta) ||z - c_k||^2 either way; what matters are its gradients, which only
exist for the encoder (commitment) and the codebook (codebook term) — a reward fed to PPO would reach
neither. So, as in VQ-VAE and the VQ controllers the paper builds on, we add L_vq to the PPO objective as a
differentiable loss; the env's reward stays the imitation reward.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def compute_vq_loss(
    z: jnp.ndarray,
    code: jnp.ndarray,
    alpha: float = 1.0,
    beta: float = 0.25,
    codebook_term: bool = True,
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
  """Codebook + commitment loss averaged over the batch.

  Args:
    z: [..., D] encoder outputs.
    code: [..., D] selected codes c_k (differentiable w.r.t. the codebook; not the straight-through value).
    alpha: weight of the whole term.
    beta: weight of the commitment part.
    codebook_term: False drops ||sg[z] - c||^2 (when an EMA update moves the codebook instead).

  Returns:
    (loss, metrics) with ``vq/loss``, ``vq/codebook_loss`` and ``vq/commitment_loss`` (unweighted means of
    the squared distances summed over D).
  """
  codebook_loss = jnp.mean(jnp.sum(jnp.square(jax.lax.stop_gradient(z) - code), axis=-1))
  commitment_loss = jnp.mean(jnp.sum(jnp.square(z - jax.lax.stop_gradient(code)), axis=-1))
  loss = alpha * ((codebook_loss if codebook_term else 0.0) + beta * commitment_loss)
  return loss, {
      "vq/loss": loss,
      "vq/codebook_loss": codebook_loss,
      "vq/commitment_loss": commitment_loss,
  }
