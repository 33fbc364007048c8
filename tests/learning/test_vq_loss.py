"""The paper's VQ term: values, stop-gradient routing, and that it pulls the selected codes toward z."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from vqloco import learning
from vqloco.networks import vq


def test_vq_loss_value_hand_computed():
  # z = [1, 2], c = [0, 0]: ||z - c||^2 = 5 for both parts -> alpha (5 + beta 5) = 1 * 6.25
  loss, m = learning.compute_vq_loss(jnp.array([[1.0, 2.0]]), jnp.zeros((1, 2)), alpha=1.0, beta=0.25)
  np.testing.assert_allclose(float(loss), 6.25)
  np.testing.assert_allclose(float(m["vq/codebook_loss"]), 5.0)
  np.testing.assert_allclose(float(m["vq/commitment_loss"]), 5.0)
  loss, _ = learning.compute_vq_loss(jnp.array([[1.0, 2.0]]), jnp.zeros((1, 2)), alpha=2.0, beta=0.5)
  np.testing.assert_allclose(float(loss), 2.0 * (5.0 + 2.5))


def test_gradients_follow_the_stop_gradients():
  z, c = jnp.array([[1.0, 2.0]]), jnp.array([[0.5, -1.0]])
  grad_z, grad_c = jax.grad(lambda a, b: learning.compute_vq_loss(a, b, 1.0, 0.25)[0], argnums=(0, 1))(z, c)
  # d/dc ||sg[z] - c||^2 = -2 (z - c) = [-1, -6];  d/dz beta ||z - sg[c]||^2 = 2 beta (z - c) = [.25, 1.5]
  np.testing.assert_allclose(np.asarray(grad_c), [[-1.0, -6.0]])
  np.testing.assert_allclose(np.asarray(grad_z), [[0.25, 1.5]])
  grad_c = jax.grad(lambda b: learning.compute_vq_loss(z, b, 1.0, 0.25, codebook_term=False)[0])(c)
  np.testing.assert_allclose(np.asarray(grad_c), 0.0)


def test_codebook_loss_moves_the_selected_codes_toward_z():
  codebook = jnp.array([[0.0, 0.0], [5.0, 5.0], [-3.0, 1.0]])
  z = jnp.array([[1.0, 1.0], [1.4, 0.6], [4.0, 6.0]])  # picks codes 0, 0, 1; code 2 is unused

  def loss_fn(cb):
    q = vq.quantize(z, cb)
    return learning.compute_vq_loss(q.z, q.code)[0]

  start = vq.quantize(z, codebook)
  np.testing.assert_array_equal(np.asarray(start.index), [0, 0, 1])
  cb = codebook
  for _ in range(50):
    cb = cb - 0.5 * jax.grad(loss_fn)(cb)  # mean over 3 samples: code 1 contracts by 1 - .5 * 2/3 a step
  # code 0 -> mean of its z's (1.2, 0.8), code 1 -> (4, 6), code 2 untouched
  np.testing.assert_allclose(np.asarray(cb[0]), [1.2, 0.8], atol=1e-3)
  np.testing.assert_allclose(np.asarray(cb[1]), [4.0, 6.0], atol=1e-3)
  np.testing.assert_allclose(np.asarray(cb[2]), [-3.0, 1.0])
  before = float(jnp.sum((z - start.code) ** 2))
  after = float(jnp.sum((z - vq.quantize(z, cb).code) ** 2))
  assert after < 0.2 * before
