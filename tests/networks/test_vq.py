"""Vector quantizer: nearest code vs numpy, code<->index, straight-through, health metrics, EMA, dead codes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vqloco.networks import vq


def test_nearest_code_matches_numpy_brute_force():
  rng = np.random.default_rng(0)
  codebook = rng.normal(size=(16, 4)).astype(np.float32)
  z = rng.normal(size=(3, 5, 4)).astype(np.float32)
  expected = np.argmin(((z[..., None, :] - codebook) ** 2).sum(-1), axis=-1)
  index = vq.nearest_code(jnp.asarray(z), jnp.asarray(codebook))
  assert index.shape == (3, 5) and index.dtype == jnp.int32
  np.testing.assert_array_equal(np.asarray(index), expected)
  dist = vq.squared_distances(jnp.asarray(z), jnp.asarray(codebook))
  np.testing.assert_allclose(np.asarray(dist), ((z[..., None, :] - codebook) ** 2).sum(-1), atol=1e-4)


def test_code_index_round_trip():
  codebook = vq.init_codebook(jax.random.PRNGKey(1), 8, 3, scale=1.0)
  index = jnp.array([[7, 0, 3], [3, 3, 5]])
  codes = vq.lookup_codes(codebook, index)
  assert codes.shape == (2, 3, 3)
  np.testing.assert_array_equal(np.asarray(vq.nearest_code(codes, codebook)), np.asarray(index))


def test_init_codebook_range_and_errors():
  codebook = vq.init_codebook(jax.random.PRNGKey(0), 256, 32)
  assert codebook.shape == (256, 32)
  assert float(jnp.max(jnp.abs(codebook))) <= 1.0 / 256  # VQ-VAE default scale 1/K
  with pytest.raises(ValueError, match="num_codes"):
    vq.init_codebook(jax.random.PRNGKey(0), 0, 32)
  with pytest.raises(ValueError, match="scale"):
    vq.init_codebook(jax.random.PRNGKey(0), 4, 2, scale=-1.0)


def test_straight_through_forward_is_code_and_gradient_copies_to_z():
  z = jnp.array([0.3, -1.2])
  code = jnp.array([1.0, 2.0])
  w = jnp.array([2.0, -3.0])
  np.testing.assert_allclose(np.asarray(vq.straight_through(z, code)), [1.0, 2.0])
  # d/dz sum(w * st(z, c)) = w (identity Jacobian); d/dc = 0 (stopped).
  grad_z, grad_c = jax.grad(lambda a, b: jnp.sum(w * vq.straight_through(a, b)), argnums=(0, 1))(z, code)
  np.testing.assert_allclose(np.asarray(grad_z), [2.0, -3.0])
  np.testing.assert_allclose(np.asarray(grad_c), [0.0, 0.0])


def test_quantize_fields_are_consistent():
  codebook = jnp.array([[0.0, 0.0], [1.0, 1.0], [-1.0, 2.0]])
  z = jnp.array([[0.9, 0.8], [-0.7, 1.5], [0.1, -0.1]])
  q = vq.quantize(z, codebook)
  np.testing.assert_array_equal(np.asarray(q.index), [1, 2, 0])
  np.testing.assert_allclose(np.asarray(q.code), np.asarray(codebook[jnp.array([1, 2, 0])]))
  np.testing.assert_allclose(np.asarray(q.code_st), np.asarray(q.code), atol=1e-7)


def test_usage_perplexity_and_dead_codes_hand_computed():
  # indices [0, 0, 1, 2] over K=4: counts [2, 1, 1, 0], p = [.5, .25, .25, 0]
  # H = .5 ln 2 + 2 * .25 ln 4 = 1.5 ln 2  ->  perplexity = 2^1.5 = 2.8284271
  counts = vq.code_counts(jnp.array([0, 0, 1, 2]), 4)
  np.testing.assert_allclose(np.asarray(counts), [2, 1, 1, 0])
  metrics = vq.codebook_metrics(counts)
  np.testing.assert_allclose(float(metrics["vq/perplexity"]), 2.0**1.5, rtol=1e-6)
  assert float(metrics["vq/dead_codes"]) == 1.0
  assert float(metrics["vq/usage"]) == 0.75
  # uniform use of all K codes -> perplexity K; one code -> 1
  np.testing.assert_allclose(float(vq.perplexity(jnp.ones(8))), 8.0, rtol=1e-6)
  np.testing.assert_allclose(float(vq.perplexity(jnp.array([5.0, 0, 0]))), 1.0)
  # weights and a threshold: weighted counts [0.5, 3], threshold 1 -> code 0 is dead
  counts = vq.code_counts(jnp.array([0, 1, 1]), 2, weights=jnp.array([0.5, 1.0, 2.0]))
  np.testing.assert_allclose(np.asarray(counts), [0.5, 3.0])
  np.testing.assert_array_equal(np.asarray(vq.dead_code_mask(counts, 1.0)), [True, False])


def test_code_counts_sum_over_a_named_axis():
  index = jnp.array([[0, 1], [1, 1]])  # two "devices", two samples each
  counts = jax.vmap(lambda i: vq.code_counts(i, 3, axis_name="d"), axis_name="d")(index)
  np.testing.assert_allclose(np.asarray(counts), [[1, 3, 0], [1, 3, 0]])


def test_ema_update_hand_computed():
  # K=2, D=1, stats N=[1, 1], m=[[0], [10]] (codebook [0, 10]); batch z=[1, 3] both -> code 0; d=0.5
  # n=[2, 0], sums=[[4], [0]] -> N=[.5+1, .5]=[1.5, .5], m=[[0+2], [5+0]]=[[2], [5]]
  # smoothed N ~ N (eps=1e-9) -> codebook = [2/1.5, 5/.5] = [1.3333, 10]: code 0 moves toward z, code 1 stays
  state = vq.init_ema_state(jnp.array([[0.0], [10.0]]))
  codebook, state = vq.ema_update(state, jnp.array([[1.0], [3.0]]), jnp.array([0, 0]), decay=0.5, eps=1e-9)
  np.testing.assert_allclose(np.asarray(codebook), [[4.0 / 3.0], [10.0]], rtol=1e-6)
  np.testing.assert_allclose(np.asarray(state.cluster_size), [1.5, 0.5])
  for _ in range(40):  # repeated batches: code 0 converges to the mean of its assigned z (2.0)
    codebook, state = vq.ema_update(state, jnp.array([[1.0], [3.0]]), jnp.array([0, 0]), 0.5, 1e-9)
  np.testing.assert_allclose(float(codebook[0, 0]), 2.0, rtol=1e-4)


def test_reinit_dead_codes_moves_only_dead_codes_onto_candidates():
  codebook = jnp.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
  counts = jnp.array([3.0, 0.0, 1.0])  # code 1 is dead
  candidates = jnp.array([[5.0, 5.0], [7.0, -7.0]])
  new, dead = vq.reinit_dead_codes(jax.random.PRNGKey(0), codebook, counts, candidates, 1.0, noise_scale=0.0)
  np.testing.assert_array_equal(np.asarray(dead), [False, True, False])
  np.testing.assert_allclose(np.asarray(new[0]), [0.0, 0.0])
  np.testing.assert_allclose(np.asarray(new[2]), [2.0, 2.0])
  assert any(np.allclose(np.asarray(new[1]), c) for c in np.asarray(candidates))
  state = vq.reset_ema_codes(vq.init_ema_state(codebook), new, dead)
  np.testing.assert_allclose(np.asarray(state.embed_sum[1]), np.asarray(new[1]))
  np.testing.assert_allclose(np.asarray(state.embed_sum[0]), [0.0, 0.0])
